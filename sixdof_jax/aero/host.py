"""The host side of the callback bridge (:mod:`sixdof_jax.aero.callback`), in numpy: the one
packed argument of each call unpacked into a request, a reply checked and flattened to
``[C (6), status]``, the batched arguments as rows, and each oracle call under an optional
timeout (a daemon thread).

The packed argument (:class:`Layout`): one float64 vector per call (its batch dimensions
first), ``[fc (12), t, step, dt, pose leaves flattened in the order of the pose]``; the step
index travels as a double (exact below 2**53). One argument because each argument of a
``jax.pure_callback`` costs a ``device_put`` on the way out (docs/speed.md, "The callback
bridge").
"""

from __future__ import annotations

import math
import threading

import numpy as np

from oracles.interface import (FLIGHT_CONDITION_FIELDS, STATUS_FAILED, FlightCondition,
                               OracleReply, OracleRequest)

from sixdof_jax.aero.errors import OracleTimeout

_N_FC = len(FLIGHT_CONDITION_FIELDS)
_T, _STEP, _DT = _N_FC, _N_FC + 1, _N_FC + 2  # where t, step and dt sit in a packed row
_N_HEAD = _N_FC + 3
_STATUSES = (0, 1, 2)  # 0 ok, 1 out of range, 2 failed


class Layout:
    """Where each input sits in a packed row: ``fc`` (12), ``t``, ``step``, ``dt``, then each
    pose leaf (``pose_shapes``: name -> shape, in the pose's order) flattened."""

    def __init__(self, pose_shapes: dict):
        self.pose_shapes = {k: tuple(s) for k, s in pose_shapes.items()}
        self.slices, o = {}, _N_HEAD
        for k, s in self.pose_shapes.items():
            n = math.prod(s)
            self.slices[k] = (o, o + n, s)
            o += n
        self.size = o

    def request(self, row: np.ndarray) -> OracleRequest:
        """The request of one packed row (shape (size,)): one conversion to Python floats."""
        v = row.tolist()
        pose = ({k: row[a:b].reshape(s) for k, (a, b, s) in self.slices.items()}
                if self.slices else None)
        return OracleRequest(t=v[_T], step=int(v[_STEP]), dt=v[_DT],
                             fc=FlightCondition._make(v[:_N_FC]), pose=pose)

    def where(self, row) -> tuple[int, float]:
        """(step, t) of a packed row (shape (size,)), for the error log."""
        return int(row[_STEP]), float(row[_T])

    def unpack(self, row: np.ndarray):
        """``(fc_vec, t, step, dt, pose)`` of one packed row, as numpy values."""
        pose = {k: row[a:b].reshape(s) for k, (a, b, s) in self.slices.items()}
        return row[:_N_FC], row[_T], np.int64(row[_STEP]), row[_DT], pose

    def batch_request(self, rows: np.ndarray) -> OracleRequest:
        """The array-valued request of packed rows of shape (B, size): fields of shape (B,)."""
        pose = {k: rows[:, a:b].reshape((rows.shape[0],) + s)
                for k, (a, b, s) in self.slices.items()}
        return OracleRequest(t=rows[:, _T], step=rows[:, _STEP].astype(int), dt=rows[:, _DT],
                             fc=FlightCondition(*rows[:, :_N_FC].T), pose=pose or None)


def _request(fc_vec, t, step, dt, pose) -> OracleRequest:
    fc = FlightCondition(*np.asarray(fc_vec, dtype=float).tolist())
    pose = {k: np.asarray(v) for k, v in pose.items()} or None
    return OracleRequest(t=float(t), step=int(step), dt=float(dt), fc=fc, pose=pose)


def _reply_one(reply) -> np.ndarray:
    """``[C (6), status]`` of one reply, checked (the bridge's per-call path)."""
    if type(reply) is not OracleReply:
        reply = OracleReply(*reply) if isinstance(reply, tuple) else OracleReply(C=reply)
    C = reply.C
    if type(C) is not np.ndarray or C.dtype != np.float64:
        C = np.asarray(C, dtype=float)
    if C.size != 6:
        raise ValueError(f"oracle returned coefficients of shape {C.shape}; expected (6,)")
    status = reply.status
    if type(status) is not int:
        s = np.asarray(status, dtype=float)
        if s.shape != ():
            raise ValueError(f"oracle returned a status of shape {s.shape}; expected ()")
        status = float(s)
    if status not in _STATUSES:
        raise ValueError(f"oracle returned status {reply.status!r}; a status is 0 (ok), "
                         "1 (out of range) or 2 (failed)")
    c = C.reshape(6).tolist()
    if status != STATUS_FAILED and not all(map(math.isfinite, c)):
        raise ValueError("oracle returned non-finite coefficients with a status other than "
                         "failed")
    c.append(status)
    return np.array(c, dtype=float)


def _reply_vector(reply, n=None) -> np.ndarray:
    """``[C (6), status]``, or (n, 7) for a batched reply whose ``C`` is (6, n)."""
    if n is None:
        return _reply_one(reply)
    if not isinstance(reply, OracleReply):
        reply = OracleReply(*reply) if isinstance(reply, tuple) else OracleReply(C=reply)
    C = np.asarray(reply.C, dtype=float)
    status = np.asarray(reply.status, dtype=float)
    if C.shape != (6, n):
        raise ValueError(f"batched oracle returned coefficients of shape {C.shape}; "
                         f"expected (6, {n}) (one row per coefficient)")
    out = np.concatenate([C.T, np.broadcast_to(status, (n,))[:, None]], axis=1)
    if not np.all(np.isin(out[..., 6], _STATUSES)):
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
