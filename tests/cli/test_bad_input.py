"""Bad input to the command line: a one-line error and exit 2, never a traceback.

Each case file is the shipped ``anf_drop`` case cut to 4 steps with one thing broken: bytes
that are not UTF-8, a directory, absurd speeds and step counts, a huge number in each numeric
key; and the range CSV of ``sixdof reconstruct``. A run whose state is absurd (the speed bound
lifted) still writes its outputs and ends with a one-line error.
"""

from __future__ import annotations

import json
import math
import re

import pytest

import sixdof_jax  # noqa: F401
from sixdof_jax.cli import main
from sixdof_jax.io import builders
from sixdof_jax.io.case import case_path

BASE = case_path("anf_drop").read_text().replace("n_steps = 200", "n_steps = 4")


def _set(text: str, key: str, value: str) -> str:
    """``text`` with the value of ``key`` (a line ``key = ...``) replaced by ``value``."""
    out, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
    assert n == 1, key
    return out


def _run(capsys, tmp_path, case, *extra):
    rc = main(["run", str(case), "--out", str(tmp_path / "out"), "--no-cache", *extra])
    return rc, capsys.readouterr().err


def _one_line_error(err: str, *words) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sixdof: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize("what, data", [
    ("latin-1", BASE.replace("ANF ballistic", "ANF b\u00e9listic").encode("latin-1")),
    ("binary", bytes(range(256)) * 4),
], ids=["latin-1", "binary"])
def test_case_file_not_utf8(capsys, tmp_path, what, data):
    p = tmp_path / "case.toml"
    p.write_bytes(data)
    rc, err = _run(capsys, tmp_path, p)
    assert rc == 2
    _one_line_error(err, "case.toml", "not UTF-8")
    assert not (tmp_path / "out").exists()


def test_empty_file_and_directory(capsys, tmp_path):
    (tmp_path / "empty.toml").write_text("")
    rc, err = _run(capsys, tmp_path, tmp_path / "empty.toml")
    assert rc == 2
    _one_line_error(err, "empty.toml", "missing required table [vehicle]")
    (tmp_path / "adir.toml").mkdir()
    rc, err = _run(capsys, tmp_path, tmp_path / "adir.toml")
    assert rc == 2
    _one_line_error(err, "adir.toml", "is a directory")


@pytest.mark.parametrize("key, value, words", [
    ("v_NED_m_s", "[1e308, 1e308, 0]", ["[initial] v_NED_m_s", "100000 m/s"]),
    ("v_NED_m_s", "[1.0e5, 1.0e3, 0]", ["[initial] v_NED_m_s", "100005 m/s"]),
    ("n_steps", "9223372036854775807", ["[integration] n_steps", "32-bit"]),
    ("n_steps", "2147483648", ["[integration] n_steps", "2147483647"]),
])
def test_absurd_speeds_and_step_counts(capsys, tmp_path, key, value, words):
    p = tmp_path / "case.toml"
    p.write_text(_set(BASE, key, value))
    rc, err = _run(capsys, tmp_path, p)
    assert rc == 2
    _one_line_error(err, "case.toml", *words)


def test_speed_as_magnitude_and_final_time_bounded(capsys, tmp_path):
    text = BASE.replace("v_NED_m_s = [680.587976052178, 0.0, 0.0]", "speed_ft_s = 1e6")
    (tmp_path / "a.toml").write_text(text)
    rc, err = _run(capsys, tmp_path, tmp_path / "a.toml")
    assert rc == 2
    _one_line_error(err, "[initial] speed_ft_s", f"{1e6 * 0.3048:g} m/s")
    (tmp_path / "b.toml").write_text(BASE.replace("n_steps = 4", "t_final_s = 1e300"))
    rc, err = _run(capsys, tmp_path, tmp_path / "b.toml")
    assert rc == 2
    _one_line_error(err, "[integration] t_final_s", "32-bit")


