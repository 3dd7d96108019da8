"""The outputs table's standard columns (issue 25, item 5) against closed forms and
third-party references: a flat-planet ballistic arc (γ, azimuth, downrange, crossrange),
pymap3d's Vincenty on WGS-84, the great circle on a sphere, ambiance's viscosity, a
finite-difference accelerometer (load factors) and the aeroballistic angles of a known
air-relative velocity."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.aero.models import NoAero
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.planet import Planet
from sixdof_jax.env.wind import NoWind
from sixdof_jax.io import outputs

G0 = 9.80665
D2R = math.pi / 180.0


def _model(planet, aero=None, atm=None):
    veh = sj.Vehicle.create(m_kg=10.0, I_B_kg_m2=[0.1, 1.0, 1.0], S_m2=0.01, L_m=0.1)
    return sj.Model(vehicle=veh, planet=planet, atmosphere=atm or Atmosphere.us76(),
                    wind=NoWind(), aero=NoAero() if aero is None else aero)


def _table_of_states(model, states, ts):
    xs = jax.tree.map(lambda *a: jnp.stack(a), *states)
    ts = jnp.asarray(ts, float)
    Cs = jnp.zeros((len(states), 6))
    cols = outputs.table_program(*outputs.table_arguments(model, xs, ts, Cs))
    return {k: np.asarray(v) for k, v in cols.items()}


def test_flat_planet_ballistic_arc_against_the_closed_form():
    planet = Planet.flat()
    model = _model(planet)
    gam0, azi0, V0 = 20.0 * D2R, 30.0 * D2R, 200.0
    v0 = V0 * np.array([math.cos(gam0) * math.cos(azi0), math.cos(gam0) * math.sin(azi0),
                        -math.sin(gam0)])
    x0 = _flat_start(planet, v0)
    tr = sj.propagate(model, x0, dt=0.01, n_steps=400, save_every=20, stop_alt_m=None)
    tab = outputs.trajectory_table(tr, model)
    t = tab["t_s"]
    vh = V0 * math.cos(gam0)
    v_D = v0[2] + G0 * t
    np.testing.assert_allclose(tab["flight_path_deg"], np.degrees(np.arctan2(-v_D, vh)),
                               atol=1e-9)
    np.testing.assert_allclose(tab["azimuth_deg"], 30.0, atol=1e-9)
    np.testing.assert_allclose(tab["downrange_m"], vh * t, atol=1e-7)
    np.testing.assert_allclose(tab["crossrange_m"], 0.0, atol=1e-7)
    assert tab["flight_path_deg"][0] == pytest.approx(20.0, abs=1e-12)


def _flat_start(planet, v0, north=5.0, east=-2.0):
    x = sj.initial_state(planet, lat=0.0, lon=0.0, alt=100.0, v_NED=v0,
                         euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
    return dataclasses.replace(x, r_I=x.r_I.at[0].add(north).at[1].add(east))


def test_flat_planet_crossrange_sign_and_azimuth_wrap():
    planet = Planet.flat()
    model = _model(planet)
    # start heading due west (azimuth 270), points ahead and to the right (north)
    v0 = np.array([0.0, -100.0, 0.0])
    x0 = _flat_start(planet, v0, 0.0, 0.0)
    pts = [x0]
    for dn, de in [(30.0, -40.0), (-10.0, -5.0)]:
        pts.append(dataclasses.replace(x0, r_I=x0.r_I.at[0].add(dn).at[1].add(de)))
    tab = _table_of_states(model, pts, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(tab["azimuth_deg"], 270.0, atol=1e-9)
    np.testing.assert_allclose(tab["downrange_m"], [0.0, 40.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(tab["crossrange_m"], [0.0, 30.0, -10.0], atol=1e-9)


def _ellipsoid_points(planet, lat0, lon0, azi0, offsets):
    v0 = 250.0 * np.array([math.cos(azi0 * D2R), math.sin(azi0 * D2R), 0.0])
    states = [sj.initial_state(planet, lat=lat0 * D2R, lon=lon0 * D2R, alt=1000.0, v_NED=v0,
                               euler=[0.0, 0.0, azi0 * D2R], omega_B=[0.0, 0.0, 0.0])]
    for dlat, dlon in offsets:
        states.append(sj.initial_state(planet, lat=(lat0 + dlat) * D2R,
                                       lon=(lon0 + dlon) * D2R, alt=1000.0,
                                       v_NED=v0, euler=[0.0, 0.0, 0.0],
                                       omega_B=[0.0, 0.0, 0.0]))
    return states


OFFSETS = [(0.001, 0.002), (0.05, -0.03), (0.5, 0.7), (-2.0, 3.0), (4.0, -1.0)]


def test_wgs84_downrange_crossrange_against_pymap3d_vincenty():
    pymap3d = pytest.importorskip("pymap3d")
    from pymap3d.vincenty import vdist

    planet = Planet.wgs84()
    lat0, lon0, azi0 = 48.0, 11.0, 45.0
    tab = _table_of_states(_model(planet), _ellipsoid_points(planet, lat0, lon0, azi0, OFFSETS),
                           np.zeros(len(OFFSETS) + 1))
    ell = pymap3d.Ellipsoid.from_name("wgs84")
    lat, lon = tab["lat_deg"][1:], tab["lon_deg"][1:]
    np.testing.assert_allclose(lat, [lat0 + o[0] for o in OFFSETS], atol=1e-9)
    s, az = vdist(lat0, lon0, lat, lon, ell)
    s, az = np.asarray(s, float), np.asarray(az, float)
    assert tab["azimuth_deg"][0] == pytest.approx(azi0, abs=1e-9)
    np.testing.assert_allclose(tab["downrange_m"][1:], s * np.cos((az - azi0) * D2R), atol=2e-3)
    np.testing.assert_allclose(tab["crossrange_m"][1:], s * np.sin((az - azi0) * D2R), atol=2e-3)
    assert abs(tab["downrange_m"][0]) < 1e-6 and abs(tab["crossrange_m"][0]) < 1e-6


def test_sphere_ranges_against_the_great_circle():
    R = 6371000.0
    planet = Planet.sphere(R_m=R)
    lat0, lon0, azi0 = -30.0, 100.0, 300.0
    tab = _table_of_states(_model(planet), _ellipsoid_points(planet, lat0, lon0, azi0, OFFSETS),
                           np.zeros(len(OFFSETS) + 1))
    p1, l1 = lat0 * D2R, lon0 * D2R
    p2, l2 = tab["lat_deg"][1:] * D2R, tab["lon_deg"][1:] * D2R
    # haversine distance and the initial course of the great circle
    d = 2 * np.arcsin(np.sqrt(np.sin((p2 - p1) / 2) ** 2
                              + np.cos(p1) * np.cos(p2) * np.sin((l2 - l1) / 2) ** 2))
    crs = np.arctan2(np.sin(l2 - l1) * np.cos(p2),
                     np.cos(p1) * np.sin(p2) - np.sin(p1) * np.cos(p2) * np.cos(l2 - l1))
    np.testing.assert_allclose(tab["downrange_m"][1:], R * d * np.cos(crs - azi0 * D2R),
                               atol=1e-6, rtol=1e-12)
    np.testing.assert_allclose(tab["crossrange_m"][1:], R * d * np.sin(crs - azi0 * D2R),
                               atol=1e-6, rtol=1e-12)


def test_aeroballistic_angles_reynolds_and_viscosity():
    ambiance = pytest.importorskip("ambiance")
    planet = Planet.flat()
    model = _model(planet)
    # body axes = NED (zero Euler angles), so v_B = v_NED: the air-relative (u, v, w)
    uvw = [(100.0, 30.0, 40.0), (80.0, -20.0, -5.0), (50.0, 0.0, 0.0)]
    alts = [0.0, 5000.0, 11000.0]
    states = [sj.initial_state(planet, lat=0.0, lon=0.0, alt=h, v_NED=list(v),
                               euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
              for v, h in zip(uvw, alts)]
    tab = _table_of_states(model, states, [0.0, 0.0, 0.0])
    for i, (u, v, w) in enumerate(uvw):
        V = math.sqrt(u * u + v * v + w * w)
        assert tab["phi_a_deg"][i] == pytest.approx(math.degrees(math.atan2(v, w)), abs=1e-12)
        assert tab["alpha_t_deg"][i] == pytest.approx(math.degrees(math.acos(u / V)), abs=1e-9)
        atm = ambiance.Atmosphere(alts[i])
        mu = float(atm.dynamic_viscosity[0])
        assert tab["mu_Pa_s"][i] == pytest.approx(mu, rel=1e-4)
        Re = float(atm.density[0]) * V * 0.1 / mu
        assert tab["Re"][i] == pytest.approx(Re, rel=1e-4)
        assert tab["Q_Pa"][i] == pytest.approx(0.5 * float(atm.density[0]) * V * V, rel=1e-4)
    # Sutherland in the test's own words (beta T^1.5 / (T + S)) at the table's temperature
    T = tab["T_K"]
    np.testing.assert_allclose(tab["mu_Pa_s"], 1.458e-6 * T ** 1.5 / (T + 110.4), rtol=1e-13)


@pytest.mark.parametrize("motor", [False, True], ids=["aero", "aero_and_thrust"])
def test_load_factors_are_what_an_accelerometer_reads(motor):
    from sixdof_jax.aero.models import BodyCoefficients
    from sixdof_jax.core.propulsion import PropelledVehicle, ThrustCurve

    planet = Planet.flat()
    aero = BodyCoefficients(C=jnp.array([0.3, 0.05, 0.2, 0.0, 0.0, 0.0]))
    model = _model(planet, aero=aero)
    if motor:  # a tilted, burning motor: its thrust is part of what the accelerometer reads
        e = np.array([1.0, 0.1, -0.2]) / np.linalg.norm([1.0, 0.1, -0.2])
        thrust = ThrustCurve(t_s=jnp.array([0.0, 1.0]), F_N=jnp.array([400.0, 300.0]),
                             mdot_kg_s=jnp.array([0.2, 0.2]), e_B=jnp.asarray(e),
                             r_B_m=jnp.zeros(3))
        veh = PropelledVehicle.from_vehicle(model.vehicle, thrust, m_dry_kg=9.0)
        model = dataclasses.replace(model, vehicle=veh)
    x0 = sj.initial_state(planet, lat=0.0, lon=0.0, alt=3000.0, v_NED=[250.0, 0.0, 0.0],
                          euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
    dt = 1e-3
    tr = sj.propagate(model, x0, dt=dt, n_steps=200, scheme="standard", stop_alt_m=None)
    tab = outputs.trajectory_table(tr, model)
    v = np.stack([tab["v_N_m_s"], tab["v_E_m_s"], tab["v_D_m_s"]], axis=1)
    a_NED = (v[2:] - v[:-2]) / (2 * dt)  # central differences of the integrated velocity
    f_NED = a_NED - np.array([0.0, 0.0, G0])  # specific force: what is not gravity
    n_B = []
    for i in range(1, len(v) - 1):
        ph, th, ps = (tab[k][i] * D2R for k in ("roll_deg", "pitch_deg", "yaw_deg"))
        cph, sph, cth, sth, cps, sps = (math.cos(ph), math.sin(ph), math.cos(th),
                                        math.sin(th), math.cos(ps), math.sin(ps))
        R_BN = np.array([[cth * cps, cth * sps, -sth],
                         [sph * sth * cps - cph * sps, sph * sth * sps + cph * cps, sph * cth],
                         [cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth]])
        n_B.append(R_BN @ f_NED[i - 1] / G0)
    n_B = np.array(n_B)
    got = np.stack([tab["n_x_B"], tab["n_y_B"], tab["n_z_B"]], axis=1)[1:-1]
    assert np.abs(n_B).max() > 0.5  # a real load
    np.testing.assert_allclose(got, n_B, atol=2e-5)
