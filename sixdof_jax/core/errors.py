"""The error a run raises when asked to (``propagate(..., throw=True)``)."""

from __future__ import annotations

import numpy as np

from sixdof_jax.core.events import Event

__all__ = ["PropagationError"]


class PropagationError(RuntimeError):
    """A run that ended early: a non-finite state or a failed oracle.

    Attributes:
        trajectory: the trajectory up to the event (every accepted step is in it), or None
            when raised from inside a compiled program (``throw=True`` under ``jit``).
        event: the :class:`~sixdof_jax.core.events.Event` that ended it.
        oracle_errors: the oracle failures recorded during the run (a tuple of
            :class:`~sixdof_jax.aero.errors.OracleError`), the first of which is in the message.
    """

    def __init__(self, trajectory=None, *, event: Event | None = None):
        self.trajectory = trajectory
        self.oracle_errors = () if trajectory is None else tuple(trajectory.oracle_errors)
        if event is None:
            event = trajectory.event if trajectory.status.ndim == 0 else _first_early(
                trajectory.status)
        self.event = Event.of(event)
        text = f"the run ended early: {self.event.label} ({self.event.message})"
        if trajectory is not None and trajectory.status.ndim == 0:
            text += f" at t = {float(trajectory.t_event):.6g} s after " \
                    f"{int(trajectory.n_steps)} steps"
        elif trajectory is not None:  # a batch: which members
            codes = np.ravel(np.asarray(trajectory.status))
            early = [i for i, c in enumerate(codes) if not Event(int(c)).ok]
            shown = ", ".join(map(str, early[:10])) + (", ..." if len(early) > 10 else "")
            text += f" in {len(early)} of {codes.size} members (index {shown})"
        if self.oracle_errors:
            text += f"; {self.oracle_errors[0]}"
        super().__init__(text)


def _first_early(status) -> Event:
    return min(Event(int(c)) for c in np.unique(np.asarray(status)) if not Event(int(c)).ok)
