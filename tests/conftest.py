"""Test configuration.

Compilation dominates this suite's time on a 2-core CI machine. Unless the caller set
``XLA_FLAGS`` already, the tests ask XLA's CPU backend for LLVM optimization level 0: it
halves compile time and leaves results unchanged (HLO-level optimizations and floating-point
semantics are the same; only machine-code quality drops). Benchmarks never run under it.
"""

import os

if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0"
    ).strip()

# the CLI caches compiled programs in ~/.cache by default: tests must not write there
os.environ.setdefault("SIXDOF_JAX_CACHE", "off")

# the library changes no JAX setting on import (sixdof_jax.config): a program using it
# switches double precision on itself, before creating arrays, and so does the suite
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
