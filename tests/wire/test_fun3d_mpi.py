"""The served FUN3D backend under ``mpiexec -n 2``: rank 0 serves, rank 1 follows (real MPI).

Servers are ``mpiexec -n N python -m oracles.wire.server --oracle fun3d`` child processes
(MPICH's mpiexec from the ``mpich`` wheel, mpi4py) on 127.0.0.1 with the fake ``fun3d`` of
oracles/fake_fun3d on their PYTHONPATH. On a communicator of size N the fake's rank r owns the
surface nodes r::N and returns only those, as FUN3D returns each rank's partition; it logs
every call with its rank (``FAKE_FUN3D_LOG``). The client is the numpy wire client with
requests built by hand (tests/fun3d_helpers.py ``_moving_requests``): no JAX here.

References: the same requests answered by a one-process server (``mpiexec -n 1``: every node
on one rank) for the coefficients; the requests themselves for the transforms each rank was
handed; the uninterrupted two-rank run for the restored and the failed-then-restored runs.

Cost: five short servers (about 1.5 s to start each) and three runs of mpiexec that exit at
once; a few seconds in all.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from oracles.coordinator import ServerProcess
from oracles.wire.client import ServerGone, WireClient, WireError
from tests.fun3d_helpers import FAKE, MOVING, Q_REF, _moving_requests, _nml

ROOT = str(Path(__file__).resolve().parents[2])
K, STEPS = 2, 5  # substeps per request (_moving_requests), requests per run
N_NODES = 80  # the fake's surface mesh (8 x 10 nodes)
FAULT_STEP = 2  # the fault: rank 1's solver fails in this step's first substep
TIMEOUT = 30.0
SETS = ["--set", "r_cg_grid=[5.5, 0, 0]", "--set", f"S_grid={math.pi / 4!r}", "--set",
        "L_grid=1.0", "--set", f"q_ref_Pa={Q_REF!r}", "--set", "jet_bc=[3, 4]"]


def _mpiexec():
    """MPICH's mpiexec from the ``mpich`` wheel (next to this Python), else the one on PATH."""
    here = Path(sys.executable).parent / "mpiexec"
    found = str(here) if here.exists() else shutil.which("mpiexec")
    if found is None:
        raise AssertionError("no mpiexec: install the test extra (pip install -e '.[test]' "
                             "brings mpich and mpi4py)")
    return found


