"""The shipped ``roofline`` case (benchmarks/bench_roofline.py) against an independent numpy RK4.

The reference below writes the case's equations out by hand: flat Earth with uniform gravity
along +z (NED), constant air, the linear aeroballistic coefficients with the Mach table for
C_A, and the project's frozen scheme (coefficients from X(t_n), held over the four stages,
dynamic pressure re-evaluated at each stage), quaternion renormalized after each step.
"""

import numpy as np
import pytest

import sixdof_jax as sj

MT = np.array([1.0, 1.3, 1.8, 2.4, 2.7, 3.1, 3.7, 4.3])
CAT = np.array([0.863, 0.731, 0.585, 0.484, 0.435, 0.373, 0.309, 0.271])
M_KG, I_B = 1.588, np.array([1.92526e-4, 9.87035e-3, 9.87035e-3])
D, RHO, A, G = 0.03, 1.225, 340.294, 9.80665
C_NA, C_MA, C_MQ, C_LP = 10.5, -18.9, -306.5, -18.3
S = np.pi * D * D / 4


def _R(q):
    q0, q1, q2, q3 = q
    return np.array([[1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
                     [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)],
                     [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)]])


def _coefficients(y):
    v, w = y[3:6], y[10:13]
    V = np.linalg.norm(v)
    h = D / (2 * V)
    return np.array([np.interp(V / A, MT, CAT), -C_NA * v[1] / V, C_NA * v[2] / V,
                     C_LP * w[0] * h, C_MA * v[2] / V + C_MQ * w[1] * h,
                     -C_MA * v[1] / V + C_MQ * w[2] * h])


def _deriv(y, C):
    v, q, w = y[3:6], y[6:10], y[10:13]
    R = _R(q)
    k = 0.5 * RHO * (v @ v) * S  # dynamic pressure at this stage, coefficients held
    F = k * np.array([-C[0], C[1], -C[2]])
    M = k * D * C[3:]
    dv = F / M_KG + R.T @ np.array([0.0, 0.0, G]) - np.cross(w, v)
    dw = (M - np.cross(w, I_B * w)) / I_B
    q0, q1, q2, q3 = q
    p_, q_, r_ = w
    dq = 0.5 * np.array([-q1 * p_ - q2 * q_ - q3 * r_, q0 * p_ + q2 * r_ - q3 * q_,
                         q0 * q_ + q3 * p_ - q1 * r_, q0 * r_ + q1 * q_ - q2 * p_])
    return np.concatenate([R @ v, dv, dq, dw])


def _numpy_frozen_rk4(y, dt, n):
    for _ in range(n):
        C = _coefficients(y)
        k1 = _deriv(y, C)
        k2 = _deriv(y + dt / 2 * k1, C)
        k3 = _deriv(y + dt / 2 * k2, C)
        k4 = _deriv(y + dt * k3, C)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        y[6:10] /= np.linalg.norm(y[6:10])
    return y


@pytest.fixture(scope="module")
def case():
    return sj.load_case("roofline")


def test_roofline_case_has_the_roofline_constants(case):
    veh, atm = case.model.vehicle, case.model.atmosphere
    air = sj.env.atmosphere.air_state(atm, 0.0)
    np.testing.assert_allclose([float(air.rho), float(air.a)], [RHO, A], rtol=1e-14)
    np.testing.assert_allclose(float(veh.S_m2), S, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(case.model.aero.C_X0), CAT, rtol=0)
    assert case.scheme == "frozen" and case.stop_alt_m is None


def test_roofline_case_matches_an_independent_numpy_rk4(case):
    n = 300
    traj = sj.propagate(case.model, case.x0, dt=case.dt, n_steps=n, save_every=n,
                        scheme=case.scheme, stop_alt_m=None)
    x = traj.x_end
    got = np.concatenate([np.asarray(a) for a in (x.r_I, x.v_B, x.att, x.omega_B)])
    y0 = np.array([0, 0, 0, 680.0, 0, 5.0, 1, 0, 0, 0, 0, 0.1, 0])
    want = _numpy_frozen_rk4(y0, case.dt, n)
    scale = np.array([100.0] * 3 + [680.0] * 3 + [1.0] * 4 + [1.0] * 3)
    np.testing.assert_allclose(got / scale, want / scale, rtol=0, atol=1e-12)
    # and the run really moved: 300 steps of 4.4e-4 s at ~670 m/s
    assert 80.0 < got[0] < 95.0
