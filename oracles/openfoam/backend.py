"""OpenFOAM as a step-keyed oracle: poses in, POST2 coefficients out (docs/openfoam.md).

Per request (step n with k substeps, docs/design.md section 5):

1. before the first step, the **static solution**: the grid is put at the first pose (its
   points written as ``0/polyMesh/points``) and the solver runs with the grid fixed there, in
   chunks of ``static.chunk_steps`` steps, until the six load coefficients change by less than
   ``static.tol`` over a whole chunk (at least ``min_chunks``, at most ``max_chunks``: else
   :class:`~oracles.openfoam.adapter.OpenFoamSolverError`);
2. the k substep transforms (grid → O, grid units = metres) become the rows of the
   ``tabulated6DoFMotion`` table at the OpenFOAM times of the substeps, and the solver runs k
   steps from the latest time directory (one solver run per interval: docs/openfoam.md);
3. the ``forces`` function object's last row (after the last substep, t_n): force and moment
   about O's origin in O axes, moved to the CG (``M_cg = M_0 − r_cg,O × F``) and turned to
   the grid frame F with the last transform; ``C_cfd = [F/(Q_ref S), M/(Q_ref S L)]``,
   moments to B (eq 28), then ``C = C_cfd Q_ref/Q`` (docs/design.md section 4).

Step-keyed as the FUN3D backend: step n is answered once, a repeat of n returns the cached
answer, any other step is an :class:`OpenFoamStepError`. ``save_state``/``load_state`` copy the
latest time directory and the backend's counters (checkpoint and resume).
"""

from __future__ import annotations

import json
import os
import shutil
import time

import numpy as np

from ..fun3d import loads as _loads
from ..fun3d.request import substeps
from ..interface import STATUS_OK, OracleReply
from .adapter import OpenFoamAdapter, OpenFoamSolverError, time_dirs
from .project import check_project

__all__ = ["OpenFoamBackend", "OpenFoamStepError", "write_points"]


class OpenFoamStepError(ValueError):
    """A request for a step other than the one answered last or the next one."""


