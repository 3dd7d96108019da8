"""The range-reduction terms of the aeroballistic model (sixdof_jax/aero/aeroballistic.py).

Each term against its closed form: the coefficients against the formulas written out in
(u, v, w, p, q, r); C_Nq against a tail fin's local angle of attack; the Magnus force at a
point against the Magnus moment; the trim angle ``w/V = -C_m0/C_ma`` and the steady roll rate
of fin cant ``p d/(2V) = -C_l_delta delta_f / C_lp`` (with its exponential spin-up) from
propagated flights.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from oracles.interface import FlightCondition
from sixdof_jax.aero import AeroContext
from sixdof_jax.estimate.parameters import aero_parameters
from sixdof_jax.io import CaseError

D = 0.03
BASE = dict(C_X0=0.3, C_X2=2.5, C_Na=10.5, C_ma=-18.9, C_mq=-306.5, C_lp=-18.3, C_ma3=40.0,
            C_npa=0.7)
TERMS = dict(C_m0=0.013, C_n0=-0.008, C_l_delta=2.9, delta_f=math.radians(0.7), C_Ypa=-0.45,
             C_Nq=120.0, C_Na3=-35.0)
CTX = AeroContext(t=0.0, step=0, dt=1e-3)


def _fc(u, v, w, p, q, r, a=340.0):
    V = math.sqrt(u * u + v * v + w * w)
    return FlightCondition(mach=V / a, alpha=math.atan2(w, u), beta=math.asin(v / V),
                           alpha_t=math.acos(u / V), Q=1.0, rho=1.2, a=a, V=V, Re=1e6,
                           p_hat=p * D / (2 * V), q_hat=q * D / (2 * V), r_hat=r * D / (2 * V))


def _reference(P, u, v, w, p, q, r):
    """Every term of the module docstring, in the body velocity components and rates."""
    V = math.sqrt(u * u + v * v + w * w)
    d2 = (v * v + w * w) / V**2
    h = D / (2 * V)
    Cm = P["C_ma"] + P["C_ma3"] * d2
    CN = P["C_Na"] + P.get("C_Na3", 0.0) * d2
    return np.array([
        P["C_X0"] + P["C_X2"] * d2,
        -CN * v / V + P.get("C_Nq", 0.0) * r * h + P.get("C_Ypa", 0.0) * p * h * w / V,
        CN * w / V + P.get("C_Nq", 0.0) * q * h + P.get("C_Ypa", 0.0) * p * h * v / V,
        P["C_lp"] * p * h + P.get("C_l_delta", 0.0) * P.get("delta_f", 0.0),
        Cm * w / V + P["C_mq"] * q * h + P["C_npa"] * p * h * v / V + P.get("C_m0", 0.0),
        -Cm * v / V + P["C_mq"] * r * h + P["C_npa"] * p * h * w / V + P.get("C_n0", 0.0)])


def _model(P):
    return sj.Aeroballistic(**{k: jnp.asarray(v) for k, v in P.items()})


def _random_states(seed, n=20):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        u = rng.uniform(300.0, 900.0)
        v, w = rng.normal(0.0, 40.0, 2)
        p, q, r = rng.normal(0.0, 50.0, 3)
        yield u, v, w, p, q, r


def test_every_term_matches_its_formula_with_and_without_the_velocity_components():
    P = {**BASE, **TERMS}
    model = _model(P)
    call = jax.jit(lambda fc, vB: model(fc, AeroContext(t=0.0, step=0, dt=1e-3,
                                                        v_air_B=vB)).C)
    for s in _random_states(2):
        want = _reference(P, *s)
        np.testing.assert_allclose(np.asarray(model(_fc(*s), CTX).C), want, rtol=1e-12,
                                   atol=1e-14)
        np.testing.assert_allclose(np.asarray(call(_fc(*s), jnp.array(s[:3]))), want,
                                   rtol=1e-12, atol=1e-14)


def test_terms_are_off_by_default_and_one_at_a_time():
    base = _model(BASE)
    assert all(getattr(base, k) is None for k in TERMS)
    for s in _random_states(3, 5):
        np.testing.assert_array_equal(np.asarray(base(_fc(*s), CTX).C),
                                      np.asarray(_model({**BASE, **dict.fromkeys(
                                          ("C_m0", "C_Nq"), 0.0)})(_fc(*s), CTX).C))
    for k in ("C_m0", "C_n0", "C_Ypa", "C_Nq", "C_Na3"):
        P = {**BASE, k: TERMS[k]}
        s = next(_random_states(4, 1))
        np.testing.assert_allclose(np.asarray(_model(P)(_fc(*s), CTX).C), _reference(P, *s),
                                   rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="both C_l_delta and delta_f"):
        _model({**BASE, "C_l_delta": 1.0})(_fc(*s), CTX)


def test_C_Nq_is_a_tail_fins_normal_force_at_its_local_angle_of_attack():
    """A fin at x_t behind the CG sees the body's rotation as crossflow: (v + r x_t,
    w − q x_t). Its normal force C_Na_f × that / V is the model's C_Na = C_Na_f with
    C_Nq = −2 C_Na_f x_t/d, in both planes (linear: exact)."""
    C_Na_f, x_t = 9.0, -0.16
    model = _model(dict(C_X0=0.0, C_Na=C_Na_f, C_Nq=-2.0 * C_Na_f * x_t / D))
    for u, v, w, p, q, r in _random_states(5, 10):
        V = math.sqrt(u * u + v * v + w * w)
        C = np.asarray(model(_fc(u, v, w, p, q, r), CTX).C)
        assert C[2] == pytest.approx(C_Na_f * (w - q * x_t) / V, rel=1e-12)
        assert C[1] == pytest.approx(-C_Na_f * (v + r * x_t) / V, rel=1e-12)


def test_magnus_force_at_a_point_ahead_of_the_cg_is_the_magnus_moment():
    """The Magnus force of C_Ypa acting at x_M gives, by r × F, the moment of
    C_npa = C_Ypa x_M/d: the two terms' signs agree (module docstring)."""
    C_Ypa, x_M = -0.6, 0.05
    force = _model(dict(C_X0=0.0, C_Ypa=C_Ypa))
    moment = _model(dict(C_X0=0.0, C_npa=C_Ypa * x_M / D))
    for s in _random_states(6, 10):
        C = np.asarray(force(_fc(*s), CTX).C)
        F = np.array([0.0, C[1], -C[2]])  # F_B / (Q S): [-C_A, C_Y, -C_N]
        M = np.cross([x_M, 0.0, 0.0], F) / D
        np.testing.assert_allclose(np.asarray(moment(_fc(*s), CTX).C)[3:], M, rtol=1e-12,
                                   atol=1e-16)
        # at right angles to the plane of yaw (the crossflow (v, w))
        assert abs(F[1] * s[1] + F[2] * s[2]) < 1e-12 * np.linalg.norm(F) * math.hypot(*s[1:3])


