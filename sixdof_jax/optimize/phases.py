"""A trajectory as a sequence of phases, each with its own model changes and a starting event.

POST2 splits a trajectory into phases that events start: a jettisoned mass, a different aero
model, jets on or off. :class:`Phases` is such a sequence on
:func:`sixdof_jax.core.integrate.propagate`: phase ``k`` runs with the model changed at the
dotted paths of ``phases[k].changes`` (:func:`sixdof_jax.replace`; a value, or a function of
the model before the change) from the state and time where phase ``k - 1`` ended, and ends
at its own ``until`` event:

* ``("time", t_s)``: the time ``t_s`` [s] (the run's final-time stop, the last step cut
  to land on it); ``t_s`` may be an independent variable, ``phases.<k>.t_s``;
* ``("altitude", h_m)``: the first descending crossing of the geodetic height ``h_m`` (the
  propagator's ground stop at that level: the Hermite root of ``sixdof_jax.core.impact``;
  the phase must start above it); the next phase starts from one RK4 step of the
  crossing's length from the last accepted state (fourth order in every component);
* ``None`` (the last phase): the case's own end, its ground stop and final time.

A phase's ``relative`` paths name knot-time leaves of control schedules
(:class:`~sixdof_jax.aero.schedule.Schedule` ``t_s``, e.g. ``aero.terms.1.schedule.t_s``)
given in **event-relative time**, the time since the phase started: they are shifted by the
phase's start time (``t_k + t_start``), a traced value, so the derivatives include the
start event's own sensitivity.

The event's time and state are differentiable (the crossing time by the implicit function
theorem on the Hermite root, which ``jax`` differentiates through its Newton iterations),
so the derivatives of everything after a boundary include the boundary's own sensitivity;
``tests/optimize/test_derivatives.py`` checks them against central finite differences.

The sequence's trajectory (:meth:`Phases.run`) is the phases' saved samples one after
another, with the last phase's event, end state and counts.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sixdof_jax._pytree import replace
from sixdof_jax.core.integrate import Trajectory, propagate
from sixdof_jax.core.rk4 import rk4_step
from sixdof_jax.optimize.evaluate import get_leaf

__all__ = ["Phase", "Phases", "UNTIL"]

UNTIL = ("time", "altitude")


class Phase(NamedTuple):
    """One phase: model changes, the event that ends it, and its step budget."""

    changes: dict = {}
    until: tuple | None = None
    n_steps: int | None = None  #: steps of this phase (default: the case's n_steps)
    name: str = ""
    #: dotted paths of knot-time leaves (``aero.terms.1.schedule.t_s``) given in time since
    #: this phase's start: shifted by the start time (traced, so differentiable through it)
    relative: tuple = ()


class Phases:
    """A phase sequence on a case's integration settings; a runner for
    :func:`sixdof_jax.optimize.solve` (``runner=Phases(case, [...])``)."""

    def __init__(self, case, phases):
        self.case = case
        self.phases = tuple(phases)
        if not self.phases:
            raise ValueError("a phase sequence needs at least one phase")
        for k, ph in enumerate(self.phases):
            last = k == len(self.phases) - 1
            if ph.until is None and not last:
                raise ValueError(f"phase {k} ({ph.name or 'unnamed'}): only the last phase "
                                 f"may end at the case's own end (until=None); give "
                                 f"('time', t_s) or ('altitude', h_m)")
            if ph.until is not None and (len(ph.until) != 2 or ph.until[0] not in UNTIL):
                raise ValueError(f"phase {k}: until = {ph.until!r}; accepted: ('time', t_s), "
                                 f"('altitude', h_m) or None (the last phase)")
            if isinstance(ph.relative, str) or not all(isinstance(r, str)
                                                        for r in ph.relative):
                raise ValueError(f"phase {k}: relative must be a tuple of dotted paths of "
                                 f"knot times, e.g. ('aero.terms.1.schedule.t_s',)")
            for r in ph.relative:
                get_leaf(case.model if not ph.changes else _changed(case.model, ph), r)
            if ph.n_steps is not None and not (isinstance(ph.n_steps, int) and ph.n_steps > 0):
                raise ValueError(f"phase {k}: n_steps must be a positive int")
        self.times = {k: ph.until[1] for k, ph in enumerate(self.phases)
                      if ph.until is not None and ph.until[0] == "time"}

    def __hash__(self):
        return id(self)

    def __eq__(self, other):
        return self is other

    def __call__(self, model, x0, t_final, times: dict | None = None) -> Trajectory:
        return self.run(model, x0, t_final, times)

    def run(self, model, x0, t_final=None, times: dict | None = None) -> Trajectory:
        """Run the phases from ``(x0, case.t0)``; ``times``: ``{k: t_s}`` overrides of the
        phases' end times (traced variables)."""
        case = self.case
        times = {**self.times, **(times or {})}
        t, x, parts, tr = case.t0, x0, [], None
        for k, ph in enumerate(self.phases):
            m = model
            for path, v in ph.changes.items():
                m = replace(m, path, v(m) if callable(v) else v)
            for path in ph.relative:
                # event-relative time: a schedule in tau = t - t_start is the schedule with
                # knots t_k + t_start
                m = replace(m, path, jnp.asarray(get_leaf(m, path), float) + t)
            n = ph.n_steps or case.n_steps
            n = -(-n // case.save_every) * case.save_every
            if ph.until is None:
                tf, stop = (case.t_final if t_final is None else t_final), case.stop_alt_m
            elif ph.until[0] == "time":
                tf, stop = times[k], case.stop_alt_m
            else:
                tf, stop = None, ph.until[1]
            tr = propagate(m, x, dt=case.dt, n_steps=n, save_every=case.save_every, t0=t,
                           scheme=case.scheme, t_final=tf, stop_alt_m=stop, freeze=case.freeze)
            parts.append(tr)
            t, x = tr.t_event, tr.x_event
            if ph.until is not None and ph.until[0] == "altitude":
                # the next phase starts from one RK4 step of the crossing's length from the
                # last accepted state: fourth order in every component (the interpolated
                # event state's attitude and rates are first order), and smooth in the
                # variables where the crossing moves from one step to the next
                x = rk4_step(m, tr.x_end, tr.t_end, tr.t_event - tr.t_end, scheme=case.scheme,
                             step=tr.n_steps, freeze=case.freeze)[0]
        return _concat(parts)


def _changed(model, ph):
    for path, v in ph.changes.items():
        model = replace(model, path, v(model) if callable(v) else v)
    return model


def _concat(parts) -> Trajectory:
    if len(parts) == 1:
        return parts[0]
    last = parts[-1]
    cat = lambda *a: jnp.concatenate(a)  # noqa: E731
    return Trajectory(
        t=cat(*[p.t for p in parts]), x=jax.tree.map(cat, *[p.x for p in parts]),
        C=cat(*[p.C for p in parts]), aero_status=cat(*[p.aero_status for p in parts]),
        valid=cat(*[p.valid for p in parts]), status=last.status, t_event=last.t_event,
        t_end=last.t_end, x_end=last.x_end, n_steps=sum(p.n_steps for p in parts),
        n_out_of_range=sum(p.n_out_of_range for p in parts), x_event=last.x_event)


def phase_time_variables(names) -> dict[str, int]:
    """``{variable name: phase index}`` of the ``phases.<k>.t_s`` variables."""
    out = {}
    for nm in names:
        parts = nm.split(".")
        if len(parts) == 3 and parts[0] == "phases" and parts[2] == "t_s":
            out[nm] = int(parts[1])
    return out


