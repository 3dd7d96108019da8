"""One XLA:CPU option the propagator wants, set in ``XLA_FLAGS`` before JAX starts its backend.

Why: XLA:CPU runs a compiled program as a sequence of kernels ("thunks"), one per fusion, and
pays a dispatch cost for each. A single trajectory's RK4 step is scalar arithmetic split over
a hundred-odd small fusions, so the propagation loop spends most of its time in dispatch, not
in arithmetic (docs/speed.md). XLA:CPU compiles a *small* ``while`` loop (one whose body
touches fewer bytes than ``xla_cpu_small_while_loop_byte_threshold``, a backend option,
default 1 KiB) as one function instead; raising that threshold makes the step loop of a
single trajectory, and of a small batch, such a loop: NESC case 6 runs about 8× faster. A
large batch is better left to the kernels (its fusions are loops over the batch that XLA
emits with its vectorizing emitters), hence a bounded threshold, not an unlimited one.

The option is read once per process, when JAX starts its CPU backend, so
:func:`configure` runs at ``import sixdof_jax`` and changes nothing once JAX has started (it
then says so, once). It never overrides a choice already made:

* ``XLA_FLAGS`` that already set ``xla_cpu_small_while_loop_byte_threshold``: left as is;
* ``SIXDOF_JAX_SMALL_LOOP_BYTES=off`` (or ``0``, ``no``, ``false``, ``none``): XLA's default;
  ``SIXDOF_JAX_SMALL_LOOP_BYTES=N``: threshold N bytes;
* otherwise :data:`DEFAULT_BYTES`.

The results are the same either way (the same HLO, emitted differently); only the time
differs. ``benchmarks/bench_small_loops.py`` measures both.

Beside it, per program rather than per process: :data:`SCALAR_PROGRAM_OPTIONS`, the compiler
options of the programs that work on one trajectory, and :class:`ScalarJit`, which applies
them to concrete calls only.
"""

from __future__ import annotations

import functools
import os
import warnings

__all__ = ["ENV_VAR", "OPTION", "DEFAULT_BYTES", "SCALAR_PROGRAM_OPTIONS", "ScalarJit",
           "configure", "threshold_flag"]

ENV_VAR = "SIXDOF_JAX_SMALL_LOOP_BYTES"
OPTION = "xla_cpu_small_while_loop_byte_threshold"
#: bytes; a single trajectory's step loop touches ~20 KB, a batch of B about B times that
DEFAULT_BYTES = 1 << 20
_OFF = ("off", "0", "no", "false", "none")
_EXTRA = "--xla_backend_extra_options="


def threshold_flag(flags: str, nbytes: int) -> str:
    """``flags`` (an ``XLA_FLAGS`` string) with the threshold added to its backend options.

    ``xla_backend_extra_options`` is one comma-separated ``key=value`` list, so an existing
    list is extended rather than given a second flag (the second would replace the first).
    """
    entry = f"{OPTION}={int(nbytes)}"
    parts = flags.split()
    for i, p in enumerate(parts):
        if p.startswith(_EXTRA):
            rest = p[len(_EXTRA):]
            parts[i] = _EXTRA + (f"{rest},{entry}" if rest else entry)
            return " ".join(parts)
    return " ".join(parts + [_EXTRA + entry])


def _requested(environ) -> int | None:
    raw = environ.get(ENV_VAR, "").strip()
    if not raw:
        return DEFAULT_BYTES
    if raw.lower() in _OFF:
        return None
    try:
        n = int(raw)
    except ValueError:
        raise ValueError(f"{ENV_VAR}={raw!r}: expected a number of bytes, or 'off'") from None
    if n < 0:
        raise ValueError(f"{ENV_VAR}={raw!r}: expected a number of bytes >= 0, or 'off'")
    return n


def configure(environ=os.environ) -> bool:
    """Add the threshold to ``environ["XLA_FLAGS"]`` (module docstring); True if it did."""
    flags = environ.get("XLA_FLAGS", "")
    if OPTION in flags:
        return False  # the user's own setting
    n = _requested(environ)
    if n is None:
        return False
    from jax._src import xla_bridge  # JAX's own record of whether its backends have started

    started = getattr(xla_bridge, "backends_are_initialized", lambda: False)()
    if started:
        warnings.warn(
            "sixdof_jax was imported after JAX had started its backend, so XLA's small-loop "
            "option could not be set: single trajectories will run several times slower. "
            f"Import sixdof_jax before creating JAX arrays, or set XLA_FLAGS="
            f"'{_EXTRA}{OPTION}={n}' yourself ({ENV_VAR}=off silences this).",
            RuntimeWarning, stacklevel=3)
        return False
    environ["XLA_FLAGS"] = threshold_flag(flags, n)
    return True


#: Compiler options (``jax.jit(..., compiler_options=...)``) for the programs that work on one
#: trajectory's scalars and run once per call from Python: ``propagate`` called with concrete
#: arguments, a case's initial state, the outputs table. XLA:CPU's newer (MLIR) fusion
#: emitters pay off in the loops over a batch, where they vectorize; on scalar kernels they
#: emit the same code at about twice the compile time of the older emitters. With these
#: options a cold ``propagate`` of NESC case 6 compiles 1.3-1.5x faster and runs as fast
#: (docs/speed.md, sixth round). Batched programs (``propagate_batch``, a ``propagate`` under
#: ``vmap`` or an outer ``jit``) and other backends keep XLA's defaults.
SCALAR_PROGRAM_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


class ScalarJit:
    """``fun`` jitted twice: with :data:`SCALAR_PROGRAM_OPTIONS` for a call whose positional
    arguments are all concrete arrays (one trajectory, from Python) on the CPU backend, with
    XLA's defaults otherwise (under ``vmap``, an outer ``jit`` or ``grad``: possibly a batch;
    a GPU). Keyword arguments are the static ones; ``jit_kwargs`` go to both ``jax.jit``
    calls.

    ``__wrapped__`` is ``fun`` and :attr:`compiler_options` a concrete call's options (what
    :func:`sixdof_jax._exported.call` compiles a kept program with).
    """

    def __init__(self, fun, **jit_kwargs):
        import jax

        functools.update_wrapper(self, fun)
        self._traced = jax.jit(fun, **jit_kwargs)
        self._concrete = jax.jit(fun, compiler_options=dict(SCALAR_PROGRAM_OPTIONS),
                                 **jit_kwargs)

    @property
    def compiler_options(self) -> dict | None:
        """:data:`SCALAR_PROGRAM_OPTIONS` on the CPU backend (they are XLA:CPU's), else None."""
        import jax

        return dict(SCALAR_PROGRAM_OPTIONS) if jax.default_backend() == "cpu" else None

    def __call__(self, *args, **static):
        import jax

        from sixdof_jax._checks import all_concrete

        scalar = jax.default_backend() == "cpu" and all_concrete(args)
        return (self._concrete if scalar else self._traced)(*args, **static)
