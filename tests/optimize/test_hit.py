"""Hit a point: the shipped 155 mm shell aimed at a target 14.9 km away by Levenberg-Marquardt
on exact (jax.jacfwd) derivatives, from a guess 2 deg off in elevation and azimuth; the found
angles checked by an independent point-mass propagation (tests/optimize/pointmass.py)."""

import csv
import json
import math

import pymap3d
import pytest

import sixdof_jax as sj
from sixdof_jax.optimize import Constraint, Problem, Variable, solve

from tests.optimize import pointmass

TARGET_N, TARGET_E = 10000.0, 11000.0  # 14.87 km from the gun


@pytest.fixture(scope="module")
def shell():
    return sj.load_case("shell_155")


def _problem(case, elev, azim, north=TARGET_N, east=TARGET_E, elev_hi=70.0):
    return Problem(case, variables=(Variable("initial.elevation_deg", elev, 5.0, elev_hi),
                                    Variable("initial.azimuth_deg", azim, 0.0, 90.0)),
                   constraints=(Constraint("north_m", eq=north), Constraint("east_m",
                                                                           eq=east)))


@pytest.mark.slow
def test_hit_a_point_from_two_degrees_off(shell):
    guess = (36.2, 45.6)  # the answer is near (34.19, 47.61): 2 deg off in both
    res = solve(_problem(shell, *guess))
    assert res.converged, res.message
    assert res.n_iterations <= 10
    elev, azim = res.x["initial.elevation_deg"], res.x["initial.azimuth_deg"]
    assert abs(elev - guess[0]) > 1.9 and abs(azim - guess[1]) > 1.9
    # the propagator's own impact: within the tolerance (1 mm) of the target
    n, e = (r["value"] for r in res.constraints)
    assert math.hypot(n - TARGET_N, e - TARGET_E) < 1e-3
    # the same point by pymap3d from the impact's geodetic coordinates
    tr = res.evaluator.final_trajectory(res.z)
    g = sj.geodetic(shell.model.planet, tr.x_event.r_I, tr.t_event)
    nn, ee, _ = pymap3d.geodetic2ned(math.degrees(float(g.lat)), math.degrees(float(g.lon)),
                                     float(g.alt), 48.0, 11.0, 100.0)
    assert math.hypot(nn - TARGET_N, ee - TARGET_E) < 1e-3
    # an independent point-mass model fired at the found angles lands within 1 m
    pn, pe, pt = pointmass.impact(elev, azim)
    assert math.hypot(pn - TARGET_N, pe - TARGET_E) < 1.0
    assert abs(pt - res.t_event_s) < 0.01
    assert res.event == "ground_impact"
    # the report: history from the guess to the end, counts
    assert res.history[0]["max_violation"] > 500.0
    assert res.history[-1]["max_violation"] < 1e-3
    assert res.n_jac == res.n_iterations + 1 and res.active_bounds == []


@pytest.mark.slow
def test_target_beyond_reach_says_how_far(shell):
    # elevation capped at 20 deg: 25 km is far beyond what the gun reaches there
    res = solve(_problem(shell, 15.0, 45.0, north=18000.0, east=18000.0, elev_hi=20.0),
                max_iterations=6)
    assert not res.converged
    assert "beyond the maximum range" in res.message
    assert "initial.elevation_deg at its upper bound 20" in res.message
    # nothing lost: the closest point, its constraints and the history are returned
    assert res.x["initial.elevation_deg"] == pytest.approx(20.0)
    assert len(res.history) >= 2 and res.constraints[0]["met"] is False
    # the farthest impact at 20 deg, by the point-mass model, is the range the message names
    pn, pe, _ = pointmass.impact(20.0, res.x["initial.azimuth_deg"])
    reach = math.hypot(pn, pe) / 1e3
    assert f"maximum range {reach:.1f} km" in res.message


# ---- the command line (in this file: its programs are those compiled above)


def _case_file(tmp_path, replace=None):
    text = (pointmass.CASES / "shell_155.toml").read_text()
    for old, new in (replace or {}).items():
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / "shell.toml"
    p.write_text(text)
    return p


@pytest.mark.slow
def test_sixdof_target_writes_the_solution_and_the_trajectory(tmp_path, capsys):
    from sixdof_jax.cli import main

    out = tmp_path / "aim"
    assert main(["target", str(_case_file(tmp_path)), "--out", str(out)]) == 0
    d = json.loads((out / "target.json").read_text())
    assert d["converged"] and d["case"] == "shell_155" and d["method"] == "lm"
    assert d["max_violation"] < 0.01 and d["n_iterations"] <= 10
    pn, pe, _ = pointmass.impact(d["x"]["initial.elevation_deg"],
                                 d["x"]["initial.azimuth_deg"])
    assert math.hypot(pn - TARGET_N, pe - TARGET_E) < 1.0
    # the trajectory as sixdof run writes it: its last row is the impact point
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert float(rows[-1]["alt_m"]) == pytest.approx(0.0, abs=1e-6)
    summ = json.loads((out / "summary.json").read_text())
    assert summ["event"] == "ground_impact"
    assert summ["t_event_s"] == pytest.approx(d["t_event_s"])
    assert (out / "convergence.png").stat().st_size > 1000
    # not converged (one iteration allowed): exit 1, every output still written
    out1 = tmp_path / "one"
    path = _case_file(tmp_path, {"max_iterations = 10": "max_iterations = 1"})
    assert main(["target", str(path), "--out", str(out1)]) == 1
    d1 = json.loads((out1 / "target.json").read_text())
    assert not d1["converged"] and d1["n_iterations"] == 1 and len(d1["history"]) == 2
    assert (out1 / "trajectory.csv").is_file() and (out1 / "convergence.png").is_file()
    assert "not converged after 1 iterations" in capsys.readouterr().err


@pytest.mark.parametrize("old, new, words", [
    ("guess = 36.2", "guess = 75.0", "guess 75 is outside its bounds [5, 70]"),
    ('quantity = "north_m"', 'quantity = "northing"', "no event quantity 'northing'"),
    ('method = "lm"', 'method = "newton"', "[target] method: 'newton' is not one of"),
    ("max_iterations = 10", "max_iterations = 10\nfoo = 1", "[target] foo: unknown key"),
    ('name = "initial.azimuth_deg"', 'name = "initial.azimuth"',
     "no initial term 'azimuth'"),
    ("eq = 11000.0", "eq = 11000.0\nlo = 1.0", "not both"),
])
def test_sixdof_target_refuses_a_bad_table_in_one_line(tmp_path, capsys, old, new, words):
    from sixdof_jax.cli import main

    out = tmp_path / "out"
    assert main(["target", str(_case_file(tmp_path, {old: new})), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err and "shell.toml" in err
    assert not out.exists()  # refused before anything was computed
