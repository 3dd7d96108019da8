"""The aero base class and the per-Callback error logs (sixdof_jax.aero.base, .errors).

* the tree walk reads ``stateless``, ``frame_reference`` and ``children()`` of the base class
  at any depth (Sums and wrappers), and takes a user model not derived from it as a leaf;
* each Callback keeps its oracle's failures in its own log: two Callbacks (two oracles, or a
  fresh Callback on the same oracle) never see each other's records, copies of a Callback
  share its log, and clearing one log leaves the others.

Expected values are the trees built here and the closed-form answers of the test oracles.
"""

from __future__ import annotations

import copy
import dataclasses
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oracles.interface import FlightCondition, OracleReply
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero import (STATUS_FAILED, STATUS_OK, Aero, Aeroballistic, AeroContext,
                             BodyCoefficients, DampingDerivatives, DragCoefficient, NoAero,
                             Surrogate, Sum, frame_reference, stateful_oracles, walk)
from sixdof_jax.aero.base import ok
from sixdof_jax.aero.callback import (Callback, OracleError, callbacks, clear_oracle_errors,
                                      oracle_errors)
from sixdof_jax.aero.errors import MAX_ERRORS, OracleErrorLog
from sixdof_jax.aero.jet_interaction import JetInteraction
from sixdof_jax.aero.scaled import ScaledSurrogate
from sixdof_jax.core.events import Event
from sixdof_jax.core.integrate import propagate
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.env.planet import Planet
from tests.helpers import flat_model

FC = FlightCondition(2.0, 0.01, 0.002, 0.0102, 2.8e5, 1.225, 340.3, 680.6, 1.4e6, 0.0, 0.0, 0.0)


class Constant:
    """Stateless test oracle: C = (C_A, 0, ...)."""

    stateless = True

    def __init__(self, C_A=0.25):
        self.C_A = C_A

    def evaluate(self, req):
        return OracleReply(C=np.array([self.C_A, 0, 0, 0, 0, 0]))


class Stateful(Constant):
    stateless = False


class Undeclared:  # no stateless attribute: taken as stateless for the scheme
    def evaluate(self, req):
        return OracleReply(C=np.zeros(6))


class RaisingFrom:
    """Raises ``kind(message)`` for every step index >= k."""

    stateless = True

    def __init__(self, k, kind, message, step_offset=0):
        self.k, self.kind, self.message, self.step_offset = k, kind, message, step_offset

    def evaluate(self, req):
        if req.step >= self.k:
            raise self.kind(f"{self.message} at step {req.step}")
        return OracleReply(C=np.zeros(6))


@jax.jit
def _ask(aero, step, t):
    return aero(FC, AeroContext(t=t, step=step, dt=jnp.asarray(1e-3)))


def ask(aero, step):
    return jax.block_until_ready(_ask(aero, jnp.asarray(step, jnp.int32),
                                      jnp.asarray(1e-3 * step)))


# ---------------------------------------------------------------------------------------------
# 1. the base class over a nested tree


def test_every_model_of_the_package_derives_from_the_base():
    jets = object()  # JetInteraction only stores it here
    s = Surrogate.default("anf")
    models = [NoAero(), BodyCoefficients(jnp.zeros(6)), DragCoefficient(0.3), Sum(()), s,
              ScaledSurrogate(s, {f: 1.0 for f in s.params._fields}),
              JetInteraction(NoAero(), jets, 1.0, 1.0, 1.0, jnp.ones(3)), Callback(Constant()),
              Aeroballistic(C_X0=0.3), DampingDerivatives(-1.0, -2.0, -3.0)]
    for m in models:
        assert isinstance(m, Aero), type(m).__name__


def test_stateless_and_frame_reference_found_at_depth_in_nested_sums_and_wrappers():
    ref = object()  # the walk only passes it on; a real one is an env.frames.FrameReference
    deep_stateful = Callback(Stateful(), frame_reference=ref)
    shallow = Callback(Constant())
    undeclared = Callback(Undeclared())
    scaled_inner = Surrogate.default("anf")
    wrapped = JetInteraction(Sum((undeclared, deep_stateful)), object(), 1.0, 1.0, 1.0,
                             jnp.ones(3))
    tree = Sum((NoAero(), shallow,
                Sum((BodyCoefficients(jnp.zeros(6)),
                     ScaledSurrogate(scaled_inner, {f: 1.0 for f in scaled_inner.params._fields}),
                     wrapped))))

    order = [type(m).__name__ for m in walk(tree)]
    assert order == ["Sum", "NoAero", "Callback", "Sum", "BodyCoefficients", "ScaledSurrogate",
                     "Surrogate", "JetInteraction", "Sum", "Callback", "Callback"]
    assert [m.stateless for m in (shallow, undeclared, deep_stateful)] == [True, True, False]
    assert stateful_oracles(tree) == [deep_stateful.oracle]
    assert frame_reference(tree) is ref
    assert callbacks(tree) == [shallow, undeclared, deep_stateful]
    # without the stateful Callback: nothing stateful, no reference
    clean = Sum((NoAero(), shallow, Sum((undeclared,))))
    assert stateful_oracles(clean) == [] and frame_reference(clean) is None


