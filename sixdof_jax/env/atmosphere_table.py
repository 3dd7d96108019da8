"""Tabular atmospheres and winds: a measured or GRAM-style profile in altitude (``docs/decks.md``).

:class:`TableAtmosphere` is an atmosphere model (``__call__(h_m) -> AirState``, the form
:func:`sixdof_jax.env.atmosphere.air_state` dispatches to) in one of two modes:

* **absolute** (``relative_to = "none"``): the profile gives at least two of the
  temperature ``T_K``, the pressure ``p_Pa`` and the density ``rho_kg_m3`` at the geometric
  altitudes ``h_m``; the third follows from ``p = ρ R T`` (all three: each as given).
  T is interpolated as it is; p and ρ through their logarithms (an exponential between
  nodes, exact for an isothermal layer). Below the first and above the last node T is held
  and ln p, ln ρ continue along the end segment's slope (the end scale height): the air does
  not stop thinning at the table's top;
* **a perturbation of US 1976** (``relative_to = "us76"``): ``T = T_76 + dT_K``,
  ``p = p_76 (1 + dp_rel)``, ``ρ = ρ_76 (1 + drho_rel)`` where ``drho_rel`` is given, else
  ``p/(R T)``; the perturbations are held outside the table.

Interpolation is :func:`oracles.tables.interpolate` in one axis, ``"linear"`` or ``"pchip"``
(monotone cubic), the same code as in numpy. Every node array is a pytree leaf, so ``grad``
reaches the profile and a Monte Carlo disperses it by path (``"atmosphere.T_K"``,
``"atmosphere.dT_K"``); ``rho_scale`` and ``T_scale`` act as on
:class:`~sixdof_jax.env.atmosphere.Atmosphere` (T scaled first, a tabulated ρ is scaled by
``rho_scale`` only). Speed of sound ``sqrt(γ R T)``, Sutherland viscosity as US 1976.

:class:`TableWind` is a wind model (``__call__(h_m)`` -> (3,) NED [m/s]) through the
profile's wind columns, held outside.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from oracles import tables as _tables
from sixdof_jax._checks import f64
from sixdof_jax._config import require_x64
from sixdof_jax._pytree import pytree_dataclass, static
from sixdof_jax.env.atmosphere import (R_US76_J_KGK, SUTHERLAND_BETA, SUTHERLAND_S_K, AirState,
                                       Atmosphere, air_state)

__all__ = ["TableAtmosphere", "TableWind", "RELATIVE_TO", "METHODS"]

Array = Any
RELATIVE_TO = ("none", "us76")
METHODS = _tables.METHODS
_ABSOLUTE = ("T_K", "p_Pa", "rho_kg_m3")
_DELTA = ("dT_K", "dp_rel", "drho_rel")


def _interp(h_tab, cols, h, method, log_extrapolate=()):
    """The columns ``cols`` (list of (n,)) at ``h``; those listed in ``log_extrapolate``
    continue along their end segment's slope outside the table (the others are held)."""
    vals, _ = _tables.interpolate((h_tab,), jnp.stack(cols, axis=-1), (h,), method, jnp)
    out = [vals[i] for i in range(len(cols))]
    below, above = h < h_tab[0], h > h_tab[-1]
    for i in log_extrapolate:
        y = cols[i]
        s_lo = (y[1] - y[0]) / (h_tab[1] - h_tab[0])
        s_hi = (y[-1] - y[-2]) / (h_tab[-1] - h_tab[-2])
        out[i] = out[i] + jnp.where(below, s_lo * (h - h_tab[0]),
                                    jnp.where(above, s_hi * (h - h_tab[-1]), 0.0))
    return out


