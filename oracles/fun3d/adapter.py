"""Every call into FUN3D's Python API, in one class (docs/design.md section 5; docs/fun3d.md).

FUN3D's manual is not at hand; the names are those that public code driving FUN3D from Python
uses: ``from fun3d.solvers import Flow``, ``from fun3d import interface``; ``Flow()``,
``initialize_project(comm=...)``, ``setOptions(kwargs=...)``, ``initialize_data()``,
``initialize_grid()``, ``initialize_solution()``, ``iterate()`` once per physical time step,
``post()``; ``input_rigid_transform(T, body=i)`` before a step; ``extract_surface_num(body=i)``,
``extract_surface(n, body=i)``, ``extract_forces(n, body=i)``; and for the BC 7011 plenums
``interface.bc_input_total_pressure_ratio(ibc, value)`` /
``interface.bc_input_total_temperature_ratio(ibc, value)``. A site whose build differs edits
this file only.

Two assumptions, isolated here:

* ``setOptions(kwargs=...)`` takes namelist overrides; the adapter uses it for
  ``restart_read`` ('on' to resume from the restart file) and ``restart_write_freq``.
* ``extract_surface`` and ``extract_forces`` return the moved surface: coordinates and nodal
  forces in the observer frame O, in grid units and FUN3D's nondimensional force. The backend
  turns them back to the grid frame F with the transform it applied.

The restart files FUN3D writes are ``<project_rootname>.flow`` in the project directory
(``RESTART_SUFFIXES``), one file for all ranks; checkpoints copy them (on rank 0).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import shutil

import numpy as np

from .communicator import failed_ranks

__all__ = ["Fun3dAdapter", "Fun3dMissingError", "Fun3dApiError", "EXPECTED_API",
           "RESTART_SUFFIXES"]

#: What the adapter calls, by module.
EXPECTED_API = {
    "fun3d.solvers.Flow": ("initialize_project", "setOptions", "initialize_data",
                           "initialize_grid", "initialize_solution", "iterate", "post",
                           "input_rigid_transform", "extract_surface_num", "extract_surface",
                           "extract_forces"),
    "fun3d.interface": ("bc_input_total_pressure_ratio", "bc_input_total_temperature_ratio"),
}
RESTART_SUFFIXES = (".flow",)


class Fun3dMissingError(ImportError):
    """The ``fun3d`` Python module cannot be imported."""


class Fun3dApiError(RuntimeError):
    """The ``fun3d`` module does not offer the calls the adapter needs."""


@contextlib.contextmanager
def _cwd(path):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


class Fun3dAdapter:
    """The only place that calls FUN3D.

    Arguments:
        project_dir: the FUN3D project directory (``fun3d.nml``, ``moving_body.input``, grid).
        project_rootname: FUN3D's ``project_rootname`` (names the restart files).
        comm: an MPI communicator (mpi4py) or ``None`` (the module's default).
        options: extra ``setOptions`` overrides.

    Raises:
        Fun3dMissingError: ``import fun3d`` fails (with what to install or put on PYTHONPATH).
        Fun3dApiError: a name of :data:`EXPECTED_API` is missing (listing all of them).
    """

    def __init__(self, project_dir, project_rootname, *, comm=None, options=None):
        self.project_dir = os.path.abspath(project_dir)
        self.rootname = project_rootname
        self.comm = comm
        self.rank = 0 if comm is None else comm.Get_rank()
        self.options = dict(options or {})
        try:
            solvers = importlib.import_module("fun3d.solvers")
            self.interface = importlib.import_module("fun3d.interface")
        except ImportError as e:
            raise Fun3dMissingError(
                "the FUN3D backend needs FUN3D's Python module 'fun3d' (fun3d.solvers.Flow, "
                "fun3d.interface), built with FUN3D's Python interface and on PYTHONPATH in "
                f"the Python that runs the solver; import failed: {e}") from e
        self.Flow = getattr(solvers, "Flow", None)
        missing = [] if self.Flow is not None else ["fun3d.solvers.Flow"]
        if self.Flow is not None:
            missing += [f"fun3d.solvers.Flow.{n}" for n in EXPECTED_API["fun3d.solvers.Flow"]
                        if not callable(getattr(self.Flow, n, None))]
        missing += [f"fun3d.interface.{n}" for n in EXPECTED_API["fun3d.interface"]
                    if not callable(getattr(self.interface, n, None))]
        if missing:
            raise Fun3dApiError(
                "this fun3d module lacks what the backend calls: " + ", ".join(missing)
                + ". Expected: " + "; ".join(f"{m}: {', '.join(v)}" for m, v in
                                             EXPECTED_API.items())
                + " (edit oracles/fun3d/adapter.py for a build that names them otherwise)")
        self.flow = None

    # -- life cycle --------------------------------------------------------------------
    def start(self, *, restart: bool = False):
        """Create and initialize the solver (from the restart file when ``restart``)."""
        opts = dict(self.options, restart_read="on" if restart else "off")
        with _cwd(self.project_dir):
            flow = self.Flow()
            flow.initialize_project(comm=self.comm)
            flow.setOptions(kwargs=opts)
            flow.initialize_data()
            flow.initialize_grid()
            flow.initialize_solution()
        self.flow = flow

    def stop(self):
        """``post()``: FUN3D finishes (and writes its restart files)."""
        if self.flow is not None:
            with _cwd(self.project_dir):
                self.flow.post()
            self.flow = None

    # -- per substep ---------------------------------------------------------------------
    def set_transform(self, T, body: int):
        """``input_rigid_transform(T, body)``: T (4, 4) grid → O, grid units."""
        self.flow.input_rigid_transform(np.asarray(T, dtype=float), body=body)

    def set_jet(self, ibc: int, PR: float, TR: float):
        """BC 7011 plenum ratios of boundary ``ibc``."""
        self.interface.bc_input_total_pressure_ratio(ibc, float(PR))
        self.interface.bc_input_total_temperature_ratio(ibc, float(TR))

    def advance(self):
        """``iterate()``: one physical time step."""
        with _cwd(self.project_dir):
            self.flow.iterate()

    def surface(self, body: int):
        """Node coordinates and nodal forces of a body's surface, as FUN3D returns them.

        Returns:
            ``(x, f)``: (N, 3) each (moved frame O, grid units; nondimensional force).
        """
        n = int(self.flow.extract_surface_num(body=body))
        x = np.stack([np.asarray(a, float) for a in self.flow.extract_surface(n, body=body)],
                     axis=1)
        f = np.stack([np.asarray(a, float) for a in self.flow.extract_forces(n, body=body)],
                     axis=1)
        return x, f

    # -- restart files ---------------------------------------------------------------------
    def restart_files(self):
        return [os.path.join(self.project_dir, self.rootname + s) for s in RESTART_SUFFIXES]

    def save_restart(self, dst):
        """Copy the solver's current restart files into the folder ``dst`` (rank 0: FUN3D
        writes one restart file for all ranks)."""
        os.makedirs(dst, exist_ok=True)
        for p in self.restart_files() if self.rank == 0 else ():
            if not os.path.exists(p):
                raise FileNotFoundError(
                    f"FUN3D restart file {p} does not exist: the solver writes it every "
                    "restart_write_freq steps (the backend sets 1)")
            shutil.copy2(p, dst)

    def load_restart(self, src):
        """Copy restart files from the folder ``src`` back into the project directory (rank 0;
        the other ranks wait for it, so that none starts reading a half-copied file)."""
        error = None
        try:
            for p in self.restart_files() if self.rank == 0 else ():
                shutil.copy2(os.path.join(src, os.path.basename(p)), p)
        except OSError as e:
            error = e
        # every rank waits here, failed or not (a barrier rank 0 would skip when it failed)
        if failed_ranks(self.comm, error is not None) and error is None:
            raise RuntimeError(f"MPI rank 0 could not copy the restart files back from {src}")
        if error is not None:
            raise error
