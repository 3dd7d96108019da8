"""A coupled run against a stateful oracle: a durable step log, oracle checkpoints, resume.

:func:`run_coupled` drives :func:`~sixdof_jax.core.integrate.propagate` in chunks of
``chunk_steps`` steps from Python: each chunk starts at the last accepted state and time, with the
oracle's ``step_offset`` set to the global step index, so the oracle sees the same step indices
as one uninterrupted run and the arithmetic is the same (``t`` is carried, not recomputed). After
each chunk every accepted step is appended to ``RUN/steps.jsonl`` (one JSON object per line:
``step``, ``t``, the state leaves ``r_I``, ``v_B``, ``att``, ``omega_B``, the coefficients ``C``
at that state, ``aero_status`` and the oracle's ``diagnostics``), flushed and fsync'd; every
``checkpoint_every`` steps the oracle checkpoints (``RUN/checkpoints.jsonl`` records it).

After a crash, ``run_coupled(..., resume=True)`` (``sixdof run CASE --resume RUN``) restores the
oracle from its last checkpoint c, replays steps c+1 .. n_last against the log (the replayed
states are compared with the logged ones: a difference above
:data:`~sixdof_jax.cfd.runlog_files.REPLAY_RTOL` of the state's scale stops the resume with
:class:`~sixdof_jax.cfd.runlog_files.ReplayMismatch`, nothing written) and continues. At most
the step in progress at the crash is lost. Settings and the run's fingerprint (the model, x0,
the integration settings, the coupling and the oracle's identity:
:mod:`sixdof_jax.cfd.runlog_files`) are in ``RUN/run.json``; a resume of another run is
refused, naming the part that differs. A resume of a log that holds no step starts from step 0.

Every file is written durably (:mod:`sixdof_jax._durable`): ``run.json`` atomically, the logs by
fsync'd appends; a resume cuts a torn last line (saying so on stderr) and refuses a log damaged
before its end (naming the file and line).

With ``coupling=`` (and/or ``history=``) the chunks are the coupled driver's
(:func:`sixdof_jax.cfd.coupled.advance`: substeps, jets, the startup history) instead of
``propagate``: a log line per request (``step`` is the global request index, history included,
with ``forced``), and the driver's carry (:class:`~sixdof_jax.cfd.coupled.CoupledCarry`: the
previous state, plenum pressures, previous coefficients and jet load, the quintic's end
acceleration, the step counter) written at step 0 and at each checkpoint to
``RUN/carries.jsonl`` (JSON floats, which read back bit for bit; no pickle). A resume restores
the oracle and the carry of the same checkpoint, so it continues the same arithmetic, also in
the middle of the history. The oracle gets the global step index from the driver
(``step_offset`` 0).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._durable import append_lines as _append
from sixdof_jax._durable import atomic_write
from sixdof_jax.aero.base import STATUS_FAILED
from sixdof_jax.aero.callback import OracleError, callbacks, clear_oracle_errors, oracle_errors
from sixdof_jax.cfd.runlog_files import (CARRIES_FILE, CHECKPOINTS_FILE, LEAVES, REPLAY_RTOL,
                                         RUN_FILE, STEPS_FILE, LogCorrupt, ReplayMismatch,
                                         carry_from_json, carry_to_json, check_replay,
                                         check_resume, coupled_settings, load_run_json,
                                         read_carries, read_checkpoints, read_log, read_steps,
                                         row_json, run_fingerprint, state_of)
from sixdof_jax.core.events import COMPLETED, EVENTS, FINAL_TIME, GROUND_IMPACT, ORACLE_FAILED
from sixdof_jax.core.integrate import Trajectory, propagate
from sixdof_jax.core.state import State

__all__ = ["CoupledResult", "run_coupled", "read_log", "carry_to_json", "carry_from_json",
           "RUN_FILE", "STEPS_FILE", "CHECKPOINTS_FILE", "CARRIES_FILE", "REPLAY_RTOL",
           "ReplayMismatch", "LogCorrupt"]


class CoupledResult(NamedTuple):
    """What :func:`run_coupled` returns."""

    trajectory: Trajectory  #: every logged step (the resumed run's too), as ``propagate`` gives
    event: str  #: the event that ended the run
    errors: list  #: :class:`~sixdof_jax.aero.callback.OracleError` records of a failed oracle
    resumed_from: int | None  #: the checkpoint step a resume started from
    replay_max_diff: float | None  #: max |replayed - logged| over the replayed state leaves
    n_replayed: int  #: steps replayed against the log on resume
    server_report: str | None = None  #: the coordinator's word on a dead server (last log lines)
    #: the coupled driver's per-request record (``t valid forced p0 PR TR T_nd F_jet_B
    #: M_jet_B`` as numpy arrays, the fields of a CoupledTrajectory that jets.csv and
    #: cfd_pose.csv read) when this call computed every request (not after a resume from a
    #: checkpoint past step 0); None otherwise
    coupled: object = None

    @property
    def message(self) -> str:
        """The ending in words, with the oracle's error when it failed."""
        base = f"{self.event} at t = {float(self.trajectory.t_event):.6g} s after " \
               f"{int(self.trajectory.n_steps)} steps"
        return base + "".join(f"; {e}" for e in self.errors[:1]) + (
            f"\n{self.server_report}" if self.server_report else "")


