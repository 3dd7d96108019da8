"""XLA:CPU's small-loop option (docs/speed.md): run time with and without it.

The ``sixdof`` command sets the option, a Python program opts in with
``sixdof_jax.config.small_loops()``, and ``SIXDOF_JAX_SMALL_LOOP_BYTES`` chooses the threshold
or turns it off; each child here opts in with the setting under test. The option is read once
per process, so each setting runs in its own child process; the
settings take turns (``--rounds``), so a change in the machine's load falls on all of them.
Each child times, after its compile:

* NESC case 6 (WGS-84 + J2, US76, drag; 3,000 steps), one trajectory;
* the SIAD shot (``siad_2643``: 1,337 steps, SIAD surrogate aero), one trajectory;
* the roofline case (``roofline``, 1,000 steps) as a vmapped batch of each ``--batches`` size
  on one device,

and says whether XLA compiled the step loop as one function ("small call": the option took
effect). The table gives medians over the rounds and the ratio to ``off`` (XLA's own default
threshold, 1 KiB) for each setting.

    python benchmarks/bench_small_loops.py [--settings off,1048576,1073741824]
        [--batches 1,16,256,4096] [--rounds 2] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def child(batches, repeats):
    import time

    from _timing import start_jax  # same folder

    start_jax()  # the option as SIXDOF_JAX_SMALL_LOOP_BYTES sets it, double precision
    import jax
    import numpy as np

    import sixdof_jax as sj
    from bench_roofline import roofline_states  # same folder

    def timed(f, *args):
        t = time.perf_counter()
        c = jax.jit(f).lower(*args).compile()
        jax.block_until_ready(c(*args))
        first = time.perf_counter() - t
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(c(*args))
            ts.append(time.perf_counter() - t)
        return {"first_s": first, "run_s": float(np.median(ts)),
                "hoisted": "xla_cpu_small_call" in c.as_text()}

    out = {}
    for name in ("nesc_06", "siad_2643"):
        case = sj.load_case(name)

        def one(model, x0, case=case):
            return sj.propagate(model, x0, dt=case.dt, n_steps=case.n_steps,
                                save_every=case.save_every, scheme=case.scheme,
                                stop_alt_m=case.stop_alt_m).x_end

        out[f"{name}, 1 trajectory"] = timed(one, case.model, case.x0) | {"steps": case.n_steps}
    case = sj.load_case("roofline")
    for b in batches:
        def batch(model, x0):
            return jax.vmap(lambda x: sj.propagate(model, x, dt=case.dt, n_steps=case.n_steps,
                                                   save_every=case.n_steps, scheme=case.scheme,
                                                   stop_alt_m=None).x_end)(x0)

        out[f"roofline, batch {b}"] = (timed(batch, case.model, roofline_states(b))
                                       | {"steps": case.n_steps * b})
    print(json.dumps(out))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default="off,1048576,1073741824",
                    help="comma-separated values of SIXDOF_JAX_SMALL_LOOP_BYTES")
    ap.add_argument("--batches", default="1,16,256,4096")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    if args.child:
        return child(batches, args.repeats)

    settings = args.settings.split(",")
    results = {s: [] for s in settings}
    for _ in range(args.rounds):
        for s in settings:
            env = {**os.environ, "SIXDOF_JAX_SMALL_LOOP_BYTES": s}
            env.pop("XLA_FLAGS", None)  # as a user runs it: one device, the option as set
            env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
            p = subprocess.run([sys.executable, __file__, "--child", "--batches", args.batches,
                                "--repeats", str(args.repeats)], env=env, check=True,
                               capture_output=True, text=True, timeout=1800)
            results[s].append(json.loads(p.stdout.strip().splitlines()[-1]))

    load = os.getloadavg()
    print(f"# SIXDOF_JAX_SMALL_LOOP_BYTES per setting, {args.rounds} rounds taking turns, "
          f"medians; {os.cpu_count()} CPUs; load average {load[0]:.2f} {load[1]:.2f} "
          f"(at the end)")
    hdr = (f"{'run':28s} {'setting':>10s} {'one loop':>8s} {'first call s':>12s} "
           f"{'run ms':>9s} {'us/traj-step':>12s} {'x off':>6s}")
    print(hdr)
    print("-" * len(hdr))
    base = settings[0]
    for what in results[base][0]:
        ref = statistics.median(r[what]["run_s"] for r in results[base])
        for s in settings:
            rs = [r[what] for r in results[s]]
            run = statistics.median(r["run_s"] for r in rs)
            first = statistics.median(r["first_s"] for r in rs)
            hoisted = "yes" if all(r["hoisted"] for r in rs) else (
                "no" if not any(r["hoisted"] for r in rs) else "mixed")
            print(f"{what:28s} {s:>10s} {hoisted:>8s} {first:12.2f} {run * 1e3:9.2f} "
                  f"{run / rs[0]['steps'] * 1e6:12.3f} {ref / run:6.2f}")
    print(f"# x off: speed relative to the first setting ({base}); 'one loop': XLA compiled "
          f"the step loop as one function")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
