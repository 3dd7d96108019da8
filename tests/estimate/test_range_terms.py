"""Hidden-truth reconstructions with the range-reduction terms (issue 25 item 4).

Synthetic shots from a truth set of coefficients, made by an independent simulator
(tests/estimate/range_sim_terms.py: scipy's DOP853 on the test's own 6-DOF equations, the
terms written out again), with noise of 0.5 mm in position and 0.1 deg in angle; the fit
(sixdof_jax's propagator, exact Jacobians) must recover the truth within its stated
uncertainty (|estimate - truth| < 3 sigma for every parameter):

* a finned shot (the ANF-like vehicle of range_sim.py at Mach 2.5) launched without spin
  that spins up by fin cant towards its steady roll rate p d/(2V) = -C_l_delta delta_f/C_lp;
* a spin-stabilized shot (a gyroscopically stable body, C_ma > 0, 306 rad/s at 300 m/s,
  roll not measured) whose yaw arms are damped or driven by the Magnus moment C_npa, with
  the Magnus force C_Ypa free too.

First the model itself: at the true parameters, with every term switched on, the fit's
prediction matches the independent simulator to within 1 % of the noise. (Measured: the
sign of any one term flipped in the simulator moves that shot by 0.18 sigma (C_npa) to 1750
sigma (C_l_delta), C_Ypa 0.26 sigma: each far beyond the 0.01 sigma allowed.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.estimate import INITIAL, FitSettings, fit, range_data
from sixdof_jax.estimate.fit import predict
from tests.estimate import range_sim as rs
from tests.estimate import range_sim_terms as rt

pytestmark = pytest.mark.slow

SIG = np.array([0.5e-3] * 3 + [math.radians(0.1)] * 3)
FIN = dict(m=rs.MASS, d=rs.D, I_x=rs.I_XX, I_y=rs.I_YY)
SHELL = dict(m=0.6, d=0.03, I_x=1.0e-4, I_y=2.0e-4)  # I_x/I_y = 0.5: a short spinner
CANT = math.radians(0.5)


def _noisy(exact, seed, t, roll_measured=True):
    y = exact + np.random.default_rng(seed).normal(0.0, 1.0, exact.shape) * SIG
    if not roll_measured:
        y[:, 3] = np.nan
    return range_data(t, y)


def _model(aero, veh):
    """The case's model: ``aero`` in case-file keys (the cant as ``delta_f_rad``)."""
    keys = {("delta_f_rad" if k == "delta_f" else k): v for k, v in aero.items()}
    return sj.parse_case(rt.case_dict(keys, veh)).model


def _check_recovery(res, truth_aero, free, init, fixed=()):
    truth = np.concatenate([[truth_aero[k] for k in free],
                            [v for c, v in zip(INITIAL, init) if c not in fixed]])
    z = (res.value - truth) / res.sigma
    print(f"\n{res.iterations} iterations, s2 = {res.s2:.3f}; " + "; ".join(
        f"{n} {v:.5g} +- {s:.2g} (truth {t:.5g}, z {zz:+.2f})"
        for n, v, s, t, zz in zip(res.names, res.value, res.sigma, truth, z) if n in free))
    assert res.converged, res.message
    assert np.all(np.abs(z) < 3.0), dict(zip(res.names, z.round(2)))
    assert 0.6 < res.s2 < 1.5
    return z


