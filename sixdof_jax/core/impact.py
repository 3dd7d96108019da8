"""The ground crossing on the impact step: a cubic Hermite of the altitude in time.

The step that takes the altitude below the stop level is rejected by the propagator (its end
state stays the last one above ground); the crossing is then found on that step by a cubic
Hermite of the altitude in time, from the altitudes and altitude rates (the local-vertical
component of the Earth-relative velocity) at both ends, solved by bracketed Newton iterations.
The state there: position and inertial velocity from the cubic Hermite of ``r_I`` (slopes
``v_I``) and its derivative, the attitude by normalized linear interpolation of the quaternion
and the rates linearly (both first order over the step: the attitude at impact matters less
than where and how fast the vehicle lands). The interpolation is third order locally, like
the Hermite dense output of an RK4 step, and exact when the trajectory over the step is a
polynomial of degree <= 3 (a drag-free flat-Earth fall: ``tests/core/test_impact.py``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sixdof_jax.core.events import GROUND_IMPACT
from sixdof_jax.core.rotations import matvec, quat_normalize
from sixdof_jax.core.state import R_IB, State
from sixdof_jax.env.planet import R_EI, R_VE_sc, ecef_to_geodetic_sc, omega_IE_I

__all__ = ["altitude", "refine_impact"]


def altitude(model, x, t):
    """Geodetic altitude [m] of ``x`` at ``t`` (the ground-impact check, once per step)."""
    if model.planet.is_flat:  # static: I = E, h = -z
        return -x.r_I[2]
    return ecef_to_geodetic_sc(model.planet, matvec(R_EI(model.planet, t), x.r_I)).h


def _alt_rate(planet, x, t):
    """Geodetic altitude [m] and its rate [m/s]: minus the local-down component of the
    Earth-relative velocity (paper eq. 24), ``ḣ = -(R_VE v_rel_E)_D``."""
    R = R_EI(planet, t)
    r_E = R @ x.r_I
    g = ecef_to_geodetic_sc(planet, r_E)
    v_I = R_IB(x) @ x.v_B
    v_E = R @ v_I - jnp.cross(omega_IE_I(planet), r_E)
    R_VE_ = R_VE_sc(planet, g.sin_lat, g.cos_lat, g.sin_lon, g.cos_lon)
    return g.h, -(R_VE_ @ v_E)[2], v_I


def _hermite(s, h, y0, d0, y1, d1):
    """Cubic Hermite on a step of length ``h`` at ``s = τ/h``: value and dy/dτ."""
    s2, s3 = s * s, s * s * s
    y = ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * d0 + (-2 * s3 + 3 * s2) * y1
         + (s3 - s2) * h * d1)
    dy = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * h * d0 + (-6 * s2 + 6 * s) * y1
          + (3 * s2 - 2 * s) * h * d1) / h
    return y, dy


_NEWTON_ITERS = 30  # bracketed Newton on a cubic: converges in a handful; bisection fallback


def _crossing(h, a0, ad0, a1, ad1, level):
    """``s`` in [0, 1] where the altitude Hermite crosses ``level`` (a0 >= level > a1).

    Newton from the linear-interpolation guess, kept inside a shrinking bracket
    ``[lo, hi]`` (f(lo) >= 0 > f(hi)); a step that leaves the bracket is replaced by
    bisection, so it converges for any cubic with the end signs of a crossing.
    """
    f = lambda s: _hermite(s, h, a0, ad0, a1, ad1)[0] - level  # noqa: E731
    fp = lambda s: _hermite(s, h, a0, ad0, a1, ad1)[1] * h  # noqa: E731
    den = a0 - a1
    s0 = jnp.clip((a0 - level) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)

    def body(_, c):
        s, lo, hi = c
        fs = f(s)
        lo = jnp.where(fs >= 0, s, lo)
        hi = jnp.where(fs < 0, s, hi)
        d = fp(s)
        sn = s - fs / jnp.where(d != 0, d, 1.0)
        ok = (d != 0) & (sn > lo) & (sn < hi)
        return jnp.where(ok, sn, 0.5 * (lo + hi)), lo, hi

    s, _, _ = jax.lax.fori_loop(0, _NEWTON_ITERS, body, (s0, jnp.asarray(0.0), jnp.asarray(1.0)))
    return jnp.where(a0 <= level, 0.0, jnp.clip(s, 0.0, 1.0))


def _impact_state(planet, xa, ta, xb, tb, level):
    """The state where the impact step ``(xa, ta) -> (xb, tb)`` crosses ``level``.

    Returns ``(t_impact, x_impact)``: the crossing of the cubic Hermite of the altitude
    (values and rates at both ends), the position and inertial velocity from the cubic
    Hermite of ``r_I`` (with ``v_I`` as its slope), the quaternion by normalized linear
    interpolation (Euler angles and rates linearly).
    """
    h = tb - ta
    hs = jnp.where(h > 0, h, 1.0)
    a0, ad0, v0 = _alt_rate(planet, xa, ta)
    a1, ad1, v1 = _alt_rate(planet, xb, tb)
    s = jnp.where(h > 0, _crossing(hs, a0, ad0, a1, ad1, level), 0.0)
    r, v_I = _hermite(s, hs, xa.r_I, v0, xb.r_I, v1)
    if xa.uses_quaternion:
        qb = jnp.where(jnp.dot(xa.att, xb.att) < 0, -xb.att, xb.att)  # the short way round
        att = quat_normalize((1 - s) * xa.att + s * qb)
    else:
        att = (1 - s) * xa.att + s * xb.att
    x = State(r_I=r, v_B=xa.v_B, att=att, omega_B=(1 - s) * xa.omega_B + s * xb.omega_B)
    x = State(r_I=r, v_B=R_IB(x).T @ v_I, att=att, omega_B=x.omega_B)
    return ta + s * h, x


def refine_impact(planet, x_end, t_end, x_hit, t_event, status, level):
    """``(t_event, x_event)`` of a run, the ground crossing refined on the impact step.

    For a run that ended at ground impact (``status``), ``t_event`` on entry is the end of
    the impact step, ``x_end`` its start and ``x_hit`` the rejected state past the ground;
    otherwise ``t_event`` and ``x_end`` are returned unchanged. ``propagate`` calls it once
    at the end; ``propagate_batch`` maps it over the members one at a time (``lax.map``):
    run once per trajectory, it need not be vectorized, and a vectorized form compiles to
    far larger kernels.
    """
    is_hit = status == GROUND_IMPACT
    t_imp, x_imp = _impact_state(planet, x_end, t_end, x_hit,
                                 jnp.where(is_hit, t_event, t_end), level)
    return (jnp.where(is_hit, t_imp, t_event),
            jax.tree.map(lambda a, b: jnp.where(is_hit, b, a), x_end, x_imp))
