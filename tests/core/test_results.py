"""One result type and one error model: the Event enum, throw=True and PropagationError,
oracle errors on the trajectory, the progress reporter passed as an object, and
Model.replace refusing a path without a value."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from oracles.interface import OracleReply
from sixdof_jax import aero
from sixdof_jax.aero.callback import Callback
from sixdof_jax.core.events import EVENTS, Event
from sixdof_jax.core.state import State
from tests.helpers import flat_model

KW = dict(dt=0.01, n_steps=20, save_every=5, stop_alt_m=None)


def _x0(h=1000.0, u=200.0):
    return State(r_I=jnp.array([0.0, 0.0, -h]), v_B=jnp.array([u, 3.0, 5.0]),
                 att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.array([0.1, 0.2, -0.1]))


def test_events_are_an_int_enum_with_their_meaning():
    assert [int(e) for e in Event] == list(range(5))
    assert tuple(e.label for e in Event) == EVENTS
    assert {e for e in Event if e.ok} == {Event.COMPLETED, Event.GROUND_IMPACT,
                                          Event.FINAL_TIME}
    assert Event.of(np.int32(4)) is Event.ORACLE_FAILED and Event.of("final_time") == 2
    assert Event.NONFINITE == "nonfinite_state" and Event.NONFINITE != "completed"
    assert str(Event.GROUND_IMPACT) == "ground_impact" and "oracle" in Event(4).message
    with pytest.raises(ValueError, match="unknown event code 7"):
        Event.of(7)
    with pytest.raises(ValueError, match="unknown event 'crash'"):
        Event.of("crash")


class _FailAt:
    """A numpy oracle that raises from its third call on (stateless: any call may fail)."""

    stateless = True

    def __init__(self):
        self.calls = 0

    def evaluate(self, req):
        self.calls += 1
        if self.calls >= 3:
            raise RuntimeError("solver diverged")
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))


def test_throw_raises_with_the_trajectory_and_the_oracles_error():
    model = flat_model(Callback(_FailAt()))
    data = sj.propagate(model, _x0(), **KW)  # failure as data, by default
    assert data.event == Event.ORACLE_FAILED and not data.ok
    assert data.oracle_errors and "solver diverged" in str(data.oracle_errors[0])
    assert "solver diverged" in data.message
    model = flat_model(Callback(_FailAt()))
    with pytest.raises(sj.PropagationError, match="oracle_failed.*solver diverged") as info:
        sj.propagate(model, _x0(), throw=True, **KW)
    err = info.value
    assert err.event is Event.ORACLE_FAILED
    assert int(err.trajectory.n_steps) == 2  # the two steps before the failure are kept
    assert err.oracle_errors[0].type == "RuntimeError"
    # a run that ends normally does not raise
    ok = sj.propagate(flat_model(aero.NoAero()), _x0(), throw=True, **KW)
    assert ok.event == "completed" and ok.oracle_errors == ()


def test_each_run_reports_its_own_errors():
    # the model's error log is cleared when a run starts: a good run after a failed one
    # reports none, and the failed run's trajectory keeps its own
    cb = Callback(_FailAt())
    model = flat_model(cb)
    bad = sj.propagate(model, _x0(), **KW)
    cb.oracle.calls = -10**6  # the oracle recovers
    good = sj.propagate(model, _x0(), **KW)
    assert bad.oracle_errors and good.oracle_errors == () and good.event == "completed"
    assert sj.oracle_errors(model) == []


def test_throw_under_jit_and_vmap_raises_at_run_time():
    model = flat_model(aero.NoAero())
    bad = State(r_I=jnp.array([0.0, 0.0, -1000.0]), v_B=jnp.array([200.0, 0.0, 0.0]),
                att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.zeros(3))

    def run(x, throw):
        return sj.propagate(model, x, throw=throw, **KW).status

    # a NaN rate appears after the start (x0 itself is checked on values only)
    f = jax.jit(lambda s, throw: run(jax.tree.map(lambda a: a * s, bad), throw),
                static_argnums=1)
    assert int(f(1.0, True)) == Event.COMPLETED
    assert int(f(jnp.nan, False)) == Event.NONFINITE
    with pytest.raises(Exception, match="nonfinite_state"):
        jax.block_until_ready(f(jnp.nan, True))
    g = jax.vmap(lambda s: run(jax.tree.map(lambda a: a * s, bad), True))
    with pytest.raises(Exception, match="nonfinite_state"):
        jax.block_until_ready(g(jnp.array([1.0, jnp.nan])))


def test_propagate_batch_throws_for_an_early_member():
    model = flat_model(aero.NoAero())
    xs = jax.tree.map(lambda a: jnp.stack([a, a]), _x0())
    xs = State(r_I=xs.r_I, v_B=xs.v_B.at[1, 0].set(jnp.nan), att=xs.att, omega_B=xs.omega_B)
    out = sj.propagate_batch(model, xs, **KW)
    assert [Event(int(c)) for c in out.status] == [Event.COMPLETED, Event.NONFINITE]
    with pytest.raises(sj.PropagationError, match="nonfinite_state"):
        sj.propagate_batch(model, xs, throw=True, **KW)


class _Counter:
    def __init__(self):
        self.started, self.updates, self.closed = [], 0, 0

    def start(self, total):
        self.started.append(total)

    def update(self, n=1):
        self.updates += n

    def close(self):
        self.closed += 1


def test_a_progress_object_is_driven_and_reused_without_recompiling():
    from sixdof_jax.core import integrate

    model = flat_model(aero.NoAero())
    bar = _Counter()
    a = sj.propagate(model, _x0(), progress=bar, **KW)
    n_programs = integrate.run._cache_size()
    b = sj.propagate(model, _x0(), progress=bar, **KW)
    assert integrate.run._cache_size() == n_programs  # the same object: the same program
    assert bar.started == [4, 4] and bar.updates == 8 and bar.closed == 2
    np.testing.assert_array_equal(np.asarray(a.x_end.r_I), np.asarray(b.x_end.r_I))
    quiet = sj.propagate(model, _x0(), **KW)
    np.testing.assert_array_equal(np.asarray(a.x_end.r_I), np.asarray(quiet.x_end.r_I))
    with pytest.raises(TypeError, match="P lacks start, update, close"):
        sj.propagate(model, _x0(), progress=object.__new__(type("P", (), {"update": 1})), **KW)
    with pytest.raises(ValueError, match="progress is for one trajectory"):
        sj.propagate_batch(model, jax.tree.map(lambda v: jnp.stack([v, v]), _x0()),
                           progress=True, **KW)


def test_model_replace_without_a_value_raises():
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    with pytest.raises(TypeError, match="give a value"):
        model.replace("aero.C_D")
    assert float(model.replace("aero.C_D", 0.5).aero.C_D) == 0.5
    assert float(model.replace({"aero.C_D": 0.7}).aero.C_D) == 0.7


class _Log:
    """A reporter that records its calls in order; instances compare equal (a dataclass-like
    value object), as a user's reporter may."""

    def __init__(self, fail=()):
        self.calls, self.fail = [], fail

    def __eq__(self, other):
        return isinstance(other, _Log)

    __hash__ = object.__hash__  # equal objects, distinct hashes: the key must be identity

    def start(self, total):
        self.calls.append(("start", total))

    def update(self, n=1):
        if "update" in self.fail:
            raise KeyError("display gone")
        self.calls.append("update")

    def close(self):
        if "close" in self.fail:
            raise OSError("terminal closed")
        self.calls.append("close")


