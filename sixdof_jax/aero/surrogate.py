"""Surrogate coefficient models from :mod:`oracles.surrogates`, run natively in JAX."""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from oracles.surrogates import SURROGATES
from sixdof_jax._pytree import pytree_dataclass, static
from sixdof_jax.aero.base import STATUS_OK, STATUS_OUT_OF_RANGE, Aero, AeroResult

__all__ = ["Surrogate"]


@pytree_dataclass
class Surrogate(Aero):
    """A surrogate from :mod:`oracles.surrogates` (``"anf"``, ``"siad"``) run natively in JAX.

    ``params`` is the surrogate's ``Params`` NamedTuple: an array pytree, so one can
    ``grad`` and ``vmap`` through it (fits, Monte Carlo).
    """

    params: Any
    name: str = static("anf")

    def __call__(self, fc, ctx):
        # the velocity components when the propagator passes them: v/V, w/V without the
        # trigonometry of alpha and beta (oracles.interface.direction)
        C, out_of_range = SURROGATES[self.name].coefficients(
            fc, self.params, xp=jnp, v_air_B=getattr(ctx, "v_air_B", None))
        status = jnp.where(out_of_range, STATUS_OUT_OF_RANGE, STATUS_OK).astype(jnp.int32)
        return AeroResult(C=jnp.asarray(C, dtype=float), status=status)

    @classmethod
    def default(cls, name: str) -> "Surrogate":
        if name not in SURROGATES:
            raise ValueError(f"surrogate {name!r} is not one of {tuple(SURROGATES)}")
        return cls(params=SURROGATES[name].default_params(), name=name)
