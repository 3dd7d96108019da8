"""Native JAX aero models: constant coefficients, drag, rate damping, and sums of models.

* :class:`NoAero`, :class:`BodyCoefficients` (constant), :class:`DragCoefficient` (drag along
  the air-relative velocity, the NESC sphere), :class:`DampingDerivatives` (the NESC brick's
  C_lp, C_mq, C_nr), :class:`Sum` of models.

Surrogates of real vehicles are in :mod:`sixdof_jax.aero.surrogate`; any numpy oracle object
is reached through :mod:`sixdof_jax.aero.callback`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from oracles.interface import FlightCondition
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import Aero, AeroContext, AeroResult, ok

__all__ = ["NoAero", "BodyCoefficients", "DragCoefficient", "DampingDerivatives", "Sum"]


@pytree_dataclass
class NoAero(Aero):
    """No aerodynamic loads."""

    def __call__(self, fc: FlightCondition, ctx: AeroContext) -> AeroResult:
        return ok(jnp.zeros(6))


@pytree_dataclass
class BodyCoefficients(Aero):
    """Constant body-axis coefficients ``C = (C_A, C_Y, C_N, C_LL, C_M, C_LN)``."""

    C: jax.Array

    def __call__(self, fc, ctx):
        return ok(self.C)


@pytree_dataclass
class DragCoefficient(Aero):
    """Drag ``D = Q S C_D`` opposite the air-relative velocity, in body axes.

    With ``u/V = cos α cos β``, ``v/V = sin β``, ``w/V = sin α cos β``:
    ``C_A = C_D u/V``, ``C_Y = −C_D v/V``, ``C_N = C_D w/V``. Zero at zero airspeed.
    """

    C_D: jax.Array

    def __call__(self, fc, ctx):
        cb = jnp.cos(fc.beta)
        u, v, w = jnp.cos(fc.alpha) * cb, jnp.sin(fc.beta), jnp.sin(fc.alpha) * cb
        moving = fc.V > 0.0
        C = self.C_D * jnp.stack([u, -v, w, 0.0 * u, 0.0 * u, 0.0 * u])
        return ok(jnp.where(moving, C, 0.0))


@pytree_dataclass
class DampingDerivatives(Aero):
    """Rate damping ``C_LL = C_lp p̂``, ``C_M = C_mq q̂``, ``C_LN = C_nr r̂`` (NESC brick).

    The rates are normalized as in the NESC check cases, ``p̂ = p b/(2V)``,
    ``q̂ = q c̄/(2V)``, ``r̂ = r b/(2V)`` (the vehicle's ``L_axes_m``); whether p, q, r are
    inertial or relative to the air mass is the model's ``rates`` setting.
    """

    C_lp: jax.Array
    C_mq: jax.Array
    C_nr: jax.Array

    def __call__(self, fc, ctx):
        z = jnp.zeros_like(fc.p_hat)
        return ok(jnp.stack([z, z, z, self.C_lp * fc.p_hat, self.C_mq * fc.q_hat,
                              self.C_nr * fc.r_hat]))


@pytree_dataclass
class Sum(Aero):
    """Sum of the coefficients of several models; the worst status wins."""

    terms: tuple

    def children(self) -> tuple:
        return tuple(self.terms)

    def __call__(self, fc, ctx):
        results = [m(fc, ctx) for m in self.terms]
        C = sum((r.C for r in results), jnp.zeros(6))
        status = jnp.max(jnp.stack([r.status for r in results]))
        return AeroResult(C=C, status=status)
