"""Tests for the loads side of sixdof_jax.env.frames: coefficients in F and B, Q/Q_ref, nodal loads.

References: hand-written body/grid axis flips (180° about y), the dimensional identity
``Q_ref S C_cfd = Q S C`` (docs/design.md section 4), and a closed-form crossflow pressure on
a cylinder integrated over its nodes.
"""

from functools import partial

import pytest

import numpy as np

import sixdof_jax  # noqa: F401  (enables x64)
import jax
import jax.numpy as jnp

from sixdof_jax.env import frames as fr

FLIP_Y = np.diag([-1.0, 1.0, -1.0])  # 180° about y: R_OP = R_BF
FAST_COMPILE = {"xla_backend_optimization_level": 0}


# -- loads ---------------------------------------------------------------------------------
def test_force_coefficients_are_already_CA_CY_CN_in_F_and_moments_rotate():
    # drag (−x_B), side force (+y_B), normal force up (−z_B); in F (x aft, y right, z up) all positive
    Q, S, L = 2.0e4, 0.01, 0.1
    F_B = np.array([-300.0, 20.0, -50.0])
    M_B = np.array([1.0, -2.0, 3.0])
    F_F, M_F = FLIP_Y @ F_B, FLIP_Y @ M_B

    @partial(jax.jit, compiler_options=FAST_COMPILE)
    def run(F_F, M_F):
        C_F = fr.grid_coefficients(F_F, M_F, Q, S, L)
        return C_F, fr.coefficients_F_to_B(C_F), fr.coefficients_from_loads(jnp.asarray(F_B), jnp.asarray(M_B), Q, S, L)

    C_F, C_B, C_B_direct = map(np.asarray, run(F_F, M_F))
    np.testing.assert_allclose(C_F[:3], [300.0 / (Q * S), 20.0 / (Q * S), 50.0 / (Q * S)], rtol=1e-15)
    np.testing.assert_allclose(C_B[:3], C_F[:3], rtol=0)  # C_A, C_Y, C_N: no change
    np.testing.assert_allclose(C_B[3:], FLIP_Y @ C_F[3:], rtol=0)  # eq 28
    np.testing.assert_allclose(C_B, C_B_direct, rtol=1e-15)
    assert C_B[0] > 0 and C_B[2] > 0  # drag gives positive C_A, an upward force positive C_N


def test_loads_round_trip_is_independent_of_Q_ref():
    rng = np.random.default_rng(3)
    F_B, M_B = rng.normal(size=3) * 100, rng.normal(size=3) * 5
    Q, S, L = 3.0e4, 0.02, 0.15

    @partial(jax.jit, compiler_options=FAST_COMPILE)
    def run(Q_ref):
        # the CFD normalizes the same load by its own Q_ref, in grid axes ...
        C_cfd = fr.grid_coefficients(FLIP_Y @ F_B, FLIP_Y @ M_B, Q_ref, S, L)
        # ... we rotate to B (eq 28), move to the current Q, and dimensionalize
        C_B = fr.rescale_coefficients(fr.coefficients_F_to_B(C_cfd), Q_ref, Q)
        back = fr.coefficients_B_to_F(fr.coefficients_F_to_B(C_cfd))
        return fr.loads_from_coefficients(C_B, Q, S, L), back, C_cfd, C_B

    for Q_ref in (1.0, 1.2e4, 7.7e5):
        (F, M), back, C_cfd, C_B = run(Q_ref)
        np.testing.assert_allclose(F, F_B, rtol=1e-14)
        np.testing.assert_allclose(M, M_B, rtol=1e-14)
        np.testing.assert_allclose(back, C_cfd, rtol=0)
        np.testing.assert_allclose(C_B, fr.coefficients_from_loads(F_B, M_B, Q, S, L), rtol=1e-14)


def test_nodal_integration_of_a_crossflow_pressure_on_a_cylinder():
    """Cylinder of radius R, x ∈ [0, ℓ], nodes on a Gauss–Legendre (x) × midpoint (θ) grid, exact
    for this load: p(x, θ) = p1 cos θ (1 + k x) on the outward normal n = (0, cos θ, sin θ),
    nodal force f = −p n dA. Closed form: F_y = −π R p1 (ℓ + k ℓ²/2),
    M_z about (x_c, 0, 0) = −π R p1 ∫ (x − x_c)(1 + k x) dx, everything else zero."""
    R, ell, p1, k, xc = 0.05, 1.2, 3.0e3, 0.8, 0.45
    xg, wg = np.polynomial.legendre.leggauss(8)
    xs, wx = 0.5 * ell * (xg + 1), 0.5 * ell * wg
    nth = 16
    th = (np.arange(nth) + 0.5) * 2 * np.pi / nth
    X, TH = np.meshgrid(xs, th, indexing="ij")
    W = np.outer(wx, np.full(nth, 2 * np.pi / nth)) * R
    nodes = np.stack([X, R * np.cos(TH), R * np.sin(TH)], -1).reshape(-1, 3)
    pressure = (p1 * np.cos(TH) * (1 + k * X) * W).reshape(-1)
    normals = np.stack([np.zeros_like(TH), np.cos(TH), np.sin(TH)], -1).reshape(-1, 3)
    f = -pressure[:, None] * normals
    F, M = fr.integrate_nodal_loads(nodes, f, [xc, 0.0, 0.0])
    assert isinstance(F, np.ndarray) and isinstance(M, np.ndarray)  # numpy in, numpy out
    Fy = -np.pi * R * p1 * (ell + k * ell**2 / 2)
    Mz = -np.pi * R * p1 * ((ell**2 / 2 - xc * ell) + k * (ell**3 / 3 - xc * ell**2 / 2))
    scale = abs(Fy)
    np.testing.assert_allclose(F, [0.0, Fy, 0.0], atol=1e-13 * scale)
    np.testing.assert_allclose(M, [0.0, 0.0, Mz], atol=1e-13 * scale)
    # JAX in, JAX out, same numbers; moving the reference point adds (r_a − r_b) × F
    Fj, Mj = jax.jit(fr.integrate_nodal_loads, compiler_options=FAST_COMPILE)(jnp.asarray(nodes), jnp.asarray(f), jnp.array([xc, 0.0, 0.0]))
    assert isinstance(Fj, jax.Array)
    np.testing.assert_allclose(Fj, F, rtol=1e-13, atol=1e-13 * scale)
    np.testing.assert_allclose(Mj, M, rtol=1e-13, atol=1e-13 * scale)
    _, M0 = fr.integrate_nodal_loads(nodes, f, np.zeros(3))
    np.testing.assert_allclose(M0, M + np.cross([xc, 0.0, 0.0], F), atol=1e-13 * scale)
    with pytest.raises(ValueError, match="x_F"):
        fr.integrate_nodal_loads(nodes[:, :2], f, np.zeros(3))
