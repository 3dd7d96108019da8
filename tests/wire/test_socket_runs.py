"""Whole runs through the socket (sixdof_jax.aero.remote, sixdof_jax.cfd.runlog,
oracles.coordinator): the same trajectory as the native surrogate, faults that end a run cleanly
with the good steps kept, resume after a killed server, and exactly one advance per step under
jax.checkpoint and jax.grad.

Servers are started here on 127.0.0.1 (threads, or child processes through the coordinator) and
stopped by the tests. Every run is a few tens of steps; the two remote oracle objects are shared
(reconnected to each new server) so that the jitted propagation is compiled once per kind.
"""

from __future__ import annotations

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from oracles.coordinator import ServerDied, ServerProcess
from oracles.lagging import LaggingOracle
from oracles.interface import OracleRequest
from sixdof_jax.aero.callback import Callback, clear_oracle_errors, oracle_errors
from sixdof_jax.aero.remote import RemoteOracle
from sixdof_jax.cfd.runlog import read_log, run_coupled
from sixdof_jax.core.integrate import propagate
from sixdof_jax.io import load_case
from tests.wire.helpers import serve

pytestmark = pytest.mark.slow

N, CHUNK = 40, 10


@pytest.fixture(scope="module")
def case():
    c = load_case("anf_drop")
    x0 = dataclasses.replace(c.x0, omega_B=jnp.array([2.0, 8.0, -3.0]))  # some motion
    return c._replace(x0=x0)


@pytest.fixture(scope="module")
def anf_server():
    server, _ = serve("anf")
    yield server
    server.stop()


@pytest.fixture(scope="module")
def anf_remote(anf_server):
    o = RemoteOracle(f"tcp://127.0.0.1:{anf_server.address[1]}", timeout=10.0)
    yield o
    o.close()


@pytest.fixture(scope="module")
def lag_remote():
    """One stateful remote oracle object for the module, reconnected per test."""
    server, _ = serve("lagging")
    o = RemoteOracle(f"tcp://127.0.0.1:{server.address[1]}", timeout=10.0)
    yield o
    o.close()
    server.stop()


def _model(case, oracle):
    return dataclasses.replace(case.model, aero=Callback(oracle))


def _leaf_rel_err(xa, xb):
    return max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(a))))
               for a, b in zip(jax.tree.leaves(xa), jax.tree.leaves(xb)))


def _prop(model, x0, case, n=N, t0=0.0):
    return propagate(model, x0, dt=case.dt, n_steps=n, t0=t0, scheme="frozen", stop_alt_m=None)


def test_socket_surrogate_matches_native_and_under_vmap(case, anf_remote):
    native = _prop(case.model, case.x0, case)
    remote_model = _model(case, anf_remote)
    remote = _prop(remote_model, case.x0, case)
    assert remote.event == "completed" and int(remote.n_steps) == N, oracle_errors(remote_model)
    err = _leaf_rel_err(native.x, remote.x)
    print(f"socket vs native, {N} steps: max leaf-relative state difference {err:.2e}")
    assert err <= 1e-12  # round-off (numpy vs XLA libm), measured ~1e-15
    # a vmapped batch through "sequential": each member's requests are evaluated on their own
    q = jnp.array([0.0, 5.0, -7.0])
    x0s = jax.vmap(lambda w: dataclasses.replace(case.x0, omega_B=case.x0.omega_B.at[1].set(w)))(q)
    vnat = jax.vmap(lambda x: _prop(case.model, x, case, n=CHUNK))(x0s)
    vrem = jax.vmap(lambda x: _prop(_model(case, anf_remote), x, case, n=CHUNK))(x0s)
    err_v = _leaf_rel_err(vnat.x, vrem.x)
    print(f"socket vs native, vmap of 3: {err_v:.2e}")
    assert err_v <= 1e-12


def _reference_lagging(case, n, tau_s):
    """The lagging run computed without any socket: the backend object called in-process."""
    direct = LaggingOracle(tau_s=tau_s)
    return _prop(_model(case, _Direct(direct)), case.x0, case, n=n)


class _Direct:
    """The in-process lagging backend with the remote oracle's step bookkeeping (no socket)."""

    stateless = False

    def __init__(self, backend):
        self.backend, self.cache = backend, {}

    def evaluate(self, req: OracleRequest):
        if req.step not in self.cache:
            self.cache[req.step] = self.backend.evaluate(req)
        return self.cache[req.step]


def _pids_alive(pids):
    return [p for p in pids if os.path.exists(f"/proc/{p}") and
            open(f"/proc/{p}/stat").read().split()[2] != "Z"]


