"""Compile and first run of one trajectory, each in a fresh process, split into JAX's phases.

For each program (NESC case 6 with the frozen scheme, as ``bench_propagate.py`` runs it, and
with the standard scheme of its case file; the SIAD shot ``siad_2643``), a new Python process
imports the project, times its first call (wall and CPU seconds), and reads JAX's own
compile-phase events: tracing, lowering to StableHLO, XLA's compile. Then the median run
time after compile. The persistent compilation cache is off, so every round compiles.

With ``--baseline DIR`` (a checkout of another version of the project, for example
``git worktree add /tmp/before HEAD~3``) each round runs that version too, taking turns with
this one, so that before and after are timed under the same load.

    python benchmarks/bench_compile.py [--rounds 3] [--baseline DIR]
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
PROGRAMS = ("frozen", "standard", "siad")

_CHILD = r"""
import json, statistics, sys, time
from collections import defaultdict
sys.path.insert(0, {bench!r})
from _timing import start_jax
start_jax()  # as the sixdof command: the small-loop option, double precision
import jax
import sixdof_jax
from jax import monitoring
phases = defaultdict(float)
def listen(name, secs, **_):
    phases[name.rsplit("/", 1)[-1]] += secs
monitoring.register_event_duration_secs_listener(listen)
which = {which!r}
if which == "siad":
    case = sixdof_jax.load_case("siad_2643")
    run = lambda: sixdof_jax.run_case(case).x_end
else:
    from bench_propagate import DT, N_STEPS, SAVE_EVERY, nesc06
    propagate = sixdof_jax.propagate
    model, x0 = nesc06()
    run = lambda: propagate(model, x0, dt=DT, n_steps=N_STEPS, save_every=SAVE_EVERY,
                            scheme=which)
phases.clear()
t, c = time.perf_counter(), time.process_time()
jax.block_until_ready(run())
out = {{"wall": time.perf_counter() - t, "cpu": time.process_time() - c, **phases}}
times = []
for _ in range(15):
    t = time.perf_counter()
    jax.block_until_ready(run())
    times.append(time.perf_counter() - t)
out["run"] = statistics.median(times)
print(json.dumps(out))
"""

_PHASES = (("wall", "first call s"), ("cpu", "CPU s"), ("jaxpr_trace_duration", "trace s"),
           ("jaxpr_to_mlir_module_duration", "lower s"), ("backend_compile_duration", "XLA s"))


def child(root: Path, which: str) -> dict:
    env = {**os.environ, "SIXDOF_JAX_CACHE": "off",
           "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    code = _CHILD.format(bench=str(REPO / "benchmarks"), which=which)
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=600, cwd=root)
    if r.returncode:
        raise RuntimeError(f"{which} under {root} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--baseline", type=Path, default=None,
                    help="a checkout of another version, timed taking turns with this one")
    args = ap.parse_args(argv)
    if args.baseline is not None and not (args.baseline / "sixdof_jax").is_dir():
        ap.error(f"--baseline {args.baseline}: no sixdof_jax package there")
    versions = [("this", REPO)] + ([("baseline", args.baseline)] if args.baseline else [])
    runs = {(v, w): [] for v, _ in versions for w in PROGRAMS}
    for _ in range(max(1, args.rounds)):
        for w in PROGRAMS:
            for v, root in versions:
                runs[v, w].append(child(root, w))
    hdr = (f"{'program':22s} {'version':9s} "
           + " ".join(f"{h:>12s}" for _, h in _PHASES) + f" {'run ms':>9s}")
    print(f"# compile + first run in a fresh process, medians of {args.rounds}; "
          f"load average {os.getloadavg()[0]:.2f} at the end")
    print(hdr)
    print("-" * len(hdr))
    names = {"frozen": "NESC 6, frozen", "standard": "NESC 6, standard", "siad": "SIAD shot"}
    for w in PROGRAMS:
        for v, _ in versions:
            rs = runs[v, w]
            med = lambda k: statistics.median(r.get(k, float("nan")) for r in rs)  # noqa: E731
            print(f"{names[w]:22s} {v:9s} " + " ".join(f"{med(k):12.2f}" for k, _ in _PHASES)
                  + f" {1e3 * med('run'):9.2f}")
    print("# issue aim: compile + first run of one trajectory < 2 s")


if __name__ == "__main__":
    main()
