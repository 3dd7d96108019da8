"""The state in local terms: geodetic position, Earth-relative velocity, relative Euler angles.

From a :class:`~sixdof_jax.core.state.State` (inertial position and velocity, attitude of B
in I) to the quantities of the frame chain a user reads or gives (paper eqs. 11-24): the
geodetic coordinates, the Earth-relative velocity, the 3-2-1 Euler angles of B relative to
the local vertical V; and :func:`initial_state`, a state from those local terms.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._config import require_x64
from sixdof_jax.core.rotations import dcm_to_euler321, dcm_to_quat, euler321_to_dcm
from sixdof_jax.core.state import R_IB, State
from sixdof_jax.env.planet import (Planet, R_EI, R_VE, ecef_to_geodetic, geodetic_to_ecef,
                                   omega_IE_I)

__all__ = ["Geodetic", "geodetic", "v_rel_E", "euler_rel", "initial_state",
           "initial_state_arguments", "initial_state_program", "initial_state_numpy"]


class Geodetic(NamedTuple):
    lat: jax.Array  #: geodetic latitude Φ [rad]
    lon: jax.Array  #: longitude λ [rad]
    alt: jax.Array  #: height above the ellipsoid [m]


def geodetic(planet: Planet, r_I, t) -> Geodetic:
    """Geodetic coordinates of an inertial position at time ``t`` (paper eq. 17, then geodesy)."""
    r_E = R_EI(planet, t) @ r_I
    return Geodetic(*ecef_to_geodetic(planet, r_E))


def v_rel_E(planet: Planet, r_I, v_I, t):
    """Earth-relative velocity in E axes: ``R_EI v_I − ω_e × r_E`` (paper eq. 24, sign fixed: docs/design.md §4)."""
    R = R_EI(planet, t)
    r_E = R @ r_I
    return R @ v_I - jnp.cross(omega_IE_I(planet), r_E)


def euler_rel(planet: Planet, x: State, t):
    """"Relative" 3-2-1 Euler angles of B with respect to the local vertical V. -> (3,)."""
    g = geodetic(planet, x.r_I, t)
    R_VB = R_VE(planet, g.lat, g.lon) @ R_EI(planet, t) @ R_IB(x)
    return dcm_to_euler321(R_VB)


def initial_state(
    planet: Planet,
    *,
    lat,
    lon,
    alt,
    v_NED,
    euler,
    omega_B,
    rates: str = "inertial",
    attitude: str = "quaternion",
    t0=0.0,
    north=0.0,
    east=0.0,
) -> State:
    """A state from local terms.

    Arguments:
        planet: the planet.
        lat, lon: geodetic latitude and longitude [rad] (ignored on a flat Earth).
        alt: geodetic height [m].
        v_NED: (3,) Earth-relative velocity in the local NED frame [m/s].
        euler: (3,) relative 3-2-1 Euler angles ``(φ, θ, ψ)`` of B w.r.t. V [rad].
        omega_B: (3,) body rates [rad/s]: inertial (``rates="inertial"``, as in the NESC
            cases) or relative to the rotating Earth (``rates="relative"``).
        attitude: ``"quaternion"`` (default) or ``"euler"`` (the paper's equation 4 state).
        t0: epoch offset [s]: the time at which E has rotated by ω_e t0 from I.
        north, east: on a flat Earth, the initial position on the ground plane [m].

    Returns:
        A :class:`State`.
    """
    args, static = initial_state_arguments(
        planet, lat=lat, lon=lon, alt=alt, v_NED=v_NED, euler=euler, omega_B=omega_B,
        rates=rates, attitude=attitude, t0=t0, north=north, east=east)
    return initial_state_program(*args, **static)


def initial_state_arguments(planet: Planet, *, lat, lon, alt, v_NED, euler, omega_B,
                            rates: str = "inertial", attitude: str = "quaternion", t0=0.0,
                            north=0.0, east=0.0) -> tuple[tuple, dict]:
    """:func:`initial_state`'s arguments checked and converted: ``(args, static)`` for
    ``initial_state_program(*args, **static)`` (the command line runs it as a kept program).

    Raises:
        RuntimeError: JAX's double precision is off.
        ValueError: an unknown ``rates`` or ``attitude``.
    """
    _check_choices(rates, attitude)
    f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    return ((planet, f(lat), f(lon), f(alt), f(v_NED), f(euler), f(omega_B), f(t0), f(north),
             f(east)), dict(rates=rates, attitude=attitude))


def _check_choices(rates, attitude) -> None:
    require_x64()
    if rates not in ("inertial", "relative"):
        raise ValueError(f"rates={rates!r} is not one of ('inertial', 'relative')")
    if attitude not in ("quaternion", "euler"):
        raise ValueError(f"attitude={attitude!r} is not one of ('quaternion', 'euler')")


# one compiled program: run eagerly (a case being loaded), the frame chain below is some forty
# small operations, each a compile of its own
@functools.partial(jax.jit, static_argnames=("rates", "attitude"))
def initial_state_program(planet, lat, lon, alt, v_NED, euler, omega_B, t0, north, east, *,
                          rates, attitude) -> State:
    """The compiled body of :func:`initial_state` (arguments from
    :func:`initial_state_arguments`)."""
    if planet.is_flat:
        r_E = jnp.stack([north, east, -alt])
    else:
        r_E = geodetic_to_ecef(planet, lat, lon, alt)
    R_IE = R_EI(planet, t0).T
    R_EV = R_VE(planet, lat, lon).T
    R_VB = euler321_to_dcm(euler[0], euler[1], euler[2])
    R_IB_ = R_IE @ R_EV @ R_VB
    r_I = R_IE @ r_E
    # inertial velocity = Earth-relative velocity + ω_e × r
    v_I = R_IE @ (R_EV @ v_NED) + jnp.cross(omega_IE_I(planet), r_I)
    v_B = R_IB_.T @ v_I
    if rates == "relative":
        omega_B = omega_B + R_IB_.T @ omega_IE_I(planet)
    att = dcm_to_quat(R_IB_) if attitude == "quaternion" else dcm_to_euler321(R_IB_)
    return State(r_I=r_I, v_B=v_B, att=att, omega_B=omega_B)


def initial_state_numpy(planet: Planet, *, lat, lon, alt, v_NED, euler, omega_B,
                        rates: str = "inertial", attitude: str = "quaternion", t0=0.0,
                        north=0.0, east=0.0) -> State:
    """:func:`initial_state` on concrete values, in numpy: the same formulas in the same order
    (paper eqs. 5, 14, 18, 24; Shepperd's quaternion), equal to the JAX program's to
    round-off, without compiling or running a program (the command line loads a case with
    it: that program costs more to read and start than the whole arithmetic). Leaves are
    ``numpy`` float64 arrays; the arguments and errors are :func:`initial_state`'s."""
    _check_choices(rates, attitude)
    f = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
    lat, lon, alt, v_NED, euler, omega_B, t0, north, east = map(
        f, (lat, lon, alt, v_NED, euler, omega_B, t0, north, east))
    eye, o = np.eye(3), 0.0
    if planet.is_flat:  # I = E = V: a fixed NED frame on the ground
        r_E, R_IE, R_EV, w_I = np.stack([north, east, -alt]), eye, eye, np.zeros(3)
    else:
        a, fl, w = f(planet.a_m), f(planet.f), f(planet.omega_rad_s)
        e2 = fl * (2.0 - fl)
        sp, cp, sl, cl = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
        N = a / np.sqrt(1.0 - e2 * sp * sp)  # geodetic_to_ecef
        r_E = np.stack([(N + alt) * cp * cl, (N + alt) * cp * sl, (N * (1.0 - e2) + alt) * sp])
        c, s = np.cos(w * t0), np.sin(w * t0)
        R_IE = np.array([[c, s, o], [-s, c, o], [o, o, 1.0]]).T  # R_EI(t0).T, eq. 18
        R_EV = np.array([[-sp * cl, -sp * sl, cp], [-sl, cl, o], [-cp * cl, -cp * sl, -sp]]).T
        w_I = np.stack([0.0 * w, 0.0 * w, w])  # omega_IE_I
    R_VB = _rot_z(euler[2]) @ _rot_y(euler[1]) @ _rot_x(euler[0])  # eq. 5
    R_IB_ = R_IE @ R_EV @ R_VB
    r_I = R_IE @ r_E
    v_I = R_IE @ (R_EV @ v_NED) + np.cross(w_I, r_I)  # eq. 24
    v_B = R_IB_.T @ v_I
    if rates == "relative":
        omega_B = omega_B + R_IB_.T @ w_I
    att = _dcm_to_quat(R_IB_) if attitude == "quaternion" else _dcm_to_euler321(R_IB_)
    return State(r_I=r_I, v_B=v_B, att=att, omega_B=omega_B)


# numpy twins of sixdof_jax.core.rotations' rot_x, rot_y, rot_z, dcm_to_quat, dcm_to_euler321
def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _dcm_to_quat(R):
    d = np.array([1.0 + R[0, 0] + R[1, 1] + R[2, 2], 1.0 + R[0, 0] - R[1, 1] - R[2, 2],
                  1.0 - R[0, 0] + R[1, 1] - R[2, 2], 1.0 - R[0, 0] - R[1, 1] + R[2, 2]])
    k = int(np.argmax(d))
    s = 2.0 * np.sqrt(max(d[k], 1e-300))
    a, b, c = (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    u, v, w = (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s
    q = np.array([[s / 4, a, b, c], [a, s / 4, u, v], [b, u, s / 4, w], [c, v, w, s / 4]][k])
    q = -q if q[0] < 0.0 else q
    n = np.sqrt(np.sum(q * q))
    return q / n if n > 0.0 else q * 0.0


def _dcm_to_euler321(R):
    psi = np.arctan2(R[1, 0], R[0, 0]) if (R[1, 0] != 0.0 or R[0, 0] != 0.0) else 0.0
    Rp = _rot_z(psi).T @ R
    return np.array([np.arctan2(-Rp[1, 2], Rp[1, 1]), np.arctan2(-Rp[2, 0], Rp[0, 0]), psi])