def test_trajectory_that_cannot_fit_in_memory_is_refused_before_compiling(
        capsys, tmp_path, monkeypatch):
    from sixdof_jax.core import memory

    monkeypatch.setattr(memory, "available_bytes", lambda: 8 * 10**9)
    (tmp_path / "case.toml").write_text(_set(BASE, "n_steps", "2000000000"))
    rc, err = _run(capsys, tmp_path, tmp_path / "case.toml")
    assert rc == 2
    # 2e9 + 1 samples of 165 bytes (13 doubles of state, t, 6 coefficients, status, flag)
    _one_line_error(err, "[integration] n_steps", "330 GB", "8 GB", "save_every")


@pytest.mark.parametrize("key, value, words", [
    ("alt_m", "1" + "0" * 400, ["[initial] alt_m", "about 400 digits"]),
    ("n_steps", "1" + "0" * 400, ["[integration] n_steps", "64-bit integer"]),
    ("euler_deg", "[0, 1" + "0" * 400 + ", 0]", ["[initial] euler_deg", "about 400 digits"]),
    ("euler_deg", "[" * 5000 + "]" * 5000, ["nested too deeply"]),
], ids=["int-in-float-key", "int-in-int-key", "int-in-array", "deep-array"])
def test_numbers_and_nesting_tomllib_reads_but_a_case_cannot_hold(capsys, tmp_path, key, value,
                                                                   words):
    (tmp_path / "case.toml").write_text(_set(BASE, key, value))
    rc, err = _run(capsys, tmp_path, tmp_path / "case.toml")
    assert rc == 2
    _one_line_error(err, "case.toml", *words)


#: every numeric key of the case (and the vehicle's, given beside ``use``) set to 1e300
HUGE_KEYS = ["p_Pa", "T_K", "north_m", "east_m", "alt_m", "dt_s", "m_kg", "S_m2", "L_m",
             "omega_B_deg_s", "euler_deg", "save_every"]


@pytest.mark.parametrize("key", HUGE_KEYS)
def test_a_huge_number_in_each_numeric_key(capsys, tmp_path, key):
    text = BASE
    arrays = {"omega_B_deg_s": "[1e300, 0, 0]", "euler_deg": "[0, 1e300, 0]"}
    if key in ("m_kg", "S_m2", "L_m"):
        text = text.replace('use = "anf"', f'use = "anf"\n{key} = 1e300')
    else:
        text = _set(text, key, arrays.get(key, "1e300"))
    (tmp_path / "case.toml").write_text(text)
    rc, err = _run(capsys, tmp_path, tmp_path / "case.toml")  # never a traceback
    assert rc in (0, 1, 2)
    if rc == 2:
        _one_line_error(err, "case.toml")
    else:  # the run happened: its outputs are there, whatever became of the state
        assert (tmp_path / "out" / "trajectory.csv").is_file()
        json.loads((tmp_path / "out" / "summary.json").read_text())
        assert all(ln.startswith("sixdof: error: ") for ln in err.strip().splitlines())


