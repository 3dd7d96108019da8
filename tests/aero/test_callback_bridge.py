"""The callback bridge's contract (sixdof_jax.aero.callback): failures become failed steps with
the reason recorded, derivatives with respect to t, dt and the pose are carried or refused,
batched vmap modes agree with sequential, no global cache keeps oracles alive, and the aero tree
is searched for the stateful guard and the frame reference.

Expected values are closed forms of the test oracles written here.
"""

from __future__ import annotations

import gc
import math
import threading
import time
import weakref
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from oracles.interface import FlightCondition, OracleReply
from sixdof_jax.core.events import Event
from sixdof_jax.aero import AeroContext, NoAero, Sum
from sixdof_jax.aero.callback import Callback, clear_oracle_errors, oracle_errors
from sixdof_jax.core.eom import aero_coefficients
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.rk4 import rk4_step
from sixdof_jax.env.kinematics import initial_state
from tests.helpers import flat_model

FC0 = (2.0, 0.01, 0.002, 0.0102, 2.8e5, 1.225, 340.3, 680.6, 1.4e6, 0.0, 0.001, 0.0)


def _fc(alpha=FC0[1]):
    v = list(FC0)
    v[1] = alpha
    return FlightCondition(*v)


class Pose(NamedTuple):  # a pose-like record: the bridge sends every field of ctx.pose
    r_O: jax.Array
    t_nd: jax.Array


class TimeDependent:
    """C depends on the flight condition, on t, dt and on the pose: closed-form derivatives."""

    stateless = True

    def evaluate(self, req):
        a, t, dt = req.fc.alpha, req.t, req.dt
        r = np.zeros(3) if req.pose is None else np.asarray(req.pose["r_O"])
        return OracleReply(C=np.array([t, 3.0 * a, t * t, dt * 10.0, r[0] * r[1], 2.0 * r[2]]))


class StatefulTimeDependent(TimeDependent):
    """The same answers, but stateful: its own Jacobian for fc only (or also for t)."""

    stateless = False

    def __init__(self, wrt=("fc",)):
        self.jacobian_wrt = wrt

    def jacobian(self, req):
        J = np.zeros((6, 12))
        J[1, 1] = 3.0
        return {"fc": J, "t": np.array([1.0, 0.0, 2.0 * req.t, 0, 0, 0])}


def _x0():
    from sixdof_jax.env.planet import Planet

    return initial_state(Planet.flat(), lat=0.0, lon=0.0, alt=1000.0, v_NED=[300.0, 0.0, 0.0],
                         euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])


def _ctx(t, dt=1e-3, pose=None, step=0):
    return AeroContext(t=t, step=jnp.asarray(step, jnp.int32), dt=dt, pose=pose)


# ---------------------------------------------------------------------------------------------
# 1. a raising oracle is a failed step


class RaisingAt:
    stateless = True

    def __init__(self, k):
        self.k = k

    def evaluate(self, req):
        if req.step >= self.k:
            raise RuntimeError(f"solver diverged (residual 1e9) at step {req.step}")
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))


def test_raising_oracle_ends_run_with_oracle_failed_and_keeps_accepted_steps():
    oracle = RaisingAt(4)
    model = flat_model(Callback(oracle))
    x0 = _x0()
    tr = jax.block_until_ready(propagate(model, x0, dt=1e-3, n_steps=8, stop_alt_m=None))
    assert tr.event == Event.ORACLE_FAILED
    assert int(tr.n_steps) == 4
    assert np.asarray(tr.valid).tolist() == [True] * 5 + [False] * 3 + [True]
    assert np.all(np.isfinite(np.asarray(tr.x_end.r_I)))
    # constant axial force for 4 steps: u(t) = u0 - (Q S C_A / m) t is not exactly linear (Q
    # falls with u), but it must have slowed and stayed finite
    assert float(tr.x_end.v_B[0]) < 300.0
    errs = oracle_errors(model)
    assert errs[0].step == 4 and errs[0].type == "RuntimeError"
    assert "solver diverged" in errs[0].message and "step 4" in str(errs[0])
    clear_oracle_errors(model)
    assert oracle_errors(model) == []


# ---------------------------------------------------------------------------------------------
# 2. derivatives with respect to t, dt and the pose


