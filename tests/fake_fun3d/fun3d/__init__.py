"""A fake of FUN3D's Python API (``fun3d.solvers.Flow``, ``fun3d.interface``) for the tests.

It implements the calls public code makes (docs/design.md section 5) over the ANF surrogate on
a small cylindrical surface mesh and records every call it gets in :data:`CALLS`. Tests put
``tests/fake_fun3d`` on ``sys.path`` to import it as ``fun3d``; it is not our code's API and
it reads its settings from the project's ``fun3d.nml`` the way FUN3D would.

Module state (reset with :func:`reset`):

* ``CALLS``: ``(name, payload)`` for each call, in order.
* ``FAULTS``: ``{"iterate": n}`` raises in the n-th ``iterate`` call since the reset.
* ``OVERRIDE``: ``{"nodes_F": (N, 3), "forces_F": (N, 3)}`` fixes the surface and its nodal
  forces in grid axes (the solver then reports them moved by the current transform).
* ``STATE``: boundary values set through ``interface`` and the iterate counter.
"""

CALLS = []
FAULTS = {}
OVERRIDE = {}
STATE = {"PR": {}, "TR": {}, "n_iterate": 0}


def reset():
    CALLS.clear()
    FAULTS.clear()
    OVERRIDE.clear()
    STATE.update(PR={}, TR={}, n_iterate=0)


from . import interface, solvers  # noqa: E402,F401
