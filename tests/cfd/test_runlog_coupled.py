"""A durable coupled run (substeps, a jet, a startup history) against a real server that dies.

The server is the stateful lagging oracle (``oracles.wire.server --oracle lagging``) as a child
process on 127.0.0.1 (oracles.coordinator.ServerProcess, with timeouts). Reference: the same run
uninterrupted on a fresh server (its own checkpoint directory). The crashed server dies
(``os._exit``) at request 3, inside the five-step startup history; the run is resumed with
``sixdof run CASE --oracle tcp://... --resume DIR`` on a restarted server: the oracle and the
driver's carry are restored from the checkpoint at request 2 (mid-history), and every logged
state and coefficient must equal the uninterrupted run's bit for bit.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from oracles.coordinator import ServerProcess
from sixdof_jax.aero.callback import Callback
from sixdof_jax.aero.remote import RemoteOracle
from sixdof_jax.cfd.runlog import CARRIES_FILE, CHECKPOINTS_FILE, read_log, run_coupled
from sixdof_jax.cli import main as cli_main
from sixdof_jax.io import load_case
from sixdof_jax.io.coupling import case_coupling, case_history

pytestmark = pytest.mark.slow

CHUNK, TAU = 2, 2e-3

CASE = """
name = "coupled_resume"
[vehicle]
use = "anf"
[planet]
model = "flat"
[atmosphere]
model = "constant"
p_Pa = 101325.0
T_K = 288.15
[aero]
model = "surrogate"
name = "anf"
rates = "inertial"
[initial]
alt_m = 0.0
v_NED_m_s = [680.0, 0.0, 0.0]
euler_deg = [0.0, 2.0, 0.0]
omega_B_deg_s = [10.0, 30.0, -20.0]
[integration]
dt_s = 4.0e-4
n_steps = 5
stop_alt_m = "none"
[coupling]
k = 2
order = "quintic"
[[coupling.jets]]
r_B_m = [-0.12, 0.0, 0.015]
d_B = [0.0, 0.0, 1.0]
A_t_m2 = 2.0e-6
p0_ref_Pa = 2.0e6
T0_ref_K = 300.0
k_up_Pa_s = 2.0e9
k_down_Pa_s = 4.0e9
[coupling.schedule]
t_s = [-0.0015, 0.0007]
levels = [1.0, 0.0]
[startup]
n_hist = 5
tau_s = 0.002
C0 = "surrogate"
"""


def _server(ck, **opts):
    return ServerProcess(oracle="lagging", checkpoint_dir=ck, log=lambda line: None,
                         ready_timeout=60.0, options={"tau_s": TAU, **opts})


def test_killed_server_then_cli_resume_reproduces_the_uninterrupted_coupled_run(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text(CASE)
    case = load_case(path)
    hist, cp = case_history(case), case_coupling(case)
    assert hist.r_I.shape[0] == 5 and cp.k == 2 and cp.jets.n == 1
    kw = dict(dt=case.dt, n_steps=case.n_steps, chunk_steps=CHUNK, t0=case.t0, coupling=cp,
              history=hist)
    with _server(tmp_path / "ck_ref") as srv:
        remote = RemoteOracle(srv.address, timeout=20.0)
        model = dataclasses.replace(case.model, aero=Callback(remote))
        ref = run_coupled(model, case.x0, tmp_path / "ref", **kw)
    assert ref.event == "completed", ref.message
    ref_log = read_log(tmp_path / "ref")
    assert [r["step"] for r in ref_log] == list(range(10))
    assert [r["forced"] for r in ref_log] == [True] * 5 + [False] * 5
    # the lagging flow has a history: its loads are not the quasi-steady surrogate's
    assert abs(ref_log[5]["C"][4] - ref_log[4]["C"][4]) > 0

    with _server(tmp_path / "ck", fail_at_step=3, fail_mode="crash") as srv:
        remote.connect(srv.address)
        crashed = run_coupled(model, case.x0, tmp_path / "run", server=srv, **kw)
    # a resume with other coupling settings or without the coupled driver is refused, naming
    # what differs (before anything runs)
    with pytest.raises(ValueError, match=r"with other settings: coupled: k differ"):
        run_coupled(model, case.x0, tmp_path / "run", resume=True,
                    **{**kw, "coupling": dataclasses.replace(cp, k=3)})
    with pytest.raises(ValueError, match=r"coupled: history_sha256, n_hist differ"):
        run_coupled(model, case.x0, tmp_path / "run", resume=True,
                    **{**kw, "history": jax.tree.map(lambda a: a[1:], hist)})
    with pytest.raises(ValueError, match=r"was a coupled-driver run \(coupling=/history=\), "
                                         r"this one is not"):
        run_coupled(model, case.x0, tmp_path / "run", resume=True, dt=case.dt,
                    n_steps=case.n_steps, chunk_steps=CHUNK)
    remote.close()
    assert crashed.event == "oracle_failed" and "exit status 70" in crashed.message
    assert crashed.errors[0].step == 3
    log = read_log(tmp_path / "run")
    assert [r["step"] for r in log] == [0, 1, 2, 3] and log[3]["aero_status"] == 2
    cks = [json.loads(line)
           for line in (tmp_path / "run" / CHECKPOINTS_FILE).read_text().splitlines()]
    assert [c["step"] for c in cks] == [2]  # mid-history: the carry is in the history
    carries = [json.loads(line)["step"]
               for line in (tmp_path / "run" / CARRIES_FILE).read_text().splitlines()]
    assert carries == [0, 2]

    with _server(tmp_path / "ck") as srv:
        rc = cli_main(["run", str(path), "--out", str(tmp_path / "out"), "--no-cache",
                       "--oracle", srv.address, "--chunk-steps",
                       str(CHUNK), "--oracle-timeout", "20", "--resume", str(tmp_path / "run")])
    assert rc == 0
    log = read_log(tmp_path / "run")
    assert [r["step"] for r in log] == list(range(10))
    for f in ("r_I", "v_B", "att", "omega_B", "C"):
        np.testing.assert_array_equal(np.asarray([r[f] for r in log]),
                                      np.asarray([r[f] for r in ref_log]), err_msg=f)
    summ = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summ["event"] == "completed" and summ["n_samples"] == 10
    assert (tmp_path / "out" / "trajectory.csv").read_text().count("\n") == 11
