"""FUN3D as a served backend: ``sixdof serve --oracle fun3d --project DIR`` (docs/fun3d.md).

The socket server (``oracles/wire/server/``) makes one backend object per session and calls
``init(config)``, ``evaluate(request)``, ``checkpoint(path)``, ``restore(path)`` and ``close()``
(``oracles/wire/backends.py``). :class:`ServedFun3d` maps them onto
:class:`~oracles.fun3d.backend.Fun3dBackend`:

* construction (at server start, and once per session) checks the project directory and that
  the ``fun3d`` module offers the API, so a bad setup fails before the server listens;
* ``init(config)`` takes the reference quantities (:data:`REFERENCE_KEYS`) from the server's
  ``--set KEY=VALUE`` options and/or the client's init config, validates them, and builds the
  backend; the solver starts at the first step, or from the restart files at ``restore``;
* ``checkpoint(path)`` copies the solver's restart files and the last answer into the server's
  checkpoint directory, ``restore(path)`` copies them back and restarts the solver from them:
  a server process that died is restarted and resumed from there;
* under ``mpiexec -n N`` every rank holds one, with its communicator (``comm``): rank 0's
  server broadcasts each call and the others make it too (``oracles/fun3d/mpi.py``).

numpy + standard library only (it runs in the solver's Python).
"""

from __future__ import annotations

import math
import os

from .adapter import Fun3dAdapter
from .backend import Fun3dBackend, Fun3dConfigError, Fun3dSolverError, check_project

__all__ = ["ServedFun3d", "REFERENCE_KEYS", "OPTIONAL_KEYS", "validate_reference"]

#: Needed by the backend, from ``--set`` or the client's init config (grid units, Pa).
REFERENCE_KEYS = ("r_cg_grid", "S_grid", "L_grid", "q_ref_Pa")
#: Optional, with their defaults: BC 7011 boundary per jet, moving-body index, reference Mach
#: number (default: ``mach_number`` of the namelist).
OPTIONAL_KEYS = {"jet_bc": (), "body": 1, "mach_ref": None}
_ACCEPTED = REFERENCE_KEYS + tuple(OPTIONAL_KEYS)


def _number(where, key, v, *, positive=True):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or \
            (positive and not v > 0):
        raise Fun3dConfigError(f"{where}: {key} must be a finite number{' > 0' if positive else ''}"
                               f", got {v!r}")
    return float(v)


def _int(where, key, v, *, low):
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise Fun3dConfigError(f"{where}: {key} must be an integer >= {low}, got {v!r}")
    return int(v)


def validate_reference(values: dict, where: str) -> dict:
    """Check reference quantities (a subset of :data:`REFERENCE_KEYS` + :data:`OPTIONAL_KEYS`).

    Arguments:
        values: key → value as decoded from JSON (numbers, lists).
        where: who gave them, for the messages (``"--set"``, ``"the client's init config"``).

    Returns:
        The values normalized (floats, a list of 3 floats, a tuple of ints).

    Raises:
        Fun3dConfigError: an unknown key or a value of the wrong type, shape or sign, naming it
            and what is accepted.
    """
    out = {}
    for key, v in values.items():
        if key not in _ACCEPTED:
            raise Fun3dConfigError(f"{where}: unknown FUN3D backend option {key!r}; accepted: "
                                   f"{', '.join(_ACCEPTED)} (and namelist, on the server only)")
        if key == "r_cg_grid":
            if not isinstance(v, (list, tuple)) or len(v) != 3:
                raise Fun3dConfigError(f"{where}: r_cg_grid must be a list of 3 numbers (the CG "
                                       f"in grid coordinates, grid units), got {v!r}")
            out[key] = [_number(where, "r_cg_grid[]", c, positive=False) for c in v]
        elif key == "jet_bc":
            if not isinstance(v, (list, tuple)):
                raise Fun3dConfigError(f"{where}: jet_bc must be a list of boundary indices (one "
                                       f"BC 7011 boundary per jet), got {v!r}")
            bc = tuple(_int(where, "jet_bc[]", b, low=1) for b in v)
            if len(set(bc)) != len(bc):
                raise Fun3dConfigError(f"{where}: jet_bc repeats a boundary: {list(bc)}")
            out[key] = bc
        elif key == "body":
            out[key] = _int(where, key, v, low=1)
        elif key == "mach_ref" and v is None:
            out[key] = None
        else:
            out[key] = _number(where, key, v)
    return out


