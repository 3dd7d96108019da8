"""The propagator core: convergence order, invariants, closed forms, events, gradients, errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tests.helpers import LinearPitchYaw, finner_vehicle, flat_model, reference_rhs_flat, RHO_SL

import sixdof_jax  # noqa: F401
from sixdof_jax import aero
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.wind import NoWind
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.rk4 import rk4_step
from sixdof_jax.core.model import Model
from sixdof_jax.env.planet import Planet
from sixdof_jax.core.rotations import euler321_to_quat, quat_to_dcm, quat_to_euler321
from sixdof_jax.core.state import State
from sixdof_jax.env.kinematics import geodetic, initial_state
from sixdof_jax.core.vehicle import Vehicle

G0 = 9.80665
AERO = dict(C_A=0.3, C_Na=10.0, C_ma=-8.0, C_mq=-150.0)


def _finner_state(V=680.0, q_rate=2.0, alpha=0.02):
    q = euler321_to_quat(0.0, 0.05, 0.0)
    v_B = V * jnp.array([np.cos(alpha), 0.01, np.sin(alpha)])
    return State(r_I=jnp.array([0.0, 0.0, -1000.0]), v_B=v_B, att=q,
                 omega_B=jnp.array([5.0, q_rate, -1.0]))


def _as_vec(x: State):
    return np.concatenate([np.asarray(x.r_I), np.asarray(x.v_B), np.asarray(x.att),
                           np.asarray(x.omega_B)])


@pytest.fixture(scope="module")
def dop853_reference():
    veh = finner_vehicle()
    f = reference_rhs_flat(1.588, np.diag([1.92526e-4, 9.87035e-3, 9.87035e-3]),
                           float(veh.S_m2), 0.03, RHO_SL, G0, **AERO)
    x0 = _finner_state()
    T = 0.2
    sol = solve_ivp(f, (0.0, T), _as_vec(x0), method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    return x0, T, sol.y[:, -1]


def _error(scheme, dt, x0, T, y_ref):
    model = flat_model(LinearPitchYaw(**AERO))
    n = int(round(T / dt))
    tr = propagate(model, x0, dt=dt, n_steps=n, scheme=scheme, stop_alt_m=None)
    y = _as_vec(tr.x_end)
    # position and rates carry the order; quaternion sign is fixed by continuity
    return np.linalg.norm(y[10:13] - y_ref[10:13]) / np.linalg.norm(y_ref[10:13])


def _slope(dts, errs):
    return np.polyfit(np.log(dts), np.log(errs), 1)[0]


def test_standard_rk4_is_fourth_order(dop853_reference):
    x0, T, y_ref = dop853_reference
    dts = np.array([2e-3, 1e-3, 5e-4, 2.5e-4])
    errs = np.array([_error("standard", dt, x0, T, y_ref) for dt in dts])
    assert errs[-1] > 1e-11  # still above the DOP853 reference's own error
    assert abs(_slope(dts, errs) - 4.0) < 0.3, errs


def test_frozen_aero_is_first_order(dop853_reference):
    # Coefficients held over a step err by O(dt) at the later stages: local error O(dt^2),
    # global O(dt) (docs/design.md section 4).
    x0, T, y_ref = dop853_reference
    dts = np.array([2e-3, 1e-3, 5e-4, 2.5e-4])
    errs = np.array([_error("frozen", dt, x0, T, y_ref) for dt in dts])
    assert abs(_slope(dts, errs) - 1.0) < 0.3, errs
    # and it is strictly worse than the standard scheme at the same step
    assert errs[1] > 10 * _error("standard", dts[1], x0, T, y_ref)


def test_frozen_with_constant_coefficients_keeps_fourth_order():
    # Constant coefficients: nothing is lost by freezing them (Q is re-evaluated per stage).
    veh = finner_vehicle()
    C = dict(C_A=0.3, C_Na=0.0, C_ma=0.0, C_mq=0.0)
    f = reference_rhs_flat(1.588, np.diag([1.92526e-4, 9.87035e-3, 9.87035e-3]),
                           float(veh.S_m2), 0.03, RHO_SL, G0, **C)
    x0 = _finner_state()
    T = 2.0
    ref = solve_ivp(f, (0, T), _as_vec(x0), method="DOP853", rtol=1e-13, atol=1e-12).y[:, -1]
    model = flat_model(LinearPitchYaw(**C))
    errs, dts = [], np.array([0.04, 0.02, 0.01])
    for dt in dts:
        tr = propagate(model, x0, dt=dt, n_steps=int(round(T / dt)), scheme="frozen",
                       stop_alt_m=None)
        errs.append(np.linalg.norm(_as_vec(tr.x_end)[3:6] - ref[3:6]))
    assert abs(_slope(dts, np.array(errs)) - 4.0) < 0.3, errs


def test_drag_free_drop_is_the_parabola():
    # RK4 integrates a quadratic exactly: only round-off remains.
    model = flat_model(aero.NoAero())
    x0 = State(r_I=jnp.array([0.0, 0.0, -2000.0]), v_B=jnp.array([30.0, -4.0, -10.0]),
               att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))
    tr = propagate(model, x0, dt=0.05, n_steps=200, save_every=10, stop_alt_m=None)
    t = np.asarray(tr.t)
    expect = np.stack([30.0 * t, -4.0 * t, -2000.0 - 10.0 * t + 0.5 * G0 * t * t], axis=1)
    np.testing.assert_allclose(np.asarray(tr.x.r_I), expect, rtol=0, atol=1e-9)


def test_torque_free_body_conserves_energy_and_momentum():
    # Asymmetric body, intermediate-axis tumble: the hardest torque-free case for RK4.
    veh = Vehicle.create(m_kg=1.0, I_B_kg_m2=[0.5, 1.0, 1.3], S_m2=1.0, L_m=1.0)
    model = flat_model(aero.NoAero(), vehicle=veh, g0=0.0)
    x0 = State(r_I=jnp.zeros(3), v_B=jnp.zeros(3), att=euler321_to_quat(0.1, 0.2, 0.3),
               omega_B=jnp.array([0.05, 2.0, 0.1]))
    I = np.diag([0.5, 1.0, 1.3])

    def drifts(dt, T=20.0):
        tr = propagate(model, x0, dt=dt, n_steps=int(T / dt), save_every=10, stop_alt_m=None)
        w = np.asarray(tr.x.omega_B)
        E = 0.5 * np.einsum("ni,ij,nj->n", w, I, w)
        H = np.stack([np.asarray(quat_to_dcm(q)) @ (I @ wi) for q, wi in zip(tr.x.att, w)])
        qn = np.linalg.norm(np.asarray(tr.x.att), axis=1)
        return (np.max(np.abs(E / E[0] - 1)),
                np.max(np.linalg.norm(H - H[0], axis=1)) / np.linalg.norm(H[0]),
                np.max(np.abs(qn - 1)))

    dE1, dH1, qn1 = drifts(0.01)
    dE2, dH2, qn2 = drifts(0.005)
    # Bound: RK4's global error is C T ω (ω dt)^4 with ω ≈ 2 rad/s, T = 20 s: ≈ 1e-7 at
    # dt = 0.01 with C of order 1. Halving dt must divide the drift by ~16 (4th order).
    assert dE1 < 1e-7 and dH1 < 1e-6
    assert dE1 / dE2 > 10 and dH1 / dH2 > 10
    assert max(qn1, qn2) < 1e-14


def test_variable_mass_and_inertia_terms_match_closed_forms():
    # Equation (1) with no force: m v̇ = -ṁ v  =>  v(t) = v0 m0 / m(t).
    # Equation (3), spin about x with İ: I ω̇ = -İ ω  =>  ω(t) = ω0 I0 / I(t).
    m0, mdot = 2.0, -0.05
    I0, Idot = np.array([0.2, 1.0, 1.0]), np.array([-0.004, 0.0, 0.0])
    veh = Vehicle.create(m_kg=m0, I_B_kg_m2=I0, S_m2=1.0, L_m=1.0, mdot_kg_s=mdot,
                         Idot_B_kg_m2_s=Idot)
    model = flat_model(aero.NoAero(), vehicle=veh, g0=0.0)
    x0 = State(r_I=jnp.zeros(3), v_B=jnp.array([10.0, 0.0, 0.0]),
               att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.array([3.0, 0.0, 0.0]))
    T = 10.0
    tr = propagate(model, x0, dt=0.01, n_steps=1000, stop_alt_m=None)
    np.testing.assert_allclose(float(tr.x_end.v_B[0]), 10.0 * m0 / (m0 + mdot * T), rtol=1e-10)
    np.testing.assert_allclose(float(tr.x_end.omega_B[0]), 3.0 * I0[0] / (I0[0] + Idot[0] * T),
                               rtol=1e-10)


def test_flat_earth_and_large_planet_agree_to_curvature_order():
    # Drag-free throw over a flat Earth vs a non-rotating sphere of radius R with μ = g0 R².
    # To first order in 1/R (perturbation of y'' = -g0 (1 - 2y/R), altitude |r| - R):
    #   alt_sphere - alt_flat = (2 g0/R) (h0 t²/2 - g0 t⁴/24) + U² t²/(2R).
    h0, U, T = 1000.0, 600.0, 10.0
    diffs = []
    for R in (1e9, 2e9):
        base = dict(lat=0.0, lon=0.0, alt=h0, v_NED=[U, 0.0, 0.0], euler=[0.0, 0.0, 0.0],
                    omega_B=[0.0, 0.0, 0.0])
        out = []
        for planet in (Planet.flat(), Planet.pseudo_flat(R_m=R)):
            model = Model(vehicle=finner_vehicle(), planet=planet,
                          atmosphere=Atmosphere.constant(101325.0, 288.15), wind=NoWind(),
                          aero=aero.NoAero())
            tr = propagate(model, initial_state(planet, **base), dt=0.01, n_steps=1000,
                           stop_alt_m=None)
            out.append(float(geodetic(planet, tr.x_end.r_I, tr.t_end).alt))
        predicted = (2 * G0 / R) * (h0 * T**2 / 2 - G0 * T**4 / 24) + U**2 * T**2 / (2 * R)
        diffs.append(out[1] - out[0])
        np.testing.assert_allclose(out[1] - out[0], predicted, rtol=1e-3)
    np.testing.assert_allclose(diffs[0] / diffs[1], 2.0, rtol=1e-3)


def test_euler_attitude_option_agrees_with_quaternion():
    model = flat_model(LinearPitchYaw(**AERO))
    xq = _finner_state()
    xe = State(r_I=xq.r_I, v_B=xq.v_B, att=quat_to_euler321(xq.att), omega_B=xq.omega_B)
    tq = propagate(model, xq, dt=2.5e-4, n_steps=400, scheme="standard", stop_alt_m=None)
    te = propagate(model, xe, dt=2.5e-4, n_steps=400, scheme="standard", stop_alt_m=None)
    np.testing.assert_allclose(np.asarray(quat_to_euler321(tq.x_end.att)),
                               np.asarray(te.x_end.att), atol=1e-9)
    np.testing.assert_allclose(np.asarray(tq.x_end.r_I), np.asarray(te.x_end.r_I), atol=1e-9)


def test_ground_impact_stops_and_interpolates_the_time():
    model = flat_model(aero.NoAero())
    h0 = 100.0
    x0 = State(r_I=jnp.array([0.0, 0.0, -h0]), v_B=jnp.zeros(3),
               att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))
    dt = 0.01
    tr = propagate(model, x0, dt=dt, n_steps=1000, save_every=10)
    t_exact = np.sqrt(2 * h0 / G0)
    assert tr.event == "ground_impact"
    # linear interpolation of a parabola over one step errs by at most g dt² / (8 v)
    assert abs(float(tr.t_event) - t_exact) < G0 * dt**2 / (8 * G0 * t_exact) + 1e-12
    assert float(tr.t_end) <= t_exact < float(tr.t_end) + dt
    assert -float(tr.x_end.r_I[2]) >= 0.0  # the last accepted state is above ground
    valid = np.asarray(tr.valid)
    assert valid[: int(t_exact / (10 * dt)) + 1].all() and not valid[-2]
    assert int(tr.n_steps) == int(t_exact / dt)


def test_final_time_lands_exactly():
    model = flat_model(aero.NoAero())
    x0 = State(r_I=jnp.array([0.0, 0.0, -1e4]), v_B=jnp.array([100.0, 0.0, 0.0]),
               att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))
    tr = propagate(model, x0, dt=0.03, n_steps=100, t_final=1.0)
    assert tr.event == "final_time"
    assert float(tr.t_end) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(float(tr.x_end.r_I[2]), -1e4 + 0.5 * G0, rtol=1e-12)
    assert int(tr.n_steps) == 34  # 33 full steps and a shortened one


def test_nonfinite_state_ends_the_run_and_keeps_the_last_good_step():
    from sixdof_jax._pytree import pytree_dataclass

    @pytree_dataclass
    class BlowsUp:
        def __call__(self, fc, ctx):
            bad = ctx.t >= 0.5
            return aero.ok(jnp.where(bad, jnp.nan, 0.0) * jnp.ones(6))

    model = flat_model(BlowsUp())
    x0 = State(r_I=jnp.array([0.0, 0.0, -1e4]), v_B=jnp.array([100.0, 0.0, 0.0]),
               att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))
    tr = propagate(model, x0, dt=0.1, n_steps=20)
    assert tr.event == "nonfinite_state"
    assert float(tr.t_end) == pytest.approx(0.5)
    assert all(np.all(np.isfinite(np.asarray(a))) for a in jax.tree.leaves(tr.x))


def test_vmap_over_states_and_parameters_equals_a_loop():
    vehicles = [finner_vehicle(), Vehicle.create(m_kg=2.0, I_B_kg_m2=[2e-4, 1.2e-2, 1.2e-2],
                                                 S_m2=7e-4, L_m=0.03)]
    x0s = [_finner_state(V=600.0), _finner_state(V=700.0, q_rate=-1.0)]
    run = lambda veh, x0: propagate(flat_model(LinearPitchYaw(**AERO), vehicle=veh), x0,  # noqa
                                    dt=1e-3, n_steps=50, stop_alt_m=None).x_end
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    batched = jax.vmap(run)(stack(vehicles), stack(x0s))
    for i in range(2):
        single = run(vehicles[i], x0s[i])
        np.testing.assert_allclose(np.asarray(batched.r_I[i]), np.asarray(single.r_I), rtol=1e-13)
        np.testing.assert_allclose(np.asarray(batched.omega_B[i]), np.asarray(single.omega_B),
                                   rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("with_extra", [False, True])
@pytest.mark.parametrize("scheme,freeze", [("frozen", "coefficients"), ("frozen", "loads"),
                                           ("standard", "coefficients")])
def test_rolled_and_written_out_stages_take_the_same_step(scheme, freeze, with_extra):
    # propagate runs the one RK4 stage function in a loop (a smaller program), propagate_batch
    # writes it out four times; both are the classical stage sums, so one step agrees to
    # round-off, with and without a held extra load (jets), and both return the aero at X_n
    from sixdof_jax.core.rk4 import step_flat as _rk4_flat

    model = flat_model(LinearPitchYaw(**AERO))
    rng = np.random.default_rng(11)
    extra = (jnp.array([30.0, -20.0, 10.0]), jnp.array([1.0, 2.0, -3.0])) if with_extra else None
    step = jax.jit(lambda y, rolled: _rk4_flat(model, y, 0.3, 1e-3, scheme=scheme, step=0,
                                               freeze=freeze, extra_B=extra, rolled=rolled),
                   static_argnums=1)
    for _ in range(5):
        q = rng.normal(size=4)
        y = jnp.asarray(np.concatenate([rng.normal(0, 100, 3), [600.0, 0, 0] + rng.normal(0, 20, 3),
                                        q / np.linalg.norm(q), rng.normal(0, 3, 3)]))
        (a, res_a), (b, res_b) = step(y, True), step(y, False)
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-14, atol=1e-12)
        assert not np.array_equal(np.asarray(a), np.asarray(y))  # it did step
        np.testing.assert_allclose(np.asarray(res_a.C), np.asarray(res_b.C), rtol=1e-14)
        assert np.any(np.asarray(res_a.C) != 0.0)


def test_gradients_match_central_differences():
    model = flat_model(LinearPitchYaw(**AERO))
    x0 = _finner_state()

    def final_alt(dv, dq, dm, dIyy):
        veh = model.vehicle
        veh = Vehicle(m_kg=veh.m_kg + dm, I_B_kg_m2=veh.inertia_tensor().at[1, 1].add(dIyy),
                      S_m2=veh.S_m2, L_m=veh.L_m, L_axes_m=veh.L_axes_m)
        m = Model(vehicle=veh, planet=model.planet, atmosphere=model.atmosphere,
                  wind=model.wind, aero=model.aero, rates=model.rates)
        x = State(r_I=x0.r_I, v_B=x0.v_B.at[2].add(dv), att=x0.att,
                  omega_B=x0.omega_B.at[1].add(dq))
        tr = propagate(m, x, dt=1e-3, n_steps=100, stop_alt_m=None)
        return tr.x_end.r_I[2] + 10.0 * tr.x_end.omega_B[1]

    # one compiled gradient and one compiled, vmapped function for the eight perturbed runs
    g = jax.jit(jax.grad(final_alt, argnums=(0, 1, 2, 3)))(0.0, 0.0, 0.0, 0.0)
    steps = (1e-3, 1e-4, 1e-5, 1e-8)
    args = np.zeros((8, 4))
    for i, h in enumerate(steps):
        args[2 * i, i], args[2 * i + 1, i] = h, -h
    vals = np.asarray(jax.jit(jax.vmap(lambda a: final_alt(*a)))(jnp.asarray(args)))
    for i, h in enumerate(steps):
        fd = (vals[2 * i] - vals[2 * i + 1]) / (2 * h)
        assert abs(float(g[i]) - fd) <= 1e-6 * abs(fd) + 1e-12, (i, float(g[i]), fd)


def test_gradients_finite_at_zero_airspeed_and_at_the_pole():
    planet = Planet.wgs84()
    model = Model(vehicle=finner_vehicle(), planet=planet, atmosphere=Atmosphere.us76(),
                  wind=NoWind(), aero=aero.DragCoefficient(C_D=jnp.asarray(0.5)))

    def f(alt, vN, lat):
        x0 = initial_state(planet, lat=lat, lon=0.0, alt=alt, v_NED=jnp.stack([vN, 0., 0.]),
                           euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
        tr = propagate(model, x0, dt=0.01, n_steps=20)
        g = geodetic(planet, tr.x_end.r_I, tr.t_end)
        return g.alt + g.lat

    grad = jax.jit(jax.grad(f, argnums=(0, 1)))  # compiled once; the latitude is an argument
    for lat in (0.0, np.pi / 2):
        g = grad(1000.0, 0.0, lat)
        assert all(np.isfinite(float(v)) for v in g), (lat, g)
        np.testing.assert_allclose(float(g[0]), 1.0, rtol=1e-3)  # d alt_final / d alt_0


def test_rk4_step_and_propagate_reject_bad_input():
    model = flat_model(aero.NoAero())
    x0 = _finner_state()
    for kwargs, word in [(dict(dt=0.0, n_steps=10), "dt"), (dict(dt=-1.0, n_steps=10), "dt"),
                         (dict(dt=np.nan, n_steps=10), "dt"),
                         (dict(dt=0.1, n_steps=10, save_every=3), "multiple"),
                         (dict(dt=0.1, n_steps=0), "n_steps"),
                         (dict(dt=0.1, n_steps=10, scheme="euler"), "scheme")]:
        with pytest.raises(ValueError, match=word):
            propagate(model, x0, **kwargs)
    bad = State(r_I=x0.r_I.at[0].set(np.inf), v_B=x0.v_B, att=x0.att, omega_B=x0.omega_B)
    with pytest.raises(ValueError, match="r_I"):
        propagate(model, bad, dt=0.1, n_steps=10)
    with pytest.raises(ValueError, match="scheme"):
        rk4_step(model, x0, 0.0, 0.1, scheme="rk45")
