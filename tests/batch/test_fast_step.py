"""The batched RK4 step (propagate_batch's flat state vector, constant-mass vehicle and
written-out stages) against a plain single-trajectory step written here, and the air data against
matrix products written in numpy.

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
from sixdof_jax.aero.base import AeroResult, loads_B
from sixdof_jax.core.eom import aero_coefficients, state_derivative
from sixdof_jax.core.model import Model
from sixdof_jax.core.rotations import quat_to_dcm
from sixdof_jax.core.state import State
from sixdof_jax.core.airdata import air_data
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


def _plain_step(model, x, t, dt, freeze):
    """A plain single-trajectory frozen RK4 step written here: ``tree_map`` arithmetic on the
    State pytree, the vehicle as a burning one (time-dependent mass, a general 3x3 solve),
    ``jnp.interp`` for the Mach table: none of the batched path's flat vector, constant-mass
    vehicle or select-chain interpolation."""
    v = model.vehicle  # as a burning vehicle with no flow: the flow terms formed, as zeros
    I3 = v.inertia_tensor()  # a general (3, 3) tensor: solved, not divided
    model = sj.replace(model, "vehicle", sj.BurningVehicle(
        m_kg=v.m_kg, I_B_kg_m2=I3, S_m2=v.S_m2, L_m=v.L_m, L_axes_m=v.L_axes_m,
        mdot_kg_s=jnp.asarray(0.0), Idot_B_kg_m2_s=jnp.zeros((3, 3)), t_ref_s=jnp.asarray(0.0),
        m_dry_kg=v.m_kg, I_dry_B_kg_m2=I3))
    res, ad = aero_coefficients(model, x, t, 0, dt)
    C, held = res.C, None
    if freeze == "loads":
        held = loads_B(res.C, ad.fc.Q, model.vehicle.S_m2, model.vehicle.L_axes_m)
        C = jnp.zeros(6)
    f = lambda xs, ts: state_derivative(model, xs, ts, C, extra_B=held)[0]  # noqa: E731
    axpy = lambda a, h, k: jax.tree.map(lambda u, v: u + h * v, a, k)  # noqa: E731
    k1 = f(x, t)
    k2 = f(axpy(x, 0.5 * dt, k1), t + 0.5 * dt)
    k3 = f(axpy(x, 0.5 * dt, k2), t + 0.5 * dt)
    k4 = f(axpy(x, dt, k3), t + dt)
    inc = jax.tree.map(lambda a, b, c, d: (a + 2 * b + 2 * c + d) / 6, k1, k2, k3, k4)
    x1 = axpy(x, dt, inc)
    return State(r_I=x1.r_I, v_B=x1.v_B, att=x1.att / jnp.linalg.norm(x1.att),
                 omega_B=x1.omega_B)


def _with_numpy_interp(model):
    """The model with its Mach table read by jnp.interp (the plain path of the reference)."""
    class _Interp:
        def __init__(self, ab):
            self.ab = ab

        def __call__(self, fc, ctx):
            ab = self.ab
            c_x0 = jnp.interp(fc.mach, ab.mach, ab.C_X0)
            res = ab(fc, ctx)  # everything but C_X0 (C_X2 = 0 here)
            return AeroResult(C=res.C.at[0].set(c_x0), status=res.status)

    return Model(vehicle=model.vehicle, planet=model.planet, atmosphere=model.atmosphere,
                 wind=model.wind, aero=_Interp(model.aero), rates=model.rates)


# the WGS-84 / US76 / wind model compiles the longest: the slow lane (tests/conftest.py)
@pytest.mark.parametrize("which,freeze", [pytest.param("round", "coefficients",
                                                       marks=pytest.mark.slow),
                                          ("flat", "loads")])
def test_batched_step_equals_the_plain_single_step_on_random_states(which, freeze):
    """One step of ``propagate_batch`` (the flat (batch, 13) state, the constant-mass
    vehicle, the Mach table as selects) equals the plain step above."""
    model = _round_model() if which == "round" else sj.load_case("roofline").model
    assert type(model.vehicle) is sj.Vehicle  # constant mass: the flow terms are not formed
    xs = _random_states(np.random.default_rng(1), 16, flat=which == "flat")
    t, dt = 3.0, 1e-3
    batched = propagate_batch(model, xs, dt=dt, t0=t, n_steps=1, save_every=1,
                              stop_alt_m=None, freeze=freeze).x_end
    plain = jax.jit(lambda x: _plain_step(_with_numpy_interp(model), x, t, dt, freeze))
    for i in range(16):
        one = plain(jax.tree.map(lambda a: a[i], xs))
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