@pytree_dataclass
class TableAtmosphere:
    """A tabulated atmosphere (module docstring). Build through :meth:`create`.

    Attributes:
        h_m: (n,) strictly increasing geometric altitudes [m].
        T_K, p_Pa, rho_kg_m3: (n,) absolute profiles, or None (absolute mode, two or three).
        dT_K, dp_rel, drho_rel: (n,) perturbations of US 1976, or None (``us76`` mode).
        relative_to: static; ``"none"`` or ``"us76"``.
        method: static; ``"linear"`` or ``"pchip"``.
        gamma, R_J_kgK, rho_scale, T_scale: as :class:`~sixdof_jax.env.atmosphere.Atmosphere`.
    """

    h_m: Array
    T_K: Array = None
    p_Pa: Array = None
    rho_kg_m3: Array = None
    dT_K: Array = None
    dp_rel: Array = None
    drho_rel: Array = None
    relative_to: str = static("none")
    method: str = static("linear")
    gamma: Array = 1.4
    R_J_kgK: Array = R_US76_J_KGK
    rho_scale: Array = 1.0
    T_scale: Array = 1.0

    @classmethod
    def create(cls, h_m, *, relative_to="none", method="linear", gamma=1.4,
               R_J_kgK=R_US76_J_KGK, **columns) -> "TableAtmosphere":
        """Check and build. ``columns``: the profiles of the mode (module docstring)."""
        if relative_to not in RELATIVE_TO:
            raise ValueError(f"relative_to={relative_to!r} is not one of "
                             f"{', '.join(RELATIVE_TO)}")
        if method not in METHODS:
            raise ValueError(f"method={method!r} is not one of {', '.join(METHODS)}")
        allowed = _ABSOLUTE if relative_to == "none" else _DELTA
        for k in columns:
            if k not in _ABSOLUTE + _DELTA:
                raise ValueError(f"unknown profile {k!r}; accepted: "
                                 f"{', '.join(_ABSOLUTE + _DELTA)}")
            if k not in allowed:
                raise ValueError(f"{k} is not a profile of relative_to={relative_to!r} "
                                 f"(it takes {', '.join(allowed)})")
        h = np.asarray(h_m, dtype=float)
        if h.ndim != 1 or h.shape[0] < 2 or not np.all(np.diff(h) > 0.0):
            raise ValueError(f"h_m must be at least 2 strictly increasing altitudes, got "
                             f"{h.tolist()}")
        given = {k: np.asarray(v, dtype=float) for k, v in columns.items() if v is not None}
        for k, v in given.items():
            if v.shape != h.shape or not np.all(np.isfinite(v)):
                raise ValueError(f"{k} must be {h.shape[0]} finite values, got {v.tolist()}")
            if k in _ABSOLUTE and not np.all(v > 0.0):
                raise ValueError(f"{k} must be > 0, got {v.tolist()}")
            if k in ("dp_rel", "drho_rel") and not np.all(v > -1.0):
                raise ValueError(f"{k} must be > -1 (a positive {k[1:-4]}), got {v.tolist()}")
        if relative_to == "none" and len(given) < 2:
            raise ValueError(f"an absolute profile needs two or three of T_K, p_Pa, "
                             f"rho_kg_m3; got {', '.join(given) or 'none'}")
        if relative_to == "us76" and not given:
            raise ValueError("a perturbation of US 1976 needs dT_K, dp_rel or drho_rel")
        return cls(h_m=f64(h), relative_to=relative_to, method=method, gamma=f64(gamma),
                   R_J_kgK=f64(R_J_kgK), **{k: f64(v) for k, v in given.items()})

    def __call__(self, h_m) -> AirState:
        require_x64()
        h = f64(h_m)
        R = self.R_J_kgK
        h_tab = f64(self.h_m)
        if self.relative_to == "us76":
            base = air_state(Atmosphere(model="us76", R_J_kgK=R, gamma=self.gamma), h)
            names = [k for k in _DELTA if getattr(self, k) is not None]
            vals = dict(zip(names, _interp(h_tab, [f64(getattr(self, k)) for k in names], h,
                                           self.method)))
            T = base.T + vals.get("dT_K", 0.0)
            p = base.p * (1.0 + vals.get("dp_rel", 0.0))
            rho = base.rho * (1.0 + vals["drho_rel"]) if "drho_rel" in vals else None
        else:
            names = [k for k in _ABSOLUTE if getattr(self, k) is not None]
            cols = [f64(getattr(self, k)) if k == "T_K" else jnp.log(f64(getattr(self, k)))
                    for k in names]
            logs = [i for i, k in enumerate(names) if k != "T_K"]
            vals = dict(zip(names, _interp(h_tab, cols, h, self.method, logs)))
            p = jnp.exp(vals["p_Pa"]) if "p_Pa" in vals else None
            rho = jnp.exp(vals["rho_kg_m3"]) if "rho_kg_m3" in vals else None
            T = vals["T_K"] if "T_K" in vals else p / (rho * R)
            if p is None:
                p = rho * R * T
        T = T * self.T_scale
        rho = p / (R * T) if rho is None else rho
        return AirState(rho=self.rho_scale * rho, p=p, T=T, a=jnp.sqrt(self.gamma * R * T),
                        mu=SUTHERLAND_BETA * T * jnp.sqrt(T) / (T + SUTHERLAND_S_K))


@pytree_dataclass
class TableWind:
    """Wind ``v_NED_m_s`` (n, 3) at strictly increasing ``h_m`` (n,), interpolated by
    ``method`` (static: ``"linear"``, as :class:`~sixdof_jax.env.wind.ProfileWind`, or
    ``"pchip"``) and held outside. Build through :meth:`create`."""

    h_m: Array
    v_NED_m_s: Array
    method: str = static("linear")

    def __call__(self, h_m) -> Array:
        v, _ = _tables.interpolate((f64(self.h_m),), f64(self.v_NED_m_s), (f64(h_m),),
                                   self.method, jnp)
        return v

    @classmethod
    def create(cls, h_m, v_NED, method="linear") -> "TableWind":
        h, v = np.asarray(h_m, dtype=float), np.asarray(v_NED, dtype=float)
        if method not in METHODS:
            raise ValueError(f"method={method!r} is not one of {', '.join(METHODS)}")
        if h.ndim != 1 or h.shape[0] < 2 or not np.all(np.diff(h) > 0.0):
            raise ValueError(f"h_m must be at least 2 strictly increasing altitudes, got "
                             f"{h.tolist()}")
        if v.shape != (h.shape[0], 3) or not np.all(np.isfinite(v)):
            raise ValueError(f"v_NED must be {h.shape[0]} finite rows of 3, got shape "
                             f"{v.shape}")
        return cls(h_m=f64(h), v_NED_m_s=f64(v), method=method)