def test_each_progress_object_gets_its_own_updates_and_under_jit_each_call_is_reported():
    model = flat_model(aero.NoAero())
    one_run = [("start", 4)] + ["update"] * 4 + ["close"]
    # two equal reporters: the second run must drive the second object, not the first
    a, b = _Log(), _Log()
    sj.propagate(model, _x0(), progress=a, **KW)
    sj.propagate(model, _x0(), progress=b, **KW)
    assert a.calls == one_run and b.calls == one_run
    # under jit: started and closed when the program runs, around its updates, every call
    c = _Log()
    f = jax.jit(lambda s: sj.propagate(model, _x0(s), progress=c, **KW).x_end.r_I)
    f(200.0)
    f(210.0)
    jax.effects_barrier()
    assert c.calls == one_run * 2
    d = _Log()
    jax.vmap(lambda s: sj.propagate(model, _x0(u=s), progress=d, **KW).t_end)(
        jnp.array([200.0, 210.0]))
    jax.effects_barrier()
    assert d.calls == one_run


def test_a_failing_progress_reporter_does_not_lose_the_run():
    model = flat_model(aero.NoAero())
    quiet = sj.propagate(model, _x0(), **KW)
    bar = _Log(fail=("update",))
    with pytest.warns(RuntimeWarning, match=r"_Log.update\(\) raised KeyError"):
        traj = sj.propagate(model, _x0(), progress=bar, **KW)
    assert traj.event == Event.COMPLETED and bar.calls == [("start", 4), "close"]
    np.testing.assert_array_equal(np.asarray(traj.x_end.r_I), np.asarray(quiet.x_end.r_I))
    with pytest.warns(RuntimeWarning, match=r"_Log.close\(\) raised OSError: terminal closed"):
        sj.propagate(model, _x0(), progress=_Log(fail=("close",)), **KW)


