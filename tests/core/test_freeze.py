"""What a frozen RK4 step holds: ``freeze = "coefficients" | "loads"`` (and the case-file key).

Reference: with zero body rate, uniform gravity and a body-axis force that is constant over the
step, ``v̇_B = F/m + R_BI g`` is constant, so one RK4 step is exact: ``v = v0 + (F/m + g_B) Δt``.
Holding the loads makes the aero force exactly that constant (F at X(t_n)); holding the
coefficients lets it follow Q(t) over the stages.
"""

import tomllib

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
import jax

from tests.helpers import flat_model

from sixdof_jax.aero import BodyCoefficients
from sixdof_jax.core.rk4 import rk4_step
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.core.airdata import air_data
from sixdof_jax.io import CaseError, parse_case
from sixdof_jax.io.case import case_path

C = np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.0])  # pure axial force: a strong drag, Q changes


def test_loads_are_held_exactly_and_coefficients_follow_Q():
    model = flat_model(BodyCoefficients(C=C))
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[300.0, 0, 0],
                       euler=[0, 0, 0], omega_B=[0, 0, 0])
    dt = 0.05
    step = jax.jit(lambda x, f: rk4_step(model, x, 0.0, dt, freeze=f)[0], static_argnums=1)
    veh = model.vehicle
    Q0 = float(air_data(model, x0, 0.0, model.rates).fc.Q)
    F = -Q0 * float(veh.S_m2) * C[0]
    v_exact = np.array([300.0 + F / float(veh.m_kg) * dt, 0.0, 9.80665 * dt])
    x_loads = step(x0, "loads")
    x_coef = step(x0, "coefficients")
    np.testing.assert_allclose(x_loads.v_B, v_exact, rtol=1e-14, atol=1e-13)
    # holding the coefficients, the drag falls with Q during the step: less deceleration
    assert float(x_coef.v_B[0]) - float(x_loads.v_B[0]) > 1e-3
    with pytest.raises(ValueError, match="freeze='both' is not one of"):
        rk4_step(model, x0, 0.0, dt, freeze="both")


def test_case_file_key():
    with open(case_path("anf_drop"), "rb") as fh:
        data = tomllib.load(fh)
    assert parse_case(data).freeze == "coefficients"
    data["integration"]["freeze"] = "loads"
    assert parse_case(data).freeze == "loads"
    data["integration"]["freeze"] = "stages"
    with pytest.raises(CaseError, match="freeze"):
        parse_case(data)
