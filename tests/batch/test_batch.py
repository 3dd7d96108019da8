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


def test_split_over_two_host_devices_matches_one_device():
    # Several devices exist only if XLA is told so before it starts: a fresh interpreter.
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
        import jax, jax.numpy as jnp, numpy as np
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
        print("ok")
    """)
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")