def _pose(s):
    return Pose(r_O=jnp.array([1.0 + s, 2.0 * s, 3.0]), t_nd=jnp.asarray(0.0))


@pytest.mark.parametrize("how", ["jacfwd", "jacrev"])
def test_stateless_oracle_derivatives_wrt_t_dt_and_pose(how):
    cb = Callback(TimeDependent())
    jac = jax.jacfwd if how == "jacfwd" else jax.jacrev
    t = 0.7
    dC_dt = jac(lambda t: cb(_fc(), _ctx(t)).C)(t)
    np.testing.assert_allclose(dC_dt, [1.0, 0, 2 * t, 0, 0, 0], atol=1e-6)
    dC_ddt = jac(lambda dt: cb(_fc(), _ctx(t, dt=dt)).C)(1e-3)
    np.testing.assert_allclose(dC_ddt, [0, 0, 0, 10.0, 0, 0], atol=1e-6)
    s = 0.5  # r_O = (1 + s, 2 s, 3): d(r0 r1)/ds = 2 s + 2 (1 + s) = 4 s + 2
    dC_ds = jac(lambda s: cb(_fc(), _ctx(t, pose=_pose(s))).C)(s)
    np.testing.assert_allclose(dC_ds, [0, 0, 0, 0, 4 * s + 2, 0], atol=1e-6)
    dC_da = jac(lambda a: cb(_fc(a), _ctx(t)).C)(0.01)
    np.testing.assert_allclose(dC_da, [0, 3.0, 0, 0, 0, 0], atol=1e-6)


def test_stateful_oracle_t_tangent_refused_or_from_its_jacobian():
    cb = Callback(StatefulTimeDependent(("fc",)))
    with pytest.raises(ValueError, match=r"input 't'.*declares none"):
        jax.grad(lambda t: cb(_fc(), _ctx(t)).C[2])(0.7)
    with pytest.raises(ValueError, match=r"input 'pose.r_O'"):
        jax.jacfwd(lambda s: cb(_fc(), _ctx(0.7, pose=_pose(s))).C)(0.5)
    # fc tangents only: fine, from the oracle's Jacobian
    assert float(jax.grad(lambda a: cb(_fc(a), _ctx(0.7)).C[1])(0.01)) == pytest.approx(3.0)
    cb_t = Callback(StatefulTimeDependent(("fc", "t")))
    assert float(jax.grad(lambda t: cb_t(_fc(), _ctx(t)).C[2])(0.7)) == pytest.approx(1.4)


def test_second_derivative_through_the_bridge_is_a_clear_error():
    cb = Callback(TimeDependent())
    with pytest.raises(ValueError, match="second derivatives through the callback bridge"):
        jax.hessian(lambda a: cb(_fc(a), _ctx(0.7)).C[1])(0.01)


# ---------------------------------------------------------------------------------------------
# 3. batched vmap modes


class Vectorized:
    """A batch-aware oracle: numpy on arrays, C of shape (6, B) for a batch."""

    stateless = True
    batched = True

    def __init__(self):
        self.n_calls = 0

    def evaluate(self, req):
        self.n_calls += 1
        a, b, t = (np.asarray(v, float) for v in (req.fc.alpha, req.fc.beta, req.t))
        a, b, t = np.broadcast_arrays(a, b, t)
        C = np.stack([0.3 + 0 * a, -10 * np.sin(b), 10 * np.sin(a), t, -20 * np.sin(a), a * b])
        return OracleReply(C=C, status=np.where(a > 0.05, 1, 0))


@pytest.mark.parametrize("n", [6, 12])
def test_batched_vmap_modes_agree_with_sequential(n):
    alphas = jnp.linspace(0.0, 0.1, n)
    ts = jnp.linspace(0.0, 1.0, n)

    def run(method, oracle):
        cb = Callback(oracle, vmap_method=method)
        f = jax.vmap(lambda a, t: tuple(cb(_fc(a), _ctx(t))))
        only_t = jax.vmap(lambda t: cb(_fc(0.02), _ctx(t)).C)  # fc unbatched
        return f(alphas, ts), only_t(ts)

    (C_s, st_s), Ct_s = run("sequential", Vectorized())
    for method in ("expand_dims", "broadcast_all"):
        oracle = Vectorized()
        (C_b, st_b), Ct_b = run(method, oracle)
        np.testing.assert_array_equal(C_b, C_s)
        np.testing.assert_array_equal(st_b, st_s)
        np.testing.assert_array_equal(Ct_b, Ct_s)
        assert oracle.n_calls == 2  # one call per batch
    np.testing.assert_allclose(C_s[:, 3], ts)  # the batch order is kept (no transpose)
    np.testing.assert_allclose(C_s[:, 2], 10 * np.sin(alphas))


