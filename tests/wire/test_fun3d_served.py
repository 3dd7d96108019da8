"""The FUN3D backend served over a real socket: ``sixdof serve --oracle fun3d --project DIR``.

Servers are child processes on 127.0.0.1 (``oracles.coordinator.ServerProcess``) with the fake
``fun3d`` of oracles/fake_fun3d on their PYTHONPATH; the fake writes every call it gets to a JSON
log (``FAKE_FUN3D_LOG``), so the test reads what the solver was handed in the other process.

References: the frame chain (``cfd_pose`` / ``grid_transform_nd`` of the substep states
interpolated here from the trajectory's own states) for the transforms; the driver's own ramped
ratios for the jet boundary values; the call sequence FUN3D's Python drivers use
(docs/design.md section 5) for the order; the uninterrupted run for the resumed one.

Cost: six requests with k = 3; the propagation is compiled once (the remote oracle object is
shared and reconnected to each server, and the resumed run replays the logged steps).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from oracles.coordinator import ServerProcess
from oracles.wire.client import WireError
from sixdof_jax.aero import Callback
from sixdof_jax.aero.callback import clear_oracle_errors, oracle_errors
from sixdof_jax.aero.remote import RemoteOracle
from sixdof_jax.cfd import jets as J
from sixdof_jax.cfd.coupled import Coupling, propagate_coupled
from sixdof_jax.env.frames import cfd_pose, grid_transform_nd, make_reference
from sixdof_jax.cfd.fun3d_config import fun3d_config
from sixdof_jax.cfd.interpolate import substep_states
from sixdof_jax.cfd.startup import history
from sixdof_jax.core.events import COMPLETED, ORACLE_FAILED
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.core.airdata import air_data
from tests.helpers import flat_model
from tests.fun3d_helpers import FAKE, MOVING, _nml

pytestmark = pytest.mark.slow

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
D, K, DT, N, H = 0.03, 3, 2e-4, 4, 2  # calibre, substeps, step, free steps, history steps
TOTAL = H + N  # requests (wire steps 0 .. TOTAL - 1)
FAULT_STEP = 4  # the solver fails in this wire step's second substep
TIMEOUT = 120.0


def _env(log=None, faults=None, fake=True):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([ROOT] + ([FAKE] if fake else []))
    env.pop("FAKE_FUN3D_FAULTS", None)
    env.pop("FAKE_FUN3D_LOG", None)
    if log is not None:
        env["FAKE_FUN3D_LOG"] = str(log)
    if faults is not None:
        env["FAKE_FUN3D_FAULTS"] = json.dumps(faults)
    return env


def _server(project, log, *, faults=None):
    """A served FUN3D backend as a child process: ``python -m oracles.wire.server``, the
    JAX-free twin of ``sixdof serve`` (both are ``oracles/wire/serve_cli.py``; the setup-error
    test below runs ``sixdof serve`` itself), so a server starts in about a second."""
    cmd = [sys.executable, "-u", "-m", "oracles.wire.server", "--oracle", "fun3d", "--project", str(project), "--set", "r_cg_grid=[5.5, 0, 0]",
        "--set", "L_grid=1.0"]
    return ServerProcess(cmd, env=_env(log, faults), log=lambda line: None,
                         ready_timeout=TIMEOUT).start()


def _calls(log):
    with open(log) as fh:
        return [json.loads(line) for line in fh]


def _wait_for(log, name, timeout=20.0):
    """Until the fake logged a call ``name`` (the server handles bye's close after replying)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(c[0] == name for c in _calls(log)):
            return
        time.sleep(0.05)
    raise AssertionError(f"the fake solver was not called {name!r} within {timeout} s")


class _Durable:
    """The remote oracle as a durable driver uses it: every answer is logged on the client and
    the server is checkpointed after every answered step (tag ``step<n>``); on resume the
    steps up to the restored one are replayed from the log, the later ones asked again.
    (Here at every step of one jitted run, so the resumed run is the same compiled program.)"""

    stateless = False

    def __init__(self, remote):
        self.remote, self.log, self.replay_through = remote, {}, -1

    def evaluate(self, request):
        n = int(request.step)
        if n <= self.replay_through:
            return self.log[n]
        reply = self.log[n] = self.remote.evaluate(request)
        self.remote.checkpoint(f"step{n}")
        return reply


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    base = tmp_path_factory.mktemp("fun3d_served")
    model = flat_model(None)
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[680.0, 0, 0],
                       euler=[0.2, math.radians(3.0), math.radians(-1.0)],
                       omega_B=[40.0, 6.0, -4.0])
    fc0 = air_data(model, x0, 0.0, model.rates).fc
    a_ref, rho, mach = float(fc0.a), float(fc0.rho), float(fc0.mach)
    ref = make_reference(model.planet, x0, 0.0, r_cg_F=[5.5 * D, 0.0, 0.0], L_grid=1.0,
                         L_ref=D, a_ref=a_ref)
    nml = _nml(DT / K * a_ref / D, tau=20.0).replace("mach_number = 2.0",
                                                     f"mach_number = {mach!r}")

    def project(name):
        path = base / name
        path.mkdir()
        (path / "fun3d.nml").write_text(nml)
        (path / "moving_body.input").write_text(MOVING)
        return path

    jets = J.Jets.create(r_B=[[-0.12, 0.0, 0.0]], d_B=[[0.0, 0.0, 1.0]], A_t_m2=2e-5,
                         p0_ref_Pa=2.0e6, T0_ref_K=300.0, k_up_Pa_s=1.0e9, k_down_Pa_s=1.0e9,
                         bc=(3,))
    sched = J.Schedule(t_s=jnp.array([0.0]), levels=jnp.array([[1.0]]))
    cp = Coupling(ref=ref, k=K, jets=jets, controller=sched)
    hist = history(model, x0, 0.0, dt=DT, n_hist=H)
    # the client supplies what the server was not given (S_grid, q_ref_Pa, jet_bc, mach_ref)
    config = fun3d_config(ref, S_m2=math.pi * D * D / 4, rho_ref=rho, mach_ref=mach, jets=jets)
    return dict(base=base, project=project, model=model, x0=x0, ref=ref, cp=cp, hist=hist,
                config=config, rho=rho, mach=mach, a_ref=a_ref)


