"""The ``sixdof`` command line, called through ``main(argv)``.

End to end: ``sixdof run nesc_01`` writes the documented columns (``docs/outputs.md``), a JSON
summary and a plot, and its final altitude is the NESC reference's (sim 04, case 1, 0.01 ft).
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax.io import FT_M
from sixdof_jax.cli import main
from sixdof_jax.io.outputs import column_names

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "outputs.md"
REF_01 = Path(__file__).resolve().parents[1] / "data" / "nesc" / "Atmos_01_DroppedSphere" / "Atmos_01_sim_04.csv"


def documented_columns() -> list[str]:
    """Column names from the table in docs/outputs.md (rows "| `name` | unit | ... |")."""
    text = DOC.read_text()
    section = text.split("## `trajectory.csv`")[1].split("## `summary.json`")[0]
    return re.findall(r"^\| `([^`]+)` \|", section, flags=re.M)


@pytest.fixture(scope="module")
def nesc01_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"  # not existing yet: main creates it
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["run", "nesc_01", "--out", str(out), "--plot"])
    return rc, out, buf.getvalue()


def test_docs_list_the_columns():
    assert documented_columns() == column_names()


def test_run_writes_documented_csv(nesc01_run):
    rc, out, _ = nesc01_run
    assert rc == 0
    with open(out / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == documented_columns()
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (301, len(rows[0]))  # 0 to 30 s every 0.1 s
    t = data[:, 0]
    np.testing.assert_allclose(t, np.arange(301) * 0.1, atol=1e-9)
    # end to end against the TM's reference (sim 04, case 1)
    with open(REF_01, newline="") as fh:
        ref = list(csv.DictReader(fh))
    alt_ft = data[:, rows[0].index("alt_m")] / FT_M
    ref_alt = np.array([float(r["altitudeMsl_ft"]) for r in ref])
    assert np.abs(alt_ft - ref_alt).max() <= 0.01


def test_run_writes_summary(nesc01_run):
    rc, out, stdout = nesc01_run
    summ = json.loads((out / "summary.json").read_text())
    assert summ["case"] == "nesc_01"
    assert summ["event"] == "final_time"
    assert summ["t_event_s"] == pytest.approx(30.0)
    assert summ["n_steps"] == 3000 and summ["n_samples"] == 301
    assert summ["n_out_of_range"] == 0
    assert summ["wall_time_s"] > 0
    assert summ["columns"] == column_names()
    assert set(summ["final"]) == set(column_names())
    with open(out / "trajectory.csv", newline="") as fh:
        last = list(csv.DictReader(fh))[-1]
    for k, v in summ["final"].items():
        assert float(last[k]) == pytest.approx(v, rel=1e-15, abs=0.0), k
    # the human summary
    assert "case nesc_01" in stdout and "final_time" in stdout and "trajectory.csv" in stdout


def test_run_writes_plot(nesc01_run):
    _, out, _ = nesc01_run
    png = (out / "trajectory.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_bad_case_file_exits_2_naming_the_key(tmp_path, capsys):
    src = (ROOT / "sixdof_jax" / "data" / "cases" / "nesc_01.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace('use = "nesc_cannonball"', 'use = "nesc_cannonball"\nm_slug = -1.0'))
    rc = main(["run", str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "[vehicle] m_slug: must be > 0" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing written for a bad case


def test_unknown_key_exits_2_with_hint(tmp_path, capsys):
    src = (ROOT / "sixdof_jax" / "data" / "cases" / "nesc_01.toml").read_text()
    bad = tmp_path / "typo.toml"
    bad.write_text(src.replace("dt_s = 0.01", "dt = 0.01"))
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "[integration] dt: unknown key (did you mean 'dt_s'?)" in err


def test_unknown_case_name_exits_2(tmp_path, capsys):
    assert main(["run", "nesc_99", "--out", str(tmp_path)]) == 2
    assert "not a shipped case" in capsys.readouterr().err


def test_bad_command_line_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "nesc_01"])  # --out is required
    assert e.value.code == 2
    assert "--out" in capsys.readouterr().err


def test_cases_lists_shipped_cases(capsys):
    assert main(["cases"]) == 0
    out = capsys.readouterr().out
    for i in range(1, 11):
        assert re.search(rf"^nesc_{i:02d}\s+NESC check case {i}:", out, flags=re.M)
