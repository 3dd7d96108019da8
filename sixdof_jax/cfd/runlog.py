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
states are compared with the logged ones; their largest difference is reported) and continues.
At most the step in progress at the crash is lost. Settings are in ``RUN/run.json``.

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
import os
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax.aero.base import STATUS_FAILED
from sixdof_jax.aero.callback import OracleError, callbacks, clear_oracle_errors, oracle_errors
from sixdof_jax.core.events import COMPLETED, EVENTS, FINAL_TIME, GROUND_IMPACT, ORACLE_FAILED
from sixdof_jax.core.integrate import Trajectory, propagate
from sixdof_jax.core.state import State

__all__ = ["CoupledResult", "run_coupled", "read_log", "carry_to_json", "carry_from_json",
           "RUN_FILE", "STEPS_FILE", "CHECKPOINTS_FILE", "CARRIES_FILE"]

RUN_FILE, STEPS_FILE, CHECKPOINTS_FILE = "run.json", "steps.jsonl", "checkpoints.jsonl"
CARRIES_FILE = "carries.jsonl"
_LEAVES = ("r_I", "v_B", "att", "omega_B")
_SETTINGS = ("dt", "n_steps", "chunk_steps", "checkpoint_every", "t0", "scheme", "t_final",
             "stop_alt_m", "coupled")


class CoupledResult(NamedTuple):
    """What :func:`run_coupled` returns."""

    trajectory: Trajectory  #: every logged step (the resumed run's too), as ``propagate`` gives
    event: str  #: the event that ended the run
    errors: list  #: :class:`~sixdof_jax.aero.callback.OracleError` records of a failed oracle
    resumed_from: int | None  #: the checkpoint step a resume started from
    replay_max_diff: float | None  #: max |replayed - logged| over the replayed state leaves
    n_replayed: int  #: steps replayed against the log on resume
    server_report: str | None = None  #: the coordinator's word on a dead server (last log lines)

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


def _row(step, t, x, C, status, diag, forced=None) -> str:
    row = {"step": int(step), "t": float(t)}
    if forced is not None:
        row["forced"] = bool(forced)
    row.update({k: np.asarray(getattr(x, k), float).tolist() for k in _LEAVES})
    row["C"] = [None if not math.isfinite(c) else c for c in np.asarray(C, float).tolist()]
    row["aero_status"] = int(status)
    row["diagnostics"] = diag or {}
    return json.dumps(row, separators=(",", ":"))


def _append(path: Path, lines: list[str]) -> None:
    if not lines:
        return
    with open(path, "a") as fh:
        fh.write("".join(line + "\n" for line in lines))
        fh.flush()
        os.fsync(fh.fileno())


def _log_diff(x, row) -> float:
    """Largest absolute difference between a replayed state and its logged row."""
    return max(float(np.max(np.abs(np.asarray(getattr(x, f)) - np.asarray(row[f]))))
               for f in _LEAVES)


def _read_jsonl(path: Path, *, repair=False) -> list[dict]:
    """The complete lines of a JSON-lines file; a torn last line (a crash mid-write) is dropped
    (and cut from the file with ``repair``)."""
    if not path.exists():
        return []
    data = path.read_bytes()
    rows, good_end, pos = [], 0, 0
    for line in data.split(b"\n")[:-1]:
        pos += len(line) + 1
        try:
            rows.append(json.loads(line))
        except ValueError:
            break
        good_end = pos
    if repair and good_end != len(data):
        with open(path, "r+b") as fh:
            fh.truncate(good_end)
    return rows


def read_log(run_dir) -> list[dict]:
    """The accepted steps of a coupled run's log, in step order (``RUN/steps.jsonl``; of two
    lines for one step, written before and after a resume, the later one)."""
    rows = {}
    for r in _read_jsonl(Path(run_dir) / STEPS_FILE):
        rows[r["step"]] = r
    return [rows[k] for k in sorted(rows)]


def _state(row) -> State:
    return State(**{k: jnp.asarray(row[k], dtype=float) for k in _LEAVES})


