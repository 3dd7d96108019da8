"""Serialized programs (sixdof_jax._exported): a kept program gives the trajectory a traced
one gives, bit for bit; a bad file is replaced; traced calls, progress bars and other settings
never read a file made for something else."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.helpers import flat_model

from oracles.interface import OracleReply
from sixdof_jax import _exported, aero
from sixdof_jax.aero.callback import Callback
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.state import State

KW = dict(dt=0.01, n_steps=20, save_every=5, stop_alt_m=None)


def _x0(h=1000.0):
    return State(r_I=jnp.array([0.0, 0.0, -h]), v_B=jnp.array([200.0, 3.0, 5.0]),
                 att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.array([0.1, 0.2, -0.1]))


@pytest.fixture
def kept(tmp_path):
    d = _exported.enable(tmp_path / "exported")
    assert d is not None
    _exported._RUNNERS.clear()
    yield d
    _exported.enable(None)
    _exported._RUNNERS.clear()


def _new_process():
    """What a later run starts from: the files, not this process's runners."""
    _exported._RUNNERS.clear()


def _files(d):
    return sorted(p.name for p in d.glob("*.jaxexport"))


def _same(a, b):
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert np.array_equal(np.asarray(u), np.asarray(v))


def test_a_kept_program_gives_the_traced_trajectory(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    first = propagate(model, _x0(), **KW)  # traced, exported, kept
    assert len(_files(kept)) == 1 and _files(kept)[0].startswith("propagate-")
    again = propagate(model, _x0(), **KW)  # this process's runner
    _new_process()
    second = propagate(model, _x0(), **KW)  # read back from the file
    _exported.enable(None)
    plain = propagate(model, _x0(), **KW)
    _same(first, plain)
    _same(again, plain)
    _same(second, plain)
    assert type(second) is type(plain) and second.event == plain.event


def test_a_bad_file_is_replaced(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    want = propagate(model, _x0(), **KW)
    (path,) = kept.glob("*.jaxexport")
    path.write_bytes(b"not a program")
    _new_process()
    _same(propagate(model, _x0(), **KW), want)
    assert path.stat().st_size > 100  # written again


def test_settings_and_shapes_are_part_of_the_key(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    propagate(model, _x0(), **KW)
    propagate(model, _x0(), **{**KW, "n_steps": 40})
    propagate(model, _x0(), **{**KW, "scheme": "standard"})
    euler = State(r_I=_x0().r_I, v_B=_x0().v_B, att=jnp.zeros(3), omega_B=_x0().omega_B)
    propagate(model, euler, **KW)
    assert len(_files(kept)) == 4


def test_the_code_is_part_of_the_key(monkeypatch):
    args = (np.zeros(3),)
    leaves, tree = jax.tree.flatten(args)
    a = _exported._key("p", {}, tree, leaves)
    monkeypatch.setattr(_exported, "_source_digest", lambda: "changed")
    assert _exported._key("p", {}, tree, leaves) != a


def test_traced_calls_and_progress_bars_are_ordinary_calls(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))

    def final_x(h):
        return propagate(model, _x0(h), **KW).x_end.r_I[0]

    g = jax.grad(final_x)(1000.0)
    xs = jax.vmap(final_x)(jnp.array([900.0, 1000.0]))
    propagate(model, _x0(), progress=True, **KW)
    assert _files(kept) == []
    _exported.enable(None)
    assert float(g) == float(jax.grad(final_x)(1000.0))
    np.testing.assert_array_equal(np.asarray(xs), np.asarray(jax.vmap(final_x)(jnp.array([900.0, 1000.0]))))


def test_environment_switch_and_default(monkeypatch, tmp_path):
    assert _exported.directory() is None  # the library alone keeps nothing
    monkeypatch.setenv(_exported.ENV_VAR, "off")
    assert _exported.enable(tmp_path / "e") is None
    assert not (tmp_path / "e").exists()


class _Drag:  # a numpy oracle behind the callback bridge
    stateless = True

    def evaluate(self, req):
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))


def test_a_callback_oracle_runs_as_usual(kept):
    # a host callback cannot be serialized: the export fails and the call is an ordinary one
    model = flat_model(Callback(_Drag()))
    got = propagate(model, _x0(), **KW)
    assert _files(kept) == []
    _exported.enable(None)
    _same(got, propagate(model, _x0(), **KW))


