"""Substep interpolation for Δt = k·Δt_fs (paper section III.D.5, equations 29–34).

The propagator steps Δt; the flow solver steps Δt_fs = Δt/k and needs a grid pose at each of
its k substeps. Between two accepted states ``X_a = X(t_a)`` and ``X_b = X(t_a + Δt)`` we build
a curve on ``u = (t − t_a)/Δt ∈ [0, 1]``:

* **position** (CG in I): per component, the cubic Hermite of equations (29)–(30) on
  ``r_a, r_b`` and the end velocities scaled by Δt (``dr/du = Δt dr/dt``, docs/design.md
  section 4). ``order="quintic"``: the quintic Hermite that also matches the end accelerations
  (``d²r/du² = Δt² d²r/dt²``).
* **attitude** (``q_IB``): the cumulative Bézier curve of Kim, Kim & Shin (equations 31–34) with
  the errata of docs/design.md section 4,
  ``q(u) = q_0 ⊗ Π_{i=1..n} exp(ω_i β̃_i(u))``, ``ω_i = log(q_{i−1}⁻¹ ⊗ q_i)``,
  ``β̃_i(u) = Σ_{j=i..n} C(n, j) (1−u)^{n−j} u^j``. Cubic (n = 3): ``q_1 = q_a ⊗ exp(ω_a Δt/6)``,
  ``q_2 = q_b ⊗ exp(−ω_b Δt/6)`` with body-frame ω, so the end rates match
  ``q̇ = ½ q ⊗ [0, ω]`` exactly. Quintic (n = 5), derived here because the paper has no C²
  curve: at u = 0 the expansion ``β̃_1 = 5u − 10u² + …``, ``β̃_2 = 10u² + …`` gives
  ``q_0⁻¹ q'' = 25 v_1² − 20 v_1 + 20 v_2``, and matching ``¼ Ω² + ½ Ω'`` (``Ω = ω Δt``,
  ``Ω' = ω̇ Δt²``, pure quaternions) needs ``v_1 = Ω_a/10`` and ``v_2 = v_1 + Ω'_a/40``. At
  u = 1, by the mirror argument, ``v_5 = Ω_b/10`` and ``v_4 = v_5 − q(v_5) Ω'_b/40 q(v_5)⁻¹``
  with ``q(v) = exp(v)`` (the end rate derivative seen through the last control rotation).

The cubic pair is C¹ across knots (value and first derivative of position and attitude match;
the second derivative jumps). The quintic pair is C² when both intervals that meet at a knot use
the same end acceleration there, which the coupled driver (:mod:`sixdof_jax.cfd.coupled`)
guarantees by carrying it from one step to the next. ``tests/cfd/test_interpolate.py`` measures
both, and the convergence orders against a fine-step propagation: position O(Δt⁴) (cubic) and
O(Δt⁶) (quintic); attitude O(Δt³) for both curves when the rate vector turns (the product of
exponentials leaves Baker–Campbell–Hausdorff commutator terms of O(Δt³) that no end condition
removes; the quintic's constant is smaller), exact for a constant spin.

Velocities at a substep are the curve's own derivatives (``v_I = r'(u)/Δt``,
``ω_B = 2 vec(q⁻¹ q'(u))/Δt``), so the pose sent to the CFD is consistent with the path.
Everything is a jit/vmap/grad-safe kernel on one vehicle.
"""

from __future__ import annotations

from math import comb

import jax
import jax.numpy as jnp

from sixdof_jax.env.frames import FrameReference, cfd_pose, grid_transform_nd
from sixdof_jax.core.rotations import quat_conj, quat_exp, quat_log, quat_mul, quat_to_dcm
from sixdof_jax.core.state import State

__all__ = [
    "ORDERS",
    "cumulative_basis",
    "hermite3",
    "hermite5",
    "quat_bezier3",
    "quat_bezier5",
    "interpolate_state",
    "state_rates",
    "end_accelerations",
    "substep_states",
    "substep_poses",
]

ORDERS = ("cubic", "quintic")


def cumulative_basis(n: int, u):
    """Cumulative Bernstein basis ``β̃_i(u) = Σ_{j=i..n} C(n,j)(1−u)^{n−j}u^j``, i = 1..n.

    Equation (32) with the erratum of docs/design.md section 4. -> (n,) array.
    """
    B = [comb(n, j) * (1.0 - u) ** (n - j) * u**j for j in range(n + 1)]
    return jnp.stack([sum(B[i:]) for i in range(1, n + 1)])


def hermite3(pa, pb, da, db, u):
    """Cubic Hermite on u ∈ [0, 1] (equations 29–30). ``da``, ``db`` are dp/du = Δt dp/dt."""
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return h00 * pa + h10 * da + h01 * pb + h11 * db


