"""Surrogate coefficient models (oracles.surrogates): ANF from range data, synthetic SIAD.

Reference values come from the published tables (re-read here with the csv module, and the
Table IX rows transcribed below), scipy's PCHIP (an independent implementation of the same
interpolant), closed forms (static margin, pitch frequency, drag from axial and normal force)
and first-principles sign conditions; never from the models' own earlier output.
"""

from __future__ import annotations

import csv
import functools
import math
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

import oracles
from oracles.interface import FlightCondition
from oracles.surrogates import SURROGATES, anf, siad

jax.config.update("jax_enable_x64", True)  # project convention (docs/design.md section 3)

DATA_DIR = Path(oracles.__file__).parent / "data" / "anf"
REPO_ROOT = Path(__file__).resolve().parents[2]

# Dupuis & Hathaway 1997, Table IX (as transcribed, data/anf/README.md):
# mach: (C_X0, C_Na, C_ma, C_mq + C_malpha_dot, C_lp), per radian
TABLE_IX = {
    1.077: (0.863, 18.47, -52.648, -322.4, -18.2),
    1.293: (0.731, 18.27, -50.968, -487.4, -23.6),
    1.832: (0.585, 11.78, -27.976, -377.7, -22.4),
    2.375: (0.484, 10.52, -18.904, -306.5, -18.3),
    2.718: (0.435, 9.01, -15.199, -335.5, -16.7),
    3.147: (0.373, 8.69, -12.456, -260.1, -13.5),
    3.734: (0.309, 8.32, -9.533, -239.8, -13.2),
    4.300: (0.271, 7.74, -7.853, -247.0, -11.7),
}
ANF_FIELDS = ("C_X0", "C_Na", "C_ma", "C_mq", "C_lp")
ANF_D_M = 0.030  # data README
ANF_IYY = 9.87035e-3  # kg m^2, seed paper Table 1

# US Standard Atmosphere 1976 sea level
R_AIR, GAMMA = 287.05287, 1.4
T_SL, RHO_SL = 288.15, 1.225


def read_csv(name):
    with open(DATA_DIR / name, newline="") as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def flight_condition(mach, alpha=0.0, beta=0.0, p_hat=0.0, q_hat=0.0, r_hat=0.0,
                     a=340.0, rho=1.2):
    """A self-consistent FlightCondition from Mach and the angles (numpy floats)."""
    V = mach * a
    alpha_t = math.acos(min(1.0, math.cos(alpha) * math.cos(beta)))
    return FlightCondition(mach=mach, alpha=alpha, beta=beta, alpha_t=alpha_t,
                           Q=0.5 * rho * V**2, rho=rho, a=a, V=V, Re=1e6,
                           p_hat=p_hat, q_hat=q_hat, r_hat=r_hat)


def coeffs_np(model, fc, params=None):
    C, flag = model.coefficients(fc, model.default_params() if params is None else params)
    return np.asarray(C, dtype=float), bool(flag)


def random_conditions(model, n, seed, max_angle_deg=9.0):
    rng = np.random.default_rng(seed)
    lo, hi = model.MACH_RANGE
    out = []
    for _ in range(n):
        a, b = np.deg2rad(rng.uniform(-max_angle_deg, max_angle_deg, 2) / math.sqrt(2))
        out.append(flight_condition(rng.uniform(lo, hi), a, b, *rng.uniform(-0.02, 0.02, 3)))
    return out


# ---------------------------------------------------------------------------------------------
# ANF: the published table


def test_packaged_table_ix_is_the_published_table():
    rows = read_csv("anf_drev_table_ix_multifit.csv")
    assert len(rows) == len(TABLE_IX)
    for row, (mach, ref) in zip(rows, TABLE_IX.items()):
        assert float(row["mach"]) == mach
        got = [float(row[c]) for c in ("CX0", "CNa", "Cma", "cmq_sum", "Clp")]
        assert got == list(ref)