def test_initial_state_through_a_kept_program(kept):
    from sixdof_jax.env.kinematics import initial_state
    from sixdof_jax.env.planet import Planet

    kw = dict(lat=0.3, lon=-1.1, alt=9000.0, v_NED=[100.0, -20.0, 5.0], euler=[0.1, 0.2, 0.3],
              omega_B=[0.01, 0.02, 0.03], rates="relative")
    first = initial_state(Planet.wgs84(), **kw)
    _new_process()
    again = initial_state(Planet.wgs84(), **kw)
    assert [n.split("-")[0] for n in _files(kept)] == ["initial_state"]
    _exported.enable(None)
    plain = initial_state(Planet.wgs84(), **kw)
    _same(first, plain)
    _same(again, plain)


def test_a_static_part_printed_by_address_is_not_a_key():
    # a function or an object in a static field prints as "<... at 0x...>": it does not
    # determine the program, so such a call never reads or writes a kept one
    assert not _exported._faithful("CustomNode(Coupling[(<function f at 0x7f00>,)], [])")
    assert not _exported._faithful("[1. 2. ... 9.]")
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    leaves, tree = jax.tree.flatten((model, _x0()))
    assert _exported._faithful(str(tree))


# -- prepare(): a program compiled in a background thread before its inputs exist ----------
class _MainThreadCompiles:
    """Counts traces and XLA compiles made on the calling thread (not on prepare's)."""

    def __init__(self):
        import threading

        self.main, self.events = threading.main_thread(), []

    def __call__(self, name, secs, **_):
        import threading

        if threading.current_thread() is self.main and name.endswith(
                ("jaxpr_trace_duration", "backend_compile_duration")):
            self.events.append(name)

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self)


def test_a_prepared_table_is_used_and_gives_the_table(kept):
    from sixdof_jax.core.model import Model
    from sixdof_jax.env.atmosphere import Atmosphere
    from sixdof_jax.env.planet import Planet
    from sixdof_jax.env.wind import NoWind
    from sixdof_jax.io import outputs
    from tests.helpers import finner_vehicle

    model = Model(vehicle=finner_vehicle(), planet=Planet.wgs84(), atmosphere=Atmosphere.us76(),
                  wind=NoWind(), aero=aero.DragCoefficient(C_D=jnp.asarray(0.3)), rates="air")
    x0 = State(r_I=jnp.array([6.4e6, 1e3, 2e3]), v_B=jnp.array([200.0, 3.0, 5.0]),
               att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.array([0.1, 0.2, -0.1]))
    kw = dict(dt=0.01, n_steps=30, save_every=3, stop_alt_m=None)
    # as the command line does: prepared from the case, before the trajectory exists
    assert outputs.prepare_table(model, x0, kw["n_steps"] // kw["save_every"] + 1)
    traj = propagate(model, x0, **kw)
    with _MainThreadCompiles() as seen:
        table = outputs.trajectory_table(traj, model)
    assert seen.events == []  # neither traced nor compiled here: the thread's program ran
    assert not _exported._PENDING
    _exported.enable(None)
    plain = outputs.trajectory_table(traj, model)
    assert list(table) == list(plain)
    for k in plain:
        assert np.array_equal(table[k], plain[k]), k


def test_prepare_is_off_without_kept_programs_and_a_failed_thread_loses_nothing(kept):
    from sixdof_jax.io import outputs

    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    traj = propagate(model, _x0(), **KW)
    # a program that cannot be kept (a host callback: the export fails in the thread)
    fn = jax.jit(lambda x: jax.pure_callback(np.cos, jax.ShapeDtypeStruct((3,), x.dtype), x))
    sds = jax.ShapeDtypeStruct((3,), jnp.result_type(float))
    assert _exported.prepare("cos", fn, (sds,), {}, out_like=0.0)
    _exported.settle()
    x = jnp.array([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(_exported.call("cos", fn, (x,), {}, out_like=0.0),
                                  np.cos(np.asarray(x)))
    assert not _exported._PENDING
    # inputs of other shapes than prepared: the call compiles its own program
    assert outputs.prepare_table(model, _x0(), 999)
    table = outputs.trajectory_table(traj, model)
    assert len(table["t_s"]) == int(np.sum(np.asarray(traj.valid)))
    assert len(_exported._PENDING) == 1  # the unused one, still waited for at the end
    _exported.settle()
    _exported._PENDING.clear()
    _exported.enable(None)
    assert not outputs.prepare_table(model, _x0(), 3)
    assert not _exported._PENDING
