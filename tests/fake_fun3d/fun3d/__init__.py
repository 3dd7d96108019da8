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

For a fake running inside another process (a served backend), two environment variables:

* ``FAKE_FUN3D_FAULTS``: a JSON object put into ``FAULTS`` at import and at each reset
  (``{"iterate": 14}``);
* ``FAKE_FUN3D_LOG``: a file to which every call is appended as one JSON line
  ``[name, payload]`` (arrays as nested lists, doubles exactly), so a test reads what the
  solver was handed.
"""

import json
import os


class _Calls(list):
    """The call record; also written to ``FAKE_FUN3D_LOG`` when that is set."""

    def append(self, item):
        super().append(item)
        path = os.environ.get("FAKE_FUN3D_LOG")
        if path:
            with open(path, "a") as fh:
                fh.write(json.dumps([item[0], _plain(item[1])]) + "\n")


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
STATE = {"PR": {}, "TR": {}, "n_iterate": 0}


def _env_faults():
    text = os.environ.get("FAKE_FUN3D_FAULTS")
    if text:
        FAULTS.update({str(k): int(v) for k, v in json.loads(text).items()})


def reset():
    CALLS.clear()
    FAULTS.clear()
    OVERRIDE.clear()
    STATE.update(PR={}, TR={}, n_iterate=0)
    _env_faults()


_env_faults()

from . import interface, solvers  # noqa: E402,F401