@pytest.mark.parametrize("mach", list(TABLE_IX))
def test_anf_reproduces_table_ix_nodes(mach):
    cx0, cna, cma, cmq, clp = TABLE_IX[mach]
    tol = dict(rtol=1e-12, atol=1e-12)
    alpha = 0.05  # the model is linear in w/V = sin(alpha): divide it out exactly
    C, flag = coeffs_np(anf, flight_condition(mach, alpha=alpha))
    assert not flag
    np.testing.assert_allclose(C[2] / math.sin(alpha), cna, **tol)
    np.testing.assert_allclose(C[4] / math.sin(alpha), cma, **tol)
    C, _ = coeffs_np(anf, flight_condition(mach))
    np.testing.assert_allclose(C[0], cx0, **tol)
    C, _ = coeffs_np(anf, flight_condition(mach, p_hat=0.01, q_hat=0.01))
    np.testing.assert_allclose(C[3] / 0.01, clp, **tol)
    np.testing.assert_allclose(C[4] / 0.01, cmq, **tol)


def anf_curve(field, mach):
    """The model's Mach curve of one Table IX field, read back through coefficients()."""
    eps = 1e-3  # C_N, C_M are linear in sin(alpha) and in the rates: divide them out exactly
    if field in ("C_Na", "C_ma"):
        C, _ = coeffs_np(anf, flight_condition(mach, alpha=eps))
        return (C[2] if field == "C_Na" else C[4]) / math.sin(eps)
    C, _ = coeffs_np(anf, flight_condition(mach, p_hat=eps, q_hat=eps))
    return {"C_X0": C[0], "C_mq": C[4] / eps, "C_lp": C[3] / eps}[field]


