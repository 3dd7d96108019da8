"""The former name of :mod:`oracles.interp`, kept only until its last importers use the public
module (``sixdof_jax/cfd/jets.py``, ``tests/aero/test_surrogates.py``); then delete it."""

from oracles.interp import *  # noqa: F401,F403
from oracles.interp import __all__  # noqa: F401
