"""The coupled driver in chunks (sixdof_jax.cfd.coupled.start/advance) against one call.

Reference: the same run as one :func:`propagate_coupled` call (an independent path through the
code: one scan over all requests from the start carry). A chunked run starts each chunk from
the previous chunk's carry, so every sample, the final state and the final carry must agree to
round-off: cubic and quintic substeps, with a jet pulse whose plenum is ramping across a chunk
boundary, and a startup history that spans a chunk boundary. The carry's JSON form (what
sixdof_jax.cfd.runlog writes at a checkpoint) must read back bit for bit.
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax.aero.jet_interaction import JetInteraction
from sixdof_jax.cfd import coupled as cd
from sixdof_jax.cfd import jets as J
from sixdof_jax.cfd import startup
from sixdof_jax.cfd.runlog import carry_from_json, carry_to_json
from sixdof_jax.env.kinematics import initial_state
from tests.helpers import LinearPitchYaw, finner_vehicle, flat_model

DT, K, N_HIST, N_FREE, CHUNK = 4e-4, 2, 4, 5, 3  # history rows 0-3 cross the boundary at 3


@pytest.fixture(scope="module")
def flight():
    veh = finner_vehicle()
    jets = J.Jets.create(r_B=[[-0.1, 0.0, 0.015]], d_B=[[0.0, 0.0, 1.0]], A_t_m2=2e-6,
                         p0_ref_Pa=2.0e6, T0_ref_K=300.0, k_up_Pa_s=2.0e9, k_down_Pa_s=4.0e9)
    # on from t = -2.7 Δt (inside the history) to 1.3 Δt: the plenum is ramping up across the
    # chunk boundary (requests 2 | 3) and down in free flight
    sched = J.Schedule(t_s=jnp.array([-2.7 * DT, 1.3 * DT]), levels=jnp.array([[1.0], [0.0]]))
    # a state-dependent aero model (cheap to compile) plus the jet interaction, which reads the
    # substep plenum state the driver sends
    aero = JetInteraction(inner=LinearPitchYaw(C_A=0.3, C_Na=10.0, C_ma=-20.0, C_mq=-200.0),
                          jets=jets, K_F=jnp.asarray(1.5),
                          K_M=jnp.asarray(2.0), S_m2=veh.S_m2, L_axes_m=veh.L_axes_m)
    model = flat_model(aero, vehicle=veh)
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[680.0, 0, 0],
                       euler=[0.0, math.radians(2.0), 0.0], omega_B=[3.0, 5.0, -2.0])
    hist = startup.history(model, x0, 0.0, dt=DT, n_hist=N_HIST, tau_s=2e-3)
    return model, x0, hist, jets, sched


# each order is its own coupled program; the quintic one runs in the slow lane
@pytest.mark.parametrize("order", ["cubic", pytest.param("quintic", marks=pytest.mark.slow)])
def test_chunked_run_equals_one_call(order, flight):
    model, x0, hist, jets, sched = flight
    cp = cd.Coupling(k=K, order=order, jets=jets, controller=sched)
    one = cd.propagate_coupled(model, x0, dt=DT, n_steps=N_FREE, coupling=cp, history=hist)
    assert int(one.event) == 0 and bool(np.all(one.valid))
    # the jet is really ramping and the history really forced across the chunk boundary
    assert np.asarray(one.forced).tolist() == [True] * N_HIST + [False] * N_FREE
    assert np.ptp(np.asarray(one.p0)[CHUNK - 1:CHUNK + 1]) > 0

    cps, carry = cd.start(model, x0, dt=DT, coupling=cp, history=hist)
    parts, total = [], N_HIST + N_FREE
    while int(carry.n) < total:
        n = min(CHUNK, total - int(carry.n))
        # the carry at each boundary goes through its JSON form, as a resume restores it
        text = json.dumps(carry_to_json(carry))
        back = carry_from_json(json.loads(text), carry)
        for a, b in zip(jax.tree.leaves(carry), jax.tree.leaves(back)):
            assert np.asarray(a).dtype == np.asarray(b).dtype
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        tr, carry = cd.advance(model, back, dt=DT, n_steps=n, coupling=cps, x0=x0, history=hist)
        parts.append(tr)
    assert len(parts) == 3
    cat = jax.tree.map(lambda *a: np.concatenate([np.atleast_1d(np.asarray(v)) for v in a]),
                       *[(p.t, p.x, p.C, p.p0, p.PR, p.T_nd, p.F_jet_B, p.M_jet_B, p.forced)
                         for p in parts])
    ref = (one.t, one.x, one.C, one.p0, one.PR, one.T_nd, one.F_jet_B, one.M_jet_B, one.forced)
    worst = 0.0
    for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(cat)):
        a, b = np.asarray(a, float), np.asarray(b, float)
        scale = max(float(np.max(np.abs(a))), 1e-300)
        worst = max(worst, float(np.max(np.abs(a - b))) / scale)
    for a, b in zip(jax.tree.leaves(one.x_end), jax.tree.leaves(parts[-1].x_end)):
        worst = max(worst, float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                    / float(np.max(np.abs(np.asarray(a)))))
    print(f"{order}: chunks of {CHUNK} vs one call, max leaf-relative difference {worst:.1e}")
    assert worst <= 1e-13
    assert float(parts[-1].t_end) == float(one.t_end) and int(parts[-1].n_steps) == total


def test_carry_from_another_run_is_refused(flight):
    model, x0, hist, jets, sched = flight
    _, with_jet = cd.start(model, x0, dt=DT, coupling=cd.Coupling(
        k=K, jets=jets, controller=sched), history=hist)
    _, no_jet = cd.start(model, x0, dt=DT, coupling=cd.Coupling(k=K), history=hist)
    obj = carry_to_json(no_jet)
    with pytest.raises(ValueError, match=r"p0 has shape \(0,\), this run's \(1,\)"):
        carry_from_json(obj, with_jet)
    obj.pop(next(iter(obj)))
    with pytest.raises(ValueError, match="does not fit this run"):
        carry_from_json(obj, with_jet)