@pytest.mark.parametrize("j, field", list(enumerate(ANF_FIELDS)))
def test_anf_matches_scipy_pchip_and_does_not_overshoot(j, field):
    machs = np.array(list(TABLE_IX))
    ys = np.array([v[j] for v in TABLE_IX.values()])
    ref = PchipInterpolator(machs, ys)
    for k in range(len(machs) - 1):
        grid = np.linspace(machs[k], machs[k + 1], 23)[1:-1]
        got = np.array([anf_curve(field, m) for m in grid])
        lo, hi = sorted((ys[k], ys[k + 1]))
        slack = 1e-9 * max(1.0, abs(hi))
        assert np.all(got >= lo - slack) and np.all(got <= hi + slack), (field, k)
        np.testing.assert_allclose(got, ref(grid), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("j, field", list(enumerate(ANF_FIELDS)))
def test_anf_is_c1_across_nodes(j, field):
    """One-sided difference slopes agree at every interior node (they would differ by the
    change of secant slope, O(1), for a merely continuous interpolant)."""
    machs = list(TABLE_IX)
    ys = [v[j] for v in TABLE_IX.values()]
    h = 1e-6
    for k in range(1, len(machs) - 1):
        m = machs[k]
        left = (anf_curve(field, m) - anf_curve(field, m - h)) / h
        right = (anf_curve(field, m + h) - anf_curve(field, m)) / h
        secants = abs(ys[k] - ys[k - 1]) / (m - machs[k - 1]) + abs(ys[k + 1] - ys[k]) / (machs[k + 1] - m)
        assert abs(right - left) < 1e-3 * secants, (field, m, left, right)


def test_anf_axial_force_reproduces_published_quadratic_drag():
    """C_D = C_A cos(alpha_t) + C_N sin(alpha_t); (C_D - C_D0)/delta^2 -> C_Ddelta2 (Table VII)."""
    delta = math.radians(1.0)
    for mach, cd_delta2, tol in ((2.348, 15.21, 0.02), (1.077, 23.14, 0.02)):
        # M 1.056 lies below MACH_RANGE: the model is built to match it at the clamped Mach
        C0, _ = coeffs_np(anf, flight_condition(mach))
        C, _ = coeffs_np(anf, flight_condition(mach, alpha=delta))
        cd = C[0] * math.cos(delta) + C[2] * math.sin(delta)
        assert abs((cd - C0[0]) / delta**2 - cd_delta2) < tol


def test_anf_static_margin_and_pitch_frequency_mach2():
    machs = np.array(list(TABLE_IX))
    cna = float(PchipInterpolator(machs, [v[1] for v in TABLE_IX.values()])(2.0))
    cma = float(PchipInterpolator(machs, [v[2] for v in TABLE_IX.values()])(2.0))
    margin_hand = -cma / cna * ANF_D_M  # X_cp - X_cg
    a = math.sqrt(GAMMA * R_AIR * T_SL)
    Q = 0.5 * RHO_SL * (2.0 * a) ** 2
    S = math.pi * ANF_D_M**2 / 4
    omega_hand = math.sqrt(-cma * Q * S * ANF_D_M / ANF_IYY)

    h = 1e-6  # central differences of the model's coefficients wrt alpha at alpha = 0
    Cp, _ = coeffs_np(anf, flight_condition(2.0, alpha=h))
    Cm, _ = coeffs_np(anf, flight_condition(2.0, alpha=-h))
    dCN, dCM = (Cp[2] - Cm[2]) / (2 * h), (Cp[4] - Cm[4]) / (2 * h)
    margin_model = -dCM / dCN * ANF_D_M
    omega_model = math.sqrt(-dCM * Q * S * ANF_D_M / ANF_IYY)
    np.testing.assert_allclose(margin_model, margin_hand, rtol=1e-8)
    np.testing.assert_allclose(omega_model, omega_hand, rtol=1e-8)
    # the table's derived margins either side of Mach 2 (2.37 and 1.80 calibres) bracket it
    assert 1.80 < margin_hand / ANF_D_M < 2.37
    assert 15.0 < omega_hand / (2 * math.pi) < 25.0


def test_anf_damping_normalization_consistent_with_independent_sources():
    """The README's guess p d/(2V): the range values sit near the CFD (pitch) and wind-tunnel
    (roll, stated p d/(2V)) values, not a factor 2 away (which p d/V would imply). Geometric
    mean ratio within sqrt(2) of 1, Mach >= 1.5 (transonic scatter excluded)."""
    cfd = [(float(r["mach"]), float(r["pdm_planar"])) for r in read_csv("anf_pitch_damping_cfd.csv")]
    wt = [(float(r["mach"]), float(r["Clp"])) for r in read_csv("anf_roll_damping_sources.csv")
          if r["Clp"] and "wind tunnel" in r["method"]]
    lo, hi = anf.MACH_RANGE
    for field, ref in (("C_mq", cfd), ("C_lp", wt)):
        ratios = [anf_curve(field, m) / v for m, v in ref if 1.5 <= m <= hi]
        assert len(ratios) >= 5
        gmean = math.exp(np.mean(np.log(ratios)))
        assert 1 / math.sqrt(2) < gmean < math.sqrt(2), (field, ratios)


def test_anf_uncertainty_is_the_readme_scatter():
    p, s = anf.default_params(), anf.uncertainty()
    assert type(s) is anf.Params
    for field, rel in (("C_X0", 0.03), ("C_Na", 0.03), ("C_ma", 0.02), ("C_mq", 0.12),
                       ("C_lp", 0.04)):
        np.testing.assert_allclose(getattr(s, field), rel * np.abs(getattr(p, field)), rtol=1e-15)
    for a, b in zip(p, s):
        assert np.shape(a) == np.shape(b) and np.all(np.asarray(b) > 0)


def test_anf_uncertainty_matches_single_shot_scatter():
    """Table VIII (per-shot 6-DOF single fits, independent of the Table IX group fits): the RMS
    relative deviation of the shots from the model is the documented 1-sigma within a factor 2."""
    rows = read_csv("anf_drev_table_viii_6dof_single.csv")
    p, s = anf.default_params(), anf.uncertainty()
    lo, hi = anf.MACH_RANGE
    for field, col in zip(ANF_FIELDS, ("CX0", "CNa", "Cma", "cmq_sum", "Clp")):
        shots = [(float(r["mach"]), float(r[col])) for r in rows
                 if r[col] and lo <= float(r["mach"]) <= hi]
        assert len(shots) >= 20
        rms = math.sqrt(np.mean([(v / anf_curve(field, m) - 1) ** 2 for m, v in shots]))
        rel_sigma = float(np.mean(np.asarray(getattr(s, field)) / np.abs(getattr(p, field))))
        assert 0.5 * rel_sigma < rms < 2.0 * rel_sigma, (field, rms, rel_sigma)


# ---------------------------------------------------------------------------------------------
# Both models: symmetry, signs, range, array namespaces, differentiation


MODELS = [pytest.param(anf, id="anf"), pytest.param(siad, id="siad")]


@pytest.mark.parametrize("model", MODELS)
def test_axisymmetry_under_roll(model):
    """Rolling the crossflow (v, w) and rates (q, r) by phi rolls (C_Y, -C_N) and (C_M, C_LN)
    by phi and leaves C_A, C_LL unchanged."""
    rng = np.random.default_rng(1)
    for fc in random_conditions(model, 20, seed=2, max_angle_deg=20.0 if model is siad else 9.0):
        phi = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(phi), math.sin(phi)
        rot = np.array([[c, -s], [s, c]])
        u = math.cos(fc.alpha) * math.cos(fc.beta)
        v, w = rot @ [math.sin(fc.beta), math.sin(fc.alpha) * math.cos(fc.beta)]
        q, r = rot @ [fc.q_hat, fc.r_hat]
        fc_rolled = flight_condition(fc.mach, math.atan2(w, u), math.asin(v), fc.p_hat, q, r)
        C, _ = coeffs_np(model, fc)
        Cr, _ = coeffs_np(model, fc_rolled)
        tol = dict(rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(Cr[[0, 3]], C[[0, 3]], **tol)
        np.testing.assert_allclose([Cr[1], -Cr[2]], rot @ [C[1], -C[2]], **tol)
        np.testing.assert_allclose(Cr[[4, 5]], rot @ C[[4, 5]], **tol)


@pytest.mark.parametrize("model", MODELS)
def test_restoring_moments_and_damping_signs(model):
    """Coordinate-free: with pure incidence the moment turns the nose (x_B) toward the velocity,
    (M x x_B) . V_B > 0; with pure rates it opposes them, M . omega < 0. The normal force opposes
    the crossflow velocity (C_Na > 0). Then the component signs for C_ma < 0."""
    for fc in random_conditions(model, 30, seed=3):
        ang = fc._replace(p_hat=0.0, q_hat=0.0, r_hat=0.0)
        C, _ = coeffs_np(model, ang)
        vel = np.array([math.cos(fc.alpha) * math.cos(fc.beta), math.sin(fc.beta),
                        math.sin(fc.alpha) * math.cos(fc.beta)])
        M = C[3:]
        assert np.dot(np.cross(M, [1.0, 0.0, 0.0]), vel) > 0
        force = np.array([-C[0], C[1], -C[2]])
        assert np.dot(force[1:], vel[1:]) < 0
        rates = fc._replace(alpha=0.0, beta=0.0)
        C, _ = coeffs_np(model, rates)
        assert np.dot(C[3:], [fc.p_hat, fc.q_hat, fc.r_hat]) < 0
    mach = 0.5 * sum(model.MACH_RANGE)
    C, _ = coeffs_np(model, flight_condition(mach, alpha=0.05))
    assert C[2] > 0 and C[4] < 0  # alpha > 0: normal force up (-z_B), nose-down moment
    C, _ = coeffs_np(model, flight_condition(mach, beta=0.05))
    assert C[1] < 0 and C[5] > 0  # beta > 0: side force to -y_B, nose-right (restoring) yaw
    C, _ = coeffs_np(model, flight_condition(mach, p_hat=0.01, q_hat=0.01, r_hat=0.01))
    assert C[3] < 0 and C[4] < 0 and C[5] < 0


@pytest.mark.parametrize("model", MODELS)
def test_out_of_range_mach_is_clamped_and_flagged(model):
    lo, hi = model.MACH_RANGE
    for edge, outside in ((lo, 0.5 * lo), (lo, 0.0), (hi, hi + 0.7), (hi, 20.0)):
        C_edge, flag_edge = coeffs_np(model, flight_condition(edge, 0.03, -0.02, 0.01, 0.01, 0.01))
        C_out, flag_out = coeffs_np(model, flight_condition(outside, 0.03, -0.02, 0.01, 0.01, 0.01))
        assert not flag_edge and flag_out
        np.testing.assert_array_equal(C_out, C_edge)
    for fc in random_conditions(model, 10, seed=4):
        assert not coeffs_np(model, fc)[1]
    assert coeffs_np(model, flight_condition(float("nan")))[1]
    big = model.ALPHA_T_MAX + 0.01  # beyond the angle range the model is built for
    assert coeffs_np(model, flight_condition(lo, alpha=big))[1]
    assert coeffs_np(model, flight_condition(lo, beta=-big))[1]


def _stack(fcs):
    return FlightCondition(*(jnp.array([getattr(fc, k) for fc in fcs]) for k in FlightCondition._fields))


@pytest.mark.parametrize("model", MODELS)
def test_numpy_and_jax_agree_and_jit_vmap_work(model):
    params = model.default_params()
    fcs = random_conditions(model, 16, seed=5)
    ref = np.array([coeffs_np(model, fc)[0] for fc in fcs])
    # the same code on jax.numpy, compiled and batched (eager op-by-op agrees as well, but
    # compiling each primitive separately costs seconds)
    f = jax.jit(jax.vmap(lambda fc, p: model.coefficients(fc, p, xp=jnp), in_axes=(0, None)))
    C, flags = f(_stack(fcs), params)
    assert C.shape == (16, 6) and flags.shape == (16,) and not bool(flags.any())
    np.testing.assert_allclose(np.asarray(C), ref, rtol=2e-15, atol=1e-15)
    # batched parameters (Monte Carlo over aero) vmap too
    p_batch = jax.tree.map(lambda x: jnp.stack([jnp.asarray(x)] * 3), params)
    g = jax.jit(jax.vmap(lambda p: model.coefficients(fcs[0], p, xp=jnp)[0]))
    np.testing.assert_allclose(np.asarray(g(p_batch)), np.tile(ref[0], (3, 1)), rtol=1e-14)


def _fd_jacobian(fun, leaves, h_rel=1e-6):
    """Central differences of fun(list of numpy leaves) -> (6,) wrt every element of every leaf."""
    base = [np.array(v, dtype=float) for v in leaves]
    cols = []
    for i, leaf in enumerate(base):
        for j in np.ndindex(leaf.shape):
            h = h_rel * max(1.0, abs(leaf[j]))
            up, dn = [v.copy() for v in base], [v.copy() for v in base]
            up[i][j] += h
            dn[i][j] -= h
            cols.append((fun(up) - fun(dn)) / (2 * h))
    return np.stack(cols, axis=1)


FC_INPUTS = ("mach", "alpha", "beta", "p_hat", "q_hat", "r_hat")


def _f64(tree):
    """Strongly typed float64 leaves, so every call below hits the same compiled function."""
    return jax.tree.map(lambda v: jnp.asarray(v, dtype=jnp.float64), tree)


@functools.cache
def _jacobians(model):
    """Compiled jacobians of C wrt the flight condition and wrt the parameters, shared below."""
    def c_of(fc, p):
        return model.coefficients(fc, p, xp=jnp)[0]

    return jax.jit(jax.jacobian(c_of, argnums=0)), jax.jit(jax.jacobian(c_of, argnums=1))


@pytest.mark.parametrize("model", MODELS)
def test_gradients_finite_and_match_finite_differences(model):
    """jax.jacobian wrt the parameters and wrt (mach, alpha, beta, rates) against central
    differences of the numpy path; also at alpha_t = 0, the crossflow's singular direction."""
    params = model.default_params()
    leaves, treedef = jax.tree.flatten(params)
    jac_fc, jac_p = _jacobians(model)
    fcs = random_conditions(model, 3, seed=6)
    fcs += [fc._replace(alpha=0.0, beta=0.0, alpha_t=0.0) for fc in fcs]
    for fc in fcs:
        jfc = _f64(fc)
        jac = jac_p(jfc, _f64(params))
        jac_ad = np.concatenate([np.asarray(x).reshape(6, -1) for x in jax.tree.leaves(jac)], axis=1)
        jac_fd = _fd_jacobian(
            lambda ls: coeffs_np(model, fc, jax.tree.unflatten(treedef, ls))[0], leaves)
        assert np.all(np.isfinite(jac_ad))
        np.testing.assert_allclose(jac_ad, jac_fd, rtol=1e-6, atol=1e-7)

        jac = jac_fc(jfc, _f64(params))
        jac_ad = np.stack([np.asarray(getattr(jac, k)) for k in FC_INPUTS], axis=1)
        jac_fd = _fd_jacobian(
            lambda x: coeffs_np(model, fc._replace(**{k: float(v[0]) for k, v in zip(FC_INPUTS, x)}))[0],
            [np.array([getattr(fc, k)]) for k in FC_INPUTS])
        assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(jac))
        np.testing.assert_allclose(jac_ad, jac_fd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("model", MODELS)
def test_gradients_finite_as_speed_goes_to_zero(model):
    """V = Mach = Q = 0 (a vehicle at rest in the air): clamped, flagged, and no NaN anywhere."""
    fc = _f64(FlightCondition(*([0.0] * len(FlightCondition._fields)))._replace(rho=1.2, a=340.0))
    C, flag = jax.jit(functools.partial(model.coefficients, xp=jnp))(fc, model.default_params())
    assert bool(flag) and np.all(np.isfinite(np.asarray(C)))
    params = _f64(model.default_params())
    jac_fc_fn, jac_p_fn = _jacobians(model)
    jac_fc, jac_p = jac_fc_fn(fc, params), jac_p_fn(fc, params)
    for leaf in jax.tree.leaves((jac_fc, jac_p)):
        assert np.all(np.isfinite(np.asarray(leaf)))


@pytest.mark.parametrize("model", MODELS)
def test_velocity_components_give_the_angles_coefficients(model):
    """With the air-relative body velocity (u, v, w) the models form v/V and w/V from it
    (oracles.interface.direction) instead of from alpha and beta: the same coefficients to
    round-off, in numpy and in JAX, and zero crossflow at zero airspeed."""
    # one compiled function for the 20 conditions (a jit built in the loop traced each anew)
    jitted = jax.jit(lambda f, v: model.coefficients(f, model.default_params(), xp=jnp,
                                                     v_air_B=v))
    for fc in random_conditions(model, 20, seed=5, max_angle_deg=20.0 if model is siad else 9.0):
        # (u, v, w) from the angles: u = V cos(a) cos(b), v = V sin(b), w = V sin(a) cos(b)
        uvw = fc.V * np.array([math.cos(fc.alpha) * math.cos(fc.beta), math.sin(fc.beta),
                               math.sin(fc.alpha) * math.cos(fc.beta)])
        want, flag = coeffs_np(model, fc)
        got, got_flag = model.coefficients(fc, model.default_params(), v_air_B=uvw)
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-15)
        assert bool(got_flag) == flag
        got_j, _ = jitted(_f64(fc), jnp.asarray(uvw))
        np.testing.assert_allclose(np.asarray(got_j), want, rtol=1e-12, atol=1e-15)
    rest = _f64(FlightCondition(*([0.0] * len(FlightCondition._fields)))._replace(rho=1.2, a=340.0))
    C, _ = model.coefficients(rest, model.default_params(), xp=jnp, v_air_B=jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(C))) and float(C[1]) == 0.0 and float(C[2]) == 0.0


