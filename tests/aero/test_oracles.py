"""The oracle path: native JAX surrogates vs the numpy callback bridge, the call contract, and
the physics of the paper's two reference shots (docs/design.md sections 5 and 6).

* Native vs callback: the same case run with :class:`sixdof_jax.aero.surrogate.Surrogate` (JAX) and
  through :class:`sixdof_jax.aero.callback.Callback` around :class:`oracles.SurrogateOracle` (numpy)
  gives the same trajectory to round-off, also under ``jax.vmap``; gradients agree with each
  other and with central finite differences of the whole propagation.
* Contract: one oracle call per step for the frozen scheme, four for the standard one; a
  failed reply ends the run keeping the last good state; bad replies and forbidden
  derivatives raise clear errors.
* The physics of the reference shots: tests/aero/test_reference_shots.py.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from oracles.interface import FlightCondition, OracleReply
from oracles.surrogate_oracle import SurrogateOracle
from sixdof_jax.core.events import Event
from sixdof_jax.aero import AeroContext, Surrogate
from sixdof_jax.aero.callback import Callback
from sixdof_jax.io import load_case
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.state import State
from tests.aero.helpers import DEG, GAMMA, R_AIR, _leaf_rel_err, _run, _with_aero  # noqa: F401

#: native vs callback, relative to each state leaf's largest magnitude over the run. Both
#: paths evaluate the same formulas in double precision (XLA vs numpy transcendental functions
#: differ by an ulp or so); over 200 steps of a stable, lightly damped motion that stays within
#: a few ulps. Measured: <= 2e-15. The bound leaves three orders of margin for other BLAS/libm.
ROUNDOFF_REL = 1e-12


#: one Callback per surrogate for the whole module: a compiled program is keyed on the
#: Callback's oracle and error log (both by identity, sixdof_jax/aero/errors.py), so sharing
#: them saves a compile per run (the oracles are stateless).
CALLBACKS = {"anf": Callback(SurrogateOracle("anf")), "siad": Callback(SurrogateOracle("siad"))}


def _callback(case):
    return CALLBACKS[case.model.aero.name]


# ---------------------------------------------------------------------------------------------
# native JAX surrogate == numpy oracle through the callback bridge


def test_anf_native_and_callback_agree_to_roundoff(anf_case, anf_native):
    tr_cb = _run(_with_aero(anf_case, _callback(anf_case)), anf_case.x0, anf_case)
    assert anf_native.event == tr_cb.event == Event.COMPLETED
    assert int(tr_cb.n_steps) == anf_case.n_steps == 200
    err = _leaf_rel_err(anf_native.x, tr_cb.x)
    assert err <= ROUNDOFF_REL, err
    np.testing.assert_allclose(tr_cb.C, anf_native.C, rtol=0, atol=1e-12)


def test_siad_segment_native_and_callback_agree_to_roundoff(siad_case):
    n = 200  # 3 ms: rates of 6100 deg/s, alpha_t from 1.8 to ~13 deg
    tr_n = _run(siad_case.model, siad_case.x0, siad_case, n_steps=n)
    tr_c = _run(_with_aero(siad_case, _callback(siad_case)), siad_case.x0, siad_case, n_steps=n)
    assert tr_n.event == tr_c.event == Event.COMPLETED
    assert int(tr_n.n_out_of_range) == 0
    err = _leaf_rel_err(tr_n.x, tr_c.x)
    assert err <= ROUNDOFF_REL, err


@pytest.mark.slow
def test_native_and_callback_agree_under_vmap(anf_case):
    # a batch of initial conditions: pitch rate, yaw rate and speed varied
    dq = jnp.array([0.0, 0.5, -1.0])
    dr = jnp.array([0.2, 0.0, 0.3])
    dv = jnp.array([0.0, -20.0, 15.0])
    x0 = anf_case.x0

    def start(dq, dr, dv):
        return State(r_I=x0.r_I, v_B=x0.v_B + jnp.array([dv, 0.0, 0.0]), att=x0.att,
                     omega_B=x0.omega_B + jnp.array([0.0, dq, dr]))

    def run(model):
        return jax.vmap(lambda a, b, c: _run(model, start(a, b, c), anf_case, n_steps=100))(
            dq, dr, dv)

    oracle = SurrogateOracle("anf")
    tr_n = run(anf_case.model)
    tr_c = run(_with_aero(anf_case, Callback(oracle, vmap_method="sequential")))
    assert oracle.n_calls >= 3 * 101  # sequential: every member asked every step
    err = _leaf_rel_err(tr_n.x, tr_c.x)
    assert err <= ROUNDOFF_REL, err
    # and the members differ (the batch really is a batch)
    assert float(jnp.ptp(tr_n.x_end.omega_B[:, 2])) > 1e-3


# ---------------------------------------------------------------------------------------------
# gradients: native vs callback vs central finite differences


#: gradient agreement. Native vs callback: the bridge's tangent is J @ dfc with J from central
#: differences of the numpy oracle (step 1e-6 (1 + |x|): truncation ~1e-12, round-off ~1e-10
#: relative per entry). Against central differences of the whole 200-step propagation (steps
#: below; the motion is nearly linear at these tiny angles): truncation and round-off ~1e-10.
#: Measured: native vs callback 4e-12; vs FD 3e-12 (initial rate), 5e-10 (C_ma scale). The
#: bounds (1e-6) allow for FD Jacobians of a less smooth oracle.
GRAD_NATIVE_VS_CALLBACK = 1e-6
GRAD_VS_FD = 1e-6


def _final_pitch_rate(model, x0, case, dq):
    x0 = State(r_I=x0.r_I, v_B=x0.v_B, att=x0.att,
               omega_B=x0.omega_B + jnp.stack([0.0, dq, 0.0]))
    return _run(model, x0, case).x_end.omega_B[1]


@pytest.mark.slow  # reverse mode through 200 steps: ~20-50 s of XLA compile on 2 cores
def test_gradients_native_callback_and_finite_differences(anf_case):
    case = anf_case
    params = Surrogate.default("anf").params

    def f_native(scale_cma, dq):
        p = params._replace(C_ma=scale_cma * jnp.asarray(params.C_ma))
        model = _with_aero(case, Surrogate(params=p, name="anf"))
        return _final_pitch_rate(model, case.x0, case, dq)

    cb_model = _with_aero(case, _callback(case))

    def f_callback(dq):
        return _final_pitch_rate(cb_model, case.x0, case, dq)

    g_scale, g_dq = jax.grad(f_native, argnums=(0, 1))(1.0, 0.0)
    g_dq_cb = jax.grad(f_callback)(0.0)

    h_s, h_q = 1e-5, 1e-4  # relative C_ma scale; rad/s of initial pitch rate
    fd_scale = (f_native(1.0 + h_s, 0.0) - f_native(1.0 - h_s, 0.0)) / (2 * h_s)
    fd_dq = (f_native(1.0, h_q) - f_native(1.0, -h_q)) / (2 * h_q)
    fd_dq_cb = (f_callback(h_q) - f_callback(-h_q)) / (2 * h_q)

    assert np.isfinite([g_scale, g_dq, g_dq_cb]).all()
    assert abs(float(g_scale)) > 1e-3 and abs(float(g_dq)) > 1e-2  # not trivially zero
    assert abs(g_scale - fd_scale) <= GRAD_VS_FD * abs(fd_scale), (g_scale, fd_scale)
    assert abs(g_dq - fd_dq) <= GRAD_VS_FD * abs(fd_dq), (g_dq, fd_dq)
    assert abs(g_dq_cb - fd_dq_cb) <= GRAD_VS_FD * abs(fd_dq_cb), (g_dq_cb, fd_dq_cb)
    assert abs(g_dq_cb - g_dq) <= GRAD_NATIVE_VS_CALLBACK * abs(g_dq), (g_dq_cb, g_dq)


# ---------------------------------------------------------------------------------------------
# the call contract


class CountingOracle:
    """Linear pitch/yaw aero in numpy that counts its calls (stateless)."""

    stateless = True

    def __init__(self):
        self.n_calls = 0
        self.steps = []

    def evaluate(self, request):
        self.n_calls += 1
        self.steps.append(request.step)
        fc = request.fc
        vV, wV = math.sin(fc.beta), math.sin(fc.alpha) * math.cos(fc.beta)
        C = [0.5, -10.0 * vV, 10.0 * wV, 0.0, -20.0 * wV, 20.0 * vV]
        return OracleReply(C=np.array(C))


def _small_start(case):
    x0 = case.x0
    return State(r_I=x0.r_I, v_B=x0.v_B, att=x0.att, omega_B=jnp.array([1.0, 2.0, -1.0]))


def test_frozen_oracle_is_asked_once_per_step_and_member_under_vmap(anf_case):
    # the rolled RK4 asks the frozen oracle in a branch on the stage index, which vmap
    # must keep a branch (a select would ask at all four stages)
    n, members = 7, 3
    oracle = CountingOracle()
    x0 = _small_start(anf_case)
    xs = State(r_I=jnp.stack([x0.r_I] * members), v_B=jnp.stack([x0.v_B] * members),
               att=jnp.stack([x0.att] * members),
               omega_B=x0.omega_B * jnp.array([[1.0], [0.5], [-1.0]]))
    model = _with_aero(anf_case, Callback(oracle, vmap_method="sequential"))
    tr = jax.vmap(lambda x: _run(model, x, anf_case, n_steps=n, scheme="frozen"))(xs)
    jax.block_until_ready(tr)
    assert oracle.n_calls == members * (n + 1), oracle.n_calls
    assert sorted(oracle.steps) == sorted(list(range(n + 1)) * members)


@pytest.mark.parametrize("scheme, calls_per_step", [("frozen", 1), ("standard", 4)])
def test_oracle_calls_per_step(anf_case, scheme, calls_per_step):
    n = 7
    oracle = CountingOracle()
    tr = _run(_with_aero(anf_case, Callback(oracle)), _small_start(anf_case), anf_case,
              n_steps=n, scheme=scheme)
    jax.block_until_ready(tr)
    # one more call after the last step: the coefficients at the final saved state
    assert oracle.n_calls == calls_per_step * n + 1, oracle.n_calls
    # every step asked with its own index, in order
    expected = [k for k in range(n) for _ in range(calls_per_step)] + [n]
    assert oracle.steps == expected


class FailingOracle(SurrogateOracle):
    """The ANF surrogate, failing (status 2) from step ``fail_at`` on, with coefficients
    ``fill`` (a failed solver's numbers: garbage, possibly NaN)."""

    def __init__(self, fail_at, fill=1e6):
        super().__init__("anf")
        self.fail_at, self.fill = fail_at, fill

    def evaluate(self, request):
        if request.step >= self.fail_at:
            return OracleReply(C=np.full(6, self.fill), status=2,
                               diagnostics={"error": "solver diverged"})
        return super().evaluate(request)


@pytest.mark.parametrize("fill", [1e6, np.nan])
def test_failed_reply_ends_run_and_keeps_last_good_state(anf_case, fill):
    n, k = 12, 7
    x0 = _small_start(anf_case)
    good = _run(_with_aero(anf_case, _callback(anf_case)), x0, anf_case, n_steps=n)
    bad = _run(_with_aero(anf_case, Callback(FailingOracle(k, fill))), x0, anf_case, n_steps=n)
    assert bad.event == Event.ORACLE_FAILED
    assert int(bad.n_steps) == k
    assert float(bad.t_end) == pytest.approx(k * anf_case.dt, rel=1e-12)
    # the last good state is the state at t_k of an unfailed run, finite, bit for bit
    for a, b in zip(jax.tree.leaves(bad.x_end), jax.tree.leaves(jax.tree.map(lambda v: v[k],
                                                                             good.x))):
        np.testing.assert_array_equal(a, b)
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(bad.x_end))
    assert np.asarray(bad.valid).tolist() == [True] * (k + 1) + [False] * (n - k - 1) + [True]