def test_cubic_normal_force_in_the_plane_of_yaw():
    model = _model(dict(C_X0=0.0, C_Na=8.0, C_Na3=TERMS["C_Na3"]))
    for u, v, w, *_ in _random_states(7, 10):
        V = math.sqrt(u * u + v * v + w * w)
        delta = math.hypot(v, w) / V  # sin of the total yaw
        C = np.asarray(model(_fc(u, v, w, 0.0, 0.0, 0.0), CTX).C)
        assert math.hypot(C[1], C[2]) == pytest.approx(8.0 * delta + TERMS["C_Na3"] * delta**3,
                                                       rel=1e-12)


# -- propagated flights: no gravity, no drag, constant air (a flat planet with g0 = 0) --------

I_XX, I_YY = 1.92526e-4, 9.87035e-3
MASS, S = 1.588, math.pi * D * D / 4


def _flight(aero, omega=(0.0, 0.0, 0.0), n_steps=2000, dt=2e-4, V=600.0):
    case = sj.parse_case({
        "vehicle": {"m_kg": MASS, "I_B_kg_m2": [I_XX, I_YY, I_YY], "S_m2": S, "L_m": D},
        "planet": {"model": "flat"},
        "atmosphere": {"model": "constant", "p_Pa": 101325.0, "T_K": 288.15},
        "aero": {"model": "aeroballistic", "rates": "inertial", **aero},
        "initial": {"alt_m": 1000.0, "v_NED_m_s": [V, 0.0, 0.0], "omega_B_rad_s": list(omega)},
        "integration": {"dt_s": dt, "n_steps": n_steps, "stop_alt_m": "none"},
    })
    model = case.model.replace("planet.g0_m_s2", 0.0)
    tr = sj.propagate(model, case.x0, dt=dt, n_steps=n_steps, save_every=100, stop_alt_m=None,
                      scheme="standard")
    rho = 101325.0 / (287.05287 * 288.15)
    return tr, 0.5 * rho * V * V


