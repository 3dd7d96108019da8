"""The peak total angle of attack carried as the pair that wins (``outcomes.Peaks``) is the
largest ``atan2(sqrt(v² + w²), u)`` of the valid states, computed here with numpy."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import sixdof_jax as sj
from sixdof_jax.core.airdata import air_data
from sixdof_jax.montecarlo.outcomes import PEAKS, Peaks


def _run(model, states, valid):
    acc = PEAKS.init(model, None, 0.0)
    upd = jax.jit(lambda acc, x, ok: PEAKS.update(acc, model, x, 0.0, ok))
    for x, ok in zip(states, valid):
        acc = upd(acc, x, jnp.asarray(ok))
    return [float(v) for v in Peaks.value(acc)]


def _state(x0, v_B):
    return dataclasses.replace(x0, v_B=jnp.asarray(v_B, float))


def test_the_winning_pair_gives_the_largest_valid_angle():
    case = sj.load_case("siad_2643")  # flat planet, still air: v_air,B = v_B
    rng = np.random.default_rng(7)
    v = rng.normal(size=(300, 3)) * [300.0, 40.0, 40.0]
    v[:40, 0] *= -1.0  # some beyond 90 degrees
    v[5] = 0.0  # still air: alpha_t = 0
    v[6] = [0.0, 3.0, -4.0]  # exactly 90 degrees
    valid = rng.random(300) < 0.8
    valid[0] = True
    v[7], valid[7] = [-300.0, 1e-3, 0.0], False  # the largest angle, masked out
    states = [_state(case.x0, vi) for vi in v]
    alpha, Q = _run(case.model, states, valid)
    ref = np.arctan2(np.hypot(v[:, 1], v[:, 2]), v[:, 0])[valid].max()
    np.testing.assert_allclose(alpha, ref, rtol=1e-15, atol=0)
    rho = float(air_data(case.model, states[0], 0.0).fc.rho)  # the case's constant air
    np.testing.assert_allclose(Q, (0.5 * rho * np.sum(v**2, axis=1))[valid].max(), rtol=1e-15)
    # the invalid states hold larger angles: leaving the mask out changes the answer
    assert np.arctan2(np.hypot(v[:, 1], v[:, 2]), v[:, 0]).max() > ref


def test_no_valid_state_is_minus_infinity_and_a_nan_angle_is_nan():
    case = sj.load_case("siad_2643")
    x = [_state(case.x0, [100.0, 1.0, 2.0]), _state(case.x0, [90.0, 30.0, 0.0])]
    assert _run(case.model, x, [False, False]) == [-np.inf, -np.inf]
    a, _ = _run(case.model, x + [_state(case.x0, [np.nan, 0.0, 0.0])], [True, True, True])
    assert np.isnan(a)
    only_still = _run(case.model, [_state(case.x0, [0.0, 0.0, 0.0])], [True])
    assert only_still[0] == 0.0