def _trajectory(rows, status, t_event, x_event=None) -> Trajectory:
    x = State(**{k: jnp.asarray([r[k] for r in rows], dtype=float) for k in _LEAVES})
    C = jnp.asarray([[math.nan if c is None else c for c in r["C"]] for r in rows], dtype=float)
    st = jnp.asarray([r["aero_status"] for r in rows], dtype=jnp.int32)
    t = jnp.asarray([r["t"] for r in rows], dtype=float)
    n_oor = int(np.sum(np.asarray(st[:-1]) == 1))
    return Trajectory(t=t, x=x, C=C, aero_status=st, valid=jnp.ones(len(rows), bool),
                      status=jnp.int32(status), t_event=jnp.asarray(t_event, float),
                      t_end=t[-1], x_end=jax.tree.map(lambda a: a[-1], x),
                      n_steps=jnp.int32(rows[-1]["step"]), n_out_of_range=jnp.int32(n_oor),
                      x_event=jax.tree.map(lambda a: a[-1], x) if x_event is None else x_event)


def carry_to_json(carry) -> dict:
    """The coupled driver's carry as JSON-ready data: ``{leaf path: {shape, dtype, data}}``
    (floats written by ``repr``, so they read back exactly)."""
    out = {}
    for path, v in jax.tree_util.tree_flatten_with_path(carry)[0]:
        a = np.asarray(v)
        out[jax.tree_util.keystr(path)] = {"shape": list(a.shape), "dtype": str(a.dtype),
                                           "data": a.ravel().tolist()}
    return out


def carry_from_json(obj: dict, template):
    """The carry written by :func:`carry_to_json`, in the structure of ``template`` (a carry of
    the same run). Raises ValueError when the leaves do not match (another run's carry)."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    names = [jax.tree_util.keystr(p) for p, _ in paths]
    if sorted(names) != sorted(obj):
        raise ValueError(f"the saved carry does not fit this run: leaves {sorted(obj)}, "
                         f"expected {sorted(names)}")
    leaves = []
    for name, (_, ref) in zip(names, paths):
        rec = obj[name]
        a = np.asarray(rec["data"], dtype=rec["dtype"]).reshape(rec["shape"])
        if a.shape != np.shape(ref):
            raise ValueError(f"the saved carry's {name} has shape {a.shape}, this run's "
                             f"{np.shape(ref)}")
        leaves.append(jnp.asarray(a))
    return jax.tree_util.tree_unflatten(treedef, leaves)


def _coupled_settings(coupling, history, x0) -> dict:
    """What a coupled run's resume must agree on (beyond the step settings)."""
    import hashlib

    n_hist = 0 if history is None else int(history.r_I.shape[0])
    h = hashlib.sha256()
    for a in jax.tree.leaves(history) if history is not None else []:
        h.update(np.ascontiguousarray(np.asarray(a, float)).tobytes())
    cp = coupling
    return {"k": cp.k, "order": cp.order, "freeze": cp.freeze,
            "n_jets": 0 if cp.jets is None else int(cp.jets.n), "n_hist": n_hist,
            "history_sha256": h.hexdigest() if n_hist else None,
            "x0": {k: np.asarray(getattr(x0, k), float).tolist() for k in _LEAVES}}


def _differs(key, was, now) -> str:
    if key == "coupled" and (was is None or now is None):
        return ("the logged run was a coupled-driver run (coupling=/history=), this one is not"
                if now is None else "the logged run was not a coupled-driver run, this one is")
    if isinstance(was, dict) and isinstance(now, dict):
        sub = sorted(k for k in set(was) | set(now) if was.get(k) != now.get(k))
        return f"{key}: {', '.join(sub)} differ"
    return f"{key} was {was!r}, now {now!r}"


