"""A surrogate with one scale factor per parameter group: the second parameter model of range fits.

``ScaledSurrogate(surrogate, scales)`` evaluates the :class:`~sixdof_jax.aero.surrogate.Surrogate`
with each field ``f`` of its ``Params`` multiplied by ``scales[f]`` (a scalar leaf, 1 = the
surrogate as published). Each coefficient group of the ANF and SIAD surrogates is linear in its
parameters (``C_N = C_Na(M) w/V``, ...) and the ANF's Mach dependence is a monotone cubic
(PCHIP) through node values, which is homogeneous of degree one in them, so a scale on the
``C_Na`` nodes scales the normal-force coefficient at every Mach: a fit of ``scale_C_Na``
says how far the measured normal force is from the surrogate's. In case files::

    [aero]
    model = "surrogate_scaled"
    name = "anf"
    scale_C_Na = 1.0     # any field of the surrogate's Params, as scale_<field>
"""

from __future__ import annotations

from typing import Any

from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import Aero
from sixdof_jax.aero.surrogate import Surrogate

__all__ = ["ScaledSurrogate"]


@pytree_dataclass
class ScaledSurrogate(Aero):
    """A :class:`Surrogate` with a scale factor per ``Params`` field.

    Attributes:
        surrogate: the surrogate (its ``params`` are the unscaled values).
        scales: ``{field: scalar}`` for every field of ``surrogate.params``.
    """

    surrogate: Surrogate
    scales: dict[str, Any]

    def children(self) -> tuple:
        return (self.surrogate,)

    def __call__(self, fc, ctx):
        p = self.surrogate.params
        scaled = p._replace(**{f: self.scales[f] * getattr(p, f) for f in p._fields})
        return Surrogate(params=scaled, name=self.surrogate.name)(fc, ctx)
