"""Where a coupled step's time goes with OpenFOAM behind the socket (docs/openfoam.md).

Runs the shipped case ``openfoam_diamond`` (or ``--case``) for ``--steps`` coupled steps with
``propagate_coupled`` through a ``RemoteOracle`` to a ``python -m oracles.wire.server
--oracle openfoam`` child process on 127.0.0.1, and splits each step (after the first, which
holds the compile and the static start) into

* **solver**: the ``rhoCentralDyMFoam`` run of the interval (its start-up included), timed by
  the backend around the program (``wall_solver_s`` of the step's diagnostics);
* **file I/O**: the rest of the backend's call: the motion table, ``controlDict``, reading the
  function object's files, removing the old time directory;
* **socket + encoding**: the client's round trip minus the backend's call (JSON encoding and
  decoding on both sides, the loopback socket, the server's checks);
* **propagator**: the JAX side between two requests (the RK4 step, the next substep poses).

Baseline in the same run: the same number of solver steps as one straight ``rhoCentralDyMFoam``
run (no restarts), so the restart-per-interval cost shows against it. Prints medians per step,
the coupling overhead (file I/O + socket + encoding) as a fraction of the solver's time, the
``uptime`` load and the commit.

    python benchmarks/bench_openfoam.py --steps 12
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


class Timed:
    """An oracle wrapper that stamps each call's entry and exit (client side)."""

    def __init__(self, inner):
        self.inner = inner
        self.calls = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def evaluate(self, request):
        t0 = time.perf_counter()
        reply = self.inner.evaluate(request)
        self.calls.append((int(request.step), t0, time.perf_counter()))
        return reply


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default="openfoam_diamond")
    p.add_argument("--steps", type=int, default=12)
    args = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import sixdof_jax as sj
    from oracles.coordinator import ServerProcess
    from oracles.openfoam.adapter import OpenFoamAdapter
    from oracles.openfoam.project import copy_case
    from sixdof_jax.aero.remote import RemoteOracle
    from sixdof_jax.cfd.coupled import propagate_coupled
    from sixdof_jax.io.coupling import case_coupling

    case = sj.load_case(args.case)
    cp = case_coupling(case)
    tmp = Path(tempfile.mkdtemp(prefix="bench_openfoam_"))
    project = copy_case(tmp / "project")
    cmd = [sys.executable, "-u", "-m", "oracles.wire.server", "--oracle", "openfoam",
           "--project", project, "--idle-timeout", "900"]
    with ServerProcess(cmd, ready_timeout=120.0, log=lambda line: None).start() as srv:
        remote = RemoteOracle(srv.address, timeout=900.0)
        timed = Timed(remote)
        model = sj.replace(case.model, "aero", sj.Callback(timed, jacobian="none"))
        w = time.perf_counter()
        tr = propagate_coupled(model, case.x0, dt=case.dt, n_steps=args.steps, coupling=cp)
        jax.block_until_ready(tr.x)
        total = time.perf_counter() - w
        diags = dict(remote.diagnostics)
        remote.close()
    calls = sorted(timed.calls)
    rows = []
    for i in range(1, len(calls) - 1):
        step, t_in, t_out = calls[i]
        d = diags[step]
        rows.append({"solver": d["wall_solver_s"],
                     "file_io": d["wall_backend_s"] - d["wall_solver_s"],
                     "socket": (t_out - t_in) - d["wall_backend_s"],
                     "propagator": calls[i + 1][1] - t_out})
    # baseline: the same solver steps in one straight run (from the static solution)
    a = OpenFoamAdapter(project, "rhoCentralDyMFoam")
    t_end, _ = a.latest_time()
    dt_fs = case.dt / cp.k
    n = cp.k * len(rows)
    T_last = np.asarray(tr.T_nd)[-1, -1]  # the grid held at the last pose sent
    a.write_motion([t_end - 1.0, t_end + n * dt_fs + 1.0], [T_last, T_last])
    a.set_control(end_time=t_end + n * dt_fs, delta_t=dt_fs, write_steps=n)
    w = time.perf_counter()
    a.advance()
    straight = (time.perf_counter() - w) / len(rows)
    med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    coupling = med["file_io"] + med["socket"]
    print(f"case {args.case}: k = {cp.k} OpenFOAM steps per coupled step, {len(rows)} steps "
          f"timed (of {args.steps}; total {total:.1f} s with the compile and the static start)")
    print(f"{'per coupled step (median)':34s} {'seconds':>10s} {'of solver':>10s}")
    for k, label in (("solver", "solver (rhoCentralDyMFoam run)"),
                     ("file_io", "file I/O (table, controlDict, FO)"),
                     ("socket", "socket + encoding"), ("propagator", "propagator (JAX)")):
        print(f"{label:34s} {med[k]:10.4f} {med[k] / med['solver']:10.2%}")
    print(f"{'baseline: same steps, one run':34s} {straight:10.4f} "
          f"{straight / med['solver']:10.2%}")
    print(f"coupling overhead (file I/O + socket + encoding) = {coupling / med['solver']:.2%} "
          f"of the solver's time; the solver's restart per interval costs "
          f"{(med['solver'] - straight) / med['solver']:.0%} of its time")
    up = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    print(f"commit {commit}; {up}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
