"""The physics of the paper's two reference shots (docs/design.md section 6), against linear
theory computed here by hand from the tables (never from the code's earlier output): the ANF
pitch frequency, the SIAD epicyclic (nutation/precession) frequencies and amplitude, and the
curvature error of the paper's pseudo-flat planet (section IV, Fig. 12).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np
import pytest
from scipy.optimize import curve_fit

import sixdof_jax  # noqa: F401  (x64)
from oracles.interface import FlightCondition
from oracles.surrogates import anf, siad
from sixdof_jax.core.events import Event
from sixdof_jax.core.rotations import quat_to_dcm
from sixdof_jax.env.kinematics import geodetic, initial_state
from sixdof_jax.env.planet import G0, Planet, R_VE
from sixdof_jax.io import load_case
from tests.aero.helpers import DEG, GAMMA, R_AIR, _leaf_rel_err, _run, _with_aero  # noqa: F401


# ---------------------------------------------------------------------------------------------
# ANF drop: pitch frequency


def _anf_cma(mach):
    """C_ma of the ANF surrogate at ``mach``, read off its pitching moment at a tiny alpha."""
    a = 1e-4
    C, _ = anf.coefficients(FlightCondition(mach, a, 0.0, a, 0, 0, 0, 0, 0, 0, 0, 0),
                            anf.default_params())
    return C[4] / math.sin(a)


#: ANF frequency. Linear theory sqrt(-C_ma Q S d / I_yy) with the Mach-2 values, and its mean
#: along the closed-form drag decay V(t) = V0 / (1 + k V0 t) (Q falls 1.8 % over the run,
#: |C_ma(M)| rises 1.2 % as Mach falls to 1.98: the two move omega by -0.9 % and +0.6 %).
#: Neglected: damping (zeta = 0.028 shifts omega by -0.04 %), the normal-force coupling
#: (+0.03 %), gravity's turning of the path (it forces the trend the fit removes). The fit of a
#: damped cosine over 1.7 cycles of a slightly chirping signal: ~0.1 %. Tolerance 0.5 %.
ANF_FREQ_REL = 5e-3


def test_anf_drop_pitch_frequency(anf_case, anf_native):
    tr = anf_native
    veh = anf_case.model.vehicle
    I_yy, S, d, m = float(veh.inertia_tensor()[1, 1]), float(veh.S_m2), float(veh.L_m), float(veh.m_kg)
    p, T = 101325.0, 288.15
    rho, a = p / (R_AIR * T), math.sqrt(GAMMA * R_AIR * T)
    V0 = 2.0 * a
    Q0 = 0.5 * rho * V0 * V0
    omega_mach2 = math.sqrt(-_anf_cma(2.0) * Q0 * S * d / I_yy)
    assert omega_mach2 == pytest.approx(122.07, abs=0.05)  # docs/surrogates.md: 122.1 rad/s
    # mean along V(t) = V0 / (1 + k V0 t), k = rho S C_A / (2 m)
    C_A = anf.coefficients(FlightCondition(2.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
                           anf.default_params())[0][0]
    k = rho * S * C_A / (2 * m)
    ts = np.linspace(0.0, anf_case.n_steps * anf_case.dt, 401)
    Vs = V0 / (1 + k * V0 * ts)
    omega_mean = np.mean([math.sqrt(-_anf_cma(v / a) * 0.5 * rho * v * v * S * d / I_yy)
                          for v in Vs])

    # pitch rate: a trend (the path turns at -g/V) plus a damped oscillation
    t, q = np.asarray(tr.t), np.asarray(tr.x.omega_B[:, 1])
    assert np.ptp(q) > 0.01  # it does oscillate: 0.029 rad/s peak to peak

    def model(t, c0, c1, A, lam, w, ph):
        return c0 + c1 * t + A * np.exp(-lam * t) * np.cos(w * t + ph)

    popt, _ = curve_fit(model, t, q, p0=[-G0 / V0, 0.0, G0 / V0, 3.0, omega_mach2, 0.0])
    resid = q - model(t, *popt)
    assert np.std(resid) < 1e-3 * np.std(q)  # the model describes the signal
    omega_meas = abs(popt[4])
    assert omega_meas == pytest.approx(omega_mean, rel=ANF_FREQ_REL)
    assert omega_meas == pytest.approx(omega_mach2, rel=ANF_FREQ_REL)


# ---------------------------------------------------------------------------------------------
# SIAD shot 2643: epicyclic pitch/yaw motion


def _complex_yaw(tr):
    """Nose direction relative to the initial velocity direction, as the complex angle
    xi = theta_t exp(i phi) in a fixed (non-rolling) frame (e2 horizontal, e3 = e1 x e2)."""
    R_IB = np.asarray(jax.vmap(quat_to_dcm)(tr.x.att))
    nose = R_IB[:, :, 0]
    v0 = R_IB[0] @ np.asarray(tr.x.v_B[0])
    e1 = v0 / np.linalg.norm(v0)
    e2 = np.cross([0.0, 0.0, 1.0], e1)
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(e1, e2)
    y, z = nose @ e2, nose @ e3
    s = np.hypot(y, z)
    return np.arctan2(s, nose @ e1) * (y + 1j * z) / s


def _prony2(xi, dt):
    """Two complex exponentials through a uniformly sampled complex signal (Prony):
    xi[n+2] = a1 xi[n+1] + a0 xi[n]; the roots z_j give s_j = log(z_j) / dt."""
    X = np.stack([xi[1:-1], xi[:-2]], axis=1)
    coef, *_ = np.linalg.lstsq(X, xi[2:], rcond=None)
    s = np.log(np.roots([1.0, -coef[0], -coef[1]])) / dt
    fit = np.linalg.norm(xi[2:] - X @ coef) / np.linalg.norm(xi[2:])
    return s, fit


def siad_linear_theory(m, I_xx, I_yy, d, C_ma, C_m3, C_A0, T_run):
    """Shot 2643 by hand, from Tables 2-3 and the surrogate's coefficients.

    Fixed-plane complex yaw xi = beta + i alpha (nose relative to the velocity, y + i z of the
    range frame). For a spinning symmetric body (Murphy's linear theory)

        xi'' - i P xi' + omega0^2 xi = 0,   P = I_xx p / I_yy,   omega0^2 = -C_ma Q S d / I_yy,

    whose modes exp(i w t) have w_{1,2} = P/2 +- sqrt(P^2/4 + omega0^2) (w1 w2 = -omega0^2,
    w1 + w2 = P). Amplitudes from xi(0), xi'(0): K1 = (xi'0 - i w2 xi0) / (i (w1 - w2)),
    K2 = xi0 - K1; the total angle of attack swings between ||K1| - |K2|| and |K1| + |K2|.

    Corrections applied (both are first order and larger than the tolerance):
    * drag: V(t) = V0 / (1 + k V0 t), k = rho S C_A0 / (2 m), so omega0^2 ~ V^2 falls 8 % over
      the run; use the run average <V / V0> in omega0 (mean of omega, to first order);
    * the cubic moment, quasi-linear (Murphy): in the angle, C_m = C_ma sin a + C_m3 sin^3 a
      = C_ma a + c3 a^3 with c3 = C_m3 - C_ma / 6; mode j sees the slope
      C_ma + c3 (|K_j|^2 + 2 |K_other|^2).
    """
    p_Pa, T = 19870.0, 294.2
    rho, a = p_Pa / (R_AIR * T), math.sqrt(GAMMA * R_AIR * T)
    v = np.array([1188.9, -0.75, -0.11])
    V0 = float(np.linalg.norm(v))
    theta, psi = -1.64 * DEG, 0.74 * DEG
    p, q, r = -1890.0 * DEG, 6100.0 * DEG, -1030.0 * DEG
    S = math.pi * d * d / 4
    Q0 = 0.5 * rho * V0 * V0
    k = rho * S * C_A0 / (2 * m)
    u = k * V0 * T_run
    mean_V = math.log1p(u) / u  # <V/V0> over the run

    P = I_xx * p / I_yy
    w0sq = -C_ma * Q0 * S * d / I_yy
    # small-angle initial yaw: nose (1, psi, -theta), velocity (1, v_y/V, v_z/V) in NED;
    # nose rate omega x x_B = (0, r, -q) (phi = 0: body y, z along the range y, z)
    xi0 = (psi - v[1] / V0) + 1j * (-theta - v[2] / V0)
    xid0 = r - 1j * q

    def modes(M1, M2):
        return P / 2 + math.sqrt(P * P / 4 + M1), P / 2 - math.sqrt(P * P / 4 + M2)

    w1, w2 = modes(w0sq, w0sq)
    K1 = (xid0 - 1j * w2 * xi0) / (1j * (w1 - w2))
    K2 = xi0 - K1
    c3 = C_m3 - C_ma / 6.0
    M1 = w0sq * mean_V**2 * (1 + c3 / C_ma * (abs(K1) ** 2 + 2 * abs(K2) ** 2))
    M2 = w0sq * mean_V**2 * (1 + c3 / C_ma * (abs(K2) ** 2 + 2 * abs(K1) ** 2))
    w1c, w2c = modes(M1, M2)
    return dict(P=P, omega0=math.sqrt(w0sq), w_linear=(w1, w2), w=(w1c, w2c),
                K=(abs(K1), abs(K2)), amp_max=abs(K1) + abs(K2),
                amp_min=abs(abs(K1) - abs(K2)), Q0=Q0, mach0=V0 / a)


#: SIAD frequencies. After the two corrections in siad_linear_theory, what is left: the
#: geometric large-angle terms of the rigid-body kinematics (order a^2/6 ~ 1 % at the 16 deg
#: peak, ~0.5 % averaged over the motion), the incidence dependence of the drag (C_A2 s2 lowers
#: C_A ~3 % on average, i.e. ~0.15 % in omega), damping (|Re s| / |w| < 2e-3) and the path's
#: turning by lift (~0.3 rad/s against 108 rad/s of transverse rate). Tolerance 1 %. Without the
#: gyroscopic term both modes would be +-omega0, 7-8 % off; without the corrections, 4 % off.
SIAD_FREQ_REL = 1e-2
#: SIAD amplitude, against the linear |K1| + |K2| at the start: the drag decay lets the
#: amplitude grow as omega0^(-1/2) ~ Q^(-1/4) (+2 % by the end), the softening cubic moment
#: swings it further (~+1 %), and theta_t vs its sine is 1.3 % at 16 deg. Tolerance +-5 %.
SIAD_AMP_REL = 5e-2


@pytest.fixture(scope="module")
def siad_traj(siad_case):
    return _run(siad_case.model, siad_case.x0, siad_case)


def test_siad_shot_epicyclic_frequencies(siad_case, siad_traj):
    case, tr = siad_case, siad_traj
    assert tr.event == Event.COMPLETED and int(tr.n_out_of_range) == 0
    veh = case.model.vehicle
    I = np.diag(np.asarray(veh.inertia_tensor()))
    par = siad.default_params()
    mach0 = 1188.9 / math.sqrt(GAMMA * R_AIR * 294.2)
    C_A0 = float(siad.coefficients(FlightCondition(mach0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
                                   par)[0][0])
    th = siad_linear_theory(float(veh.m_kg), I[0], I[1], float(veh.L_m), par.C_ma, par.C_m3,
                            C_A0, case.n_steps * case.dt)
    assert th["omega0"] == pytest.approx(380.9, abs=0.1)  # docs/surrogates.md: 60.6 Hz
    assert th["mach0"] == pytest.approx(3.458, abs=1e-3)

    s, fit = _prony2(_complex_yaw(tr), case.dt)
    assert fit < 1e-4  # two modes describe the motion
    w_meas = sorted(s.imag, key=lambda w: -w)  # (w1 > 0 slow, w2 < 0 fast) for p < 0
    w1, w2 = th["w"]
    assert w_meas[0] == pytest.approx(w1, rel=SIAD_FREQ_REL), (w_meas, th["w"])
    assert w_meas[1] == pytest.approx(w2, rel=SIAD_FREQ_REL), (w_meas, th["w"])
    # the gyroscopic split is resolved: the non-rolling +-omega0 would fail
    omega0_mean = math.sqrt(-w1 * w2)
    assert abs(w_meas[0]) < omega0_mean * (1 - 5 * SIAD_FREQ_REL)
    assert abs(w_meas[1]) > omega0_mean * (1 + 5 * SIAD_FREQ_REL)
    # both modes are lightly damped (C_mq = -0.2)
    assert np.all(np.abs(s.real) < 2e-3 * np.abs(s.imag))


def test_siad_shot_total_angle_of_attack_amplitude(siad_case, siad_traj):
    case, tr = siad_case, siad_traj
    veh = case.model.vehicle
    I = np.diag(np.asarray(veh.inertia_tensor()))
    par = siad.default_params()
    th = siad_linear_theory(float(veh.m_kg), I[0], I[1], float(veh.L_m), par.C_ma, par.C_m3,
                            1.45, case.n_steps * case.dt)
    assert th["amp_max"] / DEG == pytest.approx(16.26, abs=0.01)
    alpha_t = np.abs(_complex_yaw(tr))
    # the velocity hardly turns (lift, gravity: < 0.05 deg), so this is the total angle of attack
    amp = alpha_t.max()
    assert amp == pytest.approx(th["amp_max"], rel=SIAD_AMP_REL), amp / DEG
    assert 15.0 * DEG < amp < 18.4 * DEG  # docs/design.md: ~16 deg; the paper's shots: up to 18.4
    # the arms nearly cancel at the minima (|K1| - |K2| = 0.47 deg)
    assert alpha_t.min() < th["amp_min"] + 0.5 * DEG


def test_siad_gcm2_reading_is_three_times_faster_and_small(siad_case):
    # g cm^2 taken literally: ten times less I_yy, sqrt(10) times omega0, ~1/3 the amplitude
    case = load_case("siad_2643_gcm2")
    n = 200  # 3 ms: the two arms line up once (beat period 2.6 ms)
    tr = _run(case.model, case.x0, case, n_steps=n)
    amp = np.abs(_complex_yaw(tr)).max()
    assert 4.0 * DEG < amp < 7.0 * DEG, amp / DEG
    s, _ = _prony2(_complex_yaw(tr), case.dt)
    omega0 = math.sqrt(-np.prod(s.imag))
    assert omega0 == pytest.approx(380.9 * math.sqrt(10), rel=0.05)  # drag lowers it ~1 %


# ---------------------------------------------------------------------------------------------
# cross-code: flat Earth vs the paper's pseudo-flat planet (section IV, Fig. 12)


def _pseudo_flat_run(case_pf, R_m):
    planet = Planet.pseudo_flat(R_m=R_m)
    model = dataclasses.replace(case_pf.model, planet=planet)
    x0 = initial_state(planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[680.587976052178, 0.0, 0.0],
                       euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
    return planet, _run(model, x0, case_pf)


def test_cross_code_curvature_error_scales_as_one_over_R(anf_case, anf_native):
    """Leading order in 1/R, starting on the surface (|g| = g0 on both planets).

    In the start's local-vertical frame V0 the sphere's gravity is
    g (-x/R, 0, 1 + 2 z/R) + O(1/R^2) (x downrange, z the drop): the horizontal tilt gives
    d2(dx)/dt2 = -g x(t) / R, i.e. dx = -(g/R) (V0 t^3/6 - D t^4/24) with x = V0 t - D t^2/2
    (drag deceleration D); the gradient term is ~g^2 t^4/(12 R) ~ 5e-13 m, negligible. The
    attitude relative to the local vertical differs by the central angle x/R (V turns with
    the position; the body does not). Vertical components are not tested: at 1e9 m the ECI
    position resolves only ulp(R) = 1.2e-7 m, and the round-off of 200 steps swamps 1e-12.
    """
    case_pf = load_case("anf_drop_pseudo_flat")
    r_flat = np.asarray(anf_native.x.r_I)
    R_flat = np.asarray(jax.vmap(quat_to_dcm)(anf_native.x.att))
    t = np.asarray(anf_native.t)
    V0 = 680.587976052178
    C_A = anf.coefficients(FlightCondition(2.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
                           anf.default_params())[0][0]
    veh = anf_case.model.vehicle
    D = C_A * 0.5 * (101325.0 / (R_AIR * 288.15)) * V0**2 * float(veh.S_m2) / float(veh.m_kg)
    x_flat = V0 * t - 0.5 * D * t * t
    errs = {}
    for R_m in (1e9, 4e9):
        planet, tr = _pseudo_flat_run(case_pf, R_m)
        r = np.asarray(tr.x.r_I)
        R_V0I = np.asarray(R_VE(planet, 0.0, 0.0))  # E = I: non-rotating
        disp = (r - r[0]) @ R_V0I.T
        dx = disp[:, 0] - (r_flat[:, 0] - r_flat[0, 0])
        pred = -(G0 / R_m) * (V0 * t**3 / 6 - D * t**4 / 24)
        i = slice(20, None)  # from step 20 on, where dx >> the round-off of x (~1e-14 m)
        np.testing.assert_allclose(dx[i], pred[i], rtol=1e-2)
        errs[R_m] = dx[-1]
        # lateral: nothing drives it
        assert np.max(np.abs(disp[:, 1])) < 1e-15
        # vertical: round-off of the 1e9 m position only (well under one ulp per step)
        dz = disp[:, 2] - (r_flat[:, 2] - r_flat[0, 2])
        assert np.max(np.abs(dz)) < case_pf.n_steps * np.spacing(R_m)
        # orientation relative to the local verticals: the central angle x/R
        g = jax.vmap(lambda ri: geodetic(planet, ri, 0.0))(tr.x.r_I)
        R_VB = np.einsum("nij,njk->nik",
                         np.asarray(jax.vmap(lambda a, b: R_VE(planet, a, b))(g.lat, g.lon)),
                         np.asarray(jax.vmap(quat_to_dcm)(tr.x.att)))
        dR = np.einsum("nji,njk->nik", R_flat, R_VB)
        ang = np.arcsin(np.linalg.norm(0.5 * np.stack(
            [dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0], dR[:, 1, 0] - dR[:, 0, 1]],
            axis=1), axis=1))
        np.testing.assert_allclose(ang[1:], x_flat[1:] / R_m, rtol=1e-3)
    # the 1/R scaling itself
    assert errs[1e9] / errs[4e9] == pytest.approx(4.0, rel=1e-2)
