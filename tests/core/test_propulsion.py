"""Thrust and mass flow (sixdof_jax/core/propulsion.py) against closed forms and scipy.

* Tsiolkovsky: in vacuum without gravity a motor of mass flow ``F/(g0 Isp)`` reaches
  ``Δv = g0 Isp ln(m0/m1)`` whatever the thrust's shape; RK4 converges to it at 4th order.
* Burnout by dry mass: a curve that would burn more than the propellant stops at the dry mass.
* The shipped sounding rocket (its own inputs, launched vertically) against a point-mass
  integration written here with scipy's DOP853, ambiance's US 1976 atmosphere and numpy's
  reading of the thrust CSV: nothing of sixdof_jax in the reference.
* The exit-pressure correction ``A_e (p_e - p_atm)`` against its closed form with ambiance's
  pressure; the moment of an offset, tilted thrust against ``r x F``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from ambiance import Atmosphere as Ambiance
from scipy.integrate import solve_ivp
from scipy.interpolate import RegularGridInterpolator

import sixdof_jax as sj
from sixdof_jax.core.eom import state_derivative
from sixdof_jax.core.propulsion import PropelledVehicle, ThrustCurve, ThrustTable, thrust_B

G0 = 9.80665
ISP = 200.0


def _vacuum_case(tmp_path, csv: str, **thrust):
    (tmp_path / "motor.csv").write_text(csv)
    return {
        "vehicle": {"m_kg": 10.0, "I_B_kg_m2": [0.1, 2.0, 2.0], "S_m2": 0.01, "L_m": 0.1},
        "planet": {"model": "flat"},
        "atmosphere": {"model": "constant", "p_Pa": 1.0, "T_K": 200.0},
        "thrust": {"file": str(tmp_path / "motor.csv"), **thrust},
        "initial": {"alt_m": 1000.0, "v_NED_m_s": [0.0, 0.0, 0.0]},
        "integration": {"dt_s": 0.01, "n_steps": 10, "stop_alt_m": "none"},
    }


def _speed_after(model, x0, dt, t_end):
    tr = sj.propagate(model, x0, dt=dt, n_steps=int(round(t_end / dt)), stop_alt_m=None,
                      scheme="standard")
    return float(tr.x_end.v_B[0]), tr


@pytest.mark.slow
def test_tsiolkovsky_in_vacuum_without_gravity_at_fourth_order(tmp_path):
    csv = "# a shaped curve: the rocket equation does not care\nt_s,thrust_N\n0,0\n0.5,2000\n" \
          "2,1500\n3,0\n"
    case = sj.parse_case(_vacuum_case(tmp_path, csv, Isp_s=ISP))
    model = case.model.replace("planet.g0_m_s2", 0.0)
    impulse = 0.5 * 0.5 * 2000 + 1.5 * 3500 / 2 + 1.0 * 1500 / 2
    m1 = 10.0 - impulse / (G0 * ISP)
    assert float(model.vehicle.m_dry_kg) == pytest.approx(m1, rel=1e-14)  # the default
    exact = G0 * ISP * math.log(10.0 / m1)
    errs = []
    for dt in (0.05, 0.025):
        v, tr = _speed_after(model, case.x0, dt, 3.5)
        errs.append(abs(v - exact))
    assert errs[1] < 2e-8 * exact, errs
    assert 12.0 < errs[0] / errs[1] < 20.0, errs  # 4th order: 16
    # the motor pushes along the body axis only, through the CG: nothing else moves
    assert np.abs(np.asarray(tr.x_end.omega_B)).max() == 0.0
    assert float(model.vehicle.mass(3.5)) == pytest.approx(m1, rel=1e-14)


@pytest.mark.slow
def test_burnout_by_dry_mass_before_the_curve_ends(tmp_path):
    """A 10 s curve of constant 1000 N whose mass flow would burn 4 kg, on a vehicle with
    2 kg of propellant: the burn ends at t_b = 2 kg / mdot = 5 s (Isp chosen so), then no
    thrust, mass m_dry, and the speed is the rocket equation's for 10 -> 8 kg.

    The cut is a jump of the thrust: the RK4 step that holds it (inside, or at an end, where
    round-off decides which side a stage sees) errs by at most a third of the step's
    missing or extra impulse, ``F dt / (3 m_dry)``: first order there, as a burning
    vehicle's burnout (core/vehicle.py)."""
    isp = 5.0 * 1000.0 / (2.0 * G0)
    case = _vacuum_case(tmp_path, "t_s,thrust_N\n0,1000\n10,1000\n", Isp_s=isp)
    case["vehicle"]["m_dry_kg"] = 8.0
    model = sj.parse_case(case).model.replace("planet.g0_m_s2", 0.0)
    veh = model.vehicle
    x0 = sj.parse_case(case).x0
    F = lambda t: float(thrust_B(model, x0, t)[0][0])  # noqa: E731
    assert F(5.0 - 1e-9) == pytest.approx(1000.0) and F(5.0 + 1e-9) == 0.0
    assert float(veh.mass(2.5)) == pytest.approx(10.0 - 1000.0 / (G0 * isp) * 2.5, rel=1e-14)
    assert float(veh.mass(7.0)) == 8.0 and float(veh.mass_rate(7.0)) == 0.0
    exact = G0 * isp * math.log(10.0 / 8.0)
    for dt in (0.05, 0.03):  # the cut at a step's end, and at 2/3 of a step
        v, _ = _speed_after(model, x0, dt, 7.0)
        assert abs(v - exact) <= 1000.0 * dt / (3 * 8.0) * (1 + 1e-9), (dt, v - exact)


