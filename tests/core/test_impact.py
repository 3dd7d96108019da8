"""Ground impact by cubic Hermite on the last step, and the dry-mass end of the mass flow."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tests.helpers import RHO_SL, finner_vehicle, flat_model

import sixdof_jax  # noqa: F401
from sixdof_jax import aero
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.state import State
from sixdof_jax.core.vehicle import DEFAULT_DRY_FRACTION, Vehicle, VehicleError

G0 = 9.80665
Q1 = jnp.array([1.0, 0.0, 0.0, 0.0])


def _drop(h0, u0):
    return State(r_I=jnp.array([0.0, 0.0, -h0]), v_B=jnp.array([u0, 0.0, 0.0]), att=Q1,
                 omega_B=jnp.zeros(3))


@pytest.mark.parametrize("dt", [100.0, 1.0, 0.01])
@pytest.mark.parametrize("u0", [0.0, 50.0])
def test_drag_free_drop_hits_the_closed_form_impact_time_and_point(dt, u0):
    # Uniform gravity, no drag: RK4 is exact for the parabola (its solution is a polynomial
    # of degree 2 in t), and so is a cubic Hermite of it: the impact time and state must be
    # the closed form's to round-off at any step, even one step of 100 s past a 14.28 s fall.
    h0 = 1000.0
    model = flat_model(aero.NoAero())
    tr = propagate(model, _drop(h0, u0), dt=dt, n_steps=2000, save_every=2000)
    T = np.sqrt(2 * h0 / G0)  # 14.2801 s
    assert tr.event == "ground_impact"
    # round-off: a few ulps of the 1e3 m heights the Newton iteration works with
    assert abs(float(tr.t_event) - T) < 1e-11 * T
    xe = tr.x_event
    np.testing.assert_allclose(np.asarray(xe.r_I), [u0 * T, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.asarray(xe.v_B), [u0, 0.0, G0 * T], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.asarray(xe.att), np.asarray(Q1), atol=1e-15)
    # the last accepted state stays the one above ground
    assert -float(tr.x_end.r_I[2]) >= 0.0 and float(tr.t_end) <= T


def _drag_reference(h0, u0, C_D, m, S):
    """Point mass with drag on a flat Earth, scipy's DOP853 with an event (independent)."""
    k = 0.5 * RHO_SL * S * C_D / m

    def f(t, y):
        v = y[2:]
        return [v[0], v[1], -k * np.linalg.norm(v) * v[0], G0 - k * np.linalg.norm(v) * v[1]]

    def ground(t, y):
        return y[1]

    ground.terminal, ground.direction = True, 1
    sol = solve_ivp(f, (0, 100), [0.0, -h0, u0, 0.0], method="DOP853", events=ground,
                    rtol=1e-13, atol=1e-12)
    return sol.t_events[0][0], sol.y_events[0][0]


def test_impact_with_drag_converges_at_fourth_order():
    # With drag the trajectory is no polynomial: the impact time and point must converge to
    # an independent solution at the integrator's (4th) order, not at the 2nd order of a
    # linear-in-altitude interpolation.
    h0, u0, C_D = 300.0, 150.0, 0.4
    veh = finner_vehicle()
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(C_D)), vehicle=veh)
    t_ref, y_ref = _drag_reference(h0, u0, C_D, float(veh.m_kg), float(veh.S_m2))
    errs_t, errs_x = [], []
    dts = [0.8, 0.4, 0.2]
    for dt in dts:
        tr = propagate(model, _drop(h0, u0), dt=dt, n_steps=64, scheme="standard")
        assert tr.event == "ground_impact"
        errs_t.append(abs(float(tr.t_event) - t_ref))
        errs_x.append(abs(float(tr.x_event.r_I[0]) - y_ref[0]))
    order_t = np.polyfit(np.log(dts), np.log(errs_t), 1)[0]
    order_x = np.polyfit(np.log(dts), np.log(errs_x), 1)[0]
    print(f"impact time errors {errs_t}, order {order_t:.2f}; downrange errors {errs_x}, "
          f"order {order_x:.2f}")
    assert order_t > 3.5 and order_x > 3.5
    assert errs_t[-1] < 1e-6 and errs_x[-1] < 1e-4


def test_the_crossing_is_the_same_on_values_and_under_jit():
    # propagate is one program whatever its inputs: called on values or traced under an
    # outer jit, the same event and the closed form of the drag-free drop; a run that misses
    # the ground keeps its end state as the event state
    import jax

    model = flat_model(aero.NoAero())
    kw = dict(dt=0.5, n_steps=40, save_every=40)
    miss = propagate(model, _drop(1000.0, 30.0), **{**kw, "n_steps": 20, "save_every": 20})
    assert miss.event == "completed"  # 10 s of a 14.3 s fall
    np.testing.assert_array_equal(np.asarray(miss.x_event.r_I), np.asarray(miss.x_end.r_I))
    hit = propagate(model, _drop(1000.0, 30.0), **kw)
    assert hit.event == "ground_impact"
    fused = jax.jit(lambda m, x: propagate(m, x, **kw))(model, _drop(1000.0, 30.0))
    T = np.sqrt(2 * 1000.0 / G0)
    for tr in (hit, fused):
        assert abs(float(tr.t_event) - T) < 1e-11 * T
        np.testing.assert_allclose(np.asarray(tr.x_event.r_I), [30.0 * T, 0.0, 0.0],
                                   atol=1e-9)
    for a, b in zip(jax.tree.leaves(hit), jax.tree.leaves(fused), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-12)


