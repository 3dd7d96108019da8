"""The pieces of the propagator's fast path, each against an independent reference.

* ``Vehicle`` / ``BurningVehicle``: the type ``Vehicle.create`` picks, and a constant
  vehicle's equations of motion against a burning one's with no flow;
* the Mach-table interpolation by a chain of selects against ``numpy.interp``.

The whole batched step is checked against a plain single-trajectory step in
``tests/batch/test_fast_step.py``.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sixdof_jax._pytree import replace
from sixdof_jax.aero.aeroballistic import _interp_short
from sixdof_jax.core.eom import state_derivative
from sixdof_jax.core.state import State
from sixdof_jax.core.vehicle import BurningVehicle, Vehicle

from tests.helpers import LinearPitchYaw, flat_model


def _vehicle(**kw):
    base = dict(m_kg=10.0, I_B_kg_m2=[0.1, 2.0, 2.0], S_m2=0.01, L_m=0.1)
    return Vehicle.create(**{**base, **kw})


def test_create_picks_the_type_from_the_mass_flow():
    assert type(_vehicle()) is Vehicle and not _vehicle().burns
    burning = _vehicle(mdot_kg_s=-0.5, m_dry_kg=6.0)
    assert type(burning) is BurningVehicle and burning.burns
    # the type, not a value, decides: a traced mass of a constant vehicle stays constant
    seen = []
    v = _vehicle()
    jax.jit(lambda m: seen.append(replace(v, "m_kg", m).burns) or m)(1.0)
    assert seen == [False]
    # the constant vehicle's mass properties are its stored ones at every time
    assert float(v.mass(7.0)) == 10.0 and float(v.mass_rate(7.0)) == 0.0
    np.testing.assert_array_equal(np.asarray(v.inertia(7.0)), [0.1, 2.0, 2.0])  # as given
    np.testing.assert_array_equal(np.asarray(v.inertia_tensor(7.0)), np.diag([0.1, 2.0, 2.0]))
    np.testing.assert_array_equal(np.asarray(v.inertia_rate(7.0)), np.zeros((3, 3)))


@pytest.mark.parametrize("tensor", [False, True])
def test_constant_vehicle_equations_equal_a_burning_one_with_no_flow(tensor):
    # the constant type skips the flow terms; a BurningVehicle with mdot = 0 and Idot = 0
    # forms them (as zeros): the same derivative. (3,) principal moments (divided) give the
    # same derivative as their (3, 3) diagonal (solved).
    I = [[0.1, 0.0, 0.01], [0.0, 2.0, 0.0], [0.01, 0.0, 2.0]] if tensor else [0.1, 2.0, 2.0]
    veh = _vehicle(I_B_kg_m2=I)
    aero = LinearPitchYaw(C_A=0.3, C_Na=10.0, C_ma=-5.0, C_mq=-100.0)
    constant = flat_model(aero, vehicle=veh)
    I3 = veh.inertia_tensor()
    noflow = BurningVehicle(m_kg=veh.m_kg, I_B_kg_m2=I3, S_m2=veh.S_m2, L_m=veh.L_m,
                            L_axes_m=veh.L_axes_m, mdot_kg_s=jnp.asarray(0.0),
                            Idot_B_kg_m2_s=jnp.zeros((3, 3)), t_ref_s=jnp.asarray(0.0),
                            m_dry_kg=veh.m_kg, I_dry_B_kg_m2=I3)
    models = [constant, replace(constant, "vehicle", noflow)]
    if not tensor:  # create kept the principal moments as given: (3,) against its (3, 3)
        assert veh.I_B_kg_m2.shape == (3,)
        models.append(replace(constant, "vehicle.I_B_kg_m2", I3))
    q = np.array([0.9, 0.1, -0.3, 0.2])
    x = State(r_I=jnp.array([10.0, -5.0, -1000.0]), v_B=jnp.array([300.0, 7.0, -12.0]),
              att=jnp.asarray(q / np.linalg.norm(q)), omega_B=jnp.array([3.0, -0.4, 0.7]))
    C = jnp.array([0.3, -0.2, 0.4, 0.01, -0.05, 0.03])
    f = jax.jit(lambda m: state_derivative(m, x, 2.0, C)[0])
    ref = f(models[0])
    for other in models[1:]:
        for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(f(other))):
            np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-14, atol=1e-14)


def test_select_chain_interpolation_equals_numpy_interp():
    rng = np.random.default_rng(4)
    xp = np.array([1.0, 1.3, 1.8, 2.4, 2.7, 3.1, 3.7, 4.3])
    fp = rng.normal(size=xp.size)
    x = np.concatenate([rng.uniform(0.0, 5.0, 2000), xp, [xp[0] - 1e-12, xp[-1] + 1e-12]])
    got = np.asarray(jax.jit(_interp_short)(jnp.asarray(x), jnp.asarray(xp), jnp.asarray(fp)))
    np.testing.assert_allclose(got, np.interp(x, xp, fp), rtol=0, atol=4e-16 * np.abs(fp).max())
    # a long table goes through jnp.interp: the same values
    xl = np.linspace(0.0, 10.0, 40)
    got = np.asarray(_interp_short(jnp.asarray(x), jnp.asarray(xl), jnp.asarray(np.sin(xl))))
    np.testing.assert_allclose(got, np.interp(x, xl, np.sin(xl)), rtol=0, atol=1e-15)


def test_a_burning_vehicle_reads_principal_moments_put_in_its_inertia_leaf():
    # a (3,) I_B_kg_m2 replaced into a BurningVehicle (a dispersion of principal moments) is
    # the diagonal tensor: I(t) = diag(I) + İ (t - t_ref), the closed form, symmetric
    veh = _vehicle(mdot_kg_s=-0.5, m_dry_kg=6.0, Idot_B_kg_m2_s=[-0.001, -0.02, -0.02])
    moments = np.array([0.2, 3.0, 3.5])
    got = np.asarray(replace(veh, "I_B_kg_m2", jnp.asarray(moments)).inertia(2.0))
    np.testing.assert_allclose(got, np.diag(moments + 2.0 * np.array([-0.001, -0.02, -0.02])),
                               rtol=1e-15, atol=0.0)
    aero = LinearPitchYaw(C_A=0.3, C_Na=10.0, C_ma=-5.0, C_mq=-100.0)
    model = flat_model(aero, vehicle=veh)
    x = State(r_I=jnp.array([10.0, -5.0, -1000.0]), v_B=jnp.array([300.0, 7.0, -12.0]),
              att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.array([3.0, -0.4, 0.7]))
    C = jnp.array([0.3, -0.2, 0.4, 0.01, -0.05, 0.03])
    f = jax.jit(lambda m: state_derivative(m, x, 2.0, C)[0])
    a = f(replace(model, "vehicle.I_B_kg_m2", jnp.asarray(moments)))
    b = f(replace(model, "vehicle.I_B_kg_m2", jnp.diag(jnp.asarray(moments))))
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-14, atol=1e-14)
