"""No import side effects; the explicit settings of sixdof_jax.config and sixdof_jax._config.

* ``import sixdof_jax`` leaves ``os.environ`` and JAX's configuration as they were, and starts
  no backend (checked in a fresh process);
* with x64 off the entry points raise, saying how to switch it on;
* ``config.small_loops()`` adds XLA:CPU's small-loop threshold before JAX starts, keeps a
  choice already made, honours ``SIXDOF_JAX_SMALL_LOOP_BYTES``, refuses once JAX has started;
  in a fresh process the step loop then compiles as one function, with the same numbers.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sixdof_jax import _config, config

REPO = Path(__file__).resolve().parents[2]


def _python(code: str, env_extra: dict | None = None, drop=("XLA_FLAGS", "JAX_ENABLE_X64")):
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update(env_extra or {})
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_changes_no_environment_and_no_jax_setting():
    got = _python("""
        import json, os
        before = dict(os.environ)
        import jax
        x64_before = jax.config.jax_enable_x64
        import sixdof_jax
        from jax._src import xla_bridge
        print(json.dumps({"env_same": dict(os.environ) == before,
                          "xla_flags": os.environ.get("XLA_FLAGS"),
                          "x64": [x64_before, jax.config.jax_enable_x64],
                          "backend": xla_bridge.backends_are_initialized()}))
    """)
    assert got == {"env_same": True, "xla_flags": None, "x64": [False, False], "backend": False}


def test_entry_points_refuse_single_precision_and_say_how_to_fix_it():
    got = _python("""
        import json
        import sixdof_jax as sj
        msgs = []
        for f in (lambda: sj.load_case("nesc_06"),
                  lambda: sj.Vehicle.create(m_kg=1.0, I_B_kg_m2=[1.0, 1.0, 1.0], S_m2=1.0,
                                            L_m=1.0)):
            try:
                f()
                msgs.append(None)
            except RuntimeError as e:
                msgs.append(str(e))
        print(json.dumps(msgs))
    """)
    assert all(m is not None and "jax.config.update('jax_enable_x64', True)" in m for m in got)


def test_threshold_flag_adds_or_extends_the_backend_options():
    entry = f"{config.SMALL_LOOP_OPTION}=4096"
    assert config.threshold_flag("", 4096) == f"--xla_backend_extra_options={entry}"
    got = config.threshold_flag("--xla_force_host_platform_device_count=2 "
                                "--xla_backend_extra_options=a=1,b=2", 4096)
    # one list, extended: a second --xla_backend_extra_options would replace the first
    assert got == ("--xla_force_host_platform_device_count=2 "
                   f"--xla_backend_extra_options=a=1,b=2,{entry}")


def test_small_loops_keeps_an_existing_choice_and_honours_the_environment(monkeypatch):
    monkeypatch.setattr(config, "backend_started", lambda: False)  # as in a fresh process
    env = {"XLA_FLAGS": f"--xla_backend_extra_options={config.SMALL_LOOP_OPTION}=7"}
    assert config.small_loops(environ=env) is False
    assert env == {"XLA_FLAGS": f"--xla_backend_extra_options={config.SMALL_LOOP_OPTION}=7"}
    env = {_config.SMALL_LOOP_BYTES: "off"}
    assert config.small_loops(environ=env) is False and "XLA_FLAGS" not in env
    env = {_config.SMALL_LOOP_BYTES: "4096"}
    assert config.small_loops(environ=env) is True
    assert env["XLA_FLAGS"] == f"--xla_backend_extra_options={config.SMALL_LOOP_OPTION}=4096"
    env = {}
    assert config.small_loops(123, environ=env) is True
    assert env["XLA_FLAGS"].endswith(f"{config.SMALL_LOOP_OPTION}=123")


@pytest.mark.parametrize("bad", ["lots", "-5", "1.5"])
def test_a_bad_setting_is_named(bad, monkeypatch):
    monkeypatch.setattr(config, "backend_started", lambda: False)
    with pytest.raises(ValueError, match=f"{_config.SMALL_LOOP_BYTES}='{bad}'.*number of bytes"):
        config.small_loops(environ={_config.SMALL_LOOP_BYTES: bad})
    with pytest.raises(ValueError, match="nbytes must be an int"):
        config.small_loops(-1, environ={})


def test_small_loops_after_jax_started_raises_and_changes_nothing():
    import jax.numpy as jnp

    jnp.zeros(1).block_until_ready()  # JAX has started in this process
    assert config.backend_started()
    env = {}
    with pytest.raises(RuntimeError, match="after JAX started its backend"):
        config.small_loops(environ=env)
    assert "XLA_FLAGS" not in env


def test_every_environment_variable_is_read_in_one_module():
    # a string constant naming a SIXDOF_JAX_* variable (not a docstring) only in _config.py
    import ast

    def docstrings(tree):
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef)) and node.body:
                first = node.body[0]
                if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                    yield first.value

    holders = set()
    for p in (REPO / "sixdof_jax").rglob("*.py"):
        tree = ast.parse(p.read_text())
        skip = {id(c) for c in docstrings(tree)}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and id(node) not in skip and node.value.startswith("SIXDOF_JAX_")):
                holders.add(str(p.relative_to(REPO)))
    assert holders == {"sixdof_jax/_config.py"}, holders


_CHILD = """
    import json, sys
    import jax
    import sixdof_jax as sj
    sj.config.small_loops({nbytes})
    jax.config.update("jax_enable_x64", True)
    case = sj.load_case("nesc_06")
    f = jax.jit(lambda m, x: sj.propagate(m, x, dt=case.dt, n_steps=40, save_every=10,
                                          stop_alt_m=None).x_end)
    c = f.lower(case.model, case.x0).compile()
    x = c(case.model, case.x0)
    print(json.dumps({{"hoisted": "xla_cpu_small_call" in c.as_text(),
                      "x": [float(v) for v in jax.tree.leaves(x) for v in v.ravel()]}}))
