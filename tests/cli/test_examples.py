"""The newcomer's examples (issue 25, item 6) run from the command line on shipped inputs:
``sixdof montecarlo siad_2643_mc``, ``sixdof reconstruct anf_range`` on the shipped range
data (recovering the truth that an independent simulator made them from), ``sixdof cases
--long``; and the shipped range data against an independent re-simulation."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sixdof_jax.cli._shipped import range_dir, range_files, range_path

ROOT = Path(__file__).resolve().parents[2]


def _sixdof(*args, cwd, timeout=600):
    env = dict(os.environ, SIXDOF_JAX_CACHE="off")
    return subprocess.run([sys.executable, "-m", "sixdof_jax.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_montecarlo_of_the_shipped_case_runs_from_the_command_line(tmp_path):
    r = _sixdof("montecarlo", "siad_2643_mc", "--samples", "4", "--seed", "1", "--out", "mc",
                "--devices", "1", "--no-plots", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "mc" / "samples.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4
    stats = json.loads((tmp_path / "mc" / "statistics.json").read_text())
    assert stats  # written
    assert "completed 4" in r.stdout


@pytest.mark.slow
def test_reconstruct_of_the_shipped_range_data_recovers_the_truth(tmp_path):
    truth = json.loads((range_dir() / "truth.json").read_text())
    shots = sorted(truth["shots"])
    r = _sixdof("reconstruct", "anf_range", *shots, "--out", "fits", "--no-plot",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    fit = json.loads((tmp_path / "fits" / "fit.json").read_text())
    assert fit["converged"] is True
    for k, v in truth["aero"].items():
        p = fit["parameters"][k]
        assert abs(p["value"] - v) < 3.0 * p["sigma"], (k, p, v)
        assert p["sigma"] < 0.05 * abs(v)  # determined, not just loose


def test_shipped_range_data_are_the_truth_plus_noise_of_the_stated_sigma():
    """An independent re-simulation of shot 1 (the generator's own equations, integrated by a
    different scipy method) agrees with the truth file, and the CSV is truth + noise whose
    spread matches the stated sigma."""
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import make_range_data as gen
    finally:
        sys.path.pop(0)
    truth = json.loads((range_dir() / "truth.json").read_text())
    assert range_files() == [f"{s}.csv" for s in sorted(truth["shots"])]
    resid = []
    for name, shot in truth["shots"].items():
        exact = np.asarray(shot["exact"])
        t = np.asarray(shot["t_s"])
        data = np.genfromtxt(range_path(name), delimiter=",", names=True, skip_header=1)
        y = np.stack([data[c] for c in ("x_m", "y_m", "z_m", "phi_deg", "theta_deg",
                                        "psi_deg")], axis=1)
        np.testing.assert_allclose(data["t_s"], t, atol=1e-6)
        resid.append((y - exact) / np.asarray(list(truth["sigma"].values())))
    resid = np.concatenate(resid)
    finite = resid[np.isfinite(resid)]
    assert finite.size > 400 and 0.8 < finite.std() < 1.2 and abs(finite.mean()) < 0.2
    # the truth itself by another integrator (Radau, implicit) of the generator's equations
    from scipy.integrate import solve_ivp

    init = np.asarray(truth["shots"]["anf_shot1"]["initial"], float)
    t = np.asarray(truth["shots"]["anf_shot1"]["t_s"])
    d2r = np.pi / 180
    q0 = gen.quaternion_321(*(init[6:9] * d2r))
    s0 = np.concatenate([init[:3], gen.body_to_ned(q0).T @ init[3:6], q0, init[9:] * d2r])
    sol = solve_ivp(gen.derivative, (t[0], t[-1]), s0, method="Radau", t_eval=t, rtol=1e-11,
                    atol=1e-11, args=(truth["aero"],))
    exact = np.asarray(truth["shots"]["anf_shot1"]["exact"])
    np.testing.assert_allclose(sol.y[:3].T, exact[:, :3], atol=1e-6)


def test_cases_long_says_which_cases_serve_which_command(capsys):
    from sixdof_jax.cli import main

    assert main(["cases", "--long"]) == 0
    out = capsys.readouterr().out
    assert "$ sixdof montecarlo siad_2643_mc --samples" in out
    assert ("$ sixdof reconstruct anf_range anf_shot1.csv anf_shot2.csv anf_shot3.csv"
            in out)
    assert "$ sixdof run nesc_06 --out DIR" in out
    assert "$ sixdof target shell_155 --out DIR" in out  # a [target] table
    rcs = out.split("\nanf_rcs_pulse\n")[1].split("\nnesc_01\n")[0]
    assert "$ sixdof run anf_rcs_pulse --out DIR   (the coupled driver" in rcs
    # a case without [dispersions] does not claim montecarlo
    nesc = out.split("\nnesc_06\n")[1].split("\nnesc_07")[0]
    assert "montecarlo" not in nesc and "reconstruct" not in nesc and "target" not in nesc
    assert "anf_shot1.csv anf_shot2.csv anf_shot3.csv" in out.split("shipped range data")[1]
    assert main(["cases"]) == 0
    short = capsys.readouterr().out
    assert "siad_2643_mc" in short and "$ sixdof" not in short


def test_a_data_name_that_is_neither_a_file_nor_shipped_is_reported(tmp_path, capsys):
    from sixdof_jax.cli import main

    assert main(["reconstruct", "anf_range", "no_such_shot.csv", "--out",
                 str(tmp_path / "o")]) == 2
    assert "no_such_shot.csv" in capsys.readouterr().err
    # a file that exists wins over a shipped name
    (tmp_path / "anf_shot1.csv").write_text("t_s\n")
    assert range_path(tmp_path / "anf_shot1.csv") == tmp_path / "anf_shot1.csv"


def test_the_shipped_fake_fun3d_imports_as_fun3d_from_its_directory():
    """oracles/fake_fun3d (the suite's one fake, which notebooks/coupled.ipynb serves from an
    installed package) runs as ``fun3d`` from its directory, as the notebook's server imports
    it."""
    ship = ROOT / "oracles" / "fake_fun3d" / "fun3d"
    r = subprocess.run([sys.executable, "-c", "import fun3d, fun3d.solvers; fun3d.reset(); "
                        "print(len(fun3d.CALLS), fun3d.STATE['n_iterate'])"],
                       cwd=ship.parent, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.split() == ["0", "0"], r.stderr
