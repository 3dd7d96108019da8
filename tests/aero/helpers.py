"""Helpers shared by the oracle tests (tests/aero/test_oracles.py, test_reference_shots.py)."""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.state import State

DEG = math.pi / 180.0
R_AIR, GAMMA = 287.05287, 1.4  # the atmosphere's gas constants (US76 / ICAO)


def _with_aero(case, aero):
    return dataclasses.replace(case.model, aero=aero)


def _run(model, x0, case, n_steps=None, scheme=None, save_every=1):
    return propagate(model, x0, dt=case.dt, n_steps=n_steps or case.n_steps,
                     save_every=save_every, scheme=scheme or case.scheme,
                     stop_alt_m=case.stop_alt_m)


def _leaf_rel_err(xa: State, xb: State) -> float:
    """max over the state leaves of max|a - b| / max|a| (the leaf's scale over the run)."""
    errs = []
    for a, b in zip(jax.tree.leaves(xa), jax.tree.leaves(xb)):
        a, b = np.asarray(a), np.asarray(b)
        errs.append(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))
    return max(errs)
