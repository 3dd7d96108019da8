"""Property tests for sixdof_jax.core.rotations: quaternions, DCMs, 3-2-1 Euler angles, exp/log.

References are closed forms written out here (the paper's eq. 5 element by element, Rodrigues'
formula, the sandwich product), central differences, or the other representation. The seeded
random batches (with the edge cases appended: half turns, ±identity, gimbal lock, the Taylor
branch boundaries) go through one jit-compiled bundle, so the file costs one compilation;
hypothesis adds edge-seeking draws on the quaternion/DCM maps with a small example budget.
"""

from functools import partial

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import sixdof_jax  # noqa: F401  (enables x64)
import jax
import jax.numpy as jnp

from tests.helpers import paper_eq5

from sixdof_jax.core import rotations as rot

# Tolerances, measured and then given a margin of about 2x. Products of a few 3x3 rotations
# carry round-off of a few eps (eps = 2.2e-16); the worst seen over the batches below is
# 2.0e-15 (orthonormality of quat_to_dcm, which normalizes first).
ROUNDOFF = 4e-15
ANGLE_ROUNDOFF = 1e-13  # Euler angles recovered from a DCM (worst seen 9e-15 rad)
FD_REL = 1e-8  # central differences with h = 1e-5: truncation ~h² ω³ ~ 1e-10, round-off ~eps/h

# Compiled once per session: XLA's backend optimizations would only add compile time.
FAST_COMPILE = {"xla_backend_optimization_level": 0}
N = 256
RNG = np.random.default_rng(20240601)


def unit_quats(n):
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def euler_angles(n, theta_max):
    return np.stack(
        [RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-theta_max, theta_max, n), RNG.uniform(-np.pi, np.pi, n)], axis=1
    )


def unit_vectors(n):
    v = RNG.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


SPECIAL_QUATS = np.array(
    [
        [1.0, 0.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],  # half turns: each of Shepperd's four branches in turn
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.6, 0.0, 0.8],
        [0.0, 1 / np.sqrt(3), 1 / np.sqrt(3), -1 / np.sqrt(3)],
        [1e-9, 0.0, np.sqrt(1 - 1e-18), 0.0],
        [np.sqrt(0.5), 0.0, 0.0, -np.sqrt(0.5)],
    ]
)
Q = np.concatenate([SPECIAL_QUATS, unit_quats(N - len(SPECIAL_QUATS))])
P = unit_quats(N)
E = euler_angles(N, np.pi / 2 - 1e-3)  # away from gimbal lock: angles recoverable
E_ANY = euler_angles(N, np.pi)  # any pitch, for the DCM identities
THETA_LOCK = np.array([np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, -np.pi / 2 + 1e-7])
E_LOCK = np.stack([np.full(4, 0.3), THETA_LOCK, np.full(4, -2.0)], axis=1)
V = RNG.normal(size=(N, 3))
SCALES = RNG.uniform(0.1, 10.0, (N, 1))
A = RNG.uniform(-10.0, 10.0, N)
# |v| < π (the log's range), with the Taylor-branch boundaries (1e-4 in exp, 1e-8 in log)
LOG_MAGS = np.concatenate([[0.0, 1e-12, 1e-9, 1e-8, 9.9e-5, 1e-4, 1.01e-4, 1.0, np.pi - 1e-6],
                           RNG.uniform(0.0, np.pi - 1e-6, N - 9)])
V_LOG = unit_vectors(N) * LOG_MAGS[:, None]
# near ±identity: s = |vector part| in {0, 1e-12, 1e-9, 1e-7}, both signs of w (q = -1 excluded:
# it is the identity rotation, and its log is 0)
_s = np.array([0.0, 1e-12, 1e-9, 1e-7, 1e-12, 1e-9, 1e-7])
_w = np.array([1, 1, 1, 1, -1, -1, -1]) * np.sqrt(1 - _s**2)
Q_NEAR_ID = np.stack([_w, 0.6 * _s, 0.0 * _s, -0.8 * _s], axis=1)
# Euler-rate check: attitudes with |θ| <= 75° and random body rates
M = 32
E_RATES = euler_angles(M, np.radians(75.0))
W_RATES = RNG.normal(size=(M, 3))
H = 1e-5


