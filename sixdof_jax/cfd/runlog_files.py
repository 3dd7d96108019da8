"""The files of a durable coupled run (:mod:`sixdof_jax.cfd.runlog`) and the checks of a resume.

``RUN/run.json`` holds the run's settings and its **fingerprint** (:func:`run_fingerprint`):
SHA-256 hashes (:mod:`sixdof_jax._fingerprint`) of the parts that determine the trajectory:

* ``model``: every leaf and the static structure of the model (vehicle, aero, environment;
  the oracle object itself by its type only),
* ``x0``: the initial state,
* ``integration``: ``dt``, ``n_steps``, ``t0``, ``scheme``, ``t_final``, ``stop_alt_m``,
* ``coupling``: the coupled driver's settings (``k``, ``order``, ``freeze``, the jets, the
  schedule, the frame reference, ...) and the startup history's states (``None`` for a plain
  run),
* ``oracle``: what the client knows of the oracle: its type and, for a server, the backend
  name, ``stateless``, ``jacobian`` and the protocol version of its handshake (not the server's
  address: a resume usually talks to a restarted server elsewhere).

A resume whose fingerprint differs is refused, naming the parts (:func:`check_resume`). The
replayed steps must reproduce the log: :func:`replay_error` is the largest difference of a
replayed state from its logged row, per state leaf relative to ``max(1, max |logged leaf|)``
(``r_I`` in m, ``v_B`` in m/s, ``att``, ``omega_B`` in rad/s; and ``t`` in s); above
:data:`REPLAY_RTOL` the resume stops with :class:`ReplayMismatch` before anything of its chunk
is written.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._durable import LogCorrupt, read_jsonl
from sixdof_jax._fingerprint import differing, fingerprint
from sixdof_jax.core.state import State

__all__ = ["RUN_FILE", "STEPS_FILE", "CHECKPOINTS_FILE", "CARRIES_FILE", "REPLAY_RTOL",
           "ReplayMismatch", "LogCorrupt", "read_log", "read_steps", "read_checkpoints",
           "read_carries", "carry_to_json", "carry_from_json", "run_fingerprint",
           "oracle_identity", "check_resume", "replay_error", "row_json", "state_of"]

RUN_FILE, STEPS_FILE, CHECKPOINTS_FILE = "run.json", "steps.jsonl", "checkpoints.jsonl"
CARRIES_FILE = "carries.jsonl"
LEAVES = ("r_I", "v_B", "att", "omega_B")
SETTINGS = ("dt", "n_steps", "chunk_steps", "checkpoint_every", "t0", "scheme", "t_final",
            "stop_alt_m", "coupled")
#: a replayed state may differ from its logged row by this much, relative (module docstring):
#: a replay on the same machine is bit for bit; another machine's libm or XLA build differs by
#: round-off, far below this; a log of another run or an edited row, far above
REPLAY_RTOL = 1e-9
_PART_WORDS = {"model": "model (the vehicle, aero or environment: a leaf or the structure)",
               "x0": "x0 (the initial state)",
               "integration": "integration (dt, n_steps, t0, scheme, t_final or stop_alt_m)",
               "coupling": "coupling (the coupled driver's settings, jets or startup history)",
               "oracle": "oracle (its type, or the server's backend and what it can do)",
               "fingerprint": "fingerprint (run.json has none: written by an older version)"}


class ReplayMismatch(ValueError):
    """A replayed step that does not reproduce its logged row (the log is left as it was)."""


# ---------------------------------------------------------------------------------------------
# rows and carries


def row_json(step, t, x, C, status, diag, forced=None) -> str:
    """One line of ``steps.jsonl``."""
    row = {"step": int(step), "t": float(t)}
    if forced is not None:
        row["forced"] = bool(forced)
    row.update({k: np.asarray(getattr(x, k), float).tolist() for k in LEAVES})
    row["C"] = [None if not math.isfinite(c) else c for c in np.asarray(C, float).tolist()]
    row["aero_status"] = int(status)
    row["diagnostics"] = diag or {}
    return json.dumps(row, separators=(",", ":"))


def read_steps(run_dir, *, repair=False) -> list[dict]:
    """The rows of ``steps.jsonl`` as written (a torn last line dropped, with a message)."""
    return read_jsonl(Path(run_dir) / STEPS_FILE, repair=repair,
                      require=("step", "t") + LEAVES + ("C", "aero_status"))


def read_checkpoints(run_dir, *, repair=False) -> list[dict]:
    return read_jsonl(Path(run_dir) / CHECKPOINTS_FILE, repair=repair, require=("step", "tag"))


def read_carries(run_dir, *, repair=False) -> dict[int, dict]:
    rows = read_jsonl(Path(run_dir) / CARRIES_FILE, repair=repair, require=("step", "carry"))
    return {int(c["step"]): c["carry"] for c in rows}


def read_log(run_dir) -> list[dict]:
    """The accepted steps of a coupled run's log, in step order (``RUN/steps.jsonl``; of two
    lines for one step, written before and after a resume, the later one).

    Raises:
        LogCorrupt: a line before the last that is no row (not JSON, or without ``step``).
    """
    rows = {}
    for r in read_steps(run_dir):
        rows[r["step"]] = r
    return [rows[k] for k in sorted(rows)]


def state_of(row) -> State:
    return State(**{k: jnp.asarray(row[k], dtype=float) for k in LEAVES})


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


# ---------------------------------------------------------------------------------------------
# what a resume must agree on


def oracle_identity(oracle) -> dict:
    """What the client knows of an oracle (module docstring): an ``identity()`` of its own if
    it has one, else its type and its server's handshake (backend, capabilities)."""
    own = getattr(oracle, "identity", None)
    if callable(own):
        return {"type": f"{type(oracle).__module__}.{type(oracle).__qualname__}", **own()}
    out = {"type": f"{type(oracle).__module__}.{type(oracle).__qualname__}"}
    hello = getattr(getattr(oracle, "client", None), "hello", None)
    if isinstance(hello, dict):
        out.update({k: hello.get(k) for k in ("protocol", "version", "backend", "stateless",
                                              "jacobian")})
    for k in ("config", "prefetch_jacobian", "jacobian_wrt"):
        if hasattr(oracle, k):
            out[k] = getattr(oracle, k)
    return out


