"""The batched RK4 step (vmap over the written-out 3x3 products of ``rotations.matvec``) against
the plain single-trajectory step, and the air data against matrix products written in numpy.

Random states on a rotating WGS-84 planet with J2, US76 air and a steady wind (so that every
frame the air data passes through is a real rotation), and on the flat roofline case.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.aero.aeroballistic import Aeroballistic
from sixdof_jax.batch.sharded import propagate_batch
from sixdof_jax.core.integrate import rk4_step
from sixdof_jax.core.model import Model
from sixdof_jax.core.rotations import quat_to_dcm
from sixdof_jax.core.state import State
from sixdof_jax.env.airdata import air_data
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.planet import R_EI, R_VE, Planet, ecef_to_geodetic
from sixdof_jax.env.wind import SteadyWind

from tests.helpers import finner_vehicle


def _round_model():
    aero = Aeroballistic(C_X0=jnp.asarray([0.8, 0.6, 0.4]), mach=jnp.asarray([0.5, 1.5, 3.0]),
                         C_Na=jnp.asarray(10.5), C_ma=jnp.asarray(-18.9),
                         C_mq=jnp.asarray(-306.5), C_lp=jnp.asarray(-18.3))
    return Model(vehicle=finner_vehicle(), planet=Planet.wgs84(), atmosphere=Atmosphere.us76(),
                 wind=SteadyWind.create([12.0, -7.0, 1.5]), aero=aero, rates="air")


def _random_states(rng, n, flat):
    lat, lon = rng.uniform(-1.2, 1.2, n), rng.uniform(-3.0, 3.0, n)
    h = rng.uniform(100.0, 20000.0, n)
    if flat:
        r = np.stack([rng.normal(0, 500, n), rng.normal(0, 500, n), -h], axis=1)
    else:
        a = 6378137.0 + h
        r = np.stack([a * np.cos(lat) * np.cos(lon), a * np.cos(lat) * np.sin(lon),
                      a * np.sin(lat)], axis=1)
    v = np.stack([rng.uniform(250, 900, n), rng.normal(0, 20, n), rng.normal(0, 20, n)], axis=1)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w = rng.normal(0, 2.0, (n, 3))
    return State(r_I=jnp.asarray(r), v_B=jnp.asarray(v), att=jnp.asarray(q),
                 omega_B=jnp.asarray(w))


@pytest.mark.parametrize("which", ["round", "flat"])
def test_batched_step_equals_the_single_step_on_random_states(which):
    model = _round_model() if which == "round" else sj.load_case("roofline").model
    xs = _random_states(np.random.default_rng(1), 16, flat=which == "flat")
    t, dt = 3.0, 1e-3

    def step(x):
        return rk4_step(model, x, t, dt, scheme="frozen", step=0)[0]

    batched = jax.jit(jax.vmap(step))(xs)
    single = jax.jit(step)
    for i in range(16):
        one = single(jax.tree.map(lambda a: a[i], xs))
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(batched)):
            np.testing.assert_allclose(np.asarray(b[i]), np.asarray(a), rtol=1e-13, atol=1e-12)


def test_air_velocity_and_rates_match_numpy_matrix_products():
    model = _round_model()
    xs = _random_states(np.random.default_rng(2), 8, flat=False)
    t = 1234.5
    ad = jax.jit(jax.vmap(lambda x: air_data(model, x, t, "air")))(xs)
    w_e = float(model.planet.omega_rad_s)
    for i in range(8):
        r, v, q = (np.asarray(a[i]) for a in (xs.r_I, xs.v_B, xs.att))
        R_IB = np.asarray(quat_to_dcm(q))
        R_EI_ = np.asarray(R_EI(model.planet, t))
        lat, lon, h = (float(a) for a in ecef_to_geodetic(model.planet, R_EI_ @ r))
        R_VE_ = np.asarray(R_VE(model.planet, lat, lon))
        w_I = R_EI_.T @ R_VE_.T @ np.array([12.0, -7.0, 1.5])
        v_air_B = R_IB.T @ (R_IB @ v - np.cross([0.0, 0.0, w_e], r) - w_I)
        np.testing.assert_allclose(np.asarray(ad.v_air_B[i]), v_air_B, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(float(ad.alt[i]), h, rtol=0, atol=1e-6)
        V = np.linalg.norm(v_air_B)
        p_hat = (np.asarray(xs.omega_B[i]) - R_IB.T @ np.array([0.0, 0.0, w_e])) * 0.03 / (2 * V)
        np.testing.assert_allclose([float(ad.fc.p_hat[i]), float(ad.fc.q_hat[i]),
                                    float(ad.fc.r_hat[i])], p_hat, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
def test_chunked_batch_equals_the_whole_batch():
    case = sj.load_case("roofline")
    xs = _random_states(np.random.default_rng(3), 10, flat=True)
    kw = dict(dt=case.dt, n_steps=20, save_every=20, stop_alt_m=None)
    whole = propagate_batch(case.model, xs, **kw)
    parts = propagate_batch(case.model, xs, chunk_size=4, **kw)  # 4 + 4 + 2 (padded)
    assert parts.x_end.r_I.shape == (10, 3)
    for a, b in zip(jax.tree.leaves(whole), jax.tree.leaves(parts)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-14, atol=1e-14)
    with pytest.raises(ValueError, match="chunk_size"):
        propagate_batch(case.model, xs, chunk_size=0, **kw)