def _us76(h):
    a = Ambiance(np.atleast_1d(h))
    return float(a.pressure[0]), float(a.density[0]), float(a.speed_of_sound[0])


def _reference_vertical(data, curve, t_eval):
    """Point-mass vertical flight of the sounding rocket on its own inputs: state (h, V, m),
    thrust F + A_e (p_e - p) clipped at 0 while the curve lasts, drag Q S C_X0(M) (no yaw:
    the axial force is the drag), flat-Earth gravity."""
    th, veh, ab = data["thrust"], data["vehicle"], data["aero"]
    t_c, F_c = curve[:, 0], curve[:, 1]
    t_ign = th["t_ignition_s"]
    mach, cx0 = np.array(ab["mach"]), np.array(ab["C_X0"])

    def F(t):
        return float(np.interp(t - t_ign, t_c, F_c, left=0.0, right=0.0))

    def rhs(t, s):
        h, V, m = s
        p, rho, a = _us76(h)
        burning = t_ign + t_c[0] <= t <= t_ign + t_c[-1]  # no flow, no pressure thrust
        T = max(0.0, F(t) + th["A_e_m2"] * (th["p_e_Pa"] - p)) if burning else 0.0
        D = 0.5 * rho * V * V * veh["S_m2"] * float(np.interp(abs(V) / a, mach, cx0))
        return [V, (T - D) / m - G0, -F(t) / (G0 * th["Isp_s"])]

    # the mass burnt on the rail (ignition to the start), then the flight
    m_rail = solve_ivp(lambda t, s: [-F(t) / (G0 * th["Isp_s"])], (t_ign, 0.0),
                       [veh["m_kg"]], rtol=1e-13, atol=1e-12).y[0, -1]
    s = [data["initial"]["alt_m"], data["initial"]["speed_m_s"], m_rail]
    knots = sorted({0.0, *(t_c + t_ign), *t_eval})
    knots = [k for k in knots if 0.0 <= k <= t_eval[-1]]
    out = {}
    for a, b in zip(knots[:-1], knots[1:]):  # the curve's kinks at segment ends
        s = solve_ivp(rhs, (a, b), s, method="DOP853", rtol=1e-11, atol=1e-9).y[:, -1]
        out[b] = s
    return np.array([out[t] for t in t_eval])


