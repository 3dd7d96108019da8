"""Carry layouts of propagate_batch timed A/B, interleaved, on the roofline case (issue #12).

Each configuration (layout, unroll, chunk size, devices) is compiled first; then the timed
calls go round-robin over the configurations ``--rounds`` times, so that a change in the
machine's load during the run falls on all of them alike. Prints medians of wall clock and
of process CPU time, and each row's ratio to the first (the default ``vmap`` layout on the
same devices).

    python benchmarks/bench_layout.py [--batch 4096] [--steps 300] [--rounds 5]
        [--host-devices 2] [--variants vmap,batch-major,batch-major:4,vmap:1:1024]
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # XLA reads this before JAX starts
    _n = sys.argv[sys.argv.index("--host-devices") + 1] if "--host-devices" in sys.argv else "2"
    if int(_n) > 1:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --xla_force_host_platform_device_count={_n}").strip()

import argparse
import statistics
import time

import jax
import numpy as np

import sixdof_jax as sj
from bench_roofline import propagate_batch_end, roofline_states


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--host-devices", type=int, default=2)
    ap.add_argument("--variants", default="vmap,batch-major,batch-major:4,vmap:1:1024")
    args = ap.parse_args(argv)
    case = sj.load_case("roofline")
    x0 = roofline_states(args.batch)
    cpus = jax.devices("cpu")
    dev_sets = [("1 device", cpus[:1])] + ([(f"{len(cpus)} devices", cpus)] if len(cpus) > 1 else [])
    configs = []
    for dlabel, devs in dev_sets:
        for v in args.variants.split(","):
            parts = v.split(":")
            layout, unroll, chunk = parts + ["1", "0"][len(parts) - 1:]
            configs.append((f"{v}, {dlabel}", dlabel, devs, layout, int(unroll), int(chunk) or None))
    fns, ref = {}, None
    for name, _, devs, layout, unroll, chunk in configs:
        f = (lambda devs=devs, layout=layout, unroll=unroll, chunk=chunk:  # noqa: E731
             propagate_batch_end(case, x0, args.steps, devs, chunk, layout, unroll))
        t = time.perf_counter()
        out = jax.block_until_ready(f())
        fns[name] = (f, time.perf_counter() - t)
        ref = out if ref is None else ref
        d = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref)))
        print(f"# compiled {name}: first call {fns[name][1]:.1f} s, max |x_end - first row| {d:.1e}",
              flush=True)
    wall = {n: [] for n in fns}
    cpu = {n: [] for n in fns}
    for _ in range(args.rounds):
        for n, (f, _) in fns.items():
            t, c = time.perf_counter(), time.process_time()
            jax.block_until_ready(f())
            wall[n].append(time.perf_counter() - t)
            cpu[n].append(time.process_time() - c)
    work = args.batch * args.steps
    load = os.getloadavg()
    print(f"# roofline case, batch {args.batch} x {args.steps} steps, {args.rounds} interleaved "
          f"rounds, medians; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    print(f"{'variant (layout:unroll:chunk)':36s} {'traj-steps/s':>12s} {'per CPU s':>10s} "
          f"{'x default wall':>14s} {'x default CPU':>13s} {'first call s':>12s}")
    base = {}
    for name, dlabel, *_ in configs:
        w, c = work / statistics.median(wall[name]), work / statistics.median(cpu[name])
        base.setdefault(dlabel, (w, c))
        bw, bc = base[dlabel]
        print(f"{name:36s} {w:12.3e} {c:10.3e} {w / bw:14.2f} {c / bc:13.2f} {fns[name][1]:12.1f}")


if __name__ == "__main__":
    main()