def _jacobians_at_identity():
    I4, I3, z3 = jnp.array([1.0, 0, 0, 0]), jnp.eye(3), jnp.zeros(3)
    return {
        "quat_to_dcm": jax.jacfwd(rot.quat_to_dcm)(I4),
        "dcm_to_quat": jax.jacfwd(rot.dcm_to_quat)(I3),
        "quat_exp": jax.jacfwd(rot.quat_exp)(z3),
        "quat_log": jax.jacfwd(rot.quat_log)(I4),
        "dcm_to_euler321": jax.jacfwd(rot.dcm_to_euler321)(I3),
        "euler321_to_dcm": jax.jacfwd(lambda e: rot.euler321_to_dcm(*e))(z3),
        "quat_to_euler321": jax.jacfwd(rot.quat_to_euler321)(I4),
        "euler_of_rotation_vector": jax.jacfwd(lambda v: rot.dcm_to_euler321(rot.quat_to_dcm(rot.quat_exp(v / 2))))(z3),
        "safe_norm": jax.grad(rot.safe_norm)(z3),
        "quat_normalize": jax.jacfwd(rot.quat_normalize)(I4),
        "quat_log_minus_identity": jax.jacfwd(rot.quat_log)(-I4),
    }


@partial(jax.jit, compiler_options=FAST_COMPILE)
def _bundle():
    vm = jax.vmap
    e2dcm = vm(lambda e: rot.euler321_to_dcm(e[0], e[1], e[2]))
    e2quat = vm(lambda e: rot.euler321_to_quat(e[0], e[1], e[2]))
    dcm, to_quat, qmul = vm(rot.quat_to_dcm), vm(rot.dcm_to_quat), vm(rot.quat_mul)
    out = {}
    out["R_Q"] = dcm(Q)
    out["R_E_any"] = e2dcm(E_ANY)
    out["R_xyz"] = jnp.stack([vm(rot.rot_x)(A), vm(rot.rot_y)(A), vm(rot.rot_z)(A)])
    out["R_Q_scaled"] = dcm(Q * SCALES)
    out["q_back"] = to_quat(out["R_Q"])
    out["e_back"] = vm(rot.dcm_to_euler321)(e2dcm(E))
    out["e_back_quat"] = vm(rot.quat_to_euler321)(e2quat(E))
    out["R_quat_E_any"] = dcm(e2quat(E_ANY))
    out["q_of_R_E_any"], out["q_E_any"] = to_quat(out["R_E_any"]), e2quat(E_ANY)
    R_lock = dcm(e2quat(E_LOCK))  # through a quaternion: round-off where Euler has exact zeros
    e_lock = vm(rot.dcm_to_euler321)(R_lock)
    out["R_lock"], out["e_lock"], out["R_lock_back"] = R_lock, e_lock, e2dcm(e_lock)
    out["R_PQ"], out["R_P"], out["R_Qq"] = dcm(qmul(P, Q)), dcm(P), out["R_Q"]
    conj = vm(rot.quat_conj)(Q)
    vq = jnp.concatenate([jnp.zeros((N, 1)), V], axis=1)
    out["sandwich"] = qmul(qmul(Q, vq), conj)
    out["rotated"] = vm(rot.quat_rotate)(Q, V)
    out["q_conj_q"], out["R_conj"] = qmul(Q, conj), dcm(conj)
    out["skew_P_V"] = vm(lambda a, b: rot.skew(a) @ b)(P[:, 1:], V)
    out["log_exp"] = vm(rot.quat_log)(vm(rot.quat_exp)(V_LOG))
    out["exp_log"] = vm(rot.quat_exp)(vm(rot.quat_log)(Q))
    out["exp_log_near_id"] = vm(rot.quat_exp)(vm(rot.quat_log)(Q_NEAR_ID))
    out["R_axis_angle"] = dcm(vm(rot.quat_exp)(V_LOG))
    # equation (4) against central differences of the Euler angles along q(t) = q0 ⊗ exp(ω t / 2)
    q0 = e2quat(E_RATES)
    euler_at = lambda t: vm(lambda q, w: rot.quat_to_euler321(rot.quat_mul(q, rot.quat_exp(w * t / 2))))(q0, W_RATES)
    out["euler_fd"] = (euler_at(H) - euler_at(-H)) / (2 * H)
    out["euler_rates"] = vm(rot.euler321_rates)(E_RATES, W_RATES)
    q_of = lambda t: rot.quat_mul(P[0], rot.quat_exp(V[0] * t / 2))
    out["q_dot_ad"], out["q_dot"] = jax.jacfwd(q_of)(0.7), rot.quat_derivative(q_of(0.7), V[0])
    out["jac"] = _jacobians_at_identity()
    return out