@pytest.mark.parametrize("name", ["anf", "siad"])
def test_registry_and_module_api(name):
    model = SURROGATES[name]
    assert model is {"anf": anf, "siad": siad}[name]
    p, s = model.default_params(), model.uncertainty()
    assert isinstance(p, model.Params) and isinstance(s, model.Params)
    lo, hi = model.MACH_RANGE
    assert 0 < lo < hi
    ref = model.REFERENCE
    np.testing.assert_allclose(ref["S_m2"], math.pi * ref["d_m"] ** 2 / 4, rtol=1e-15)
    np.testing.assert_allclose(ref["x_cg_from_nose_m"], ref["x_cg_over_d"] * ref["d_m"], rtol=1e-15)
    assert ref["L_m"] == ref["d_m"]


def test_oracles_imports_without_jax():
    code = ("import sys, importlib, pkgutil; sys.modules['jax'] = None\n"
            "import oracles\n"
            "for m in pkgutil.walk_packages(oracles.__path__, 'oracles.'):\n"
            "    if not m.name.endswith('.__main__'):  # a program, run not imported\n"
            "        importlib.import_module(m.name)  # every module of the package\n"
            "import oracles.surrogates.anf, oracles.surrogates.siad, oracles.surrogates\n"
            "from oracles.interface import FlightCondition\n"
            "fc = FlightCondition(2.0, 0.01, 0.0, 0.01, 1.0, 1.0, 340.0, 680.0, 1.0, 0.0, 0.0, 0.0)\n"
            "for m in oracles.surrogates.SURROGATES.values(): m.coefficients(fc, m.default_params())\n"
            "assert not any(k == 'jax' or k.startswith('jax.') for k, v in sys.modules.items() if v)\n")
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


