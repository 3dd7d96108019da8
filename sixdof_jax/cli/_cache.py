"""JAX's persistent compilation cache for the command line (on by default, in a user cache).

Compilation dominates a single run (seconds of XLA work for milliseconds of propagation), so
``sixdof run`` keeps compiled programs on disk and a second run of the same case shape loads
them instead of compiling. Where it lives (:func:`sixdof_jax._config.cache_dir`), in order:

* ``sixdof run --no-cache``: off for this run;
* the environment variable ``SIXDOF_JAX_CACHE``: ``off`` (or ``0``, ``no``, ``false``,
  ``none``) turns it off, any other value is the directory to use;
* otherwise ``$XDG_CACHE_HOME/sixdof_jax/jax``, i.e. ``~/.cache/sixdof_jax/jax``.

With it, :mod:`sixdof_jax.cli._exported` keeps the command's compiled executables in
``<cache>/exported``, so that a warm run neither traces, lowers nor compiles them (JAX's cache
then serves the programs that cannot be kept: a progress bar, a callback oracle). Only the
command line switches this on; the library never does (a user's own program decides that
with ``jax.config``).
"""

from __future__ import annotations

from pathlib import Path

from sixdof_jax.cli import _exported
from sixdof_jax.config import use_compilation_cache

__all__ = ["enable_compilation_cache"]


def enable_compilation_cache(enabled: bool = True) -> Path | None:
    """Point JAX's persistent compilation cache at the directory chosen above (before
    compiling), and keep serialized programs beside it.

    Every program is cached, however quick its compile (a small case compiles in about a
    second, which is what a warm start saves).

    Arguments:
        enabled: ``False`` (``--no-cache``) leaves the cache off whatever the environment says.

    Returns:
        The directory in use, or ``None`` when off or when it cannot be created (then the
        run goes on uncached).
    """
    if not enabled:
        return None
    d = use_compilation_cache()  # the directory of SIXDOF_JAX_CACHE, or None (off)
    if d is not None:
        _exported.enable(d / "exported")
    return d
