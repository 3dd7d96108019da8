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
from sixdof_jax.aero.callback import OracleError, clear_oracle_errors, oracle_errors
from sixdof_jax.aero.tree import callbacks
from sixdof_jax.core.events import COMPLETED, EVENTS, FINAL_TIME, GROUND_IMPACT, ORACLE_FAILED
from sixdof_jax.core.integrate import Trajectory, propagate
from sixdof_jax.core.state import State

__all__ = ["CoupledResult", "run_coupled", "read_log", "RUN_FILE", "STEPS_FILE",
           "CHECKPOINTS_FILE"]

RUN_FILE, STEPS_FILE, CHECKPOINTS_FILE = "run.json", "steps.jsonl", "checkpoints.jsonl"
_LEAVES = ("r_I", "v_B", "att", "omega_B")
_SETTINGS = ("dt", "n_steps", "chunk_steps", "checkpoint_every", "t0", "scheme", "t_final",
             "stop_alt_m")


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


def _row(step, t, x, C, status, diag) -> str:
    row = {"step": int(step), "t": float(t)}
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


def _trajectory(rows, status, t_event) -> Trajectory:
    x = State(**{k: jnp.asarray([r[k] for r in rows], dtype=float) for k in _LEAVES})
    C = jnp.asarray([[math.nan if c is None else c for c in r["C"]] for r in rows], dtype=float)
    st = jnp.asarray([r["aero_status"] for r in rows], dtype=jnp.int32)
    t = jnp.asarray([r["t"] for r in rows], dtype=float)
    n_oor = int(np.sum(np.asarray(st[:-1]) == 1))
    return Trajectory(t=t, x=x, C=C, aero_status=st, valid=jnp.ones(len(rows), bool),
                      status=jnp.int32(status), t_event=jnp.asarray(t_event, float),
                      t_end=t[-1], x_end=jax.tree.map(lambda a: a[-1], x),
                      n_steps=jnp.int32(rows[-1]["step"]), n_out_of_range=jnp.int32(n_oor))


def run_coupled(model, x0: State, run_dir, *, dt: float, n_steps: int, chunk_steps: int = 50,
                checkpoint_every: int | None = None, t0: float = 0.0, scheme: str = "frozen",
                t_final=None, stop_alt_m=None, resume: bool = False,
                on_chunk=None, server=None) -> CoupledResult:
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
    oracle = _oracle_of(model)
    can_checkpoint = checkpoint_every > 0 and bool(getattr(
        oracle, "can_checkpoint", callable(getattr(oracle, "checkpoint", None))))
    settings = dict(dt=float(dt), n_steps=int(n_steps), chunk_steps=int(chunk_steps),
                    checkpoint_every=checkpoint_every, t0=float(t0), scheme=scheme,
                    t_final=t_final, stop_alt_m=stop_alt_m)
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
                             + ", ".join(f"{k} was {a!r}, now {b!r}" for k, (a, b) in diff.items()))
        _read_jsonl(steps_path, repair=True)  # cut a torn last line
        logged = read_log(run_dir)
        if not logged:
            raise ValueError(f"cannot resume from {str(run_dir)!r}: {STEPS_FILE} holds no step")
        cks = [c for c in _read_jsonl(ck_path, repair=True) if c["step"] <= logged[-1]["step"]]
        if cks and can_checkpoint:
            resumed_from = cks[-1]["step"]
            oracle.restore(cks[-1]["tag"])
        else:
            resumed_from = 0  # no checkpoint: the oracle starts afresh from step 0
        start = logged[resumed_from]
        assert start["step"] == resumed_from
        x, t, k = _state(start), float(start["t"]), resumed_from
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        for p in (steps_path, ck_path):
            if p.exists():
                raise ValueError(f"{str(p)!r} exists: resume that run or use a new directory")
        (run_dir / RUN_FILE).write_text(json.dumps(settings, indent=1))
        x, t, k = x0, float(t0), 0
    n_logged = logged[-1]["step"] if logged else -1
    replay_diff, n_replayed = None, 0
    status, t_event = COMPLETED, t
    ck_error = None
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
                d = max(float(np.max(np.abs(np.asarray(getattr(xi, f)) - np.asarray(ref[f]))))
                        for f in _LEAVES)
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
        status, t_event = int(tr.status), float(tr.t_event)
        if on_chunk is not None:
            on_chunk(k)
        if status not in (COMPLETED,) or n_acc < n:
            break
        if can_checkpoint and k % checkpoint_every == 0 and k > n_logged:
            tag = f"step{k:09d}"
            try:
                oracle.checkpoint(tag)
            except Exception as e:  # noqa: BLE001 - the server died between two chunks
                ck_error = OracleError(k, t, type(e).__name__, f"checkpoint failed: {e}")
                status = ORACLE_FAILED
                break
            _append(ck_path, [json.dumps({"step": k, "tag": tag, "t": t})])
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
    rows = read_log(run_dir)
    if status == COMPLETED and t_final is not None and rows and rows[-1]["t"] >= t_final:
        status = FINAL_TIME
    if status not in (GROUND_IMPACT,):
        t_event = rows[-1]["t"]
    return CoupledResult(trajectory=_trajectory(rows, status, t_event), event=EVENTS[status],
                         errors=errors, resumed_from=resumed_from, replay_max_diff=replay_diff,
                         n_replayed=n_replayed, server_report=report)
