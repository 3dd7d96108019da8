"""The FUN3D oracle: poses and jet ratios in, POST2 coefficients out, once per step (docs/fun3d.md).

Per request (step n, docs/design.md section 5):

1. for each of the k substeps: ``input_rigid_transform`` with that substep's grid → O
   transform (grid units, ``[[R_OF, r_g,O*], [0, 1]]``), the BC 7011 plenum ratios ``PR_i``,
   ``TR_i`` on each jet's boundary, then one physical step (``iterate``);
2. the surface's nodal forces, turned back from the moved frame O to the grid frame F with the
   last transform, integrated about the CG in F axes (``oracles/fun3d/loads.py``);
3. the coefficients on the CFD's reference ``C_cfd = [F/(q S), M/(q S L)]`` with
   ``q = ½ M_ref²`` (FUN3D's nondimensional force), moments to B (eq 28), and expressed on the
   current dynamic pressure: ``C = C_cfd Q_ref / Q`` (docs/design.md section 4).

Step-keyed: step n is answered once; the same n again returns the cached answer (JAX may
re-run a callback); any other step is a :class:`Fun3dStepError`, never a second advance.
After each answered step the solver's restart files and the answer are saved under
``<project>/checkpoints/step_<n>/`` (every ``checkpoint_every`` steps); a solver error raises
:class:`Fun3dSolverError` naming the step, the substep and the last checkpoint, and
:meth:`Fun3dBackend.restore` restarts the solver from there.
"""

from __future__ import annotations

import json
import os
import re
import shutil

import numpy as np

from ..interface import STATUS_OK, OracleReply
from . import loads as _loads
from .adapter import Fun3dAdapter
from .communicator import failed_ranks, sum_over_ranks
from .request import substeps

__all__ = ["Fun3dBackend", "Fun3dConfigError", "Fun3dSolverError", "Fun3dPeerError",
           "Fun3dStepError",
           "read_namelist", "check_moving_body", "check_project"]


class Fun3dConfigError(ValueError):
    """The project directory does not set FUN3D up for this backend."""


class Fun3dSolverError(RuntimeError):
    """FUN3D failed while advancing a step."""


class Fun3dPeerError(Fun3dSolverError):
    """FUN3D failed on another MPI rank in this step (that rank's error is the one to read)."""


class Fun3dStepError(ValueError):
    """A request for a step other than the one answered last or the next one."""


_ASSIGN = re.compile(r"([A-Za-z_]\w*(?:\(\s*\d+\s*\))?)\s*=\s*('[^']*'|\"[^\"]*\"|[^\s,/!]+)")


def read_namelist(path) -> dict:
    """Assignments of a Fortran namelist file, names lower-cased (``motion_driver(1)``).

    Enough for FUN3D's ``fun3d.nml`` and ``moving_body.input``: scalars and indexed scalars;
    strings lose their quotes; comments (``!``) are dropped. Nothing is evaluated.
    """
    out = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.split("!", 1)[0]
            for name, val in _ASSIGN.findall(line):
                name = re.sub(r"\s+", "", name).lower()
                val = val.strip()
                if val[:1] in "'\"":
                    val = val[1:-1]
                out[name] = val
    return out


def check_moving_body(project_dir, body: int = 1) -> None:
    """Check that ``moving_body.input`` asks for external rigid motion of ``body``.

    Raises:
        Fun3dConfigError: the file is missing or sets ``motion_driver(i)``/``mesh_movement(i)``
            otherwise, naming the value found and the one needed.
    """
    path = os.path.join(project_dir, "moving_body.input")
    need = {f"motion_driver({body})": "funtofem", f"mesh_movement({body})": "rigid"}
    want = ", ".join(f"{k} = '{v}'" for k, v in need.items())
    if not os.path.exists(path):
        raise Fun3dConfigError(f"no moving_body.input in {project_dir}: external rigid motion "
                               f"needs one with {want}")
    nml = read_namelist(path)
    for k, v in need.items():
        got = nml.get(k)
        if got is None:
            raise Fun3dConfigError(f"{path} does not set {k}; external rigid motion needs {want}")
        if got.lower() != v:
            raise Fun3dConfigError(f"{path}: {k} = '{got}', but external rigid motion needs "
                                   f"'{v}' ({want})")


