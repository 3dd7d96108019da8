"""Test configuration, and how the suite is laid out and run.

Tests
-----
Two lanes, both on two worker processes that each take whole files (a file's tests share
their compiled programs):

* the fast lane, for developers: ``python -m pytest -q -n 2 --dist loadfile -m "not slow"
  tests``, under 5 minutes on the two-core machine here;
* the full suite, in CI (``.ci/run``, the README's command): the same without ``-m``, with
  ``--nbmake notebooks``: the slow tests and the notebooks too.

A test is marked ``@pytest.mark.slow`` (a module: ``pytestmark = pytest.mark.slow``) when it
costs more than about 10 s of its own: a program compiled for it alone (a model structure no
other test uses, reverse mode through a whole trajectory), a child process that compiles
again, a fit. Marking a test whose programs a later test of its file reuses saves nothing:
the compile moves to that test. The command line's tests are in tests/cli/; fixtures shared
by several modules live in a ``conftest.py``, other shared code in helper modules
(tests/helpers.py, tests/fun3d_helpers.py); no test module imports another
(tests/test_suite_shape.py checks it).

Compilation dominates this suite's time on a 2-core CI machine. Unless the caller set
``XLA_FLAGS`` already, the tests ask XLA's CPU backend for LLVM optimization level 0: it
halves compile time and leaves results unchanged (HLO-level optimizations and floating-point
semantics are the same; only machine-code quality drops). Benchmarks never run under it.
"""

import os
import sys

if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0"
    ).strip()

# the CLI caches compiled programs in ~/.cache by default: tests must not write there
os.environ.setdefault("SIXDOF_JAX_CACHE", "off")

# the library changes no JAX setting on import (sixdof_jax.config): a program using it
# switches double precision on itself, before creating arrays, and so does the suite
import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def fake(monkeypatch):
    """The fake ``fun3d`` package (oracles/fake_fun3d) importable, fresh for the test."""
    from tests.fun3d_helpers import FAKE

    monkeypatch.syspath_prepend(FAKE)
    for m in [m for m in sys.modules if m == "fun3d" or m.startswith("fun3d.")]:
        monkeypatch.delitem(sys.modules, m)
    import fun3d

    fun3d.reset()
    yield fun3d
    fun3d.reset()
