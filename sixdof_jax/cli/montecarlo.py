"""``sixdof montecarlo CASE --samples N --seed S --out DIR``: a dispersion analysis of a case.

The dispersions are the case file's ``[dispersions]`` table (``docs/montecarlo.md``). Writes
``DIR/manifest.json``, ``DIR/chunks/*.npz`` (as chunks finish), ``DIR/samples.csv``,
``DIR/statistics.json`` and, unless ``--no-plots``, ``DIR/footprint.png`` and
``DIR/histograms.png``. Exit status: 0 when every sample ended normally, 1 when some samples
were flagged bad (the outputs are still written) or the outputs cannot be written, 2 for a bad
command line, case file or ``[dispersions]`` table.

Speed (``docs/montecarlo.md``, "Speed"): the command uses every core, one XLA host device per
core (``--devices N`` to choose; set before JAX starts its backend, so only where it has not
started yet: when ``main`` is called from a program that already uses JAX, the first N of its
devices are used), JAX's persistent compilation cache (``--no-cache`` to skip it;
``SIXDOF_JAX_CACHE`` chooses the directory) with its programs kept as ``jax.export``
serializations in ``<cache>/batch`` (:mod:`sixdof_jax.batch.kept`: a warm run does not trace
them; ``SIXDOF_JAX_EXPORTED=off`` skips that), and saves no trajectory unless
``--save-every K`` asks (the outcomes are reduced in the step loop).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from sixdof_jax.cli._common import err as _err


def add_parser(sub) -> None:
    r = sub.add_parser("montecarlo", help="a Monte Carlo dispersion analysis of a case",
                       description="Run the dispersions of a case's [dispersions] table in "
                                   "vmapped chunks; write per-sample results, statistics "
                                   "and plots.")
    r.add_argument("case", help="a case file (.toml) or the name of a shipped case")
    r.add_argument("--samples", required=True, type=int, metavar="N", help="sample count")
    r.add_argument("--seed", required=True, type=int, metavar="S",
                   help="seed: sample i is a pure function of (S, i)")
    r.add_argument("--out", required=True, type=Path, metavar="DIR", help="output directory")
    r.add_argument("--memory-gb", type=float, default=None, metavar="G",
                   help="memory budget that sizes the chunks (default: a quarter of RAM)")
    r.add_argument("--chunk", type=int, default=None, metavar="K",
                   help="samples per chunk (overrides --memory-gb)")
    r.add_argument("--resume", action="store_true",
                   help="finish a run in DIR: only the chunks not written yet")
    r.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the chunks on this Dask distributed scheduler")
    r.add_argument("--probabilities", type=float, nargs="+", default=[0.5, 0.9, 0.99],
                   metavar="P", help="probabilities of the footprint ellipses")
    r.add_argument("--devices", type=int, default=None, metavar="N",
                   help="XLA devices to split each chunk over (default: one per CPU core "
                        "on a CPU; every device on an accelerator)")
    r.add_argument("--save-every", type=int, default=None, metavar="K",
                   help="also save each sample's trajectory every K steps in the chunk files "
                        "(a multiple of the case's save_every; default: none)")
    r.add_argument("--no-cache", action="store_true",
                   help="do not use the persistent compilation cache")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args) -> int:
    from sixdof_jax.io import CaseError, load_case

    if args.samples is None or args.samples < 1:
        _err(f"--samples must be a positive integer, got {args.samples}")
        return 2
    if args.seed < 0:
        _err(f"--seed must be a non-negative integer, got {args.seed}")
        return 2
    if args.chunk is not None and args.chunk < 1:
        _err(f"--chunk must be a positive integer, got {args.chunk}")
        return 2
    if args.memory_gb is not None and not args.memory_gb > 0:
        _err(f"--memory-gb must be > 0, got {args.memory_gb}")
        return 2
    if any(not 0 < p < 1 for p in args.probabilities):
        _err(f"--probabilities must be in (0, 1), got {args.probabilities}")
        return 2
    if args.devices is not None and args.devices < 1:
        _err(f"--devices must be a positive integer, got {args.devices}")
        return 2
    if args.save_every is not None and args.save_every < 1:
        _err(f"--save-every must be a positive integer, got {args.save_every}")
        return 2
    host_devices(args.devices)  # before anything starts JAX's backend
    import jax

    devices = jax.devices()
    if args.devices is not None:
        if args.devices > len(devices):
            _err(f"--devices {args.devices}: JAX has {len(devices)} device(s) in this process "
                 f"(its backend started before the option could be set)")
            return 2
        devices = devices[:args.devices]
    if not args.no_cache:
        from sixdof_jax import _config
        from sixdof_jax.batch import kept
        from sixdof_jax.config import use_compilation_cache

        d = use_compilation_cache()
        if d is not None and _config.exported_enabled():
            # a warm run reads its programs back instead of tracing them (batch/kept.py)
            kept.enable(d / "batch")
    try:
        case = load_case(args.case)
        from sixdof_jax.batch.dispersions import load_dispersions

        dispersions = load_dispersions(case)
    except CaseError as e:
        _err(str(e))
        return 2
    if case.is_coupled:  # the batch runs the plain propagator: refuse rather than ignore
        _err(f"case {case.name!r} has [coupling]/[startup] (the coupled driver); sixdof "
             f"montecarlo runs the plain propagator only: remove those tables to disperse it")
        return 2
    if not dispersions:
        _err(f"case {case.name!r} has no [dispersions] table: nothing to disperse "
             f"(docs/montecarlo.md)")
        return 2

    from sixdof_jax import montecarlo as mc

    wall0 = time.perf_counter()
    try:
        res = mc.run(case, dispersions, n_samples=args.samples, seed=args.seed, out_dir=args.out,
                     chunk=args.chunk, memory_gb=args.memory_gb, resume=args.resume,
                     scheduler=args.scheduler, progress=not args.no_progress,
                     plots=not args.no_plots, probabilities=tuple(args.probabilities),
                     devices=devices, save_every=args.save_every)
    except ValueError as e:
        _err(str(e))
        return 2
    except OSError as e:
        _err(f"cannot write outputs to {str(args.out)!r}: {e}")
        return 1
    wall = time.perf_counter() - wall0
    st = res.stats
    print(f"case {case.name}: {st['n_samples']} samples, seed {args.seed}, {wall:.2f} s wall "
          f"({st['n_samples'] / wall:.1f} samples/s, compile included, {len(devices)} "
          f"device(s))")
    print("  events: " + ", ".join(f"{k} {v}" for k, v in st["events"].items()))
    fp = st["footprint"]
    for e in fp["ellipses"]:
        print(f"  {fp['of']} {100 * e['p']:g} % ellipse: semi-axes {e['semi_major']:.4g} x "
              f"{e['semi_minor']:.4g} m, major axis {e['angle_deg']:.1f} deg from north")
    print("  wrote " + ", ".join(str(p) for p in res.files))
    if st["n_bad"]:
        _err(f"{st['n_bad']} samples ended non-finite or on a failed oracle (flagged 'bad' in "
             f"samples.csv; first: {st['bad_samples'][:10]})")
        return 1
    return 0


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def host_devices(n: int | None, environ=os.environ) -> bool:
    """Ask XLA for ``n`` host devices (default: one per core) before JAX starts its backend:
    ``--xla_force_host_platform_device_count`` added to ``XLA_FLAGS``. Returns whether it was
    set: not when the backend has started (the option would be ignored), nor when
    ``XLA_FLAGS`` already sets a count and ``n`` is None (the user's own choice is kept);
    an explicit ``n`` replaces that count."""
    from sixdof_jax import config

    if config.backend_started():
        return False
    flag = "--xla_force_host_platform_device_count="
    parts = environ.get("XLA_FLAGS", "").split()
    if any(p.startswith(flag) for p in parts):
        if n is None:
            return False
        parts = [p for p in parts if not p.startswith(flag)]
    environ["XLA_FLAGS"] = " ".join(parts + [f"{flag}{cores() if n is None else n}"])
    return True
