"""The fake FUN3D project shared by the FUN3D tests (tests/oracles, tests/wire, tests/cfd).

Where the fake ``fun3d`` package lives (``FAKE``, put on ``sys.path`` by a test), the namelist
and the moving-body input of a one-body ANF project, the reference quantities they imply, and
pose requests of known rigid motion. numpy only: nothing here imports sixdof_jax.
"""

import math
import os

import numpy as np

from oracles.interface import FlightCondition, OracleRequest

#: the one fake ``fun3d`` (oracles/fake_fun3d: shipped, so that notebooks/coupled.ipynb finds it
#: from an installed package; the suite uses the same copy)
FAKE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "oracles",
                    "fake_fun3d")

A_REF = 340.29399  # sea-level speed of sound [m/s]
RHO = 1.2249991558877122
Q_REF = 0.5 * RHO * (2.0 * A_REF) ** 2


def _nml(dt_fs_nd, tau=0.0):
    return (f"&project\n  project_rootname = 'anf'\n/\n&reference_physical_properties\n"
            f"  mach_number = 2.0\n/\n&nonlinear_solver_parameters\n"
            f"  time_step_nondim = {dt_fs_nd!r}\n/\n&force_moment_integ_properties\n"
            f"  area_reference = {math.pi / 4!r}\n  x_moment_length = 1.0\n"
            f"  x_moment_center = 5.5\n/\n&fake\n  fake_lag_tau = {tau!r}\n/\n")


MOVING = "&body_definitions\n  n_moving_bodies = 1\n  body_name(1) = 'anf'\n" \
         "  motion_driver(1) = 'funtofem'\n  mesh_movement(1) = 'rigid'\n/\n"


def _project(path, dt_fs_nd=1.0, tau=0.0, moving=MOVING):
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "fun3d.nml"), "w") as fh:
        fh.write(_nml(dt_fs_nd, tau))
    if moving is not None:
        with open(os.path.join(path, "moving_body.input"), "w") as fh:
            fh.write(moving)
    return str(path)


def _fc(Q=Q_REF):
    return FlightCondition(mach=2.0, alpha=0.0, beta=0.0, alpha_t=0.0, Q=Q, rho=RHO, a=A_REF,
                           V=2 * A_REF, Re=1e6, p_hat=0.0, q_hat=0.0, r_hat=0.0)


def _T(angle_z=0.0, angle_y=0.0, shift=(0.0, 0.0, 0.0)):
    cz, sz, cy, sy = math.cos(angle_z), math.sin(angle_z), math.cos(angle_y), math.sin(angle_y)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    Ry = np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry
    T[:3, 3] = shift
    return T


def _request(step, Ts, t_nd=None, Q=Q_REF, PR=None, TR=None):
    pose = {"sub_T_nd": np.asarray(Ts)}
    if t_nd is not None:
        pose["sub_t_nd"] = np.asarray(t_nd, float)
    if PR is not None:
        pose["jet_PR"], pose["jet_TR"] = np.asarray(PR, float), np.asarray(TR, float)
    return OracleRequest(t=0.0, step=step, dt=1e-3, fc=_fc(Q), pose=pose)


def _moving_requests(n, k=2, dt_nd=1.0):
    reqs = []
    for s in range(n):
        Ts = [_T(angle_y=0.02 * math.sin(0.3 * (s * k + j)), shift=(0.0, 0.0, 0.01 * (s * k + j)))
              for j in range(1, k + 1)]
        t = [dt_nd * ((s - 1) * k + j) for j in range(1, k + 1)] if s else [0.0] * k
        reqs.append(_request(s, Ts, t_nd=t, PR=[[5.0, 1.0]] * k, TR=[[1.1, 1.0]] * k))
    return reqs