def test_batched_mode_needs_a_batch_aware_oracle():
    with pytest.raises(ValueError, match="batched = True"):
        Callback(TimeDependent(), vmap_method="expand_dims")


def test_batched_mode_gradients_agree_with_sequential():
    alphas = jnp.linspace(0.0, 0.04, 5)
    g = {m: jax.vmap(jax.grad(lambda a, cb=Callback(Vectorized(), vmap_method=m):
                              cb(_fc(a), _ctx(0.3)).C[2]))(alphas)
         for m in ("sequential", "expand_dims")}
    np.testing.assert_allclose(g["expand_dims"], g["sequential"], rtol=1e-12)
    np.testing.assert_allclose(g["sequential"], 10 * np.cos(alphas), rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# 4. no global cache; unhashable oracles


class Unhashable(TimeDependent):
    def __eq__(self, other):
        return isinstance(other, Unhashable)

    __hash__ = None


def test_unhashable_oracle_and_no_reference_kept_by_the_bridge():
    oracle = Unhashable()
    cb = Callback(oracle)
    C = jax.jit(lambda t: cb(_fc(), _ctx(t)).C)(0.25)
    assert float(C[0]) == 0.25
    ref = weakref.ref(oracle)
    del oracle, cb, C
    jax.clear_caches()
    gc.collect()
    assert ref() is None


# ---------------------------------------------------------------------------------------------
# 5. the aero tree


class PoseRecorder(TimeDependent):
    stateless = False

    def __init__(self):
        self.poses = []

    def evaluate(self, req):
        self.poses.append(req.pose)
        return super().evaluate(req)


def test_stateful_guard_and_frame_reference_found_inside_sum():
    from sixdof_jax.env.frames import make_reference

    oracle = PoseRecorder()
    x0 = _x0()
    model0 = flat_model(NoAero())
    ref = make_reference(model0.planet, x0, 0.0, r_cg_F=[0.5, 0.0, 0.0], L_grid=1.0,
                         L_ref=0.03, a_ref=340.3)
    model = flat_model(Sum((NoAero(), Sum((Callback(oracle, frame_reference=ref),)))))
    with pytest.raises(ValueError, match="stateful"):
        rk4_step(model, x0, 0.0, 1e-3, scheme="standard")
    res, _ = aero_coefficients(model, x0, jnp.asarray(0.0), jnp.asarray(0, jnp.int32), 1e-3)
    jax.block_until_ready(res)
    assert oracle.poses and oracle.poses[-1] is not None
    assert {"R_OF", "r_O", "r_g_O"} <= set(oracle.poses[-1])
    np.testing.assert_allclose(oracle.poses[-1]["r_g_O"], 0.0, atol=1e-12)  # undisplaced at t0
    assert math.isfinite(float(res.C[0]))


# ---------------------------------------------------------------------------------------------
# 6. a Jacobian that fails under jax.grad is a failed step, not a CpuCallback error


class FailsOffPlane:
    """Stateless; raises at any request with sideslip. A fall in the pitch plane of a flat,
    windless, non-rotating planet has beta = 0 exactly, so only the finite differences (which
    step beta by 1e-6) reach the raise."""

    stateless = True

    def evaluate(self, req):
        if req.fc.beta != 0.0:
            raise RuntimeError(f"mesh deformation failed at beta = {req.fc.beta:g}")
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))


class JacobianRaisesAt:
    """Stateful, with its own Jacobian, which raises from step ``k`` on."""

    stateless = False

    def __init__(self, k):
        self.k = k

    def evaluate(self, req):
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))

    def jacobian(self, req):
        if req.step >= self.k:
            raise RuntimeError(f"adjoint solver diverged at step {req.step}")
        return np.zeros((6, 12))


