"""Cost of the callback oracle path against the native JAX surrogate, per step.

The ANF drop (``sixdof_jax/data/cases/anf_drop.toml``: 200 frozen-aero RK4 steps, ANF surrogate)
run two ways:

* native: :class:`sixdof_jax.aero.surrogate.Surrogate` — the coefficient model traced into the jitted
  step (XLA fuses it with the equations of motion);
* callback: :class:`sixdof_jax.aero.callback.Callback` around the numpy
  :class:`oracles.surrogate_oracle.SurrogateOracle` — one ``jax.pure_callback`` per step
  (the path a CFD oracle takes), i.e. a host round trip per step.

Each is timed as one trajectory and as a ``vmap``-ed batch of 100 (initial pitch rate
dispersed; the callback is ``vmap_method="sequential"``: one oracle call per member per step).
Compile time is excluded (reported apart); times are medians over repeats. The table also
gives the oracle's own cost per call (numpy, no JAX), so the bridge overhead is the remainder.
Tests never assert a time; these machines are shared and noisy: compare the ratios.

    python benchmarks/bench_callback.py [--batch 100] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import sixdof_jax  # noqa: F401  (x64)
from oracles.interface import FlightCondition, OracleRequest
from oracles.surrogate_oracle import SurrogateOracle
from sixdof_jax.aero.callback import Callback
from sixdof_jax.io import load_case
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.state import State

from _timing import median_time  # noqa: E402  (benchmarks/ is on sys.path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    case = load_case("anf_drop")
    n = case.n_steps
    oracle = SurrogateOracle("anf")
    models = {"native": case.model,
              "callback": dataclasses.replace(case.model, aero=Callback(oracle))}
    dq = jnp.linspace(-1.0, 1.0, args.batch)  # initial pitch rate [rad/s]
    x0 = case.x0

    def start(q):
        return State(r_I=x0.r_I, v_B=x0.v_B, att=x0.att,
                     omega_B=x0.omega_B + jnp.stack([0.0, q, 0.0]))

    rows = []
    finals = {}
    for name, model in models.items():
        single = jax.jit(lambda x: propagate(model, x, dt=case.dt, n_steps=n, stop_alt_m=None))
        batch = jax.jit(jax.vmap(lambda q: propagate(model, start(q), dt=case.dt, n_steps=n,
                                                     stop_alt_m=None)))
        for label, fn, arg, members in (("1", single, x0, 1), (str(args.batch), batch, dq,
                                                              args.batch)):
            t = time.perf_counter()
            tr = jax.block_until_ready(fn(arg))
            t_compile = time.perf_counter() - t
            t_run = median_time(lambda: fn(arg), args.repeats)
            finals[(name, label)] = np.asarray(tr.x_end.omega_B)
            rows.append((name, label, members, t_compile, t_run))

    # the oracle alone: numpy evaluate() per call, no JAX
    fc = FlightCondition(2.0, 1e-3, 0.0, 1e-3, 2.837e5, 1.225, 340.3, 680.6, 1.4e6,
                         0.0, 1e-5, 0.0)
    req = OracleRequest(t=0.0, step=0, dt=case.dt, fc=fc)
    k = 2000
    t = time.perf_counter()
    for _ in range(k):
        oracle.evaluate(req)
    t_eval = (time.perf_counter() - t) / k

    print(f"ANF drop, {n} frozen-aero steps (+1 oracle call for the final coefficients); "
          f"jax {jax.__version__}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, backend {jax.default_backend()}")
    hdr = (f"{'path':>9} {'batch':>6} {'compile [s]':>12} {'run [ms]':>10} "
           f"{'per step [us]':>14} {'per member-step [us]':>21} {'x native':>9}")
    print(hdr)
    print("-" * len(hdr))
    base = {r[1]: r[4] for r in rows if r[0] == "native"}
    for name, label, members, tc, tr in rows:
        per_step = tr / n * 1e6
        print(f"{name:>9} {label:>6} {tc:12.2f} {tr * 1e3:10.2f} {per_step:14.1f} "
              f"{per_step / members:21.2f} {tr / base[label]:9.1f}")
    print(f"\nnumpy SurrogateOracle.evaluate alone: {t_eval * 1e6:.1f} us per call; the rest of "
          "a callback step is the host round trip (pure_callback dispatch, request/reply "
          "packing) and the loss of fusion.")
    same = all(np.allclose(finals[("native", b)], finals[("callback", b)], rtol=1e-12,
                           atol=1e-15) for b in ("1", str(args.batch)))
    print(f"native and callback final rates agree to 1e-12: {same}")


if __name__ == "__main__":
    main()