def hermite5(pa, pb, da, db, dda, ddb, u):
    """Quintic Hermite on u ∈ [0, 1]: values, first (``Δt ṗ``), second (``Δt² p̈``) u-derivatives."""
    u2, u3, u4, u5 = u**2, u**3, u**4, u**5
    h0 = 1 - 10 * u3 + 15 * u4 - 6 * u5
    h1 = u - 6 * u3 + 8 * u4 - 3 * u5
    h2 = 0.5 * (u2 - 3 * u3 + 3 * u4 - u5)
    h3 = 0.5 * (u3 - 2 * u4 + u5)
    h4 = -4 * u3 + 7 * u4 - 3 * u5
    h5 = 10 * u3 - 15 * u4 + 6 * u5
    return h0 * pa + h1 * da + h2 * dda + h3 * ddb + h4 * db + h5 * pb


def _pure(v):
    return jnp.concatenate([jnp.zeros(1, dtype=v.dtype), v])


def _short_log(q):
    """log of a unit quaternion the short way round (q and −q are the same rotation)."""
    return quat_log(jnp.where(q[0] < 0.0, -q, q))


def _same_hemisphere(qa, qb):
    return jnp.where(jnp.dot(qa, qb) < 0.0, -qb, qb)


def _cumulative_curve(q0, vs, u):
    beta = cumulative_basis(len(vs), u)
    q = q0
    for i, v in enumerate(vs):
        q = quat_mul(q, quat_exp(v * beta[i]))
    return q


def quat_bezier3(qa, qb, Om_a, Om_b, u):
    """Cumulative cubic Bézier quaternion curve (equations 31–34, errata applied).

    Arguments:
        qa, qb: (4,) end quaternions ``q_IB``.
        Om_a, Om_b: (3,) end body rates times Δt, ``ω Δt`` [rad].
        u: curve parameter in [0, 1].

    Returns:
        (4,) unit quaternion.
    """
    qb = _same_hemisphere(qa, qb)
    q1 = quat_mul(qa, quat_exp(Om_a / 6.0))
    q2 = quat_mul(qb, quat_exp(-Om_b / 6.0))
    vs = (Om_a / 6.0, _short_log(quat_mul(quat_conj(q1), q2)), Om_b / 6.0)
    return _cumulative_curve(qa, vs, u)


def quat_bezier5(qa, qb, Om_a, Om_b, dOm_a, dOm_b, u):
    """Cumulative quintic Bézier quaternion curve matching end rates and rate derivatives.

    Arguments:
        qa, qb: (4,) end quaternions.
        Om_a, Om_b: (3,) ``ω Δt`` at the ends (body axes) [rad].
        dOm_a, dOm_b: (3,) ``ω̇ Δt²`` at the ends (body axes) [rad].
        u: curve parameter in [0, 1].

    Returns:
        (4,) unit quaternion (see the module docstring for the control points).
    """
    qb = _same_hemisphere(qa, qb)
    v1 = Om_a / 10.0
    v2 = v1 + dOm_a / 40.0
    v5 = Om_b / 10.0
    e5 = quat_exp(v5)
    v4 = v5 - quat_mul(quat_mul(e5, _pure(dOm_b / 40.0)), quat_conj(e5))[1:]
    q2 = quat_mul(quat_mul(qa, quat_exp(v1)), quat_exp(v2))
    q3 = quat_mul(quat_mul(qb, quat_conj(e5)), quat_exp(-v4))
    vs = (v1, v2, _short_log(quat_mul(quat_conj(q2), q3)), v4, v5)
    return _cumulative_curve(qa, vs, u)


def _check_order(order):
    if order not in ORDERS:
        raise ValueError(f"order={order!r} is not one of {ORDERS}")


def _curve(xa: State, xb: State, dt, order, acc_a, acc_b):
    """(r_I(u), q_IB(u)) as functions of u."""
    _check_order(order)
    if not (xa.uses_quaternion and xb.uses_quaternion):
        raise ValueError("substep interpolation needs quaternion states (attitude = 'quaternion')")
    va = quat_to_dcm(xa.att) @ xa.v_B
    vb = quat_to_dcm(xb.att) @ xb.v_B
    if order == "quintic":
        if acc_a is None or acc_b is None:
            raise ValueError("order='quintic' needs the end accelerations acc_a and acc_b "
                             "((a_I, omega_dot_B) pairs, see end_accelerations)")
        (aa, wda), (ab, wdb) = acc_a, acc_b
        dt2 = dt * dt

        def r(u):
            return hermite5(xa.r_I, xb.r_I, dt * va, dt * vb, dt2 * aa, dt2 * ab, u)

        def q(u):
            return quat_bezier5(xa.att, xb.att, dt * xa.omega_B, dt * xb.omega_B,
                                dt2 * wda, dt2 * wdb, u)
    else:
        def r(u):
            return hermite3(xa.r_I, xb.r_I, dt * va, dt * vb, u)

        def q(u):
            return quat_bezier3(xa.att, xb.att, dt * xa.omega_B, dt * xb.omega_B, u)
    return r, q


