"""The XLA:CPU small-loop option set at import, and the one-trajectory programs' compiler
options (sixdof_jax._xla_flags)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sixdof_jax import _xla_flags as xf

REPO = Path(__file__).resolve().parents[2]


def test_threshold_flag_adds_or_extends_the_backend_options():
    entry = f"{xf.OPTION}=4096"
    assert xf.threshold_flag("", 4096) == f"--xla_backend_extra_options={entry}"
    got = xf.threshold_flag("--xla_force_host_platform_device_count=2 "
                            "--xla_backend_extra_options=a=1,b=2", 4096)
    # one list, extended: a second --xla_backend_extra_options would replace the first
    assert got == ("--xla_force_host_platform_device_count=2 "
                   f"--xla_backend_extra_options=a=1,b=2,{entry}")


def test_configure_leaves_an_existing_choice_and_honours_off():
    env = {"XLA_FLAGS": f"--xla_backend_extra_options={xf.OPTION}=7"}
    assert xf.configure(env) is False
    assert env == {"XLA_FLAGS": f"--xla_backend_extra_options={xf.OPTION}=7"}
    env = {xf.ENV_VAR: "off"}
    assert xf.configure(env) is False and "XLA_FLAGS" not in env


@pytest.mark.parametrize("bad", ["lots", "-5", "1.5"])
def test_configure_names_a_bad_setting(bad):
    with pytest.raises(ValueError, match=f"{xf.ENV_VAR}='{bad}'.*number of bytes"):
        xf.configure({xf.ENV_VAR: bad})


def test_configure_after_jax_started_warns_and_changes_nothing():
    import jax.numpy as jnp

    jnp.zeros(1).block_until_ready()  # JAX has started in this process
    env = {}
    with pytest.warns(RuntimeWarning, match="imported after JAX had started"):
        assert xf.configure(env) is False
    assert "XLA_FLAGS" not in env


_CHILD = textwrap.dedent("""
    import json, sys
    import sixdof_jax as sj
    import jax
    case = sj.load_case("nesc_06")
    f = jax.jit(lambda m, x: sj.propagate(m, x, dt=case.dt, n_steps=40, save_every=10,
                                          stop_alt_m=None).x_end)
    c = f.lower(case.model, case.x0).compile()
    x = c(case.model, case.x0)
    print(json.dumps({"hoisted": "xla_cpu_small_call" in c.as_text(),
                      "x": [float(v) for v in jax.tree.leaves(x) for v in v.ravel()]}))
""")


def _child(setting):
    env = {**os.environ, xf.ENV_VAR: setting,
           "XLA_FLAGS": "--xla_backend_optimization_level=0"}  # as conftest: a quicker compile
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_step_loop_is_one_function_and_the_results_do_not_change():
    """In a fresh process the option takes effect (the propagation loop is compiled as XLA's
    'small call'); with the option off it is not; the final states agree to round-off."""
    on, off = _child(str(xf.DEFAULT_BYTES)), _child("off")
    assert on["hoisted"] and not off["hoisted"]
    np.testing.assert_allclose(on["x"], off["x"], rtol=1e-13, atol=1e-12)


def test_concrete_calls_compile_with_the_scalar_options_traced_calls_with_the_defaults():
    """ScalarJit: a call on concrete arrays goes to the jit with SCALAR_PROGRAM_OPTIONS; a
    call under a trace (vmap: possibly a batch; an outer jit, where JAX refuses a nested
    jit's compiler options) to XLA's defaults; the numbers agree to round-off."""
    import jax
    import jax.numpy as jnp

    f = xf.ScalarJit(lambda x, *, k: jnp.sin(x) * k + jnp.sqrt(x), static_argnames=("k",))
    assert f.compiler_options == xf.SCALAR_PROGRAM_OPTIONS
    a = f(jnp.asarray(0.7), k=2.0)
    assert (f._concrete._cache_size(), f._traced._cache_size()) == (1, 0)
    with pytest.raises(ValueError, match="compiler_options"):  # what the dispatch avoids
        jax.jit(lambda x: f._concrete(x, k=2.0))(0.7)
    b = jax.vmap(lambda x: f(x, k=2.0))(jnp.asarray([0.7, 0.2]))
    c = jax.jit(lambda x: f(x, k=2.0))(0.2)
    np.testing.assert_allclose(float(b[0]), float(a), rtol=1e-15)
    np.testing.assert_allclose(float(b[1]), np.sin(0.2) * 2.0 + np.sqrt(0.2), rtol=1e-15)
    np.testing.assert_allclose(float(c), float(b[1]), rtol=1e-15)


def test_the_propagator_uses_the_scalar_options_for_one_trajectory_only():
    import jax
    import jax.numpy as jnp

    from sixdof_jax import aero
    from sixdof_jax.core import integrate
    from sixdof_jax.core.state import State
    from tests.helpers import flat_model

    model = flat_model(aero.NoAero())
    x0 = State(r_I=jnp.array([0.0, 0.0, -100.0]), v_B=jnp.array([50.0, 0.0, 0.0]),
               att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))
    fn = integrate._propagate
    n0 = fn._concrete._cache_size()
    one = integrate.propagate(model, x0, dt=0.01, n_steps=7, stop_alt_m=None)
    assert fn._concrete._cache_size() == n0 + 1
    xs = jax.tree.map(lambda v: jnp.stack([v, v]), x0)
    two = jax.vmap(lambda x: integrate.propagate(model, x, dt=0.01, n_steps=7,
                                                 stop_alt_m=None))(xs)
    np.testing.assert_allclose(np.asarray(two.x_end.r_I[1]), np.asarray(one.x_end.r_I),
                               rtol=1e-14)
