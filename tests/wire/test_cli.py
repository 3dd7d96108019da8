"""``sixdof serve`` and ``sixdof run CASE --oracle tcp://...`` end to end (servers on 127.0.0.1,
started through the coordinator with a custom launch command)."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from oracles.coordinator import ServerProcess
from sixdof_jax.cli import main


def test_serve_refuses_a_public_bind_without_token():
    r = subprocess.run([sys.executable, "-m", "oracles.wire.server", "--oracle", "anf",
                        "--host", "0.0.0.0"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "not a loopback address" in r.stderr and "token" in r.stderr


def _column(path, name):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return np.array([float(r[name]) for r in rows])


@pytest.mark.slow
def test_run_a_case_against_sixdof_serve_with_a_token(tmp_path, capsys):
    token = tmp_path / "token"
    token.write_text("a-long-shared-secret\n")
    cmd = [sys.executable, "-u", "-m", "sixdof_jax.cli", "serve", "--oracle", "anf",
           "--token-file", str(token)]
    with ServerProcess(cmd, log=lambda line: None) as srv:
        rc = main(["run", "anf_drop", "--out", str(tmp_path / "remote"), "--oracle", srv.address,
                   "--token-file", str(token), "--chunk-steps", "100"])
        out = capsys.readouterr()
        assert rc == 0, out.err
        # a wrong token is refused with a clear message
        bad = tmp_path / "bad"
        bad.write_text("wrong")
        rc_bad = main(["run", "anf_drop", "--out", str(tmp_path / "bad_out"), "--oracle",
                       srv.address, "--token-file", str(bad)])
        assert rc_bad == 1 and "bad or missing token" in capsys.readouterr().err
    assert main(["run", "anf_drop", "--out", str(tmp_path / "native")]) == 0
    cols = ("x_I_m", "y_I_m", "z_I_m", "mach")
    for name in cols:
        a = _column(tmp_path / "native" / "trajectory.csv", name)
        b = _column(tmp_path / "remote" / "trajectory.csv", name)
        assert a.shape == b.shape == (201,)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.max(np.abs(a)))
    assert (tmp_path / "remote" / "coupled" / "steps.jsonl").exists()
