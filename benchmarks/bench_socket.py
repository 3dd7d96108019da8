"""Cost of the socket oracle path per step on loopback, against the native surrogate step.

The ANF drop (``sixdof_jax/data/cases/anf_drop.toml``, frozen-aero RK4) run three ways in one
process, each after a warm-up run that compiles it:

* native: the ANF surrogate traced into the jitted step (the baseline);
* callback: ``Callback`` around the in-process numpy ``SurrogateOracle`` (one host round trip);
* socket: ``Callback`` around ``RemoteOracle`` talking to ``python -m oracles.wire.server
  --oracle anf`` started by the coordinator on 127.0.0.1 (another process).

For the socket path every step is timed on its own: a proxy oracle records when each call
starts and ends, and the client's encode/socket counters before and after. Per step,

* total = interval between the starts of consecutive oracle calls (one propagator step);
* encoding = JSON encode + decode on the client;
* socket = send to reply received (the server's decode, surrogate evaluation and encode are in
  here; the surrogate's own numpy cost is printed apart);
* callback = total - encoding - socket - native step (the bridge's host round trip);
* coupling overhead = total - native step.

Medians and 99th percentiles over the steps of all repeats. Tests never assert a time.

    python benchmarks/bench_socket.py [--steps 400] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import sixdof_jax  # noqa: E402,F401
from benchmarks._timing import median_time  # noqa: E402
from oracles.coordinator import ServerProcess  # noqa: E402
from oracles.interface import FlightCondition, OracleRequest  # noqa: E402
from oracles.surrogate_oracle import SurrogateOracle  # noqa: E402
from sixdof_jax.aero.callback import Callback  # noqa: E402
from sixdof_jax.aero.remote import RemoteOracle  # noqa: E402
from sixdof_jax.core.integrate import propagate  # noqa: E402
from sixdof_jax.io import load_case  # noqa: E402


class Timed:
    """Wraps an oracle; records per call start, end and the client's counters."""

    def __init__(self, inner):
        self.inner, self.stateless = inner, inner.stateless
        self.rows = []

    def evaluate(self, req):
        c = self.inner.client
        e0, s0, t0 = c.t_encode, c.t_socket, time.perf_counter()
        out = self.inner.evaluate(req)
        self.rows.append((t0, time.perf_counter(), c.t_encode - e0, c.t_socket - s0))
        return out


def pct(xs, q):
    return float(np.percentile(np.asarray(xs) * 1e6, q))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    case = load_case("anf_drop")
    n = a.steps

    def run(model):
        return propagate(model, case.x0, dt=case.dt, n_steps=n, stop_alt_m=None)

    native_model = case.model
    jax.block_until_ready(run(native_model))
    t_native = median_time(lambda: run(native_model), a.repeats) / n

    cb_model = dataclasses.replace(case.model, aero=Callback(SurrogateOracle("anf")))
    jax.block_until_ready(run(cb_model))
    t_cb = median_time(lambda: run(cb_model), a.repeats) / n

    sur = SurrogateOracle("anf")
    req = OracleRequest(t=0.0, step=0, dt=case.dt, fc=FlightCondition(
        2.0, 0.01, 0.002, 0.0102, 2.8e5, 1.225, 340.3, 680.6, 1.4e6, 0.0, 0.001, 0.0))
    t0 = time.perf_counter()
    for _ in range(2000):
        sur.evaluate(req)
    t_sur = (time.perf_counter() - t0) / 2000

    with ServerProcess(oracle="anf", log=lambda line: None) as srv:
        timed = Timed(RemoteOracle(srv.address))
        sock_model = dataclasses.replace(case.model, aero=Callback(timed))
        jax.block_until_ready(run(sock_model))
        t_sock = median_time(lambda: run(sock_model), a.repeats) / n
        timed.rows.clear()
        for _ in range(a.repeats):
            jax.block_until_ready(run(sock_model))
        timed.inner.close()
    rows = timed.rows
    total, enc, sock, cbk = [], [], [], []
    for r0, r1 in zip(rows[:-1], rows[1:]):
        if r1[0] - r0[0] > 0.05:  # the boundary between two runs
            continue
        tot = r1[0] - r0[0]
        total.append(tot)
        enc.append(r0[2])
        sock.append(r0[3])
        cbk.append(tot - r0[2] - r0[3] - t_native)
    over = [t - t_native for t in total]
    print(f"# bench_socket: ANF drop, {n} steps x {a.repeats}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, jax {jax.__version__}")
    print(f"{'path':34s} {'median us/step':>15s} {'p99 us/step':>12s} {'x native':>9s}")
    print(f"{'native surrogate (baseline)':34s} {t_native * 1e6:15.1f} {'':>12s} {1.0:9.1f}")
    print(f"{'callback, in-process numpy':34s} {t_cb * 1e6:15.1f} {'':>12s} {t_cb / t_native:9.1f}")
    print(f"{'socket, whole run / steps':34s} {t_sock * 1e6:15.1f} {'':>12s} {t_sock / t_native:9.1f}")
    print(f"{'socket, per step: total':34s} {pct(total, 50):15.1f} {pct(total, 99):12.1f} "
          f"{statistics.median(total) / t_native:9.1f}")
    for name, xs in (("  callback (bridge round trip)", cbk), ("  encoding (client JSON)", enc),
                     ("  socket (incl. server work)", sock),
                     ("  coupling overhead (total-native)", over)):
        print(f"{name:34s} {pct(xs, 50):15.1f} {pct(xs, 99):12.1f}")
    print(f"{'numpy surrogate alone, per call':34s} {t_sur * 1e6:15.1f}")
    print(f"aim: coupling overhead <= 200 us/step median; measured {pct(over, 50):.0f} us")


if __name__ == "__main__":
    main()