def _oracle_of(model):
    cbs = callbacks(model.aero)
    if len(cbs) != 1:
        raise ValueError(f"run_coupled needs exactly one Callback oracle in the aero model, "
                         f"found {len(cbs)}")
    return cbs[0].oracle


def _trajectory(rows, status, t_event, x_event=None) -> Trajectory:
    x = State(**{k: jnp.asarray([r[k] for r in rows], dtype=float) for k in LEAVES})
    C = jnp.asarray([[math.nan if c is None else c for c in r["C"]] for r in rows], dtype=float)
    st = jnp.asarray([r["aero_status"] for r in rows], dtype=jnp.int32)
    t = jnp.asarray([r["t"] for r in rows], dtype=float)
    n_oor = int(np.sum(np.asarray(st[:-1]) == 1))
    return Trajectory(t=t, x=x, C=C, aero_status=st, valid=jnp.ones(len(rows), bool),
                      status=jnp.int32(status), t_event=jnp.asarray(t_event, float),
                      t_end=t[-1], x_end=jax.tree.map(lambda a: a[-1], x),
                      n_steps=jnp.int32(rows[-1]["step"]), n_out_of_range=jnp.int32(n_oor),
                      x_event=jax.tree.map(lambda a: a[-1], x) if x_event is None else x_event)


