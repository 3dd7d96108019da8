"""A stateful test backend that behaves like a time-accurate CFD solver (numpy only).

Its loads lag the quasi-steady surrogate with a flow-history time constant ``tau_s``:
``C_n = C_{n-1} + w_n (C_qs(fc_n) - C_{n-1})``, ``w_n = 1 - exp(-(t_n - t_{n-1}) / tau_s)``, the
exact step response of ``dC/dt = (C_qs - C) / tau`` for a condition held over the step; the first
step starts from the steady flow, ``C_0 = C_qs(fc_0)``. It counts its advances, writes and reads
its flow state as a checkpoint, and can be told to fail at a given step (fault injection for the
socket tests: ``crash``, ``hang``, ``nan``, ``garbage``, ``raise``).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from .interface import STATUS_OK, OracleReply, OracleRequest
from .jacobian import central_difference_jacobian
from .wire.faults import InjectRawReply

__all__ = ["LaggingOracle", "FAIL_MODES"]

FAIL_MODES = ("crash", "hang", "nan", "garbage", "raise")


class LaggingOracle:
    """The ANF/SIAD surrogate seen through a first-order flow lag (a stand-in for CFD).

    Arguments:
        base: the surrogate, ``"anf"`` or ``"siad"``.
        tau_s: flow-history time constant [s], > 0.
        fail_at_step: the step index at which to fail (``None``: never).
        fail_mode: one of :data:`FAIL_MODES`: ``crash`` ends the process (``os._exit(70)``, as a
            solver that segfaults; serve it in its own process), ``hang`` sleeps ``hang_s``,
            ``nan`` answers NaN loads, ``garbage`` makes the server send bytes that are no
            frame, ``raise`` raises ``RuntimeError`` (a solver error the server reports).
        hang_s: how long ``hang`` sleeps [s].

    Attributes:
        n_advances: how many times the flow was advanced (never reset by ``restore``).
    """

    stateless = False
    jacobian_wrt = ("fc",)

    def __init__(self, base: str = "anf", tau_s: float = 2e-3, fail_at_step=None,
                 fail_mode: str = "crash", hang_s: float = 3600.0):
        from .surrogate_oracle import SurrogateOracle

        if not (isinstance(tau_s, (int, float)) and tau_s > 0 and math.isfinite(tau_s)):
            raise ValueError(f"tau_s must be a finite number > 0, got {tau_s!r}")
        if fail_mode not in FAIL_MODES:
            raise ValueError(f"fail_mode={fail_mode!r} is not one of {FAIL_MODES}")
        self.base = SurrogateOracle(base)
        self.tau_s = float(tau_s)
        self.fail_at_step = None if fail_at_step is None else int(fail_at_step)
        self.fail_mode = fail_mode
        self.hang_s = float(hang_s)
        self.n_advances = 0
        self.C = None  # the flow state: the lagged coefficients and their time
        self.t = None
        self._w = 1.0

    def _maybe_fail(self, step: int):
        if self.fail_at_step is None or step != self.fail_at_step:
            return None
        if self.fail_mode == "crash":
            os._exit(70)
        if self.fail_mode == "hang":
            time.sleep(self.hang_s)
        if self.fail_mode == "raise":
            raise RuntimeError(f"lagging backend: injected solver failure at step {step}")
        if self.fail_mode == "garbage":
            raise InjectRawReply(b"\x00\x00\x00\x0cnot json at all" + bytes(range(7)))
        return self.fail_mode

    def evaluate(self, request: OracleRequest) -> OracleReply:
        """Advance the flow to ``request.t`` under ``request.fc`` and return its loads."""
        mode = self._maybe_fail(int(request.step))
        qs = self.base.evaluate(request)
        C_qs = np.asarray(qs.C, dtype=float)
        if self.C is None:
            self.C, self._w = C_qs.copy(), 1.0
        else:
            self._w = -math.expm1(-(float(request.t) - self.t) / self.tau_s)
            self.C = self.C + self._w * (C_qs - self.C)
        self.t = float(request.t)
        self.n_advances += 1
        C = np.full(6, np.nan) if mode == "nan" else self.C.copy()
        return OracleReply(C=C, status=int(qs.status) if mode is None else STATUS_OK,
                           diagnostics={"advances": self.n_advances,
                                        "lag": float(np.max(np.abs(C_qs - self.C)))})

    def jacobian(self, request: OracleRequest) -> np.ndarray:
        """``dC_n/dfc_n = w_n dC_qs/dfc`` at the step just answered (the flow memory C_{n-1} is
        the solver's state, not an input)."""
        x0 = np.asarray(request.fc, dtype=float)

        def f(x):
            return np.asarray(self.base.evaluate(request._replace(fc=type(request.fc)(*x))).C)

        return self._w * central_difference_jacobian(f, x0, 1e-6)

    def checkpoint(self, path: Path) -> None:
        """Write the flow state to ``path/flow.json`` (``path`` is an empty directory)."""
        state = {"C": None if self.C is None else [float(c) for c in self.C], "t": self.t,
                 "w": self._w, "tau_s": self.tau_s}
        with open(Path(path) / "flow.json", "w") as fh:
            json.dump(state, fh)
            fh.flush()
            os.fsync(fh.fileno())

    def restore(self, path: Path) -> None:
        """Read the flow state written by :meth:`checkpoint`."""
        with open(Path(path) / "flow.json") as fh:
            state = json.load(fh)
        self.C = None if state["C"] is None else np.asarray(state["C"], dtype=float)
        self.t, self._w = state["t"], state["w"]

    def close(self) -> None:
        """Nothing to release."""

    def __repr__(self) -> str:
        return f"LaggingOracle({self.base.name!r}, tau_s={self.tau_s})"
