"""The host side of the callback bridge (:mod:`sixdof_jax.aero.callback`), in numpy: a request
from the flat arguments, a reply checked and flattened to ``[C (6), status]``, the batched
arguments as rows, and each oracle call under an optional timeout (a daemon thread)."""

from __future__ import annotations

import math
import threading

import numpy as np

from oracles.interface import (FLIGHT_CONDITION_FIELDS, STATUS_FAILED, FlightCondition,
                               OracleReply, OracleRequest)

from sixdof_jax.aero.errors import OracleTimeout

_N_FC = len(FLIGHT_CONDITION_FIELDS)



def _request(fc_vec, t, step, dt, pose) -> OracleRequest:
    fc = FlightCondition(*np.asarray(fc_vec, dtype=float).tolist())
    pose = {k: np.asarray(v) for k, v in pose.items()} or None
    return OracleRequest(t=np.asarray(t).item(), step=int(np.asarray(step).item()),
                         dt=np.asarray(dt).item(), fc=fc, pose=pose)


def _reply_vector(reply, n=None) -> np.ndarray:
    """``[C (6), status]``, or (n, 7) for a batched reply whose ``C`` is (6, n)."""
    if not isinstance(reply, OracleReply):
        reply = OracleReply(*reply) if isinstance(reply, tuple) else OracleReply(C=reply)
    C = np.asarray(reply.C, dtype=float)
    status = np.asarray(reply.status, dtype=float)
    if n is None:
        C = C.reshape(-1)
        if C.shape != (6,):
            raise ValueError(f"oracle returned coefficients of shape {C.shape}; expected (6,)")
        if status.shape != ():
            raise ValueError(f"oracle returned a status of shape {status.shape}; expected ()")
        out = np.concatenate([C, [float(status)]])
    else:
        if C.shape != (6, n):
            raise ValueError(f"batched oracle returned coefficients of shape {C.shape}; "
                             f"expected (6, {n}) (one row per coefficient)")
        out = np.concatenate([C.T, np.broadcast_to(status, (n,))[:, None]], axis=1)
    if not np.all(np.isin(out[..., 6], (0.0, 1.0, 2.0))):  # 0 ok, 1 out of range, 2 failed
        raise ValueError(f"oracle returned status {reply.status!r}; a status is 0 (ok), "
                         "1 (out of range) or 2 (failed)")
    if not np.all(np.isfinite(out[..., :6])[out[..., 6] != STATUS_FAILED]):
        raise ValueError("oracle returned non-finite coefficients with a status other than "
                         "failed")
    return out


def _failed(shape=()) -> np.ndarray:
    out = np.full(shape + (7,), np.nan)
    out[..., 6] = STATUS_FAILED
    return out


class _Calls:
    """The oracle's calls, each under a timeout (``None``: called directly)."""

    def __init__(self, timeout_s):
        self.timeout_s = timeout_s
        self._hung = None  # the thread of a call that timed out, while it still runs
        self._lock = threading.Lock()

    def __call__(self, fn, *args):
        if self.timeout_s is None:
            return fn(*args)
        with self._lock:
            if self._hung is not None and self._hung.is_alive():
                raise OracleTimeout(
                    f"not called: an earlier call that did not answer within "
                    f"{self.timeout_s:g} s is still running")
        box = {}

        def target():
            try:
                box["value"] = fn(*args)
            except BaseException as e:  # noqa: BLE001 - handed to the waiting caller
                box["error"] = e

        th = threading.Thread(target=target, name="sixdof-oracle-call", daemon=True)
        th.start()
        th.join(self.timeout_s)
        if th.is_alive():
            with self._lock:
                self._hung = th
            raise OracleTimeout(f"the oracle did not answer within {self.timeout_s:g} s "
                                f"(timeout_s; the call is left running in a daemon thread)")
        if "error" in box:
            raise box["error"]
        return box["value"]


def _batch_shape(fc_vec, t, step, dt, pose, pose_shapes):
    shapes = [np.shape(fc_vec)[:-1], np.shape(t), np.shape(step), np.shape(dt)]
    shapes += [np.shape(v)[: np.ndim(v) - len(pose_shapes[k])] for k, v in pose.items()]
    return np.broadcast_shapes(*shapes)


def _rows(fc_vec, t, step, dt, pose, pose_shapes, bshape):
    """The batched arguments broadcast to ``bshape`` and flattened to (B, ...)."""
    n = math.prod(bshape)
    fc = np.broadcast_to(np.asarray(fc_vec, float), bshape + (_N_FC,)).reshape(n, _N_FC)
    t, step, dt = (np.broadcast_to(np.asarray(a), bshape).reshape(n) for a in (t, step, dt))
    pose = {k: np.broadcast_to(np.asarray(v), bshape + pose_shapes[k])
            .reshape((n,) + pose_shapes[k]) for k, v in pose.items()}
    return n, fc, t, step, dt, pose