def run_coupled(model, x0: State, run_dir, *, dt: float, n_steps: int, chunk_steps: int = 50,
                checkpoint_every: int | None = None, t0: float = 0.0, scheme: str = "frozen",
                t_final=None, stop_alt_m=None, resume: bool = False,
                on_chunk=None, server=None, coupling=None, history=None) -> CoupledResult:
    """Propagate against a (stateful) oracle with a durable log and checkpoints.

    Arguments:
        model: a Model whose aero holds one :class:`~sixdof_jax.aero.callback.Callback` around
            an oracle with ``step_offset`` (a :class:`~sixdof_jax.aero.remote.RemoteOracle`)
            and, for checkpoints, ``checkpoint(tag)``/``restore(tag)``.
        x0: the initial state (on resume the same as the logged run's: it is fingerprinted).
        run_dir: the run's directory (created; on resume, the interrupted run's directory).
        dt, n_steps, t0, scheme, t_final, stop_alt_m: as for ``propagate`` (whole run).
        chunk_steps: steps per ``propagate`` call (one compilation for all full chunks).
        checkpoint_every: checkpoint the oracle every this many steps (a multiple of
            ``chunk_steps``; default ``chunk_steps``; 0: never).
        resume: continue the run in ``run_dir`` from its oracle's last checkpoint.
        on_chunk: called with the global step count after each chunk (progress, tests).
        server: the :class:`oracles.coordinator.ServerProcess` serving the oracle, if any: when
            the oracle fails and the process is dead, its report (exit status, last log lines)
            goes into the result.
        coupling: a :class:`~sixdof_jax.cfd.coupled.Coupling`: drive the coupled driver
            (substeps, jets) instead of ``propagate`` (module docstring); ``n_steps`` are then
            free-flight steps after the history, ``x0`` is needed on resume too (the same),
            and ``scheme``, ``t_final``, ``stop_alt_m`` do not apply.
        history: the startup history's states (:func:`sixdof_jax.cfd.startup.history`) for the
            coupled driver (implies ``coupling=Coupling()`` if that is not given).

    Returns:
        A :class:`CoupledResult`.

    Raises:
        ValueError: bad settings, or (resume) settings or a fingerprint that differ from
            ``RUN/run.json``, no readable ``run.json``, a damaged log (``LogCorrupt``), a replay
            that does not reproduce the log (``ReplayMismatch``).
        OSError: the log cannot be written.
    """
    run_dir = Path(run_dir)
    checkpoint_every = chunk_steps if checkpoint_every is None else int(checkpoint_every)
    if chunk_steps <= 0 or n_steps <= 0:
        raise ValueError(f"chunk_steps and n_steps must be > 0, got {chunk_steps}, {n_steps}")
    if checkpoint_every % chunk_steps:
        raise ValueError(f"checkpoint_every={checkpoint_every} is not a multiple of "
                         f"chunk_steps={chunk_steps}")
    coupled = coupling is not None or history is not None
    if coupled:
        from sixdof_jax.cfd import coupled as _cd

        coupling = _cd.Coupling() if coupling is None else coupling
        if scheme != "frozen" or t_final is not None or stop_alt_m is not None:
            raise ValueError("the coupled driver (coupling=/history=) runs a fixed number of "
                             "frozen steps: scheme must be 'frozen' and t_final, stop_alt_m "
                             f"None; got scheme={scheme!r}, t_final={t_final!r}, "
                             f"stop_alt_m={stop_alt_m!r}")
    oracle = _oracle_of(model)
    can_checkpoint = checkpoint_every > 0 and bool(getattr(
        oracle, "can_checkpoint", callable(getattr(oracle, "checkpoint", None))))
    settings = dict(dt=float(dt), n_steps=int(n_steps), chunk_steps=int(chunk_steps),
                    checkpoint_every=checkpoint_every, t0=float(t0), scheme=scheme,
                    t_final=t_final, stop_alt_m=stop_alt_m,
                    coupled=coupled_settings(coupling, history, x0) if coupled else None,
                    fingerprint=run_fingerprint(model, oracle, x0, dt=dt, n_steps=n_steps,
                                                t0=t0, scheme=scheme, t_final=t_final,
                                                stop_alt_m=stop_alt_m, coupling=coupling,
                                                history=history))
    # checkpoint tags carry the run's fingerprint: two runs on one server never share a tag
    run_key = settings["fingerprint"]["sha256"][:16]
    logged, resumed_from = ([], None)
    if resume:
        logged, resumed_from = _open_resume(run_dir, settings, coupled, can_checkpoint, oracle,
                                            run_key)
    else:
        _open_fresh(run_dir, settings)
        _bind(oracle, run_key)
    if coupled:
        return _driver(model, oracle, x0, run_dir, dt=dt, n_steps=n_steps,
                       chunk_steps=chunk_steps, checkpoint_every=checkpoint_every, t0=t0,
                       coupling=coupling, history=history, resumed_from=resumed_from,
                       logged=logged, can_checkpoint=can_checkpoint, on_chunk=on_chunk,
                       server=server, run_key=run_key)
    steps_path, ck_path = run_dir / STEPS_FILE, run_dir / CHECKPOINTS_FILE
    if resumed_from:
        start = logged[resumed_from]
        assert start["step"] == resumed_from
        x, t, k = state_of(start), float(start["t"]), resumed_from
    else:  # a fresh run, or a resume of a log without a usable checkpoint: from step 0
        x, t, k = x0, float(t0), 0
    n_logged = logged[-1]["step"] if logged else -1
    # steps already checkpointed: a crash between logging a chunk and checkpointing it leaves
    # a logged step without a checkpoint, which the replay must still take
    ck_steps = {c["step"] for c in read_checkpoints(run_dir)}
    replay_diff, n_replayed = None, 0
    ck_error = None
    status, t_event, x_event = COMPLETED, t, None
    while k < n_steps:
        n = min(chunk_steps, n_steps - k)
        oracle.step_offset = k
        clear_oracle_errors(model)
        # the chunk's final state is the next chunk's first step: asked here (and answered
        # from the server's cache there), except after the last chunk (a wasted advance)
        tr = propagate(model, x, dt=dt, n_steps=n, t0=t, scheme=scheme, t_final=t_final,
                       stop_alt_m=stop_alt_m, final_aero=True if k + n < n_steps else None)
        tr = jax.device_get(tr)
        n_acc = int(tr.n_steps)
        diags = getattr(oracle, "diagnostics", {})
        lines = []
        for i in range(0 if k == 0 and n_logged < 0 else 1, n_acc + 1):
            xi = jax.tree.map(lambda a: a[i], tr.x)
            step = k + i
            if step <= n_logged:  # replayed: compare with the log instead of writing it again
                ref = logged[step]
                d = check_replay(run_dir, step, xi, tr.t[i], ref)
                replay_diff = d if replay_diff is None else max(replay_diff, d)
                n_replayed += 1
                if ref["aero_status"] != STATUS_FAILED:
                    continue
                # the state where the oracle failed: its coefficients now exist; a later line
                # for the same step supersedes the earlier one (read_log keeps the last)
            # the chunk's last state: its coefficients are the final call's (``C[-1]``)
            j = n if i == n_acc else i
            lines.append(row_json(step, tr.t[i], xi, tr.C[j], tr.aero_status[j],
                                  diags.get(step, {})))
        _append(steps_path, lines)
        k, x, t = k + n_acc, tr.x_end, float(tr.t_end)
        status, t_event, x_event = int(tr.status), float(tr.t_event), tr.x_event
        if on_chunk is not None:
            on_chunk(k)
        if status not in (COMPLETED,) or n_acc < n:
            break
        if can_checkpoint and k % checkpoint_every == 0 and k not in ck_steps:
            tag = f"{run_key}-step{k:09d}"
            try:
                oracle.checkpoint(tag)
            except Exception as e:  # noqa: BLE001 - the server died between two chunks
                ck_error = OracleError(k, t, type(e).__name__, f"checkpoint failed: {e}")
                status = ORACLE_FAILED
                break
            _append(ck_path, [json.dumps({"step": k, "tag": tag, "t": t})])
            ck_steps.add(k)
    errors, report = _errors_and_report(model, status, ck_error, server)
    rows = read_log(run_dir)
    if status == COMPLETED and t_final is not None and rows and rows[-1]["t"] >= t_final:
        status = FINAL_TIME
    if status not in (GROUND_IMPACT,):
        t_event, x_event = rows[-1]["t"], None  # the last logged state
    traj = _trajectory(rows, status, t_event, x_event)
    return CoupledResult(trajectory=traj, event=EVENTS[status],
                         errors=errors, resumed_from=resumed_from, replay_max_diff=replay_diff,
                         n_replayed=n_replayed, server_report=report)