def test_dry_mass_ends_the_mass_flow():
    # Eq. (1) with no force: m v̇ = -ṁ v gives v = v0 m0/m(t) while burning; after burnout
    # at t_b = (m0 - m_dry)/|ṁ| the velocity stays v0 m0/m_dry (no flow term) and the
    # mass stays m_dry. Eq. (3) likewise for the spin with İ ending at the same time.
    m0, mdot, m_dry = 2.0, -0.2, 1.0  # burnout at t_b = 5 s
    I0, I_dry = np.array([0.2, 1.0, 1.0]), np.array([0.15, 1.0, 1.0])
    veh = Vehicle.create(m_kg=m0, I_B_kg_m2=I0, S_m2=1.0, L_m=1.0, mdot_kg_s=mdot,
                         m_dry_kg=m_dry, I_dry_B_kg_m2=I_dry)
    np.testing.assert_allclose(np.diag(np.asarray(veh.Idot_B_kg_m2_s)), (I_dry - I0) / 5.0)
    model = flat_model(aero.NoAero(), vehicle=veh, g0=0.0)
    x0 = State(r_I=jnp.zeros(3), v_B=jnp.array([10.0, 0.0, 0.0]), att=Q1,
               omega_B=jnp.array([3.0, 0.0, 0.0]))
    # dt = 1/64 s, dyadic: the step times add up exactly, and t_b = 5 s is a step boundary
    tr = propagate(model, x0, dt=1.0 / 64, n_steps=640, save_every=64, stop_alt_m=None)
    t = np.asarray(tr.t)
    m_t = np.maximum(m0 + mdot * t, m_dry)
    I_t = I0[0] + (I_dry[0] - I0[0]) * np.minimum(t / 5.0, 1.0)
    v, w = np.asarray(tr.x.v_B[:, 0]), np.asarray(tr.x.omega_B[:, 0])
    burning = t < 5.0 - 1e-12
    # before burnout: 4th-order RK4 on a smooth problem
    np.testing.assert_allclose(v[burning], 10.0 * m0 / m_t[burning], rtol=1e-9)
    np.testing.assert_allclose(w[burning], 3.0 * I0[0] / I_t[burning], rtol=1e-9)
    # after burnout: no flow term, so v and ω are constant; the step ending at t_b sees the
    # kink (its last stage, at t_b, has the flow off) and errs by O(|ṁ|/m v dt), first order
    after = ~burning
    np.testing.assert_allclose(v[after], v[after][0], rtol=1e-14)
    np.testing.assert_allclose(w[after], w[after][0], rtol=1e-14)
    dt = 1.0 / 64
    assert abs(v[after][0] - 20.0) < 20.0 * abs(mdot) / m_dry * dt
    assert abs(w[after][0] - 3.0 * I0[0] / I_dry[0]) < 4.0 * abs(I_dry[0] - I0[0]) / 5.0 / \
        I_dry[0] * dt
    assert float(veh.mass(100.0)) == m_dry
    np.testing.assert_allclose(np.asarray(veh.inertia(100.0)), np.diag(I_dry), rtol=1e-12)
    assert float(veh.mass_rate(6.0)) == 0.0 and float(veh.mass_rate(4.0)) == mdot


def test_default_dry_mass_keeps_the_mass_positive():
    veh = Vehicle.create(m_kg=2.0, I_B_kg_m2=[1.0, 1.0, 1.0], S_m2=1.0, L_m=1.0,
                         mdot_kg_s=-1.0)
    assert float(veh.m_dry_kg) == pytest.approx(2.0 * DEFAULT_DRY_FRACTION)
    assert float(veh.mass(1e6)) == pytest.approx(2.0 * DEFAULT_DRY_FRACTION)


@pytest.mark.parametrize("kw, arg, match", [
    (dict(mdot_kg_s=-0.1, m_dry_kg=0.0), "m_dry_kg", "in \\(0"),
    (dict(mdot_kg_s=-0.1, m_dry_kg=3.0), "m_dry_kg", "in \\(0"),
    (dict(mdot_kg_s=0.1), "mdot_kg_s", "<= 0"),
    (dict(Idot_B_kg_m2_s=[-0.1, 0, 0]), "Idot_B_kg_m2_s", "needs a mass flow"),
    # inertia rate that drives I_xx negative before burnout at t_b = 10 s
    (dict(mdot_kg_s=-0.1, m_dry_kg=1.0, Idot_B_kg_m2_s=[-0.2, 0, 0]), "Idot_B_kg_m2_s",
     "at burnout"),
    (dict(mdot_kg_s=-0.1, m_dry_kg=1.0, I_dry_B_kg_m2=[-1.0, 1.0, 1.0]), "I_dry_B_kg_m2",
     "positive definite"),
    (dict(mdot_kg_s=-0.1, m_dry_kg=1.0, Idot_B_kg_m2_s=[-0.01, 0, 0],
          I_dry_B_kg_m2=[0.5, 1.0, 1.0]), "I_dry_B_kg_m2", "disagrees"),
])
def test_bad_mass_flow_is_rejected(kw, arg, match):
    with pytest.raises(VehicleError, match=match) as e:
        Vehicle.create(m_kg=2.0, I_B_kg_m2=[1.0, 1.0, 1.0], S_m2=1.0, L_m=1.0, **kw)
    assert e.value.arg == arg
