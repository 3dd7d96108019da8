"""The events that end a run, as data: a code in ``Trajectory.status``, a name and a message.

A run inside ``jit`` cannot raise; it ends on an event and reports it (failure as data, in
the manner of diffrax's ``RESULTS``). :func:`is_ok` says whether the event is a normal end
of a run (the trajectory is complete as asked) or an early end that the user must look at.
"""

from __future__ import annotations

__all__ = [
    "COMPLETED", "GROUND_IMPACT", "FINAL_TIME", "NONFINITE", "ORACLE_FAILED",
    "EVENTS", "OK_EVENTS", "MESSAGES", "is_ok", "message", "any_ground_impact",
]

#: event codes reported in ``Trajectory.status``
COMPLETED, GROUND_IMPACT, FINAL_TIME, NONFINITE, ORACLE_FAILED = range(5)

#: event names, indexed by code
EVENTS = ("completed", "ground_impact", "final_time", "nonfinite_state", "oracle_failed")

#: the events that end a run normally
OK_EVENTS = ("completed", "ground_impact", "final_time")

MESSAGES = {
    "completed": "ran all n_steps steps",
    "ground_impact": "the vehicle reached the stop altitude (ground impact)",
    "final_time": "reached t_final",
    "nonfinite_state": "the state became non-finite (NaN or inf); the last finite state is kept",
    "oracle_failed": "the aero oracle reported a failure; the steps before it are kept",
}


def _name(event) -> str:
    if isinstance(event, str):
        if event not in EVENTS:
            raise ValueError(f"unknown event {event!r}; events: {', '.join(EVENTS)}")
        return event
    code = int(event)
    if not 0 <= code < len(EVENTS):
        raise ValueError(f"unknown event code {code}; codes 0..{len(EVENTS) - 1}")
    return EVENTS[code]


def is_ok(event) -> bool:
    """True for an event (code or name) that ends a run normally (:data:`OK_EVENTS`)."""
    return _name(event) in OK_EVENTS


def message(event) -> str:
    """What an event (code or name) means, in words."""
    return MESSAGES[_name(event)]


def any_ground_impact(status) -> bool:
    """Whether a concrete status (one run's, or a batch's array) holds a ground impact: read
    back from the device, so it waits for the run."""
    import numpy as np

    return bool(np.any(np.asarray(status) == GROUND_IMPACT))