# ---------------------------------------------------------------------------------------------
# SIAD (synthetic): the design's gross features

# Seed paper Table 3, shot 2643; Table 2 inertia read as kg mm^2 (docs/design.md section 6)
SHOT_2643 = dict(p=19.87e3, T=294.2, v=(1188.9, -0.75, -0.11), q_deg_s=6100.0)
SIAD_IYY = 2.11e-6
SIAD_D = 0.025
SIAD_CMA_DESIGN = -0.15  # docs/design.md section 6: "a blunt-body C_malpha near -0.15 per radian"


def test_siad_axial_force_band_mach_2_to_4():
    for mach in np.linspace(2.0, 4.0, 9):
        C, _ = coeffs_np(siad, flight_condition(mach))
        assert 1.4 <= C[0] <= 1.5, (mach, C[0])


def test_siad_pitching_moment_is_cubic_in_sin_alpha_t():
    """C_m(alpha_t) = C_ma sin + C_m3 sin^3: the secant C_M / sin(alpha) changes with alpha by
    exactly C_m3 (sin^2 a2 - sin^2 a1), independent of the roll plane."""
    p = siad.default_params()
    assert p.C_ma == SIAD_CMA_DESIGN and p.C_m3 != 0.0
    a1, a2 = math.radians(2.0), math.radians(18.4)
    C1, _ = coeffs_np(siad, flight_condition(3.0, alpha=a1))
    C2, _ = coeffs_np(siad, flight_condition(3.0, alpha=a2))
    np.testing.assert_allclose(C1[4] / math.sin(a1), p.C_ma + p.C_m3 * math.sin(a1) ** 2, rtol=1e-12)
    np.testing.assert_allclose(C2[4] / math.sin(a2) - C1[4] / math.sin(a1),
                               p.C_m3 * (math.sin(a2) ** 2 - math.sin(a1) ** 2), rtol=1e-10)
    # same total angle in the yaw plane gives the same magnitude
    C3, _ = coeffs_np(siad, flight_condition(3.0, beta=a2))
    np.testing.assert_allclose(abs(C3[5]), abs(C2[4]), rtol=1e-12)


