"""Reusable vehicles (``[vehicle] use = ...``) and the model registry of the case builders."""

from __future__ import annotations

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax.io import FT_M, SLUG_KG, CaseError, list_vehicles, parse_case
from sixdof_jax.io import builders

BASE = {
    "planet": {"model": "flat"},
    "initial": {"alt_m": 100.0, "v_NED_m_s": [10.0, 0.0, 0.0]},
    "integration": {"dt_s": 0.01, "n_steps": 10},
}


def _case(vehicle, **extra):
    return parse_case({**BASE, "vehicle": vehicle, **extra})


def test_shipped_vehicles_are_listed():
    assert {"nesc_cannonball", "nesc_brick", "anf", "siad", "siad_gcm2"} <= set(list_vehicles())


def test_use_takes_the_vehicle_file_in_si():
    v = _case({"use": "nesc_cannonball"}).model.vehicle
    # the NESC cannonball: 1 slug, 3.6 slug ft^2, 0.1963495 ft^2, 0.5 ft (NASA TM-2015-218675)
    assert float(v.m_kg) == SLUG_KG
    np.testing.assert_allclose(np.diag(np.asarray(v.inertia_tensor())), 3.6 * SLUG_KG * FT_M**2,
                               rtol=1e-15)
    assert float(v.S_m2) == pytest.approx(0.1963495 * FT_M**2, rel=1e-15)
    assert float(v.L_m) == pytest.approx(0.5 * FT_M, rel=1e-15)


def test_keys_beside_use_override_the_file():
    v = _case({"use": "nesc_cannonball", "m_slug": 2.0, "S_ft2": 1.0}).model.vehicle
    assert float(v.m_kg) == 2.0 * SLUG_KG and float(v.S_m2) == pytest.approx(FT_M**2)


def test_use_by_path_relative_to_the_case_file(tmp_path):
    (tmp_path / "my_vehicle.toml").write_text('m_kg = 3.0\nI_B_kg_m2 = [1, 2, 2]\nS_m2 = 0.5\n'
                                              'L_m = 0.2\n')
    c = tmp_path / "case.toml"
    c.write_text('[vehicle]\nuse = "my_vehicle.toml"\n[planet]\nmodel = "flat"\n[initial]\n'
                 'alt_m = 10.0\nv_NED_m_s = [1.0, 0, 0]\n[integration]\ndt_s = 0.1\n'
                 'n_steps = 2\n')
    from sixdof_jax.io import load_case

    assert float(load_case(c).model.vehicle.m_kg) == 3.0


@pytest.mark.parametrize("vehicle, msg", [
    ({"use": "nesc_canonball"}, r"\[vehicle\] use: 'nesc_canonball' is not a shipped vehicle "
                                r"\(did you mean 'nesc_cannonball'\?\)"),
    ({"use": "nowhere.toml"}, r"\[vehicle\] use: no vehicle file"),
    ({"use": "nesc_cannonball", "m_kg": 1.0}, r"give one of m_kg, m_slug, not several"),
    ({"use": "nesc_cannonball", "I_B_slug_ft2": [1.0, 1.0, 3.0]},
     r"vehicle from vehicles/nesc_cannonball\.toml\): \[vehicle\] I_B_slug_ft2: violates the "
     r"triangle inequality"),
])
def test_bad_use_is_a_case_error_naming_the_key(vehicle, msg):
    with pytest.raises(CaseError, match=msg):
        _case(vehicle)


def test_vehicle_errors_come_from_vehicle_create_named_by_the_given_key():
    # the same check, one implementation: Vehicle.create's message, the case file's key
    from sixdof_jax.core.vehicle import Vehicle, VehicleError

    with pytest.raises(VehicleError, match="I_B_kg_m2: must be symmetric") as e:
        Vehicle.create(m_kg=1.0, I_B_kg_m2=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], S_m2=1.0,
                       L_m=1.0)
    assert e.value.arg == "I_B_kg_m2"
    with pytest.raises(CaseError, match=r"\[vehicle\] I_B_slug_ft2: must be symmetric"):
        _case({"m_kg": 1.0, "I_B_slug_ft2": [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], "S_m2": 1.0,
               "L_m": 1.0})


def test_a_registered_model_is_one_entry():
    from sixdof_jax.env.wind import SteadyWind
    from sixdof_jax.io.reader import f64

    @builders.register("wind", "test_crosswind", keys=["east_m_s"])
    def _crosswind(t):
        return SteadyWind(v_NED_m_s=f64([0.0, t.number("east_m_s", required=True), 0.0]))

    try:
        c = _case({"use": "anf"}, wind={"model": "test_crosswind", "east_m_s": 4.0})
        np.testing.assert_array_equal(np.asarray(c.model.wind.v_NED_m_s), [0.0, 4.0, 0.0])
        with pytest.raises(CaseError, match=r"\[wind\] east: unknown key for wind model "
                                            r"'test_crosswind' \(did you mean 'east_m_s'\?\)"):
            _case({"use": "anf"}, wind={"model": "test_crosswind", "east": 4.0})
        assert "test_crosswind" in builders.registered("wind")
    finally:
        builders._REGISTRY["wind"].pop("test_crosswind")
