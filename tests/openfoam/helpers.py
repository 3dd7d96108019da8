"""Shared by the OpenFOAM tests: is OpenFOAM here, and what to do when it is not."""

from __future__ import annotations

import os
import shutil

import pytest

from oracles.openfoam.adapter import OpenFoamMissingError, foam_env


def openfoam_or_skip(solver="rhoCentralDyMFoam"):
    """Skip (outside CI) or fail (CI set) when OpenFOAM or ``solver`` is absent."""
    try:
        env = foam_env()
        missing = None if shutil.which(solver, path=env.get("PATH")) else \
            f"{solver} is not on OpenFOAM's PATH"
    except OpenFoamMissingError as e:
        missing = str(e)
    if missing is None:
        return
    if os.environ.get("CI"):
        pytest.fail(f"OpenFOAM is needed in CI (.ci/run installs it): {missing}")
    pytest.skip(f"OpenFOAM is not installed here ({missing}); apt-get install openfoam")
