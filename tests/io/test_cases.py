"""Case files: loading, unit conversions, and every validation error naming its key.

Reference values: the exact unit definitions (1 ft = 0.3048 m, 1 slug = 14.593902937 kg), the
NESC check cases' own initial conditions (sim 04's first row: position, inertial velocity and
body rates at t = 0), and closed forms (3-2-1 Euler angles, ω_e × r).
"""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax.io import (
    FT_M,
    SLUG_KG,
    Case,
    CaseError,
    case_path,
    list_cases,
    load_case,
    parse_case,
)
from sixdof_jax.core.rotations import euler321_to_dcm
from sixdof_jax.core.state import R_IB
from sixdof_jax.env.kinematics import euler_rel
from sixdof_jax.env.wind import LinearShearWind, ProfileWind

DEG = math.pi / 180.0
OMEGA_E = 7.292115e-5
A_WGS84 = 6378137.0

BASE = {
    "name": "base",
    "vehicle": {"m_kg": 2.0, "I_B_kg_m2": [0.1, 0.2, 0.25], "S_m2": 0.01, "L_m": 0.1},
    "planet": {"model": "wgs84"},
    "atmosphere": {"model": "us76"},
    "wind": {"model": "none"},
    "aero": {"model": "drag", "C_D": 0.3},
    "initial": {"lat_deg": 10.0, "lon_deg": 20.0, "alt_m": 1000.0,
                "v_NED_m_s": [100.0, 0.0, 0.0]},
    "integration": {"dt_s": 0.01, "n_steps": 10},
}

_DELETE = object()


def make(changes=None, base=BASE) -> dict:
    """A copy of ``base`` with ``{"table.key": value}`` changes (``_DELETE`` removes)."""
    d = copy.deepcopy(base)
    for path, v in (changes or {}).items():
        *tables, key = path.split(".")
        t = d
        for name in tables:
            t = t.setdefault(name, {})
        if v is _DELETE:
            t.pop(key, None)
        else:
            t[key] = v
    return d


def parse(changes=None, base=BASE) -> Case:
    return parse_case(make(changes, base), name="t", source="t.toml")


def error(changes, base=BASE) -> str:
    with pytest.raises(CaseError) as e:
        parse(changes, base)
    return str(e.value)


# ---------------------------------------------------------------------------------------------
# shipped cases


def test_shipped_cases_listed_and_resolved():
    names = list_cases()
    assert {f"nesc_{i:02d}" for i in range(1, 11)} <= set(names)
    p = case_path("nesc_06")
    assert p.is_file() and p.name == "nesc_06.toml"
    assert case_path("nesc_06.toml") == p


def test_every_shipped_case_loads():
    for n in list_cases():
        c = load_case(n)
        assert c.name == n and c.n_steps > 0 and c.dt > 0 and c.path


def test_unknown_case_name_suggests():
    with pytest.raises(CaseError, match=r"did you mean 'nesc_06'"):
        case_path("nesc_6")


def test_load_case_by_path(tmp_path):
    src = case_path("nesc_01").read_text()
    p = tmp_path / "my_case.toml"
    p.write_text(src.replace('name = "nesc_01"\n', ""))
    c = load_case(p)
    assert c.name == "my_case"  # the file stem when the file has no name
    assert c.path == str(p)


