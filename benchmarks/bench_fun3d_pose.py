"""Cost of sending the coupled driver's substep pose over the socket, per step, by k.

A step of the coupled driver (``sixdof_jax/cfd/coupled.py``) carries the CFD pose plus k
substeps: ``sub_T_nd`` (k, 4, 4), ``sub_R_OF`` (k, 3, 3), four (k, 3)/(k,) arrays and the jets'
``jet_p0``/``jet_PR``/``jet_TR`` (k, n_jets) — what a FUN3D server reads. This measures one
request/reply round trip on loopback (client JSON encode, send, server decode and pose checks,
the ANF surrogate, encode, reply) with that pose for k = 1, 4, 16, 64 and two jets, against the
same step without a pose (the baseline, measured in the same run), and the frame's size.

The server is ``oracles.wire.server.OracleServer`` serving ``anf`` in a thread of this process
(numpy only, no JAX). Medians and 99th percentiles over ``--steps`` round trips.

    python benchmarks/bench_fun3d_pose.py [--steps 400]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from oracles.interface import FlightCondition, OracleRequest  # noqa: E402
from oracles.wire import protocol as P  # noqa: E402
from oracles.wire.backends import make_backend  # noqa: E402
from oracles.wire.client import WireClient  # noqa: E402
from oracles.wire.server import OracleServer  # noqa: E402

FC = FlightCondition(2.0, 0.01, 0.002, 0.0102, 2.8e5, 1.225, 340.3, 680.6, 1.4e6, 0.0, 0.001, 0.0)


def pose(k, n_jets=2, seed=0):
    """A CoupledPose-shaped dict of random doubles (17 significant digits on the wire)."""
    r = np.random.default_rng(seed)
    p = {"R_OF": r.normal(size=(3, 3)), "omega_rel_F": r.normal(size=3), "r_O": r.normal(size=3),
         "r_g_O": r.normal(size=3), "v_g_O": r.normal(size=3), "r_O_nd": r.normal(size=3),
         "r_g_O_nd": r.normal(size=3), "v_g_O_nd": r.normal(size=3),
         "omega_rel_F_nd": r.normal(size=3), "t_nd": r.normal(size=()),
         "sub_t_nd": r.normal(size=k), "sub_T_nd": r.normal(size=(k, 4, 4)),
         "sub_R_OF": r.normal(size=(k, 3, 3)), "sub_r_g_O_nd": r.normal(size=(k, 3)),
         "sub_v_g_O_nd": r.normal(size=(k, 3)), "sub_omega_rel_F_nd": r.normal(size=(k, 3)),
         "jet_p0": r.normal(size=(k, n_jets)), "jet_PR": r.normal(size=(k, n_jets)),
         "jet_TR": r.normal(size=(k, n_jets))}
    return p


def measure(client, req, steps):
    times = []
    for n in range(steps):
        t0 = time.perf_counter()
        client.step(req, n)
        times.append(time.perf_counter() - t0)
    times.sort()
    return statistics.median(times) * 1e6, times[int(0.99 * (len(times) - 1))] * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args(argv)
    server = OracleServer(lambda: make_backend("anf"), name="anf", log=lambda *a: None).start()
    try:
        client = WireClient(server.address)
        client.init()
        rows = []
        base = OracleRequest(t=0.0, step=0, dt=1e-3, fc=FC)
        measure(client, base, 50)  # warm-up
        b_med, b_p99 = measure(client, base, args.steps)
        size = len(P.encode({"type": "step", "step": 0, "t": 0.0, "dt": 1e-3, "fc": list(FC)}))
        rows.append(("no pose (baseline)", size, b_med, b_p99))
        for k in (1, 4, 16, 64):
            req = base._replace(pose=pose(k))
            msg = {"type": "step", "step": 0, "t": 0.0, "dt": 1e-3, "fc": list(FC),
                   "pose": {a: v.tolist() for a, v in req.pose.items()}}
            med, p99 = measure(client, req, args.steps)
            rows.append((f"k = {k}", len(P.encode(msg)), med, p99))
        client.close()
    finally:
        server.stop()
    print(f"# {platform.node()} python {platform.python_version()}, load "
          f"{os.getloadavg()[0]:.1f}, {args.steps} round trips each")
    print("| step | frame bytes | median µs | p99 µs | median / baseline |")
    print("|---|---|---|---|---|")
    for name, size, med, p99 in rows:
        print(f"| {name} | {size} | {med:.0f} | {p99:.0f} | {med / b_med:.2f} |")


if __name__ == "__main__":
    main()