class WrongShapeOracle(CountingOracle):
    def evaluate(self, request):
        return OracleReply(C=np.zeros(5))


def test_bad_reply_shape_is_a_failed_step_with_a_clear_error(anf_case):
    # a malformed reply is the oracle's failure: the run ends with oracle_failed at step 0 and
    # the reason is recorded for the user (sixdof_jax.aero.callback.oracle_errors)
    from sixdof_jax.aero.callback import oracle_errors

    model = _with_aero(anf_case, Callback(WrongShapeOracle()))
    tr = jax.block_until_ready(_run(model, anf_case.x0, anf_case, n_steps=3))
    assert tr.event == Event.ORACLE_FAILED and int(tr.n_steps) == 0
    errs = oracle_errors(model)
    assert errs and errs[0].step == 0 and errs[0].type == "ValueError"
    assert "shape (5,); expected (6,)" in str(errs[0])


class StatefulOracle(CountingOracle):
    """A CFD-like oracle: stateful, no jacobian()."""

    stateless = False


def test_stateful_oracle_without_jacobian_refuses_differentiation():
    # on the bridge itself (a whole propagation would only add compile time): forward calls
    # are fine, jax.grad and jax.jvp raise with the reason
    cb = Callback(StatefulOracle())
    ctx = AeroContext(t=jnp.asarray(0.0), step=jnp.asarray(0, jnp.int32), dt=jnp.asarray(1e-3))

    def pitching_moment(alpha):
        fc = FlightCondition(2.0, alpha, 0.0, alpha, 2.8e5, 1.225, 340.3, 680.6, 1.4e6,
                             0.0, 0.0, 0.0)
        return cb(fc, ctx).C[4]

    assert float(pitching_moment(0.01)) == pytest.approx(-20.0 * math.sin(0.01))
    with pytest.raises(Exception, match="cannot differentiate through .* not marked stateless"):
        jax.block_until_ready(jax.grad(pitching_moment)(0.01))
    with pytest.raises(Exception, match="cannot differentiate through"):
        jax.block_until_ready(jax.jvp(pitching_moment, (0.01,), (1.0,)))


def test_standard_scheme_refuses_a_stateful_oracle(anf_case):
    # four stage requests share one step index: a step-keyed oracle would answer all four
    # with its first answer, a frozen step under another name
    model = _with_aero(anf_case, Callback(StatefulOracle()))
    with pytest.raises(ValueError, match="stateful"):
        _run(model, anf_case.x0, anf_case, n_steps=2, scheme="standard")