def run_coupled(model, x0: State, run_dir, *, dt: float, n_steps: int, chunk_steps: int = 50,
                checkpoint_every: int | None = None, t0: float = 0.0, scheme: str = "frozen",
                t_final=None, stop_alt_m=None, resume: bool = False,
                on_chunk=None, server=None, coupling=None, history=None) -> CoupledResult:
    """Propagate against a (stateful) oracle with a durable log and checkpoints.

    Arguments:
        model: a Model whose aero holds one :class:`~sixdof_jax.aero.callback.Callback` around
            an oracle with ``step_offset`` (a :class:`~sixdof_jax.aero.remote.RemoteOracle`)
            and, for checkpoints, ``checkpoint(tag)``/``restore(tag)``.
        x0: the initial state (ignored on resume: the log's state is used).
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
        ValueError: bad settings, or (resume) settings that differ from ``RUN/run.json`` or no
            log to resume.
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
                    coupled=_coupled_settings(coupling, history, x0) if coupled else None)
    steps_path, ck_path = run_dir / STEPS_FILE, run_dir / CHECKPOINTS_FILE
    logged: list[dict] = []
    resumed_from = None
    if resume:
        try:
            saved = json.loads((run_dir / RUN_FILE).read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"cannot resume from {str(run_dir)!r}: no readable {RUN_FILE} "
                             f"({e})") from None
        diff = {k: (saved.get(k), settings[k]) for k in _SETTINGS if saved.get(k) != settings[k]}
        if diff:
            raise ValueError(f"cannot resume {str(run_dir)!r} with other settings: "
                             + ", ".join(_differs(k, a, b) for k, (a, b) in diff.items()))
        _read_jsonl(steps_path, repair=True)  # cut a torn last line
        logged = read_log(run_dir)
        if not logged:
            raise ValueError(f"cannot resume from {str(run_dir)!r}: {STEPS_FILE} holds no step")
        # a coupled log's rows are requests: a checkpoint at k follows row k - 1
        last = logged[-1]["step"] + (1 if coupled else 0)
        cks = [c for c in _read_jsonl(ck_path, repair=True) if c["step"] <= last]
        if cks and can_checkpoint:
            resumed_from = cks[-1]["step"]
            oracle.restore(cks[-1]["tag"])
        else:
            resumed_from = 0  # no checkpoint: the oracle starts afresh from step 0
        if not coupled:
            start = logged[resumed_from]
            assert start["step"] == resumed_from
            x, t, k = _state(start), float(start["t"]), resumed_from
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        for p in (steps_path, ck_path, run_dir / CARRIES_FILE):
            if p.exists():
                raise ValueError(f"{str(p)!r} exists: resume that run or use a new directory")
        (run_dir / RUN_FILE).write_text(json.dumps(settings, indent=1))
        x, t, k = x0, float(t0), 0
    n_logged = logged[-1]["step"] if logged else -1
    # steps already checkpointed: a crash between logging a chunk and checkpointing it leaves
    # a logged step without a checkpoint, which the replay must still take
    ck_steps = {c["step"] for c in _read_jsonl(ck_path)}
    replay_diff, n_replayed = None, 0
    ck_error = None
    if coupled:
        return _driver(model, oracle, x0, run_dir, dt=dt, n_steps=n_steps,
                       chunk_steps=chunk_steps, checkpoint_every=checkpoint_every, t0=t0,
                       coupling=coupling, history=history, resumed_from=resumed_from,
                       logged=logged, can_checkpoint=can_checkpoint, on_chunk=on_chunk,
                       server=server)
    status, t_event, x_event = COMPLETED, t, None
    while k < n_steps:
        n = min(chunk_steps, n_steps - k)
        oracle.step_offset = k
        clear_oracle_errors(model)
        tr = propagate(model, x, dt=dt, n_steps=n, t0=t, scheme=scheme, t_final=t_final,
                       stop_alt_m=stop_alt_m)
        tr = jax.device_get(tr)
        n_acc = int(tr.n_steps)
        diags = getattr(oracle, "diagnostics", {})
        lines = []
        for i in range(0 if k == 0 and n_logged < 0 else 1, n_acc + 1):
            xi = jax.tree.map(lambda a: a[i], tr.x)
            step = k + i
            if step <= n_logged:  # replayed: compare with the log instead of writing it again
                ref = logged[step]
                d = _log_diff(xi, ref)
                replay_diff = d if replay_diff is None else max(replay_diff, d)
                n_replayed += 1
                if ref["aero_status"] != STATUS_FAILED:
                    continue
                # the state where the oracle failed: its coefficients now exist; a later line
                # for the same step supersedes the earlier one (read_log keeps the last)
            # the chunk's last state: its coefficients are the final call's (``C[-1]``)
            j = n if i == n_acc else i
            lines.append(_row(step, tr.t[i], xi, tr.C[j], tr.aero_status[j],
                              diags.get(step, {})))
        _append(steps_path, lines)
        k, x, t = k + n_acc, tr.x_end, float(tr.t_end)
        status, t_event, x_event = int(tr.status), float(tr.t_event), tr.x_event
        if on_chunk is not None:
            on_chunk(k)
        if status not in (COMPLETED,) or n_acc < n:
            break
        if can_checkpoint and k % checkpoint_every == 0 and k not in ck_steps:
            tag = f"step{k:09d}"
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
            coupling, history, resumed_from, logged, can_checkpoint, on_chunk, server):
    """The chunk loop of :func:`run_coupled` with the coupled driver (module docstring)."""
    from sixdof_jax.cfd import coupled as _cd

    carries_path, steps_path = run_dir / CARRIES_FILE, run_dir / STEPS_FILE
    ck_path = run_dir / CHECKPOINTS_FILE
    cp, carry = _cd.start(model, x0, dt=dt, t0=t0, coupling=coupling, history=history)
    n_total = (0 if history is None else int(history.r_I.shape[0])) + n_steps
    if resumed_from is None:
        _append(carries_path, [json.dumps({"step": 0, "carry": carry_to_json(carry)})])
    else:
        saved = {c["step"]: c["carry"] for c in _read_jsonl(carries_path, repair=True)}
        if resumed_from not in saved:
            raise ValueError(f"cannot resume from {str(run_dir)!r}: {CARRIES_FILE} has no "
                             f"carry for step {resumed_from}")
        carry = carry_from_json(saved[resumed_from], carry)
    ck_steps = {c["step"] for c in _read_jsonl(ck_path)}
    n_logged = logged[-1]["step"] if logged else -1
    replay_diff, n_replayed, ck_error = None, 0, None
    oracle.step_offset = 0  # the driver sends the global request index itself
    k = int(carry.n)
    while k < n_total and not bool(carry.done):
        n = min(chunk_steps, n_total - k)
        clear_oracle_errors(model)
        tr, carry = _cd.advance(model, carry, dt=dt, n_steps=n, coupling=cp, x0=x0,
                                history=history)
        tr, carry = jax.device_get((tr, carry))
        diags = getattr(oracle, "diagnostics", {})
        lines = []
        for i in range(int(np.sum(tr.valid))):
            xi, step = jax.tree.map(lambda a: a[i], tr.x), k + i
            if step <= n_logged:  # replayed: compare with the log instead of writing it again
                ref = logged[step]
                d = _log_diff(xi, ref)
                replay_diff = d if replay_diff is None else max(replay_diff, d)
                n_replayed += 1
                if ref["aero_status"] != STATUS_FAILED:
                    continue
            lines.append(_row(step, tr.t[i], xi, tr.C[i], tr.aero_status[i], diags.get(step, {}),
                              forced=tr.forced[i]))
        _append(steps_path, lines)
        k = int(carry.n)
        if on_chunk is not None:
            on_chunk(k)
        if bool(carry.done):
            break
        if can_checkpoint and k % checkpoint_every == 0 and k not in ck_steps:
            tag = f"step{k:09d}"
            try:
                oracle.checkpoint(tag)
            except Exception as e:  # noqa: BLE001 - the server died between two chunks
                ck_error = OracleError(k, float(carry.t), type(e).__name__,
                                       f"checkpoint failed: {e}")
                break
            # the carry before the checkpoint record: a recorded checkpoint always has one
            _append(carries_path, [json.dumps({"step": k, "carry": carry_to_json(carry)})])
            _append(ck_path, [json.dumps({"step": k, "tag": tag, "t": float(carry.t)})])
            ck_steps.add(k)
    status = ORACLE_FAILED if ck_error is not None else int(carry.status)
    errors, report = _errors_and_report(model, status, ck_error, server)
    rows = read_log(run_dir)
    x = State(**{f: jnp.asarray([r[f] for r in rows], dtype=float) for f in _LEAVES})
    st = jnp.asarray([r["aero_status"] for r in rows], dtype=jnp.int32)
    C = jnp.asarray([[math.nan if c is None else c for c in r["C"]] for r in rows], dtype=float)
    t_end = jnp.asarray(carry.t, float)
    traj = Trajectory(t=jnp.asarray([r["t"] for r in rows], dtype=float), x=x, C=C,
                      aero_status=st, valid=jnp.ones(len(rows), bool), status=jnp.int32(status),
                      t_event=t_end, t_end=t_end, x_end=carry.x, n_steps=jnp.int32(carry.n),
                      n_out_of_range=jnp.int32(int(np.sum(np.asarray(st) == 1))),
                      x_event=carry.x)
    return CoupledResult(trajectory=traj, event=EVENTS[status], errors=errors,
                         resumed_from=resumed_from, replay_max_diff=replay_diff,
                         n_replayed=n_replayed, server_report=report)