def test_trim_angles_from_C_m0_and_C_n0():
    """No normal force, no roll: the pitch and yaw oscillations damp (C_mq) to the trim,
    where C_ma w/V + C_m0 = 0 and −C_ma v/V + C_n0 = 0."""
    C_ma, C_m0, C_n0 = -17.5, 0.035, -0.02
    # decay rate -Q S d^2 C_mq/(4 V I_yy) = 59/s, against 91 rad/s: 0.4 s is e^-24
    tr, _ = _flight({"C_X0": 0.0, "C_ma": C_ma, "C_mq": -10000.0, "C_m0": C_m0, "C_n0": C_n0})
    v_B = np.asarray(tr.x_end.v_B)
    V = np.linalg.norm(v_B)
    assert V == pytest.approx(600.0, rel=1e-12)  # no force at all
    assert v_B[2] / V == pytest.approx(-C_m0 / C_ma, rel=1e-7)
    assert v_B[1] / V == pytest.approx(C_n0 / C_ma, rel=1e-7)
    assert np.abs(np.asarray(tr.x_end.omega_B)).max() < 1e-8


def test_fin_cant_spins_up_to_the_steady_roll_rate():
    """dp/dt = Q S d (C_l_delta δ_f + C_lp p d/(2V)) / I_xx at zero yaw: p(t) = p_ss (1 −
    e^(−t/τ)), p_ss = −2V C_l_delta δ_f/(C_lp d), τ = −2V I_xx/(Q S d² C_lp)."""
    C_ld, cant, C_lp, V = 3.0, 0.5, -18.0, 600.0
    tr, Q = _flight({"C_X0": 0.0, "C_lp": C_lp, "C_l_delta": C_ld, "delta_f_deg": cant})
    delta = math.radians(cant)
    p_ss = -2 * V * C_ld * delta / (C_lp * D)
    tau = -2 * V * I_XX / (Q * S * D * D * C_lp)
    t = np.asarray(tr.t)
    p = np.asarray(tr.x.omega_B[:, 0])
    np.testing.assert_allclose(p, p_ss * (1 - np.exp(-t / tau)), rtol=1e-9, atol=1e-9)
    assert t[-1] > 3 * tau and p[-1] > 0.9 * p_ss  # it got there
    print(f"\np_ss = {p_ss:.4f} rad/s, tau = {tau * 1e3:.2f} ms")


def test_case_keys_and_fittable_parameters():
    aero = {"model": "aeroballistic", "C_X0": 0.3, "C_m0": 0.01, "C_Ypa": -0.5,
            "C_l_delta": 2.0, "delta_f_deg": 0.5}
    base = {"vehicle": {"m_kg": 1.0, "I_B_kg_m2": [0.1, 1.0, 1.0], "S_m2": 0.01, "L_m": 0.1},
            "planet": {"model": "flat"}, "initial": {"alt_m": 0.0, "v_NED_m_s": [1, 0, 0]},
            "integration": {"dt_s": 0.01, "n_steps": 1}}
    m = sj.parse_case({**base, "aero": aero}).model.aero
    assert float(m.delta_f) == pytest.approx(math.radians(0.5), rel=1e-15)
    assert m.C_n0 is None and m.C_Nq is None and m.C_Na3 is None
    params = aero_parameters(m)
    assert {"C_m0", "C_Ypa", "C_l_delta"} <= set(params) and "delta_f" not in params
    assert "C_n0" not in params and params["C_Ypa"] == "aero.C_Ypa"
    rad = sj.parse_case({**base, "aero": {**{k: v for k, v in aero.items()
                                             if k != "delta_f_deg"}, "delta_f_rad": 0.01}})
    assert float(rad.model.aero.delta_f) == 0.01
    for drop, key in (("delta_f_deg", "delta_f_deg | delta_f_rad"), ("C_l_delta", "C_l_delta")):
        bad = {k: v for k, v in aero.items() if k != drop}
        with pytest.raises(CaseError, match=rf"\[aero\] {key}: missing: fin-cant"):
            sj.parse_case({**base, "aero": bad})
    with pytest.raises(CaseError, match=r"\[aero\] C_Ypaa: unknown key.*did you mean 'C_Ypa'"):
        sj.parse_case({**base, "aero": {**aero, "C_Ypaa": 1.0}})


def test_gradients_of_the_terms_are_their_formulas():
    P = {**BASE, **TERMS}
    s = next(_random_states(9, 1))
    fc = _fc(*s)
    u, v, w, p, q, r = s
    V = math.sqrt(u * u + v * v + w * w)
    h = D / (2 * V)
    for k, i, dC in (("C_m0", 4, 1.0), ("C_n0", 5, 1.0), ("C_l_delta", 3, P["delta_f"]),
                     ("delta_f", 3, P["C_l_delta"]), ("C_Ypa", 2, p * h * v / V),
                     ("C_Nq", 1, r * h), ("C_Na3", 2, (v * v + w * w) / V**2 * w / V)):
        g = jax.grad(lambda x: _model({**P, k: x})(fc, CTX).C[i])(jnp.asarray(P[k]))
        assert float(g) == pytest.approx(dC, rel=1e-12), k
