"""Propagator speed on NESC case 6 (dropped sphere, WGS-84 + J2, US76, C_D = 0.1).

Prints one table: compile time, run time per trajectory and per step, steps per second, for

* one 30 s trajectory at Δt = 0.01 s (3,000 steps), jitted;
* a vmapped batch of trajectories (initial altitude and C_D dispersed), on one device and,
  with ``--host-devices N``, split over N CPU devices by ``propagate_batch`` (XLA runs one
  program per thread, so this is how a batch uses several cores);
* the baseline measured in the same run: the same physics as a plain numpy RK4 loop
  (the way one would write it without JAX), timed on fewer steps and scaled per step;
* one SIAD shot (the shipped case ``siad_2643``: 1,337 steps, SIAD surrogate aero);
* with ``--cli``: ``sixdof run nesc_06`` as a whole process (imports, compile, outputs) on a
  cold persistent compilation cache (a fresh temporary directory), on the warm one, and with
  ``--no-cache``.

Times are medians over repeats (these machines are noisy: compare the ratios).

    python benchmarks/bench_propagate.py [--batch 1000] [--repeats 5] [--host-devices 2] [--cli]
"""

from __future__ import annotations

import os
import sys

from _timing import host_devices_arg, median_time, start_jax  # same folder

if __name__ == "__main__":  # XLA reads its options before JAX starts, so before `import jax`
    start_jax(host_devices_arg())

import argparse
import platform
import subprocess
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax import (Atmosphere, DragCoefficient, Model, NoWind, Planet, Vehicle,
                        initial_state, load_case, propagate, propagate_batch, run_case)

REPO = Path(__file__).resolve().parents[1]