def _grad_of_range(model, n_steps=6):
    def f(u):
        x0 = initial_state(flat_model(NoAero()).planet, lat=0.0, lon=0.0, alt=1000.0,
                           v_NED=jnp.stack([u, 0.0, 0.0]), euler=[0.0, 0.0, 0.0],
                           omega_B=[0.0, 0.0, 0.0])
        tr = propagate(model, x0, dt=1e-3, n_steps=n_steps, stop_alt_m=None)
        return tr.x_end.r_I[0], tr

    return jax.grad(f, has_aux=True)(jnp.asarray(300.0))


@pytest.mark.parametrize("oracle, at_step, words", [
    (FailsOffPlane(), 0, "mesh deformation failed"),
    (JacobianRaisesAt(3), 3, "adjoint solver diverged"),
])
def test_failing_jacobian_under_grad_ends_the_run_as_oracle_failed(oracle, at_step, words):
    model = flat_model(Callback(oracle))
    g, tr = _grad_of_range(model)  # no JaxRuntimeError
    assert tr.event == Event.ORACLE_FAILED
    assert int(tr.n_steps) == at_step
    assert np.isnan(g) or np.isfinite(g)
    errs = oracle_errors(model)
    assert errs and errs[0].step == at_step and errs[0].type == "RuntimeError"
    assert words in errs[0].message and "Jacobian" in errs[0].message


def test_jacobian_failure_in_forward_mode_reaches_propagation_error():
    from sixdof_jax.core.errors import PropagationError
    from sixdof_jax.core.integrate import finish

    model = flat_model(Callback(JacobianRaisesAt(2)))
    x0 = _x0()

    def f(m):
        tr = propagate(model.replace("vehicle.m_kg", m), x0, dt=1e-3, n_steps=4,
                       stop_alt_m=None)
        return tr.x_end.r_I[0], tr

    _, tr = jax.jacfwd(f, has_aux=True)(model.vehicle.m_kg)
    assert tr.event == Event.ORACLE_FAILED and int(tr.n_steps) == 2
    # the trajectory of a traced run carries no errors; finish() reads the model's log
    with pytest.raises(PropagationError, match="adjoint solver diverged") as e:
        finish(tr, model, throw=True)
    assert e.value.oracle_errors[0].step == 2
    # without a derivative no Jacobian is asked for: the same run on values completes
    assert propagate(model, x0, dt=1e-3, n_steps=4, stop_alt_m=None).event == Event.COMPLETED


# ---------------------------------------------------------------------------------------------
# 7. a per-call timeout for an in-process oracle that hangs


class HangsAt:
    """Stateless; from step ``k`` on it blocks until released (at most 30 s: bounded)."""

    stateless = True

    def __init__(self, k):
        self.k, self.release = k, threading.Event()

    def evaluate(self, req):
        if req.step >= self.k:
            self.release.wait(30.0)
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))


def test_hung_oracle_times_out_as_a_failed_step():
    oracle = HangsAt(3)
    model = flat_model(Callback(oracle, timeout_s=0.5))
    try:
        t0 = time.perf_counter()
        tr = propagate(model, _x0(), dt=1e-3, n_steps=8, stop_alt_m=None)
        wall = time.perf_counter() - t0
    finally:
        oracle.release.set()
    assert tr.event == Event.ORACLE_FAILED and int(tr.n_steps) == 3
    assert tr.oracle_errors[0].step == 3 and tr.oracle_errors[0].type == "OracleTimeout"
    assert "did not answer within 0.5 s" in tr.oracle_errors[0].message
    # step 3 times out; the final sample's call, while step 3's is still running, fails at once
    assert wall < 25.0


def test_timeout_is_checked_and_off_by_default():
    assert Callback(TimeDependent()).timeout_s is None
    for bad in (0.0, -1.0, math.inf, math.nan, "1"):
        with pytest.raises(ValueError, match="timeout_s"):
            Callback(TimeDependent(), timeout_s=bad)
    # a fast oracle under a timeout answers as without one, grads included
    cb = Callback(TimeDependent(), timeout_s=5.0)
    assert float(jax.grad(lambda a: cb(_fc(a), _ctx(0.7)).C[1])(0.01)) == pytest.approx(3.0)
