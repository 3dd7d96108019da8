"""Tests for sixdof_jax.cfd.interpolate: substep poses for Δt = k·Δt_fs (eqs 29–34, errata).

References: exact end conditions (values, velocities, rates, accelerations) of the curves'
own construction read back by automatic derivatives; the closed form of a constant-rate spin
(``q_a exp(ω Δt u / 2)``, which the cumulative curves reproduce because
``Σ_i β̃_i(u) = n u``); a fine-step classical RK4 propagation of the ANF surrogate (independent
of the interpolation) as the true sub-trajectory, with the order fitted against Hermite theory
(cubic error O(Δt⁴), quintic O(Δt⁶)); and the frame chain itself for the substep poses.
"""

from functools import partial

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
import jax
import jax.numpy as jnp

from tests.helpers import flat_model

from sixdof_jax.aero import Surrogate
from sixdof_jax.cfd import interpolate as ip
from sixdof_jax.env.frames import cfd_pose, grid_transform_nd, make_reference
from sixdof_jax.core.eom import aero_coefficients
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.rotations import quat_exp, quat_mul, quat_to_dcm
from sixdof_jax.core.state import State
from sixdof_jax.env.kinematics import initial_state

MODEL = flat_model(Surrogate.default("anf"))
X0 = initial_state(MODEL.planet, lat=0.0, lon=0.0, alt=1000.0, v_NED=[680.0, 0.0, 0.0],
                   euler=[0.1, np.radians(4.0), np.radians(-2.0)], omega_B=[60.0, 8.0, -5.0])
N_FINE = 32  # fine steps per interval of the truth


@jax.jit
def _fine(dt):
    """Classical RK4 over two intervals of N_FINE steps of dt (the truth)."""
    return propagate(MODEL, X0, dt=dt, n_steps=2 * N_FINE, scheme="standard", stop_alt_m=None).x


def _take(xs, i):
    return jax.tree.map(lambda a: a[i], xs)


@jax.jit
def _acc(x, t):
    C = aero_coefficients(MODEL, x, t, 0, 1.0)[0].C
    return ip.end_accelerations(MODEL, x, t, C)


@partial(jax.jit, static_argnames="quintic")
def _curve_derivs(xa, xb, dt, u, acc_a, acc_b, quintic):
    """(r, dr/dt, d²r/dt², q, ω, dω/dt) of the interval curve at u."""
    r_fn, q_fn = ip._curve(xa, xb, dt, "quintic", acc_a, acc_b) if quintic else \
        ip._curve(xa, xb, dt, "cubic", None, None)
    one = jnp.ones(())

    def dr(u):
        return jax.jvp(r_fn, (u,), (one,))[1]

    def omega(u):
        q, dq = jax.jvp(q_fn, (u,), (one,))
        return 2.0 * quat_mul(jnp.array([1.0, -1.0, -1.0, -1.0]) * q, dq)[1:] / dt

    return (r_fn(u), dr(u) / dt, jax.jvp(dr, (u,), (one,))[1] / dt**2, q_fn(u), omega(u),
            jax.jvp(omega, (u,), (one,))[1] / dt)


@partial(jax.jit, static_argnums=(3, 4))
def _substeps(xa, xb, H, k, order, acc_a, acc_b):
    return ip.substep_states(xa, xb, H, k, order=order, acc_a=acc_a, acc_b=acc_b)


def _angle(qa, qb):
    d = np.abs(np.sum(np.asarray(qa) * np.asarray(qb), axis=-1)).clip(max=1.0)
    return 2.0 * np.arccos(d)


@pytest.fixture(scope="module")
def truth():
    H = 2e-3
    xs = _fine(H / N_FINE)
    return H, xs