def _bind(oracle, run_key) -> None:
    """Tell the oracle the run it serves (after the checks: binding may reconnect)."""
    if callable(getattr(oracle, "bind_run", None)):  # the server keeps checkpoints per run
        oracle.bind_run(run_key)


def _open_fresh(run_dir: Path, settings: dict) -> None:
    """Create the run's directory and ``run.json``; refuse one that holds a run already."""
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in (RUN_FILE, STEPS_FILE, CHECKPOINTS_FILE, CARRIES_FILE):
        if (run_dir / name).exists():
            raise ValueError(f"{str(run_dir / name)!r} exists: resume that run or use a new "
                             f"directory")
    atomic_write(run_dir / RUN_FILE, json.dumps(settings, indent=1))


def _open_resume(run_dir: Path, settings, coupled, can_checkpoint, oracle, run_key):
    """Check a resume against ``run.json``, repair the logs' torn last lines, restore the
    oracle's checkpoint; returns ``(logged rows, resumed_from)``.

    An empty log (a crash before the first chunk was written) resumes from step 0. So does an
    unreadable ``run.json`` beside an empty log (nothing is lost; a new one is written); beside
    a log with steps it is an error.
    """
    saved, why = load_run_json(run_dir)
    if saved is None:
        if not (run_dir / RUN_FILE).exists() or read_steps(run_dir):
            raise ValueError(f"cannot resume from {str(run_dir)!r}: no readable {RUN_FILE} "
                             f"({why})")
        print(f"sixdof: warning: {run_dir / RUN_FILE} is unreadable ({why}) and the log holds "
              f"no step: the run starts from step 0", file=sys.stderr)
        for name in (STEPS_FILE, CHECKPOINTS_FILE, CARRIES_FILE):
            if (run_dir / name).exists():
                (run_dir / name).unlink()
        atomic_write(run_dir / RUN_FILE, json.dumps(settings, indent=1))
        _bind(oracle, run_key)
        return [], 0
    check_resume(run_dir, saved, settings)
    _bind(oracle, run_key)
    read_steps(run_dir, repair=True)  # cut a torn last line (saying so)
    logged = read_log(run_dir)
    cks = read_checkpoints(run_dir, repair=True)
    carries = read_carries(run_dir, repair=True) if coupled else None
    if not logged:
        return [], 0
    steps = [r["step"] for r in logged]
    if steps != list(range(len(steps))):
        raise LogCorrupt(f"cannot resume from {str(run_dir)!r}: {STEPS_FILE} does not hold "
                         f"steps 0..{steps[-1]} each once (missing "
                         f"{sorted(set(range(steps[-1] + 1)) - set(steps))[:5]})")
    # a coupled log's rows are requests: a checkpoint at k follows row k - 1
    last = steps[-1] + (1 if coupled else 0)
    usable = [c for c in cks if c["step"] <= last and (carries is None or c["step"] in carries)]
    if usable and can_checkpoint:
        oracle.restore(usable[-1]["tag"])
        return logged, int(usable[-1]["step"])
    return logged, 0  # no checkpoint: the oracle starts afresh from step 0


