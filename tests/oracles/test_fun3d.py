"""Tests for the FUN3D backend (oracles/fun3d) against the fake ``fun3d`` in oracles/fake_fun3d.

References: the frame chain (``sixdof_jax.env.frames.cfd_pose`` of the interpolated substep
states, computed here from the trajectory's own states) for the transforms; a force and moment
sum worked by hand for the load integration; an uninterrupted run of the same requests for the
resume; the call sequence FUN3D's Python drivers use (docs/design.md section 5) for the order.
"""

import math
import sys

import numpy as np
import pytest

from oracles.fun3d import (Fun3dApiError, Fun3dBackend, Fun3dConfigError, Fun3dMissingError,
                           Fun3dSolverError, Fun3dStepError)
from tests.fun3d_helpers import MOVING, Q_REF, _moving_requests, _project, _request, _T

D = 0.03  # ANF calibre [m]; one grid unit = one calibre


def _backend(path, **kw):
    args = dict(r_cg_grid=[5.5, 0.0, 0.0], S_grid=math.pi / 4, L_grid=1.0, q_ref_Pa=Q_REF)
    args.update(kw)
    return Fun3dBackend(path, **args)


# -- setup errors -----------------------------------------------------------------------------
def test_missing_module_is_named(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "fun3d", None)
    monkeypatch.setitem(sys.modules, "fun3d.solvers", None)
    with pytest.raises(Fun3dMissingError, match="needs FUN3D's Python module 'fun3d'"):
        _backend(_project(tmp_path))


def test_api_difference_is_named(tmp_path, fake, monkeypatch):
    monkeypatch.delattr(fake.solvers.Flow, "extract_forces")
    with pytest.raises(Fun3dApiError, match=r"lacks .*fun3d\.solvers\.Flow\.extract_forces"):
        _backend(_project(tmp_path))


@pytest.mark.parametrize("moving, message", [
    (None, "no moving_body.input"),
    (MOVING.replace("'funtofem'", "'forced'"),
     r"motion_driver\(1\) = 'forced', but external rigid motion needs 'funtofem'"),
    (MOVING.replace("  mesh_movement(1) = 'rigid'\n", ""), r"does not set mesh_movement\(1\)"),
])
def test_moving_body_input_is_checked(tmp_path, fake, moving, message):
    with pytest.raises(Fun3dConfigError, match=message):
        _backend(_project(tmp_path, moving=moving))


# -- loads ------------------------------------------------------------------------------------
def test_coefficients_from_known_nodal_forces_by_hand(tmp_path, fake):
    """Four nodes with given forces (grid axes), the grid turned and shifted by the transform."""
    fake.OVERRIDE.update(
        nodes_F=[[0.0, 0.0, 0.5], [10.0, 0.5, 0.0], [5.5, 0.0, -0.5], [5.5, 0.0, 0.0]],
        forces_F=[[-0.1, 0.0, 0.2], [0.0, 0.3, 0.0], [0.0, 0.0, -0.4], [0.0, 0.0, 0.0]])
    be = _backend(_project(tmp_path))
    T = _T(angle_z=0.5, angle_y=-0.2, shift=(3.0, -1.0, 2.0))
    C = be.evaluate(_request(0, [T], Q=0.5 * Q_REF)).C
    # by hand, about the CG (5.5, 0, 0) in grid axes:
    #   F = (-0.1, 0.3, -0.2)
    #   d1 = (-5.5, 0, 0.5), d1 x f1 = (0*0.2 - 0.5*0, 0.5*(-0.1) - (-5.5)*0.2, 0) = (0, 1.05, 0)
    #   d2 = (4.5, 0.5, 0),  d2 x f2 = (0, 0, 4.5*0.3) = (0, 0, 1.35);  d3 x f3 = 0
    #   M = (0, 1.05, 1.35)
    # q = M_ref^2 / 2 = 2, S = pi/4, L = 1: C_F = [F, M] / (pi/2)
    # POST2: forces as they are (C_A = F_x/(qS), C_Y = F_y/(qS), C_N = F_z/(qS)), moments
    # R_BF = diag(-1, 1, -1): (C_LL, C_M, C_LN) = (0, 1.05, -1.35)/(pi/2); times Q_ref/Q = 2
    hand = 2.0 / (math.pi / 2) * np.array([-0.1, 0.3, -0.2, 0.0, 1.05, -1.35])
    np.testing.assert_allclose(C, hand, rtol=1e-13, atol=1e-15)