def test_first_frame_reference_wins_depth_first_and_a_shared_term_is_walked_once():
    r1, r2 = object(), object()
    a = Callback(Constant(), frame_reference=r1)
    b = Callback(Constant(), frame_reference=r2)
    assert frame_reference(Sum((Sum((NoAero(), a)), b))) is r1
    assert frame_reference(Sum((b, Sum((a,))))) is r2
    assert list(walk(Sum((a, a)))) == [Sum((a, a)), a]


def test_a_model_declaring_itself_stateful_is_named_by_the_walk():
    @pytree_dataclass
    class OncePerStep(Aero):
        stateless = False

        def __call__(self, fc, ctx):
            return ok(jnp.zeros(6))

    m = OncePerStep()
    assert stateful_oracles(Sum((NoAero(), m))) == [m]


def test_a_subclass_without_call_cannot_be_made():
    @pytree_dataclass
    class NoCall(Aero):
        pass

    with pytest.raises(TypeError, match="abstract"):
        NoCall()


# ---------------------------------------------------------------------------------------------
# 2. a user model not derived from the base


@pytree_dataclass
class UserAxial:
    """A user's own model: a plain callable pytree. Its attributes named like the base's are
    not read (a leaf, stateless, no reference), and its own nested model is not searched."""

    C_A: jax.Array
    stateless = False
    frame_reference = "not a reference"
    terms = (Callback(Stateful()),)

    def __call__(self, fc, ctx):
        z = 0.0 * fc.V
        return ok(jnp.stack([self.C_A + z, z, z, z, z, z]))


def _x0():
    return initial_state(Planet.flat(), lat=0.0, lon=0.0, alt=1000.0, v_NED=[300.0, 0.0, 0.0],
                         euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])


def test_a_user_model_not_derived_from_the_base_is_a_stateless_leaf_and_runs():
    user = UserAxial(jnp.asarray(0.4))
    assert list(walk(user)) == [user]
    assert stateful_oracles(user) == [] and frame_reference(user) is None
    assert oracle_errors(user) == []
    cb = Callback(Stateful())
    tree = Sum((user, cb))
    assert list(walk(tree)) == [tree, user, cb] and stateful_oracles(tree) == [cb.oracle]
    # it runs with the standard scheme (stateless) and gives what the same constant
    # coefficients give through the package's own constant model
    kw = dict(dt=1e-3, n_steps=20, stop_alt_m=None, scheme="standard")
    tr = propagate(flat_model(user), _x0(), **kw)
    ref = propagate(flat_model(BodyCoefficients(jnp.array([0.4, 0, 0, 0, 0, 0]))), _x0(), **kw)
    assert float(tr.x_end.v_B[0]) < 300.0  # it was asked: the axial force slowed it
    np.testing.assert_array_equal(np.asarray(tr.x_end.v_B), np.asarray(ref.x_end.v_B))


# ---------------------------------------------------------------------------------------------
# 3. the error logs


def test_two_callbacks_with_two_oracles_keep_their_errors_apart_and_clear_separately():
    a = Callback(RaisingFrom(2, RuntimeError, "solver diverged"))
    b = Callback(RaisingFrom(3, ValueError, "bad table"))
    tree = Sum((NoAero(), Sum((a, b))))
    model = flat_model(tree)
    for k in range(5):
        res = ask(tree, k)
        assert int(res.status) == (STATUS_OK if k < 2 else STATUS_FAILED)
    ea = [OracleError(k, 1e-3 * k, "RuntimeError", f"solver diverged at step {k}")
          for k in (2, 3, 4)]
    eb = [OracleError(k, 1e-3 * k, "ValueError", f"bad table at step {k}") for k in (3, 4)]
    assert oracle_errors(a) == ea and oracle_errors(b) == eb
    assert oracle_errors(tree) == ea + eb == oracle_errors(model)  # tree order, depth first
    assert str(ea[0]) == "oracle failed at step 2 (t = 0.002 s): RuntimeError: " \
                         "solver diverged at step 2"
    clear_oracle_errors(a)
    assert oracle_errors(a) == [] and oracle_errors(b) == eb
    clear_oracle_errors(model)
    assert oracle_errors(tree) == []


