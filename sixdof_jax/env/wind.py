"""Wind models: the velocity of the air relative to the ground, in local NED axes [m/s].

A wind is the NED velocity the air moves *to* (a wind "from the west" has a positive east
component), a function of the geometric altitude only. Each model is a small pytree whose
``__call__(h_m)`` returns the (3,) NED wind at a scalar altitude, like the aero models'
``__call__(fc, ctx)``; a new wind model is one more class with that method (and, for case
files, one registered builder in :mod:`sixdof_jax.io.builders`).

Build the models through their ``create`` classmethods, which check shapes and values. The
plain constructors check nothing, because JAX rebuilds these objects with tracers, cotangents
and ``in_axes`` markers as leaves, where a value check would be wrong.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from oracles.interp import count_at_or_below
from sixdof_jax._checks import concrete_or_none, f64, vec3
from sixdof_jax._config import require_x64
from sixdof_jax._pytree import pytree_dataclass

__all__ = ["NoWind", "SteadyWind", "LinearShearWind", "ProfileWind", "wind_NED"]

Array = Any



@pytree_dataclass
class NoWind:
    """Still air."""

    def __call__(self, h_m) -> Array:
        return jnp.zeros(3, dtype=jnp.float64)

    @classmethod
    def create(cls) -> "NoWind":
        return cls()


@pytree_dataclass
class SteadyWind:
    """The same wind ``v_NED_m_s`` (3,) at every altitude."""

    v_NED_m_s: Array

    def __call__(self, h_m) -> Array:
        return f64(self.v_NED_m_s)

    @classmethod
    def create(cls, v_NED) -> "SteadyWind":
        return cls(v_NED_m_s=vec3("v_NED", v_NED))


@pytree_dataclass
class LinearShearWind:
    """``v(h) = v0_NED + dv_dh_NED (h − h_ref_m)``; (3,) vectors [m/s] and [1/s]."""

    v0_NED_m_s: Array
    dv_dh_NED_1_s: Array
    h_ref_m: Array = 0.0

    def __call__(self, h_m) -> Array:
        return f64(self.v0_NED_m_s) + f64(self.dv_dh_NED_1_s) * (f64(h_m) - self.h_ref_m)

    @classmethod
    def create(cls, v0_NED, dv_dh_NED, h_ref_m=0.0) -> "LinearShearWind":
        return cls(v0_NED_m_s=vec3("v0_NED", v0_NED), dv_dh_NED_1_s=vec3("dv_dh_NED", dv_dh_NED),
                   h_ref_m=f64(h_ref_m))


@pytree_dataclass
class ProfileWind:
    """Piecewise-linear wind through ``v_NED_m_s`` (n, 3) at strictly increasing ``h_m`` (n,).

    Held constant outside the table.
    """

    h_m: Array
    v_NED_m_s: Array

    def __call__(self, h_m) -> Array:
        # interval k with h_k <= h < h_{k+1}. Clamp h to the table with strict where's, not
        # clip, so that at a knot the derivative is a one-sided slope rather than clip's
        # half-slope at ties.
        h_m = f64(h_m)
        h_tab, v_tab = f64(self.h_m), f64(self.v_NED_m_s)
        h_c = jnp.where(h_m < h_tab[0], h_tab[0], jnp.where(h_m > h_tab[-1], h_tab[-1], h_m))
        k = count_at_or_below(h_tab[1:-1], h_c, jnp)  # 0..n-2, no search loop
        w = (h_c - h_tab[k]) / (h_tab[k + 1] - h_tab[k])
        return v_tab[k] + w * (v_tab[k + 1] - v_tab[k])

    @classmethod
    def create(cls, h_m, v_NED) -> "ProfileWind":
        h, v = f64(h_m), f64(v_NED)
        if h.ndim != 1 or h.shape[0] < 2:
            raise ValueError(f"h_m must have shape (n,) with n >= 2, got {h.shape}")
        if v.shape != (h.shape[0], 3):
            raise ValueError(f"v_NED must have shape (n, 3) = {(h.shape[0], 3)}, got {v.shape}")
        hc = concrete_or_none(h)
        if hc is not None and not np.all(np.diff(hc) > 0.0):
            raise ValueError(f"h_m must be strictly increasing, got {hc}")
        return cls(h_m=h, v_NED_m_s=v)


def wind_NED(wind, h_m) -> Array:
    """Wind at geometric altitude ``h_m`` [m] (scalar): NED components, shape (3,) [m/s]."""
    require_x64()
    if not callable(wind):
        raise TypeError(f"wind must be a wind model (NoWind, SteadyWind, LinearShearWind, "
                        f"ProfileWind or any object with __call__(h_m)), got {type(wind).__name__}")
    return wind(h_m)
