"""Fake ``fun3d.solvers.Flow``: a rigid body moved by ``input_rigid_transform`` in a freestream.

Physics (enough to be a stateful flow solver): the freestream blows along +x of the observer
frame at ``mach_number`` (velocities in units of a_ref, density 1). Each ``iterate`` takes the
current transform, finite-differences the CG position and attitude against the previous step
over ``time_step_nondim``, forms α, β, Mach and the nondimensional rates in body axes, asks the
ANF surrogate for its quasi-steady coefficients, lags them with time constant
``fake_lag_tau`` (0: no lag), and spreads the load on the surface nodes (minimum-norm nodal
forces with exactly that total force and moment about the moment centre). Reported surface
coordinates and forces are in the moved (observer) frame, as FUN3D's moved grid.

The restart file ``<project_rootname>.flow`` (JSON) holds the step, the lagged coefficients and
the previous transform; it is written every ``restart_write_freq`` steps and at ``post``, by
rank 0 (one file for all ranks; each rank computes the same flow state here).

On a communicator of size N, rank r owns the surface nodes ``r::N`` (its partition): the
extract calls return those only.
"""

import json
import math
import os
import re

import numpy as np

from ._state import CALLS, FAULTS, OVERRIDE, STATE

_ASSIGN = re.compile(r"([A-Za-z_]\w*)\s*=\s*('[^']*'|[^\s,/!]+)")
R_FB = np.diag([-1.0, 1.0, -1.0])


def _namelist(path):
    out = {}
    with open(path) as fh:
        for line in fh:
            for k, v in _ASSIGN.findall(line.split("!")[0]):
                out[k.lower()] = v.strip("'")
    return out


def _mesh(n_x=8, n_theta=10, length=10.0, radius=0.5):
    xs = np.linspace(0.5, length - 0.5, n_x)
    th = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    X, TH = np.meshgrid(xs, th, indexing="ij")
    return np.stack([X.ravel(), radius * np.cos(TH.ravel()), radius * np.sin(TH.ravel())], 1)