def test_a_fresh_callback_on_the_same_oracle_has_its_own_log_and_program():
    oracle = RaisingFrom(0, RuntimeError, "down")
    first = Callback(oracle)
    ask(first, 1)
    second = Callback(oracle)
    assert oracle_errors(second) == []  # nothing global: the log belongs to the Callback
    # the same jitted function, the same oracle: the program traced for `first` would write to
    # first's log; the log is part of the key, so `second` gets its own
    ask(second, 7)
    assert [e.step for e in oracle_errors(first)] == [1]
    assert [e.step for e in oracle_errors(second)] == [7]
    assert first != second


def test_copies_of_a_callback_share_its_log_and_a_log_may_be_shared_on_purpose():
    oracle = RaisingFrom(0, RuntimeError, "down")
    cb = Callback(oracle)
    replaced = dataclasses.replace(cb, fd_rel_step=1e-5)
    mapped = jax.tree.map(lambda v: v, cb)
    assert replaced.error_log is cb.error_log and mapped.error_log is cb.error_log
    ask(replaced, 3)
    assert [e.step for e in oracle_errors(cb)] == [3]
    # a Sum holding the Callback and its copy reports each record once
    assert [e.step for e in oracle_errors(Sum((cb, replaced)))] == [3]
    other = Callback(RaisingFrom(0, KeyError, "gone"), error_log=cb.error_log)
    ask(other, 4)
    assert [(e.step, e.type) for e in oracle_errors(cb)] == [(3, "RuntimeError"),
                                                            (4, "KeyError")]


def test_recorded_step_is_the_oracles_own_numbering():
    cb = Callback(RaisingFrom(0, RuntimeError, "down", step_offset=100))
    ask(cb, 5)
    assert [e.step for e in oracle_errors(cb)] == [105]


def test_an_oracle_object_has_no_log_of_its_own():
    oracle = RaisingFrom(0, RuntimeError, "down")
    with pytest.raises(TypeError, match="kept by the Callback"):
        oracle_errors(oracle)
    with pytest.raises(TypeError, match="kept by the Callback"):
        clear_oracle_errors(oracle)


def test_a_failed_run_leaves_its_error_on_the_models_log():
    cb = Callback(RaisingFrom(4, RuntimeError, "solver diverged"))
    model = flat_model(Sum((DragCoefficient(0.0), cb)))
    tr = propagate(model, _x0(), dt=1e-3, n_steps=8, stop_alt_m=None)
    assert tr.event == Event.ORACLE_FAILED and int(tr.n_steps) == 4
    errs = oracle_errors(model)
    assert errs and errs[0].step == 4 and errs[0].type == "RuntimeError"
    assert errs == oracle_errors(cb)


def test_the_log_is_bounded_under_concurrent_writers():
    log = OracleErrorLog(max_errors=100)
    oracle = RaisingFrom(0, RuntimeError, "x")

    def write(i):
        for k in range(500):
            log.record(oracle, 1000 * i + k, 0.0, RuntimeError(str(k)))

    threads = [threading.Thread(target=write, args=(i,)) for i in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(log) == 100 == len(log.errors())
    assert len(set(e.step for e in log.errors())) == 100  # each record kept once
    assert OracleErrorLog().max_errors == MAX_ERRORS == 32


def test_the_first_failures_are_kept_past_the_bound():
    cb = Callback(RaisingFrom(0, RuntimeError, "down"))
    for k in range(MAX_ERRORS + 5):
        ask(cb, k)
    assert [e.step for e in oracle_errors(cb)] == list(range(MAX_ERRORS))


def test_a_copied_log_keeps_its_records_and_has_its_own_lock():
    log = OracleErrorLog()
    log.record(Constant(), 2, 0.5, ValueError("v"))
    dup = copy.deepcopy(log)
    assert dup is not log and dup.errors() == log.errors() == [OracleError(2, 0.5, "ValueError",
                                                                           "v")]
    dup.clear()
    assert len(log) == 1 and len(dup) == 0
