"""Helpers shared by the benchmark scripts: JAX set up as the ``sixdof`` command sets it, timing.

Each script runs from this folder (``python benchmarks/<script>.py``), so ``from _timing
import ...`` finds this module. :func:`start_jax` must run before JAX starts its backend (before
the first array): XLA reads its options once per process.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time


def host_devices_arg(argv=None, default: int = 1) -> int:
    """The value of ``--host-devices N`` in ``argv`` (``sys.argv``), read before argparse runs."""
    argv = sys.argv if argv is None else argv
    return int(argv[argv.index("--host-devices") + 1]) if "--host-devices" in argv else default


def start_jax(host_devices: int = 1, small_loops: bool = True) -> None:
    """XLA options and double precision, before JAX starts its backend (docs/speed.md).

    ``host_devices`` > 1 splits the CPU into that many XLA devices (how a batch uses several
    cores); ``small_loops`` sets the small-loop option as the ``sixdof`` command does
    (``SIXDOF_JAX_SMALL_LOOP_BYTES`` still chooses the threshold or turns it off).
    """
    if host_devices > 1:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_"
                                   f"platform_device_count={host_devices}").strip()
    if small_loops:
        try:
            from sixdof_jax import config
        except ImportError:  # a version before sixdof_jax.config: its import sets the option
            import sixdof_jax  # noqa: F401
        else:
            config.small_loops()
    import jax

    jax.config.update("jax_enable_x64", True)


def median_time(fn, repeats: int) -> float:
    """Median wall time [s] of ``fn()`` over ``repeats`` calls, waiting for JAX results."""
    import jax

    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def median_p(xs, q: float = 99.0) -> tuple[float, float]:
    """(median, q-th percentile) of the samples ``xs`` (nearest rank)."""
    s = sorted(xs)
    return statistics.median(s), s[min(len(s) - 1, round(q / 100 * (len(s) - 1)))]


def machine() -> str:
    """One line naming the machine and its load, for a table's heading."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
            f"python {platform.python_version()}, load average {load:.1f}")


def table(title: str, columns, rows) -> None:
    """Print ``rows`` as a Markdown table (floats to 3 significant digits, or whole above 1000)."""
    def cell(v):
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1e3 else f"{v:.0f}"
        return str(v)

    print(f"\n{title}\n")
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for r in rows:
        print("| " + " | ".join(cell(v) for v in r) + " |")