"""


def test_the_step_loop_is_one_function_and_the_results_do_not_change():
    """In a fresh process the option takes effect (the propagation loop is compiled as XLA's
    'small call'); without it, it is not; the final states agree to round-off."""
    quick = {"XLA_FLAGS": "--xla_backend_optimization_level=0"}  # as conftest: quicker
    on = _python(_CHILD.format(nbytes=config.DEFAULT_SMALL_LOOP_BYTES), quick, drop=())
    off = _python(_CHILD.format(nbytes="").replace("sj.config.small_loops()", "pass"), quick,
                  drop=())
    assert on["hoisted"] and not off["hoisted"]
    np.testing.assert_allclose(on["x"], off["x"], rtol=1e-13, atol=1e-12)


def _xla_compiles_with_threshold(nbytes: int) -> bool:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["XLA_FLAGS"] = f"--xla_backend_extra_options={config.SMALL_LOOP_OPTION}={nbytes}"
    code = ("import jax, jax.numpy as jnp; "
            "jax.jit(lambda x: x + 1)(jnp.ones(2)).block_until_ready()")
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          timeout=120).returncode == 0


def test_small_loops_refuses_what_xla_cannot_parse_and_reads_only_its_own_option(monkeypatch):
    monkeypatch.setattr(config, "backend_started", lambda: False)
    # XLA itself parses the threshold as an int64: 2**63 fails the first compile
    assert _xla_compiles_with_threshold(2**63 - 1) and not _xla_compiles_with_threshold(2**63)
    with pytest.raises(ValueError, match=f"{_config.SMALL_LOOP_BYTES}='{2**63}'.*from 0 to"):
        config.small_loops(environ={_config.SMALL_LOOP_BYTES: str(2**63)})
    for bad in (2**63, True):  # a bool is no number of bytes
        with pytest.raises(ValueError, match="nbytes must be an int from 0 to"):
            config.small_loops(bad, environ={})
    env = {_config.SMALL_LOOP_BYTES: str(2**63 - 1)}
    assert config.small_loops(environ=env) is True
    env = {}
    assert config.small_loops(np.int64(64), environ=env) is True
    assert env["XLA_FLAGS"].endswith(f"{config.SMALL_LOOP_OPTION}=64")
    # another flag whose name starts with the option's is not the option
    env = {"XLA_FLAGS": f"--{config.SMALL_LOOP_OPTION}_other=1"}
    assert config.small_loops(99, environ=env) is True
    assert env["XLA_FLAGS"].endswith(f"--xla_backend_extra_options={config.SMALL_LOOP_OPTION}=99")