def state_rates(r_fn, q_fn, u, dt):
    """State on the curve at u, with velocities from the curve's own u-derivatives."""
    u = jnp.asarray(u, dtype=float)
    r, dr = jax.jvp(r_fn, (u,), (jnp.ones_like(u),))
    q, dq = jax.jvp(q_fn, (u,), (jnp.ones_like(u),))
    omega_B = 2.0 * quat_mul(quat_conj(q), dq)[1:] / dt
    v_B = quat_to_dcm(q).T @ (dr / dt)
    return State(r_I=r, v_B=v_B, att=q, omega_B=omega_B)


def interpolate_state(xa: State, xb: State, dt, u, *, order: str = "cubic", acc_a=None,
                      acc_b=None) -> State:
    """The interpolated state at ``t_a + u Δt``.

    Arguments:
        xa, xb: states at ``t_a`` and ``t_a + dt`` (quaternion attitude).
        dt: the propagator step Δt [s].
        u: curve parameter in [0, 1] (scalar).
        order: ``"cubic"`` (paper, C¹) or ``"quintic"`` (C²).
        acc_a, acc_b: for ``"quintic"``, ``(a_I, omega_dot_B)`` at each end: the CG's
            inertial acceleration in I [m/s²] and the body angular acceleration in B [rad/s²]
            (:func:`end_accelerations`).

    Returns:
        A :class:`~sixdof_jax.core.state.State`.

    Raises:
        ValueError: an unknown order, Euler-angle states, or missing accelerations.
    """
    r_fn, q_fn = _curve(xa, xb, dt, order, acc_a, acc_b)
    return state_rates(r_fn, q_fn, u, dt)


def end_accelerations(model, x: State, t, C, extra_B=None):
    """``(a_I, ω̇_B)`` at a state from the equations of motion with coefficients ``C``.

    Arguments:
        model: the :class:`~sixdof_jax.core.model.Model`.
        x: the state; t: its time [s].
        C: (6,) aero coefficients to use (the latest the oracle gave).
        extra_B: optional extra body load ``(F_B, M_B)`` (jets).

    Returns:
        ``(a_I, omega_dot_B)``: (3,) inertial CG acceleration in I, (3,) body angular
        acceleration in B.
    """
    from sixdof_jax.core.eom import state_derivative

    dx = state_derivative(model, x, t, C, extra_B=extra_B)[0]
    R = quat_to_dcm(x.att)
    return R @ (dx.v_B + jnp.cross(x.omega_B, x.v_B)), dx.omega_B


def substep_states(xa: State, xb: State, dt, k: int, *, order: str = "cubic", acc_a=None,
                   acc_b=None) -> State:
    """The k substep states at ``u_j = j/k``, j = 1..k (the last is ``xb`` to round-off).

    Returns:
        A :class:`~sixdof_jax.core.state.State` with a leading (k,) axis.
    """
    r_fn, q_fn = _curve(xa, xb, dt, order, acc_a, acc_b)
    us = jnp.arange(1, k + 1, dtype=float) / k
    return jax.vmap(lambda u: state_rates(r_fn, q_fn, u, dt))(us)


def substep_poses(planet, xa: State, xb: State, t_a, dt, k: int, ref: FrameReference, *,
                  order: str = "cubic", acc_a=None, acc_b=None):
    """The CFD poses at the k flow-solver substeps ``t_a + j Δt/k``, j = 1..k.

    Arguments:
        planet: the planet; xa, xb, dt, k, order, acc_a, acc_b: as :func:`substep_states`.
        t_a: time of ``xa`` [s].
        ref: the frame chain's :class:`~sixdof_jax.env.frames.FrameReference`.

    Returns:
        ``(poses, T_nd)``: a :class:`~sixdof_jax.env.frames.CFDPose` with a leading (k,) axis
        and the (k, 4, 4) grid transforms (grid units, grid → O) of
        :func:`~sixdof_jax.env.frames.grid_transform_nd`.
    """
    xs = substep_states(xa, xb, dt, k, order=order, acc_a=acc_a, acc_b=acc_b)
    ts = t_a + dt * jnp.arange(1, k + 1, dtype=float) / k
    poses = jax.vmap(lambda x, t: cfd_pose(planet, x, t, ref))(xs, ts)
    return poses, jax.vmap(grid_transform_nd)(poses)