def coupled_settings(coupling, history, x0) -> dict:
    """The readable part of a coupled run's settings (named in a refusal)."""
    import hashlib

    n_hist = 0 if history is None else int(history.r_I.shape[0])
    h = hashlib.sha256()
    for a in jax.tree.leaves(history) if history is not None else []:
        h.update(np.ascontiguousarray(np.asarray(a, float)).tobytes())
    cp = coupling
    return {"k": cp.k, "order": cp.order, "freeze": cp.freeze,
            "n_jets": 0 if cp.jets is None else int(cp.jets.n), "n_hist": n_hist,
            "history_sha256": h.hexdigest() if n_hist else None,
            "x0": {k: np.asarray(getattr(x0, k), float).tolist() for k in LEAVES}}


def run_fingerprint(model, oracle, x0, *, dt, n_steps, t0, scheme, t_final, stop_alt_m,
                    coupling, history) -> dict:
    """The run's :func:`~sixdof_jax._fingerprint.fingerprint` (module docstring)."""
    integ = {"dt": float(dt), "n_steps": int(n_steps), "t0": float(t0), "scheme": scheme,
             "t_final": None if t_final is None else float(t_final),
             "stop_alt_m": None if stop_alt_m is None else float(stop_alt_m)}
    cpl = None if coupling is None else {"coupling": coupling, "history": history}
    return fingerprint({"model": model, "x0": x0, "integration": integ, "coupling": cpl,
                        "oracle": oracle_identity(oracle)})


def _differs(key, was, now) -> str:
    if key == "coupled" and (was is None or now is None):
        return ("the logged run was a coupled-driver run (coupling=/history=), this one is not"
                if now is None else "the logged run was not a coupled-driver run, this one is")
    if isinstance(was, dict) and isinstance(now, dict):
        sub = sorted(k for k in set(was) | set(now) if was.get(k) != now.get(k))
        return f"{key}: {', '.join(sub)} differ"
    return f"{key} was {was!r}, now {now!r}"


def check_resume(run_dir, saved: dict, settings: dict) -> None:
    """Refuse (ValueError, one line) a resume whose settings or fingerprint differ."""
    diff = {k: (saved.get(k), settings[k]) for k in SETTINGS if saved.get(k) != settings[k]}
    if diff:
        raise ValueError(f"cannot resume {str(run_dir)!r} with other settings: "
                         + ", ".join(_differs(k, a, b) for k, (a, b) in diff.items()))
    parts = differing(saved.get("fingerprint"), settings["fingerprint"])
    if parts:
        raise ValueError(f"cannot resume {str(run_dir)!r}: it logs another run; this one "
                         f"differs in " + "; ".join(_PART_WORDS.get(p, p) for p in parts)
                         + f" (fingerprint in {RUN_FILE}); resume with the same case and "
                           f"oracle, or start in a new directory")


def replay_error(x, t, row) -> tuple[float, float, str]:
    """``(absolute, relative, leaf)`` of the largest difference of a replayed state ``x`` at
    time ``t`` from its logged ``row`` (relative to ``max(1, max |logged leaf|)``; NaN where
    both are NaN counts as equal)."""
    worst = (0.0, 0.0, "")
    for f, a, b in [(f, getattr(x, f), row[f]) for f in LEAVES] + [("t", t, row["t"])]:
        a, b = np.asarray(a, float), np.asarray(b, float)
        d = np.where(np.isnan(a) & np.isnan(b), 0.0, np.abs(a - b))
        ad = float(np.max(d)) if d.size else 0.0
        scale = max(1.0, float(np.nanmax(np.abs(b)))) if np.any(np.isfinite(b)) else 1.0
        rel = ad / scale
        if not rel <= worst[1]:
            worst = (ad, rel, f)
    return worst


def check_replay(run_dir, step, x, t, row, rtol=REPLAY_RTOL) -> float:
    """The absolute difference of a replayed step from its row; :class:`ReplayMismatch` when the
    relative one exceeds ``rtol`` (module docstring)."""
    ad, rel, leaf = replay_error(x, t, row)
    if not rel <= rtol:
        raise ReplayMismatch(
            f"cannot resume {str(run_dir)!r}: the replay of step {step} differs from the log "
            f"by {ad:.6g} in {leaf} ({rel:.3g} of its scale, tolerance {rtol:g}): the log was "
            f"edited or the oracle does not reproduce it; the log is left as it was")
    return ad


def load_run_json(run_dir):
    """``run.json`` as a dict, or None when it is missing or unreadable (and the reason)."""
    try:
        saved = json.loads((Path(run_dir) / RUN_FILE).read_text())
    except (OSError, ValueError, UnicodeDecodeError) as e:
        return None, e
    if not isinstance(saved, dict):
        return None, ValueError("not a JSON object")
    return saved, None