def test_endpoints_rates_and_unit_norm(truth):
    H, xs = truth
    xa, xb = _take(xs, 0), _take(xs, N_FINE)
    acc_a, acc_b = _acc(xa, 0.0), _acc(xb, H)
    for quintic in (False, True):
        r0, v0, a0, q0, w0, wd0 = _curve_derivs(xa, xb, H, 0.0, acc_a, acc_b, quintic)
        r1, v1, a1, q1, w1, wd1 = _curve_derivs(xa, xb, H, 1.0, acc_a, acc_b, quintic)
        R = quat_to_dcm
        np.testing.assert_allclose(r0, xa.r_I, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r1, xb.r_I, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v0, R(xa.att) @ xa.v_B, rtol=0, atol=1e-9)
        np.testing.assert_allclose(v1, R(xb.att) @ xb.v_B, rtol=0, atol=1e-9)
        assert _angle(q0, xa.att) < 1e-7 and _angle(q1, xb.att) < 1e-7  # arccos: ~sqrt(eps)
        np.testing.assert_allclose(q0, xa.att, rtol=0, atol=1e-15)
        np.testing.assert_allclose(q1, xb.att if np.dot(xa.att, xb.att) > 0 else -xb.att,
                                   rtol=0, atol=1e-14)
        np.testing.assert_allclose(w0, xa.omega_B, rtol=0, atol=1e-10)
        np.testing.assert_allclose(w1, xb.omega_B, rtol=0, atol=1e-10)
        if quintic:  # the C² option also matches the end accelerations
            np.testing.assert_allclose(a0, acc_a[0], rtol=1e-10, atol=1e-8)
            np.testing.assert_allclose(a1, acc_b[0], rtol=1e-10, atol=1e-8)
            np.testing.assert_allclose(wd0, acc_a[1], rtol=1e-9, atol=1e-6)
            np.testing.assert_allclose(wd1, acc_b[1], rtol=1e-9, atol=1e-6)
        q_in = _interior(xa, xb, H, acc_a, acc_b, quintic)[1]  # 31 interior points
        assert np.max(np.abs(np.linalg.norm(q_in, axis=1) - 1.0)) < 1e-14


def test_constant_spin_is_reproduced_exactly():
    """Σ β̃_i = n u: with commuting end rates the curve is the exact spin q_a exp(Ω u/2)."""
    qa = quat_exp(jnp.array([0.1, -0.2, 0.3]))
    w = jnp.array([3.0, -1.0, 2.0])
    H = 0.2
    qb = quat_mul(qa, quat_exp(0.5 * w * H))
    for u in (0.13, 0.5, 0.77):
        exact = quat_mul(qa, quat_exp(0.5 * w * H * u))
        np.testing.assert_allclose(ip.quat_bezier3(qa, qb, w * H, w * H, u), exact, atol=1e-15)
        np.testing.assert_allclose(
            ip.quat_bezier5(qa, qb, w * H, w * H, jnp.zeros(3), jnp.zeros(3), u), exact,
            atol=1e-15)
    for n in (3, 5):
        np.testing.assert_allclose(jnp.sum(ip.cumulative_basis(n, 0.37)), n * 0.37, atol=1e-15)


def test_continuity_across_a_knot_is_measured(truth):
    """Cubic: C¹ (2nd derivative jumps); quintic with a shared end acceleration: C²."""
    H, xs = truth
    x0, x1, x2 = _take(xs, 0), _take(xs, N_FINE), _take(xs, 2 * N_FINE)
    a0, a1, a2 = _acc(x0, 0.0), _acc(x1, H), _acc(x2, 2 * H)
    rows = {}
    for name, quintic in (("cubic", False), ("quintic", True)):
        A = _curve_derivs(x0, x1, H, 1.0, a0, a1, quintic)
        B = _curve_derivs(x1, x2, H, 0.0, a1, a2, quintic)
        rel = lambda i: float(np.linalg.norm(A[i] - B[i]) / np.linalg.norm(B[i]))  # noqa: E731
        rows[name] = dict(dr=rel(1), d2r=rel(2), omega=rel(4), domega=rel(5))
    print("\nrelative jumps across the knot at t = H (H = 2 ms, ANF at Mach 2):")
    print(f"{'':8} {'dr/dt':>10} {'d2r/dt2':>10} {'omega':>10} {'domega/dt':>10}")
    for name, r in rows.items():
        print(f"{name:8} {r['dr']:10.2e} {r['d2r']:10.2e} {r['omega']:10.2e} {r['domega']:10.2e}")
    c, q = rows["cubic"], rows["quintic"]
    assert c["dr"] < 1e-13 and c["omega"] < 1e-12  # C¹
    assert c["d2r"] > 1e-4 and c["domega"] > 1e-4  # but not C² (measured 6e-4, 1.2e-3)
    assert max(q.values()) < 1e-10  # C² (measured 3e-14)


def test_substep_poses_are_the_frame_chain_of_the_substep_states(truth):
    H, xs = truth
    xa, xb = _take(xs, 0), _take(xs, N_FINE)
    ref = make_reference(MODEL.planet, X0, 0.0, r_cg_F=[0.165, 0.0, 0.0], L_grid=1.0,
                         L_ref=0.03, a_ref=340.0)
    k = 4
    poses, T = jax.jit(lambda a, b: ip.substep_poses(MODEL.planet, a, b, 0.0, H, k, ref))(xa, xb)
    sub = _substeps(xa, xb, H, k, "cubic", None, None)
    for j in range(k):
        p = cfd_pose(MODEL.planet, _take(sub, j), (j + 1) * H / k, ref)
        np.testing.assert_allclose(T[j], grid_transform_nd(p), rtol=0, atol=1e-9)
        np.testing.assert_allclose(poses.v_g_O[j], p.v_g_O, rtol=0, atol=1e-9)
    # the last substep is the end state's own pose
    p_end = cfd_pose(MODEL.planet, xb, H, ref)
    np.testing.assert_allclose(T[-1], grid_transform_nd(p_end), rtol=0, atol=1e-9)


