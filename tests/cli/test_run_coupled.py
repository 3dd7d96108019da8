"""``sixdof run`` of a coupled case (docs/cases.md, [coupling] and [startup]).

The shipped anf_rcs_pulse case cut short (two history steps, three free ones) goes through the
coupled driver and writes one output row per request at the closed-form times
``t0 + (i − n_hist) dt``. The case tables themselves: tests/io/test_coupling_tables.py.
"""

import csv
import json
import math
import tomllib

import numpy as np
import pytest

from sixdof_jax.cli import main as cli_main
from sixdof_jax.io.case import case_path
from tests.helpers import short_rcs_case


def test_sixdof_run_of_a_coupled_case_writes_its_outputs(tmp_path, capsys):
    with open(case_path("anf_rcs_pulse"), "rb") as fh:
        data = tomllib.load(fh)
    path = short_rcs_case(tmp_path)
    rc = cli_main(["run", str(path), "--out", str(tmp_path / "out"), "--no-cache"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "coupled driver: k = 2 substeps per step" in out and "2 startup history" in out
    summ = json.loads((tmp_path / "out" / "summary.json").read_text())
    dt = data["integration"]["dt_s"]
    assert summ["event"] == "completed" and summ["n_samples"] == 5 and summ["n_steps"] == 5
    assert summ["t_end_s"] == pytest.approx(3 * dt, rel=1e-12)
    with open(tmp_path / "out" / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t_s"]) for r in rows])
    np.testing.assert_allclose(t, (np.arange(5) - 2) * dt, rtol=0, atol=1e-15)
    assert all(math.isfinite(float(r["C_M"])) for r in rows)
