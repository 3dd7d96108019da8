"""The FUN3D backend: drive FUN3D through its Python API as an oracle (docs/fun3d.md).

numpy + standard library only. Every FUN3D call sits in :class:`~oracles.fun3d.adapter.Fun3dAdapter`
(``oracles/fun3d/adapter.py``), so a site whose FUN3D build differs changes one file;
:class:`~oracles.fun3d.backend.Fun3dBackend` (``oracles/fun3d/backend.py``) is the oracle object
(``evaluate(request) -> OracleReply``, step-keyed, with checkpoint/restore over the solver's
restart files) that the callback bridge or the socket server serves.
"""

from .adapter import Fun3dAdapter, Fun3dApiError, Fun3dMissingError
from .backend import Fun3dBackend, Fun3dConfigError, Fun3dSolverError, Fun3dStepError

__all__ = ["Fun3dAdapter", "Fun3dBackend", "Fun3dApiError", "Fun3dMissingError",
           "Fun3dConfigError", "Fun3dSolverError", "Fun3dStepError"]
