"""Range-data reconstruction against an independent simulator (tests/estimate/range_sim.py).

Synthetic shots of an ANF-like finner at Mach 2.5 over a 200 m range, 25 stations, noise
0.5 mm in position and 0.1 deg in angle, are made by scipy's DOP853 on the test's own 6-DOF
equations; the fit (sixdof_jax's propagator, exact Jacobians) must recover the truth within
its reported uncertainty. One compiled Jacobian (one layout, one step count, one station
count) serves every fit in this file.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.estimate import INITIAL, FitSettings, fit, range_data
import importlib

F = importlib.import_module("sixdof_jax.estimate.fit")  # the module (the package exports the function)
from sixdof_jax.estimate.rangedata import write_range_csv
from tests.estimate import range_sim as rs

pytestmark = pytest.mark.slow

T = np.linspace(0.0, 0.235, 25)  # 200 m at 850 m/s
SIG = np.array([0.5e-3] * 3 + [math.radians(0.1)] * 3)
FREE = ("C_X0", "C_X2", "C_Na", "C_ma", "C_mq", "C_lp")
SETTINGS = FitSettings(free=FREE)
GUESS = {k: 1.1 * v for k, v in rs.TRUE_AERO.items()}  # 10 % off


def _truth(init):
    return np.concatenate([[rs.TRUE_AERO[k] for k in FREE], init])


def _noisy(exact, seed, name="shot"):
    rng = np.random.default_rng(seed)
    return range_data(T, exact + rng.normal(0.0, 1.0, exact.shape) * SIG, name=name)


def _model(aero):
    return sj.parse_case(rs.case_dict(aero)).model


def _warm(res):
    """Settings and model that start a fit at an earlier fit's estimates (fewer iterations)."""
    aero = {k: float(v) for k, v in zip(FREE, res.value)}
    init = dict(zip(INITIAL, res.initial[0]))
    return _model(aero), SETTINGS._replace(initial=init)


@pytest.fixture(scope="module")
def shot3():
    init = rs.shot_init(3.0)
    return init, rs.simulate(init, T)


@pytest.fixture(scope="module")
def first_fit(shot3):
    init, exact = shot3
    return fit(_model(GUESS), [_noisy(exact, 0)], SETTINGS)


def test_propagator_and_interpolation_error_far_below_the_noise(shot3):
    """At the true parameters the fit's prediction matches the independent solution to
    within 1 % of the noise in every channel (RK4 at dt <= 1 ms + cubic Hermite)."""
    init, exact = shot3
    d = range_data(T, exact)
    data, n = F._stack([d], tuple(SIG), SETTINGS.dt_s)
    import jax.numpy as jnp
    from sixdof_jax.estimate.parameters import make_layout

    model = _model(GUESS)
    lay = make_layout(model.aero, FREE, (), ["shot"])
    r, _, pred = F._shot_jacobian(jnp.asarray(_truth(init)), model, jnp.asarray(init),
                                  data[0], lay.paths, lay.free_init[0], n)
    err = (np.asarray(pred) - exact) / SIG
    assert np.abs(err).max() < 0.01, np.abs(err).max(axis=0)
    assert np.abs(np.asarray(r)).max() < 0.01
    # the shot has the yaw the issue asks for: a few degrees
    yaw = np.degrees(np.hypot(exact[:, 4] - np.arctan2(-np.gradient(exact[:, 2], T), np.gradient(
        exact[:, 0], T)), exact[:, 5]))
    assert 1.5 < yaw.max() < 6.0


def test_recovery_within_3_sigma(shot3, first_fit):
    init, _ = shot3
    res = first_fit
    assert res.converged, res.message
    z = (res.value - _truth(init)) / res.sigma
    assert np.all(np.abs(z) < 3.0), dict(zip(res.names, z.round(2)))
    assert res.poorly_determined == [], res.warnings
    assert 0.6 < res.s2 < 1.5
    for c, s in zip(("x", "y", "z", "phi", "theta", "psi"), SIG):
        assert 0.6 * s < res.residual_rms[c] < 1.5 * s