class ServedFun3d:
    """One session's FUN3D backend behind the socket server.

    Arguments:
        project_dir: the FUN3D project directory (``fun3d.nml``, ``moving_body.input``, grid).
        namelist: the namelist's file name in it (server side only: a client names no files).
        comm: the MPI communicator FUN3D runs on (this rank's, under ``mpiexec -n N``:
            ``oracles/fun3d/mpi.py``), or ``None``.
        options: reference quantities fixed on the server (``--set``), see
            :func:`validate_reference`; the client's init config supplies the others.

    Raises:
        Fun3dConfigError: a bad project directory or option; Fun3dMissingError, Fun3dApiError:
            the ``fun3d`` module is missing or lacks a call (from the adapter).
    """

    stateless = False

    def __init__(self, project_dir, *, namelist="fun3d.nml", comm=None, **options):
        self.comm = comm
        self.project_dir = os.path.abspath(str(project_dir))
        self.namelist = str(namelist)
        if os.sep in self.namelist or self.namelist in ("", ".", ".."):
            raise Fun3dConfigError(f"namelist must be a file name in the project directory, got "
                                   f"{namelist!r}")
        self.fixed = validate_reference(options, "--set")
        self.nml = check_project(self.project_dir, self.namelist, self.fixed.get("body", 1))
        # the module and its API, checked now (a missing fun3d fails the server's start)
        Fun3dAdapter(self.project_dir, self.nml["project_rootname"], comm=comm)
        self.backend = None
        self.checkpoint_step = None

    def init(self, config: dict) -> dict:
        """Build the backend from the server's options and the client's ``config``.

        Raises:
            Fun3dConfigError: a missing, bad or conflicting reference quantity.
        """
        if self.backend is not None:
            raise Fun3dConfigError("init twice on one FUN3D session")
        given = validate_reference(dict(config or {}), "the client's init config")
        for key, v in given.items():
            if key in self.fixed and self.fixed[key] != v:
                raise Fun3dConfigError(f"the client's init config sets {key} = {v!r}, but the "
                                       f"server was started with --set {key}={self.fixed[key]!r}")
        values = {**OPTIONAL_KEYS, **given, **self.fixed}
        missing = [k for k in REFERENCE_KEYS if k not in values]
        if missing:
            raise Fun3dConfigError(
                f"the FUN3D backend needs {', '.join(missing)}: give them with --set KEY=VALUE "
                "when starting the server or in the client's init config (RemoteOracle(config="
                "...), e.g. sixdof_jax.cfd.fun3d_config.fun3d_config(ref, ...))")
        mach_nml = self.nml.get("mach_number")
        if values["mach_ref"] is not None and mach_nml is not None and \
                not math.isclose(values["mach_ref"], float(mach_nml), rel_tol=1e-12):
            raise Fun3dConfigError(f"mach_ref = {values['mach_ref']!r}, but {self.namelist} sets "
                                   f"mach_number = {mach_nml} (FUN3D nondimensionalizes with it)")
        if values["body"] != 1:
            check_project(self.project_dir, self.namelist, values["body"])
        self.values = values
        self.backend = Fun3dBackend(self.project_dir, namelist=self.namelist, checkpoint_every=0,
                                    start=False, comm=self.comm, **values)
        return {"project": os.path.basename(self.project_dir),
                "rootname": self.nml["project_rootname"], "mach_ref": self.backend.mach_ref,
                "dt_fs_nd": self.backend.dt_fs_nd, "jet_bc": list(self.backend.jet_bc),
                "from_server": sorted(self.fixed), "from_client": sorted(given)}

    def _ready(self):
        if self.backend is None:
            raise Fun3dConfigError("the FUN3D session has no backend: init comes first")
        return self.backend

    def evaluate(self, request):
        """Advance the flow once for step ``request.step`` (Fun3dBackend.evaluate).

        Raises:
            Fun3dSolverError: the solver failed, naming the step, the substep, its message and
                the step of the last checkpoint to restore.
        """
        be = self._ready()
        try:
            return be.evaluate(request)
        except Fun3dSolverError as e:
            if be.broken is None:
                raise
            hint = ("no checkpoint yet in this session: restart the run" if
                    self.checkpoint_step is None else
                    f"the last checkpoint is of step {self.checkpoint_step}: restore it (over the "
                    "wire; also after restarting the server) and continue from step "
                    f"{self.checkpoint_step + 1}")
            raise type(e)(f"{be.broken}; {hint}") from None  # Fun3dPeerError stays one

    def checkpoint(self, path) -> None:
        """Copy the solver's restart files and the last answer into the empty folder ``path``."""
        be = self._ready()
        be.save_state(str(path))
        self.checkpoint_step = be.last_step

    def restore(self, path) -> None:
        """Restart the solver from the restart files saved in ``path``."""
        be = self._ready()
        be.load_state(str(path))
        self.checkpoint_step = be.last_step

    def close(self) -> None:
        """``post()`` (the solver finishes)."""
        if self.backend is not None:
            self.backend.close()
