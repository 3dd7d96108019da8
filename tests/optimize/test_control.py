"""Controls: the schedule and its moment term against closed forms, and the control problem
(24 jet-moment knots damp the coning of a disturbed ANF shot for the least impulse)."""

import jax.numpy as jnp
import numpy as np
import pytest

from oracles.interface import FlightCondition
from sixdof_jax.aero.base import AeroContext, loads_B
from sixdof_jax.aero.schedule import Schedule, ScheduledMoment
from sixdof_jax.optimize import solve
from sixdof_jax.optimize.controls import coning_problem
from sixdof_jax.optimize.quantities import path_values


def test_schedule_matches_linear_interpolation_and_reproduces_a_quadratic():
    t = np.array([0.0, 0.3, 0.5, 1.0, 1.6])
    u = np.array([1.0, -2.0, 0.5, 3.0, 2.0])
    s = Schedule(jnp.asarray(t), jnp.asarray(u))
    q = np.linspace(-0.5, 2.0, 41)
    np.testing.assert_allclose([float(s(x)) for x in q], np.interp(q, t, u), rtol=0,
                               atol=1e-14)
    # Catmull-Rom on uniform knots is exact for a quadratic away from the end segments
    tu = np.linspace(0.0, 1.0, 6)
    c = Schedule(jnp.asarray(tu), jnp.asarray(3 * tu ** 2 - tu + 0.5), kind="cubic")
    for x in np.linspace(0.2, 0.8, 13):
        assert float(c(x)) == pytest.approx(3 * x ** 2 - x + 0.5, abs=1e-13)
    with pytest.raises(ValueError, match="kind='spline' is not one of"):
        Schedule(jnp.asarray(t), jnp.asarray(u), kind="spline")


def test_scheduled_moment_gives_back_its_moment_and_its_impulse():
    t = jnp.array([0.0, 1.0, 2.0])
    u = jnp.array([[0.0, 1.0], [2.0, -1.0], [0.0, 0.0]])
    term = ScheduledMoment(Schedule(t, u), S_m2=jnp.asarray(0.01),
                           L_axes_m=jnp.array([0.1, 0.2, 0.3]), eps=0.0)
    fc = FlightCondition(*[jnp.asarray(v) for v in (2.0, 0.0, 0.0, 0.0, 5.0e4, 1.2, 340.0,
                                                     680.0, 1e6, 0.0, 0.0, 0.0)])
    res = term(fc, AeroContext(t=jnp.asarray(0.5), step=0, dt=0.01))
    _, M = loads_B(res.C, fc.Q, 0.01, jnp.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(M, [0.0, 1.0, 0.0], atol=1e-12)  # pitch 1, yaw 0 at t = 0.5
    # ∫|M| by the trapezoid on the knots: pitch 1 + 1, yaw 1 (|1| to |-1|) + 0.5
    assert float(term.impulse()) == pytest.approx(3.5, abs=1e-12)


@pytest.fixture(scope="module")
def slsqp():
    return solve(coning_problem(), method="slsqp")


@pytest.mark.slow
def test_jet_schedule_damps_the_coning_for_the_least_impulse(slsqp):
    res = slsqp
    assert res.converged, res.message
    ev = res.evaluator
    # the uncontrolled shot breaks every constraint; the controlled one meets them
    _, c0, _ = ev.f(np.zeros_like(res.z))
    rows = {r["label"]: r for r in res.constraints}
    assert c0[0] > 0.5 and abs(c0[1]) > 100.0  # alpha_t and pitch rate at the end, free
    assert rows["alpha_t_deg@final"]["value"] <= 0.2 + 1e-3
    assert all(r["met"] for r in res.constraints)
    # the coning over the last quarter of the run: from 0.5-2.5 deg to a fraction of a deg
    def cone(z):
        tr = ev.final_trajectory(z)
        model = ev.unpack(z, ev.args())[0]
        a = np.asarray(path_values(model, tr.x, tr.t, tr.C, "alpha_t_deg"))
        return a[3 * len(a) // 4:].max()
    assert cone(np.zeros_like(res.z)) > 1.5
    assert cone(res.z) < 0.5
    # least impulse: scaling the found schedule down breaks the constraints it needs
    _, c_half, _ = ev.f(0.5 * res.z)
    assert c_half[0] > 0.2 or np.max(np.abs(c_half[1:])) > 10.0
    assert res.cost > 0 and res.n_jac == res.n_fun


@pytest.mark.slow
def test_augmented_lagrangian_on_reverse_mode_finds_the_same_schedule(slsqp):
    res = solve(coning_problem(), method="auglag")
    assert res.converged, res.message
    assert all(r["met"] for r in res.constraints)
    # the same minimum impulse as SLSQP's (the two stop at their own tolerances)
    assert res.cost == pytest.approx(slsqp.cost, rel=0.02)
    assert res.n_jac > 0 and res.history[-1]["max_violation"] <= 0.01
    # the multipliers: some final-time bound is active and carries the impulse's sensitivity
    assert any(abs(v) > 0 for v in res.multipliers.values())
