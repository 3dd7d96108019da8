"""propagate_batch: vmap over states and model leaves, and the split over several devices."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.helpers import flat_model

import sixdof_jax  # noqa: F401
from sixdof_jax import aero
from sixdof_jax.batch.sharded import propagate_batch
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.model import Model
from sixdof_jax.core.state import State

KW = dict(dt=0.01, n_steps=40, save_every=10)


def _x0(h):
    return State(r_I=jnp.array([0.0, 0.0, -h]), v_B=jnp.array([200.0, 0.0, 5.0]),
                 att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.array([0.0, 0.1, 0.0]))


def test_batch_over_states_and_one_model_leaf_equals_a_loop():
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    hs, cds = [1000.0, 1500.0, 2000.0], [0.2, 0.3, 0.4]
    x0s = jax.tree.map(lambda *a: jnp.stack(a), *[_x0(h) for h in hs])
    models = Model(vehicle=model.vehicle, planet=model.planet, atmosphere=model.atmosphere,
                   wind=model.wind, aero=aero.DragCoefficient(C_D=jnp.asarray(cds)),
                   rates=model.rates)
    axes = Model(vehicle=None, planet=None, atmosphere=None, wind=None,
                 aero=aero.DragCoefficient(C_D=0), rates=model.rates)
    tr = propagate_batch(models, x0s, model_axes=axes, **KW)
    for i, (h, cd) in enumerate(zip(hs, cds)):
        m = Model(vehicle=model.vehicle, planet=model.planet, atmosphere=model.atmosphere,
                  wind=model.wind, aero=aero.DragCoefficient(C_D=jnp.asarray(cd)),
                  rates=model.rates)
        one = propagate(m, _x0(h), **KW)
        np.testing.assert_allclose(np.asarray(tr.x_end.r_I[i]), np.asarray(one.x_end.r_I),
                                   rtol=1e-13)


def test_batch_over_model_leaves_only_shares_the_initial_state():
    # x0_axes=None: every member starts from the same state (propagate_batch gives each its
    # copy); the members differ by C_D alone
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    cds = [0.2, 0.3, 0.5]
    models = Model(vehicle=model.vehicle, planet=model.planet, atmosphere=model.atmosphere,
                   wind=model.wind, aero=aero.DragCoefficient(C_D=jnp.asarray(cds)),
                   rates=model.rates)
    axes = Model(vehicle=None, planet=None, atmosphere=None, wind=None,
                 aero=aero.DragCoefficient(C_D=0), rates=model.rates)
    tr = propagate_batch(models, _x0(1000.0), model_axes=axes, x0_axes=None, **KW)
    assert tr.x_end.r_I.shape == (3, 3)
    for i, cd in enumerate(cds):
        m = Model(vehicle=model.vehicle, planet=model.planet, atmosphere=model.atmosphere,
                  wind=model.wind, aero=aero.DragCoefficient(C_D=jnp.asarray(cd)),
                  rates=model.rates)
        one = propagate(m, _x0(1000.0), **KW)
        for a, b in zip(jax.tree.leaves(tr.x_end), jax.tree.leaves(one.x_end)):
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-13, atol=1e-12)
        assert int(tr.status[i]) == int(one.status)


def test_batch_rejects_bad_axes():
    model = flat_model(aero.NoAero())
    with pytest.raises(ValueError, match="nothing is batched"):
        propagate_batch(model, _x0(1000.0), x0_axes=None, **KW)
    with pytest.raises(ValueError, match="None or 0"):
        propagate_batch(model, _x0(1000.0), x0_axes=1, **KW)
    x0s = jax.tree.map(lambda *a: jnp.stack(a), _x0(1.0), _x0(2.0))
    with pytest.raises(ValueError, match="dt"):
        propagate_batch(model, x0s, dt=-0.1, n_steps=10)
    bad = State(r_I=x0s.r_I, v_B=x0s.v_B[:1], att=x0s.att, omega_B=x0s.omega_B)
    with pytest.raises(ValueError, match="disagree"):
        propagate_batch(model, bad, **KW)


@pytest.mark.slow  # a child interpreter with two devices compiles everything again
def test_split_over_two_host_devices_matches_one_device():
    # Several devices exist only if XLA is told so before it starts: a fresh interpreter.
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
        import jax, jax.numpy as jnp, numpy as np
        jax.config.update("jax_enable_x64", True)  # as tests/conftest.py does
        from tests.helpers import flat_model
        from sixdof_jax import aero
        from sixdof_jax.batch.sharded import propagate_batch
        from sixdof_jax.core.state import State
        assert len(jax.devices()) == 2
        x0s = State(r_I=jnp.array([[0., 0., -1000.], [0., 0., -1500.], [0., 0., -2000.]]),
                    v_B=jnp.tile(jnp.array([200., 0., 5.]), (3, 1)),
                    att=jnp.tile(jnp.array([1., 0., 0., 0.]), (3, 1)),
                    omega_B=jnp.tile(jnp.array([0., 0.1, 0.]), (3, 1)))
        model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
        kw = dict(dt=0.01, n_steps=40, save_every=10)
        two = propagate_batch(model, x0s, **kw)  # 3 trajectories over 2 devices: padded
        one = propagate_batch(model, x0s, devices=jax.devices()[:1], **kw)
        for a, b in zip(jax.tree.leaves(two), jax.tree.leaves(one)):
            assert a.shape == b.shape, (a.shape, b.shape)
            # a different batch per program may vectorize differently: round-off, not more
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(b).max()))
        # the lowest member hits the ground (the crossings refined on each device's share)
        kw = dict(kw, stop_alt_m=998.0)
        two = propagate_batch(model, x0s, **kw)
        one = propagate_batch(model, x0s, devices=jax.devices()[:1], **kw)
        assert [int(s) for s in two.status] == [1, 0, 0], two.status  # GROUND_IMPACT, COMPLETED
        for a, b in zip(jax.tree.leaves(two), jax.tree.leaves(one)):
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(b).max()))
        assert float(two.t_event[0]) < 0.4 and float(two.x_event.r_I[0, 2]) > -998.0 - 1e-6
        print("ok")
    """)
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")