@pytest.fixture(scope="module")
def runs(setup):
    """The uninterrupted run, the run whose solver fails, and its resume on a new server."""
    s = setup
    out = {}
    t_start = time.monotonic()
    log_a = s["base"] / "calls_a.jsonl"
    with _server(s["project"]("a"), log_a) as srv:
        # one run key for the three servers: the resume restores the failed run's checkpoints
        remote = RemoteOracle(srv.address, config=s["config"], timeout=TIMEOUT,
                              run_key="fun3d-served")
        # one solver per server: a second session is refused while this one is open
        with pytest.raises(WireError, match=r"at most 1 session\(s\) at a time \(one flow solver"):
            RemoteOracle(srv.address, config=s["config"], timeout=TIMEOUT)
        oracle = _Durable(remote)
        model = dataclasses.replace(s["model"], aero=Callback(oracle, jacobian="none"))
        ref_tr = propagate_coupled(model, s["x0"], dt=DT, n_steps=N, coupling=s["cp"],
                                   history=s["hist"])
        out["errors_a"] = oracle_errors(model)
        remote.close()  # bye: the session ends, the solver post()s
        _wait_for(log_a, "post")
    out.update(ref=ref_tr, calls_a=_calls(log_a), model=model, remote=remote)
    print(f"\n[uninterrupted run {time.monotonic() - t_start:.1f} s]")

    # the same run; the solver raises in step FAULT_STEP's second substep
    project_b = s["project"]("b")
    log_b = s["base"] / "calls_b.jsonl"
    with _server(project_b, log_b, faults={"iterate": FAULT_STEP * K + 2}) as srv:
        remote.connect(srv.address, config=s["config"])
        clear_oracle_errors(model)
        failed = propagate_coupled(model, s["x0"], dt=DT, n_steps=N, coupling=s["cp"],
                                   history=s["hist"])
        out["errors_b"] = oracle_errors(model)
        srv.kill()  # the batch job ends with the solver
    out["failed"] = failed
    print(f"[failed run {time.monotonic() - t_start:.1f} s]")

    # a new server on the same project and checkpoint directory: restore the last checkpoint,
    # replay the steps up to it from the client's log, ask the later ones
    m = FAULT_STEP - 1
    log_c = s["base"] / "calls_c.jsonl"
    with _server(project_b, log_c) as srv:
        remote.connect(srv.address, config=s["config"])
        out["restored"] = remote.restore(f"step{m}")
        oracle.replay_through = m
        clear_oracle_errors(model)
        resumed = propagate_coupled(model, s["x0"], dt=DT, n_steps=N, coupling=s["cp"],
                                    history=s["hist"])
        out["errors_c"] = oracle_errors(model)
        remote.close()
    out.update(resumed=resumed, m=m, calls_c=_calls(log_c))
    print(f"[resumed run {time.monotonic() - t_start:.1f} s]")
    return out