def test_siad_pitch_frequency_shot_2643():
    """omega = sqrt(-C_ma Q S d / I_yy) at the shot's conditions ~ 60 Hz, and 6100 deg/s of
    pitch rate then means an amplitude ~ 16 deg (docs/design.md section 6)."""
    rho = SHOT_2643["p"] / (R_AIR * SHOT_2643["T"])
    V = math.sqrt(sum(c * c for c in SHOT_2643["v"]))
    mach = V / math.sqrt(GAMMA * R_AIR * SHOT_2643["T"])
    Q = 0.5 * rho * V**2
    S = math.pi * SIAD_D**2 / 4
    f_hand = math.sqrt(-SIAD_CMA_DESIGN * Q * S * SIAD_D / SIAD_IYY) / (2 * math.pi)
    assert 55.0 < f_hand < 65.0
    amplitude_deg = SHOT_2643["q_deg_s"] / (2 * math.pi * f_hand)
    assert 14.0 < amplitude_deg < 18.0

    h = 1e-6
    Cp, flag = coeffs_np(siad, flight_condition(mach, alpha=h))
    Cm, _ = coeffs_np(siad, flight_condition(mach, alpha=-h))
    assert not flag
    dCM = (Cp[4] - Cm[4]) / (2 * h)
    f_model = math.sqrt(-dCM * Q * S * SIAD_D / SIAD_IYY) / (2 * math.pi)
    np.testing.assert_allclose(f_model, f_hand, rtol=1e-8)
    np.testing.assert_allclose(siad.REFERENCE["d_m"], SIAD_D)
    np.testing.assert_allclose(siad.REFERENCE["x_cg_over_d"], 0.161)


