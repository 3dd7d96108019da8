"""OpenFOAM in the loop for real: ``sixdof run CASE --oracle tcp://...`` against a
``python -m oracles.wire.server --oracle openfoam --project DIR`` child process on 127.0.0.1.

The shipped case ``openfoam_diamond`` (4 forced steps of its startup history and 50 free steps
of 0.1 ms, k = 50 OpenFOAM steps each, after the gated static start) is run once and checked:

* the grid OpenFOAM wrote after the last interval is the frame chain's pose of the last logged
  state, ``R_OF x_F + r_g,O`` (``sixdof_jax.env.frames.cfd_pose``) applied to the undisplaced
  grid, to 1e-15 m (the solver writes 17 significant digits);
* every step's coefficients are the ``forces`` function object's last row of that interval,
  converted here independently (moment to the CG, grid → body axes, POST2 signs, on the
  step's dynamic pressure);
* the startup history's forced steps come first (paper IV.B), then free flight from t0;
* the free pitch oscillation, started at 2° nose up, decays: each extreme of the pitch angle
  is smaller than the one before;
* a 6-step run of the same case (its history and 2 free steps) whose server is killed in step 3,
  restarted on the same case and resumed with ``--resume`` equals the first 6 steps of that
  run bit for bit (each interval
  restarts OpenFOAM from the time directory the last one wrote, so a resumed interval is the
  same computation).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import sixdof_jax as sj
from oracles.coordinator import ServerProcess
from oracles.openfoam.adapter import read_fo_file, read_points, time_dirs
from oracles.openfoam.project import copy_case
from sixdof_jax.cfd.runlog_files import read_log, state_of
from sixdof_jax.cli import main as cli_main
from sixdof_jax.env.frames import grid_transform_nd
from sixdof_jax.io import load_case
from sixdof_jax.io.coupling import case_coupling
from tests.openfoam.helpers import openfoam_or_skip

pytestmark = pytest.mark.slow

N_CUT, CHUNK = 6, 2
SHIPPED = Path(sj.__file__).parent / "data" / "cases" / "openfoam_diamond.toml"


def _case(tmp: Path, n_steps=None) -> Path:
    text = SHIPPED.read_text()
    lines = [f"n_steps = {n_steps}" if n_steps and ln.startswith("n_steps") else ln
             for ln in text.splitlines()]
    p = tmp / "case.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def _server(project: Path) -> ServerProcess:
    return ServerProcess([sys.executable, "-u", "-m", "oracles.wire.server", "--oracle",
                          "openfoam", "--project", str(project), "--idle-timeout", "600"],
                         ready_timeout=120.0, log=lambda line: None)


def _run(case: Path, out: Path, address: str, *extra) -> int:
    return cli_main(["run", str(case), "--out", str(out), "--no-cache", "--oracle", address,
                     "--oracle-timeout", "600", "--chunk-steps", str(CHUNK),
                     "--checkpoint-every", str(CHUNK), *extra])


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    openfoam_or_skip()
    tmp = tmp_path_factory.mktemp("of_ref")
    case, project = _case(tmp), Path(copy_case(tmp / "project"))
    with _server(project).start() as srv:
        rc = _run(case, tmp / "out", srv.address)
    assert rc == 0
    return {"tmp": tmp, "case": case, "project": project, "log": read_log(tmp / "out" /
                                                                           "coupled")}


def _intervals(project: Path, n: int) -> list:
    """The forces function object's directories of the last ``n`` solver runs, in order."""
    d = project / "postProcessing" / "forces"
    return [d / name for _, name in time_dirs(d)][-n:]


def test_the_grid_is_where_the_frame_chain_put_it(reference):
    case = load_case(reference["case"])
    ref = case_coupling(case).ref
    last = reference["log"][-1]
    n = len(reference["log"])
    assert n == case.n_steps + 4 and last["step"] == n - 1  # 4 history steps first
    pose = sj.cfd_pose(case.model.planet, state_of(last), last["t"], ref)
    T = np.asarray(grid_transform_nd(pose))
    project = reference["project"]
    _, name = time_dirs(project)[-1]
    x0 = read_points(project / "constant" / "polyMesh" / "points")
    x = read_points(project / name / "polyMesh" / "points")
    want = x0 @ T[:3, :3].T + T[:3, 3]
    err = np.max(np.abs(x - want))
    print(f"\ngrid after step {last['step']}: max |x - (R_OF x_F + r_g,O)| = {err:.2e} m, "
          f"pitch {np.degrees(np.arctan2(T[0, 2], T[0, 0])):.4f} deg, "
          f"r_g,O = {T[:3, 3]} m")
    assert err < 1e-15
    # it moved: rotated and translated away from the first step's pose
    assert np.max(np.abs(x - x0)) > 1e-4


