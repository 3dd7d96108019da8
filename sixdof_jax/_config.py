"""Every ``SIXDOF_JAX_*`` environment variable is read here, and only here.

=============================== ==========================================================
``SIXDOF_JAX_SMALL_LOOP_BYTES``  :func:`sixdof_jax.config.small_loops` (and the ``sixdof``
                                 command): the XLA:CPU small-loop threshold in bytes, or
                                 ``off``
``SIXDOF_JAX_CACHE``             the ``sixdof`` command's persistent compilation cache:
                                 ``off`` or a directory (default ``~/.cache/sixdof_jax/jax``)
``SIXDOF_JAX_EXPORTED``          ``off`` keeps the ``sixdof`` command from keeping serialized
                                 programs beside that cache
``SIXDOF_JAX_FAST_EXIT``         ``off`` gives the ``sixdof`` command the interpreter's
                                 ordinary exit (:func:`sixdof_jax.cli.console`)
=============================== ==========================================================

The words ``off``, ``0``, ``no``, ``false`` and ``none`` (any case) mean off for all four.
The library itself reads none of them when it is imported: the values matter only to the
calls named above.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import jax

__all__ = ["OFF", "SMALL_LOOP_BYTES", "MAX_SMALL_LOOP_BYTES", "CACHE", "EXPORTED", "FAST_EXIT",
           "is_off", "small_loop_bytes", "cache_dir", "exported_enabled", "fast_exit_enabled",
           "require_x64"]

#: the words that turn a setting off
OFF = ("off", "0", "no", "false", "none")

SMALL_LOOP_BYTES = "SIXDOF_JAX_SMALL_LOOP_BYTES"
CACHE = "SIXDOF_JAX_CACHE"
EXPORTED = "SIXDOF_JAX_EXPORTED"
FAST_EXIT = "SIXDOF_JAX_FAST_EXIT"

#: bytes: a single trajectory's step loop touches ~20 KB, a batch of B about B times that, so
#: one trajectory and small batches become one loop function; large batches stay kernels
DEFAULT_SMALL_LOOP_BYTES = 1 << 20

#: the largest threshold XLA parses (an int64); a larger one fails the first compile
MAX_SMALL_LOOP_BYTES = 2**63 - 1


def is_off(value: str | None) -> bool:
    """True for one of the :data:`OFF` words."""
    return (value or "").strip().lower() in OFF


def small_loop_bytes(environ: Mapping[str, str] = os.environ) -> int | None:
    """The threshold ``SIXDOF_JAX_SMALL_LOOP_BYTES`` asks for: bytes, ``None`` for off, the
    default when unset.

    Raises:
        ValueError: for a value that is neither a number of bytes >= 0 nor an off word.
    """
    raw = environ.get(SMALL_LOOP_BYTES, "").strip()
    if not raw:
        return DEFAULT_SMALL_LOOP_BYTES
    if is_off(raw):
        return None
    try:
        n = int(raw)
    except ValueError:
        raise ValueError(f"{SMALL_LOOP_BYTES}={raw!r}: expected a number of bytes, or 'off'"
                         ) from None
    if not 0 <= n <= MAX_SMALL_LOOP_BYTES:
        raise ValueError(f"{SMALL_LOOP_BYTES}={raw!r}: expected a number of bytes from 0 to "
                         f"{MAX_SMALL_LOOP_BYTES}, or 'off'")
    return n


def cache_dir(enabled: bool = True, environ: Mapping[str, str] = os.environ) -> Path | None:
    """The command line's compilation-cache directory, or ``None`` when it is off.

    ``enabled=False`` (``sixdof run --no-cache``) wins; then ``SIXDOF_JAX_CACHE`` (an off word,
    or the directory); then ``$XDG_CACHE_HOME/sixdof_jax/jax`` (``~/.cache/sixdof_jax/jax``).
    """
    if not enabled:
        return None
    env = environ.get(CACHE, "").strip()
    if is_off(env):
        return None
    if env:
        return Path(env).expanduser()
    base = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sixdof_jax" / "jax"


def exported_enabled(environ: Mapping[str, str] = os.environ) -> bool:
    """False when ``SIXDOF_JAX_EXPORTED`` is an off word."""
    return not is_off(environ.get(EXPORTED))


def fast_exit_enabled(environ: Mapping[str, str] = os.environ) -> bool:
    """False when ``SIXDOF_JAX_FAST_EXIT`` is an off word."""
    return not is_off(environ.get(FAST_EXIT))


def require_x64() -> None:
    """Raise unless JAX's double precision is on.

    ``import sixdof_jax`` changes no JAX setting: positions in ECI need float64 (float32
    resolves about 0.5 m at Earth radius), so the entry points check it instead.

    Raises:
        RuntimeError: saying how to switch it on.
    """
    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            "sixdof_jax needs JAX's double precision, and jax_enable_x64 is off. Switch it on "
            "before creating any array: jax.config.update('jax_enable_x64', True), or set "
            "JAX_ENABLE_X64=1 in the environment (import sixdof_jax does not change JAX's "
            "settings for you).")