def test_spread_over_noise_draws_agrees_with_the_reported_sigma(shot3, first_fit):
    """10 noise draws, each fit started at the first draw's estimate (same compiled code).

    The pooled RMS of (estimate - truth)/sigma over all 18 parameters and draws must be
    1 within 20 %; each parameter's sample spread within a factor 2.2 of its sigma (the
    sampling error of a standard deviation from 10 draws is about 24 %)."""
    init, exact = shot3
    model, st = _warm(first_fit)
    truth = _truth(init)
    zs, est, sig = [], [], []
    for seed in range(1, 11):
        res = fit(model, [_noisy(exact, seed)], st)
        assert res.converged, res.message
        zs.append((res.value - truth) / res.sigma)
        est.append(res.value), sig.append(res.sigma)
    zs, est, sig = np.array(zs), np.array(est), np.array(sig)
    pooled = math.sqrt(np.mean(zs**2))
    ratio = est.std(axis=0, ddof=1) / sig.mean(axis=0)
    print(f"\npooled rms z = {pooled:.3f}; spread/sigma per parameter: "
          + ", ".join(f"{n} {r:.2f}" for n, r in zip(first_fit.names, ratio)))
    assert 0.8 < pooled < 1.2
    assert np.all((ratio > 1 / 2.2) & (ratio < 2.2)), dict(zip(first_fit.names, ratio))
    assert np.all(np.abs(zs) < 4.5)


def test_near_zero_yaw_flags_normal_force_and_pitch_damping(first_fit):
    init = rs.shot_init(0.02)
    exact = rs.simulate(init, T)
    # at most 25 iterations: the flags come from the Jacobian wherever the fit stops (poorly
    # determined directions make Levenberg-Marquardt slow), and they bound the CI time
    res = fit(_model(GUESS), [_noisy(exact, 7)], SETTINGS._replace(max_iterations=25))
    print(f"\nnear-zero yaw: {res.iterations} iterations, converged {res.converged}; "
          + "; ".join(res.warnings))
    assert {"C_Na", "C_mq", "C_X2"} <= set(res.poorly_determined), res.warnings
    assert "C_X0" not in res.poorly_determined
    assert any("C_Na" in w and "poorly determined" in w for w in res.warnings)
    for k in ("C_Na", "C_mq"):
        assert res.parameter(k)[1] > 5 * first_fit.parameter(k)[1]


def test_multiple_fit_of_three_shots_tightens_the_shared_coefficients(shot3, first_fit):
    """Yaw 1, 3 and 5 deg: single fits first (the range workflow), then the multiple fit
    from their estimates; every shared coefficient's sigma is below each single fit's."""
    inits = {"yaw1": rs.shot_init(1.0, p_rad_s=10.0), "yaw3": shot3[0],
             "yaw5": rs.shot_init(5.0, p_rad_s=-20.0)}
    exacts = {k: (shot3[1] if k == "yaw3" else rs.simulate(v, T)) for k, v in inits.items()}
    shots = [_noisy(exacts[k], 20 + i, name=k) for i, k in enumerate(exacts)]
    singles = [fit(_model(GUESS), [s], SETTINGS) for s in shots]
    assert all(r.converged for r in singles)
    mean_aero = {k: float(np.mean([r.parameter(k)[0] for r in singles])) for k in FREE}
    multi = fit(_model(mean_aero), shots, SETTINGS,
                initial=np.concatenate([r.initial for r in singles]))
    assert multi.converged, multi.message
    assert multi.names[6:8] == ["x[yaw1]", "y[yaw1]"] and len(multi.names) == 6 + 36
    truth = np.concatenate([[rs.TRUE_AERO[k] for k in FREE], *inits.values()])
    z = (multi.value - truth) / multi.sigma
    assert np.all(np.abs(z) < 3.0), dict(zip(multi.names, z.round(2)))
    for single in singles:
        for k in FREE:
            assert multi.parameter(k)[1] < single.parameter(k)[1], (single.names, k)
    print("\nsigma single (yaw1, yaw3, yaw5) -> multiple: " + "; ".join(
        f"{k} " + ", ".join(f"{r.parameter(k)[1]:.3g}" for r in singles)
        + f" -> {multi.parameter(k)[1]:.3g}" for k in FREE))
    assert multi.s2 == pytest.approx(1.0, abs=0.35)


