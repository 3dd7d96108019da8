"""The command line's kept executables (sixdof_jax/cli/_kept.py over sixdof_jax/cli/_exported.py).

* a kept executable gives the trajectory, the impact state and the table that the library
  gives, with and without a ground impact, read back bit for bit;
* a warm ``sixdof run`` (a new process on the files of a first) traces, lowers and compiles
  none of the library's programs and imports no scipy; with kept programs off it traces them
  (so the check can fail);
* a bad, truncated, corrupt or foreign file is a clean miss, and is replaced; settings and
  shapes are part of the key; a callback oracle or a progress bar runs as an ordinary call; a
  prepared table is used.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oracles.interface import OracleReply
from sixdof_jax import aero
from sixdof_jax.aero.callback import Callback
from sixdof_jax.cli import _exported, _kept
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.state import State
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.env.planet import Planet
from sixdof_jax.io import outputs
from tests.helpers import flat_model

ROOT = Path(__file__).resolve().parents[2]
KW = dict(dt=0.01, n_steps=20, save_every=5, stop_alt_m=None)


def _x0(h=1000.0):
    return State(r_I=jnp.array([0.0, 0.0, -h]), v_B=jnp.array([200.0, 3.0, 5.0]),
                 att=jnp.array([1.0, 0.0, 0.0, 0.0]), omega_B=jnp.array([0.1, 0.2, -0.1]))


def _case(model, x0, *, dt=0.01, n_steps=20, save_every=5, stop_alt_m=None, scheme="frozen"):
    """What propagate_case reads of a Case."""
    return types.SimpleNamespace(model=model, x0=x0, dt=dt, n_steps=n_steps,
                                 save_every=save_every, t0=0.0, scheme=scheme, t_final=None,
                                 stop_alt_m=stop_alt_m, freeze="coefficients",
                                 is_coupled=False)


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
    return sorted(p.name for p in d.glob("*" + _exported.SUFFIX))


def _same(a, b):
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert np.array_equal(np.asarray(u), np.asarray(v))


def _close(a, b):
    """The kept one-trajectory programs compile with XLA:CPU's older emitters, the library's
    with the defaults: the same arithmetic, so the same numbers to round-off."""
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-12, atol=1e-9)


def test_a_kept_program_gives_the_librarys_trajectory(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    case = _case(model, _x0())
    first = _kept.propagate_case(case)  # traced, exported, kept
    assert [n.split("-")[0] for n in _files(kept)] == ["propagate"]
    _new_process()
    second = _kept.propagate_case(case)  # read back from the file
    plain = propagate(model, _x0(), **KW)  # the library: no file
    _same(second, first)
    _close(first, plain)
    assert type(second) is type(plain) and second.event == plain.event == "completed"


def test_the_impact_is_refined_by_a_kept_program_only_after_an_impact(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    kw = dict(dt=0.05, n_steps=400, save_every=400, stop_alt_m=0.0)
    miss = _kept.propagate_case(_case(model, _x0(1e6), **kw))
    assert miss.event == "completed"
    assert [n.split("-")[0] for n in _files(kept)] == ["propagate"]  # no refinement compiled
    hit = _kept.propagate_case(_case(model, _x0(50.0), **kw))
    assert hit.event == "ground_impact"
    assert sorted({n.split("-")[0] for n in _files(kept)}) == ["propagate", "refine_impact"]
    plain = propagate(model, _x0(50.0), **kw)
    _close(hit, plain)  # t_event and x_event included


def test_the_initial_state_without_a_program_and_the_table_through_a_kept_one(kept):
    kw = dict(lat=0.3, lon=-1.1, alt=9000.0, v_NED=[100.0, -20.0, 5.0], euler=[0.1, 0.2, 0.3],
              omega_B=[0.01, 0.02, 0.03], rates="relative")
    first = _kept.initial_state(Planet.wgs84(), **kw)  # numpy: nothing traced, nothing kept
    assert _files(kept) == [] and all(isinstance(a, jax.Array) for a in jax.tree.leaves(first))
    _close(first, initial_state(Planet.wgs84(), **kw))
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    traj = propagate(model, _x0(), **KW)
    table, ref = _kept.trajectory_table(traj, model), outputs.trajectory_table(traj, model)
    assert list(table) == list(ref) and all(np.array_equal(table[k], ref[k]) for k in ref)
    assert sorted({n.split("-")[0] for n in _files(kept)}) == ["table"]


def _spoiled(good: bytes) -> dict[str, bytes]:
    """Ways a kept file can be bad: each must be a clean miss (read() is None)."""
    n = len(_exported.MAGIC)
    body = good[n + 32:]
    m = int.from_bytes(body[:4], "little")
    header = json.loads(body[4:4 + m])

    def sealed(header, payload):  # a file with a good digest around this header and payload
        h = header if isinstance(header, bytes) else json.dumps(header).encode()
        b = len(h).to_bytes(4, "little") + h + payload
        return _exported.MAGIC + hashlib.sha256(b).digest() + b

    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0x40  # one bit of the executable
    return {
        "not a program": b"not a program",
        "empty": b"",
        "truncated": good[: len(good) - 1000],
        "one bit flipped": bytes(flipped),
        "another format": b"sixdof_jax kept executable 9\n" + good[n:],
        "another key": sealed({**header, "key": "0" * 32}, body[4 + m:]),
        "other outputs": sealed({**header, "n_out": header["n_out"] + 1}, body[4 + m:]),
        "a header that is not JSON": sealed(b"\xff{", body[4 + m:]),
        "no executable": sealed(header, b""),
        "garbage executable": sealed(header, b"\x00" * 4096),
    }


def test_a_bad_file_is_a_clean_miss_and_is_replaced(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    want = _kept.propagate_case(_case(model, _x0()))
    (path,) = kept.glob("*" + _exported.SUFFIX)
    good = path.read_bytes()
    header = json.loads(good[len(_exported.MAGIC) + 36:].split(b"}")[0] + b"}")
    dev = jax.devices()[0]
    assert _exported.read(path, header["key"], header["n_in"], header["n_out"], dev) is not None
    spoiled = _spoiled(good)
    for what, bad in spoiled.items():
        path.write_bytes(bad)
        assert _exported.read(path, header["key"], header["n_in"], header["n_out"],
                              dev) is None, what
    for what in ("one bit flipped", "garbage executable"):  # and a run on each goes on
        bad = spoiled[what]
        path.write_bytes(bad)
        _new_process()
        _same(_kept.propagate_case(_case(model, _x0())), want)  # compiled again: same numbers
        assert path.read_bytes() != bad and path.stat().st_size > 10_000, what  # replaced
        _new_process()
        _same(_kept.propagate_case(_case(model, _x0())), want)  # and the new file is good


def test_a_kept_executable_that_fails_to_run_is_discarded(kept, monkeypatch):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    want = _kept.propagate_case(_case(model, _x0()))
    (path,) = kept.glob("*" + _exported.SUFFIX)
    _new_process()

    def broken(self, *leaves):
        raise RuntimeError("NOT_FOUND: Function fusion.2 not found")

    monkeypatch.setattr(_exported._Runner, "__call__", broken)
    _same(_kept.propagate_case(_case(model, _x0())), want)  # the library's program instead
    assert not path.exists() and not _exported._RUNNERS


def test_settings_and_shapes_are_part_of_the_key(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    _kept.propagate_case(_case(model, _x0()))
    _kept.propagate_case(_case(model, _x0(), n_steps=40))
    _kept.propagate_case(_case(model, _x0(), scheme="standard"))
    euler = State(r_I=_x0().r_I, v_B=_x0().v_B, att=jnp.zeros(3), omega_B=_x0().omega_B)
    _kept.propagate_case(_case(model, euler))
    assert len(_files(kept)) == 4


def test_the_code_the_machine_and_the_options_are_part_of_the_key(monkeypatch):
    args = (np.zeros(3),)
    leaves, tree = jax.tree.flatten(args)
    a = _exported._key("p", {}, tree, leaves)
    assert _exported._key("p", {}, tree, leaves, {"xla_cpu_use_fusion_emitters": False}) != a
    monkeypatch.setattr(_exported, "_machine", lambda: "another CPU")
    b = _exported._key("p", {}, tree, leaves)
    monkeypatch.setattr(_exported, "_source_digest", lambda: "changed")
    assert len({a, b, _exported._key("p", {}, tree, leaves)}) == 3


def test_a_progress_bar_and_the_off_switch_are_ordinary_calls(kept, monkeypatch, tmp_path):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    got = _kept.propagate_case(_case(model, _x0()), progress=True)
    assert _files(kept) == []
    _close(got, propagate(model, _x0(), **KW))  # compiled as usual, with the same options
    monkeypatch.setenv("SIXDOF_JAX_EXPORTED", "off")
    assert _exported.enable(tmp_path / "e") is None
    assert not (tmp_path / "e").exists()


class _Drag:  # a numpy oracle behind the callback bridge
    stateless = True

    def evaluate(self, req):
        return OracleReply(C=np.array([0.3, 0, 0, 0, 0, 0]))


def test_a_callback_oracle_runs_as_usual(kept):
    # a host callback cannot be serialized: the export fails and the call is an ordinary one
    model = flat_model(Callback(_Drag()))
    got = _kept.propagate_case(_case(model, _x0()))
    assert _files(kept) == []
    _close(got, propagate(model, _x0(), **KW))


def test_a_static_part_printed_by_address_is_not_a_key():
    # a function or an object in a static field prints as "<... at 0x...>": it does not
    # determine the program, so such a call never reads or writes a kept one
    assert not _exported._faithful("CustomNode(Coupling[(<function f at 0x7f00>,)], [])")
    assert not _exported._faithful("[1. 2. ... 9.]")
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    leaves, tree = jax.tree.flatten((model, _x0()))
    assert _exported._faithful(str(tree))


def test_a_prepared_table_is_used_and_a_failed_thread_loses_nothing(kept):
    model = flat_model(aero.DragCoefficient(C_D=jnp.asarray(0.3)))
    traj = propagate(model, _x0(), **KW)
    assert _kept.prepare_table(model, _x0(), KW["n_steps"] // KW["save_every"] + 1)
    traced = []

    def listen(event, secs, **kw):
        if event.endswith("jaxpr_trace_duration"):
            traced.append(kw.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        _exported.settle()
        table = _kept.trajectory_table(traj, model)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert "table_program" not in traced and not _exported._PENDING
    ref = outputs.trajectory_table(traj, model)
    assert all(np.array_equal(table[k], ref[k]) for k in ref)
    # a program that cannot be kept (a host callback: the export fails in the thread)
    fn = jax.jit(lambda x: jax.pure_callback(np.cos, jax.ShapeDtypeStruct((3,), x.dtype), x))
    sds = jax.ShapeDtypeStruct((3,), jnp.result_type(float))
    assert _exported.prepare("cos", fn, (sds,), {}, out_like=0.0)
    _exported.settle()
    x = jnp.array([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(_exported.call("cos", fn, (x,), {}, out_like=0.0),
                                  np.cos(np.asarray(x)))
    assert not _exported._PENDING


_WARM = """
    import json, sys
    import jax
    seen = {"trace": [], "lower": [], "compile": []}
    def listen(event, secs, **kw):
        for what, name in (("trace", "jaxpr_trace"), ("lower", "jaxpr_to_mlir_module"),
                           ("compile", "backend_compile")):
            if event.endswith(name + "_duration"):
                n = str(kw.get("fun_name"))  # "jit(propagate__<nonce>)": "propagate"
                seen[what].append((n[4:-1] if n.startswith("jit(") else n).split("__")[0])
    jax.monitoring.register_event_duration_secs_listener(listen)
    from sixdof_jax.cli import main
    rc = main(["run", "anf_drop", "--out", sys.argv[1]])
    print(json.dumps({"rc": rc, "scipy": "scipy" in sys.modules,
                      **{k: sorted(set(v)) for k, v in seen.items()}}))
