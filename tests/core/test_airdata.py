"""Air data against closed forms: air-relative velocity, angles, Mach, Q, Re, rates."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from tests.helpers import finner_vehicle

import sixdof_jax  # noqa: F401
from sixdof_jax import aero
from sixdof_jax.core.airdata import air_data
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.wind import NoWind, SteadyWind
from sixdof_jax.core.model import Model
from sixdof_jax.env.planet import Planet
from sixdof_jax.core.rotations import euler321_to_quat, quat_to_dcm
from sixdof_jax.core.state import State
from sixdof_jax.env.kinematics import initial_state

P, T = 101325.0, 288.15
R_AIR, GAMMA = 287.05287, 1.4


def _model(planet, wind=None, rates="inertial"):
    return Model(vehicle=finner_vehicle(), planet=planet, atmosphere=Atmosphere.constant(P, T),
                 wind=wind or NoWind(), aero=aero.NoAero(), rates=rates)


def test_angles_mach_q_re_and_rates_on_a_flat_earth_with_wind():
    wind = np.array([3.0, -4.0, 1.0])
    model = _model(Planet.flat(), SteadyWind.create(wind))
    q = euler321_to_quat(0.3, -0.2, 1.0)
    R_IB = np.asarray(quat_to_dcm(q))
    u, v, w = 300.0, 20.0, -35.0  # air-relative velocity wanted in B
    v_I = R_IB @ np.array([u, v, w]) + wind  # flat: I = NED
    x = State(r_I=jnp.array([0.0, 0.0, -500.0]), v_B=jnp.asarray(R_IB.T @ v_I), att=q,
              omega_B=jnp.array([2.0, -1.0, 0.5]))
    ad = air_data(model, x, 0.0, "inertial")
    fc = ad.fc
    V = np.sqrt(u * u + v * v + w * w)
    rho = P / (R_AIR * T)
    a = np.sqrt(GAMMA * R_AIR * T)
    mu = 1.458e-6 * T**1.5 / (T + 110.4)
    d = 0.03
    np.testing.assert_allclose(np.asarray(ad.v_air_B), [u, v, w], rtol=1e-13)
    np.testing.assert_allclose(float(fc.V), V, rtol=1e-14)
    np.testing.assert_allclose(float(fc.alpha), np.arctan2(w, u), rtol=1e-13)
    np.testing.assert_allclose(float(fc.beta), np.arcsin(v / V), rtol=1e-13)
    np.testing.assert_allclose(float(fc.alpha_t), np.arccos(u / V), rtol=1e-13)
    np.testing.assert_allclose(float(fc.mach), V / a, rtol=1e-13)
    np.testing.assert_allclose(float(fc.Q), 0.5 * rho * V * V, rtol=1e-13)
    np.testing.assert_allclose(float(fc.Re), rho * V * d / mu, rtol=1e-12)
    np.testing.assert_allclose([float(fc.p_hat), float(fc.q_hat), float(fc.r_hat)],
                               np.array([2.0, -1.0, 0.5]) * d / (2 * V), rtol=1e-13)


def test_air_moves_with_the_rotating_earth():
    # At rest relative to the ground on the equator: the air-relative velocity is zero,
    # while the inertial velocity is ω_e × r; air-relative rates remove Earth rate.
    planet = Planet.wgs84()
    x = initial_state(planet, lat=0.0, lon=0.3, alt=100.0, v_NED=[0.0, 0.0, 0.0],
                      euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0], rates="relative")
    ad = air_data(_model(planet, rates="air"), x, 0.0, "air")
    assert float(ad.fc.V) < 1e-9
    np.testing.assert_allclose(float(jnp.linalg.norm(ad.v_I)),
                               7.292115e-5 * (6378137.0 + 100.0), rtol=1e-12)
    ad_i = air_data(_model(planet), x, 0.0, "inertial")
    assert float(ad_i.fc.V) < 1e-9
    # the dimensional air-relative rate p = 2 V p_hat / L is zero to round-off
    rates_air = np.array([float(ad.fc.p_hat), float(ad.fc.q_hat), float(ad.fc.r_hat)])
    assert np.all(np.abs(rates_air * 2 * float(ad.fc.V) / 0.03) < 1e-18)
    # with 10 m/s northward, relative to the ground: V = 10 and alpha = beta = 0 when level
    x = initial_state(planet, lat=0.4, lon=0.3, alt=100.0, v_NED=[10.0, 0.0, 0.0],
                      euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
    fc = air_data(_model(planet), x, 5.0, "air").fc
    np.testing.assert_allclose(float(fc.V), 10.0, rtol=1e-9)
    assert abs(float(fc.alpha)) < 1e-9 and abs(float(fc.beta)) < 1e-9


def test_zero_airspeed_is_finite_with_finite_gradients():
    model = _model(Planet.flat())

    def f(v):
        x = State(r_I=jnp.array([0.0, 0.0, -10.0]), v_B=v, att=jnp.array([1.0, 0, 0, 0]),
                  omega_B=jnp.array([1.0, 1.0, 1.0]))
        fc = air_data(model, x, 0.0, "inertial").fc
        return sum(jnp.asarray(c) for c in fc)

    val = f(jnp.zeros(3))
    g = jax.grad(f)(jnp.zeros(3))
    assert np.isfinite(float(val)) and np.all(np.isfinite(np.asarray(g)))
