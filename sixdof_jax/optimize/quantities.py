"""What a targeting problem constrains or minimizes: quantities at an event, over the path.

**Event quantities** (:data:`EVENT_QUANTITIES`), of one state ``x`` at time ``t``, in SI
units with angles in degrees:

* ``time_s``; ``lat_deg``, ``lon_deg``, ``alt_m`` (geodetic, WGS-84 or the case's planet);
* ``north_m``, ``east_m``, ``down_m``: the position relative to an origin point (the launch
  point unless the problem names one) in the origin's local north-east-down axes (the ECEF
  difference rotated by ``R_VE`` at the origin: pymap3d's ``geodetic2ned``), and
  ``range_m = hypot(north_m, east_m)``;
* ``speed_m_s``, ``flight_path_deg`` (up positive), ``heading_deg`` (from north, east
  positive): of the Earth-relative velocity; ``mach``, ``q_dyn_Pa``, ``alpha_t_deg`` (the
  total angle of attack), ``p_deg_s``, ``q_deg_s``, ``r_deg_s`` (the body rates the aero
  model sees) from :func:`sixdof_jax.core.airdata.air_data`.

**Path quantities** (:data:`PATH_QUANTITIES`) over the saved samples: ``q_dyn_Pa``,
``load_factor`` (the aerodynamic force over ``m g0``), ``alpha_t_deg``, ``heating`` (the
stagnation heating-rate proxy ``sqrt(rho) V^3`` [kg^0.5 m^1.5 s^-3], Sutton-Graves with unit
constant and nose radius), ``alt_m``, ``mach``; aggregated by :func:`ks_max` (a smooth upper
bound of the maximum) or kept per sample.

Every function here is plain JAX, differentiable in ``x`` and ``t``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from sixdof_jax.core.airdata import air_data
from sixdof_jax.env.kinematics import v_rel_E
from sixdof_jax.env.planet import G0, R_EI, R_VE, ecef_to_geodetic, geodetic_to_ecef
from sixdof_jax.core.state import R_IB

__all__ = ["EVENT_QUANTITIES", "PATH_QUANTITIES", "UNITS", "event_values", "path_values",
           "ks_max", "origin_ecef"]

_R2D = 180.0 / math.pi

EVENT_QUANTITIES = ("time_s", "lat_deg", "lon_deg", "alt_m", "north_m", "east_m", "down_m",
                    "range_m", "speed_m_s", "flight_path_deg", "heading_deg", "mach",
                    "q_dyn_Pa", "alpha_t_deg", "p_deg_s", "q_deg_s", "r_deg_s")
PATH_QUANTITIES = ("q_dyn_Pa", "load_factor", "alpha_t_deg", "heating", "alt_m", "mach")

#: each quantity's unit, for messages and the report
UNITS = {q: q.rsplit("_", 1)[-1] if "_" in q else "" for q in EVENT_QUANTITIES}
UNITS.update(time_s="s", range_m="m", speed_m_s="m/s", q_dyn_Pa="Pa", p_deg_s="deg/s",
             q_deg_s="deg/s", r_deg_s="deg/s", mach="", load_factor="g",
             heating="kg^0.5 m^1.5 s^-3", alpha_t_deg="deg", flight_path_deg="deg",
             heading_deg="deg")


def origin_ecef(planet, lat_deg, lon_deg, alt_m):
    """``(r_E (3,), R_VE (3, 3))`` of an origin point (flat planet: north, east, height)."""
    if planet.is_flat:
        return jnp.stack([jnp.asarray(lat_deg, float), lon_deg, -alt_m]), jnp.eye(3)
    lat, lon = jnp.asarray(lat_deg, float) / _R2D, jnp.asarray(lon_deg, float) / _R2D
    return geodetic_to_ecef(planet, lat, lon, alt_m), R_VE(planet, lat, lon)


def event_values(model, x, t, origin) -> dict:
    """Every event quantity of state ``x`` at ``t``: ``{name: scalar}``; ``origin`` from
    :func:`origin_ecef`."""
    planet = model.planet
    r_E = R_EI(planet, t) @ x.r_I
    if planet.is_flat:
        lat, lon, alt = x.r_I[0], x.r_I[1], -x.r_I[2]
    else:
        la, lo, alt = ecef_to_geodetic(planet, r_E)
        lat, lon = la * _R2D, lo * _R2D
    r0, R0 = origin
    ned = R0 @ (r_E - r0)
    v_E = v_rel_E(planet, x.r_I, R_IB(x) @ x.v_B, t)
    if planet.is_flat:
        v_NED = v_E
    else:
        v_NED = R_VE(planet, lat / _R2D, lon / _R2D) @ v_E
    vh = jnp.sqrt(v_NED[0] ** 2 + v_NED[1] ** 2)
    ad = air_data(model, x, t, model.rates)
    fc = ad.fc
    rate = 2.0 * fc.V / model.vehicle.L_axes_m * _R2D
    return dict(
        time_s=t, lat_deg=lat, lon_deg=lon, alt_m=alt, north_m=ned[0], east_m=ned[1],
        down_m=ned[2], range_m=jnp.sqrt(ned[0] ** 2 + ned[1] ** 2),
        speed_m_s=jnp.sqrt(vh ** 2 + v_NED[2] ** 2),
        flight_path_deg=jnp.arctan2(-v_NED[2], vh) * _R2D,
        heading_deg=jnp.arctan2(v_NED[1], v_NED[0]) * _R2D, mach=fc.mach, q_dyn_Pa=fc.Q,
        alpha_t_deg=fc.alpha_t * _R2D, p_deg_s=fc.p_hat * rate[0], q_deg_s=fc.q_hat * rate[1],
        r_deg_s=fc.r_hat * rate[2])


def path_values(model, xs, ts, Cs, name: str):
    """``name`` (one of :data:`PATH_QUANTITIES`) at every saved sample: (n,)."""
    def one(x, t, C):
        ad = air_data(model, x, t, model.rates)
        fc = ad.fc
        if name == "q_dyn_Pa":
            return fc.Q
        if name == "alpha_t_deg":
            return fc.alpha_t * _R2D
        if name == "heating":
            return jnp.sqrt(fc.rho) * fc.V ** 3
        if name == "alt_m":
            return ad.alt
        if name == "mach":
            return fc.mach
        F = fc.Q * model.vehicle.S_m2 * jnp.stack([C[0], C[1], C[2]])
        return jnp.sqrt(jnp.sum(F * F) + 1e-300) / (model.vehicle.mass(t) * G0)

    return jax.vmap(one)(xs, ts, Cs)


def ks_max(g, valid, rho: float, scale: float):
    """Kreisselmeier-Steinhauser aggregate of the samples ``g`` where ``valid``:
    ``max + (s/ρ) ln Σ exp(ρ (g - max)/s)``, a smooth upper bound of ``max g`` by at most
    ``s ln(n)/ρ`` (``s``: the quantity's scale, so ``ρ`` is dimensionless)."""
    big = jnp.where(valid, g, -jnp.inf)
    m = jax.lax.stop_gradient(jnp.max(big))
    z = jnp.where(valid, rho * (g - m) / scale, -jnp.inf)
    return m + scale / rho * jnp.log(jnp.sum(jnp.exp(z)))