@pytest.fixture(scope="module")
def out():
    return jax.tree.map(np.asarray, _bundle())


def ortho_det_error(R):
    RtR = np.einsum("...ji,...jk->...ik", R, R)
    return np.abs(RtR - np.eye(3)).max(), np.abs(np.linalg.det(R) - 1.0).max()


def same_quat(p, q):
    """Distance between quaternions up to the sign (q and -q are the same rotation)."""
    return np.minimum(np.abs(p - q).max(-1), np.abs(p + q).max(-1))


# -- orthonormality ------------------------------------------------------------------------
def test_dcms_are_orthonormal_with_det_plus_one(out):
    for R in (out["R_Q"], out["R_E_any"], out["R_xyz"]):
        ortho, det = ortho_det_error(R)
        assert ortho < ROUNDOFF and det < ROUNDOFF


def test_quat_to_dcm_normalizes_its_input(out):
    np.testing.assert_allclose(out["R_Q_scaled"], out["R_Q"], atol=ROUNDOFF)


def test_elementary_rotations_turn_positively(out):
    # B rotated by +a about z: x_B seen in A is (cos a, sin a, 0) (right-hand rule); likewise x, y
    Rx, Ry, Rz = out["R_xyz"]
    c, s, o = np.cos(A), np.sin(A), np.zeros(N)
    np.testing.assert_allclose(Rz[:, :, 0], np.stack([c, s, o], 1), atol=ROUNDOFF)
    np.testing.assert_allclose(Rx[:, :, 1], np.stack([o, c, s], 1), atol=ROUNDOFF)
    np.testing.assert_allclose(Ry[:, :, 2], np.stack([s, o, c], 1), atol=ROUNDOFF)


# -- round trips ---------------------------------------------------------------------------
def test_quat_dcm_round_trip_including_half_turns(out):
    assert same_quat(out["q_back"], Q).max() < ROUNDOFF
    assert np.all(out["q_back"][:, 0] >= 0.0)  # scalar part >= 0 by convention


_q_dcm_q = jax.jit(lambda q: rot.dcm_to_quat(rot.quat_to_dcm(q)), compiler_options=FAST_COMPILE)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from([0.0, 1.0, -1.0, 0.5, 1e-9]) | st.floats(-1.0, 1.0), min_size=4, max_size=4)
       .filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_quat_dcm_round_trip_hypothesis(v):
    q = np.asarray(v) / np.linalg.norm(v)
    assert same_quat(np.asarray(_q_dcm_q(q)), q) < ROUNDOFF


def test_euler_dcm_and_quat_round_trips(out):
    np.testing.assert_allclose(out["e_back"], E, atol=ANGLE_ROUNDOFF)
    np.testing.assert_allclose(out["e_back_quat"], E, atol=ANGLE_ROUNDOFF)


def test_euler_quat_is_the_euler_dcm(out):
    np.testing.assert_allclose(out["R_quat_E_any"], out["R_E_any"], atol=ROUNDOFF)
    assert same_quat(out["q_of_R_E_any"], out["q_E_any"]).max() < ROUNDOFF


def test_dcm_to_euler_reproduces_the_rotation_at_gimbal_lock(out):
    assert np.all(np.isfinite(out["e_lock"]))
    np.testing.assert_allclose(out["R_lock_back"], out["R_lock"], atol=ROUNDOFF)
    # θ = arctan2(−R'20, R'00) stays well conditioned at ±90° (an arcsin would lose half the digits)
    np.testing.assert_allclose(out["e_lock"][:, 1], THETA_LOCK, atol=ANGLE_ROUNDOFF)