def cli_times(repeats):
    """Whole-process wall times of `sixdof run nesc_06`: cold cache, warm cache, no cache."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "SIXDOF_JAX_CACHE": str(Path(tmp) / "cache"),
               "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
        env.pop("XLA_FLAGS", None)  # one device, as a user runs it

        def run(*extra):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "sixdof_jax.cli", "run", "nesc_06", "--out",
                            str(Path(tmp) / "out"), *extra], env=env, check=True,
                           capture_output=True, timeout=900)
            return time.perf_counter() - t

        out["cold cache"] = run()
        out["warm cache"] = sorted(run() for _ in range(max(1, repeats)))[max(1, repeats) // 2]
        out["--no-cache"] = run("--no-cache")
    return out

FT, SLUG = 0.3048, 14.593902937
DT, N_STEPS, SAVE_EVERY = 0.01, 3000, 10


def nesc06():
    planet = Planet.wgs84()
    veh = Vehicle.create(m_kg=SLUG, I_B_kg_m2=[3.6 * SLUG * FT**2] * 3,
                         S_m2=0.1963495 * FT**2, L_m=0.5 * FT)
    model = Model(vehicle=veh, planet=planet, atmosphere=Atmosphere.us76(), wind=NoWind(),
                  aero=DragCoefficient(C_D=jnp.asarray(0.1)))
    x0 = initial_state(planet, lat=0.0, lon=0.0, alt=30000 * FT, v_NED=[0.0, 0.0, 0.0],
                       euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
    return model, x0


def numpy_baseline(n_steps):
    """The same drop written as a plain numpy RK4 (translational + rotational, J2, US76
    troposphere, drag): what the JAX kernel replaces."""
    mu, a, J2, w_e = 3.986004418e14, 6378137.0, 1.08262982e-3, 7.292115e-5
    f = 1 / 298.257223563
    e2 = f * (2 - f)
    m, S, CD = SLUG, 0.1963495 * FT**2, 0.1
    r0 = np.array([a + 30000 * FT, 0.0, 0.0])
    y = np.concatenate([r0, np.cross([0, 0, w_e], r0)])

    def rhs(t, y):
        r, v = y[:3], y[3:]
        x_, y_, z_ = r
        r2 = r @ r
        rn = np.sqrt(r2)
        g = -mu * r / (r2 * rn)
        k = 1.5 * J2 * mu * a * a / (r2 * r2 * rn)
        zr2 = 5 * z_ * z_ / r2
        g -= k * np.array([x_ * (1 - zr2), y_ * (1 - zr2), z_ * (3 - zr2)])
        p = np.hypot(x_, y_)
        lat = np.arctan2(z_, p * (1 - e2))
        h = p * np.cos(lat) + z_ * np.sin(lat) - a * np.sqrt(1 - e2 * np.sin(lat) ** 2)
        H = 6356766.0 * h / (6356766.0 + h)
        T = 288.15 - 0.0065 * H
        rho = 101325.0 * (T / 288.15) ** (9.80665 / (287.05287 * 0.0065)) / (287.05287 * T)
        va = v - np.cross([0, 0, w_e], r)
        D = -0.5 * rho * np.linalg.norm(va) * va * S * CD / m
        return np.concatenate([v, g + D])

    t = 0.0
    for _ in range(n_steps):
        k1 = rhs(t, y)
        k2 = rhs(t + DT / 2, y + DT / 2 * k1)
        k3 = rhs(t + DT / 2, y + DT / 2 * k2)
        k4 = rhs(t + DT, y + DT * k3)
        y = y + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += DT
    return y


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline-steps", type=int, default=300)
    ap.add_argument("--host-devices", type=int, default=1,
                    help="split the batch over this many CPU devices (sets XLA_FLAGS)")
    ap.add_argument("--cli", action="store_true",
                    help="also time `sixdof run nesc_06` whole-process, cold and warm cache")
    args = ap.parse_args(argv)

    model, x0 = nesc06()
    run1 = lambda m, x: propagate(m, x, dt=DT, n_steps=N_STEPS, save_every=SAVE_EVERY)  # noqa

    t = time.perf_counter()
    jax.block_until_ready(run1(model, x0))
    compile_1 = time.perf_counter() - t
    t_1 = median_time(lambda: run1(model, x0), args.repeats)

    B = args.batch
    rng = np.random.default_rng(0)
    alt = 30000 * FT + rng.normal(0.0, 100.0, B)
    planet = model.planet
    x0s = jax.vmap(lambda h: initial_state(planet, lat=0.0, lon=0.0, alt=h, v_NED=jnp.zeros(3),
                                           euler=jnp.zeros(3), omega_B=jnp.zeros(3)))(alt)
    CDs = jnp.asarray(0.1 * (1 + 0.05 * rng.normal(size=B)))

    models = Model(vehicle=model.vehicle, planet=model.planet, atmosphere=model.atmosphere,
                   wind=model.wind, aero=DragCoefficient(C_D=CDs), rates=model.rates)
    axes = Model(vehicle=None, planet=None, atmosphere=None, wind=None,
                 aero=DragCoefficient(C_D=0), rates=model.rates)

    def batch_on(devices):
        run = lambda: propagate_batch(models, x0s, model_axes=axes, devices=devices, dt=DT,  # noqa
                                      n_steps=N_STEPS, save_every=SAVE_EVERY).x_end
        t = time.perf_counter()
        jax.block_until_ready(run())
        return time.perf_counter() - t, median_time(run, max(1, args.repeats // 2))

    compile_b, t_b = batch_on(jax.devices()[:1])
    split = None
    if len(jax.devices()) > 1:
        split = batch_on(jax.devices())

    siad = load_case("siad_2643")
    run_s = lambda: run_case(siad).x_end  # noqa: E731
    t = time.perf_counter()
    jax.block_until_ready(run_s())
    compile_s = time.perf_counter() - t
    t_s = median_time(run_s, args.repeats)

    nb = args.baseline_steps
    t_np = median_time(lambda: numpy_baseline(nb), max(1, args.repeats // 2)) * N_STEPS / nb

    rows = [
        ("numpy RK4 loop (baseline)", float("nan"), t_np, 1),
        ("sixdof_jax, 1 trajectory", compile_1, t_1, 1),
        (f"sixdof_jax, vmap batch of {B}", compile_b, t_b, B),
    ]
    if split is not None:
        rows.append((f"  same, split over {len(jax.devices())} devices", *split, B))
    print(f"# NESC case 6, {N_STEPS} steps of {DT} s; jax {jax.__version__}, "
          f"{jax.devices()[0].platform}, {os.cpu_count()} CPUs, {platform.machine()}")
    hdr = f"{'run':34s} {'compile s':>9s} {'run s':>9s} {'us/step':>9s} {'traj-steps/s':>13s} {'x baseline':>10s}"
    print(hdr)
    print("-" * len(hdr))
    base_rate = N_STEPS / t_np
    for name, c, tr, n in rows:
        rate = n * N_STEPS / tr
        print(f"{name:34s} {c:9.2f} {tr:9.4f} {1e6 * tr / (n * N_STEPS):9.3f} "
              f"{rate:13.3e} {rate / base_rate:10.1f}")
    print(f"\n# one SIAD shot (siad_2643, {siad.n_steps} steps): compile + first run "
          f"{compile_s:.2f} s, after compile {1e3 * t_s:.2f} ms "
          f"({1e6 * t_s / siad.n_steps:.2f} us/step)")
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"# issue aims (after compile; wall clock, load average {load[0]:.2f} at the end): "
          f"SIAD shot {1e3 * t_s:.2f} ms (aim < 2 ms), NESC 6 one trajectory "
          f"{1e3 * t_1:.1f} ms (aim < 15 ms); compile + first run: one trajectory "
          f"{compile_1:.2f} s (aim < 2 s), batch {compile_b:.2f} s (aim < 3 s)")
    if args.cli:
        for k, v in cli_times(args.repeats // 2 + 1).items():
            print(f"# sixdof run nesc_06, whole process, {k}: {v:.2f} s")


if __name__ == "__main__":
    main()
