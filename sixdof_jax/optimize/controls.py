"""Control schedules in a problem: a moment schedule added to a case's aero, its impulse.

:func:`with_moment_schedule` returns the case with a
:class:`~sixdof_jax.aero.schedule.ScheduledMoment` term added to its aero model (a
:class:`~sixdof_jax.aero.models.Sum`) and the path of the knots (``aero.terms.<i>.schedule.u``,
a ``model.`` variable of the problem: every knot value is then one independent variable);
:func:`impulse_cost` is the total angular impulse of that term, the cost of a jet schedule.
"""

from __future__ import annotations

import jax.numpy as jnp

from sixdof_jax.aero.models import Sum
from sixdof_jax.aero.schedule import Schedule, ScheduledMoment
from sixdof_jax.optimize.evaluate import get_leaf
from sixdof_jax.optimize.problem import Cost

__all__ = ["with_moment_schedule", "impulse_cost"]


def with_moment_schedule(case, t_s, *, axes=(1, 2), kind: str = "linear", u=None):
    """``(case with the schedule term, knots path)``; knots at times ``t_s`` [s], values
    ``u`` (n, len(axes)) [N m] (default zero)."""
    t_s = jnp.asarray(t_s, float)
    u = jnp.zeros((t_s.shape[0], len(axes))) if u is None else jnp.asarray(u, float)
    veh = case.model.vehicle
    term = ScheduledMoment(schedule=Schedule(t_s, u, kind), S_m2=jnp.asarray(veh.S_m2, float),
                           L_axes_m=jnp.asarray(veh.L_axes_m, float), axes=tuple(axes))
    aero = case.model.aero
    terms = tuple(aero.terms) if isinstance(aero, Sum) else (aero,)
    model = case.model.replace("aero", Sum(terms=terms + (term,)))
    return case._replace(model=model), f"aero.terms.{len(terms)}.schedule.u"


def impulse_cost(knots_path: str, scale: float = 1.0) -> Cost:
    """The total angular impulse [N m s] of the schedule whose knots are at ``knots_path``
    (:meth:`~sixdof_jax.aero.schedule.ScheduledMoment.impulse`), to minimize."""
    term_path = knots_path.rsplit(".schedule.u", 1)[0]

    def fn(model, traj):
        return get_leaf(model, term_path).impulse()

    return Cost("impulse_N_m_s", at="final", scale=scale, fn=fn)