# -- composition ---------------------------------------------------------------------------
def test_quat_mul_is_the_dcm_product(out):
    np.testing.assert_allclose(out["R_PQ"], out["R_P"] @ out["R_Qq"], atol=ROUNDOFF)


def test_quat_rotate_is_the_sandwich_product_and_conj_inverts(out):
    assert np.abs(out["sandwich"][:, 0]).max() < ROUNDOFF * np.abs(V).max()
    np.testing.assert_allclose(out["rotated"], out["sandwich"][:, 1:], atol=ROUNDOFF * np.abs(V).max())
    np.testing.assert_allclose(out["q_conj_q"], np.tile([1.0, 0, 0, 0], (N, 1)), atol=ROUNDOFF)
    np.testing.assert_allclose(out["R_conj"], np.swapaxes(out["R_Q"], 1, 2), atol=ROUNDOFF)


def test_skew_is_the_cross_product(out):
    np.testing.assert_allclose(out["skew_P_V"], np.cross(P[:, 1:], V), atol=ROUNDOFF * np.abs(V).max())


# -- exp / log -----------------------------------------------------------------------------
def rodrigues(rv):
    """Rotation matrix of rotation vector rv (angle |rv| about rv/|rv|), written out."""
    th = np.linalg.norm(rv)
    if th == 0.0:
        return np.eye(3)
    k = rv / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def test_quat_exp_is_the_axis_angle_rotation(out):
    # quat_exp(θ n / 2) rotates by θ about n: here θ n = 2 V_LOG
    expected = np.stack([rodrigues(2.0 * v) for v in V_LOG])
    np.testing.assert_allclose(out["R_axis_angle"], expected, atol=ROUNDOFF)


def test_exp_log_are_inverse(out):
    np.testing.assert_allclose(out["log_exp"], V_LOG, atol=ROUNDOFF, rtol=0)
    not_minus_1 = np.any(Q != [-1.0, 0, 0, 0], axis=1)  # log(-1) = 0: exp gives +1, the same rotation
    np.testing.assert_allclose(out["exp_log"][not_minus_1], Q[not_minus_1], atol=ROUNDOFF)
    assert same_quat(out["exp_log"], Q).max() < ROUNDOFF
    np.testing.assert_allclose(out["exp_log_near_id"], Q_NEAR_ID, atol=ROUNDOFF)


# -- equation (5) and equation (4) ---------------------------------------------------------
def test_euler_dcm_is_paper_equation_5(out):
    expected = np.stack([paper_eq5(*e) for e in E_ANY])
    np.testing.assert_allclose(out["R_E_any"], expected, atol=ROUNDOFF)


def test_euler_rates_equation_4_match_the_derivative_along_a_quaternion_motion(out):
    np.testing.assert_allclose(out["euler_rates"], out["euler_fd"], rtol=FD_REL, atol=FD_REL)


def test_quat_derivative_is_the_derivative_of_the_exponential_motion(out):
    np.testing.assert_allclose(out["q_dot_ad"], out["q_dot"], atol=ROUNDOFF)


# -- gradients -----------------------------------------------------------------------------
def test_gradients_are_finite_and_right_at_the_identity(out):
    jac = out["jac"]
    for name, J in jac.items():
        assert np.all(np.isfinite(J)), name
    # closed forms: d exp(v)/dv = [0; I]; d log(q)/d(vector part) = I; R ≈ I + skew(2 dq_vec)
    np.testing.assert_allclose(jac["quat_exp"], np.vstack([np.zeros((1, 3)), np.eye(3)]), atol=ROUNDOFF)
    np.testing.assert_allclose(jac["quat_log"][:, 1:], np.eye(3), atol=ROUNDOFF)
    np.testing.assert_allclose(jac["quat_to_dcm"][:, :, 1], 2 * np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]]), atol=ROUNDOFF)
    # small rotation vector v: (φ, θ, ψ) ≈ v
    np.testing.assert_allclose(jac["euler_of_rotation_vector"], np.eye(3), atol=ROUNDOFF)
    np.testing.assert_allclose(jac["safe_norm"], np.zeros(3))
