"""The pieces of the propagator's fast path, each against an independent reference.

* ``Vehicle.mass_structure`` / ``Vehicle.specialized``: what a propagator may assume of the
  mass properties, and a specialized vehicle's equations of motion against the general ones;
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
from sixdof_jax.core.model import Model
from sixdof_jax.core.state import State
from sixdof_jax.core.vehicle import Vehicle

from tests.helpers import LinearPitchYaw, flat_model


def _vehicle(**kw):
    base = dict(m_kg=10.0, I_B_kg_m2=[0.1, 2.0, 2.0], S_m2=0.01, L_m=0.1)
    return Vehicle.create(**{**base, **kw})


def test_mass_structure_reads_the_values():
    assert _vehicle().mass_structure() == "constant-diagonal"
    tensor = [[0.1, 0.0, 0.01], [0.0, 2.0, 0.0], [0.01, 0.0, 2.0]]
    assert _vehicle(I_B_kg_m2=tensor).mass_structure() == "constant"
    assert _vehicle(mdot_kg_s=-0.5, m_dry_kg=6.0).mass_structure() == "general"
    # a batch of vehicles: general as soon as one member burns
    v = _vehicle()
    batch = jax.tree.map(lambda a: jnp.stack([a, a]), v)
    assert batch.mass_structure() == "constant-diagonal"
    burning = replace(batch, "mdot_kg_s", jnp.array([0.0, -0.1]))
    assert burning.mass_structure() == "general"
    # a traced mass rate cannot be read: general (a traced mass does not matter)
    seen = []
    jax.jit(lambda m: seen.append(Vehicle(m_kg=v.m_kg, I_B_kg_m2=v.I_B_kg_m2, S_m2=v.S_m2,
                                          L_m=v.L_m, mdot_kg_s=m).mass_structure()) or m)(0.0)
    jax.jit(lambda m: seen.append(Vehicle(m_kg=m, I_B_kg_m2=v.I_B_kg_m2, S_m2=v.S_m2,
                                          L_m=v.L_m).mass_structure()) or m)(1.0)
    assert seen == ["general", "constant-diagonal"]


def test_specialized_vehicle_has_the_same_mass_properties_and_rejects_a_bad_structure():
    tensor = [[0.1, 0.0, 0.01], [0.0, 2.0, 0.0], [0.01, 0.0, 2.0]]
    for v, how in ((_vehicle(), "constant-diagonal"), (_vehicle(I_B_kg_m2=tensor), "constant")):
        s = v.specialized(how)
        assert s.constant_mass and not v.constant_mass
        assert float(s.mass(7.0)) == float(v.mass(7.0)) == 10.0
        I = np.asarray(s.inertia(7.0))
        full = np.diag(I) if I.shape == (3,) else I
        np.testing.assert_array_equal(full, np.asarray(v.inertia(7.0)))
        assert float(s.mass_rate(7.0)) == 0.0
    assert _vehicle().specialized("general") is not None
    with pytest.raises(ValueError, match="structure='diag' is not one of"):
        _vehicle().specialized("diag")


@pytest.mark.parametrize("tensor", [False, True])
def test_specialized_equations_of_motion_equal_the_general_ones(tensor):
    I = [[0.1, 0.0, 0.01], [0.0, 2.0, 0.0], [0.01, 0.0, 2.0]] if tensor else [0.1, 2.0, 2.0]
    veh = _vehicle(I_B_kg_m2=I)
    aero = LinearPitchYaw(C_A=0.3, C_Na=10.0, C_ma=-5.0, C_mq=-100.0)
    general = flat_model(aero, vehicle=veh)
    how = veh.mass_structure()
    special = Model(vehicle=veh.specialized(how), planet=general.planet,
                    atmosphere=general.atmosphere, wind=general.wind, aero=aero,
                    rates=general.rates)
    q = np.array([0.9, 0.1, -0.3, 0.2])
    x = State(r_I=jnp.array([10.0, -5.0, -1000.0]), v_B=jnp.array([300.0, 7.0, -12.0]),
              att=jnp.asarray(q / np.linalg.norm(q)), omega_B=jnp.array([3.0, -0.4, 0.7]))
    C = jnp.array([0.3, -0.2, 0.4, 0.01, -0.05, 0.03])
    f = jax.jit(lambda m: state_derivative(m, x, 2.0, C)[0])
    for a, b in zip(jax.tree.leaves(f(general)), jax.tree.leaves(f(special))):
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