def _env(log=None, faults=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([ROOT, FAKE])
    env.pop("FAKE_FUN3D_FAULTS", None)
    env.pop("FAKE_FUN3D_LOG", None)
    if log is not None:
        env["FAKE_FUN3D_LOG"] = str(log)
    if faults is not None:
        env["FAKE_FUN3D_FAULTS"] = json.dumps(faults)
    return env


def _command(n, project, *extra):
    return [_mpiexec(), "-n", str(n), sys.executable, "-u", "-m", "oracles.wire.server",
            "--oracle", "fun3d", "--project", str(project), *SETS, *extra]


def _server(n, project, log, *, faults=None, extra=()):
    return ServerProcess(_command(n, project, *extra), env=_env(log, faults),
                         log=lambda line: None, ready_timeout=TIMEOUT).start()


def _ranks(pid):
    """{MPI rank: pid} of the descendants of ``pid`` (mpiexec) that are ranks. (MPICH's
    launcher starts each rank in a session of its own, so a process group does not hold them.)"""
    parent, env = {}, {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
                env[int(d.name)] = (d / "environ").read_bytes()
            except (OSError, ValueError, IndexError):
                continue
    out, todo = {}, [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        todo += kids
        for c in kids:
            for item in env.get(c, b"").split(b"\0"):
                if item.startswith(b"PMI_RANK="):
                    out[int(item[9:])] = c
    return out


def _alive(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _gone(srv, ranks, timeout=20.0):
    """Wait until mpiexec and every rank in ``ranks`` exited; mpiexec's exit status."""
    try:
        rc = srv.proc.wait(timeout)
    except subprocess.TimeoutExpired:
        rc = None
    deadline = time.monotonic() + timeout
    while any(_alive(p) for p in ranks.values()):
        if time.monotonic() > deadline:
            left = {r: p for r, p in ranks.items() if _alive(p)}
            raise AssertionError(f"processes left behind after {timeout:g} s: ranks {left} "
                                 f"(mpiexec exit status {rc})")
        time.sleep(0.05)
    return rc


def _end(srv, ranks):
    """Cleanup whatever happened: the server, then any rank still there (by pid)."""
    srv.stop()
    for p in ranks.values():
        if _alive(p):
            try:
                os.kill(p, signal.SIGCONT)
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _calls(log):
    with open(log) as fh:
        return [json.loads(line) for line in fh]


def _wait_posts(log, n, timeout=20.0):
    """Until each of the n ranks logged ``post`` (a session's close runs after bye's reply)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sum(c[0] == "post" for c in _calls(log)) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"not every rank's solver was post()ed within {timeout:g} s")


def _by_rank(calls):
    out = {}
    for name, payload, rank in calls:
        out.setdefault(rank, []).append((name, payload))
    return out


def _steps(client, reqs):
    return [np.asarray(client.step(r, int(r.step))["C"]) for r in reqs]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("fun3d_mpi")

    def project(name):
        path = base / name
        path.mkdir()
        (path / "fun3d.nml").write_text(_nml(1.0, tau=2.0))
        (path / "moving_body.input").write_text(MOVING)
        return path

    reqs = _moving_requests(STEPS, k=K)
    out = {"reqs": reqs, "base": base}

    # one process: every node on one rank (-n 1 behaves as without mpiexec)
    with _server(1, project("one"), base / "one.jsonl") as srv:
        ranks_one = _ranks(srv.proc.pid)
        out["ready_one"] = list(srv.lines)
        c = WireClient(srv.address, timeout=TIMEOUT)
        out["info_one"] = c.init({})["info"]
        out["C_one"] = _steps(c, reqs)
        c.close()
        _wait_posts(base / "one.jsonl", 1)
    out["calls_one"] = _calls(base / "one.jsonl")
    # ServerProcess.stop (SIGTERM to mpiexec's group; MPICH's ranks sit in sessions of their
    # own, and mpiexec forwards the signal to them)
    out["rc_stop"] = _gone(srv, ranks_one)

    # two ranks, checkpointed after step 2; stopped by an interrupt of rank 0 only
    two = project("two")
    srv = _server(2, two, base / "two.jsonl")
    ranks = _ranks(srv.proc.pid)
    try:
        out["ready_two"] = list(srv.lines)
        out["ranks_two"] = sorted(ranks)
        c = WireClient(srv.address, timeout=TIMEOUT, run="two")  # the restore's run key
        out["info_two"] = c.init({})["info"]
        out["C_two"] = _steps(c, reqs[:3])
        out["checkpoint"] = c.checkpoint("s2")
        out["C_two"] += _steps(c, reqs[3:])
        c.close()
        _wait_posts(base / "two.jsonl", 2)
        os.kill(ranks[0], signal.SIGINT)
        out["rc_sigint"] = _gone(srv, ranks)
    finally:
        _end(srv, ranks)
    out["calls_two"] = _calls(base / "two.jsonl")
    out["ck_files"] = sorted(p.name for p in (two / "wire_checkpoints" / "two" / "s2").iterdir())

    # a new two-rank server on the same project restores s2; then rank 0 is killed
    srv = _server(2, two, base / "two_restored.jsonl")
    ranks = _ranks(srv.proc.pid)
    try:
        c = WireClient(srv.address, timeout=TIMEOUT, run="two")
        c.init({})
        out["restored"] = c.restore("s2")
        out["C_res"] = _steps(c, reqs[3:])
        os.kill(ranks[0], signal.SIGKILL)
        out["rc_sigkill"] = _gone(srv, ranks)
    finally:
        _end(srv, ranks)
    out["calls_res"] = _calls(base / "two_restored.jsonl")

    # rank 1's solver fails to start (at step 0); then rank 0 is interrupted
    srv = _server(2, project("nostart"), base / "nostart.jsonl",
                  faults={"initialize_solution": 1, "rank": 1})
    ranks = _ranks(srv.proc.pid)
    try:
        c = WireClient(srv.address, timeout=TIMEOUT)
        c.init({})
        errors = []
        for _ in range(2):
            with pytest.raises(WireError) as e:
                c.step(reqs[0], 0)
            errors.append(e.value)
        out["start_errors"] = errors
        c.close()
        _wait_posts(base / "nostart.jsonl", 1)  # rank 0's solver, which had started
        os.kill(ranks[0], signal.SIGINT)
        out["rc_nostart"] = _gone(srv, ranks)
    finally:
        _end(srv, ranks)

    # rank 1's solver fails in step 2; restore step 1; then rank 0 freezes (SIGSTOP)
    faults = {"iterate": FAULT_STEP * K + 1, "rank": 1}
    srv = _server(2, project("fault"), base / "fault.jsonl", faults=faults,
                  extra=("--mpi-silence", "2"))
    ranks = _ranks(srv.proc.pid)
    try:
        c = WireClient(srv.address, timeout=TIMEOUT)
        c.init({})
        out["C_fault"] = _steps(c, reqs[:FAULT_STEP])
        c.checkpoint("s1")
        errors = []
        for _ in range(2):  # the failed step, and the same step asked again
            with pytest.raises(WireError) as e:
                c.step(reqs[FAULT_STEP], FAULT_STEP)
            errors.append(e.value)
        out["fault_errors"] = errors
        c.restore("s1")
        out["C_fault"] += _steps(c, reqs[FAULT_STEP:])
        c.close()
        _wait_posts(base / "fault.jsonl", 4)  # the failed session's and the restored one's
        # freeze rank 0 between calls, where --mpi-silence applies: a rank's post() is logged
        # before the close's outcome exchange, so wait for a new session's init (answered only
        # once the close is through on rank 0) and stop rank 0 while that session sits idle
        for _ in range(80):  # "busy" until the previous session's close is through
            idle = WireClient(srv.address, timeout=TIMEOUT)
            try:
                idle.init({})
                break
            except (WireError, ServerGone):
                idle.sock.close()
                time.sleep(0.25)
        else:
            raise AssertionError("the server stayed busy after the session's close")
        os.kill(ranks[0], signal.SIGSTOP)
        out["rc_sigstop"] = _gone(srv, ranks)
        srv.drain()  # the aborting rank's last line may still be in the pipe (a loaded machine)
        out["lines_sigstop"] = list(srv.lines)
        idle.sock.close()
    finally:
        _end(srv, ranks)
    return out


def test_two_ranks_answer_as_one_process(runs):
    assert not any("mpi_ranks" in line for line in runs["ready_one"])
    assert "mpi_ranks" not in runs["info_one"]
    assert runs["ranks_two"] == [0, 1]
    ready = [line for line in runs["ready_two"] if "listening on" in line]
    assert len(ready) == 1, runs["ready_two"]  # one server: rank 0's
    assert "mpi_ranks=2 (rank 0 serves; ranks 1-1 follow)" in ready[0]
    assert runs["info_two"]["mpi_ranks"] == 2
    C1, C2 = np.array(runs["C_one"]), np.array(runs["C_two"])
    err = float(np.abs(C2 - C1).max() / np.abs(C1).max())
    print(f"\nmax |C(-n 2) - C(-n 1)| / max |C| over {STEPS} steps: {err:.1e}")
    assert err <= 1e-13
    assert np.abs(C1[:, 2]).min() > 1e-3  # a normal force to compare (not all zeros)
    # the loads came in partitions: each rank read its half of the surface
    for rank, calls in _by_rank(runs["calls_two"]).items():
        ns = {p[0] for name, p in calls if name == "extract_surface"}
        assert ns == {N_NODES // 2}, (rank, ns)
    assert {p[0] for name, p, _ in runs["calls_one"] if name == "extract_surface"} == {N_NODES}


def test_both_ranks_make_the_same_fun3d_calls(runs):
    by_rank = _by_rank(runs["calls_two"])
    assert sorted(by_rank) == [0, 1]
    start = ["Flow", "initialize_project", "setOptions", "initialize_data", "initialize_grid",
             "initialize_solution"]
    per_sub = ["input_rigid_transform"] + ["bc_input_total_pressure_ratio",
                                           "bc_input_total_temperature_ratio"] * 2 + ["iterate"]
    per_step = per_sub * K + ["extract_surface_num", "extract_surface", "extract_forces"]
    for rank, calls in by_rank.items():
        assert [n for n, _ in calls] == start + per_step * STEPS + ["post"], rank
        # each rank's FUN3D got the communicator (a one-process server passes none, as before)
        assert "Intracomm" in calls[1][1]
        sent = np.array([p[0] for n, p in calls if n == "input_rigid_transform"])
        np.testing.assert_array_equal(sent, np.concatenate([r.pose["sub_T_nd"]
                                                            for r in runs["reqs"]]))
    drop = [i for i, (n, _) in enumerate(by_rank[0]) if n == "initialize_project"]
    same = lambda calls: [c for i, c in enumerate(calls) if i not in drop]  # noqa: E731
    assert same(by_rank[0]) == same(by_rank[1])
    one = [(n, p) for n, p, _ in runs["calls_one"]]
    assert one[1] == ("initialize_project", None)
    assert [n for n, _ in one] == [n for n, _ in by_rank[0]]


def test_checkpoint_and_restore_across_ranks(runs):
    assert runs["checkpoint"]["step"] == 2 and runs["restored"]["step"] == 2
    # one restart file for all ranks (FUN3D's <rootname>.flow, copied on rank 0)
    assert runs["ck_files"] == ["anf.flow", "reply.json", "wire.json"]
    by_rank = _by_rank(runs["calls_res"])
    assert sorted(by_rank) == [0, 1]
    for rank, calls in by_rank.items():
        names = [n for n, _ in calls]
        assert names.count("Flow") == 1 and calls[2][1]["restart_read"] == "on", rank
        assert names.count("iterate") == (STEPS - 3) * K, rank
    # the restarted ranks carry the lagged (stateful) flow: bit for bit the uninterrupted run
    np.testing.assert_array_equal(np.array(runs["C_res"]), np.array(runs["C_two"][3:]))
    assert np.abs(np.diff(np.array(runs["C_two"])[:, 2])).max() > 1e-3


def test_a_fault_on_rank_1_reaches_the_client(runs):
    first, again = runs["fault_errors"]
    msg = str(first)
    print("\nclient saw:", msg)
    assert first.code == "backend" and first.step == FAULT_STEP
    for part in (f"backend failed at step {FAULT_STEP}: Fun3dSolverError: on MPI rank 1 of 2: "
                 f"FUN3D failed at step {FAULT_STEP}, substep 1 of {K}: RuntimeError: fake "
                 "FUN3D: the linear solver diverged",
                 f"the last checkpoint is of step {FAULT_STEP - 1}: restore it"):
        assert part in msg, msg
    # the ranks agree that the flow is broken: the step again is refused, not half-answered
    assert again.code == "backend" and f"on MPI rank 1 of 2: FUN3D failed at step {FAULT_STEP}, " \
        "substep 1" in str(again) and "restore it" in str(again), str(again)
    # after the restore both ranks are back at step 1 and answer as the uninterrupted run
    np.testing.assert_array_equal(np.array(runs["C_fault"]), np.array(runs["C_two"]))


def test_a_start_failure_on_rank_1_reaches_the_client(runs):
    first, again = runs["start_errors"]
    print("\nclient saw:", first)
    assert first.code == "backend" and first.step == 0
    assert "backend failed at step 0: Fun3dSolverError: on MPI rank 1 of 2: FUN3D failed to " \
        "start at step 0: RuntimeError: fake FUN3D: cannot read the grid at start 1; no " \
        "checkpoint yet in this session: restart the run" in str(first), str(first)
    # rank 0's solver started, rank 1's did not: both refuse the step again, none hangs
    assert "on MPI rank 1 of 2: FUN3D failed to start at step 0" in str(again), str(again)
    assert runs["rc_nostart"] == 0


def test_no_rank_is_left_behind(runs):
    assert runs["rc_stop"] is not None  # ServerProcess.stop: mpiexec and its rank ended
    assert runs["rc_sigint"] == 0  # rank 0 stopped; it told rank 1, which exited too
    assert runs["rc_sigkill"] != 0  # rank 0 died; the launcher ended rank 1
    # rank 0 frozen: rank 1 heard nothing for --mpi-silence 2 s and aborted the job
    assert runs["rc_sigstop"] != 0
    assert any("MPI rank 1: no word from rank 0 in 2 s; aborting the job" in line
               for line in runs["lines_sigstop"]), runs["lines_sigstop"]


def _run(n, args, env):
    return subprocess.run([_mpiexec(), "-n", str(n), sys.executable, "-m",
                           "oracles.wire.server"] + args, capture_output=True, text=True,
                          timeout=60, env=env)


def test_setup_errors_under_mpiexec(tmp_path):
    r = _run(2, ["--oracle", "fun3d", "--project", str(tmp_path / "none")], _env())
    assert r.returncode == 2, (r.returncode, r.stderr)
    err = r.stderr.strip()
    assert "\n" not in err and err.startswith("error: FUN3D project directory") and \
        err.endswith("(MPI rank 0 of 2)"), err
    assert "listening" not in r.stdout
    # a setup error on rank 1 only (its Python has no fun3d): rank 0 says so, none listens
    good = tmp_path / "good"
    good.mkdir()
    (good / "fun3d.nml").write_text(_nml(1.0))
    (good / "moving_body.input").write_text(MOVING)
    serve = [sys.executable, "-m", "oracles.wire.server", "--oracle", "fun3d", "--project",
             str(good)]
    r = subprocess.run([_mpiexec(), "-n", "1", "-env", "PYTHONPATH", os.pathsep.join([ROOT, FAKE]),
                        *serve, ":", "-n", "1", "-env", "PYTHONPATH", ROOT, *serve],
                       capture_output=True, text=True, timeout=60, env=_env())
    err = r.stderr.strip()
    assert r.returncode == 2 and "listening" not in r.stdout, (r.returncode, err)
    assert "\n" not in err and err.startswith("error: Fun3dMissingError: the FUN3D backend needs "
                                              "FUN3D's Python module 'fun3d'") and \
        err.endswith("(MPI rank 1 of 2)"), err
    r = _run(2, ["--oracle", "anf"], _env())
    assert r.returncode == 2 and "listening" not in r.stdout
    assert "error: --oracle anf is one process, but this is one of 2 MPI ranks" in r.stderr
    r = _run(2, ["--oracle", "fun3d", "--project", str(tmp_path), "--mpi-silence", "0"], _env())
    assert r.returncode == 2 and "--mpi-silence must be > 0 seconds, got 0" in r.stderr
    # two ranks with no mpi4py: refused, not two servers
    r = subprocess.run([_mpiexec(), "-n", "2", sys.executable, "-c",
                        "import sys; sys.modules['mpi4py'] = None; "
                        "from oracles.wire.serve_cli import main; sys.exit(main(sys.argv[1:]))",
                        "--oracle", "fun3d", "--project", str(tmp_path)],
                       capture_output=True, text=True, timeout=60, env=_env())
    assert r.returncode == 2 and "listening" not in r.stdout
    assert "this is one of 2 MPI ranks, but mpi4py cannot be imported" in r.stderr, r.stderr


def test_set_refuses_the_factory_arguments(tmp_path):
    """``--set comm=...`` / ``--set project=...`` would collide with make_backend's own
    arguments: a one-line refusal, not a traceback."""
    for oracle, key, text in (("fun3d", "comm", "the MPI communicator comes from mpiexec"),
                              ("anf", "project", "give --project DIR")):
        extra = ["--project", str(tmp_path)] if oracle == "fun3d" else []
        r = subprocess.run([sys.executable, "-m", "oracles.wire.server", "--oracle", oracle,
                            *extra, "--set", f"{key}=1"], capture_output=True, text=True,
                           timeout=60, env=_env())
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip() == f"error: --set {key}=...: not a backend option ({text})"