def test_prediction_with_every_term_matches_the_independent_simulator():
    aero = {**rs.TRUE_AERO, "C_ma3": 40.0, "C_npa": 0.8, "C_m0": 0.012, "C_n0": -0.007,
            "C_l_delta": 3.0, "delta_f": CANT, "C_Ypa": -4.0, "C_Nq": 110.0, "C_Na3": -30.0}
    t = np.linspace(0.0, 0.235, 25)
    init = rs.shot_init(3.0, p_rad_s=60.0)
    exact = rt.simulate(init, t, aero, FIN)
    pred = predict(_model(aero, FIN), init, t,
                   FitSettings(free=("C_X0",), fixed_initial=INITIAL, dt_s=5e-4))
    err = pred - exact
    err[:, 3:] = (err[:, 3:] + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(err / SIG).max() < 0.01, np.abs(err / SIG).max(axis=0)
    # and the terms matter: without them the same shot is tens of sigma away
    base = {k: aero[k] for k in (*rs.TRUE_AERO, "C_ma3", "C_npa")}
    off = predict(_model(base, FIN), init, t,
                  FitSettings(free=("C_X0",), fixed_initial=INITIAL, dt_s=5e-4)) - exact
    off[:, 3:] = (off[:, 3:] + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(off / SIG).max() > 20.0


def test_finned_shot_spinning_up_by_fin_cant():
    t = np.linspace(0.0, 0.235, 25)
    truth = {**rs.TRUE_AERO, "C_l_delta": 3.0, "delta_f": CANT}
    init = rs.shot_init(3.0, p_rad_s=0.0)  # no spin at the first station
    exact = rt.simulate(init, t, truth, FIN)
    p_ss = -2 * 850.0 * truth["C_l_delta"] * CANT / (truth["C_lp"] * rs.D)
    free = ("C_X0", "C_X2", "C_Na", "C_ma", "C_mq", "C_lp", "C_l_delta")
    guess = {k: (1.1 * v if k in free else v) for k, v in truth.items()}  # 10 % off
    res = fit(_model(guess, FIN), [_noisy(exact, 11, t)], FitSettings(free=free))
    z = _check_recovery(res, truth, free, init)
    assert res.poorly_determined == [], res.warnings
    # roll driving and damping both identified from the spin-up (their ratio is p_ss)
    for k in ("C_l_delta", "C_lp"):
        assert res.parameter(k)[1] < 0.01 * abs(truth[k])
    ld, lp = res.parameter("C_l_delta")[0], res.parameter("C_lp")[0]
    p_fit = -2 * 850.0 * ld * CANT / (lp * rs.D)
    print(f"steady roll rate {p_ss:.2f} rad/s (truth), {p_fit:.2f} (fit); z {z[:7].round(2)}")
    assert p_fit == pytest.approx(p_ss, rel=2e-3)


def test_spin_stabilized_shot_with_magnus_moment_and_force():
    t = np.linspace(0.0, 0.6, 48)  # 180 m at 300 m/s
    truth = {"C_X0": 0.30, "C_X2": 3.0, "C_Na": 2.5, "C_ma": 0.5, "C_mq": -8.0,
             "C_lp": -0.03, "C_npa": 1.0, "C_Ypa": -1.0}
    yaw = math.radians(4.0)
    init = np.array([0.0, 0.0, -1.5, 300.0, 0.0, 0.0, 0.0, 0.6 * yaw, -0.4 * yaw, 306.0,
                     20.0 * yaw, 30.0 * yaw])
    # gyroscopic stability factor (I_x p)^2 / (4 I_y Q S d C_ma): about 2
    Q = 0.5 * rs.RHO * 300.0**2
    Sg = (SHELL["I_x"] * 306.0) ** 2 / (4 * SHELL["I_y"] * Q * math.pi * 0.03**3 / 4 * 0.5)
    assert 1.5 < Sg < 2.5
    exact = rt.simulate(init, t, truth, SHELL)
    free = ("C_X0", "C_Na", "C_ma", "C_mq", "C_npa", "C_Ypa")
    guess = {k: (1.1 * v if k in free else v) for k, v in truth.items()}
    # roll is not measured: its angle is held at the truth (an axisymmetric body's roll
    # angle is unobservable), the spin is free from a guess 1 % high (the rifling's)
    st = FitSettings(free=free, fixed_initial=("phi",), initial={"phi": 0.0, "p": 306.0 * 1.01},
                     dt_s=4e-4)
    res = fit(_model(guess, SHELL), [_noisy(exact, 12, t, roll_measured=False)], st)
    _check_recovery(res, truth, free, init, fixed=("phi",))
    # the Magnus moment is identified; the Magnus force, a fraction of a percent of the
    # normal force, is not from one 180 m shot, and the fit says so
    assert res.parameter("C_npa")[1] < 0.15 * truth["C_npa"]
    assert res.poorly_determined == ["C_Ypa"], res.warnings