# the dispersed planet is its own batch program: the slow lane (tests/conftest.py)
@pytest.mark.parametrize("disperse_planet", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_batch_ground_impacts_equal_single_runs(disperse_planet):
    # propagate_batch refines each member's ground crossing one member at a time
    # (integrate.refine_impact under lax.map); the impact time and state must be those of
    # the single runs, on a rotating ellipsoid, with the planet shared or dispersed
    import dataclasses

    from sixdof_jax.env.kinematics import initial_state
    from sixdof_jax.env.atmosphere import Atmosphere
    from sixdof_jax.env.planet import Planet
    from sixdof_jax.env.wind import NoWind

    vehicle, rates = flat_model(aero.NoAero()).vehicle, flat_model(aero.NoAero()).rates
    planet = Planet.wgs84()
    alts, cds = [150.0, 220.0, 400.0], [0.2, 0.3, 0.4]
    omegas = [7.0e-5, 7.292115e-5, 7.6e-5] if disperse_planet else [planet.omega_rad_s] * 3
    planets = [dataclasses.replace(planet, omega_rad_s=w) for w in omegas]
    x0s = [initial_state(p, lat=0.3, lon=-1.0, alt=h, v_NED=[40.0, -10.0, 20.0],
                         euler=[0.0, 0.1, 0.2], omega_B=[0.0, 0.2, 0.1])
           for p, h in zip(planets, alts)]
    kw = dict(dt=0.05, n_steps=200, save_every=10)

    def model(p, cd):
        return Model(vehicle=vehicle, planet=p, atmosphere=Atmosphere.us76(), wind=NoWind(),
                     aero=aero.DragCoefficient(C_D=jnp.asarray(cd)), rates=rates)

    stack = lambda *a: jnp.stack([jnp.asarray(v) for v in a])  # noqa: E731
    p_batch = jax.tree.map(stack, *planets) if disperse_planet else planet
    models = dataclasses.replace(model(p_batch, 0.0), aero=aero.DragCoefficient(C_D=stack(*cds)))
    axes = Model(vehicle=None, planet=jax.tree.map(lambda _: 0, planet) if disperse_planet
                 else None, atmosphere=None, wind=None, aero=aero.DragCoefficient(C_D=0),
                 rates=rates)
    tr = propagate_batch(models, jax.tree.map(stack, *x0s), model_axes=axes, **kw)
    for i in range(3):
        one = propagate(model(planets[i], cds[i]), x0s[i], **kw)
        assert one.event == "ground_impact" and int(tr.status[i]) == int(one.status)
        # the batch writes the RK4 stages out, the single run rolls them: round-off apart,
        # grown over 150 tumbling steps to ~1e-10 under the tests' LLVM -O0 (conftest); an
        # unrefined or misplaced crossing is off by up to a step, ~1e-3 s and metres
        np.testing.assert_allclose(float(tr.t_event[i]), float(one.t_event), rtol=1e-10)
        for a, b in zip(jax.tree.leaves(tr.x_event), jax.tree.leaves(one.x_event)):
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-8, atol=1e-8)
    assert len({float(t) for t in tr.t_event}) == 3  # the members differ
    # traced (propagate_batch inside jit), the refinement is part of the program: the same
    traced = jax.jit(lambda m, x: propagate_batch(m, x, model_axes=axes, **kw))(
        models, jax.tree.map(stack, *x0s))
    np.testing.assert_allclose(np.asarray(traced.t_event), np.asarray(tr.t_event), rtol=1e-12)


