"""The OpenFOAM backend: a real flow solver behind the socket (docs/openfoam.md).

numpy + standard library only. Every OpenFOAM interaction sits in
:class:`~oracles.openfoam.adapter.OpenFoamAdapter` (``oracles/openfoam/adapter.py``);
:class:`~oracles.openfoam.backend.OpenFoamBackend` is the step-keyed oracle object;
:class:`~oracles.openfoam.served.ServedOpenFoam` serves it (``sixdof serve --oracle openfoam
--project DIR``); :func:`~oracles.openfoam.project.check_project` says whether a case is set up
for it; the shipped case is ``oracles/openfoam/case/diamond2d/`` (``copy_case``).
"""

from .adapter import OpenFoamAdapter, OpenFoamMissingError, OpenFoamSolverError
from .backend import OpenFoamBackend, OpenFoamStepError
from .project import OpenFoamConfigError, check_project, copy_case

__all__ = ["OpenFoamAdapter", "OpenFoamBackend", "OpenFoamConfigError", "OpenFoamMissingError",
           "OpenFoamSolverError", "OpenFoamStepError", "check_project", "copy_case"]
