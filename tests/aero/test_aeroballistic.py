"""The linear aeroballistic model against its formulas written directly in (u, v, w, p, q, r)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from oracles.interface import FlightCondition
from sixdof_jax.aero import AeroContext
from sixdof_jax.io import CaseError, parse_case

D = 0.03  # m
P = dict(C_X0=0.3, C_X2=2.5, C_Na=10.5, C_ma=-18.9, C_mq=-306.5, C_lp=-18.3, C_ma3=40.0,
         C_npa=0.7)
CTX = AeroContext(t=0.0, step=0, dt=1e-3)


def _fc(u, v, w, p, q, r, a=340.0):
    V = math.sqrt(u * u + v * v + w * w)
    return FlightCondition(mach=V / a, alpha=math.atan2(w, u), beta=math.asin(v / V),
                           alpha_t=math.acos(u / V), Q=1.0, rho=1.2, a=a, V=V, Re=1e6,
                           p_hat=p * D / (2 * V), q_hat=q * D / (2 * V), r_hat=r * D / (2 * V))


def _reference(u, v, w, p, q, r):
    V = math.sqrt(u * u + v * v + w * w)
    d2 = (v * v + w * w) / V**2
    h = D / (2 * V)
    Cm = P["C_ma"] + P["C_ma3"] * d2
    return np.array([P["C_X0"] + P["C_X2"] * d2, -P["C_Na"] * v / V, P["C_Na"] * w / V,
                     P["C_lp"] * p * h,
                     Cm * w / V + P["C_mq"] * q * h + P["C_npa"] * p * h * v / V,
                     -Cm * v / V + P["C_mq"] * r * h + P["C_npa"] * p * h * w / V])


def test_coefficients_match_the_formulas_in_body_velocity_components():
    model = sj.Aeroballistic(**{k: jnp.asarray(v) for k, v in P.items()})
    call = jax.jit(lambda fc: model(fc, CTX).C)
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.uniform(300.0, 900.0)
        v, w = rng.normal(0.0, 40.0, 2)
        p, q, r = rng.normal(0.0, 50.0, 3)
        np.testing.assert_allclose(np.asarray(call(_fc(u, v, w, p, q, r))),
                                   _reference(u, v, w, p, q, r), rtol=1e-12, atol=1e-14)


def test_velocity_components_in_the_context_give_the_same_coefficients():
    # the propagator passes v_air_B = (u, v, w) in the context; the model then forms v/V and
    # w/V from it instead of sin(beta), sin(alpha) cos(beta): the same formulas, to round-off
    model = sj.Aeroballistic(**{k: jnp.asarray(v) for k, v in P.items()})
    call = jax.jit(lambda fc, vB: model(fc, AeroContext(t=0.0, step=0, dt=1e-3, v_air_B=vB)).C)
    rng = np.random.default_rng(7)
    for _ in range(20):
        u = rng.uniform(-900.0, 900.0)  # either way round: atan2's quadrants are not needed
        v, w = rng.normal(0.0, 200.0, 2)
        p, q, r = rng.normal(0.0, 50.0, 3)
        got = np.asarray(call(_fc(u, v, w, p, q, r), jnp.array([u, v, w])))
        np.testing.assert_allclose(got, _reference(u, v, w, p, q, r), rtol=1e-12, atol=1e-14)


def test_velocity_components_at_zero_airspeed_are_finite_with_finite_gradients():
    model = sj.Aeroballistic(**{k: jnp.asarray(v) for k, v in P.items()})
    zero_fc = FlightCondition(*[0.0] * len(FlightCondition._fields))

    def C(vB):
        return model(zero_fc._replace(V=jnp.sqrt(jnp.sum(vB * vB))),
                     AeroContext(t=0.0, step=0, dt=1e-3, v_air_B=vB)).C

    vB = jnp.zeros(3)
    assert np.array_equal(np.asarray(C(vB)), [P["C_X0"], 0, 0, 0, 0, 0])
    J = np.asarray(jax.jacfwd(C)(vB))
    assert np.all(np.isfinite(J))
    # away from zero the derivative is the formula's: d(C_Y)/dv = -C_Na / V at v = w = 0
    J = np.asarray(jax.jacfwd(C)(jnp.array([500.0, 0.0, 0.0])))
    assert J[1, 1] == pytest.approx(-P["C_Na"] / 500.0, rel=1e-12)


def test_mach_table_interpolates_linearly_and_flags_out_of_range():
    mach, cx = [1.0, 2.0, 3.0], [0.8, 0.5, 0.4]
    model = sj.Aeroballistic(C_X0=jnp.asarray(cx), mach=jnp.asarray(mach))
    for M, want, status in ((1.5, 0.65, 0), (2.75, 0.425, 0), (3.5, 0.4, 1), (0.5, 0.8, 1)):
        res = model(_fc(M * 340.0, 0.0, 0.0, 0.0, 0.0, 0.0), CTX)
        assert float(res.C[0]) == pytest.approx(want, rel=1e-14)
        assert int(res.status) == status


def test_case_file_builds_the_model_and_rejects_bad_tables():
    base = {"vehicle": {"use": "anf"}, "planet": {"model": "flat"},
            "initial": {"alt_m": 10.0, "v_NED_m_s": [680.0, 0.0, 0.0]},
            "integration": {"dt_s": 1e-4, "n_steps": 2}}
    c = parse_case({**base, "aero": {"model": "aeroballistic", "C_X0": 0.3, "C_Na": 10.5}})
    assert isinstance(c.model.aero, sj.Aeroballistic) and float(c.model.aero.C_Na) == 10.5
    c = parse_case({**base, "aero": {"model": "aeroballistic", "mach": [1.0, 2.0],
                                     "C_X0": [0.8, 0.5]}})
    np.testing.assert_array_equal(np.asarray(c.model.aero.mach), [1.0, 2.0])
    for aero, msg in (({"model": "aeroballistic"}, r"\[aero\] C_X0: missing required key"),
                      ({"model": "aeroballistic", "mach": [2.0, 1.0], "C_X0": [1, 1]},
                       r"\[aero\] mach: must be at least 2 strictly increasing"),
                      ({"model": "aeroballistic", "mach": [1.0, 2.0], "C_X0": [1.0]},
                       r"\[aero\] C_X0: must be an array of 2"),
                      ({"model": "aeroballistic", "C_X0": 0.3, "Cma": 1.0},
                       r"\[aero\] Cma: unknown key .*did you mean 'C_ma'")):
        with pytest.raises(CaseError, match=msg):
            parse_case({**base, "aero": aero})
