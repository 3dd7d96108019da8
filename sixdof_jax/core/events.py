"""The events that end a run: :class:`Event`, an ``IntEnum`` whose members carry their meaning.

A run inside ``jit`` cannot raise; it ends on an event and reports it in
``Trajectory.status`` (failure as data, in the manner of diffrax's ``RESULTS``). ``Event(code)``
turns a concrete status back into its member (which also equals its label, e.g.
``traj.event == "ground_impact"``); :attr:`Event.ok` says whether the event is a
normal end of a run (the trajectory is complete as asked) or an early end that the user must
look at, and :attr:`Event.message` says it in words. ``propagate(..., throw=True)`` raises a
:class:`~sixdof_jax.core.errors.PropagationError` for the early ones.
"""

from __future__ import annotations

import enum

import numpy as np

__all__ = ["Event", "COMPLETED", "GROUND_IMPACT", "FINAL_TIME", "NONFINITE", "ORACLE_FAILED",
           "EVENTS", "OK_EVENTS", "is_ok", "message", "any_ground_impact"]


class Event(enum.IntEnum):
    """Why a run ended (the value is the code stored in ``Trajectory.status``)."""

    COMPLETED = 0
    GROUND_IMPACT = 1
    FINAL_TIME = 2
    NONFINITE = 3
    ORACLE_FAILED = 4

    def __eq__(self, other):
        # a member also equals its label: ``traj.event == "ground_impact"`` reads as written.
        # Its hash stays the code's, so as a dict key or in a set it is the int, not the
        # label: key by member or code (``{Event.GROUND_IMPACT: ...}``), never by label.
        if isinstance(other, str):
            return self.label == other
        return int.__eq__(self, other)

    __hash__ = int.__hash__

    def __str__(self) -> str:  # print(traj.event) shows the label, not the code
        return self.label

    def __format__(self, spec: str) -> str:
        # f"{e}" and f"{e:<15}" format the label; an integer presentation (f"{e:d}") the code
        if spec[-1:] in tuple("bcdoxXn"):
            return int.__format__(int(self), spec)
        return format(self.label, spec)

    @property
    def label(self) -> str:
        """The event's name as written in outputs (``summary.json``, the CSV's logs)."""
        return _LABELS[self]

    @property
    def ok(self) -> bool:
        """True for a normal end: completed, final time or ground impact."""
        return self in (Event.COMPLETED, Event.GROUND_IMPACT, Event.FINAL_TIME)

    @property
    def message(self) -> str:
        """The event in words."""
        return _MESSAGES[self]

    @classmethod
    def of(cls, event) -> "Event":
        """The member for a code (an integer, or a concrete 0-d array of one) or a label.

        Raises:
            ValueError: naming the unknown code or label and the accepted ones, or a code
                that is not an integer (``1.5``, ``True``).
            TypeError: an array of more than one element or of shape (1,) (a batch).
        """
        if isinstance(event, str):
            for e in cls:
                if e.label == event:
                    return e
            raise ValueError(f"unknown event {event!r}; events: {', '.join(EVENTS)}")
        shape = np.shape(event)
        if shape != ():  # a batch's status array, or a (1,) slice of one
            raise TypeError(f"Event.of takes one event (an int code, a 0-d array or a "
                            f"label), got an array of shape {shape}: read a batch's "
                            f"statuses member by member")
        value = np.asarray(event)
        if not (np.issubdtype(value.dtype, np.integer) or (
                np.issubdtype(value.dtype, np.floating) and float(value).is_integer())):
            raise ValueError(f"an event code is an integer 0..{len(cls) - 1}, got {event!r}")
        code = int(value)
        if not 0 <= code < len(cls):
            raise ValueError(f"unknown event code {code}; codes 0..{len(cls) - 1}")
        return cls(code)


_LABELS = {Event.COMPLETED: "completed", Event.GROUND_IMPACT: "ground_impact",
           Event.FINAL_TIME: "final_time", Event.NONFINITE: "nonfinite_state",
           Event.ORACLE_FAILED: "oracle_failed"}
_MESSAGES = {
    Event.COMPLETED: "ran all n_steps steps",
    Event.GROUND_IMPACT: "the vehicle reached the stop altitude (ground impact)",
    Event.FINAL_TIME: "reached t_final",
    Event.NONFINITE: "the state became non-finite (NaN or inf); the last finite state is kept",
    Event.ORACLE_FAILED: "the aero oracle reported a failure; the steps before it are kept",
}

COMPLETED, GROUND_IMPACT, FINAL_TIME, NONFINITE, ORACLE_FAILED = Event

#: event labels, indexed by code
EVENTS = tuple(e.label for e in Event)

#: the labels of the events that end a run normally
OK_EVENTS = tuple(e.label for e in Event if e.ok)


def is_ok(event) -> bool:
    """True for an event (code, member or label) that ends a run normally."""
    return Event.of(event).ok


def message(event) -> str:
    """What an event (code, member or label) means, in words."""
    return Event.of(event).message


def any_ground_impact(status) -> bool:
    """Whether a concrete status (one run's, or a batch's array) holds a ground impact: read
    back from the device, so it waits for the run."""
    return bool(np.any(np.asarray(status) == Event.GROUND_IMPACT))
