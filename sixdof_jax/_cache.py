"""JAX's persistent compilation cache for the command line (on by default, in a user cache).

Compilation dominates a single run (seconds of XLA work for milliseconds of propagation), so
``sixdof run`` keeps compiled programs on disk and a second run of the same case shape loads
them instead of compiling. Where it lives, in order:

* ``sixdof run --no-cache``: off for this run;
* the environment variable ``SIXDOF_JAX_CACHE``: ``off`` (or ``0``, ``no``, ``false``,
  ``none``) turns it off, any other value is the directory to use;
* otherwise ``$XDG_CACHE_HOME/sixdof_jax/jax``, i.e. ``~/.cache/sixdof_jax/jax``.

With it, :mod:`sixdof_jax._exported` keeps the traced programs in ``<cache>/exported``, so
that a warm run skips tracing as well as XLA. The library itself never switches the cache on
(a user's own program decides that with ``jax.config``); :func:`enable_compilation_cache`
is what the CLI calls, and a Python user may call it too.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["ENV_VAR", "cache_dir", "enable_compilation_cache"]

ENV_VAR = "SIXDOF_JAX_CACHE"
_OFF = ("off", "0", "no", "false", "none")


def cache_dir(enabled: bool = True) -> Path | None:
    """The cache directory the settings above choose, or ``None`` when the cache is off."""
    if not enabled:
        return None
    env = os.environ.get(ENV_VAR, "").strip()
    if env.lower() in _OFF:
        return None
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sixdof_jax" / "jax"


def enable_compilation_cache(enabled: bool = True) -> Path | None:
    """Point JAX's persistent compilation cache at :func:`cache_dir` (before compiling).

    Every program is cached, however quick its compile (a small case compiles in about a
    second, which is what a warm start saves).

    Arguments:
        enabled: ``False`` (``--no-cache``) leaves the cache off whatever the environment says.

    Returns:
        The directory in use, or ``None`` when off or when it cannot be created (then the
        run goes on uncached).
    """
    d = cache_dir(enabled)
    if d is None:
        return None
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # and the traced programs themselves, so that a warm run skips tracing too
    from sixdof_jax import _exported

    _exported.enable(d / "exported")
    return d