@pytest.mark.slow
def test_shipped_sounding_rocket_vertical_against_an_independent_scipy_integration():
    root = resources.files("sixdof_jax") / "data"
    data = tomllib.loads((root / "cases" / "sounding_rocket.toml").read_text())
    curve = np.loadtxt(str(root / "thrust" / "sounding_rocket.csv"), delimiter=",",
                       comments="#", skiprows=1 + sum(
                           1 for ln in (root / "thrust" / "sounding_rocket.csv")
                           .read_text().splitlines() if ln.startswith("#")))
    vertical = {**data, "initial": {**data["initial"], "euler_deg": [0.0, 90.0, 0.0],
                                    "flight_path_deg": 90.0}}
    case = sj.parse_case(vertical)
    t_eval = [1.0, 3.7, 10.0, 20.0]
    dt = 0.005
    tr = sj.propagate(case.model, case.x0, dt=dt, n_steps=int(20.0 / dt), save_every=20,
                      stop_alt_m=None, scheme="standard")
    t = np.asarray(tr.t)
    k = [int(np.argmin(np.abs(t - te))) for te in t_eval]
    np.testing.assert_allclose(t[k], t_eval, rtol=0, atol=1e-9)
    h = -np.asarray(tr.x.r_I[:, 2])[k]
    V = np.linalg.norm(np.asarray(tr.x.v_B), axis=1)[k]
    m = np.array([float(case.model.vehicle.mass(te)) for te in t_eval])
    ref = _reference_vertical(data, curve, t_eval)
    print("\n t    h [m] (ours, scipy)        V [m/s] (ours, scipy)      m [kg]")
    for i, te in enumerate(t_eval):
        print(f"{te:4.1f} {h[i]:.6f} {ref[i, 0]:.6f}  {V[i]:.6f} {ref[i, 1]:.6f}  {m[i]:.9f} "
              f"{ref[i, 2]:.9f}")
    # RK4 at 5 ms, first order in the steps across the C_X0 table's kinks in Mach: 2.7e-7 in
    # h and 4e-7 in V at 20 s (2.5 ms: 3e-8; the two US 1976 codes agree to about 1e-6 in p)
    np.testing.assert_allclose(m, ref[:, 2], rtol=1e-10)
    np.testing.assert_allclose(V, ref[:, 1], rtol=1e-6)
    np.testing.assert_allclose(h, ref[:, 0], rtol=5e-7)
    assert ref[-1, 1] < ref[1, 1] and ref[1, 1] > 600.0  # a real boost and coast


def _motor(**kw):
    base = dict(t_s=jnp.array([0.0, 1.0, 2.0]), F_N=jnp.array([900.0, 1000.0, 0.0]),
                mdot_kg_s=jnp.array([0.45, 0.5, 0.0]), e_B=jnp.array([1.0, 0.0, 0.0]),
                r_B_m=jnp.zeros(3))
    return ThrustCurve(**{**base, **kw})


def _air(p, mach=0.5, alt=0.0):
    return SimpleNamespace(air=SimpleNamespace(p=p), fc=SimpleNamespace(mach=mach), alt=alt)


def test_exit_pressure_correction_against_its_closed_form_with_us76():
    A_e, p_e = 0.004, 60000.0
    veh = PropelledVehicle.from_vehicle(
        sj.Vehicle.create(m_kg=5.0, I_B_kg_m2=[0.01, 0.5, 0.5], S_m2=0.01, L_m=0.1),
        _motor(A_e_m2=jnp.asarray(A_e), p_e_Pa=jnp.asarray(p_e)), m_dry_kg=4.2)
    model = sj.Model(vehicle=veh, planet=sj.Planet(shape="flat", gravity="uniform"),
                     atmosphere=sj.Atmosphere(), wind=sj.NoWind(), aero=sj.NoAero())
    for h in (0.0, 5000.0, 11000.0, 20000.0, 47000.0):
        x = sj.State(r_I=jnp.array([0.0, 0.0, -h]), v_B=jnp.array([100.0, 0.0, 0.0]),
                     att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))
        for t in (0.3, 1.0, 1.7):
            F = float(np.interp(t, [0.0, 1.0, 2.0], [900.0, 1000.0, 0.0]))
            expected = max(0.0, F + A_e * (p_e - _us76(h)[0]))
            got = np.asarray(thrust_B(model, x, t)[0])
            # to the agreement of the two US 1976 codes (tests/env/test_atmosphere.py)
            assert abs(got[0] - expected) <= 1e-5 * A_e * _us76(h)[0] + 1e-9, (h, t)
            assert got[1] == got[2] == 0.0
    # a big nozzle at sea level late in the burn: F + A_e (p_e - p) < 0 -> no thrust
    big = dataclasses.replace(veh.thrust, A_e_m2=jnp.asarray(0.05))
    F_sl = big.force(1.9, _air(101325.0))
    assert float(F_sl) == pytest.approx(100.0 + 0.05 * (p_e - 101325.0))
    veh_big = PropelledVehicle.from_vehicle(veh, big, m_dry_kg=4.2)
    assert np.all(np.asarray(veh_big.thrust_loads(1.9, _air(101325.0))[0]) == 0.0)


