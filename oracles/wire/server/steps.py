"""One session's backend and its step semantics (docs/wire.md, "Step semantics").

A stateful backend is advanced once per step index. A step is atomic: once ``evaluate`` has
returned, the backend has advanced, so its answer is recorded as the step's answer *before*
anything else can fail (the Jacobian, the reply's checks); a retry of the step gets the
recorded answer (or the recorded error), never a second advance.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from ...interface import FLIGHT_CONDITION_FIELDS, STATUS_NAMES, OracleReply, OracleRequest
from .. import protocol as P
from ..faults import InjectRawReply

__all__ = ["Session", "jsonable"]


def jsonable(obj, depth=0):
    """``obj`` made of JSON types only, bounded in depth and size (diagnostics, init info)."""
    if depth > 4:
        return str(obj)[:200]
    if isinstance(obj, dict):
        return {str(k)[:64]: jsonable(v, depth + 1) for k, v in list(obj.items())[:64]}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, depth + 1) for v in list(obj)[:256]]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist(), depth)
    return str(obj)[:200]


def _status(v) -> int:
    """A backend's status as 0, 1 or 2 (an integral number; anything else is the backend's
    error, not a step)."""
    a = np.asarray(v) if not isinstance(v, (bool, np.bool_)) else None
    if a is None or a.shape != () or a.dtype.kind not in "iuf" or float(a) not in (0, 1, 2):
        raise ValueError(f"backend answered status {v!r}; a status is one of 0, 1, 2 "
                         f"({', '.join(STATUS_NAMES)})")
    return int(a)


class Session:
    """One client's backend, its run key (the checkpoints' namespace) and its step
    bookkeeping: ``last``, the last answered step, and ``cache``, the answered steps."""

    def __init__(self, backend, first_step: int, cache_size: int, run: str, on_evaluate=None):
        self.backend = backend
        self._on_evaluate = on_evaluate or (lambda: None)
        self.stateless = bool(getattr(backend, "stateless", False))
        self.first = first_step
        self.run = run
        self.last = None
        self.cache: OrderedDict[int, dict] = OrderedDict()
        self.cache_size = cache_size

    # -- the backend's calls ------------------------------------------------------------------

    def _has_jacobian(self) -> bool:
        return callable(getattr(self.backend, "jacobian", None))

    def _evaluate(self, req: OracleRequest):
        try:
            reply = self.backend.evaluate(req)
        except InjectRawReply:
            raise
        except Exception as e:  # noqa: BLE001 - the backend's failure, reported to the client
            raise P.ProtocolError("backend", f"backend failed at step {req.step}: "
                                             f"{type(e).__name__}: {e}") from None
        self._on_evaluate()
        return reply

    @staticmethod
    def _reply(req: OracleRequest, reply) -> dict:
        try:
            if not isinstance(reply, OracleReply):
                reply = OracleReply(*reply) if isinstance(reply, tuple) else OracleReply(C=reply)
            C = np.asarray(reply.C, dtype=float).reshape(-1)
            if C.shape != (6,):
                raise ValueError(f"backend returned coefficients of shape {C.shape}; "
                                 "expected (6,)")
            return {"type": "step", "step": req.step, "C": C.tolist(),
                    "status": _status(reply.status),
                    "diagnostics": jsonable(reply.diagnostics or {})}
        except Exception as e:  # noqa: BLE001
            raise P.ProtocolError("backend", f"backend answer at step {req.step} refused: "
                                             f"{type(e).__name__}: {e}") from None

    def _jacobian(self, req):
        if not self._has_jacobian():
            raise P.ProtocolError("jacobian", "this backend supplies no jacobian")
        try:
            J = np.asarray(self.backend.jacobian(req), dtype=float)
        except Exception as e:  # noqa: BLE001
            raise P.ProtocolError("backend", f"backend jacobian failed at step {req.step}: "
                                             f"{type(e).__name__}: {e}") from None
        if J.shape != (6, len(FLIGHT_CONDITION_FIELDS)):
            raise P.ProtocolError("backend", f"backend jacobian has shape {J.shape}; "
                                             "expected (6, 12)")
        return J.tolist()

    # -- the step verb ------------------------------------------------------------------------

    def step(self, req: OracleRequest, want_J: bool) -> dict:
        """The reply to step ``req.step`` (docs/wire.md, "Step semantics").

        Raises:
            ProtocolError: out of order, a mismatching repeat, a backend failure.
        """
        if want_J and not self._has_jacobian():  # refused before any advance
            raise P.ProtocolError("jacobian", "this backend supplies no jacobian")
        if self.stateless:
            out = self._reply(req, self._evaluate(req))
            if want_J:
                out["J"] = self._jacobian(req)
            return out
        k = req.step
        if k in self.cache:
            return self._repeat(req, want_J)
        expected = self.first if self.last is None else self.last + 1
        if k != expected:
            raise P.ProtocolError("order", f"step {k} out of order: expected step {expected} "
                                           "or a repeat of an answered step")
        raw = self._evaluate(req)  # a raise: no advance (the backend's contract)
        # the backend has advanced: whatever follows, k is answered
        entry = {"fc": list(req.fc), "t": req.t}
        self.last, self.cache[k] = k, entry
        while len(self.cache) > self.cache_size:
            self.cache.popitem(last=False)
        try:
            entry["reply"] = self._reply(req, raw)
        except P.ProtocolError as e:
            entry["error"] = [e.code, str(e)]
            raise
        if want_J:
            entry["reply"]["J"] = self._jacobian(req)  # a failure: C stays recorded
        return dict(entry["reply"], cached=False)

    def _repeat(self, req: OracleRequest, want_J: bool) -> dict:
        k, entry = req.step, self.cache[req.step]
        if not np.allclose(entry["fc"], list(req.fc), rtol=1e-9, atol=0.0) or \
                not math.isclose(entry["t"], req.t, rel_tol=1e-12, abs_tol=1e-15):
            raise P.ProtocolError("mismatch", f"step {k} repeated with another state than the "
                                              "one answered (a stateful backend serves one "
                                              "trajectory)")
        if "error" in entry:
            code, message = entry["error"]
            raise P.ProtocolError(code, f"{message} (the step's recorded answer: the backend "
                                        "advanced once and is not asked again)")
        reply = dict(entry["reply"], cached=True)
        if want_J and "J" not in reply:
            if k != self.last:
                raise P.ProtocolError("jacobian", f"jacobian of step {k} asked after the "
                                                  f"backend moved on to step {self.last}")
            entry["reply"]["J"] = reply["J"] = self._jacobian(req)
        return reply

    def close(self, log) -> None:
        """The backend's ``close()``, if it has one (a failure is logged)."""
        close = getattr(self.backend, "close", None)
        try:
            if callable(close):
                close()
        except Exception as e:  # noqa: BLE001
            log(f"sixdof-wire: backend close failed: {e}")
