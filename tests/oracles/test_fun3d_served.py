"""The served FUN3D wrapper (oracles/fun3d/served.py) in-process: options, their checks, the
checkpoint folder. The socket end to end is tests/wire/test_fun3d_served.py.

References: the namelist written here, values given here, and the steps of an uninterrupted
sequence of requests for the restored one.
"""

import math

import numpy as np
import pytest

from oracles.fun3d import Fun3dConfigError, Fun3dMissingError, Fun3dSolverError, Fun3dStepError
from oracles.fun3d.served import ServedFun3d
from oracles.wire.backends import make_backend
from tests.fun3d_helpers import Q_REF, _moving_requests, _project

REF = dict(r_cg_grid=[5.5, 0.0, 0.0], S_grid=math.pi / 4, L_grid=1.0, q_ref_Pa=Q_REF)


def test_reference_quantities_from_the_server_and_the_client(tmp_path, fake):
    s = ServedFun3d(_project(tmp_path), r_cg_grid=[5.5, 0, 0], L_grid=1.0)
    info = s.init({"S_grid": math.pi / 4, "q_ref_Pa": Q_REF, "jet_bc": [3, 4], "mach_ref": 2.0})
    assert info["from_server"] == ["L_grid", "r_cg_grid"]
    assert info["from_client"] == ["S_grid", "jet_bc", "mach_ref", "q_ref_Pa"]
    be = s.backend
    np.testing.assert_array_equal(be.r_cg_grid, [5.5, 0.0, 0.0])
    assert (be.S, be.L, be.q_ref, be.jet_bc, be.mach_ref) == (math.pi / 4, 1.0, Q_REF, (3, 4), 2.0)
    assert fake.CALLS == []  # the solver starts at the first step, not at init
    with pytest.raises(Fun3dConfigError, match="init twice"):
        s.init({})


@pytest.mark.parametrize("server, client, message", [
    ({}, {"S_grid": 1.0}, r"needs r_cg_grid, L_grid, q_ref_Pa: give them with --set KEY=VALUE"),
    ({"L_grid": 1.0}, {**REF, "L_grid": 2.0},
     r"init config sets L_grid = 2.0, but the server was started with --set L_grid=1.0"),
    ({}, {**REF, "r_cg_grid": [5.5, 0.0]}, r"r_cg_grid must be a list of 3 numbers"),
    ({}, {**REF, "S_grid": True}, r"S_grid must be a finite number > 0, got True"),
    ({}, {**REF, "q_ref_Pa": "1e5"}, r"q_ref_Pa must be a finite number > 0, got '1e5'"),
    ({}, {**REF, "L_grid": 0}, r"L_grid must be a finite number > 0, got 0"),
    ({}, {**REF, "jet_bc": [3, 3]}, r"jet_bc repeats a boundary: \[3, 3\]"),
    ({}, {**REF, "jet_bc": [3.0]}, r"jet_bc\[\] must be an integer >= 1, got 3.0"),
    ({}, {**REF, "body": 0}, r"body must be an integer >= 1, got 0"),
    ({}, {**REF, "mach_ref": 2.5}, r"mach_ref = 2.5, but fun3d.nml sets mach_number = 2.0"),
    ({}, {**REF, "project_dir": "/etc"}, r"unknown FUN3D backend option 'project_dir'; accepted"),
])
def test_bad_options_are_named(tmp_path, fake, server, client, message):
    s = ServedFun3d(_project(tmp_path), **server)
    with pytest.raises(Fun3dConfigError, match=message):
        s.init(client)


def test_server_side_checks(tmp_path, fake):
    with pytest.raises(Fun3dConfigError, match=r"--set: S_grid must be a finite number > 0, got nan"):
        ServedFun3d(_project(tmp_path), S_grid=float("nan"))
    with pytest.raises(Fun3dConfigError, match="namelist must be a file name"):
        ServedFun3d(_project(tmp_path), namelist="../fun3d.nml")
    with pytest.raises(ValueError, match=r"needs --project DIR"):
        make_backend("fun3d")
    with pytest.raises(ValueError, match=r"backend 'lagging' takes no --project"):
        make_backend("lagging", project=str(tmp_path))


def test_missing_module_at_server_start(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "fun3d", None)
    monkeypatch.setitem(sys.modules, "fun3d.solvers", None)
    with pytest.raises(Fun3dMissingError, match="needs FUN3D's Python module 'fun3d'"):
        make_backend("fun3d", project=_project(tmp_path))


def test_checkpoint_folder_round_trip_resumes_the_flow(tmp_path, fake):
    reqs = _moving_requests(5)
    ref = ServedFun3d(_project(tmp_path / "a", tau=2.0), **REF, jet_bc=[3, 4])
    ref.init({})
    C_ref = [ref.evaluate(r).C for r in reqs]
    ref.close()
    fake.reset()
    s = ServedFun3d(_project(tmp_path / "b", tau=2.0), **REF, jet_bc=[3, 4])
    s.init({})
    with pytest.raises(Fun3dStepError, match="nothing to checkpoint: .* no step yet"):
        s.checkpoint(tmp_path / "ck0")
    for r in reqs[:3]:
        s.evaluate(r)
    (tmp_path / "ck").mkdir()
    s.checkpoint(tmp_path / "ck")
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["anf.flow", "reply.json"]
    s.close()
    # a new session (a restarted server): restored, the solver starts once, from the file
    fake.reset()
    t = ServedFun3d(_project(tmp_path / "b", tau=2.0), **REF, jet_bc=[3, 4])
    t.init({})
    t.restore(tmp_path / "ck")
    assert [c[0] for c in fake.CALLS].count("Flow") == 1
    assert t.evaluate(reqs[2]).C is not None  # the restored step answers again (cached)
    C_res = [t.evaluate(r).C for r in reqs[3:]]
    np.testing.assert_array_equal(np.array(C_res), np.array(C_ref[3:]))
    with pytest.raises(Fun3dStepError, match="holds no FUN3D checkpoint"):
        t.restore(tmp_path / "a")


def test_no_checkpoint_of_a_failed_step(tmp_path, fake):
    """A solver that failed in a substep has written restart files from inside that step."""
    reqs = _moving_requests(3)
    fake.FAULTS["iterate"] = 2 * 2 + 1  # step 2, first substep (k = 2)
    s = ServedFun3d(_project(tmp_path, tau=2.0), **REF, jet_bc=[3, 4])
    s.init({})
    s.evaluate(reqs[0])
    s.evaluate(reqs[1])
    (tmp_path / "ck").mkdir()
    s.checkpoint(tmp_path / "ck")
    with pytest.raises(Fun3dSolverError, match=r"failed at step 2, substep 1 of 2.*the last "
                                               r"checkpoint is of step 1: restore it"):
        s.evaluate(reqs[2])
    (tmp_path / "ck2").mkdir()
    with pytest.raises(Fun3dSolverError, match="checkpoint refused: FUN3D failed at step 2"):
        s.checkpoint(tmp_path / "ck2")
    assert list((tmp_path / "ck2").iterdir()) == []  # nothing half-written
    s.restore(tmp_path / "ck")
    assert s.evaluate(reqs[2]).C is not None  # the fault fired once; step 2 again, from step 1