def test_offset_tilted_thrust_gives_r_cross_F_and_its_accelerations():
    rng = np.random.default_rng(3)
    e = rng.normal(size=3)
    e /= np.linalg.norm(e)
    r = np.array([-0.9, 0.03, -0.02])
    I = np.array([[0.02, 0.001, 0.0], [0.001, 0.8, 0.002], [0.0, 0.002, 0.81]])
    I_dry = 0.8 * I
    veh = PropelledVehicle.from_vehicle(
        sj.Vehicle.create(m_kg=6.0, I_B_kg_m2=I, S_m2=0.01, L_m=0.1),
        _motor(e_B=jnp.asarray(e), r_B_m=jnp.asarray(r)), m_dry_kg=5.0, I_dry_B_kg_m2=I_dry)
    model = sj.Model(vehicle=veh, planet=sj.Planet(shape="flat", gravity="uniform",
                                                   g0_m_s2=0.0),
                     atmosphere=sj.Atmosphere(), wind=sj.NoWind(), aero=sj.NoAero())
    x = sj.State(r_I=jnp.array([0.0, 0.0, -100.0]), v_B=jnp.array([50.0, 0.0, 0.0]),
                 att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))
    t = 0.6
    F_mag = 900.0 + 0.6 * 100.0
    F, M = (np.asarray(a) for a in thrust_B(model, x, t))
    np.testing.assert_allclose(F, F_mag * e, rtol=1e-13)
    np.testing.assert_allclose(M, np.cross(r, F_mag * e), rtol=1e-12, atol=1e-12)
    # the mass and inertia at t: burnt = ∫ mdot = 0.45 t + 0.025 t^2, inertia linear in it
    burnt = 0.45 * t + 0.5 * 0.05 * t * t
    m = 6.0 - burnt
    I_t = I + (I_dry - I) * burnt / 1.0
    assert float(veh.mass(t)) == pytest.approx(m, rel=1e-14)
    np.testing.assert_allclose(np.asarray(veh.inertia(t)), I_t, rtol=1e-13)
    mdot = 0.45 + 0.05 * t  # the tabulated flow at t; d I/dt = (I_dry - I)/(m - m_dry) mdot
    np.testing.assert_allclose(np.asarray(veh.inertia_rate(t)), (I_dry - I) * mdot, rtol=1e-13)
    assert float(veh.mass_rate(t)) == pytest.approx(-mdot, rel=1e-14)
    xd, _ = state_derivative(model, x, t, jnp.zeros(6))
    np.testing.assert_allclose(np.asarray(xd.v_B), F_mag * e / m, rtol=1e-12)  # no -mdot v
    np.testing.assert_allclose(np.asarray(xd.omega_B), np.linalg.solve(I_t, np.cross(r, F)),
                               rtol=1e-11)


def test_mach_altitude_table_against_scipy_regular_grid_interpolator():
    mach = np.array([0.0, 0.8, 1.2, 2.0])
    alt = np.array([0.0, 5000.0, 15000.0])
    F = np.array([[4000.0, 4300.0, 4600.0], [4100.0, 4500.0, 4900.0],
                  [3900.0, 4400.0, 5000.0], [3500.0, 4200.0, 5100.0]])
    tab = ThrustTable(F_N=jnp.asarray(F), mdot_kg_s=jnp.asarray(2.0), mach=jnp.asarray(mach),
                      alt_m=jnp.asarray(alt), e_B=jnp.array([1.0, 0.0, 0.0]),
                      r_B_m=jnp.zeros(3))
    ref = RegularGridInterpolator((mach, alt), F)
    rng = np.random.default_rng(0)
    for M, h in rng.uniform([-0.5, -2000.0], [2.5, 20000.0], size=(40, 2)):
        want = ref([[np.clip(M, 0.0, 2.0), np.clip(h, 0.0, 15000.0)]])[0]  # held outside
        assert float(tab.force(1.0, _air(1e5, M, h))) == pytest.approx(want, rel=1e-13)
    one = ThrustTable(F_N=jnp.asarray(F[:, 1]), mdot_kg_s=jnp.asarray(2.0),
                      mach=jnp.asarray(mach), e_B=jnp.array([1.0, 0.0, 0.0]),
                      r_B_m=jnp.zeros(3))
    assert float(one.force(0.0, _air(1e5, 1.0))) == pytest.approx(4450.0, rel=1e-13)
    # a constant mass flow from ignition until the dry mass: 3 kg / 2 kg/s = 1.5 s
    veh = PropelledVehicle.from_vehicle(
        sj.Vehicle.create(m_kg=10.0, I_B_kg_m2=[0.1, 2.0, 2.0], S_m2=0.01, L_m=0.1),
        tab, m_dry_kg=7.0)
    assert float(veh.mass(1.0)) == pytest.approx(8.0) and float(veh.mass(2.0)) == 7.0
    assert float(veh.mass_rate(1.4)) == -2.0 and float(veh.mass_rate(1.6)) == 0.0