def _take(xs, i):
    return jax.tree.map(lambda a: a[i], xs)


def test_transforms_over_the_socket_are_the_frame_chain_at_every_substep(setup, runs):
    tr, ref, planet = runs["ref"], setup["ref"], setup["model"].planet
    assert int(tr.event) == COMPLETED, runs["errors_a"]
    sent = [np.array(c[1][0]) for c in runs["calls_a"] if c[0] == "input_rigid_transform"]
    assert len(sent) == TOTAL * K
    t = np.asarray(tr.t)

    @jax.jit
    def transforms(xa, xb, t_a):  # the frame chain at the k substeps between xa and xb
        xs = substep_states(xa, xb, DT, K)
        ts = t_a + DT * jnp.arange(1, K + 1) / K
        return jax.vmap(lambda x, tj: grid_transform_nd(cfd_pose(planet, x, tj, ref)))(xs, ts)

    worst = 0.0
    for n in range(TOTAL):
        if n == 0:  # the solver's start: all k substeps at the first history state
            T_ref = np.stack([np.asarray(grid_transform_nd(cfd_pose(planet, _take(tr.x, 0),
                                                                    t[0], ref)))] * K)
        else:
            T_ref = np.asarray(transforms(_take(tr.x, n - 1), _take(tr.x, n), t[n - 1]))
        worst = max(worst, float(np.abs(np.array(sent[n * K:(n + 1) * K]) - T_ref).max()))
    print(f"\nmax |T_sent - T_frame_chain| over {TOTAL * K} substeps: {worst:.1e} grid units")
    assert worst <= 1e-11
    assert np.asarray(tr.forced).sum() == H  # the startup history was flown
    # the moving body moved: the grid turned between the first and last substep
    assert np.abs(sent[-1][:3, :3] - sent[0][:3, :3]).max() > 1e-3


def test_call_order_per_step_and_jet_values(runs):
    tr, calls = runs["ref"], runs["calls_a"]
    names = [c[0] for c in calls]
    start = ["Flow", "initialize_project", "setOptions", "initialize_data", "initialize_grid",
             "initialize_solution"]
    per_sub = ["input_rigid_transform", "bc_input_total_pressure_ratio",
               "bc_input_total_temperature_ratio", "iterate"]
    per_step = per_sub * K + ["extract_surface_num", "extract_surface", "extract_forces"]
    assert names == start + per_step * TOTAL + ["post"]
    assert calls[2][1]["restart_read"] == "off"
    PR = [c[1] for c in calls if c[0] == "bc_input_total_pressure_ratio"]
    TR = [c[1] for c in calls if c[0] == "bc_input_total_temperature_ratio"]
    assert {b for b, _ in PR} == {3} == {b for b, _ in TR}
    np.testing.assert_array_equal(np.array([v for _, v in PR]).reshape(TOTAL, K),
                                  np.asarray(tr.PR)[:, :, 0])
    np.testing.assert_array_equal(np.array([v for _, v in TR]).reshape(TOTAL, K),
                                  np.asarray(tr.TR)[:, :, 0])
    PR = np.asarray(tr.PR)[:, :, 0]
    np.testing.assert_allclose(PR[:H], 1.0, rtol=0, atol=1e-12)  # off before t0: ambient
    assert PR[-1, -1] > PR[H + 1, 0] > 1.0  # on from t0, ramping up