"""


def _sixdof(out, cache, exported="on"):
    env = {**os.environ, "SIXDOF_JAX_CACHE": str(cache), "SIXDOF_JAX_EXPORTED": exported,
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(_WARM), str(out)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["rc"] == 0
    return got, (out / "trajectory.csv").read_text()


@pytest.mark.slow
def test_a_warm_run_traces_none_of_the_librarys_programs(tmp_path):
    cold, csv_cold = _sixdof(tmp_path / "a", tmp_path / "cache")
    # the first run traces and compiles the library's programs to keep them (named for their
    # files); the initial state is numpy, never a program
    assert {"propagate", "table"} <= set(cold["trace"]) & set(cold["compile"]), cold
    assert not {"initial_state", "initial_state_program"} & set(cold["trace"]), cold
    warm, csv_warm = _sixdof(tmp_path / "b", tmp_path / "cache")
    # a warm run reads the executables: it traces, lowers and compiles only the case file's
    # number conversions, and never imports scipy (jax.export's lowering would)
    for what in ("trace", "lower", "compile"):
        assert set(warm[what]) <= {"convert_element_type"}, (what, warm)
    assert not warm["scipy"]
    assert csv_warm == csv_cold
    # with kept programs off, a warm run traces them again: the check above can fail
    off, csv_off = _sixdof(tmp_path / "c", tmp_path / "cache", exported="off")
    assert {"run", "table_program"} <= set(off["trace"]), off
    # (the library's programs, compiled with XLA's default emitters: the same to round-off)
    a, b = (np.loadtxt(io.StringIO(c), delimiter=",", skiprows=1) for c in (csv_off, csv_cold))
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)


def test_meanwhile_runs_once_between_the_lowering_and_the_compile(kept):
    order = []

    def listen(event, secs, **kw):
        for what in ("jaxpr_to_mlir_module", "backend_compile"):
            if event.endswith(what + "_duration") and "double__" in str(kw.get("fun_name")):
                order.append(what)

    def double(x):
        return 2.0 * x

    fn = jax.jit(double)
    x = jnp.arange(3.0)
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        got = _exported.call("double", fn, (x,), {}, out_like=0.0,
                             meanwhile=lambda: order.append("meanwhile"))
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert order == ["jaxpr_to_mlir_module", "meanwhile", "backend_compile"]
    np.testing.assert_array_equal(got, 2.0 * np.arange(3.0))
    calls = []
    for _ in range(2):  # this process's runner, then the file read back: once each
        _exported.call("double", fn, (x,), {}, out_like=0.0, meanwhile=lambda: calls.append(1))
        _new_process()
    _exported.enable(None)  # not kept: once, before the ordinary call
    _exported.call("double", fn, (x,), {}, out_like=0.0, meanwhile=lambda: calls.append(1))
    assert calls == [1, 1, 1]