def test_the_loads_are_the_function_objects(reference):
    case = load_case(reference["case"])
    ref, log = case_coupling(case).ref, reference["log"]
    body = json.loads((reference["project"] / "sixdof.json").read_text())
    S, L, r_cg = body["S_m2"], body["L_m"], np.asarray(body["r_cg_grid_m"])
    R_BF = np.diag([-1.0, 1.0, -1.0])
    for row, d in zip(log, _intervals(reference["project"], len(log))):
        t, F = read_fo_file(d / "force.dat")
        t_m, M = read_fo_file(d / "moment.dat")
        assert t.size == case_coupling(case).k and t[-1] == row["diagnostics"]["t_openfoam"]
        x = state_of(row)
        T = np.asarray(grid_transform_nd(sj.cfd_pose(case.model.planet, x, row["t"], ref)))
        R, tr = T[:3, :3], T[:3, 3]
        F_B = R_BF @ (R.T @ F[-1])
        M_B = R_BF @ (R.T @ (M[-1] - np.cross(R @ r_cg + tr, F[-1])))
        Q = _dynamic_pressure(case, x, row["t"])
        want = np.concatenate([[-F_B[0], F_B[1], -F_B[2]] / np.array(Q * S), M_B / (Q * S * L)])
        np.testing.assert_allclose(row["C"], want, rtol=1e-12, atol=1e-15)


def _dynamic_pressure(case, x, t):
    """½ ρ V² of the air at the state, from the case's constant atmosphere (no wind)."""
    atm = case.model.atmosphere
    rho = float(atm.p0_Pa) / (float(atm.R_J_kgK) * float(atm.T0_K))
    v = np.asarray(x.v_B)
    return 0.5 * rho * float(v @ v)


def test_the_startup_history_comes_first(reference):
    log = reference["log"]
    forced = [r["forced"] for r in log]
    n_hist = forced.count(True)
    assert n_hist == 4 and forced == [True] * n_hist + [False] * (len(log) - n_hist)
    assert abs(log[n_hist]["t"]) < 1e-15 and log[0]["t"] < 0


def test_the_free_pitch_oscillation_decays(reference):
    att = np.asarray([r["att"] for r in reference["log"] if not r["forced"]])
    theta = np.degrees(2 * np.arctan2(att[:, 2], att[:, 0]))  # planar: a turn about y
    ext = [theta[i] for i in range(1, len(theta) - 1)
           if (theta[i] - theta[i - 1]) * (theta[i + 1] - theta[i]) < 0]
    print(f"\npitch extremes after 2 deg: {np.round(ext, 4)} deg")
    assert len(ext) >= 2 and ext[0] < 0 < ext[1]
    mags = np.abs([theta[0], *ext])
    assert np.all(np.diff(mags) < 0), mags
    # in the plane: the out-of-plane components stay at round-off
    assert np.max(np.abs(att[:, [1, 3]])) < 1e-12


def test_a_killed_server_resumed_equals_the_uninterrupted_run(reference, tmp_path):
    # 4 history steps and 2 free ones: the server dies in step 3, inside the history
    case, project = _case(tmp_path, N_CUT - 4), Path(copy_case(tmp_path / "project"))
    out = tmp_path / "out"
    srv = _server(project).start()
    n_static = len(_intervals(reference["project"], 10 ** 6)) - len(reference["log"])
    killed = threading.Event()

    def kill_after(n):  # kill the server once n coupled intervals have run
        d = project / "postProcessing" / "forces"
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            if d.is_dir() and len(time_dirs(d)) >= n_static + n + 1:
                srv.kill()
                killed.set()
                return
            time.sleep(0.05)

    watcher = threading.Thread(target=kill_after, args=(3,), daemon=True)
    watcher.start()
    rc = _run(case, out, srv.address)
    watcher.join(timeout=60)
    assert killed.is_set() and rc != 0
    cut = read_log(out / "coupled")
    assert len(cut) < N_CUT
    with _server(project).start() as srv2:
        rc = _run(case, out, srv2.address, "--resume", str(out / "coupled"))
    assert rc == 0
    log = read_log(out / "coupled")
    assert [r["step"] for r in log] == list(range(N_CUT))
    for f in ("r_I", "v_B", "att", "omega_B", "C"):
        np.testing.assert_array_equal(np.asarray([r[f] for r in log]),
                                      np.asarray([r[f] for r in reference["log"][:N_CUT]]),
                                      err_msg=f)
