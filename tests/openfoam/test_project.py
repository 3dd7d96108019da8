"""The OpenFOAM backend's pieces that need no solver: the case checks (one line naming what
is missing), the rotation convention's arithmetic against scipy, the function-object file
reader, the loads' conversion against an independent implementation written here, and the
server's refusals."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from oracles.openfoam.adapter import euler_xyz_deg, read_fo_file, rotation_xyz_deg
from oracles.openfoam.backend import OpenFoamBackend
from oracles.openfoam.project import OpenFoamConfigError, check_project, copy_case


@pytest.fixture
def case(tmp_path):
    return copy_case(tmp_path / "c")


def test_the_shipped_case_passes_the_checks(case):
    ref = check_project(case)
    assert ref["solver"] == "rhoCentralDyMFoam" and ref["deltaT"] == 2e-6
    # the case's q_ref is 1/2 rho V^2 of its own freestream (0/p, 0/T, 0/U, R = 287.05287)
    rho = 101325.0 / (287.05287 * 288.15)
    assert ref["q_ref_Pa"] == pytest.approx(0.5 * rho * 680.587976052178 ** 2, rel=1e-6)
    assert ref["a_ref_m_s"] == pytest.approx((1.4 * 287.05287 * 288.15) ** 0.5, rel=1e-12)


def _edit(path, old, new):
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new))


@pytest.mark.parametrize("edit, match", [
    (("constant/dynamicMeshDict", "motionSolver    solidBody;",
      "motionSolver displacementLaplacian;"),
     r"motionSolver is 'displacementLaplacian', but rigid motion .* needs motionSolver solidBody"),
    (("constant/dynamicMeshDict", "tabulated6DoFMotion;", "rotatingMotion;"),
     r"solidBodyMotionFunction is 'rotatingMotion'"),
    (("constant/dynamicMeshDict", "CofG            (0 0 0);", "CofG (0.1 0 0);"),
     r"CofG must be \(0 0 0\)"),
    (("system/controlDict", "type            forces;", "type            forceCoeffs;"),
     r"no forces function object named 'forces'"),
    (("system/controlDict", "patches         (body);", "patches         (wall);"),
     r"patches '\(wall\)' do not include the body's patch 'body'"),
    (("system/controlDict", "CofR            (0 0 0);", "CofR (0.03 0 0);"),
     r"moments about the origin, CofR \(0 0 0\)"),
    (("system/controlDict", "writePrecision  17;", "writePrecision  6;"),
     r"writeFormat ascii and writePrecision 17 are needed"),
    (("sixdof.json", '"S_m2": 0.001,', '"S_m2": -1,'), r"S_m2 must be a finite number > 0"),
    (("sixdof.json", '"q_ref_Pa": 283710.0,', ''), r"sixdof.json lacks q_ref_Pa"),
])
def test_a_case_not_set_up_is_refused_in_one_line_naming_it(case, edit, match):
    from pathlib import Path
    rel, old, new = edit
    _edit(Path(case) / rel, old, new)
    with pytest.raises(OpenFoamConfigError, match=match) as e:
        check_project(case)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("rel, match", [
    ("constant/dynamicMeshDict", r"has no constant/dynamicMeshDict"),
    ("sixdof.json", r"no sixdof.json in"),
    ("system/blockMeshDict", r"has no mesh: neither constant/polyMesh nor system/blockMeshDict"),
])
def test_a_missing_file_is_named(case, rel, match):
    from pathlib import Path
    (Path(case) / rel).unlink()
    with pytest.raises(OpenFoamConfigError, match=match):
        check_project(case)


def test_no_directory(tmp_path):
    with pytest.raises(OpenFoamConfigError, match=r"does not exist"):
        check_project(tmp_path / "nothing")


def test_the_rotation_convention_is_scipys_intrinsic_xyz_and_inverts():
    rng = np.random.default_rng(4)
    for a in rng.uniform([-170, -80, -170], [170, 80, 170], size=(50, 3)):
        R = Rotation.from_euler("XYZ", a, degrees=True).as_matrix()
        np.testing.assert_allclose(rotation_xyz_deg(a), R, atol=1e-15)
        np.testing.assert_allclose(euler_xyz_deg(R), a, atol=1e-11)


def test_the_function_object_rows_are_read_with_all_digits(tmp_path):
    p = tmp_path / "force.dat"
    p.write_text("# Force\n# CofR : (0 0 0)\n#\n# Time (total_x total_y total_z) "
                 "(pressure_x pressure_y pressure_z) (viscous_x viscous_y viscous_z)\n"
                 "2e-06\t(7.92341992671722450e-01 8.1e-17 -4.30211422042248159e-15)\t"
                 "(1 2 3)\t(0 0 0)\n"
                 "4e-06\t(-1.5e+00 0 2.5)\t(-1.5 0 2.5)\t(0 0 0)\n")
    t, F = read_fo_file(p)
    np.testing.assert_array_equal(t, [2e-6, 4e-6])
    np.testing.assert_array_equal(F, [[0.79234199267172245, 8.1e-17, -4.30211422042248159e-15],
                                      [-1.5, 0.0, 2.5]])


def test_the_loads_are_moved_to_the_cg_and_turned_to_body_axes():
    """Against an independent route: the force and moment of point forces at known grid points,
    summed about the CG in B axes directly (F = B turned 180 deg about y)."""
    rng = np.random.default_rng(7)
    be = OpenFoamBackend.__new__(OpenFoamBackend)  # the arithmetic only: no case, no solver
    be.r_cg, be.S, be.L, be.q_ref = np.array([0.03, 0.001, -0.002]), 1e-3, 0.1, 2.8e5
    R = Rotation.from_euler("XYZ", [3.0, -7.0, 11.0], degrees=True).as_matrix()
    t = np.array([0.01, -0.02, 0.005])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    x_F = rng.normal(size=(20, 3)) * 0.05        # points on the body, grid frame
    f_F = rng.normal(size=(20, 3))               # forces at them, grid axes [N]
    x_O, f_O = x_F @ R.T + t, f_F @ R.T          # the moved body as OpenFOAM sees it
    F_O, M_O = f_O.sum(0), np.cross(x_O, f_O).sum(0)  # the function object: CofR = origin
    Q = 2.0e5
    C = be.coefficients(F_O, M_O, T, Q)
    R_BF = np.diag([-1.0, 1.0, -1.0])
    F_B = R_BF @ f_F.sum(0)
    M_B = R_BF @ np.cross(x_F - be.r_cg, f_F).sum(0)
    # POST2: F_B = Q S [-C_A, C_Y, -C_N], M_B = Q S L [C_LL, C_M, C_LN]
    want = np.concatenate([[-F_B[0], F_B[1], -F_B[2]] / np.array(Q * be.S), M_B / (Q * be.S *
                                                                                   be.L)])
    np.testing.assert_allclose(C, want, rtol=1e-12, atol=1e-12)


def _serve(*args):
    return subprocess.run([sys.executable, "-m", "oracles.wire.server", "--oracle", "openfoam",
                           *args], capture_output=True, text=True, timeout=120)


def test_the_server_refuses_a_case_not_set_up_in_one_line(case, tmp_path):
    from pathlib import Path
    _edit(Path(case) / "constant/dynamicMeshDict", "motionSolver    solidBody;",
          "motionSolver sixDoFRigidBodyMotion;")
    out = _serve("--project", case)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "motionSolver is 'sixDoFRigidBodyMotion'" in lines[0], out.stderr
    out = _serve()
    assert out.returncode == 2 and "backend 'openfoam' needs --project DIR" in out.stderr
    out = _serve("--project", str(tmp_path / "none"))
    assert out.returncode == 2 and "does not exist" in out.stderr
    ok = Path(tmp_path / "ok")
    shutil.copytree(case, ok)
    _edit(ok / "constant/dynamicMeshDict", "motionSolver sixDoFRigidBodyMotion;",
          "motionSolver    solidBody;")
    out = _serve("--project", str(ok), "--set", "x=1")
    assert out.returncode == 2 and "takes no --set options" in out.stderr


def test_sixdof_json_must_be_an_object(case):
    from pathlib import Path
    (Path(case) / "sixdof.json").write_text(json.dumps([1, 2]))
    with pytest.raises(OpenFoamConfigError, match="must hold a JSON object"):
        check_project(case)
