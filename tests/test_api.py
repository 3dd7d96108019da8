"""The public face: ``import sixdof_jax as sj`` and ``sj.replace`` on nested models."""

from __future__ import annotations

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj


def test_import_sixdof_jax_as_sj_gives_the_entry_points():
    res = subprocess.run([sys.executable, "-c",
                          "import sixdof_jax as sj; print(sj.propagate, sj.load_case)"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "function propagate" in res.stdout and "function load_case" in res.stdout
    for name in ("propagate", "propagate_batch", "Trajectory", "Model", "State",
                 "initial_state", "load_case", "DragCoefficient", "Surrogate", "Callback",
                 "make_reference", "cfd_pose", "EVENTS", "replace", "NoWind"):
        assert name in sj.__all__ and hasattr(sj, name), name
    assert all(hasattr(sj, n) for n in sj.__all__)


def test_event_codes_have_names_and_messages():
    from sixdof_jax.core import events

    assert sj.EVENTS[sj.GROUND_IMPACT] == "ground_impact"
    assert events.is_ok(sj.FINAL_TIME) and events.is_ok("completed")
    assert not events.is_ok(sj.NONFINITE) and not events.is_ok("oracle_failed")
    assert "oracle" in events.message(sj.ORACLE_FAILED)
    with pytest.raises(ValueError, match="unknown event"):
        events.is_ok("crashed")


def test_replace_changes_nested_leaves_and_nothing_else():
    case = sj.load_case("nesc_03")  # the brick: a damping model, vehicle with b and c
    m = case.model
    m2 = sj.replace(m, {"vehicle.m_kg": 3.0, "aero.C_lp": -1.5})
    assert float(m2.vehicle.m_kg) == 3.0 and float(m2.aero.C_lp) == -1.5
    assert float(m.vehicle.m_kg) != 3.0  # the original is untouched
    assert m2.planet is m.planet and m2.aero.C_mq is m.aero.C_mq  # untouched parts shared
    m3 = m.replace("aero.C_mq", 7.0)
    assert float(m3.aero.C_mq) == 7.0
    # NamedTuple fields (surrogate params) and tuple indices (summed terms)
    s = sj.Model(vehicle=m.vehicle, planet=m.planet, atmosphere=m.atmosphere, wind=m.wind,
                 aero=sj.Sum(terms=(sj.DragCoefficient(C_D=0.1), sj.Surrogate.default("anf"))))
    s2 = sj.replace(s, {"aero.terms.0.C_D": 0.3, "aero.terms.1.params.C_mq": -1.0})
    assert float(s2.aero.terms[0].C_D) == 0.3 and float(s2.aero.terms[1].params.C_mq) == -1.0
    assert isinstance(s2.aero.terms, tuple)


@pytest.mark.parametrize("path, word", [("aero.C_X", "has no field 'C_X'; fields: C_lp"),
                                        ("vehicle.m_kg.x", "a leaf"),
                                        ("aero", None)])
def test_replace_bad_paths_name_what_exists(path, word):
    m = sj.load_case("nesc_03").model
    if word is None:  # replacing a whole subtree is fine
        assert sj.replace(m, path, sj.NoAero()).aero == sj.NoAero()
        return
    with pytest.raises(KeyError, match=word):
        sj.replace(m, path, 1.0)


def test_replace_is_differentiable_through_a_leaf():
    case = sj.load_case("nesc_01")

    def f(C_D):
        model = case.model.replace("aero.C_D", C_D)
        tr = sj.propagate(model, case.x0, dt=0.1, n_steps=20, scheme="standard")
        return sj.geodetic(model.planet, tr.x_end.r_I, tr.t_end).alt

    # forward mode: one input, and a third of reverse mode's compile (reverse mode through
    # propagate is tested in tests/core/test_integrate.py and tests/aero/test_oracles.py)
    # the altitude carries ~1e-9 m of geodesy round-off; a step of 1e-2 in C_D moves it by
    # ~4e-4 m, so the central difference is good to ~1e-6 (its h^2 term is smaller still)
    h = 1e-2
    # one compiled program gives the derivative at 0.1 and the values at 0.1 +- h
    jvp = jax.jit(jax.vmap(lambda c: jax.jvp(f, (c,), (jnp.ones_like(c),))))
    alt, dalt = jvp(jnp.asarray([0.1, 0.1 + h, 0.1 - h]))
    g = dalt[0]
    fd = (alt[1] - alt[2]) / (2 * h)
    assert float(g) > 0.0
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-5)
