"""Equations of motion, paper equations (1)–(4), with the attitude as a quaternion or Euler angles.

In body axes, with the inertial velocity ``v_B`` and inertial rates ``ω_B`` (paper section II):

* (1) ``v̇_B = (F_B − ṁ v_B)/m − ω_B × v_B``, ``F_B`` = aero + gravity ``m R_BI g_I``; a
  vehicle with a motor (:mod:`sixdof_jax.core.propulsion`) adds its thrust to ``F_B`` (and
  its moment to ``M_B``) instead of the ``−ṁ v_B`` term, which the thrust already holds;
* (2) ``ṙ_I = R_IB v_B``;
* (3) ``ω̇_B = I_B⁻¹ (M_B − ω_B × (I_B ω_B) − İ_B ω_B)``;
* (4) Euler-angle rates, or ``q̇_IB = ½ q_IB ⊗ [0, ω_B]`` for the default quaternion state.

On a rotating planet these hold in the inertial frame; Earth rate enters only through the
frames (air-relative velocity, geodesy), never as a fictitious force.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sixdof_jax.aero.base import AeroContext, AeroResult, frame_reference, loads_B
from sixdof_jax.core.airdata import AirData, R_IB_rows, air_data
from sixdof_jax.env.frames import cfd_pose
from sixdof_jax.env.planet import gravity_I
from sixdof_jax.core.rotations import euler321_rates, matTvec, matvec, quat_derivative
from sixdof_jax.core.state import State

__all__ = ["Loads", "aero_coefficients", "state_derivative"]


class Loads(NamedTuple):
    F_aero_B: jax.Array  #: (3,) aerodynamic force in B [N]
    M_aero_B: jax.Array  #: (3,) aerodynamic moment about the CG in B [N m]
    g_I: jax.Array  #: (3,) gravitational acceleration in I [m/s^2]


def aero_coefficients(model, x: State, t, step, dt,
                      ad: AirData | None = None) -> tuple[AeroResult, AirData]:
    """Ask the model's aero for its coefficients at state ``x`` (one oracle call); ``ad``:
    the air data at ``(x, t)`` when the caller has formed them already."""
    if ad is None:
        ad = air_data(model, x, t, model.rates)
    pose = None
    ref = frame_reference(model.aero)  # anywhere in the tree (a Callback inside Sum)
    if ref is not None:  # a CFD oracle: send the grid pose too (frame chain, eqs. 11-24)
        pose = cfd_pose(model.planet, x, t, ref)
    ctx = AeroContext(t=t, step=step, dt=dt, pose=pose, v_air_B=ad.v_air_B, alt=ad.alt)
    res = model.aero(ad.fc, ctx)
    # computed once: without the barrier XLA fuses the coefficients (an angle-based model's
    # trigonometry included) into each of their consumers, the force, the moment and the
    # saved value, and evaluates them three times per step (docs/speed.md)
    return AeroResult(jax.lax.optimization_barrier(res.C), res.status), ad


def _Ivec(I, w):
    """``I_B ω`` for a (3, 3) inertia or (3,) principal moments (a static shape)."""
    return I * w if I.ndim == 1 else matvec(I, w)


def _solve3(A, b):
    """``A⁻¹ b`` for a 3×3 matrix by the adjugate (cheaper than a LAPACK call per stage), or
    ``b / A`` for (3,) principal moments."""
    if A.ndim == 1:
        return b / A
    c0, c1, c2 = jnp.cross(A[1], A[2]), jnp.cross(A[2], A[0]), jnp.cross(A[0], A[1])
    return matvec(jnp.stack([c0, c1, c2], axis=1), b) / jnp.dot(A[0], c0)


def _gravity_B(planet, x: State, g_I):
    """``R_BI g_I``; for uniform gravity ``[0, 0, g0]`` that is g0 times the third row of
    ``R_IB`` (a static choice: the products with the zero components are not formed)."""
    R = R_IB_rows(x)
    if planet.gravity == "uniform":
        return planet.g0_m_s2 * jnp.stack([R[2][0], R[2][1], R[2][2]])
    return matTvec(R, g_I)


def state_derivative(model, x: State, t, C, ad: AirData | None = None,
                     extra_B=None) -> tuple[State, Loads]:
    """``Ẋ = f(X, t)`` (paper eq. 6) for given aero coefficients ``C`` (6,).

    ``extra_B``: an optional extra body load ``(F_B, M_B)`` [N, N m about the CG, B axes]
    added to the aero load (RCS jet thrust, :mod:`sixdof_jax.cfd.jets`; held loads).

    The coefficients are an argument so that the integrator can hold them across the RK4
    stages (frozen aero) or re-evaluate them per stage. The dynamic pressure, gravity and the
    atmosphere are always evaluated at ``(x, t)``.
    """
    veh = model.vehicle
    if ad is None:  # the caller's, when it has asked the aero at this (x, t) already
        ad = air_data(model, x, t, model.rates)
    F_aero_B, M_aero_B = loads_B(C, ad.fc.Q, veh.S_m2, veh.L_axes_m)
    if extra_B is not None:
        F_aero_B, M_aero_B = F_aero_B + extra_B[0], M_aero_B + extra_B[1]
    g_I = gravity_I(model.planet, x.r_I)
    m = veh.mass(t)
    I_B = veh.inertia(t)
    w = x.omega_B
    # (1), gravity as a body force m g (R_BI g_I = R_IB^T g_I); ṁ and İ vanish after
    # burnout (BurningVehicle.mass_rate / inertia_rate)
    F_B = F_aero_B - veh.mass_rate(t) * x.v_B if veh.burns else F_aero_B
    M_T = None
    if hasattr(veh, "thrust_loads"):  # a motor: the thrust is the exhaust's force, so (1)
        F_T, M_T = veh.thrust_loads(t, ad)  # has no -ṁ v term (core/propulsion.py)
        F_B = F_aero_B + F_T
    v_dot = F_B / m + _gravity_B(model.planet, x, g_I) - jnp.cross(w, x.v_B)
    # (2): R_IB v_B, which air_data has already formed
    r_dot = ad.v_I
    # (3); a solve rather than an explicit inverse
    M_B = M_aero_B - jnp.cross(w, _Ivec(I_B, w))
    if M_T is not None:
        M_B = M_B + M_T
    if veh.burns:  # the vehicle's type: no İ_B term to form otherwise
        M_B = M_B - matvec(veh.inertia_rate(t), w)
    w_dot = _solve3(I_B, M_B)
    # (4) or its quaternion form
    att_dot = quat_derivative(x.att, w) if x.uses_quaternion else euler321_rates(x.att, w)
    return State(r_I=r_dot, v_B=v_dot, att=att_dot, omega_B=w_dot), Loads(F_aero_B, M_aero_B, g_I)