class _CFDFailsAt:
    """A stateful stand-in for a flow solver that counts its requests and fails at one step."""

    stateless = False

    def __init__(self, fail_step):
        self.fail_step, self.steps = fail_step, []

    def evaluate(self, req):
        self.steps.append(int(req.step))
        if int(req.step) >= self.fail_step:
            raise RuntimeError(f"CFD diverged at step {int(req.step)}")
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))


def test_a_coupled_run_stops_asking_a_failed_flow_solver_and_refuses_a_bad_dt():
    from sixdof_jax.cfd.coupled import Coupling

    oracle = _CFDFailsAt(3)
    model = flat_model(Callback(oracle))
    x0 = _x0(u=680.0)
    with pytest.raises(sj.PropagationError, match="CFD diverged at step 3") as info:
        sj.propagate_coupled(model, x0, dt=1e-3, n_steps=8, coupling=Coupling(k=2), throw=True)
    # requests 0..3, then the run has ended: no further (minutes-long) CFD steps
    assert oracle.steps == [0, 1, 2, 3]
    assert len(info.value.oracle_errors) == 1 and int(info.value.trajectory.n_steps) == 3
    for dt in (-1e-3, float("nan")):
        with pytest.raises(ValueError, match="dt must be finite and > 0"):
            sj.propagate_coupled(model, x0, dt=dt, n_steps=8, coupling=Coupling(k=2))


def test_events_format_as_labels_or_codes_and_refuse_what_is_not_one_code():
    e = Event.GROUND_IMPACT
    assert f"{e}|{e:>15}|{e:<15}|{e:d}|{e:03d}" == (
        "ground_impact|  ground_impact|ground_impact  |1|001")
    assert "%s %d" % (e, e) == "ground_impact 1"
    assert Event.of(np.array(3)) is Event.NONFINITE and Event.of(2.0) is Event.FINAL_TIME
    for bad in (1.5, True, np.float64(0.25)):
        with pytest.raises(ValueError, match="an event code is an integer 0..4"):
            Event.of(bad)
    for shape in ((1,), (2,)):
        with pytest.raises(TypeError, match=rf"shape \({shape[0]},\)"):
            Event.of(np.ones(shape, np.int32))
    batch = sj.propagate_batch(flat_model(aero.NoAero()),
                               jax.tree.map(lambda v: jnp.stack([v, v]), _x0()), **KW)
    with pytest.raises(TypeError, match="Event.of takes one event"):
        batch.event  # noqa: B018


def test_a_batch_error_names_the_members_that_ended_early():
    model = flat_model(aero.NoAero())
    xs = jax.tree.map(lambda a: jnp.stack([a] * 4), _x0())
    xs = State(r_I=xs.r_I, v_B=xs.v_B.at[jnp.array([1, 3]), 0].set(jnp.nan), att=xs.att,
               omega_B=xs.omega_B)
    with pytest.raises(sj.PropagationError,
                       match=r"nonfinite_state .* in 2 of 4 members \(index 1, 3\)") as info:
        sj.propagate_batch(model, xs, throw=True, chunk_size=3, **KW)
    assert [int(c) for c in info.value.trajectory.status] == [0, 3, 0, 3]


def test_a_bool_is_not_a_step_count():
    model = flat_model(aero.NoAero())
    for bad in (dict(n_steps=True), dict(n_steps=4, save_every=True)):
        with pytest.raises(ValueError, match="must be a positive int"):
            sj.propagate(model, _x0(), dt=0.01, stop_alt_m=None, **bad)
