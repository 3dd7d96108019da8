"""``sixdof run CASE --oracle tcp://...`` of a coupled case writes ``jets.csv`` and, with
``--cfd-pose``, ``cfd_pose.csv`` (docs/outputs.md), as the in-process run does.

The server is a real ``anf`` oracle server (oracles.coordinator.ServerProcess: a child
process on 127.0.0.1) answering for the case's surrogate. Reference: the same shortened
anf_rcs_pulse case run in process (the case's own surrogate, the same ANF formulas), whose
files come from the driver's CoupledTrajectory; the served files must agree column by column.
"""

import csv

import numpy as np
import pytest

from oracles.coordinator import ServerProcess
from sixdof_jax.cli import main as cli_main
from tests.helpers import short_rcs_case


def _read(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


@pytest.mark.slow  # two compiled coupled runs and a server (~40 s)
def test_served_coupled_run_writes_the_jets_and_pose_files_of_the_in_process_run(tmp_path,
                                                                                 capsys):
    path = short_rcs_case(tmp_path)
    rc = cli_main(["run", str(path), "--out", str(tmp_path / "local"), "--no-cache",
                   "--cfd-pose"])
    assert rc == 0, capsys.readouterr()
    with ServerProcess(oracle="anf", log=lambda line: None, ready_timeout=60.0) as srv:
        rc = cli_main(["run", str(path), "--out", str(tmp_path / "served"), "--no-cache",
                       "--cfd-pose", "--oracle", srv.address, "--oracle-timeout", "20",
                       "--chunk-steps", "2"])  # several chunks: the record is joined
    out = capsys.readouterr()
    assert rc == 0, out
    for name in ("jets.csv", "cfd_pose.csv"):
        assert str(tmp_path / "served" / name) in out.out
        h_local, a_local = _read(tmp_path / "local" / name)
        h_served, a_served = _read(tmp_path / "served" / name)
        assert h_served == h_local
        assert a_local.shape[0] == 5 * 2  # 2 history + 3 free requests, 2 substeps each
        assert a_served.shape == a_local.shape
        assert np.all(np.isfinite(a_served))
        np.testing.assert_allclose(a_served, a_local, rtol=1e-9, atol=1e-12, err_msg=name)
    # the jet fired: its plenum pressure is not all zero
    h, a = _read(tmp_path / "served" / "jets.csv")
    assert np.max(a[:, h.index("p0_0_Pa")]) > 0.0
