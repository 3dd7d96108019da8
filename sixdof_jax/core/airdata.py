"""Air data: the flight condition an aerodynamic model sees, derived from state, air and wind.

The air-relative velocity is the inertial velocity less the velocity of the air, which moves
with the rotating planet plus the wind: ``v_air,I = v_I − ω_e × r_I − R_IE R_EV w_NED(h)``.
Angles follow the aeroballistic convention in body axes (u, v, w = ``v_air,B``):
``α = atan2(w, u)``, ``β = asin(v / V)``, total angle of attack ``α_t = acos(u / V)``.
Nondimensional rates ``p̂ = p b / (2V)``, ``q̂ = q c̄ / (2V)``, ``r̂ = r b / (2V)`` (b = c̄ = L for
a projectile; see :class:`~sixdof_jax.core.vehicle.Vehicle`) use either the inertial body rates or the rates
relative to the air mass (the rotating atmosphere): ``ω_B − R_BI ω_e``.

Everything is finite, with finite derivatives, at zero airspeed (a dropped body at t = 0):
there the angles and the nondimensional rates are defined as zero.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from oracles.interface import FlightCondition

from sixdof_jax.env.atmosphere import AirState, air_state
from sixdof_jax.env.wind import NoWind, wind_NED
from sixdof_jax.env.planet import R_EI, R_VE_sc, ecef_to_geodetic_sc, omega_IE_I
from sixdof_jax.core.rotations import matTvec, matvec, quat_to_dcm_rows, safe_atan2, safe_norm
from sixdof_jax.core.state import R_IB, State

__all__ = ["AirData", "air_data", "RATE_FRAMES", "R_IB_rows"]

RATE_FRAMES = ("inertial", "air")


class AirData(NamedTuple):
    """Everything derived from state and environment at one instant."""

    fc: FlightCondition  #: what the aero model is given
    air: AirState  #: ambient air
    lat: jax.Array
    lon: jax.Array
    alt: jax.Array  #: geodetic height [m]
    R_IB: jax.Array  #: (3, 3)
    v_I: jax.Array  #: (3,) inertial velocity in I
    v_air_B: jax.Array  #: (3,) air-relative velocity in B
    wind_NED: jax.Array  #: (3,)


def R_IB_rows(x: State):
    """``R_IB`` of the state as rows of scalars (quaternion) or a (3, 3) array (Euler), for
    :func:`~sixdof_jax.core.rotations.matvec`: the matrix itself is never formed on the hot
    path."""
    return quat_to_dcm_rows(x.att) if x.uses_quaternion else R_IB(x)


def _safe_div(a, b):
    ok = b > 0.0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def air_data(model, x: State, t, rates: str = "air") -> AirData:
    """Flight condition of state ``x`` at time ``t`` in the environment of ``model``.

    Arguments:
        model: anything with ``planet``, ``atmosphere``, ``wind`` and ``vehicle`` attributes
            (a :class:`sixdof_jax.core.model.Model`).
        x: the state.
        t: time [s].
        rates: ``"air"`` (rates relative to the rotating air mass) or ``"inertial"``.
    """
    planet, veh = model.planet, model.vehicle
    # 3x3 products written out (rotations.matvec) and identity frames skipped: this runs at
    # every RK4 stage, and under vmap a batched `@` neither vectorizes nor fuses on XLA:CPU
    flat = planet.is_flat  # static: I = E = NED, R_EI = R_VE = identity
    R_IB_ = R_IB_rows(x)
    v_I = matvec(R_IB_, x.v_B)
    R_EI_ = None if flat else R_EI(planet, t)
    g = ecef_to_geodetic_sc(planet, x.r_I if flat else matvec(R_EI_, x.r_I))  # no inverse trig
    air = air_state(model.atmosphere, g.h)
    w_NED = wind_NED(model.wind, g.h)
    # v_air,B = R_BI (v_I - ω_e × r_I - w_I) = v_B - R_BI (ω_e × r_I + w_I): R_BI v_I is v_B
    # itself, so only the air's own velocity is rotated, and on a flat planet in still air
    # (no rotation, no wind: static choices) nothing is
    air_I = None if flat else jnp.cross(omega_IE_I(planet), x.r_I)
    if not isinstance(model.wind, NoWind):  # static: still air adds nothing
        if flat:
            w_I = w_NED
        else:
            R_VE_ = R_VE_sc(planet, g.sin_lat, g.cos_lat, g.sin_lon, g.cos_lon)
            w_I = matTvec(R_EI_, matTvec(R_VE_, w_NED))
        air_I = w_I if air_I is None else air_I + w_I
    v_air_B = x.v_B if air_I is None else x.v_B - matTvec(R_IB_, air_I)
    u, v, w = v_air_B[0], v_air_B[1], v_air_B[2]
    V2 = u * u + v * v + w * w
    V = safe_norm(v_air_B)
    alpha = safe_atan2(w, u)
    beta = jnp.arcsin(jnp.clip(_safe_div(v, V), -1.0, 1.0))
    alpha_t = safe_atan2(safe_norm(v_air_B[1:]), u)
    omega = x.omega_B
    if rates not in RATE_FRAMES:
        raise ValueError(f"rates={rates!r} is not one of {RATE_FRAMES}")
    if rates == "air" and not flat:  # a flat planet does not rotate: the rates coincide
        omega = omega - matTvec(R_IB_, omega_IE_I(planet))
    rate_hat = omega * _safe_div(0.5, V) * veh.L_axes_m
    fc = FlightCondition(
        mach=V / air.a,
        alpha=alpha,
        beta=beta,
        alpha_t=alpha_t,
        Q=0.5 * air.rho * V2,  # from V² itself: the frozen stages need no square root
        rho=air.rho,
        a=air.a,
        V=V,
        Re=air.rho * V * veh.L_m / air.mu,
        p_hat=rate_hat[0],
        q_hat=rate_hat[1],
        r_hat=rate_hat[2],
    )
    return AirData(fc=fc, air=air, lat=jnp.arctan2(g.sin_lat, g.cos_lat),
                   lon=jnp.arctan2(g.sin_lon, g.cos_lon), alt=g.h, R_IB=jnp.asarray(R_IB_), v_I=v_I,
                   v_air_B=v_air_B, wind_NED=w_NED)