def test_killed_server_then_resume_reproduces_the_uninterrupted_run(case, lag_remote, tmp_path):
    tau = 2e-3
    model = _model(case, lag_remote)
    ck = tmp_path / "checkpoints"
    pids = []
    # the uninterrupted run (its own server and run directory)
    with ServerProcess(oracle="lagging", checkpoint_dir=tmp_path / "ck_ref",
                       options={"tau_s": tau}, log=lambda line: None) as srv:
        pids.append(srv.pid)
        lag_remote.connect(srv.address)
        ref = run_coupled(model, case.x0, tmp_path / "ref", dt=case.dt, n_steps=N,
                          chunk_steps=CHUNK)
    assert ref.event == "completed" and int(ref.trajectory.n_steps) == N
    # the lagging backend is a real lag: it differs from the quasi-steady surrogate, and the
    # socket run equals the same backend evaluated in-process
    direct = _reference_lagging(case, N, tau)
    assert _leaf_rel_err(direct.x, ref.trajectory.x) <= 1e-12
    # a server that crashes (os._exit) at step 25
    with ServerProcess(oracle="lagging", checkpoint_dir=ck, log=lambda line: None,
                       options={"tau_s": tau, "fail_at_step": 25, "fail_mode": "crash"}) as srv:
        pids.append(srv.pid)
        lag_remote.connect(srv.address)
        crashed = run_coupled(model, case.x0, tmp_path / "run", dt=case.dt, n_steps=N,
                              chunk_steps=CHUNK, server=srv)
        with pytest.raises(ServerDied, match=r"is dead \(exit status 70\); its last log lines"):
            srv.check()
    assert "is dead (exit status 70)" in crashed.message
    assert crashed.event == "oracle_failed"
    assert crashed.message.count("step 25") >= 2 and "lost" in crashed.message, crashed.message
    assert crashed.errors[0].step == 25  # the global step index, not the chunk's
    log = read_log(tmp_path / "run")
    assert [r["step"] for r in log] == list(range(26))  # every accepted step, and X(t_25)
    np.testing.assert_array_equal(np.asarray([r["r_I"] for r in log]),
                                  np.asarray(ref.trajectory.x.r_I[:26]))
    # a crash can also land after a chunk is logged and before its checkpoint is recorded:
    # drop the step-20 record, as if the run had died there
    ck_file = tmp_path / "run" / "checkpoints.jsonl"
    records = ck_file.read_text().splitlines()
    assert [json.loads(r)["step"] for r in records] == [10, 20]
    ck_file.write_text(records[0] + "\n")
    # resume on a fresh server: restore the step-10 checkpoint, replay 11..25 (taking the
    # missing step-20 checkpoint on the way), continue
    with ServerProcess(oracle="lagging", checkpoint_dir=ck, options={"tau_s": tau},
                       log=lambda line: None) as srv:
        pids.append(srv.pid)
        lag_remote.connect(srv.address)
        resumed = run_coupled(model, case.x0, tmp_path / "run", dt=case.dt, n_steps=N,
                              chunk_steps=CHUNK, resume=True)
    assert resumed.event == "completed" and resumed.resumed_from == 10
    assert resumed.n_replayed == 15 and resumed.replay_max_diff == 0.0
    steps = [json.loads(r)["step"] for r in ck_file.read_text().splitlines()]
    assert steps == [10, 20, 30, 40], steps
    diff = _leaf_rel_err(ref.trajectory.x, resumed.trajectory.x)
    print(f"resume vs uninterrupted: max leaf-relative state difference {diff:.1e}")
    assert diff == 0.0  # same arithmetic, same flow state: bit for bit
    np.testing.assert_array_equal(np.asarray(resumed.trajectory.C), np.asarray(ref.trajectory.C))
    assert not _pids_alive(pids)  # no server left behind


def test_dead_server_before_ready_is_reported_with_its_log():
    with pytest.raises(ServerDied, match=r"(?s)exited before it was ready \(exit status 2\).*fail_mode=.explode. is not one of"):
        ServerProcess(oracle="lagging", options={"fail_mode": "explode"},
                      log=lambda line: None).start()


@pytest.mark.parametrize("mode, match", [
    ("hang", r"did not answer step 5 within 1 s"),
    ("nan", r"non-finite coefficients for step 5"),
    ("garbage", r"step 5.*(unreadable|lost|malformed)"),
])
def test_faulty_server_ends_run_at_the_step_with_good_steps_kept(case, lag_remote, mode, match):
    server, _ = serve("lagging", fail_at_step=5, fail_mode=mode, hang_s=5.0)
    try:
        lag_remote._timeout = 1.0
        lag_remote.connect(f"tcp://127.0.0.1:{server.address[1]}")
        model = _model(case, lag_remote)
        lag_remote.step_offset = 0
        clear_oracle_errors(model)
        tr = jax.block_until_ready(_prop(model, case.x0, case, n=CHUNK))
        assert tr.event == "oracle_failed" and int(tr.n_steps) == 5
        assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(tr.x_end))
        errs = oracle_errors(model)
        assert errs and errs[0].step == 5, errs
        import re

        assert re.search(match, str(errs[0])), str(errs[0])
    finally:
        lag_remote._timeout = 10.0
        server.stop()


def test_stateful_backend_advances_once_per_step_under_checkpoint_and_grad(case, lag_remote):
    server, made = serve("lagging")
    try:
        lag_remote.connect(f"tcp://127.0.0.1:{server.address[1]}")
        lag_remote.step_offset = 0
        model = _model(case, lag_remote)
        n = CHUNK

        def final_w(q0):
            x0 = dataclasses.replace(case.x0, omega_B=case.x0.omega_B.at[1].set(q0))
            return _prop(model, x0, case, n=n).x_end.v_B[2]

        lag_remote.prefetch_jacobian = True  # J computed at the step, before the backend moves on
        try:
            g = jax.block_until_ready(jax.grad(jax.checkpoint(final_w))(8.0))
        finally:
            lag_remote.prefetch_jacobian = False
        backend = made[0]
        # n steps, each advanced exactly once (the final-state call is unused under grad, so
        # JAX drops it), though JAX ran the callbacks again for the rematerialized backward
        # pass: the server saw every step asked more than once and answered from its cache
        assert backend.n_advances == n
        assert server.stats["steps"] == n
        assert server.stats["step_requests"] >= 2 * n
        assert np.isfinite(float(g)) and float(g) != 0.0
    finally:
        server.stop()
