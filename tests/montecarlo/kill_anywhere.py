"""Kill-anywhere driver (a script, run as a child process by the kill tests).

``python kill_anywhere.py PLAN.json`` imports JAX and the package once (no backend started:
a process that has started one cannot fork safely), then for each try forks a worker that
runs the job (``coupled``: a durable coupled run against the lagging backend served by a
thread on 127.0.0.1 with its checkpoints on disk; ``mc``: a Monte Carlo run) with its durable
writes hooked: at the write numbered ``kill_at`` the worker SIGKILLs itself before the write,
half-way through it (a torn write: half the bytes written and fsync'd) or just after it. With
``truncate``, after each kill the file written last in the run's directory is cut at a random
byte, as a torn write of a file system that reorders would leave it. Tries go on (a resume when
the run has begun) until ``kills`` kills were made, and one more runs the run to its end.
Seeded: the same plan makes the same kills. Writes ``{"sessions": [dirs], "kills": n, ...}`` to
``PLAN.json.out``.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import sixdof_jax  # noqa: E402,F401  (imports only: no backend before the fork)
from sixdof_jax.cfd import runlog  # noqa: E402
from sixdof_jax.montecarlo import manifest, runner  # noqa: E402


def _hook(real, state, atomic):
    def write(path, data):
        if not data:  # nothing written: no point to kill at
            return real(path, data)
        if state["n"] == state["kill_at"]:
            if state["mode"] == "torn":
                body = "".join(x + "\n" for x in data) if isinstance(data, list) else data
                body = body.encode() if isinstance(body, str) else bytes(body)
                target = f"{path}.tmp" if atomic else path
                with open(target, "wb" if atomic else "ab") as fh:
                    fh.write(body[: len(body) // 2])
                    fh.flush()
                    os.fsync(fh.fileno())
            if state["mode"] != "after":
                os.kill(os.getpid(), signal.SIGKILL)
        real(path, data)
        if state["n"] == state["kill_at"]:
            os.kill(os.getpid(), signal.SIGKILL)
        state["n"] += 1
    return write


def _coupled(run, ck, resume, p):
    import dataclasses

    import jax.numpy as jnp

    from oracles.wire.backends import make_backend
    from oracles.wire.server import OracleServer
    from sixdof_jax.aero.callback import Callback
    from sixdof_jax.aero.remote import RemoteOracle
    from sixdof_jax.io import load_case

    server = OracleServer(lambda: make_backend("lagging", tau_s=2e-3), name="lagging",
                          checkpoint_dir=ck, log=lambda *a: None).start()
    try:
        c = load_case("anf_drop")
        oracle = RemoteOracle(f"tcp://127.0.0.1:{server.address[1]}", timeout=20.0)
        model = dataclasses.replace(c.model, aero=Callback(oracle))
        x0 = dataclasses.replace(c.x0, omega_B=jnp.array([2.0, 8.0, -3.0]))
        res = runlog.run_coupled(model, x0, run, dt=c.dt, n_steps=p["n_steps"],
                                 chunk_steps=p["chunk"], resume=resume, scheme="frozen",
                                 stop_alt_m=None)
        assert res.event == "completed", res.message
    finally:
        server.stop()


def _mc(run, ck, resume, p):
    from sixdof_jax import montecarlo as mc
    from sixdof_jax.batch.dispersions import load_dispersions

    jax.config.update("jax_compilation_cache_dir", p["cache"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    case = sixdof_jax.load_case(p["case"])
    mc.run(case, load_dispersions(case), n_samples=p["n_samples"], seed=1, chunk=p["chunk"],
           out_dir=run, resume=resume, progress=False)


def _worker(p, run, ck, kill_at, mode):
    state = {"n": 0, "kill_at": kill_at, "mode": mode}
    if p["job"] == "coupled":
        runlog._append = _hook(runlog._append, state, False)
        runlog.atomic_write = _hook(runlog.atomic_write, state, True)
        resume = os.path.exists(os.path.join(run, runlog.RUN_FILE))
        _coupled(run, ck, resume, p)
    else:
        runner.atomic_write = _hook(runner.atomic_write, state, True)
        manifest.atomic_write = _hook(manifest.atomic_write, state, True)
        resume = os.path.exists(os.path.join(run, "manifest.json"))
        _mc(run, ck, resume, p)


def _fork(p, run, ck, kill_at, mode, timeout=240.0):
    """Run one try in a forked worker; its wait status (a signal number is negative)."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            _worker(p, run, ck, kill_at, mode)
            code = 0
        except BaseException as e:  # noqa: BLE001 - reported by the exit status
            print(f"worker: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        os._exit(code)
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
        time.sleep(0.005)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    raise SystemExit(f"a try ran past {timeout} s")


def _truncate_last(run, rng):
    files = [os.path.join(d, f) for d, _, fs in os.walk(run) for f in fs]
    if not files:
        return None
    last = max(files, key=lambda f: os.stat(f).st_mtime_ns)
    size = os.path.getsize(last)
    cut = rng.randrange(0, size) if size else 0
    with open(last, "r+b") as fh:
        fh.truncate(cut)
    return [os.path.relpath(last, run), size, cut]


def main(plan_path):
    with open(plan_path) as fh:
        p = json.load(fh)
    rng = random.Random(p["seed"])
    root = p["root"]
    ref = os.path.join(root, "ref")
    if _fork(p, ref, os.path.join(root, "ck_ref"), -1, "none") != 0:
        raise SystemExit("the uninterrupted run failed")
    kills, sessions, cuts, tries = 0, [], [], 0
    while kills < p["kills"]:
        s = len(sessions)
        run, ck = os.path.join(root, f"s{s}"), os.path.join(root, f"ck{s}")
        for _ in range(4 * p["kills"] + 10):
            tries += 1
            # once enough kills are made, the next try runs to the end
            kill_at = rng.randrange(0, p["max_kill_at"]) if kills < p["kills"] else -1
            rc = _fork(p, run, ck, kill_at, rng.choice(("before", "torn", "after")))
            if rc == 0:
                break
            if rc != -signal.SIGKILL:
                raise SystemExit(f"a try in {run} failed with exit status {rc}")
            kills += 1
            if p.get("truncate") and kills % 2 == 0:  # every other kill
                cuts.append(_truncate_last(run, rng))
        else:
            raise SystemExit(f"{run} did not complete")
        sessions.append(run)
    with open(plan_path + ".out", "w") as fh:
        json.dump({"ref": ref, "sessions": sessions, "kills": kills, "tries": tries,
                   "cuts": cuts}, fh)


if __name__ == "__main__":
    main(sys.argv[1])