class Flow:
    def __init__(self):
        CALLS.append(("Flow", None))
        self.options = {}
        self.T = None
        self.T_prev = None
        self.step = 0
        self.C_lag = None

    def initialize_project(self, comm=None):
        CALLS.append(("initialize_project", comm))
        self.rank, self.size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
        self.nml = _namelist("fun3d.nml")
        self.cwd = os.getcwd()

    def setOptions(self, kwargs=None):  # noqa: N802 (FUN3D's name)
        CALLS.append(("setOptions", dict(kwargs or {})))
        self.options.update(kwargs or {})

    def initialize_data(self):
        CALLS.append(("initialize_data", None))
        g = lambda k, d: float(self.nml.get(k, d))  # noqa: E731
        self.mach = g("mach_number", 2.0)
        self.dt = g("time_step_nondim", 1.0)
        self.tau = g("fake_lag_tau", 0.0)
        self.S, self.L = g("area_reference", 1.0), g("x_moment_length", 1.0)
        self.cg = np.array([g("x_moment_center", 0.0), g("y_moment_center", 0.0),
                            g("z_moment_center", 0.0)])

    def initialize_grid(self):
        CALLS.append(("initialize_grid", None))
        self.nodes_F = np.asarray(OVERRIDE.get("nodes_F", _mesh()), float)
        self.mine = slice(self.rank, None, self.size)  # this rank's partition

    def initialize_solution(self):
        CALLS.append(("initialize_solution", None))
        STATE["n_start"] += 1
        if FAULTS.get("initialize_solution") == STATE["n_start"] and \
                FAULTS.get("rank", self.rank) == self.rank:
            raise RuntimeError(f"fake FUN3D: cannot read the grid at start {STATE['n_start']}")
        if self.options.get("restart_read", "off") == "on":
            with open(os.path.join(self.cwd, self.nml["project_rootname"] + ".flow")) as fh:
                s = json.load(fh)
            self.step, self.C_lag = s["step"], np.asarray(s["C_lag"])
            self.T_prev = np.asarray(s["T_prev"])

    def input_rigid_transform(self, T, body=1):
        T = np.array(T, dtype=float)
        CALLS.append(("input_rigid_transform", (T.copy(), body)))
        if T.shape != (4, 4):
            raise ValueError(f"fake FUN3D: transform must be 4x4, got {T.shape}")
        self.T = T

    # -- one physical step ----------------------------------------------------------------
    def iterate(self):
        CALLS.append(("iterate", self.step + 1))
        STATE["n_iterate"] += 1
        if FAULTS.get("iterate") == STATE["n_iterate"] and FAULTS.get("rank", self.rank) == \
                self.rank:
            raise RuntimeError(f"fake FUN3D: the linear solver diverged at iterate call "
                               f"{STATE['n_iterate']}")
        T = self.T if self.T is not None else np.eye(4)
        T_prev = self.T_prev if self.T_prev is not None else T
        R, R0 = T[:3, :3], T_prev[:3, :3]
        cg_O, cg0_O = R @ self.cg + T[:3, 3], R0 @ self.cg + T_prev[:3, 3]
        v_cg = (cg_O - cg0_O) / self.dt
        Rrel = R0.T @ R
        w_F = 0.5 * np.array([Rrel[2, 1] - Rrel[1, 2], Rrel[0, 2] - Rrel[2, 0],
                              Rrel[1, 0] - Rrel[0, 1]]) / self.dt
        # the body's velocity relative to the air, body axes (the air moves at +M along x_O)
        u_B = R_FB @ (R.T @ (v_cg - np.array([self.mach, 0.0, 0.0])))
        V = float(np.linalg.norm(u_B))
        w_B = R_FB @ w_F
        from oracles.interface import FlightCondition
        from oracles.surrogates import anf

        fc = FlightCondition(mach=V, alpha=math.atan2(u_B[2], u_B[0]), beta=math.asin(u_B[1] / V),
                             alpha_t=math.acos(u_B[0] / V), Q=0.5 * V * V, rho=1.0, a=1.0, V=V,
                             Re=1e6, p_hat=w_B[0] * self.L / (2 * V),
                             q_hat=w_B[1] * self.L / (2 * V), r_hat=w_B[2] * self.L / (2 * V))
        C_qs, _ = anf.coefficients(fc, anf.default_params(), xp=np)
        C_qs = np.asarray(C_qs, float)
        if self.C_lag is None or self.tau <= 0.0:
            self.C_lag = C_qs
        else:
            self.C_lag = C_qs + (self.C_lag - C_qs) * math.exp(-self.dt / self.tau)
        self.Q = 0.5 * V * V
        self.T_prev = T
        self.step += 1
        freq = int(self.options.get("restart_write_freq", 0))
        if freq and self.step % freq == 0:
            self._write_restart()

    def _write_restart(self):
        if self.rank != 0:
            return
        with open(os.path.join(self.cwd, self.nml["project_rootname"] + ".flow"), "w") as fh:
            json.dump({"step": self.step, "C_lag": [float(c) for c in self.C_lag],
                       "T_prev": self.T_prev.tolist()}, fh)

    # -- loads --------------------------------------------------------------------------------
    def _loads_F(self):
        if "forces_F" in OVERRIDE:
            return self.nodes_F, np.asarray(OVERRIDE["forces_F"], float)
        C, Q, S, L = self.C_lag, self.Q, self.S, self.L
        F_F = R_FB @ (Q * S * np.array([-C[0], C[1], -C[2]]))
        M_F = R_FB @ (Q * S * L * C[3:])
        d = self.nodes_F - self.cg
        n = d.shape[0]
        A = np.zeros((6, 3 * n))
        for i in range(n):
            A[:3, 3 * i:3 * i + 3] = np.eye(3)
            dx, dy, dz = d[i]
            A[3:, 3 * i:3 * i + 3] = [[0, -dz, dy], [dz, 0, -dx], [-dy, dx, 0]]
        f = np.linalg.lstsq(A, np.concatenate([F_F, M_F]), rcond=None)[0]
        return self.nodes_F, f.reshape(n, 3)

    def extract_surface_num(self, body=1):
        CALLS.append(("extract_surface_num", body))
        return self.nodes_F[self.mine].shape[0]

    def extract_surface(self, n, body=1):
        CALLS.append(("extract_surface", (n, body)))
        T = self.T if self.T is not None else np.eye(4)
        x_O = self.nodes_F[self.mine] @ T[:3, :3].T + T[:3, 3]
        return x_O[:, 0].copy(), x_O[:, 1].copy(), x_O[:, 2].copy()

    def extract_forces(self, n, body=1):
        CALLS.append(("extract_forces", (n, body)))
        T = self.T if self.T is not None else np.eye(4)
        f_O = self._loads_F()[1][self.mine] @ T[:3, :3].T
        return f_O[:, 0].copy(), f_O[:, 1].copy(), f_O[:, 2].copy()

    def post(self):
        CALLS.append(("post", None))
        if self.C_lag is not None:
            self._write_restart()
