"""Thrust files and the [thrust] table (sixdof_jax/io/thrust.py): what is read, what is refused.

Every bad file gets one line naming the file, the row and the column.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.core.propulsion import PropelledVehicle, ThrustCurve, ThrustTable
from sixdof_jax.io import CaseError
from sixdof_jax.io.thrust import list_thrust_curves, parse_thrust_csv, read_thrust_csv

G0 = 9.80665


def _case(tmp_path, csv, thrust=None, vehicle=None):
    (tmp_path / "m.csv").write_text(csv)
    return {
        "vehicle": {"m_kg": 10.0, "I_B_kg_m2": [0.1, 2.0, 2.0], "S_m2": 0.01, "L_m": 0.1,
                    **(vehicle or {})},
        "planet": {"model": "flat"},
        "thrust": {"file": "m.csv", **(thrust if thrust is not None else {"Isp_s": 200.0})},
        "initial": {"alt_m": 0.0, "v_NED_m_s": [10.0, 0.0, 0.0]},
        "integration": {"dt_s": 0.01, "n_steps": 10},
    }


def _parse(tmp_path, *a, **k):
    return sj.parse_case(_case(tmp_path, *a, **k), path=str(tmp_path / "case.toml"),
                         source="case.toml")


def test_time_curve_with_isp_and_the_case_keys(tmp_path):
    csv = "# a comment\nt_s, thrust_N\n0.0, 100\n\n1.0, 300\n2.5, 0\n"
    c = _parse(tmp_path, csv, thrust={"Isp_s": 250.0, "A_e_m2": 0.002, "p_e_Pa": 50000.0,
                                      "direction_B": [2.0, 0.0, 0.0],
                                      "r_B_m": [-0.5, 0.0, 0.01], "t_ignition_s": 1.5},
               vehicle={"I_dry_B_kg_m2": [0.08, 1.5, 1.5]})
    veh = c.model.vehicle
    assert isinstance(veh, PropelledVehicle) and isinstance(veh.thrust, ThrustCurve)
    th = veh.thrust
    np.testing.assert_array_equal(np.asarray(th.t_s), [0.0, 1.0, 2.5])
    np.testing.assert_allclose(np.asarray(th.mdot_kg_s), np.array([100, 300, 0]) / (G0 * 250))
    np.testing.assert_array_equal(np.asarray(th.e_B), [1.0, 0.0, 0.0])  # normalized
    assert float(th.t_ign_s) == 1.5 and float(th.A_e_m2) == 0.002
    total = (0.5 * 400 + 1.5 * 150) / (G0 * 250)  # trapezoids of F, / (g0 Isp)
    assert float(veh.m_dry_kg) == pytest.approx(10.0 - total, rel=1e-14)
    np.testing.assert_array_equal(np.asarray(veh.I_dry_B_kg_m2), np.diag([0.08, 1.5, 1.5]))
    assert float(veh.mass(1.0)) == 10.0  # before ignition


def test_tabulated_mass_flow_and_exit_pressure_columns(tmp_path):
    csv = "t_s,thrust_N,mdot_kg_s,p_e_Pa\n0,10,0.01,9e4\n1,20,0.02,8e4\n"
    c = _parse(tmp_path, csv, thrust={"A_e_m2": 1e-3}, vehicle={"m_dry_kg": 9.985})
    th = c.model.vehicle.thrust
    np.testing.assert_array_equal(np.asarray(th.mdot_kg_s), [0.01, 0.02])
    np.testing.assert_array_equal(np.asarray(th.p_e_Pa), [9e4, 8e4])
    air = type("A", (), {"p": 1e5})()
    ad = type("AD", (), {"air": air})()
    assert float(th.force(0.5, ad)) == pytest.approx(15.0 + 1e-3 * (8.5e4 - 1e5))


def test_mach_altitude_table_in_long_format_any_row_order(tmp_path):
    rows = [(m, h, 1000 + 100 * m + 0.01 * h) for m in (0.5, 1.0, 2.0) for h in (0.0, 1e4)]
    rng = np.random.default_rng(0)
    body = "".join(f"{m},{h},{F}\n" for m, h, F in (rows[i] for i in rng.permutation(6)))
    c = _parse(tmp_path, "mach,alt_m,thrust_N\n" + body, thrust={"mdot_kg_s": 0.5},
               vehicle={"m_dry_kg": 8.0})
    tab = c.model.vehicle.thrust
    assert isinstance(tab, ThrustTable)
    np.testing.assert_array_equal(np.asarray(tab.mach), [0.5, 1.0, 2.0])
    np.testing.assert_array_equal(np.asarray(tab.alt_m), [0.0, 1e4])
    F = np.array([[1000 + 100 * m + 0.01 * h for h in (0.0, 1e4)] for m in (0.5, 1.0, 2.0)])
    np.testing.assert_array_equal(np.asarray(tab.F_N), F)
    assert float(c.model.vehicle.mass(2.0)) == 9.0


def test_the_shipped_sounding_rocket_case_and_curve():
    assert "sounding_rocket" in list_thrust_curves()
    assert "sounding_rocket" in sj.list_cases()
    c = sj.load_case("sounding_rocket")
    veh = c.model.vehicle
    assert isinstance(veh, PropelledVehicle)
    # Isp 230 s over the curve's 29422.5 N s: the propellant, and the mass at the run's start
    # (0.3 s after ignition: 0.05 s ramp to 8500 N, then 8500 -> 8300 N by 0.2 s, ...)
    prop = 29422.5 / (G0 * 230.0)
    assert float(veh.m_kg - veh.m_dry_kg) == pytest.approx(prop, rel=1e-12)
    burnt = (0.5 * 0.05 * 8500 + 0.15 * 8400 + 0.1 * (8300 + 8300 - 300 * 0.1 / 0.8) / 2)
    assert float(veh.mass(0.0)) == pytest.approx(40.0 - burnt / (G0 * 230.0), rel=1e-12)
    assert c.model.aero.C_l_delta is not None and float(c.model.aero.delta_f) == \
        pytest.approx(math.radians(0.3))


BAD = [  # (file text, what the message must hold)
    ("t_s,thrust_N\n0,1\n-0.1,2\n", ["row 2 (line 3)", "column t_s", "-0.1", "negative"]),
    ("t_s,thrust_N\n0,1\n1,2\n1,3\n", ["row 3 (line 4)", "column t_s", "1.0 is not after",
                                      "increase strictly"]),
    ("t_s,thrust_N\n0,1\n1,-2\n", ["row 2 (line 3)", "column thrust_N", "negative"]),
    ("t_s,thrust_N\n0,1\n1,abc\n", ["row 2 (line 3)", "column thrust_N", "'abc'",
                                    "not a number"]),
    ("t_s,thrust_N\n0,1\n1,\n", ["row 2 (line 3)", "column thrust_N", "blank"]),
    ("t_s,thrust_N\n0,1\n1,nan\n", ["row 2 (line 3)", "column thrust_N", "finite"]),
    ("t_s,thrust_N\n0,1\n1,2,3\n", ["row 2 (line 3)", "3 cells"]),
    ("t_s,thrust_N\n0,1\n", ["1 data row", "at least 2"]),
    ("t_s,thrust_n\n0,1\n1,2\n", ["line 1, column 2", "'thrust_n'", "did you mean"]),
    ("t_s\n0\n1\n", ["line 1", "missing column(s) thrust_N"]),
    ("t_s,mach,thrust_N\n0,1,2\n", ["line 1", "not both"]),
    ("t_s,thrust_N,t_s\n0,1,0\n", ["line 1", "'t_s' appears more than once"]),
    ("mach,thrust_N\n1,5\n1,6\n", ["column mach", "at least 2 breakpoints"]),
    ("mach,alt_m,thrust_N\n1,0,5\n2,0,5\n1,10,5\n1,0,7\n", [
        "row 4 (line 5)", "column mach / alt_m", "mach = 1.0, alt_m = 0.0 is given twice",
        "first in row 1"]),
    ("mach,alt_m,thrust_N\n1,0,5\n2,0,5\n1,10,5\n", [
        "column thrust_N", "no row for mach = 2.0, alt_m = 10.0"]),
    ("mach,thrust_N\n-1,5\n1,6\n", ["row 1 (line 2)", "column mach", "negative"]),
    ("", ["no header line"]),
]


@pytest.mark.parametrize("text, want", BAD)
def test_bad_files_get_one_line_naming_file_row_and_column(tmp_path, text, want):
    p = tmp_path / "bad_motor.csv"
    p.write_text(text)
    with pytest.raises(CaseError) as e:
        read_thrust_csv(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(p)), msg
    for w in want:
        assert w in msg, (w, msg)


def test_unreadable_and_binary_files(tmp_path):
    with pytest.raises(CaseError, match="cannot read"):
        read_thrust_csv(tmp_path / "nope.csv")
    (tmp_path / "b.csv").write_bytes(b"t_s,thrust_N\n\xff\xfe\n")
    with pytest.raises(CaseError, match="not UTF-8"):
        read_thrust_csv(tmp_path / "b.csv")
    with pytest.raises(CaseError, match=r"x.csv, row 1 \(line 2\), column thrust_N: .* is not a "
                                        r"number"):
        parse_thrust_csv("t_s,thrust_N\n0,\x00\n", source="x.csv")


CASE_BAD = [  # (csv, [thrust], [vehicle] extra, the message must hold)
    ("t_s,thrust_N\n0,1\n1,1\n", {}, {}, ["[thrust] Isp_s", "neither is given"]),
    ("t_s,thrust_N,mdot_kg_s\n0,1,0.1\n1,1,0.1\n", {"Isp_s": 200.0}, {},
     ["[thrust] Isp_s", "not both"]),
    ("t_s,thrust_N\n0,1\n1,1\n", {"Isp_s": 200.0, "mdot_kg_s": 1.0}, {},
     ["[thrust] mdot_kg_s", "Mach/altitude table"]),
    ("mach,thrust_N\n0,1\n1,1\n", {"Isp_s": 200.0}, {"m_dry_kg": 9.0},
     ["[thrust] Isp_s", "constant mdot_kg_s"]),
    ("mach,thrust_N\n0,1\n1,1\n", {"mdot_kg_s": 1.0}, {},
     ["[vehicle] m_dry_kg | m_dry_slug", "until the dry mass"]),
    ("mach,thrust_N\n0,1\n1,1\n", {}, {"m_dry_kg": 9.0}, ["[thrust] mdot_kg_s",
                                                          "missing required key"]),
    ("t_s,thrust_N\n0,1000\n1,1000\n", {"Isp_s": 200.0}, {"m_dry_kg": 9.0},
     ["[vehicle] m_dry_kg", "burns only 0.509", "never at the dry mass"]),
    ("t_s,thrust_N\n0,1e6\n1,1e6\n", {"Isp_s": 200.0}, {},
     ["[vehicle] m_kg", "must exceed it"]),
    ("t_s,thrust_N\n0,1\n1,1\n", {"Isp_s": 200.0}, {"mdot_kg_s": -1.0},
     ["[vehicle] mdot_kg_s", "not with a [thrust] table"]),
    ("t_s,thrust_N\n0,1\n1,1\n", {"Isp_s": 200.0, "direction_B": [0, 0, 0]}, {},
     ["[thrust] direction_B", "non-zero"]),
    ("t_s,thrust_N\n0,1\n1,1\n", {"Isp_s": 200.0, "isp_s": 1.0}, {},
     ["[thrust] isp_s", "unknown key", "did you mean 'Isp_s'"]),
    ("t_s,thrust_N,p_e_Pa\n0,1,1\n1,1,1\n", {"Isp_s": 200.0, "p_e_Pa": 1.0}, {},
     ["[thrust] p_e_Pa", "given twice"]),
    ("t_s,thrust_N\n0,1\n1,1\n", {"Isp_s": 200.0}, {"I_dry_B_kg_m2": [1.0, 1.0, 5.0]},
     ["[vehicle] I_dry_B_kg_m2", "triangle inequality"]),
]


@pytest.mark.parametrize("csv, thrust, vehicle, want", CASE_BAD)
def test_bad_thrust_tables_name_table_and_key(tmp_path, csv, thrust, vehicle, want):
    with pytest.raises(CaseError) as e:
        _parse(tmp_path, csv, thrust=thrust, vehicle=vehicle)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("case.toml"), msg
    for w in want:
        assert w in msg, (w, msg)


def test_file_not_found_and_shipped_name_hint(tmp_path):
    case = _case(tmp_path, "t_s,thrust_N\n0,1\n1,1\n")
    case["thrust"]["file"] = "other.csv"
    with pytest.raises(CaseError, match=r"\[thrust\] file: no thrust file"):
        sj.parse_case(case, path=str(tmp_path / "case.toml"))
    case["thrust"]["file"] = "sounding_rockett"
    with pytest.raises(CaseError, match="did you mean 'sounding_rocket'"):
        sj.parse_case(case)