def test_a_batch_that_does_not_hit_the_ground_runs_no_refinement(monkeypatch):
    # the ground crossings are refined by a second program, run only for a chunk in which a
    # member hit the ground (sharded.propagate_batch)
    from sixdof_jax.batch import sharded

    calls = []
    real = sharded._compiled

    def counting(*a):
        fn, refine = real(*a)
        return fn, lambda *b: calls.append(1) or refine(*b)

    monkeypatch.setattr(sharded, "_compiled", counting)
    x0s = State(r_I=jnp.array([[0.0, 0.0, -1000.0], [0.0, 0.0, -1003.0]]),
                v_B=jnp.tile(jnp.array([100.0, 0.0, 10.0]), (2, 1)),
                att=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (2, 1)),
                omega_B=jnp.zeros((2, 3)))
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    kw = dict(dt=0.05, n_steps=8, save_every=4, devices=jax.devices()[:1])
    miss = propagate_batch(model, x0s, stop_alt_m=990.0, **kw)  # falls about 4 m
    assert [int(s) for s in miss.status] == [0, 0] and calls == []
    hit = propagate_batch(model, x0s, stop_alt_m=998.0, chunk_size=1, **kw)
    assert [int(s) for s in hit.status] == [1, 0] and calls == [1]  # only the first chunk
    one = propagate(model, jax.tree.map(lambda v: v[0], x0s), dt=0.05, n_steps=8,
                    save_every=4, stop_alt_m=998.0)
    np.testing.assert_allclose(float(hit.t_event[0]), float(one.t_event), rtol=1e-12)


def test_batch_default_stop_is_propagates_auto_member_by_member():
    # stop_alt_m defaults to "auto" as in propagate: a member starting at 0 m sinking runs
    # its steps (no ground stop; with 0.0 it would end at step 0), one starting above 0 m
    # stops at the ground, in the same batch
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    x0s = State(r_I=jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, -3.0]]),
                v_B=jnp.tile(jnp.array([100.0, 0.0, 10.0]), (2, 1)),
                att=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (2, 1)),
                omega_B=jnp.zeros((2, 3)))
    kw = dict(dt=0.05, n_steps=8, save_every=4)
    tr = propagate_batch(model, x0s, devices=jax.devices()[:1], **kw)
    assert [int(s) for s in tr.status] == [0, 1]  # running to the end; ground impact
    np.testing.assert_allclose(float(tr.t_end[0]), 8 * 0.05, rtol=1e-15)
    free = propagate(model, jax.tree.map(lambda v: v[0], x0s), stop_alt_m=None, **kw)
    hit = propagate(model, jax.tree.map(lambda v: v[1], x0s), stop_alt_m=0.0, **kw)
    assert hit.event == "ground_impact"
    np.testing.assert_allclose(np.asarray(tr.x_end.r_I[0]), np.asarray(free.x_end.r_I),
                               rtol=1e-13)
    np.testing.assert_allclose(float(tr.t_event[1]), float(hit.t_event), rtol=1e-12)
    # an explicit level is still one level for the whole batch; a bad word is refused
    both = propagate_batch(model, x0s, stop_alt_m=0.0, devices=jax.devices()[:1], **kw)
    assert int(both.status[0]) == 1 and float(both.t_end[0]) == 0.0
    with pytest.raises(ValueError, match="stop_alt_m"):
        propagate_batch(model, x0s, stop_alt_m="ground", **kw)
