"""Events at an altitude or Mach crossing: ``at="alt:5000:down"``, ``"mach:1.0:up"``.

A crossing event is the first time the trajectory's geodetic altitude [m] or Mach number
crosses a level in a direction (``down``: from above to below, ``up``: from below to
above). Its state is found in three stages:

1. the bracket: the first pair of consecutive valid saved samples ``(k, k + 1)`` whose
   values straddle the level in that direction (a discrete choice, not differentiated);
   with no such pair, the sample nearest the level (the constraint then sees the closest
   approach: a level beyond reach is reported as met or missed by that much);
2. the root: ``tau`` in ``[0, t_{k+1} - t_k]`` with ``g(X(tau)) = level``, where
   ``X(tau)`` is one RK4 step of length ``tau`` from the saved sample ``k`` (fourth order
   in every component, as a phase boundary's state: :mod:`sixdof_jax.optimize.phases`), by
   Newton's method from the linear interpolation of the two samples, on values with the
   gradient stopped;
3. the derivative: one more Newton step with the slope ``dg/dtau`` held constant,
   ``tau = tau* - (g(X(tau*)) - level) / sg(dg/dtau)``, whose derivative in the variables
   is ``-g_theta / g_tau``: the implicit-function theorem at the root, exactly; the state
   moves with it to first order, ``X + sg(dX/dtau) dtau`` (one traced RK4 step in all).

The event quantities (:func:`sixdof_jax.optimize.quantities.event_values`) are then those of
``X(tau)`` at ``t_k + tau``. ``tests/optimize/test_crossing.py`` checks them against
central finite differences. The step uses the problem's model, so a crossing event is for a
single-phase run (a phase sequence is refused).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from sixdof_jax.core.airdata import air_data
from sixdof_jax.core.rk4 import rk4_step

__all__ = ["CROSSING_QUANTITIES", "parse_event", "crossing_state"]

CROSSING_QUANTITIES = ("alt", "mach")
_DIRECTIONS = ("down", "up")
_NEWTON = 12


def parse_event(at: str):
    """``None`` for ``"impact"``/``"final"``/``"path"``; ``(quantity, level, sign)`` for a
    crossing ``"<alt|mach>:<level>:<down|up>"`` (``sign`` -1 down, +1 up).

    Raises:
        ValueError: a malformed crossing (what is accepted, in one line).
    """
    if at in ("impact", "final", "path"):
        return None
    parts = at.split(":") if isinstance(at, str) else []
    ok = len(parts) == 3 and parts[0] in CROSSING_QUANTITIES and parts[2] in _DIRECTIONS
    level = None
    if ok:
        try:
            level = float(parts[1])
        except ValueError:
            ok = False
    if not ok or not math.isfinite(level):
        raise ValueError(f"at = {at!r}: accepted are 'impact', 'final', 'path' or a crossing "
                         f"'alt:<m>:<down|up>' / 'mach:<M>:<down|up>' (e.g. 'alt:5000:down')")
    return parts[0], level, (-1.0 if parts[2] == "down" else 1.0)


def _g(model, x, t, quantity):
    ad = air_data(model, x, t, model.rates)
    return ad.alt if quantity == "alt" else ad.fc.mach


def _bracket(g, valid, level, sign):
    """The index ``k`` of the crossing's first sample (or of the nearest sample)."""
    a, b = g[:-1] - level, g[1:] - level
    both = valid[:-1] & valid[1:]
    hit = both & (sign * a <= 0.0) & (sign * b > 0.0)
    first = jnp.argmax(hit)
    dist = jnp.where(valid[:-1], jnp.abs(a), jnp.inf)
    return jnp.where(jnp.any(hit), first, jnp.argmin(dist)), jnp.any(hit)


def crossing_state(model, tr, at, *, scheme="frozen", freeze="coefficients"):
    """``(x, t)`` at the crossing ``at`` (see the module) of trajectory ``tr``."""
    quantity, level, sign = parse_event(at)
    sg = jax.lax.stop_gradient
    g = jax.vmap(lambda x, t: _g(model, x, t, quantity))(tr.x, tr.t)
    k, found = _bracket(sg(g), sg(tr.valid), level, sign)
    k1 = jnp.minimum(k + 1, tr.t.shape[0] - 1)
    xk = jax.tree.map(lambda a: a[k], tr.x)
    tk, h = tr.t[k], jnp.where(tr.valid[k1], tr.t[k1] - tr.t[k], 0.0)

    def value(m, x, t, tau):
        y = rk4_step(m, x, t, tau, scheme=scheme, freeze=freeze)[0]
        return _g(m, y, t + tau, quantity) - level, y

    m0, x0, t0, h0 = sg(model), jax.tree.map(sg, xk), sg(tk), sg(h)
    f = lambda tau: value(m0, x0, t0, tau)[0]  # noqa: E731
    gk, gk1 = sg(g[k]) - level, sg(g[k1]) - level
    den = gk1 - gk
    tau = jnp.where(found & (den != 0.0), -gk / jnp.where(den != 0.0, den, 1.0), 0.0) * h0

    def newton(_, tau):
        v, d = jax.jvp(f, (tau,), (jnp.ones_like(tau),))
        step = jnp.where(d != 0.0, v / jnp.where(d != 0.0, d, 1.0), 0.0)
        return jnp.clip(tau - step, 0.0, h0)

    tau = jax.lax.fori_loop(0, _NEWTON, newton, tau)
    tau = sg(jnp.where(found, tau, 0.0))
    # one traced step at the root: the value (with its derivatives in the variables) and
    # its rate in tau (held constant); the state is moved to first order by the Newton
    # correction (a round-off-sized shift: the value is the root's, the derivative the
    # implicit-function theorem's, dy/dθ + ẏ dτ/dθ)
    step = lambda tau: value(model, xk, tk, tau)  # noqa: E731
    (v, y), (slope, ydot) = jax.jvp(step, (tau,), (jnp.ones_like(tau),))
    slope, ydot = sg(slope), jax.tree.map(sg, ydot)
    ok = found & (slope != 0.0)
    dtau = -jnp.where(ok, v / jnp.where(ok, slope, 1.0), 0.0)
    y = jax.tree.map(lambda a, b: a + b * dtau, y, ydot)
    return y, tk + tau + dtau