def test_bad_toml_is_a_case_error(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[vehicle\nm_kg = 1\n")
    with pytest.raises(CaseError, match=r"broken\.toml: not valid TOML"):
        load_case(p)


def test_case_file_not_utf8_is_a_case_error(tmp_path):
    p = tmp_path / "latin.toml"
    p.write_bytes(case_path("nesc_01").read_bytes().replace(b"[vehicle]",
                                                            b"# \xe9t\xe9\n[vehicle]"))
    with pytest.raises(CaseError, match=r"^latin\.toml: not UTF-8 text \(byte offset \d+: "
                                        r"b'\\xe9'\); a case file is TOML, which is UTF-8$"):
        load_case(p)
    with pytest.raises(CaseError, match=r"is a directory"):
        load_case(tmp_path)
    p = tmp_path / "deep.toml"
    p.write_text("x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n")
    with pytest.raises(CaseError, match=r"^deep\.toml: arrays or inline tables nested too "
                                        r"deeply"):
        load_case(p)


def test_speed_bound_is_inclusive():
    parse({"initial.v_NED_m_s": [6.0e4, 8.0e4, 0.0]})  # |v| = 1e5 m/s exactly: accepted
    error({"initial.v_NED_m_s": [6.0e4, 8.0e4, 1.0]})  # 100000.000005 m/s: refused


def test_case_error_is_value_error():
    assert issubclass(CaseError, ValueError)


# ---------------------------------------------------------------------------------------------
# values and units


def test_nesc06_against_the_tm_initial_conditions():
    """Sim 04's first row: r_I = (20955646.3255, 0, 0) ft, v_I = (0, 1528.10982905, 0) ft/s."""
    c = load_case("nesc_06")
    veh, pl = c.model.vehicle, c.model.planet
    assert float(veh.m_kg) == SLUG_KG
    np.testing.assert_allclose(np.asarray(veh.inertia_tensor()),
                               np.diag([3.6 * SLUG_KG * FT_M**2] * 3), rtol=4e-16, atol=0)
    assert float(veh.S_m2) == pytest.approx(0.1963495 * FT_M**2, rel=1e-15)
    assert (float(pl.a_m), float(pl.mu_m3_s2), float(pl.omega_rad_s)) == (
        A_WGS84, 3.986004418e14, OMEGA_E)
    assert pl.gravity == "J2" and float(pl.J2) == 1.08262982e-3
    assert float(1.0 / pl.f) == pytest.approx(298.257223563, rel=1e-14)
    np.testing.assert_allclose(np.asarray(c.x0.r_I) / FT_M, [20955646.3255, 0, 0], atol=1e-4)
    v_I = np.asarray(R_IB(c.x0) @ c.x0.v_B) / FT_M
    np.testing.assert_allclose(v_I, [0.0, 1528.10982905, 0.0], atol=1e-8)
    assert (c.dt, c.n_steps, c.save_every, c.t_final, c.stop_alt_m) == (0.01, 3000, 10, 30.0,
                                                                         0.0)
    assert c.scheme == "standard" and c.model.rates == "air"


@pytest.mark.parametrize("name, omega_deg_s", [("nesc_09", [0.0, -0.00417807, 0.0]),
                                                ("nesc_10", [0.00417807413224, 0.0, 0.0])])
def test_cannonball_at_rest_relative_to_earth(name, omega_deg_s):
    """``omega_frame = "relative"`` with zero rates gives the TM's inertial rates (sim 04 row 0)."""
    c = load_case(name)
    np.testing.assert_allclose(np.degrees(np.asarray(c.x0.omega_B)), omega_deg_s, atol=1e-8)
    assert float(np.asarray(c.x0.r_I)[0]) == pytest.approx(A_WGS84, abs=1e-6)  # alt 0


def test_us_and_si_spellings_agree():
    us = parse({"vehicle": {"m_slug": 2.0, "I_B_slug_ft2": [1.0, 2.0, 2.5], "S_ft2": 0.5,
                            "L_ft": 1.5, "b_ft": 2.0, "c_ft": 0.5},
                "initial.alt_m": _DELETE, "initial.alt_ft": 1000.0, "initial.v_NED_m_s": _DELETE,
                "initial.v_NED_ft_s": [100.0, 10.0, -5.0],
                "planet.radius_ft": 20925646.325459316, "integration.stop_alt_ft": 10.0})
    si = parse({"vehicle": {"m_kg": 2.0 * SLUG_KG,
                            "I_B_kg_m2": [v * SLUG_KG * FT_M**2 for v in (1.0, 2.0, 2.5)],
                            "S_m2": 0.5 * FT_M**2, "L_m": 1.5 * FT_M, "b_m": 2.0 * FT_M,
                            "c_m": 0.5 * FT_M},
                "initial.alt_m": 1000.0 * FT_M,
                "initial.v_NED_m_s": [100.0 * FT_M, 10.0 * FT_M, -5.0 * FT_M],
                "planet.radius_m": A_WGS84, "integration.stop_alt_m": 10.0 * FT_M})
    for a, b in zip(_leaves(us), _leaves(si)):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(np.asarray(us.model.vehicle.L_axes_m),
                               np.array([2.0, 0.5, 2.0]) * FT_M, rtol=1e-15)
    assert us.stop_alt_m == pytest.approx(3.048, rel=1e-15)


def _leaves(case):
    import jax

    return [np.asarray(x) for x in jax.tree.leaves((case.model, case.x0))]


def test_speed_and_angles_equal_v_NED():
    V, gam, azi = 300.0, 30.0, 60.0
    a = parse({"initial.v_NED_m_s": _DELETE, "initial.speed_m_s": V,
               "initial.flight_path_deg": gam, "initial.azimuth_deg": azi})
    g, z = gam * DEG, azi * DEG
    b = parse({"initial.v_NED_m_s": [V * math.cos(g) * math.cos(z), V * math.cos(g) *
                                     math.sin(z), -V * math.sin(g)]})
    np.testing.assert_allclose(np.asarray(a.x0.v_B), np.asarray(b.x0.v_B), rtol=1e-13)


def test_euler_order_is_roll_pitch_yaw():
    """``euler_deg = [roll, pitch, yaw]``, the 3-2-1 sequence R_VB = R_z(ψ) R_y(θ) R_x(φ)."""
    a = parse({"initial.euler_deg": [10.0, 20.0, 30.0]})
    b = parse({"initial.roll_deg": 10.0, "initial.pitch_deg": 20.0, "initial.yaw_deg": 30.0})
    np.testing.assert_allclose(np.asarray(a.x0.att), np.asarray(b.x0.att), atol=1e-15)
    got = np.degrees(np.asarray(euler_rel(a.model.planet, a.x0, 0.0)))
    np.testing.assert_allclose(got, [10.0, 20.0, 30.0], atol=1e-12)
    # and the nose points where yaw 30, pitch 20 say, in NED
    R = np.asarray(euler321_to_dcm(10 * DEG, 20 * DEG, 30 * DEG))
    x_nose = R[:, 0]
    np.testing.assert_allclose(x_nose, [math.cos(20 * DEG) * math.cos(30 * DEG),
                                        math.cos(20 * DEG) * math.sin(30 * DEG),
                                        -math.sin(20 * DEG)], atol=1e-15)


def test_relative_rates_add_earth_rate():
    a = parse({"initial.omega_B_deg_s": [1.0, 2.0, 3.0], "initial.omega_frame": "relative"})
    b = parse({"initial.omega_B_deg_s": [1.0, 2.0, 3.0]})
    w_I = np.asarray(R_IB(a.x0) @ (a.x0.omega_B - b.x0.omega_B))
    np.testing.assert_allclose(w_I, [0.0, 0.0, OMEGA_E], rtol=1e-14, atol=1e-16)
    c = parse({"initial.omega_B_rad_s": [1.0 * DEG, 2.0 * DEG, 3.0 * DEG]})
    np.testing.assert_allclose(np.asarray(c.x0.omega_B), np.asarray(b.x0.omega_B), rtol=1e-15)


def test_flat_planet_north_east():
    c = parse({"planet": {"model": "flat", "g0_m_s2": 9.81},
               "initial": {"north_ft": 100.0, "east_m": 5.0, "alt_m": 20.0,
                           "v_NED_m_s": [1.0, 2.0, 3.0]}})
    np.testing.assert_allclose(np.asarray(c.x0.r_I), [100 * FT_M, 5.0, -20.0], rtol=1e-15)
    assert c.model.planet.is_flat and float(c.model.planet.g0_m_s2) == 9.81


def test_planet_models_and_defaults():
    s = parse({"planet": {"model": "sphere", "radius_m": 6371000.0}}).model.planet
    assert (s.gravity, float(s.f), float(s.omega_rad_s), float(s.a_m)) == ("point", 0.0, 0.0,
                                                                          6371000.0)
    s = parse({"planet": {"model": "sphere", "J2": 1e-3, "omega_rad_s": OMEGA_E}}).model.planet
    assert s.gravity == "J2" and float(s.omega_rad_s) == OMEGA_E
    p = parse({"planet": {"model": "pseudo_flat"}}).model.planet
    assert float(p.mu_m3_s2) == pytest.approx(9.80665 * 1e18, rel=1e-15)
    assert float(p.omega_rad_s) == 0.0


def test_atmosphere_and_wind_models():
    c = parse({"atmosphere": {"model": "constant", "p_Pa": 19870.0, "T_K": 294.2},
               "wind": {"model": "linear_shear", "v_NED_ft_s": [0.0, 70.0, 0.0],
                        "h_ref_ft": 30000.0, "dv_dh_NED_1_s": [0.0, 0.003, 0.0]}})
    atm, wind = c.model.atmosphere, c.model.wind
    assert atm.model == "constant" and float(atm.p0_Pa) == 19870.0 and float(atm.T0_K) == 294.2
    assert isinstance(wind, LinearShearWind) and float(wind.h_ref_m) == pytest.approx(9144.0)
    np.testing.assert_allclose(np.asarray(wind.v0_NED_m_s), [0, 70 * FT_M, 0], rtol=1e-15)
    c = parse({"wind": {"model": "profile", "h_m": [0.0, 1000.0, 5000.0],
                        "v_NED_m_s": [[0, 0, 0], [5, 1, 0], [10, 2, 0]]}})
    assert isinstance(c.model.wind, ProfileWind)
    assert np.asarray(c.model.wind.v_NED_m_s).shape == (3, 3)
    c = parse({"atmosphere": {"model": "exponential", "H_m": 8000.0}})
    assert float(c.model.atmosphere.H_m) == 8000.0


def test_aero_models_and_terms():
    from sixdof_jax import aero

    c = parse({"aero": {"terms": [{"model": "drag", "C_D": 0.1},
                                  {"model": "damping", "C_lp": -1.0, "C_mq": -2.0,
                                   "C_nr": -3.0}], "rates": "inertial"}})
    assert isinstance(c.model.aero, aero.Sum) and c.model.rates == "inertial"
    assert [type(t) for t in c.model.aero.terms] == [aero.DragCoefficient,
                                                     aero.DampingDerivatives]
    c = parse({"aero": {"model": "constant", "C_A": 0.5, "C_M": -0.1}})
    np.testing.assert_array_equal(np.asarray(c.model.aero.C), [0.5, 0, 0, 0, -0.1, 0])
    c = parse({"aero": {"model": "none"}})
    assert isinstance(c.model.aero, aero.NoAero)


def test_surrogate_with_param_override():
    from oracles.surrogates import SURROGATES

    default = SURROGATES["siad"].default_params()
    c = parse({"aero": {"model": "surrogate", "name": "siad", "params": {"C_mq": -0.5}}})
    assert c.model.aero.name == "siad"
    assert float(c.model.aero.params.C_mq) == -0.5
    assert float(c.model.aero.params.C_ma) == float(default.C_ma)
    n = np.asarray(SURROGATES["anf"].default_params().C_X0).shape[0]
    c = parse({"aero": {"model": "surrogate", "name": "anf", "params": {"C_X0": [0.5] * n}}})
    np.testing.assert_array_equal(np.asarray(c.model.aero.params.C_X0), [0.5] * n)


def test_t_final_sets_n_steps():
    c = parse({"integration": {"dt_s": 0.01, "t_final_s": 30.0, "save_every": 10}})
    assert (c.n_steps, c.t_final) == (3000, 30.0)
    c = parse({"integration": {"dt_s": 0.03, "t_final_s": 1.0, "save_every": 4}})
    assert c.n_steps == 36 and c.n_steps % 4 == 0  # ceil(33.3) = 34, up to a multiple of 4
    c = parse({"integration.stop_alt_m": "none"})
    assert c.stop_alt_m is None


# ---------------------------------------------------------------------------------------------
# validation: every error names its [table] key and says what is accepted


@pytest.mark.parametrize("changes, pattern", [
    # unknown keys and tables, with a suggestion
    ({"vehicle.m_kgg": 1.0}, r"\[vehicle\] m_kgg: unknown key \(did you mean 'm_kg'\?\)"),
    ({"vehicel": {}}, r"top level vehicel: unknown key \(did you mean 'vehicle'\?\)"),
    ({"initial.euler": [0, 0, 0]}, r"\[initial\] euler: unknown key \(did you mean "
                                   r"'euler_deg'\?\)"),
    ({"integration.dt": 0.1}, r"\[integration\] dt: unknown key \(did you mean 'dt_s'\?\)"),
    ({"atmosphere.p_Pa": 1e5}, r"\[atmosphere\] p_Pa: unknown key for atmosphere model "
                               r"'us76'.*accepted: model, gamma, R_J_kgK"),
    ({"planet.g0_m_s2": 9.8}, r"\[planet\] g0_m_s2: unknown key for planet model 'wgs84'"),
    ({"initial.north_m": 1.0}, r"\[initial\] north_m: unknown key"),
    # missing keys and tables
    ({"vehicle.m_kg": _DELETE}, r"\[vehicle\] m_kg \| m_slug: missing required mass"),
    ({"vehicle.I_B_kg_m2": _DELETE}, r"\[vehicle\] I_B_kg_m2 \| I_B_slug_ft2: missing"),
    ({"vehicle.S_m2": _DELETE}, r"\[vehicle\] S_m2 \| S_ft2: missing required reference area"),
    ({"initial.lat_deg": _DELETE}, r"\[initial\] lat_deg: missing required key"),
    ({"initial.alt_m": _DELETE}, r"\[initial\] alt_m \| alt_ft: missing required altitude"),
    ({"initial.v_NED_m_s": _DELETE}, r"\[initial\] v_NED_m_s \| v_NED_ft_s \| speed_m_s \| "
                                     r"speed_ft_s: missing required velocity"),
    ({"integration.dt_s": _DELETE}, r"\[integration\] dt_s: missing required key"),
    ({"integration.n_steps": _DELETE}, r"\[integration\] t_final_s \| n_steps: give exactly "
                                       r"one"),
    ({"aero.C_D": _DELETE}, r"\[aero\] C_D: missing required key"),
    ({"wind": {"model": "steady"}}, r"\[wind\] v_NED_m_s \| v_NED_ft_s: missing required "
                                    r"wind velocity"),
    ({"atmosphere": {"model": "constant", "T_K": 300.0}}, r"\[atmosphere\] p_Pa: missing"),
    # non-physical values
    ({"vehicle.m_kg": -1.0}, r"\[vehicle\] m_kg: must be > 0, got -1\.0"),
    ({"vehicle.m_kg": 0}, r"\[vehicle\] m_kg: must be > 0"),
    ({"vehicle.I_B_kg_m2": [0.1, -0.2, 0.25]}, r"\[vehicle\] I_B_kg_m2: must be positive "
                                               r"definite"),
    ({"vehicle.I_B_kg_m2": [[1, 2, 0], [2, 1, 0], [0, 0, 1]]},
     r"\[vehicle\] I_B_kg_m2: must be positive definite"),
    ({"vehicle.I_B_kg_m2": [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]},
     r"\[vehicle\] I_B_kg_m2: must be symmetric"),
    ({"vehicle.I_B_kg_m2": [0.1, 0.1, 0.5]}, r"\[vehicle\] I_B_kg_m2: .*triangle inequality"),
    ({"vehicle.S_m2": -0.01}, r"\[vehicle\] S_m2: must be > 0"),
    ({"integration.dt_s": 0.0}, r"\[integration\] dt_s: must be > 0, got 0\.0"),
    ({"integration.dt_s": -0.01}, r"\[integration\] dt_s: must be > 0"),
    ({"integration.dt_s": math.inf}, r"\[integration\] dt_s: must be finite, got inf"),
    ({"vehicle.m_kg": math.nan}, r"\[vehicle\] m_kg: must be finite"),
    ({"initial.v_NED_m_s": [1.0, math.nan, 0.0]}, r"\[initial\] v_NED_m_s: must be finite"),
    ({"initial.lat_deg": 95.0}, r"\[initial\] lat_deg: must be in \[-90\.0, 90\.0\]"),
    ({"initial.alt_m": -5.0}, r"\[initial\] alt_m: initial height -5\.0 m is below "
                              r"\[integration\] stop_alt"),
    ({"integration.save_every": 0}, r"\[integration\] save_every: must be a positive integer"),
    ({"integration.n_steps": 15, "integration.save_every": 10},
     r"\[integration\] n_steps: = 15 is not a multiple of save_every = 10"),
    ({"integration.n_steps": _DELETE, "integration.t_final_s": -1.0},
     r"\[integration\] t_final_s: must be > t0_s"),
    ({"planet": {"model": "wgs84", "flattening": 1.5}}, r"\[planet\] flattening: must be in"),
    ({"planet": {"model": "sphere", "mu_m3_s2": -1.0}}, r"\[planet\] mu_m3_s2: must be > 0"),
    ({"planet": {"model": "sphere", "J2": 1e-3, "gravity": "point"}},
     r"\[planet\] J2: .*ignored by gravity = 'point'"),
    ({"wind": {"model": "profile", "h_m": [0.0, 0.0], "v_NED_m_s": [[0, 0, 0], [0, 0, 0]]}},
     r"\[wind\] h_m: must be strictly increasing"),
    ({"wind": {"model": "profile", "h_m": [0.0, 1.0], "v_NED_m_s": [[0, 0, 0]]}},
     r"\[wind\] v_NED_m_s: must be a 2x3 array, got shape \(1, 3\)"),
    # bad model names, with the accepted values
    ({"planet.model": "wgs-84"}, r"\[planet\] model: 'wgs-84' is not one of 'wgs84', "
                                 r"'sphere', 'flat', 'pseudo_flat' \(did you mean 'wgs84'\?\)"),
    ({"atmosphere.model": "US76"}, r"\[atmosphere\] model: 'US76' is not one of 'us76', "
                                   r"'constant', 'exponential', 'table' \(did you mean "
                                   r"'us76'\?\)"),
    ({"wind.model": "shear"}, r"\[wind\] model: 'shear' is not one of 'none', 'steady', "
                              r"'linear_shear', 'profile'"),
    ({"aero.model": "drags"}, r"\[aero\] model: 'drags' is not one of .*'drag'.* \(did you "
                              r"mean 'drag'\?\)"),
    ({"aero.rates": "body"}, r"\[aero\] rates: 'body' is not one of 'air', 'inertial'"),
    ({"aero": {"model": "surrogate", "name": "anff"}}, r"\[aero\] name: 'anff' is not one of "
                                                       r"'anf', 'siad' \(did you mean 'anf'\?\)"),
    ({"aero": {"model": "surrogate", "name": "siad", "params": {"C_mqq": 1.0}}},
     r"\[aero\.params\] C_mqq: unknown key for surrogate 'siad' \(did you mean 'C_mq'\?\)"),
    ({"aero": {"model": "surrogate", "name": "anf", "params": {"C_X0": [1.0, 2.0]}}},
     r"\[aero\.params\] C_X0: must be an array of \d+, got shape \(2,\)"),
    ({"aero": {"terms": [{"model": "drag", "C_D": 0.1}, {"model": "dampin"}]}},
     r"\[aero\.terms\.1\] model: 'dampin' is not one of .* \(did you mean 'damping'\?\)"),
    ({"aero": {"terms": [{"C_D": 0.1}]}}, r"\[aero\.terms\.0\] model: missing required key"),
    ({"integration.scheme": "rk4"}, r"\[integration\] scheme: 'rk4' is not one of 'frozen', "
                                    r"'standard'"),
    ({"integration.attitude": "quat"}, r"\[integration\] attitude: 'quat' is not one of "
                                       r"'quaternion', 'euler'"),
    ({"initial.omega_frame": "body"}, r"\[initial\] omega_frame: 'body' is not one of "
                                      r"'inertial', 'relative'"),
    ({"integration.stop_alt_m": "never"}, r"\[integration\] stop_alt_m: must be a height or "
                                          r"\"none\""),
    # wrong types and shapes
    ({"vehicle.m_kg": "1.0"}, r"\[vehicle\] m_kg: must be a number, got a string '1\.0'"),
    ({"vehicle.m_kg": True}, r"\[vehicle\] m_kg: must be a number, got a boolean"),
    ({"vehicle.I_B_kg_m2": [0.1, 0.2]}, r"\[vehicle\] I_B_kg_m2: must be an array of 3 or a "
                                        r"3x3 array, got shape \(2,\)"),
    ({"vehicle.I_B_kg_m2": [0.1, "a", 0.2]}, r"\[vehicle\] I_B_kg_m2: must be .* of numbers, "
                                             r"got a string 'a'"),
    ({"vehicle.I_B_kg_m2": 0.1}, r"\[vehicle\] I_B_kg_m2: must be an array of 3 or a 3x3 "
                                 r"array, got a number"),
    ({"initial.v_NED_m_s": [1.0, 2.0]}, r"\[initial\] v_NED_m_s: must be an array of 3"),
    ({"integration.n_steps": 10.5}, r"\[integration\] n_steps: must be an integer, got a number"),
    ({"planet.model": 3}, r"\[planet\] model: must be one of 'wgs84'"),
    ({"planet": "wgs84"}, r"\[planet\] must be a table, got a string"),
    # one spelling only
    ({"vehicle.m_slug": 1.0}, r"\[vehicle\]: give one of m_kg, m_slug, not several"),
    ({"initial.speed_m_s": 10.0}, r"\[initial\] v_NED_m_s: give the velocity either as v_NED "
                                  r"or as speed"),
    ({"initial.euler_deg": [0, 0, 0], "initial.yaw_deg": 5.0},
     r"\[initial\] euler_deg: give euler_deg = \[roll, pitch, yaw\] or yaw_deg, not both"),
    ({"initial.euler_deg": [0, 95, 0]}, r"\[initial\] euler_deg: pitch must be within"),
    # absurd magnitudes (docs/cases.md, input errors)
    ({"initial.v_NED_m_s": [1e308, 1e308, 0.0]},
     r"\[initial\] v_NED_m_s: speed 1\.41421e\+308 m/s is more than 100000 m/s"),
    ({"initial.v_NED_m_s": _DELETE, "initial.speed_m_s": 2e5},
     r"\[initial\] speed_m_s: speed 200000 m/s is more than 100000 m/s"),
    ({"integration.n_steps": 2**31}, r"\[integration\] n_steps: must be an integer in "
                                     r"\[1, 2147483647\]"),
    ({"integration.n_steps": _DELETE, "integration.t_final_s": 1e300},
     r"\[integration\] t_final_s: .* steps; at most 2147483647"),
    # an integer TOML cannot hold (tomllib reads any): not a float's overflow, not a traceback
    ({"initial.alt_m": 10**400}, r"\[initial\] alt_m: must be a number, got an integer of "
                                 r"about 400 digits \(TOML's integers are 64-bit\)"),
    ({"integration.save_every": 2**63}, r"\[integration\] save_every: must be a 64-bit "
                                        r"integer, got an integer of about 19 digits"),
    ({"initial.v_NED_m_s": [0, 10**5000, 0]}, r"\[initial\] v_NED_m_s: must be an array of 3 "
                                              r"of numbers, got an integer of about 5000 digits"),
])
def test_validation_error_names_key(changes, pattern):
    msg = error(changes)
    assert msg.startswith("t.toml: ")
    assert __import__("re").search(pattern, msg), msg


def test_missing_table():
    with pytest.raises(CaseError, match=r"t\.toml: missing required table \[integration\]"):
        parse({"integration": _DELETE})


def test_flat_planet_rejects_latitude():
    msg = error({"planet": {"model": "flat"}})
    assert "[initial] lat_deg: unknown key on a flat planet" in msg


def test_no_code_execution_in_case_files(tmp_path):
    """TOML is data: a string that looks like Python stays a string and is rejected as one."""
    p = tmp_path / "evil.toml"
    p.write_text(case_path("nesc_01").read_text().replace(
        'use = "nesc_cannonball"',
        'use = "nesc_cannonball"\nm_slug = "__import__(\'os\').system(\'echo hacked\')"'))
    with pytest.raises(CaseError, match=r"\[vehicle\] m_slug: must be a number, got a string"):
        load_case(p)


def test_every_shipped_nesc_file_is_strictly_valid_toml():
    for i in range(1, 11):
        with open(case_path(f"nesc_{i:02d}"), "rb") as fh:
            data = tomllib.load(fh)
        assert data["name"] == f"nesc_{i:02d}" and data["description"].startswith(
            f"NESC check case {i}:")