def test_huber_loss_via_optax_resists_outliers(shot3, first_fit):
    init, exact = shot3
    d = _noisy(exact, 0)
    y = d.y.copy()
    y[[5, 12, 18], 1] += 4e-3  # three 8-sigma outliers in y ...
    y[9, 4] += math.radians(1.0)  # ... and a 10-sigma one in theta
    bad = range_data(T, y)
    model, st = _warm(first_fit)
    lin = fit(model, [bad], st)
    hub = fit(model, [bad], st._replace(loss="huber", loss_scale=2.0))
    assert hub.converged
    truth = _truth(init)
    z_lin = (lin.value - truth) / first_fit.sigma
    z_hub = (hub.value - truth) / first_fit.sigma
    # against the fit of the clean data, Huber moves less than linear least squares
    d_lin = np.linalg.norm((lin.value - first_fit.value) / first_fit.sigma)
    d_hub = np.linalg.norm((hub.value - first_fit.value) / first_fit.sigma)
    assert d_hub < 0.5 * d_lin, (d_hub, d_lin)
    assert np.abs(z_hub).max() < 3.0 and np.abs(z_lin).max() > np.abs(z_hub).max()


def test_huber_weights_are_psi_over_r():
    _, w = F._loss_fns("huber", 2.0)
    r = np.array([-5.0, -1.0, 0.0, 0.5, 3.0])
    np.testing.assert_allclose(w(r), [2 / 5, 1.0, 1.0, 1.0, 2 / 3], rtol=1e-14)
    rho, w = F._loss_fns("log_cosh", 2.0)
    np.testing.assert_allclose(w(np.array([4.0])), [2.0 * math.tanh(2.0) / 4.0], rtol=1e-12)
    assert rho(np.array([4.0])) == pytest.approx(4.0 * math.log(math.cosh(2.0)), rel=1e-12)


def test_cli_writes_fit_json_residuals_and_plot(tmp_path, shot3, first_fit):
    init, exact = shot3
    d = _noisy(exact, 0, name="shot")
    y = d.y.copy()
    y[::2, 3] = np.nan  # roll read at every other station only
    write_range_csv(tmp_path / "shot.csv", range_data(T, y, name="shot"), sigmas=False)
    est = {k: float(v) for k, v in zip(FREE, first_fit.value)}
    aero = "\n".join(f"{k} = {v!r}" for k, v in est.items())
    ini = ", ".join(f"{c}_{u} = {float(v) * s!r}" for c, v, (u, s) in zip(
        INITIAL, first_fit.initial[0], (sj_units(c) for c in INITIAL)))
    (tmp_path / "case.toml").write_text(f"""
[vehicle]
m_kg = {rs.MASS}
I_B_kg_m2 = [{rs.I_XX}, {rs.I_YY}, {rs.I_YY}]
S_m2 = {rs.S}
L_m = {rs.D}
[planet]
model = "flat"
[atmosphere]
model = "constant"
p_Pa = {rs.P_AIR}
T_K = {rs.T_AIR}
R_J_kgK = {rs.R_AIR}
[aero]
model = "aeroballistic"
rates = "inertial"
{aero}
[fit]
initial = {{ {ini} }}
""")
    from sixdof_jax.cli import main

    rc = main(["reconstruct", str(tmp_path / "case.toml"), str(tmp_path / "shot.csv"),
               "--out", str(tmp_path / "out")])
    assert rc == 0
    out = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert set(out) >= {"parameters", "initial_state", "correlation", "residual_rms",
                        "iterations", "converged"}
    assert out["converged"] is True and list(out["parameters"]) == list(FREE)
    for k in FREE:
        p = out["parameters"][k]
        assert abs(p["value"] - rs.TRUE_AERO[k]) < 3 * p["sigma"]
    c = np.array(out["correlation"]["matrix"])
    np.testing.assert_allclose(np.diag(c), 1.0, rtol=1e-12)
    np.testing.assert_allclose(c, c.T, atol=1e-12)
    ist = out["initial_state"]["shot"]
    assert abs(ist["theta_deg"]["value"] - math.degrees(init[7])) < 3 * ist["theta_deg"]["sigma"]
    lines = (tmp_path / "out" / "residuals.csv").read_text().splitlines()
    assert len(lines) == 1 + T.size and lines[0].startswith("shot,t_s,x_meas_m")
    assert (tmp_path / "out" / "residuals.png").stat().st_size > 10_000
    assert out["residual_rms"]["x_m"] == pytest.approx(
        float(np.sqrt(np.mean([float(r.split(",")[4]) ** 2 for r in lines[1:]]))), rel=1e-12)


def sj_units(c):
    from sixdof_jax.estimate.parameters import INITIAL_UNITS

    return INITIAL_UNITS[c]
