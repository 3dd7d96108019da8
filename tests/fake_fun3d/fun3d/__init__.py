"""A fake of FUN3D's Python API (``fun3d.solvers.Flow``, ``fun3d.interface``) for the tests.

It implements the calls public code makes (docs/design.md section 5) over the ANF surrogate on
a small cylindrical surface mesh and records every call it gets in :data:`CALLS`. Tests put
``tests/fake_fun3d`` on ``sys.path`` to import it as ``fun3d``; it is not our code's API and
it reads its settings from the project's ``fun3d.nml`` the way FUN3D would.

Module state (reset with :func:`reset`):

* ``CALLS``: ``(name, payload)`` for each call, in order.
* ``FAULTS``: ``{"iterate": n}`` raises in the n-th ``iterate`` call since the reset;
  ``{"initialize_solution": n}`` in the n-th start; with ``"rank": r`` only on MPI rank r (of
  the communicator given to ``initialize_project``).
* ``OVERRIDE``: ``{"nodes_F": (N, 3), "forces_F": (N, 3)}`` fixes the surface and its nodal
  forces in grid axes (the solver then reports them moved by the current transform).
* ``STATE``: boundary values set through ``interface``, the iterate and start counters.

For a fake running inside another process (a served backend), two environment variables:

* ``FAKE_FUN3D_FAULTS``: a JSON object put into ``FAULTS`` at import and at each reset
  (``{"iterate": 14}``, ``{"iterate": 14, "rank": 1}``);
* ``FAKE_FUN3D_LOG``: a file to which every call is appended as one JSON line
  ``[name, payload, rank]`` (arrays as nested lists, doubles exactly; ``rank`` the process's
  MPI world rank, 0 without MPI), so a test reads what the solver was handed on each rank.

On several MPI ranks (a communicator of size N given to ``initialize_project``), rank r owns
the surface nodes ``r::N`` of the mesh: ``extract_surface_num``/``extract_surface``/
``extract_forces`` return that rank's nodes only, as FUN3D returns each rank's partition; the
driver sums the loads. Like FUN3D, it writes one restart file, on rank 0, read by every rank.
"""

import json
import os
import sys


class _Calls(list):
    """The call record; also written to ``FAKE_FUN3D_LOG`` when that is set."""

    def append(self, item):
        super().append(item)
        path = os.environ.get("FAKE_FUN3D_LOG")
        if path:
            with open(path, "a") as fh:  # one write of one line: ranks may share the file
                fh.write(json.dumps([item[0], _plain(item[1]), world_rank()]) + "\n")


def world_rank():
    """This process's MPI world rank if MPI is up (FUN3D is an MPI program), else 0."""
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None and mpi.Is_initialized() and not mpi.Is_finalized():
        return mpi.COMM_WORLD.Get_rank()
    return 0


def _plain(v):
    if hasattr(v, "tolist"):
        return v.tolist()
    if isinstance(v, (tuple, list)):
        return [_plain(a) for a in v]
    if isinstance(v, dict):
        return {str(k): _plain(a) for k, a in v.items()}
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return repr(v)


CALLS = _Calls()
FAULTS = {}
OVERRIDE = {}
STATE = {"PR": {}, "TR": {}, "n_iterate": 0, "n_start": 0}


def _env_faults():
    text = os.environ.get("FAKE_FUN3D_FAULTS")
    if text:
        FAULTS.update({str(k): int(v) for k, v in json.loads(text).items()})


def reset():
    CALLS.clear()
    FAULTS.clear()
    OVERRIDE.clear()
    STATE.update(PR={}, TR={}, n_iterate=0, n_start=0)
    _env_faults()


_env_faults()

from . import interface, solvers  # noqa: E402,F401
