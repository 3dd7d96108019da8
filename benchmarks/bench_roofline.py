"""Batch throughput against a hand-written C roofline and the same physics in plain JAX.

In one run, on the same physics (ANF-like finner, linear aeroballistic aero with a Mach table
for C_A, flat Earth, constant sea-level air, RK4 with frozen aero, no ground stop) and the
same initial states (the C code's: u = 680 m/s, w = 5 + 0.001 i m/s, q = 0.1 rad/s):

* ``rk4_6dof.c`` built with gcc into a temporary directory and run with 1 and 2 OpenMP
  threads (skipped with a message when gcc or the file is absent);
* ``roofline_jax.py``, the same equations written plainly in JAX (vmap + lax.scan), imported
  from that directory and timed here on one device;
* this project on the shipped case ``sixdof_jax/data/cases/roofline.toml`` through
  ``propagate_batch``, on one CPU device and split over ``--host-devices`` CPU devices (and on
  a GPU when JAX sees one);
* with ``--memory N``: a batch of N trajectories with ``save_every = n_steps`` in chunks of
  ``--chunk`` in a child process, whose peak resident memory is printed.

Medians over ``--repeats`` (these machines are noisy: compare the ratios of one run).

The project's frozen scheme holds the aero *coefficients* over the four RK4 stages and
re-evaluates the dynamic pressure at each stage (paper section II); the C code holds the
*loads*. The final states therefore differ by the O(Δt) difference of the two schemes, which
the checksum line prints (about 1e-6 relative over 1,000 steps). ``tests/core/
test_roofline_case.py`` checks the project against an independent numpy RK4 of its own scheme
to round-off.

    python benchmarks/bench_roofline.py [--batch 4096] [--steps 1000] [--repeats 3]
        [--host-devices 2] [--roofline-dir DIR] [--memory 100000]
        [--chunks 1024,8192]

``--chunks`` adds rows for ``propagate_batch(..., chunk_size=K)``, each compared with the same
run's baseline and checked against the unchunked final states (the "vs" lines at the end).
"""

from __future__ import annotations

import os
import sys

from _timing import host_devices_arg, start_jax  # same folder

if __name__ == "__main__":  # XLA reads its options before JAX starts, so before `import jax`
    start_jax(1 if "--memory-child" in sys.argv else host_devices_arg(default=2))

import argparse
import contextlib
import importlib.util
import io
import json
import platform
import re
import resource
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import sixdof_jax as sj
from sixdof_jax.core.state import State


REPO = Path(__file__).resolve().parents[1]


def roofline_states(n):
    """The C code's initial states, batched: r = 0, v_B = (680, 0, 5 + 0.001 i), q = 1, ω = (0, 0.1, 0)."""
    i = np.arange(n)
    v = np.zeros((n, 3))
    v[:, 0], v[:, 2] = 680.0, 5.0 + 1e-3 * i
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    w = np.zeros((n, 3))
    w[:, 1] = 0.1
    return State(r_I=jnp.zeros((n, 3)), v_B=jnp.asarray(v), att=jnp.asarray(q),
                 omega_B=jnp.asarray(w))


def checksum(x: State) -> float:
    """The roofline's checksum: sum over the batch of r_x + q_y (q = [w, x, y, z])."""
    return float(np.sum(np.asarray(x.r_I[:, 0]) + np.asarray(x.att[:, 2])))


def run_c(src: Path, n, steps, repeats):
    """Build rk4_6dof.c and run it with 1 and 2 threads: {threads: (Msteps/s median, check)}."""
    gcc = shutil.which("gcc")
    if gcc is None or not src.is_file():
        print(f"# C roofline skipped: {'gcc not found' if gcc is None else f'no {src}'}")
        return {}
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "rk4"
        r = subprocess.run([gcc, "-O3", "-march=native", "-fopenmp", str(src), "-o", str(exe),
                            "-lm"], capture_output=True, text=True)
        if r.returncode:
            print(f"# C roofline skipped: gcc failed: {r.stderr.strip()[:300]}")
            return {}
        for threads in (1, 2):
            rates, cpu, check = [], [], None
            for _ in range(repeats):
                c0 = _children_cpu()
                p = subprocess.run([str(exe), str(n), str(steps)], capture_output=True,
                                   text=True, env={**os.environ, "OMP_NUM_THREADS": str(threads)},
                                   timeout=600)
                cpu.append(_children_cpu() - c0)
                rates.append(float(re.search(r"Msteps_per_s=([\d.]+)", p.stdout).group(1)))
                check = float(re.search(r"check=(\S+)", p.stdout).group(1))
            # the CPU time includes the C program's own setup: a slight underestimate
            out[threads] = (statistics.median(rates) * 1e6, check,
                            n * steps / statistics.median(cpu))
    return out


def _children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def median_rates(fn, work, repeats):
    """(work / median wall s, work / median process CPU s) of ``fn()`` over ``repeats``.

    The CPU figure (all threads of this process) is what the run costs whatever else the
    machine is doing; on a loaded machine the wall figure mostly measures the others.
    """
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn())
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return work / statistics.median(wall), work / statistics.median(cpu)


