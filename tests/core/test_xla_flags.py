"""The XLA:CPU small-loop option set at import (sixdof_jax._xla_flags)."""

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