def check_project(project_dir, namelist="fun3d.nml", body: int = 1) -> dict:
    """Check a FUN3D project directory for this backend; its namelist's assignments.

    Raises:
        Fun3dConfigError: no such directory, no namelist or no ``project_rootname`` in it, or
            ``moving_body.input`` not asking for external rigid motion of ``body``.
    """
    if not os.path.isdir(project_dir):
        raise Fun3dConfigError(f"FUN3D project directory {project_dir} does not exist (it "
                               "holds fun3d.nml, moving_body.input and the grid)")
    nml_path = os.path.join(project_dir, namelist)
    if not os.path.exists(nml_path):
        raise Fun3dConfigError(f"no {namelist} in {project_dir} (FUN3D's namelist)")
    nml = read_namelist(nml_path)
    check_moving_body(project_dir, body)
    if not nml.get("project_rootname"):
        raise Fun3dConfigError(f"{nml_path} sets no project_rootname")
    return nml


class Fun3dBackend:
    """FUN3D as a step-keyed oracle object (``evaluate(request) -> OracleReply``).

    Arguments:
        project_dir: FUN3D project directory with ``fun3d.nml`` (namelist, its
            ``project_rootname`` and ``mach_number``) and ``moving_body.input``.
        r_cg_grid: (3,) the CG in grid coordinates, grid units.
        S_grid, L_grid: reference area and length in grid units.
        q_ref_Pa: the dimensional dynamic pressure of the CFD's freestream, ``Q_ref``
            (``½ ρ_ref (M_ref a_ref)²``).
        body: FUN3D's moving-body index.
        jet_bc: the BC 7011 boundary index of each jet, in the order of the request's ratios.
        mach_ref: the CFD's reference Mach number (default: ``mach_number`` of fun3d.nml).
        namelist: namelist file name.
        checkpoint_every: save restart files every N answered steps (0: never automatically).
        comm: an MPI communicator or ``None``. On several ranks each rank's FUN3D returns its
            own partition's surface nodes; the force and moment are summed over the ranks.
        adapter: a ready :class:`~oracles.fun3d.adapter.Fun3dAdapter` (tests), else built here.
        start: start the solver now (default); ``False``: at the first step, or from the
            restart files at :meth:`load_state`.

    Raises:
        Fun3dConfigError: missing files, wrong motion settings, or a bad argument.
        Fun3dMissingError, Fun3dApiError: from the adapter.
    """

    stateless = False

    def __init__(self, project_dir, *, r_cg_grid, S_grid, L_grid, q_ref_Pa, body=1, jet_bc=(),
                 mach_ref=None, namelist="fun3d.nml", checkpoint_every=1, comm=None,
                 adapter=None, start=True):
        self.project_dir = os.path.abspath(project_dir)
        nml = check_project(self.project_dir, namelist, body)
        nml_path = os.path.join(self.project_dir, namelist)
        root = nml["project_rootname"]
        if mach_ref is None:
            if "mach_number" not in nml:
                raise Fun3dConfigError(f"{nml_path} sets no mach_number; pass mach_ref")
            mach_ref = float(nml["mach_number"])
        self.r_cg_grid = np.asarray(r_cg_grid, dtype=float).reshape(3)
        for name, v in (("S_grid", S_grid), ("L_grid", L_grid), ("q_ref_Pa", q_ref_Pa),
                        ("mach_ref", mach_ref)):
            if not (np.isfinite(v) and v > 0):
                raise Fun3dConfigError(f"{name} must be finite and > 0, got {v!r}")
        self.S, self.L, self.q_ref, self.mach_ref = float(S_grid), float(L_grid), float(q_ref_Pa), \
            float(mach_ref)
        self.body, self.jet_bc = int(body), tuple(int(b) for b in jet_bc)
        self.dt_fs_nd = float(nml["time_step_nondim"]) if "time_step_nondim" in nml else None
        self.last_t_nd = None
        self.checkpoint_every = int(checkpoint_every)
        self.comm = comm
        self.rank = 0 if comm is None else comm.Get_rank()
        self.adapter = adapter or Fun3dAdapter(self.project_dir, root, comm=comm,
                                               options={"restart_write_freq": 1})
        # start=False defers the solver's start to the first step (a restore starts it from
        # the restart file instead: no static solution computed only to be replaced)
        if start:
            self.adapter.start(restart=False)
        self.last_step = -1
        self.last_reply = None
        self.last_checkpoint = None
        self.broken = None
        self.broken_by_peer = False  # broken because another MPI rank failed

    # -- the oracle ------------------------------------------------------------------------
    def evaluate(self, request) -> OracleReply:
        n = int(request.step)
        if n == self.last_step and self.last_reply is not None:
            return self.last_reply
        if self.broken is not None:
            raise (Fun3dPeerError if self.broken_by_peer else Fun3dSolverError)(
                f"{self.broken}; restore a checkpoint before asking again")
        if n != self.last_step + 1:
            raise Fun3dStepError(
                f"FUN3D backend: asked for step {n}, but the flow is at step {self.last_step}: "
                f"it answers step {self.last_step} again (cached) or step {self.last_step + 1} "
                "next; any other step needs restore()")
        sub = substeps(request)
        failure = None
        if self.adapter.flow is None:
            try:
                self.adapter.start(restart=False)
            except Exception as e:  # noqa: BLE001
                if self.comm is None:  # one process: the next request starts it again
                    raise
                # several ranks: all must reach the agreement below, and all end up broken
                failure = (f"FUN3D failed to start at step {n}: {type(e).__name__}: {e}", e)
        if sub.PR.shape[1] != len(self.jet_bc):
            raise ValueError(f"the request has {sub.PR.shape[1]} jets, the backend was given "
                             f"{len(self.jet_bc)} jet boundaries (jet_bc={self.jet_bc})")
        self._check_time_step(sub)
        for j in range(sub.k if failure is None else 0):
            try:
                self.adapter.set_transform(sub.T_nd[j], self.body)
                for i, ibc in enumerate(self.jet_bc):
                    self.adapter.set_jet(ibc, sub.PR[j, i], sub.TR[j, i])
                self.adapter.advance()
            except Exception as e:  # the solver's own error, with where it happened
                failure = (f"FUN3D failed at step {n}, substep {j + 1} of {sub.k}: "
                           f"{type(e).__name__}: {e}", e)
                break
        if failure is None:
            try:
                FM = self.loads(sub.T_nd[-1])
            except Exception as e:  # noqa: BLE001
                failure = (f"FUN3D failed at step {n}, reading the surface loads: "
                           f"{type(e).__name__}: {e}", e)
        # every rank gets here, failed or not, before the loads' sum (a collective call that
        # a failed rank would otherwise skip, leaving the others waiting in it)
        peers = failed_ranks(self.comm, failure is not None)
        if failure is not None:
            self._fail(*failure)
        if peers:
            self._fail(f"FUN3D failed at step {n} on MPI rank {peers[0]} of "
                       f"{self.comm.Get_size()}", None, peer=True)
        C = self.coefficients_of(sum_over_ranks(self.comm, FM), request.fc.Q)
        reply = OracleReply(C=C, status=STATUS_OK, diagnostics={"substeps": sub.k})
        self.last_step, self.last_reply = n, reply
        self.last_t_nd = None if sub.t_nd is None else float(sub.t_nd[-1])
        if self.checkpoint_every and n % self.checkpoint_every == 0:
            self.checkpoint(n)
        return reply

    def _check_time_step(self, sub):
        """The substep spacing the JAX side sends must be the namelist's time step."""
        if self.dt_fs_nd is None or sub.t_nd is None or self.last_t_nd is None:
            return
        d = np.diff(np.concatenate([[self.last_t_nd], sub.t_nd]))
        if np.max(np.abs(d - self.dt_fs_nd)) > 1e-6 * self.dt_fs_nd:
            raise ValueError(
                f"the substeps are {d.min():.6g}..{d.max():.6g} apart in nondimensional time, "
                f"but fun3d.nml sets time_step_nondim = {self.dt_fs_nd:.6g}: make Δt/k "
                "a_ref L_grid/L_ref equal to it")

    def _fail(self, where, error, *, peer=False):
        self.broken, self.broken_by_peer = where, peer
        hint = ("no checkpoint yet: restart the run" if self.last_checkpoint is None
                else f"the last checkpoint is step {self.last_checkpoint}: "
                     f"restore({self.last_checkpoint}) and ask for step "
                     f"{self.last_checkpoint + 1}")
        raise (Fun3dPeerError if peer else Fun3dSolverError)(f"{where}; {hint}") from error

    def loads(self, T_last) -> np.ndarray:
        """``[F, M]`` (6,) of this rank's surface nodes: grid axes, about the CG."""
        x_O, f_O = self.adapter.surface(self.body)
        x_F, f_F = _loads.to_grid_frame(np.asarray(T_last, float), x_O, f_O)
        return np.concatenate(_loads.integrate(x_F, f_F, self.r_cg_grid))

    def coefficients_of(self, FM, Q) -> np.ndarray:
        """POST2 coefficients of the loads ``[F, M]`` on the current dynamic pressure ``Q``."""
        C_cfd = _loads.coefficients_B(FM[:3], FM[3:], 0.5 * self.mach_ref**2, self.S, self.L)
        return C_cfd * (self.q_ref / float(Q))

    def coefficients(self, T_last, Q) -> np.ndarray:
        """POST2 coefficients about the CG on the current dynamic pressure ``Q`` [Pa]. On
        several ranks each rank integrates its own nodes and the six numbers are summed (not
        the nodes gathered): every rank holds the same total, hence the same answer."""
        return self.coefficients_of(sum_over_ranks(self.comm, self.loads(T_last)), Q)

    # -- checkpoints -------------------------------------------------------------------------
    def _dir(self, step):
        return os.path.join(self.project_dir, "checkpoints", f"step_{int(step)}")

    def checkpoint(self, step=None) -> str:
        """Save the solver's restart files and the answer of ``step`` (default: the last)."""
        step = self.last_step if step is None else int(step)
        if step != self.last_step:
            raise Fun3dStepError(f"checkpoint({step}): the flow is at step {self.last_step}")
        d = self._dir(step)
        self.save_state(d)
        prev, self.last_checkpoint = self.last_checkpoint, step
        if prev is not None and prev != step:
            shutil.rmtree(self._dir(prev), ignore_errors=True)  # keep the newest only
        return d

    def save_state(self, d) -> None:
        """Copy the solver's restart files and the last answer into the folder ``d``.

        Raises:
            Fun3dStepError: no step answered yet (nothing to save); Fun3dSolverError: the
                solver failed in a step (its restart files are from inside that step).
        """
        if self.broken is not None:
            raise Fun3dSolverError(f"checkpoint refused: {self.broken}, so its restart files "
                                   "are from inside that step; restore a checkpoint first")
        if self.last_reply is None:
            raise Fun3dStepError("nothing to checkpoint: the FUN3D backend has answered no "
                                 "step yet")
        self.adapter.save_restart(d)
        if self.rank != 0:  # the same answer on every rank: rank 0 writes it
            return
        with open(os.path.join(d, "reply.json"), "w", encoding="utf-8") as fh:
            json.dump({"step": self.last_step, "C": [float(c) for c in self.last_reply.C],
                       "t_nd": self.last_t_nd}, fh)
            fh.flush()
            os.fsync(fh.fileno())

    def restore(self, step) -> None:
        """Restart the solver from the checkpoint of ``step``; the next request is step + 1.

        Raises:
            Fun3dStepError: no checkpoint for ``step``.
        """
        d = self._dir(step)
        if not os.path.isdir(d):
            raise Fun3dStepError(f"no checkpoint for step {step} under {d} "
                                 f"(the last one is {self.last_checkpoint})")
        self.load_state(d)

    def load_state(self, d) -> None:
        """Restart the solver from the restart files and answer saved in the folder ``d``
        (:meth:`save_state`); the next request is the saved step + 1.

        Raises:
            Fun3dStepError: ``d`` holds no saved answer.
        """
        try:
            with open(os.path.join(d, "reply.json"), encoding="utf-8") as fh:
                saved = json.load(fh)
        except FileNotFoundError:
            raise Fun3dStepError(f"{d} holds no FUN3D checkpoint (no reply.json)") from None
        try:
            self.adapter.stop()
        except Exception:  # a crashed solver may not finish cleanly; the restart replaces it
            self.adapter.flow = None
        try:
            self.adapter.load_restart(d)
            self.adapter.start(restart=True)
        except Exception as e:  # no solver, or a half-started one: no step before a restore
            self.broken = f"restore from {d} failed: {type(e).__name__}: {e}"
            self.broken_by_peer = False
            raise
        self.last_step = int(saved["step"])
        self.last_t_nd = saved.get("t_nd")
        self.last_reply = OracleReply(C=np.asarray(saved["C"], float), status=STATUS_OK,
                                      diagnostics={"restored": True})
        self.broken = None

    def close(self) -> None:
        """``post()``."""
        self.adapter.stop()
