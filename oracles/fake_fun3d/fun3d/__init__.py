"""A fake of FUN3D's Python API (``fun3d.solvers.Flow``, ``fun3d.interface``) for the tests and
notebooks/coupled.ipynb (the project's one fake: FUN3D cannot be installed here).

It implements the calls public code makes (docs/design.md section 5) over the ANF surrogate on
a small cylindrical surface mesh and records every call it gets in :data:`CALLS`. Tests put
``oracles/fake_fun3d`` on ``sys.path`` to import it as ``fun3d``; it is not our code's API and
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

from ._state import (CALLS, FAULTS, OVERRIDE, STATE, _env_faults, _plain,  # noqa: F401
                     reset, world_rank)
from . import interface, solvers  # noqa: E402,F401