@partial(jax.jit, static_argnames="quintic")
def _interior(xa, xb, H, acc_a, acc_b, quintic):
    us = jnp.arange(1, N_FINE) / N_FINE
    out = jax.vmap(lambda u: _curve_derivs(xa, xb, H, u, acc_a, acc_b, quintic))(us)
    return out[0], out[3]


def _errors(H, quintic):
    xs = _fine(H / N_FINE)
    xa, xb = _take(xs, 0), _take(xs, N_FINE)
    r, q = _interior(xa, xb, H, _acc(xa, 0.0), _acc(xb, H), quintic)
    true = _take(xs, slice(1, N_FINE))
    return (float(np.max(np.linalg.norm(r - true.r_I, axis=1))),
            float(np.max(_angle_small(q, true.att))))


def _angle_small(qa, qb):
    """Rotation angle between quaternions, accurate for tiny angles (vector part of qa* qb)."""
    conj = jnp.array([1.0, -1.0, -1.0, -1.0])
    d = jax.vmap(lambda a, b: quat_mul(conj * a, b))(qa, qb)
    return 2.0 * np.arcsin(np.clip(np.linalg.norm(np.asarray(d)[:, 1:], axis=1), 0, 1))


@pytest.mark.slow
def test_interpolation_converges_at_the_orders_theory_gives():
    """Position: cubic Hermite O(Δt⁴), quintic O(Δt⁶). Attitude: O(Δt³) for both curves.

    Why 3 for the attitude: the cumulative curve is a product of exponentials
    ``exp(v_1 β̃_1) exp(v_2 β̃_2) …`` with ``|v_i| = O(Δt)``. Where the rate keeps its direction
    the factors commute and the curve is the polynomial ``exp(Σ v_i β̃_i)`` (exact for a constant
    spin, test above); where it turns, the Baker–Campbell–Hausdorff commutators
    ``½ β̃_i β̃_j [v_i, v_j]`` are O(Δt · Δt²) (``v_j − v_i = O(Δt²)``) with a profile in u that
    the end conditions (value, rate, and for the quintic also rate derivative) do not remove, so
    the error is O(Δt³) for the cubic and the quintic alike; the quintic's constant is smaller.
    (The ANF here rolls at 60 rad/s while pitching: the rate turns.)
    """
    Hs = np.array([4e-3, 2e-3, 1e-3])
    out = {}
    for name, quintic, expect in (("cubic", False, (4.0, 3.0)), ("quintic", True, (6.0, 3.0))):
        e = np.array([_errors(H, quintic) for H in Hs])
        slopes = [np.polyfit(np.log(Hs), np.log(e[:, i]), 1)[0] for i in range(2)]
        out[name] = (e, slopes, expect)
    print("\ninterpolated sub-trajectory vs fine RK4 (max over 31 interior substeps):")
    for name, (e, slopes, expect) in out.items():
        for H, (er, ea) in zip(Hs, e):
            print(f"{name:8} H = {H:.0e} s  |dr| = {er:.3e} m  angle = {ea:.3e} rad")
        print(f"{name:8} fitted order: position {slopes[0]:.2f} (theory {expect[0]:.0f}), "
              f"attitude {slopes[1]:.2f} (theory {expect[1]:.0f})")
    for name, (e, slopes, expect) in out.items():
        assert abs(slopes[0] - expect[0]) < 0.35 and abs(slopes[1] - expect[1]) < 0.35
    # the quintic is the more accurate at every step size
    assert np.all(out["quintic"][0] < out["cubic"][0])


def test_bad_input_is_named():
    x = X0
    with pytest.raises(ValueError, match="order='linear' is not one of"):
        ip.interpolate_state(x, x, 1e-3, 0.5, order="linear")
    with pytest.raises(ValueError, match="needs the end accelerations"):
        ip.interpolate_state(x, x, 1e-3, 0.5, order="quintic")
    xe = State(r_I=x.r_I, v_B=x.v_B, att=jnp.zeros(3), omega_B=x.omega_B)
    with pytest.raises(ValueError, match="quaternion states"):
        ip.interpolate_state(xe, xe, 1e-3, 0.5)
