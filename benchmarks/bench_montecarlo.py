"""Monte Carlo speed: ``sixdof montecarlo`` of the shipped SIAD set, whole process, against the
batch core's rate on the same samples, all in one run.

Rows (one table, the same samples and devices throughout):

* ``sixdof montecarlo siad_2643_mc --samples N`` as a user runs it (a child process through
  the ``sixdof`` entry point: import, case, sampling, every chunk, outputs), with a fresh
  persistent compilation cache (**cold**) and then again with that cache (**warm**); its peak
  resident memory (the child's own ``ru_maxrss``, printed by it at exit); first with its
  programs traced on every run (``SIXDOF_JAX_EXPORTED=off``: only their compiles cached, the
  state before :mod:`sixdof_jax.batch.kept`), then as shipped (kept ``jax.export`` programs);
  the four runs' ``samples.csv`` are compared byte for byte;
* in this process, warm: the runner (:func:`sixdof_jax.montecarlo.run`, in memory, no plots)
  and, as the rate baseline, :func:`~sixdof_jax.batch.propagate_batch` of the same dispersed
  samples in the same chunks at ``save_every = n_steps`` (the trajectory's start and end
  only: the core's rate, with no outcome at all); the runner's rate over the baseline's is
  the aim's ratio (>= 0.9).

Aims (issue 22): whole process < 6 s warm, < 12 s cold, < 1 GiB; runner >= 0.9x baseline.
The machine's load (``uptime``) and the git commit are printed: on a shared machine the
times scale with the load, the ratios less so::

    python benchmarks/bench_montecarlo.py [--samples 10000] [--host-devices N]

``--host-devices`` (default: one per core, as the command uses) sets this process's devices;
the command picks its own (one per core).
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # XLA reads its options before JAX starts, so before `import jax`
    from _timing import host_devices_arg, start_jax  # same folder

    start_jax(host_devices_arg(default=len(os.sched_getaffinity(0))
                               if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))

import argparse
import platform
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import sixdof_jax as sj
from sixdof_jax import montecarlo as mc
from sixdof_jax.batch import propagate_batch
from sixdof_jax.batch.dispersions import load_dispersions
from sixdof_jax.montecarlo import chunks

ROOT = Path(__file__).resolve().parents[1]
CASE = "siad_2643_mc"


def cli(args, cache: Path, **extra_env) -> tuple[float, float, str]:
    """``sixdof ARGS`` in a child process, the console entry a user runs (``python -m
    sixdof_jax.cli``): (wall s, peak RSS GiB from the child's own rusage, stdout)."""
    env = dict(os.environ, SIXDOF_JAX_CACHE=str(cache), **extra_env)
    env.pop("XLA_FLAGS", None)  # the command's own choice of devices, as a user gets it
    t = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen([sys.executable, "-m", "sixdof_jax.cli", *args], env=env,
                             stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    if p.returncode not in (0, 1):
        raise RuntimeError(f"sixdof {' '.join(args)} failed ({p.returncode}):\n"
                           f"{stderr[-3000:]}")
    return wall, usage.ru_maxrss / (1 << 20), stdout


def interleaved(fns, repeats: int) -> list[float]:
    """Median wall time of each of ``fns``, timed in turn ``repeats`` times."""
    out = [[] for _ in fns]
    for _ in range(repeats):
        for f, o in zip(fns, out):
            t = time.perf_counter()
            jax.block_until_ready(f())
            o.append(time.perf_counter() - t)
    return [statistics.median(o) for o in out]


def baseline(case, disp, n, seed, chunk):
    """propagate_batch of the runner's samples, chunk by chunk, at save_every = n_steps."""
    targets = tuple(d.target for d in disp if not d.target.startswith("initial."))
    inputs = []
    for s in range(0, n, chunk):
        idx = np.minimum(np.arange(s, s + chunk), n - 1)
        _, changes, xb = chunks.dispersed(case, disp, seed, idx)
        inputs.append((sj.replace(case.model, changes), xb))
    axes = chunks._axes(case.model, targets)

    def run():
        return [propagate_batch(m, x, model_axes=axes, x0_axes=0, dt=case.dt,
                                n_steps=case.n_steps, save_every=case.n_steps,
                                scheme=case.scheme, t0=case.t0, t_final=case.t_final,
                                stop_alt_m=case.stop_alt_m).x_end for m, x in inputs]
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=5, help="in-process timings (median)")
    ap.add_argument("--host-devices", type=int, default=None)
    args = ap.parse_args(argv)
    N = args.samples
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip() or "?"
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                            "sixdof_jax", "benchmarks"], capture_output=True,
                           text=True).stdout.strip()
    case = sj.load_case(CASE)
    disp = load_dispersions(case)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"{len(jax.devices())} JAX devices here, jax {jax.__version__}, commit {commit}"
          f"{' (+ uncommitted changes)' if dirty else ''}")
    print(f"# case {case.name}: {case.n_steps} steps of {case.dt:g} s, {len(disp)} dispersed "
          f"quantities, {N} samples, seed {args.seed}")
    print(f"# load before: {os.getloadavg()}")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cmd = ["montecarlo", CASE, "--samples", str(N), "--seed", str(args.seed),
               "--no-plots", "--no-progress"]
        # before: the programs traced on every run, only their compiles cached
        # (SIXDOF_JAX_EXPORTED=off); after: kept as jax.export programs (batch/kept.py)
        traced = dict(SIXDOF_JAX_EXPORTED="off")
        cold_t, rss_cold_t, _ = cli(cmd + ["--out", str(tmp / "c")], tmp / "cache_t", **traced)
        warm_t, rss_warm_t, _ = cli(cmd + ["--out", str(tmp / "d")], tmp / "cache_t", **traced)
        cold, rss_cold, text = cli(cmd + ["--out", str(tmp / "a")], tmp / "cache")
        warm, rss_warm, _ = cli(cmd + ["--out", str(tmp / "b")], tmp / "cache")
        same = all((tmp / x / "samples.csv").read_bytes() == (tmp / "a" / "samples.csv")
                   .read_bytes() for x in "bcd")
        print(f"# samples.csv of the four runs byte for byte the same: {same}")
        print("# the command said: " + text.splitlines()[0] if text else "#")

    chunk = chunks.balanced(N, mc.chunk_size(case, n_devices=len(jax.devices())),
                            len(jax.devices()))
    run_mc = lambda: mc.run(case, disp, n_samples=N, seed=args.seed,  # noqa: E731
                            progress=False).table["final_north_m"]
    run_mc()  # compile
    base = baseline(case, disp, N, args.seed, chunk)
    base()  # compile
    # interleaved (runner, baseline, runner, ...): a shared machine's load drifts
    t_mc, t_base = interleaved([run_mc, base], args.repeats)
    steps = N * case.n_steps
    print(f"# load after: {os.getloadavg()}; chunks of {chunk} ({-(-N // chunk)} chunks)")
    print(f"\n| {'what':<58} | wall s | traj-steps/s | vs baseline | peak RSS GiB |")
    print("|---|---|---|---|---|")
    rows = [("`sixdof montecarlo`, programs traced, cold cache", cold_t, rss_cold_t),
            ("`sixdof montecarlo`, programs traced, warm cache", warm_t, rss_warm_t),
            ("`sixdof montecarlo`, whole process, cold cache", cold, rss_cold),
            ("`sixdof montecarlo`, whole process, warm cache", warm, rss_warm),
            ("runner `mc.run` in process (warm)", t_mc, None),
            ("baseline: `propagate_batch`, save_every = n_steps (warm)", t_base, None)]
    for name, w, rss in rows:
        print(f"| {name:<58} | {w:.2f} | {steps / w:.3g} | {t_base / w:.2f} | "
              f"{'' if rss is None else f'{rss:.2f}'} |")
    print(f"\n# aims: warm < 6 s, cold < 12 s, < 1 GiB, runner rate >= 0.9x baseline "
          f"(here {t_base / t_mc:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
