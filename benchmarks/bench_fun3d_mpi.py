"""Cost of the MPI rank layout per step: the served fake FUN3D on ``mpiexec -n 1`` vs ``-n N``.

Each server is ``mpiexec -n N python -m oracles.wire.server --oracle fun3d`` on 127.0.0.1 with
the fake ``fun3d`` of tests/fake_fun3d (its per-step work: the ANF surrogate and a least-squares
spread of the load on 80 surface nodes, the same on every rank). A numpy wire client sends the
same ``--steps`` requests (k = 2 substeps, two jets; tests/oracles/test_fun3d.py
``_moving_requests``) and times each step from send to reply. On N ranks each step adds rank
0's broadcast of the request (JSON), the ranks' agreement before the load sum, the
``Allreduce`` of six doubles and the exchange of the outcomes; the fake's own work runs on
every rank at once. Medians and 90th percentiles; no JAX.

    python benchmarks/bench_fun3d_mpi.py [--steps 200] [--ranks 2]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from oracles.coordinator import ServerProcess  # noqa: E402
from oracles.wire.client import WireClient  # noqa: E402
from tests.oracles.test_fun3d import FAKE, MOVING, Q_REF, _moving_requests, _nml  # noqa: E402


def _mpiexec():
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else shutil.which("mpiexec")


def run(n, steps, base):
    project = base / f"n{n}"
    project.mkdir()
    (project / "fun3d.nml").write_text(_nml(1.0, tau=2.0))
    (project / "moving_body.input").write_text(MOVING)
    cmd = [_mpiexec(), "-n", str(n), sys.executable, "-u", "-m", "oracles.wire.server",
           "--oracle", "fun3d", "--project", str(project), "--set", "r_cg_grid=[5.5, 0, 0]",
           "--set", f"S_grid={math.pi / 4!r}", "--set", "L_grid=1.0", "--set",
           f"q_ref_Pa={Q_REF!r}", "--set", "jet_bc=[3, 4]"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), FAKE]))
    env.pop("FAKE_FUN3D_LOG", None)
    env.pop("FAKE_FUN3D_FAULTS", None)
    with ServerProcess(cmd, env=env, log=lambda line: None, ready_timeout=60) as srv:
        c = WireClient(srv.address, timeout=60)
        c.init({})
        out = []
        for r in _moving_requests(steps):
            t = time.perf_counter()
            c.step(r, int(r.step))
            out.append(time.perf_counter() - t)
        c.close()
    return out[1:]  # step 0 starts the solver


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--ranks", type=int, default=2)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [(n, run(n, args.steps, Path(tmp))) for n in (1, args.ranks)]
    print(f"{'ranks':>5} {'median ms':>10} {'p90 ms':>8}  ({args.steps - 1} steps, k = 2, "
          f"{os.cpu_count()} CPUs)")
    for n, t in rows:
        q = statistics.quantiles(t, n=10)
        print(f"{n:>5} {1e3 * statistics.median(t):>10.2f} {1e3 * q[-1]:>8.2f}")
    d = statistics.median(rows[1][1]) - statistics.median(rows[0][1])
    print(f"added per step on {args.ranks} ranks (median): {1e3 * d:.2f} ms")


if __name__ == "__main__":
    main()
