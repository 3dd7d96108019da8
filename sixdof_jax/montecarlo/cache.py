"""JAX's persistent compilation cache for a Monte Carlo run (``mc.run(...,
compilation_cache=...)``, and the ``sixdof montecarlo`` command, which turns it on).

A run compiles a few programs (the draws' bits, the dispersed inputs, the batch, the ground
crossings, the outcomes): seconds of XLA work that a later run of the same case shape, in
another process, loads from disk instead. The directory is the command line's
(:func:`sixdof_jax._config.cache_dir`: ``SIXDOF_JAX_CACHE``, default
``~/.cache/sixdof_jax/jax``) or the one given. The library never turns it on by itself.
"""

from __future__ import annotations

from pathlib import Path

import jax

from sixdof_jax import _config

__all__ = ["use_compilation_cache"]


def use_compilation_cache(directory=None) -> Path | None:
    """Point JAX's persistent compilation cache at ``directory`` (``None``: the command
    line's, ``SIXDOF_JAX_CACHE``), caching every program however quick its compile.

    Returns:
        The directory in use, or ``None`` when ``SIXDOF_JAX_CACHE`` says off (with
        ``directory`` None) or it cannot be created (the run goes on uncached).
    """
    d = _config.cache_dir(True) if directory is None else Path(directory).expanduser()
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
