"""What every aero model shares: its call signature, its result, and coefficients ↔ loads.

An aero model is a small pytree with ``__call__(fc, ctx) -> AeroResult``: given the
:class:`~oracles.interface.FlightCondition` and an :class:`AeroContext` (time, step index, Δt,
optionally the CFD pose) it returns the six body-axis coefficients
``(C_A, C_Y, C_N, C_LL, C_M, C_LN)`` about the CG and a status. The status codes are those of
:mod:`oracles.interface` (one definition, used by both sides of the oracle boundary). The
propagator asks once per step (frozen aero) or at every RK4 stage. Conventions:
``docs/design.md`` section 3.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from oracles.interface import STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE

__all__ = ["AeroContext", "AeroResult", "STATUS_OK", "STATUS_OUT_OF_RANGE", "STATUS_FAILED",
           "loads_B", "ok"]


class AeroContext(NamedTuple):
    """What an oracle may need beyond the flight condition."""

    t: jax.Array  #: time [s]
    step: jax.Array  #: integer step index n (the step from t_n to t_{n+1})
    dt: jax.Array  #: step size Δt [s]
    pose: Any = None  #: the CFD pose (``sixdof_jax.cfd.frames.CFDPose``) when the oracle wants it
    #: (3,) the air-relative velocity in B, (u, v, w) [m/s], that the flight condition was
    #: formed from, for models written in its components (``Aeroballistic``: v/V and w/V
    #: without the trigonometry of α and β); None where only the flight condition is known
    v_air_B: Any = None


class AeroResult(NamedTuple):
    C: jax.Array  #: (6,) ``(C_A, C_Y, C_N, C_LL, C_M, C_LN)``
    status: jax.Array  #: int32 scalar, one of the ``STATUS_*`` codes


def ok(C) -> "AeroResult":
    """An :class:`AeroResult` with status OK."""
    return AeroResult(C=jnp.asarray(C, dtype=float), status=jnp.asarray(STATUS_OK, jnp.int32))


def loads_B(C, Q, S, L_axes):
    """Coefficients to body loads about the CG (``docs/design.md`` section 3).

    ``F_B = Q S [−C_A, C_Y, −C_N]``, ``M_B = Q S L_axes ⊙ [C_LL, C_M, C_LN]``.
    (6,), scalar, scalar, (3,) -> (3,), (3,).
    """
    F_B = Q * S * jnp.stack([-C[0], C[1], -C[2]])
    M_B = Q * S * L_axes * C[3:]
    return F_B, M_B