def load_plain_jax(path: Path):
    """Import roofline_jax.py (it runs itself once on import: at a tiny size here)."""
    if not path.is_file():
        print(f"# plain-JAX roofline skipped: no {path}")
        return None
    argv = sys.argv
    sys.argv = [str(path), "8", "2"]
    try:
        spec = importlib.util.spec_from_file_location("roofline_jax", path)
        mod = importlib.util.module_from_spec(spec)
        with contextlib.redirect_stdout(io.StringIO()):
            spec.loader.exec_module(mod)
    finally:
        sys.argv = argv
    return mod


def time_plain_jax(mod, n, steps, repeats, device):
    s0 = jnp.zeros((n, 13)).at[:, 3].set(680.0).at[:, 5].set(5.0 + 1e-3 * jnp.arange(n))
    s0 = jax.device_put(s0.at[:, 6].set(1.0).at[:, 11].set(0.1), device)
    f = jax.jit(jax.vmap(mod.run, in_axes=(0, None)), static_argnums=1)
    t = time.perf_counter()
    out = jax.block_until_ready(f(s0, steps))
    first = time.perf_counter() - t
    rate, cpu_rate = median_rates(lambda: f(s0, steps), n * steps, repeats)
    return rate, cpu_rate, first, float(jnp.sum(out[:, 0] + out[:, 8])), np.asarray(out)


def time_project(case, x0, steps, repeats, devices, chunk_size=None):
    run = lambda: propagate_batch_end(case, x0, steps, devices, chunk_size)  # noqa: E731
    t = time.perf_counter()
    x_end = jax.block_until_ready(run())
    first = time.perf_counter() - t
    rate, cpu_rate = median_rates(run, x0.r_I.shape[0] * steps, repeats)
    return rate, cpu_rate, first, x_end


def propagate_batch_end(case, x0, steps, devices, chunk_size=None):
    """The final states of ``propagate_batch`` on ``devices``, in chunks of ``chunk_size``."""
    x0 = jax.device_put(x0, devices[0]) if len(devices) == 1 else x0
    return sj.propagate_batch(case.model, x0, dt=case.dt, n_steps=steps, save_every=steps,
                              scheme=case.scheme, stop_alt_m=None, devices=devices,
                              chunk_size=chunk_size).x_end