def test_solver_error_is_a_clear_error_on_the_client(runs):
    failed, ref = runs["failed"], runs["ref"]
    assert int(failed.event) == ORACLE_FAILED
    assert int(np.asarray(failed.valid).sum()) == FAULT_STEP + 1  # through X(t_fault)
    errs = runs["errors_b"]
    assert errs and errs[0].step == FAULT_STEP
    msg = str(errs[0])
    print("\nclient saw:", msg)
    for part in (f"backend failed at step {FAULT_STEP}", "Fun3dSolverError",
                 f"FUN3D failed at step {FAULT_STEP}, substep 2 of {K}",
                 "fake FUN3D: the linear solver diverged",
                 f"the last checkpoint is of step {FAULT_STEP - 1}"):
        assert part in msg, msg
    # every accepted step is the uninterrupted run's (the same flow, bit for bit)
    for a, b in zip(jax.tree.leaves(_take(failed.x, slice(0, FAULT_STEP + 1))),
                    jax.tree.leaves(_take(ref.x, slice(0, FAULT_STEP + 1)))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_restarted_server_resumes_from_the_restart_files(runs):
    ref, res, m = runs["ref"], runs["resumed"], runs["m"]
    assert runs["restored"]["step"] == m
    assert int(res.event) == COMPLETED, runs["errors_c"]
    names = [c[0] for c in runs["calls_c"]]
    # the new server's solver starts once, from the restart file (no static solution first)
    assert names[:6] == ["Flow", "initialize_project", "setOptions", "initialize_data",
                         "initialize_grid", "initialize_solution"]
    assert runs["calls_c"][2][1]["restart_read"] == "on"
    assert names.count("Flow") == 1
    # it advanced the steps after the checkpoint only: K iterates each
    assert names.count("iterate") == (TOTAL - 1 - m) * K
    worst = 0.0
    for a, b in zip(jax.tree.leaves(res.x), jax.tree.leaves(ref.x)):
        a, b = np.asarray(a), np.asarray(b)
        worst = max(worst, float(np.abs(a - b).max() / np.abs(b).max()))
    dC = float(np.abs(np.asarray(res.C) - np.asarray(ref.C)).max())
    print(f"\nresumed vs uninterrupted: states {worst:.1e} (leaf-relative), C {dC:.1e}")
    assert worst == 0.0 and dC == 0.0  # the same flow state and arithmetic: bit for bit
    # the restored solver carried its lagged (stateful) loads: a cold solver would not
    assert np.abs(np.diff(np.asarray(ref.C)[:, 2])).max() > 1e-5


def _serve_exit(args, env):
    return subprocess.run([sys.executable, "-m", "oracles.wire.server", "--oracle", "fun3d"]
                          + args, capture_output=True, text=True, timeout=60, env=env)


def test_serve_fun3d_setup_errors_are_one_line_and_exit_2(tmp_path):
    good = tmp_path / "good"
    good.mkdir()
    (good / "fun3d.nml").write_text(_nml(1.0))
    (good / "moving_body.input").write_text(MOVING)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "fun3d.nml").write_text(_nml(1.0))
    (bad / "moving_body.input").write_text(MOVING.replace("'rigid'", "'deform'"))
    cases = [
        (_serve_exit([], _env()), "backend 'fun3d' needs --project DIR"),
        (_serve_exit(["--project", str(bad)], _env()),
         r"mesh_movement(1) = 'deform', but external rigid motion needs 'rigid'"),
        (_serve_exit(["--project", str(good), "--set", "S_grid=-1"], _env()),
         "--set: S_grid must be a finite number > 0, got -1"),
        # the JAX-side entry point, with no fun3d module importable
        (subprocess.run([sys.executable, "-m", "sixdof_jax.cli", "serve", "--oracle", "fun3d",
                         "--project", str(good)], capture_output=True, text=True, timeout=120,
                        env=_env(fake=False)),
         "Fun3dMissingError: the FUN3D backend needs FUN3D's Python module 'fun3d'"),
    ]
    for r, text in cases:
        assert r.returncode == 2, (r.returncode, r.stderr)
        err = r.stderr.strip()
        assert "\n" not in err and err.startswith("error: ") and text in err, err
        assert "listening" not in r.stdout


def test_pose_arrays_fit_64_substeps_and_stay_bounded():
    from tests.wire.helpers import FC, connect, raw_frame, read_reply, serve

    server, _ = serve("anf")
    try:
        with connect(server) as sock:
            sock.sendall(raw_frame({"type": "hello", "protocol": "sixdof-wire", "version": 1}))
            assert read_reply(sock)["type"] == "hello"
            sock.sendall(raw_frame({"type": "init"}))
            assert read_reply(sock)["type"] == "init"
            step = {"type": "step", "step": 0, "t": 0.0, "dt": 1e-3, "fc": list(FC)}
            T64 = np.broadcast_to(np.eye(4), (64, 4, 4)).tolist()  # sub_T_nd for k = 64
            sock.sendall(raw_frame(dict(step, pose={"sub_T_nd": T64})))
            assert read_reply(sock)["type"] == "step"
            T65 = np.broadcast_to(np.eye(4), (65, 4, 4)).tolist()
            sock.sendall(raw_frame(dict(step, pose={"sub_T_nd": T65})))
            r = read_reply(sock)
            assert r["type"] == "error" and r["code"] == "field" and not r["fatal"]
            assert "step.pose.sub_T_nd must hold at most 1024 finite numbers" in r["message"]
    finally:
        server.stop()
