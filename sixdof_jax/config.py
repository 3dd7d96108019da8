"""Process-wide settings a program may choose before JAX starts: nothing here runs on import.

``import sixdof_jax`` changes neither ``os.environ`` nor JAX's configuration. Three settings
matter to this package, and the program that runs it chooses them:

* **Double precision** (required). Positions in ECI need float64: call
  ``jax.config.update("jax_enable_x64", True)`` (or set ``JAX_ENABLE_X64=1``) before creating
  arrays. The entry points raise a :class:`RuntimeError` saying so when it is off
  (:func:`require_x64`).
* **JAX's persistent compilation cache** (optional, speed only): :func:`use_compilation_cache`
  points it at a directory (the command line's ``SIXDOF_JAX_CACHE`` by default) and caches
  every program, however quick its compile; the ``sixdof`` commands and
  ``mc.run(compilation_cache=...)`` call it.
* **XLA:CPU's small-loop threshold** (optional, speed only). XLA:CPU runs a compiled program as
  a sequence of kernels, one per fusion, and pays a dispatch cost for each; a single
  trajectory's RK4 step is scalar arithmetic split over a hundred-odd small fusions. A
  ``while`` loop whose body touches fewer bytes than ``xla_cpu_small_while_loop_byte_threshold``
  (default 1 KiB) is compiled as one function instead; :func:`small_loops` raises that
  threshold so a trajectory's step loop is such a loop. The numbers are the same either way
  (the same HLO, emitted differently). The option is read once, when JAX starts its CPU
  backend, so :func:`small_loops` must run before the first array is created. The ``sixdof``
  command calls it first thing (``SIXDOF_JAX_SMALL_LOOP_BYTES=off`` opts out);
  ``benchmarks/bench_small_loops.py`` measures the difference (docs/speed.md).

Usage, at the top of a program::

    import jax
    import sixdof_jax as sj

    sj.config.small_loops()                       # before any JAX array exists
    jax.config.update("jax_enable_x64", True)
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

import numpy as np

from sixdof_jax._config import (DEFAULT_SMALL_LOOP_BYTES, MAX_SMALL_LOOP_BYTES, cache_dir,
                                require_x64, small_loop_bytes)

__all__ = ["SMALL_LOOP_OPTION", "DEFAULT_SMALL_LOOP_BYTES", "small_loops", "threshold_flag",
           "backend_started", "require_x64", "use_compilation_cache"]

SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA = "--xla_backend_extra_options="


def threshold_flag(flags: str, nbytes: int) -> str:
    """``flags`` (an ``XLA_FLAGS`` string) with the threshold added to its backend options.

    ``xla_backend_extra_options`` is one comma-separated ``key=value`` list, so an existing
    list is extended rather than given a second flag (the second would replace the first).
    """
    entry = f"{SMALL_LOOP_OPTION}={int(nbytes)}"
    parts = flags.split()
    for i, p in enumerate(parts):
        if p.startswith(_EXTRA):
            rest = p[len(_EXTRA):]
            parts[i] = _EXTRA + (f"{rest},{entry}" if rest else entry)
            return " ".join(parts)
    return " ".join(parts + [_EXTRA + entry])


def backend_started() -> bool:
    """Whether JAX has started a backend in this process (XLA options are fixed from then)."""
    from jax._src import xla_bridge  # JAX's own record; no public equivalent

    return bool(getattr(xla_bridge, "backends_are_initialized", lambda: False)())


def small_loops(nbytes: int | None = None, *,
                environ: MutableMapping[str, str] = os.environ) -> bool:
    """Ask XLA:CPU to compile loops of up to ``nbytes`` as one function (module docstring).

    Arguments:
        nbytes: the threshold in bytes; ``None``: ``SIXDOF_JAX_SMALL_LOOP_BYTES`` if set
            (``off`` does nothing), else :data:`DEFAULT_SMALL_LOOP_BYTES` (1 MiB).
        environ: where ``XLA_FLAGS`` is written (the process environment by default: child
            processes inherit it, which is what a program's own entry point wants).

    Returns:
        True when the option was added to ``XLA_FLAGS``; False when it was already there
        (the caller's own choice is kept) or the environment variable says off.

    Raises:
        RuntimeError: when JAX has already started its backend (the option would be ignored).
        ValueError: for a bad ``nbytes`` or ``SIXDOF_JAX_SMALL_LOOP_BYTES``.
    """
    if nbytes is None:
        nbytes = small_loop_bytes(environ)
        if nbytes is None:
            return False
    elif (isinstance(nbytes, bool) or not isinstance(nbytes, (int, np.integer))
          or not 0 <= nbytes <= MAX_SMALL_LOOP_BYTES):
        raise ValueError(f"nbytes must be an int from 0 to {MAX_SMALL_LOOP_BYTES}, got "
                         f"{nbytes!r}")
    flags = environ.get("XLA_FLAGS", "")
    if f"{SMALL_LOOP_OPTION}=" in flags:  # the option itself, not a longer name
        return False
    if backend_started():
        raise RuntimeError(
            "sixdof_jax.config.small_loops() was called after JAX started its backend, so "
            "XLA would ignore it: call it before creating any JAX array, or set XLA_FLAGS="
            f"'{_EXTRA}{SMALL_LOOP_OPTION}={nbytes}' before starting Python.")
    environ["XLA_FLAGS"] = threshold_flag(flags, nbytes)
    return True


def use_compilation_cache(directory=None) -> Path | None:
    """Point JAX's persistent compilation cache at ``directory`` (``None``: the command
    line's, ``SIXDOF_JAX_CACHE``), caching every program however quick its compile.

    Returns:
        The directory in use, or ``None`` when ``SIXDOF_JAX_CACHE`` says off (with
        ``directory`` None) or it cannot be created (the run goes on uncached).
    """
    import jax

    d = cache_dir(True) if directory is None else Path(directory).expanduser()
    if d is None:
        return None
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if jax.config.jax_compilation_cache_dir != str(d):
        # JAX reads the directory once, at its first compile: start its cache afresh
        from jax.experimental.compilation_cache import compilation_cache

        jax.config.update("jax_compilation_cache_dir", str(d))
        compilation_cache.reset_cache()
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return d
