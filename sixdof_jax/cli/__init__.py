"""The ``sixdof`` command line.

::

    sixdof run CASE --out DIR [--progress] [--plot]
    sixdof cases

``CASE`` is a case file (``.toml``, schema in ``docs/cases.md``) or the name of a
shipped case (``sixdof cases`` lists them). ``run`` writes ``DIR/trajectory.csv`` (the columns
of ``docs/outputs.md``, valid samples only), ``DIR/summary.json`` and, with ``--plot``,
``DIR/trajectory.png``, and prints a short summary.

Exit status: 0 for a run that completed, reached its final time or hit the ground; 1 for a run
that ended on a non-finite state or a failed oracle (the outputs up to there are still
written) or when the outputs cannot be written; 2 for a bad command line or case file (the
message names the offending ``[table] key``; no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

__all__ = ["main", "console", "COMMANDS"]

#: subcommand name -> module in this package; each module has ``add_parser(sub)`` and
#: ``main(args) -> int``. A new command is one module and one entry here.
COMMANDS = {
    "run": "sixdof_jax.cli.run",
    "cases": "sixdof_jax.cli.cases",
    "montecarlo": "sixdof_jax.cli.montecarlo",
    "reconstruct": "sixdof_jax.cli.reconstruct",
    "target": "sixdof_jax.cli.target",
    "serve": "sixdof_jax.cli.serve",
}


def _parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The command line's parser; for ``argv`` that starts with a command's name, only that
    command's (the others' modules are not imported: ``sixdof run`` does not load the oracle
    server's)."""
    p = argparse.ArgumentParser(
        prog="sixdof", description="Six-degree-of-freedom trajectory propagation from case files.")
    sub = p.add_subparsers(dest="command", required=True, metavar="{" + ",".join(COMMANDS) + "}")
    argv = sys.argv[1:] if argv is None else argv
    names = argv[:1] if argv[:1] and argv[0] in COMMANDS else list(COMMANDS)
    for name in names:
        importlib.import_module(COMMANDS[name]).add_parser(sub)
    return p


def _start_jax() -> None:
    """The command's own process settings, made before JAX starts (the library makes none):
    XLA:CPU's small-loop threshold (:func:`sixdof_jax.config.small_loops`; skipped when JAX is
    already running, as when ``main`` is called from a Python program) and double precision."""
    import jax

    from sixdof_jax import config

    if not config.backend_started():
        config.small_loops()
    jax.config.update("jax_enable_x64", True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``sixdof`` console script; returns the exit status."""
    args = _parser(argv).parse_args(argv)
    try:
        _start_jax()
    except ValueError as e:  # a bad SIXDOF_JAX_SMALL_LOOP_BYTES
        print(f"sixdof: error: {e}", file=sys.stderr)
        return 2
    try:
        return importlib.import_module(COMMANDS[args.command]).main(args)
    finally:
        exported = sys.modules.get("sixdof_jax.cli._exported")
        if exported is not None:  # not before XLA is done in a thread (_kept.prepare_table)
            exported.settle()


def console() -> None:
    """The ``sixdof`` console script and ``python -m sixdof_jax.cli``: :func:`main`, then exit.

    When nothing needs the interpreter's teardown, the process ends at once after flushing
    (``os._exit``): every output is written, fsync'd and closed by then, and the teardown is
    JAX's runtime freeing what the operating system frees anyway (0.25-0.5 s, docs/speed.md).
    The ordinary exit is kept where an exit hook matters (:func:`_teardown_needed`)."""
    try:
        rc = main()
    except BrokenPipeError:  # the reader left (`sixdof cases | head`): say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        rc = 1
    if _teardown_needed():
        sys.exit(rc)
    if "jax" in sys.modules:  # what JAX's own exit hook waits for: the ordered effects
        sys.modules["jax"].effects_barrier()
    import logging

    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (`sixdof ... | head`) or stream
            pass
    os._exit(rc)


def _teardown_needed() -> bool:
    """Whether exit hooks or threads must run: MPI (mpi4py finalizes at exit), a coverage or
    profiling tool (they write at exit), a non-daemon thread still running (the ordinary
    exit joins it), or ``SIXDOF_JAX_FAST_EXIT=off``."""
    import threading

    from sixdof_jax import _config

    if not _config.fast_exit_enabled():
        return True
    if any(m in sys.modules for m in ("mpi4py", "coverage", "cProfile", "pytest")):
        return True
    main_thread = threading.main_thread()
    return any(t.is_alive() and not t.daemon and t is not main_thread
               for t in threading.enumerate())


if __name__ == "__main__":  # pragma: no cover
    console()