def test_oracle_loads_match_the_jax_side_integration(tmp_path, fake):
    """oracles/fun3d/loads.py agrees with sixdof_jax.env.frames on random nodes."""
    from oracles.fun3d import loads as L
    from sixdof_jax.env import frames as fr

    rng = np.random.default_rng(3)
    x, f, c = rng.normal(size=(20, 3)), rng.normal(size=(20, 3)), rng.normal(size=3)
    F1, M1 = L.integrate(x, f, c)
    F2, M2 = fr.integrate_nodal_loads(x, f, c)
    np.testing.assert_allclose(np.concatenate([F1, M1]), np.concatenate([F2, M2]), atol=1e-13)
    C1 = L.coefficients_B(F1, M1, 2.0, 0.7, 1.3)
    C2 = fr.coefficients_F_to_B(fr.grid_coefficients(F2, M2, 2.0, 0.7, 1.3))
    np.testing.assert_allclose(C1, np.asarray(C2), atol=1e-14)


# -- stepping ---------------------------------------------------------------------------------
def test_step_keying(tmp_path, fake):
    be = _backend(_project(tmp_path))
    r0 = be.evaluate(_request(0, [np.eye(4)]))
    n_iter = fake.STATE["n_iterate"]
    again = be.evaluate(_request(0, [np.eye(4)]))
    assert again is r0 and fake.STATE["n_iterate"] == n_iter  # cached, no second advance
    with pytest.raises(Fun3dStepError, match="asked for step 2, but the flow is at step 0"):
        be.evaluate(_request(2, [np.eye(4)]))
    be.evaluate(_request(1, [np.eye(4)]))
    assert fake.STATE["n_iterate"] == n_iter + 1


def test_time_step_mismatch_is_named(tmp_path, fake):
    be = _backend(_project(tmp_path, dt_fs_nd=0.5))
    be.evaluate(_request(0, [np.eye(4)] * 2, t_nd=[0.0, 0.0]))
    with pytest.raises(ValueError, match="time_step_nondim = 0.5"):
        be.evaluate(_request(1, [np.eye(4)] * 2, t_nd=[0.25, 0.5]))


def test_solver_error_surfaces_and_the_run_resumes_from_restart_files(tmp_path, fake):
    reqs = _moving_requests(6)
    ref = _backend(_project(tmp_path / "a", tau=2.0), jet_bc=(3, 4))
    C_ref = [ref.evaluate(r).C for r in reqs]
    ref.close()
    fake.reset()
    fake.FAULTS["iterate"] = 2 * 3 + 2  # in step 3's second substep
    be = _backend(_project(tmp_path / "b", tau=2.0), jet_bc=(3, 4))
    for r in reqs[:3]:
        be.evaluate(r)
    with pytest.raises(Fun3dSolverError, match=r"failed at step 3, substep 2 of 2: "
                                               r"RuntimeError: fake FUN3D.*restore\(2\)"):
        be.evaluate(reqs[3])
    with pytest.raises(Fun3dSolverError, match="restore a checkpoint"):
        be.evaluate(reqs[3])
    be.restore(2)
    assert [c[0] for c in fake.CALLS[-6:]] == [
        "Flow", "initialize_project", "setOptions", "initialize_data", "initialize_grid",
        "initialize_solution"]
    assert fake.CALLS[-4][1]["restart_read"] == "on"
    C_res = [be.evaluate(r).C for r in reqs[3:]]
    # the lagged (stateful) loads continue exactly as in the run that never failed
    np.testing.assert_array_equal(np.array(C_res), np.array(C_ref[3:]))
    assert np.abs(np.diff(np.array(C_ref)[:, 2])).max() > 1e-4  # the state mattered


def test_call_order_per_step(tmp_path, fake):
    be = _backend(_project(tmp_path), jet_bc=(7, 9))
    start = [c[0] for c in fake.CALLS]
    assert start == ["Flow", "initialize_project", "setOptions", "initialize_data",
                     "initialize_grid", "initialize_solution"]
    fake.CALLS.clear()
    for r in _moving_requests(2, k=3):
        be.evaluate(r)
    per_sub = ["input_rigid_transform", "bc_input_total_pressure_ratio",
               "bc_input_total_temperature_ratio", "bc_input_total_pressure_ratio",
               "bc_input_total_temperature_ratio", "iterate"]
    per_step = per_sub * 3 + ["extract_surface_num", "extract_surface", "extract_forces"]
    assert [c[0] for c in fake.CALLS] == per_step * 2
    jets = [c[1] for c in fake.CALLS if c[0].startswith("bc_input")][:4]
    assert jets == [(7, 5.0), (7, 1.1), (9, 1.0), (9, 1.0)]