def write_points(path, pts):
    """An ascii ``polyMesh/points`` file (17 significant digits: read back exactly)."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    rel = os.path.relpath(os.path.dirname(path), os.path.dirname(os.path.dirname(
        os.path.dirname(path))))
    head = ("FoamFile\n{\n    version     2.0;\n    format      ascii;\n"
            f"    class       vectorField;\n    location    \"{rel}\";\n"
            "    object      points;\n}\n\n")
    rows = "\n".join(f"({x:.17g} {y:.17g} {z:.17g})" for x, y, z in np.asarray(pts, float))
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(head + f"{len(pts)}\n(\n{rows}\n)\n")


class OpenFoamBackend:
    """OpenFOAM as a step-keyed oracle object (``evaluate(request) -> OracleReply``).

    Arguments:
        project_dir: an OpenFOAM case set up for it (:func:`~oracles.openfoam.project.
            check_project`: rigid ``solidBody`` motion from ``constant/motion.dat``, a
            ``forces`` function object, ``sixdof.json``).
        adapter: a ready :class:`OpenFoamAdapter` (tests), else built here.
        fresh: remove the time directories of an earlier run (all but ``0``) now.

    Raises:
        OpenFoamConfigError: the case is not set up for it; OpenFoamMissingError: no OpenFOAM.
    """

    stateless = False

    def __init__(self, project_dir, *, adapter=None, fresh=True):
        self.project_dir = os.path.abspath(str(project_dir))
        self.ref = check_project(self.project_dir)
        self.dt = self.ref["deltaT"]
        self.r_cg = np.asarray(self.ref["r_cg_grid_m"], float)
        self.S, self.L, self.q_ref = self.ref["S_m2"], self.ref["L_m"], self.ref["q_ref_Pa"]
        self.adapter = adapter or OpenFoamAdapter(self.project_dir, self.ref["solver"],
                                                  function_object=self.ref["function_object"])
        if fresh:
            self.adapter.prune(keep=())
            shutil.rmtree(os.path.join(self.project_dir, "0", "polyMesh"), ignore_errors=True)
            shutil.rmtree(os.path.join(self.project_dir, "postProcessing"), ignore_errors=True)
        self.adapter.ensure_mesh()
        self.n_static = None  # solver steps of the static solution (None: not yet)
        self.static_report = None
        self.n_sub = 0  # coupled substeps done after it
        self.last_T = None
        self.last_step, self.last_reply, self.last_t_nd = -1, None, None
        self.last_rows = None  # the function object's rows of the last interval
        self.broken = None

    # -- times ------------------------------------------------------------------------------
    def time_of(self, n_sub) -> float:
        """The OpenFOAM time after ``n_sub`` coupled substeps (integer arithmetic: the same
        float every time it is asked)."""
        return (self.n_static + n_sub) * self.dt

    # -- the static solution ------------------------------------------------------------------
    def start(self, T0):
        """The static solution at the pose ``T0`` (grid → O), gated by force convergence."""
        T0 = np.asarray(T0, float)
        a = self.adapter
        R, t = T0[:3, :3], T0[:3, 3]
        write_points(os.path.join(self.project_dir, "0", "polyMesh", "points"),
                     a.points0() @ R.T + t)
        st = self.ref["static"]
        chunk, done, spread = st["chunk_steps"], 0, np.inf
        for c in range(st["max_chunks"]):
            end = (done + chunk) * self.dt
            a.write_motion([-1.0, 0.0, end + self.dt, end + 2 * self.dt], [T0] * 4)
            a.set_control(end_time=end, delta_t=self.dt, write_steps=chunk)
            _, F, M = a.advance()
            done += chunk
            Cw = np.concatenate([F / (self.q_ref * self.S), M / (self.q_ref * self.S * self.L)],
                                axis=1)
            spread = float(np.max(Cw.max(axis=0) - Cw.min(axis=0)))
            a.prune(keep=(a.latest_time()[1],))
            if c + 1 >= st["min_chunks"] and spread < st["tol"]:
                break
        else:
            raise OpenFoamSolverError(
                f"the static solution did not converge in {done} steps: the load coefficients "
                f"still change by {spread:.3g} over the last {chunk} steps (static.tol = "
                f"{st['tol']:g} in sixdof.json; raise max_chunks or tol)")
        self.n_static, self.n_sub, self.last_T = done, 0, T0
        self.static_report = {"steps": done, "spread": spread, "tol": st["tol"]}

    # -- the oracle ---------------------------------------------------------------------------
    def evaluate(self, request) -> OracleReply:
        n = int(request.step)
        if n == self.last_step and self.last_reply is not None:
            return self.last_reply
        if self.broken is not None:
            raise OpenFoamSolverError(f"{self.broken}; restore a checkpoint before asking again")
        if n != self.last_step + 1:
            raise OpenFoamStepError(
                f"OpenFOAM backend: asked for step {n}, but the flow is at step "
                f"{self.last_step}: it answers step {self.last_step} again (cached) or step "
                f"{self.last_step + 1} next; any other step needs a restore")
        w0 = time.perf_counter()
        sub = substeps(request)
        self._check_time_step(sub)
        try:
            if self.n_static is None:
                self.start(sub.T_nd[0])
            rows = self._interval(sub.T_nd)
        except Exception as e:
            self.broken = f"OpenFOAM failed at step {n}: {type(e).__name__}: {e}"
            raise OpenFoamSolverError(self.broken) from e
        C = self.coefficients(rows["F_O"][-1], rows["M_O"][-1], sub.T_nd[-1], request.fc.Q)
        # wall times: the solver program, and the rest of this call (motion table, control
        # file, reading the function object's files, pruning: the coupling's file I/O)
        total = time.perf_counter() - w0
        reply = OracleReply(C=C, status=STATUS_OK,
                            diagnostics={"substeps": sub.k, "t_openfoam": rows["t"][-1],
                                         "wall_solver_s": rows["wall"],
                                         "wall_backend_s": total})
        self.last_step, self.last_reply, self.last_rows = n, reply, rows
        self.last_t_nd = None if sub.t_nd is None else float(sub.t_nd[-1])
        return reply

    def _interval(self, T_nd):
        a, k = self.adapter, len(T_nd)
        t0, t_end = self.time_of(self.n_sub), self.time_of(self.n_sub + k)
        times = [self.time_of(self.n_sub - 1), t0] + \
            [self.time_of(self.n_sub + j + 1) for j in range(k)] + \
            [self.time_of(self.n_sub + k + 1)]
        a.write_motion(times, [self.last_T, self.last_T, *T_nd, T_nd[-1]])
        a.set_control(end_time=t_end, delta_t=self.dt, write_steps=k)
        w = time.perf_counter()
        t, F, M = a.advance()
        wall = time.perf_counter() - w
        if t.size != k or abs(t[-1] - t_end) > 1e-6 * self.dt:
            raise OpenFoamSolverError(f"the solver ran to t = {t[-1]!r} in {t.size} steps; "
                                      f"asked for {k} steps to {t_end!r}")
        a.prune(keep=(a.latest_time()[1],))
        self.n_sub += k
        self.last_T = np.asarray(T_nd[-1], float)
        return {"t": t, "F_O": F, "M_O": M, "wall": wall}

    def _check_time_step(self, sub):
        """The substeps must be deltaT apart (nondimensional: deltaT a_ref, grid units = m)."""
        if sub.t_nd is None or self.last_t_nd is None:
            return
        d = np.diff(np.concatenate([[self.last_t_nd], sub.t_nd]))
        want = self.dt * self.ref["a_ref_m_s"]
        if np.max(np.abs(d - want)) > 1e-6 * want:
            raise ValueError(
                f"the substeps are {d.min() / self.ref['a_ref_m_s']:.6g}.."
                f"{d.max() / self.ref['a_ref_m_s']:.6g} s apart, but the OpenFOAM case's "
                f"deltaT is {self.dt:.6g} s: make the case's dt_s / k equal to it")

    def loads_grid(self, F_O, M_O, T):
        """Force and moment about the CG in grid axes from the function object's O-axis force
        and moment about O's origin, for the grid transform ``T``."""
        T = np.asarray(T, float)
        R, t = T[:3, :3], T[:3, 3]
        r_cg_O = R @ self.r_cg + t
        M_cg_O = np.asarray(M_O, float) - np.cross(r_cg_O, F_O)
        return R.T @ np.asarray(F_O, float), R.T @ M_cg_O

    def coefficients(self, F_O, M_O, T, Q) -> np.ndarray:
        """POST2 coefficients about the CG on the current dynamic pressure ``Q`` [Pa]."""
        F_F, M_F = self.loads_grid(F_O, M_O, T)
        C_cfd = _loads.coefficients_B(F_F, M_F, self.q_ref, self.S, self.L)
        return C_cfd * (self.q_ref / float(Q))

    # -- checkpoints -------------------------------------------------------------------------
    def save_state(self, d) -> None:
        """Copy the latest time directory and the counters into the folder ``d``."""
        if self.broken is not None:
            raise OpenFoamSolverError(f"checkpoint refused: {self.broken}")
        if self.last_reply is None:
            raise OpenFoamStepError("nothing to checkpoint: the OpenFOAM backend has answered "
                                    "no step yet")
        os.makedirs(d, exist_ok=True)
        _, name = self.adapter.latest_time()
        self.adapter.save_time(name, d)
        state = {"step": self.last_step, "C": [float(c) for c in self.last_reply.C],
                 "t_nd": self.last_t_nd, "n_static": self.n_static, "n_sub": self.n_sub,
                 "time_name": name, "last_T": self.last_T.tolist(),
                 "static_report": self.static_report}
        with open(os.path.join(d, "openfoam_state.json"), "w", encoding="utf-8") as fh:
            json.dump(state, fh)
            fh.flush()
            os.fsync(fh.fileno())

    def load_state(self, d) -> None:
        """Make the case continue from the state saved in ``d``; the next request is the
        saved step + 1."""
        try:
            with open(os.path.join(d, "openfoam_state.json"), encoding="utf-8") as fh:
                s = json.load(fh)
        except FileNotFoundError:
            raise OpenFoamStepError(f"{d} holds no OpenFOAM checkpoint "
                                    "(no openfoam_state.json)") from None
        if not any(name == s["time_name"] for _, name in time_dirs(d)):
            raise OpenFoamStepError(f"{d} lacks the time directory {s['time_name']}")
        self.adapter.restore_time(d, s["time_name"])
        self.last_step, self.last_t_nd = int(s["step"]), s["t_nd"]
        self.n_static, self.n_sub = int(s["n_static"]), int(s["n_sub"])
        self.last_T = np.asarray(s["last_T"], float)
        self.static_report = s.get("static_report")
        self.last_reply = OracleReply(C=np.asarray(s["C"], float), status=STATUS_OK,
                                      diagnostics={"restored": True})
        self.broken = None

    def close(self) -> None:
        """Nothing runs between requests (one solver run per interval)."""
