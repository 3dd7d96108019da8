"""Fixtures shared by the oracle tests: the two reference cases and the native ANF run."""

from __future__ import annotations

import pytest

from sixdof_jax.io import load_case
from tests.aero.helpers import _run


@pytest.fixture(scope="module")
def anf_case():
    return load_case("anf_drop")


@pytest.fixture(scope="module")
def anf_native(anf_case):
    return _run(anf_case.model, anf_case.x0, anf_case)


@pytest.fixture(scope="module")
def siad_case():
    return load_case("siad_2643")