def test_siad_axial_force_smooth_and_closed_form():
    """The Mach law is modified Newtonian (Rayleigh pitot Cp_max) plus a base term: check it
    against Cp_max computed here from normal-shock relations, and its smoothness."""
    p = siad.default_params()
    for mach in (1.5, 2.0, 3.0, 4.5):
        g = GAMMA
        m2 = mach * mach
        p2 = (2 * g * m2 - (g - 1)) / (g + 1)  # static pressure ratio across the normal shock
        m2n = (1 + 0.5 * (g - 1) * m2) / (g * m2 - 0.5 * (g - 1))  # post-shock Mach^2
        p02 = p2 * (1 + 0.5 * (g - 1) * m2n) ** (g / (g - 1))  # isentropic to rest
        cpmax = (p02 - 1) * 2 / (g * m2)
        C, _ = coeffs_np(siad, flight_condition(mach))
        np.testing.assert_allclose(C[0], p.K_fore * cpmax + p.f_base * 2 / (g * m2), rtol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 8, 33, 80])
def test_count_at_or_below_is_searchsorted_right(n):
    """The loop-free interval search used by the tables (US76 layers, wind profiles, jet
    schedules, PCHIP) against numpy's searchsorted, on and between the breaks, below and
    above, for an unrolled (n <= 32) and a reduced table, in numpy and under jit/vmap."""
    from oracles.interp import count_at_or_below

    rng = np.random.default_rng(n)
    breaks = np.sort(rng.uniform(-5.0, 5.0, n))
    xq = np.concatenate([breaks, rng.uniform(-7.0, 7.0, 50), [-np.inf, np.inf]])
    want = np.searchsorted(breaks, xq, side="right")
    got_np = np.array([count_at_or_below(breaks, x, np) for x in xq])
    got_jax = jax.jit(jax.vmap(lambda x: count_at_or_below(jnp.asarray(breaks), x, jnp)))(xq)
    np.testing.assert_array_equal(got_np, want)
    np.testing.assert_array_equal(np.asarray(got_jax), want)
