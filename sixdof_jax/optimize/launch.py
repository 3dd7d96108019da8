"""The initial state in a targeting problem's own terms: launch point, speed, elevation, ...

A gun or launcher user thinks in local terms, not in an inertial state: the launch point
(geodetic latitude, longitude, height), the Earth-relative speed, the elevation (flight-path
angle) and azimuth of the velocity, the body's attitude relative to the velocity (pitch and
yaw offsets, roll) and the body rates. :class:`Launch` holds them (degrees, metres, seconds)
and :func:`launch_state` makes the :class:`~sixdof_jax.core.state.State` from them through
:func:`sixdof_jax.env.kinematics.initial_state` (paper eqs. 11-24), differentiably, so each
term may be an independent variable (``initial.elevation_deg``).

The body's 3-2-1 Euler angles relative to the local vertical are
``(roll, elevation + pitch_offset, azimuth + yaw_offset)``: a gun-launched body leaves along
the bore (both offsets 0), and an elevation change turns the velocity and the body together.
:func:`launch_from_state` reads the terms back from any state (a case's ``x0``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from sixdof_jax.core.state import R_IB
from sixdof_jax.env.kinematics import euler_rel, geodetic, initial_state, v_rel_E
from sixdof_jax.env.planet import R_VE

__all__ = ["Launch", "LAUNCH_TERMS", "launch_state", "launch_from_state"]

_D = math.pi / 180.0


class Launch(NamedTuple):
    """Initial conditions in local terms (each one may be a variable: ``initial.<name>``)."""

    lat_deg: float = 0.0  #: geodetic latitude [deg] (north offset [m] on a flat planet)
    lon_deg: float = 0.0  #: longitude [deg] (east offset [m] on a flat planet)
    alt_m: float = 0.0  #: geodetic height [m]
    speed_m_s: float = 0.0  #: Earth-relative speed [m/s]
    elevation_deg: float = 0.0  #: flight-path angle of the velocity, up positive [deg]
    azimuth_deg: float = 0.0  #: heading of the velocity from north, east positive [deg]
    roll_deg: float = 0.0  #: body roll angle [deg]
    pitch_offset_deg: float = 0.0  #: body pitch minus elevation [deg]
    yaw_offset_deg: float = 0.0  #: body yaw minus azimuth [deg]
    p_deg_s: float = 0.0  #: body roll rate [deg/s] (inertial)
    q_deg_s: float = 0.0  #: body pitch rate [deg/s] (inertial)
    r_deg_s: float = 0.0  #: body yaw rate [deg/s] (inertial)


LAUNCH_TERMS = Launch._fields


def launch_state(planet, launch: Launch, *, attitude: str = "quaternion", t0=0.0):
    """The :class:`~sixdof_jax.core.state.State` of ``launch`` (each term may be traced)."""
    L = launch
    gam, chi = L.elevation_deg * _D, L.azimuth_deg * _D
    v = L.speed_m_s
    v_NED = jnp.stack([v * jnp.cos(gam) * jnp.cos(chi), v * jnp.cos(gam) * jnp.sin(chi),
                       -v * jnp.sin(gam)])
    euler = jnp.stack([jnp.asarray(L.roll_deg, float) * _D, gam + L.pitch_offset_deg * _D,
                       chi + L.yaw_offset_deg * _D])
    omega = jnp.stack([jnp.asarray(L.p_deg_s, float), L.q_deg_s, L.r_deg_s]) * _D
    flat = planet.is_flat
    return initial_state(planet, lat=0.0 if flat else L.lat_deg * _D,
                         lon=0.0 if flat else L.lon_deg * _D, alt=L.alt_m, v_NED=v_NED,
                         euler=euler, omega_B=omega, rates="inertial", attitude=attitude,
                         t0=t0, north=L.lat_deg if flat else 0.0,
                         east=L.lon_deg if flat else 0.0)


def launch_from_state(planet, x0, t0=0.0) -> Launch:
    """The local terms of a state (values, floats): the inverse of :func:`launch_state`."""
    t0 = float(t0)
    if planet.is_flat:
        r = np.asarray(x0.r_I, float)
        lat, lon, alt = r[0], r[1], -r[2]
        v_NED = np.asarray(_v_I(x0), float)
    else:
        g = geodetic(planet, x0.r_I, t0)
        lat, lon, alt = math.degrees(float(g.lat)), math.degrees(float(g.lon)), float(g.alt)
        v_E = v_rel_E(planet, x0.r_I, _v_I(x0), t0)
        v_NED = np.asarray(R_VE(planet, g.lat, g.lon) @ v_E, float)
    speed = float(np.linalg.norm(v_NED))
    gam = math.degrees(math.atan2(-v_NED[2], math.hypot(v_NED[0], v_NED[1])))
    chi = math.degrees(math.atan2(v_NED[1], v_NED[0])) if speed > 0 else 0.0
    phi, theta, psi = (math.degrees(float(a)) for a in euler_rel(planet, x0, t0))
    dpsi = (psi - chi + 180.0) % 360.0 - 180.0
    p, q, r = (math.degrees(float(w)) for w in np.asarray(x0.omega_B))
    return Launch(float(lat), float(lon), float(alt), speed, gam, chi, phi, theta - gam, dpsi,
                  p, q, r)


def _v_I(x0):
    return R_IB(x0) @ x0.v_B
