"""The record of an oracle's failures: :class:`OracleError` and the per-Callback log.

Each :class:`~sixdof_jax.aero.callback.Callback` owns one :class:`OracleErrorLog`. The host side
of the callback bridge writes to it when its oracle raises or replies badly; nothing is kept in
a module-level registry. The log is a static field of the Callback's pytree, compared by
identity, so that a compiled program writes to the log of the Callback it was traced for (an
equal-but-different log would let JAX reuse another Callback's program and its log).

Who shares a log:

* a Callback and its copies (pytree flatten/unflatten inside ``jit``/``vmap``,
  ``dataclasses.replace``, ``Model.replace`` of one of its fields) share it: they are the same
  model with other settings;
* a fresh ``Callback(oracle)`` on the same oracle object starts with a fresh, empty log (and,
  because the log is part of the compiled program's key, compiles its own program: reuse the
  Callback, not only the oracle, to reuse a compiled program);
* ``Callback(oracle, error_log=log)`` shares a log on purpose.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

__all__ = ["OracleError", "OracleErrorLog", "OracleTimeout", "MAX_ERRORS"]

#: records kept per log: the first failure matters, later ones are usually its echo
MAX_ERRORS = 32


class OracleError(NamedTuple):
    """One failure of an oracle call, as the bridge caught it."""

    step: int  #: the step index of the request (the oracle's own numbering: step_offset added)
    t: float  #: its time [s]
    type: str  #: exception class name
    message: str

    def __str__(self) -> str:
        return (f"oracle failed at step {self.step} (t = {self.t:.6g} s): "
                f"{self.type}: {self.message}")


class OracleTimeout(TimeoutError):
    """An oracle call that did not answer within its Callback's ``timeout_s``."""


class OracleErrorLog:
    """A thread-safe, bounded list of :class:`OracleError`, oldest first.

    Thread-safe because JAX may run host callbacks from its own threads (and a ``vmap`` or a
    thread pool may run several propagations at once). Hashed and compared by identity.
    """

    def __init__(self, max_errors: int = MAX_ERRORS):
        self.max_errors = int(max_errors)
        self._errors: list[OracleError] = []
        self._lock = threading.Lock()

    def record(self, oracle, step, t, exc: BaseException, context: str = "") -> None:
        """Keep the failure ``exc`` of ``oracle`` at step index ``step`` and time ``t`` [s].

        ``context``, when given, starts the message (what the bridge was asking for, e.g. the
        Jacobian). The step is offset by the oracle's ``step_offset`` (a chunked coupled run
        counts each chunk's steps from 0; the record gives the oracle's own numbering). Past
        ``max_errors`` records, later failures are dropped.
        """
        step = int(step) + int(getattr(oracle, "step_offset", 0) or 0)
        msg = f"{context}: {exc}" if context else str(exc)
        err = OracleError(step, float(t), type(exc).__name__, msg)
        with self._lock:
            if len(self._errors) < self.max_errors:
                self._errors.append(err)

    def errors(self) -> list[OracleError]:
        """A copy of the records, oldest first."""
        with self._lock:
            return list(self._errors)

    def clear(self) -> None:
        """Forget every record."""
        with self._lock:
            self._errors.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._errors)

    # a lock cannot be pickled or deep-copied: a copy gets its own lock and the records
    def __getstate__(self):
        return {"max_errors": self.max_errors, "errors": self.errors()}

    def __setstate__(self, state):
        self.__init__(state["max_errors"])
        self._errors.extend(state["errors"])