def _errors_and_report(model, status, ck_error, server):
    """The oracle's error records of a failed run, and the dead server's report if any."""
    errors = oracle_errors(model) if EVENTS[status] == "oracle_failed" else []
    if ck_error is not None:
        errors.append(ck_error)
    report = None
    if errors and server is not None:
        import time

        for _ in range(20):  # the process may take a moment to be reaped after its socket closed
            if not server.alive():
                break
            time.sleep(0.05)
        try:
            server.check()
        except Exception as e:  # noqa: BLE001 - ServerDied: reported, not raised
            report = str(e)
    return errors, report


def _driver(model, oracle, x0, run_dir, *, dt, n_steps, chunk_steps, checkpoint_every, t0,
            coupling, history, resumed_from, logged, can_checkpoint, on_chunk, server, run_key):
    """The chunk loop of :func:`run_coupled` with the coupled driver (module docstring)."""
    from sixdof_jax.cfd import coupled as _cd

    carries_path, steps_path = run_dir / CARRIES_FILE, run_dir / STEPS_FILE
    ck_path = run_dir / CHECKPOINTS_FILE
    cp, carry = _cd.start(model, x0, dt=dt, t0=t0, coupling=coupling, history=history)
    n_total = (0 if history is None else int(history.r_I.shape[0])) + n_steps
    saved = read_carries(run_dir) if resumed_from is not None else {}
    if 0 not in saved:  # the carry at step 0 is the start's (a resume from 0 uses it too)
        _append(carries_path, [json.dumps({"step": 0, "carry": carry_to_json(carry)})])
        saved[0] = None
    if resumed_from:
        carry = carry_from_json(saved[resumed_from], carry)
    ck_steps = {c["step"] for c in read_checkpoints(run_dir)}
    n_logged = logged[-1]["step"] if logged else -1
    replay_diff, n_replayed, ck_error = None, 0, None
    oracle.step_offset = 0  # the driver sends the global request index itself
    k = int(carry.n)
    pieces = []  # each chunk's valid requests (jets and poses: the CLI's jets.csv)
    while k < n_total and not bool(carry.done):
        n = min(chunk_steps, n_total - k)
        clear_oracle_errors(model)
        tr, carry = _cd.advance(model, carry, dt=dt, n_steps=n, coupling=cp, x0=x0,
                                history=history)
        tr, carry = jax.device_get((tr, carry))
        nv = int(np.sum(tr.valid))
        pieces.append({f: np.asarray(getattr(tr, f))[:nv] for f in _PER_REQUEST})
        diags = getattr(oracle, "diagnostics", {})
        lines = []
        for i in range(nv):
            xi, step = jax.tree.map(lambda a: a[i], tr.x), k + i
            if step <= n_logged:  # replayed: compare with the log instead of writing it again
                ref = logged[step]
                d = check_replay(run_dir, step, xi, tr.t[i], ref)
                replay_diff = d if replay_diff is None else max(replay_diff, d)
                n_replayed += 1
                if ref["aero_status"] != STATUS_FAILED:
                    continue
            lines.append(row_json(step, tr.t[i], xi, tr.C[i], tr.aero_status[i],
                                  diags.get(step, {}), forced=tr.forced[i]))
        _append(steps_path, lines)
        k = int(carry.n)
        if on_chunk is not None:
            on_chunk(k)
        if bool(carry.done):
            break
        if can_checkpoint and k % checkpoint_every == 0 and k not in ck_steps:
            tag = f"{run_key}-step{k:09d}"
            try:
                oracle.checkpoint(tag)
            except Exception as e:  # noqa: BLE001 - the server died between two chunks
                ck_error = OracleError(k, float(carry.t), type(e).__name__,
                                       f"checkpoint failed: {e}")
                break
            # the carry before the checkpoint record: a recorded checkpoint always has one
            if k not in saved:
                _append(carries_path, [json.dumps({"step": k, "carry": carry_to_json(carry)})])
                saved[k] = None
            _append(ck_path, [json.dumps({"step": k, "tag": tag, "t": float(carry.t)})])
            ck_steps.add(k)
    status = ORACLE_FAILED if ck_error is not None else int(carry.status)
    errors, report = _errors_and_report(model, status, ck_error, server)
    rows = read_log(run_dir)
    x = State(**{f: jnp.asarray([r[f] for r in rows], dtype=float) for f in LEAVES})
    st = jnp.asarray([r["aero_status"] for r in rows], dtype=jnp.int32)
    C = jnp.asarray([[math.nan if c is None else c for c in r["C"]] for r in rows], dtype=float)
    t_end = jnp.asarray(carry.t, float)
    traj = Trajectory(t=jnp.asarray([r["t"] for r in rows], dtype=float), x=x, C=C,
                      aero_status=st, valid=jnp.ones(len(rows), bool), status=jnp.int32(status),
                      t_event=t_end, t_end=t_end, x_end=carry.x, n_steps=jnp.int32(carry.n),
                      n_out_of_range=jnp.int32(int(np.sum(np.asarray(st) == 1))),
                      x_event=carry.x)
    whole = None
    if pieces and not resumed_from:
        from types import SimpleNamespace

        whole = SimpleNamespace(**{f: np.concatenate([p[f] for p in pieces])
                                   for f in _PER_REQUEST})
    return CoupledResult(trajectory=traj, event=EVENTS[status], errors=errors,
                         resumed_from=resumed_from, replay_max_diff=replay_diff,
                         n_replayed=n_replayed, server_report=report, coupled=whole)


#: the per-request fields of a CoupledTrajectory kept for the coupled outputs
_PER_REQUEST = ("t", "valid", "forced", "p0", "PR", "TR", "T_nd", "F_jet_B", "M_jet_B")