def memory_child(n, steps, chunk):
    """Run n trajectories in chunks in this (fresh) process; print the peak RSS as JSON."""
    case = sj.load_case("roofline")
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    t = time.perf_counter()
    x_end = jax.block_until_ready(propagate_batch_end(case, roofline_states(n), steps,
                                                      jax.devices()[:1], chunk))
    el = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB
    print(json.dumps({"n": n, "steps": steps, "chunk": chunk, "peak_GiB": peak,
                      "before_GiB": rss0, "wall_s": el,
                      "finite": bool(np.all(np.isfinite(np.asarray(x_end.r_I))))}))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--host-devices", type=int, default=2,
                    help="CPU devices for the split run (sets XLA_FLAGS before JAX starts)")
    ap.add_argument("--roofline-dir", type=Path, default=None,
                    help="where rk4_6dof.c and roofline_jax.py are (default: shared/bench/"
                         "roofline beside the repository root, else the first shared/bench/"
                         "roofline above it)")
    ap.add_argument("--memory", type=int, default=0, metavar="N",
                    help="also run N trajectories (save_every = n_steps) in chunks and print "
                         "the peak memory (a child process)")
    ap.add_argument("--chunk", type=int, default=8192, help="chunk size for --memory")
    ap.add_argument("--memory-steps", type=int, default=100,
                    help="steps for --memory (the peak does not grow with them)")
    ap.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--chunks", default="",
                    help="extra project rows, comma-separated chunk sizes of propagate_batch, "
                         "each run on 1 device and on the host devices, e.g. '1024,8192'")
    args = ap.parse_args(argv)
    if args.memory_child:
        return memory_child(args.memory, args.steps, args.chunk)

    N, S, R = args.batch, args.steps, args.repeats
    if args.roofline_dir is None:
        args.roofline_dir = REPO.parent / "shared" / "bench" / "roofline"
        for up in REPO.parents:
            if not args.roofline_dir.is_dir() and (up / "shared" / "bench" / "roofline").is_dir():
                args.roofline_dir = up / "shared" / "bench" / "roofline"
    rows = []  # (what, device, traj-steps/s, traj-steps per CPU s, first call s)
    c = run_c(args.roofline_dir / "rk4_6dof.c", N, S, R)
    for threads, (rate, _, cpu_rate) in sorted(c.items()):
        rows.append((f"C roofline, {threads} OpenMP thread{'s' * (threads > 1)}", "cpu", rate,
                     cpu_rate, None))

    cpus = jax.devices("cpu")
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:
        gpus = []
    mod = load_plain_jax(args.roofline_dir / "roofline_jax.py")
    plain = {}
    if mod is not None:
        for dev in [cpus[0], *gpus[:1]]:
            rate, cpu_rate, first, chk, out = time_plain_jax(mod, N, S, R, dev)
            plain[dev.platform] = (rate, chk, out, cpu_rate)
            rows.append(("plain JAX (roofline_jax.py), 1 device", str(dev), rate, cpu_rate,
                         first))

    case = sj.load_case("roofline")
    x0 = roofline_states(N)
    proj = {}
    configs = [("1 device", cpus[:1])]
    if len(cpus) > 1:
        configs.append((f"{len(cpus)} host devices", cpus))
    if gpus:
        configs.append(("1 GPU", gpus[:1]))
    for label, devs in configs:
        rate, cpu_rate, first, x_end = time_project(case, x0, S, R, devs)
        proj[label] = (rate, x_end, cpu_rate)
        rows.append((f"sixdof_jax roofline.toml, {label}", ", ".join(map(str, devs)), rate,
                     cpu_rate, first))
    for chunk in filter(None, args.chunks.split(",")):
        for label, devs in configs:
            rate, cpu_rate, first, x_end = time_project(case, x0, S, R, devs, int(chunk))
            name = f"chunks of {chunk}"
            proj[f"{name}, {label}"] = (rate, x_end, cpu_rate)
            rows.append((f"  {name}, {label}", ", ".join(map(str, devs)), rate, cpu_rate,
                         first))

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"# roofline physics, batch {N} x {S} steps; jax {jax.__version__}, "
          f"{os.cpu_count()} CPUs, {platform.machine()}; medians of {R}; load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (at the end of the run)")
    ref_c2 = c.get(2, (None,))[0]
    ref_j = plain.get("cpu", (None,))[0]
    hdr = (f"{'run':44s} {'device':22s} {'traj-steps/s':>12s} {'per CPU s':>10s} "
           f"{'first call s':>12s} {'x C 2 thr':>9s} {'x plain JAX':>11s}")
    print(hdr)
    print("-" * len(hdr))
    for what, dev, rate, cpu_rate, first in rows:
        rc = f"{rate / ref_c2:9.2f}" if ref_c2 else f"{'-':>9s}"
        rj = f"{rate / ref_j:11.2f}" if ref_j else f"{'-':>11s}"
        fs = f"{first:12.2f}" if first is not None else f"{'-':>12s}"
        print(f"{what:44s} {dev[:22]:22s} {rate:12.3e} {cpu_rate:10.3e} {fs} {rc} {rj}")
    print("# traj-steps/s: wall clock; per CPU s: trajectory-steps per second of CPU time of "
          "all threads (what a run costs whatever else the machine runs)")
    two = next((v for k, v in proj.items() if k.endswith("host devices")), None)
    if ref_c2 and two is not None:
        print(f"# issue aim, >= 0.5x C on 2 threads with 2 host devices: "
              f"{two[0] / ref_c2:.2f}x")
    if ref_j:
        print(f"# issue aim, >= 1x plain JAX on 1 device: {proj['1 device'][0] / ref_j:.2f}x "
              f"(per CPU s: {proj['1 device'][2] / plain['cpu'][3]:.2f}x)")

    # agreement with the roofline's physics (same initial states)
    x1 = proj["1 device"][1]
    chk = checksum(x1)
    print(f"\n# checksum sum(r_x + q_y): sixdof_jax {chk:.9e}", end="")
    if 1 in c:
        print(f", C {c[1][1]:.9e} (relative difference {abs(chk / c[1][1] - 1):.1e}, the "
              "O(dt) difference of frozen coefficients vs frozen loads)", end="")
    print()
    if "cpu" in plain:
        out = plain["cpu"][2]
        got = np.concatenate([np.asarray(a) for a in (x1.r_I, x1.v_B, x1.att, x1.omega_B)], 1)
        scale = np.array([300.0] * 3 + [680.0] * 3 + [1.0] * 7)
        print(f"# max |sixdof_jax - plain JAX| over the batch, scaled (r/300 m, v/680 m/s, q, "
              f"omega): {np.max(np.abs(got - out) / scale):.1e}")
    for label, (_, x, _) in proj.items():
        if label != "1 device":  # every other project row against the default, 1 device
            d = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                    for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(x1)))
            print(f"# {label} vs 1 device: max abs difference {d:.1e}")

    if args.memory:
        cmd = [sys.executable, __file__, "--memory-child", "--memory", str(args.memory),
               "--steps", str(args.memory_steps), "--chunk", str(args.chunk)]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
        if r.returncode:
            print(f"# memory run failed: {r.stderr.strip()[-500:]}")
        else:
            m = json.loads(r.stdout.strip().splitlines()[-1])
            print(f"# memory: {m['n']} trajectories x {m['steps']} steps, save_every = n_steps, "
                  f"chunks of {m['chunk']}, 1 device: peak RSS {m['peak_GiB']:.2f} GiB "
                  f"(process before the run {m['before_GiB']:.2f} GiB), {m['wall_s']:.1f} s, "
                  f"finite: {m['finite']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