@pytest.mark.slow
def test_derivative_through_the_run_with_respect_to_the_thrust_curve(tmp_path):
    """In vacuum without gravity, with the mass flow held (a tabulated mdot column), the speed
    is ∫ F/m dt: scaling the thrust by (1 + ε) scales it, so d v/d ε = v exactly."""
    csv = "t_s,thrust_N,mdot_kg_s\n0,0,0\n0.5,2000,1.0\n2,1500,0.8\n3,0,0\n"
    case = sj.parse_case(_vacuum_case(tmp_path, csv))
    model = case.model.replace("planet.g0_m_s2", 0.0)
    F0 = model.vehicle.thrust.F_N

    def v_end(eps):
        m = model.replace("vehicle.thrust.F_N", F0 * (1.0 + eps))
        tr = sj.propagate(m, case.x0, dt=0.05, n_steps=70, stop_alt_m=None, scheme="standard")
        return tr.x_end.v_B[0]

    v, dv = jax.jvp(v_end, (jnp.asarray(0.0),), (jnp.asarray(1.0),))
    assert float(dv) == pytest.approx(float(v), rel=1e-12)
    assert float(v) > 400.0


def test_mach_table_motor_in_flight_against_scipy(tmp_path):
    """A thrust table in Mach (a ramjet-like motor) with a constant mass flow, in still
    constant air without gravity or drag: v' = (F(v/a) + A_e (p_e - p))/(m0 - mdot t) until
    the dry mass (here at t = 2 kg / 0.5 kg/s = 4 s, a step boundary), then coasting."""
    (tmp_path / "ram.csv").write_text("mach,thrust_N\n0.0,800\n1.0,1200\n2.0,1500\n3.0,1000\n")
    data = _vacuum_case(tmp_path, "t_s,thrust_N\n0,1\n1,1\n")
    data["thrust"] = {"file": str(tmp_path / "ram.csv"), "mdot_kg_s": 0.5, "A_e_m2": 1e-3,
                      "p_e_Pa": 50000.0}
    data["vehicle"]["m_dry_kg"] = 8.0
    data["atmosphere"] = {"model": "constant", "p_Pa": 30000.0, "T_K": 250.0}
    data["initial"]["v_NED_m_s"] = [100.0, 0.0, 0.0]
    case = sj.parse_case(data)
    model = case.model.replace("planet.g0_m_s2", 0.0)
    a = math.sqrt(1.4 * 287.05287 * 250.0)
    mach, F = [0.0, 1.0, 2.0, 3.0], [800.0, 1200.0, 1500.0, 1000.0]

    def rhs(t, s):
        T = np.interp(s[0] / a, mach, F) + 1e-3 * (50000.0 - 30000.0)
        return [T / (10.0 - 0.5 * t)]

    ref = solve_ivp(rhs, (0.0, 4.0), [100.0], method="DOP853", rtol=1e-12, atol=1e-10)
    v4 = ref.y[0, -1]
    assert v4 / a > 2.0  # through the table's kinks at Mach 1 and 2
    tr = sj.propagate(model, case.x0, dt=0.01, n_steps=500, save_every=50, stop_alt_m=None,
                      scheme="standard")
    t = np.asarray(tr.t)
    i4 = int(np.argmin(np.abs(t - 4.0)))
    assert t[i4] == pytest.approx(4.0)
    V = np.asarray(tr.x.v_B[:, 0])
    # the kinks in Mach fall inside steps (first order there); the cut at 4 s errs at most a
    # third of one step's impulse (test_burnout_by_dry_mass_before_the_curve_ends)
    assert V[i4] == pytest.approx(v4, abs=1e-4)
    assert abs(V[-1] - v4) <= 1000.0 * 0.01 / (3 * 8.0) + 1e-4
    assert V[-1] == pytest.approx(V[-2], abs=1e-12)  # 4.5 -> 5 s: no thrust after burnout
    assert float(model.vehicle.mass(4.5)) == 8.0
