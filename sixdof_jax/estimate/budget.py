"""The memory a fit's Jacobian needs, checked before compiling it.

``jacfwd`` carries one tangent per free parameter through every saved step of a shot (the
fit saves the propagation at every step, for the stations' interpolation), so a shot's
Jacobian holds about ``(n_free + 1) (n_steps + 1)`` samples of the state. The propagator's own
check (:mod:`sixdof_jax.core.memory`) does not see it: the fit runs the propagator traced.
"""

from __future__ import annotations

import numpy as np

from sixdof_jax.core.memory import MEMORY_FRACTION, available_bytes, sample_bytes
from sixdof_jax.core.state import State

__all__ = ["jacobian_memory_problem"]


def _sample_bytes() -> int:
    """Bytes of one saved sample of the fit's propagation (Euler-angle state, t, C, status)."""
    z = np.zeros(3)
    return sample_bytes(State(r_I=z, v_B=z, att=z, omega_B=z))


def jacobian_memory_problem(n_steps: int, n_free: int, dt_s, available: int | None = None):
    """What is wrong, in one line, when a fit of ``n_steps`` steps per shot and ``n_free`` free
    parameters (every shot's: an upper bound) needs more than :data:`MEMORY_FRACTION` of the
    ``available`` memory (default: :func:`~sixdof_jax.core.memory.available_bytes`); else
    ``None``."""
    avail = available_bytes() if available is None else available
    need = (int(n_free) + 1) * (int(n_steps) + 1) * _sample_bytes()
    if avail is None or need <= MEMORY_FRACTION * avail:
        return None
    return (f"[fit] dt_s = {dt_s!r}: {n_steps} steps per shot with {n_free} free parameters "
            f"keep about {need / 1e9:.3g} GB for the Jacobian, more than "
            f"{MEMORY_FRACTION:.0%} of the {avail / 1e9:.3g} GB of memory available: raise "
            f"[fit] dt_s, fit shorter shots or fewer parameters")
