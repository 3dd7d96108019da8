"""OpenFOAM moves the grid as the adapter's table says: a general 3-D rotation and a translation
written by ``OpenFoamAdapter.write_motion``, applied by OpenFOAM's own ``moveDynamicMesh``
(``solidBody`` + ``tabulated6DoFMotion``), against ``R x + t`` computed here with scipy's
rotation (the convention, XYZ angles in degrees, is OpenFOAM's: this test pins it)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from oracles.openfoam.adapter import OpenFoamAdapter
from oracles.openfoam.project import copy_case
from tests.openfoam.helpers import openfoam_or_skip


def test_the_solver_moves_every_grid_point_to_R_x_plus_t(tmp_path):
    openfoam_or_skip("moveDynamicMesh")
    case = copy_case(tmp_path / "c")
    a = OpenFoamAdapter(case, "rhoCentralDyMFoam")
    a.ensure_mesh()
    R = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()  # no angle a multiple of 90 deg
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.011, -0.023, 0.0317]
    a.write_motion([-1.0, 0.0, 1e-6, 2e-6], [np.eye(4), np.eye(4), T, T])
    a.set_control(end_time=1e-6, delta_t=1e-6, write_steps=1)
    a.run("moveDynamicMesh", "-noFunctionObjects")
    x0, x = a.points0(), a.points()
    want = x0 @ R.T + T[:3, 3]
    err = np.max(np.abs(x - want))
    print(f"\nmoveDynamicMesh: max |x - (R x0 + t)| = {err:.2e} m")
    assert err < 1e-15
