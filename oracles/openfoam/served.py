"""OpenFOAM as a served backend: ``sixdof serve --oracle openfoam --project DIR``.

The socket server (``oracles/wire/server/``) makes one backend object per session and calls
``init(config)``, ``evaluate(request)``, ``checkpoint(path)``, ``restore(path)`` and
``close()`` (``oracles/wire/backends.py``). :class:`ServedOpenFoam` maps them onto
:class:`~oracles.openfoam.backend.OpenFoamBackend`:

* construction (at server start, and once per session) checks the case directory
  (:func:`~oracles.openfoam.project.check_project`) and that OpenFOAM is installed, so a bad
  setup fails before the server listens, in one line naming what is missing;
* ``init(config)``: the reference quantities are the case's own (``sixdof.json``); a client
  may send none, or the same values (anything else is refused, naming the key);
* each session starts from the case's ``0/`` (earlier time directories are removed);
* ``checkpoint(path)`` copies the latest time directory and the counters into the server's
  checkpoint directory; ``restore(path)`` copies them back: a server that died is started
  again on the same case and resumed from there.

numpy + standard library only.
"""

from __future__ import annotations

import math
import os

from .adapter import OpenFoamAdapter
from .backend import OpenFoamBackend
from .project import OpenFoamConfigError, check_project

__all__ = ["ServedOpenFoam"]

_CLIENT_KEYS = ("r_cg_grid_m", "S_m2", "L_m", "q_ref_Pa", "a_ref_m_s")


def _same(a, b):
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    except (TypeError, ValueError):
        return False


class ServedOpenFoam:
    """One session's OpenFOAM backend behind the socket server.

    Arguments:
        project_dir: the OpenFOAM case (``check_project``).
        options: none are taken (the case's ``sixdof.json`` holds its settings).

    Raises:
        OpenFoamConfigError: the case is not set up for the backend, or options were given;
        OpenFoamMissingError: OpenFOAM is not installed.
    """

    stateless = False

    def __init__(self, project_dir, **options):
        if options:
            raise OpenFoamConfigError(f"the openfoam backend takes no --set options (got "
                                      f"{', '.join(sorted(options))}): its settings are the "
                                      "case's sixdof.json")
        self.project_dir = os.path.abspath(str(project_dir))
        self.ref = check_project(self.project_dir)
        OpenFoamAdapter(self.project_dir, self.ref["solver"])  # OpenFOAM is there
        self.backend = None

    def init(self, config: dict) -> dict:
        """Start the session's backend; ``config`` may repeat the case's reference values."""
        if self.backend is not None:
            raise OpenFoamConfigError("init twice on one OpenFOAM session")
        for key, v in dict(config or {}).items():
            if key not in _CLIENT_KEYS:
                raise OpenFoamConfigError(f"the client's init config: unknown key {key!r}; "
                                          f"accepted (to check): {', '.join(_CLIENT_KEYS)}")
            if not _same(v, self.ref[key]):
                raise OpenFoamConfigError(f"the client's init config sets {key} = {v!r}, but "
                                          f"the case's sixdof.json has {self.ref[key]!r}")
        self.backend = OpenFoamBackend(self.project_dir)
        return {"project": os.path.basename(self.project_dir), "solver": self.ref["solver"],
                "deltaT_s": self.ref["deltaT"],
                **{k: self.ref[k] for k in _CLIENT_KEYS}}

    def _ready(self):
        if self.backend is None:
            raise OpenFoamConfigError("the OpenFOAM session has no backend: init comes first")
        return self.backend

    def evaluate(self, request):
        return self._ready().evaluate(request)

    def checkpoint(self, path) -> None:
        self._ready().save_state(str(path))

    def restore(self, path) -> None:
        self._ready().load_state(str(path))

    def close(self) -> None:
        if self.backend is not None:
            self.backend.close()