def test_absurd_state_still_writes_its_outputs(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(builders, "MAX_SPEED_M_S", math.inf)  # past the case file's check
    (tmp_path / "case.toml").write_text(_set(BASE, "v_NED_m_s", "[1e308, 1e308, 0]"))
    rc, err = _run(capsys, tmp_path, tmp_path / "case.toml")
    assert rc == 1
    _one_line_error(err, "nonfinite_state")
    summ = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summ["final"]["v_N_m_s"] == 1e308
    # the header, the initial state and the final (the same, held): n_samples = 2
    assert summ["n_samples"] == 2
    assert (tmp_path / "out" / "trajectory.csv").read_text().count("\n") == 3


# ---------------------------------------------------------------------------------------------
# sixdof reconstruct: the case and the station CSV

FIT_CASE = """
[vehicle]
m_kg = 0.1
I_B_kg_m2 = [1e-5, 1e-4, 1e-4]
S_m2 = 3e-4
L_m = 0.02
[planet]
model = "flat"
[atmosphere]
model = "constant"
p_Pa = 101325.0
T_K = 288.15
[aero]
model = "aeroballistic"
rates = "inertial"
C_X0 = 0.3
[fit]
free = ["C_X0"]
"""
STATIONS = "t_s,x_m,y_m,z_m,phi_deg,theta_deg,psi_deg\n0.0,0,0,0,,0,0\n0.01,5,0,0,,0,0\n"


@pytest.mark.parametrize("what, data, words", [
    ("latin-1", ("# tir \u00e0 Bourges\n" + STATIONS).encode("latin-1"), ["not UTF-8"]),
    ("NUL", STATIONS.replace("0.01,5", "0.01,\x005").encode(), ["line 3", "not a number"]),
    ("long field", (STATIONS + "0.02," + "1" * 200_000 + ",0,0,,0,0\n").encode(),
     ["not a CSV file", "field limit"]),
    ("empty", b"", ["no header line"]),
], ids=["latin-1", "NUL", "long field", "empty"])
def test_reconstruct_station_csv_errors(capsys, tmp_path, what, data, words):
    (tmp_path / "case.toml").write_text(FIT_CASE)
    (tmp_path / "shot.csv").write_bytes(data)
    rc = main(["reconstruct", str(tmp_path / "case.toml"), str(tmp_path / "shot.csv"),
               "--out", str(tmp_path / "out"), "--no-plot"])
    assert rc == 2
    _one_line_error(capsys.readouterr().err, "shot.csv", *words)


def test_reconstruct_case_not_utf8(capsys, tmp_path):
    (tmp_path / "case.toml").write_bytes(FIT_CASE.replace("[fit]", "# \u00e9\n[fit]")
                                         .encode("latin-1"))
    (tmp_path / "shot.csv").write_text(STATIONS)
    rc = main(["reconstruct", str(tmp_path / "case.toml"), str(tmp_path / "shot.csv"),
               "--out", str(tmp_path / "out")])
    assert rc == 2
    _one_line_error(capsys.readouterr().err, "case.toml", "not UTF-8")


def test_reconstruct_data_path_is_a_directory(capsys, tmp_path):
    (tmp_path / "case.toml").write_text(FIT_CASE)
    (tmp_path / "shots").mkdir()
    rc = main(["reconstruct", str(tmp_path / "case.toml"), str(tmp_path / "shots"),
               "--out", str(tmp_path / "out")])
    assert rc == 2
    _one_line_error(capsys.readouterr().err, "shots", "cannot read")



def test_reconstruct_absurd_station_time(capsys, tmp_path):
    (tmp_path / "case.toml").write_text(FIT_CASE)
    (tmp_path / "shot.csv").write_text(STATIONS + "1e300,9,0,0,,0,0\n")
    rc = main(["reconstruct", str(tmp_path / "case.toml"), str(tmp_path / "shot.csv"),
               "--out", str(tmp_path / "out")])
    assert rc == 2
    _one_line_error(capsys.readouterr().err, "shot.csv, line 4, column t_s", "+-100 s")


def test_reconstruct_a_fit_numpy_cannot_do_is_one_line(capsys, tmp_path, monkeypatch):
    import numpy as np

    import sixdof_jax.estimate as est

    def svd_fails(*a, **k):  # what numpy raised on stations at t = -5e300 before they were
        raise np.linalg.LinAlgError("SVD did not converge in Linear Least Squares")  # bounded

    monkeypatch.setattr(est, "fit", svd_fails)
    (tmp_path / "case.toml").write_text(FIT_CASE)
    (tmp_path / "shot.csv").write_text(STATIONS)
    rc = main(["reconstruct", str(tmp_path / "case.toml"), str(tmp_path / "shot.csv"),
               "--out", str(tmp_path / "out")])
    assert rc == 2
    _one_line_error(capsys.readouterr().err, "cannot fit", "shot.csv", "LinAlgError",
                    "SVD did not converge")
