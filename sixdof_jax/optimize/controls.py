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
from sixdof_jax.optimize.problem import Cost, Problem

__all__ = ["with_moment_schedule", "impulse_cost", "coning_problem"]


def with_moment_schedule(case, t_s, *, axes=(1, 2), kind: str = "linear", u=None,
                         eps: float = 1e-3):
    """``(case with the schedule term, knots path)``; knots at times ``t_s`` [s], values
    ``u`` (n, len(axes)) [N m] (default zero); ``eps``: the impulse's smoothing [N m]."""
    t_s = jnp.asarray(t_s, float)
    u = jnp.zeros((t_s.shape[0], len(axes))) if u is None else jnp.asarray(u, float)
    veh = case.model.vehicle
    term = ScheduledMoment(schedule=Schedule(t_s, u, kind), S_m2=jnp.asarray(veh.S_m2, float),
                           L_axes_m=jnp.asarray(veh.L_axes_m, float), axes=tuple(axes),
                           eps=float(eps))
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


def coning_problem(*, n_knots: int = 12, t_control_s: float = 0.1, n_steps: int = 400,
                   q0_deg_s: float = 200.0, r0_deg_s: float = 100.0, alpha0_deg: float = 2.0,
                   u_max_N_m: float = 1.5, alpha_max_deg: float = 0.2,
                   rate_max_deg_s: float = 10.0, eps_N_m: float = 0.05) -> Problem:
    """The control problem of docs/targeting.md: damp a disturbed ANF shot's coning.

    The shipped ``anf_drop`` (Army-Navy Finner at Mach 2, sea level) launched 2 deg nose up
    with pitch and yaw rates of 200 and 100 deg/s cones at about 38 Hz with a total angle of
    attack between 0.5 and 2.5 deg. Pitch and yaw jet moments (``n_knots`` knots each over
    the first ``t_control_s``, within ±``u_max_N_m``) must leave it, at the end of the run
    (``n_steps`` steps of 0.44 ms), with a total angle of attack below ``alpha_max_deg`` and
    pitch and yaw rates within ±``rate_max_deg_s``, for the least total impulse (``|M|``
    smoothed as ``sqrt(M² + eps_N_m²)``: a smooth cost for the gradient-based solvers).
    """
    import numpy as np

    from sixdof_jax.io.case import load_case
    from sixdof_jax.optimize.launch import launch_from_state, launch_state
    from sixdof_jax.optimize.problem import Constraint, Variable

    case = load_case("anf_drop")
    L = launch_from_state(case.model.planet, case.x0)._replace(
        q_deg_s=q0_deg_s, r_deg_s=r0_deg_s, pitch_offset_deg=alpha0_deg)
    case = case._replace(x0=launch_state(case.model.planet, L), n_steps=n_steps,
                         save_every=4 if n_steps % 4 == 0 else 1)
    case, path = with_moment_schedule(case, np.linspace(0.0, t_control_s, n_knots),
                                      eps=eps_N_m)
    r = rate_max_deg_s
    return Problem(case, variables=(Variable("model." + path, np.zeros((n_knots, 2)),
                                             -u_max_N_m, u_max_N_m),),
                   constraints=(Constraint("alpha_t_deg", at="final", hi=alpha_max_deg,
                                           scale=0.1),
                                Constraint("q_deg_s", at="final", lo=-r, hi=r, scale=10.0),
                                Constraint("r_deg_s", at="final", lo=-r, hi=r, scale=10.0)),
                   cost=impulse_cost(path, scale=0.01))
