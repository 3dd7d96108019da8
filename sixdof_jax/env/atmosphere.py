"""Atmosphere models: constant, US Standard Atmosphere 1976, exponential (winds: :mod:`sixdof_jax.env.wind`).

Everything here is a scalar kernel: one altitude in, one air state out. Batch with ``vmap``.
Altitudes ``h_m`` are geometric [m].

US Standard Atmosphere 1976 (NOAA-S/T 76-1562, NASA-TM-X-74335), 0-86 km, in the seven layers
of its Table 4, written in geopotential altitude H:

=====  ==============  ==============
layer  base H [km']    lapse L [K/km']
=====  ==============  ==============
0      0               -6.5
1      11              0.0
2      20              +1.0
3      32              +2.8
4      47              0.0
5      51              -2.8
6      71              -2.0
top    84.852
=====  ==============  ==============

Temperature is linear in H within a layer (eq. 23): ``T = T_b + L (H - H_b)``. Pressure is the
hydrostatic solution (eq. 33a for L != 0, eq. 33b for L = 0)::

    p = p_b [T_b / (T_b + L (H - H_b))]^(g0 / (R L))     (33a)
    p = p_b exp(-g0 (H - H_b) / (R T_b))                 (33b)

with base temperatures and pressures chained up from T0 = 288.15 K, p0 = 101325 Pa,
g0 = 9.80665 m/s^2, and R the specific gas constant (a leaf of :class:`Atmosphere`).
Density is ``rho = p / (R T)`` (eq. 42), speed of sound ``a = sqrt(gamma R T)`` (eq. 50),
viscosity by Sutherland's law ``mu = beta T^1.5 / (T + S)`` with beta = 1.458e-6 kg/(m s K^0.5),
S = 110.4 K (eq. 51).

``T`` is the standard's molecular-scale temperature T_M. Below 80 km it is the kinetic
temperature; between 80 and 86 km the kinetic temperature is ``T_M M/M0``, lower by at most
4.2e-4 relative (Table 8, M/M0 = 0.999579 at 86 km). p, rho and a depend on T_M only (T/M = T_M/M0
in eqs. 42 and 50), so only mu would change, by about 3e-4; we ignore this.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from oracles.interp import count_at_or_below
from sixdof_jax._checks import concrete_or_none, f64
from sixdof_jax._config import require_x64
from sixdof_jax._pytree import pytree_dataclass, static

Array = Any

# US76 constants (NOAA-S/T 76-1562, Table 2 and Table 4).
G0_M_S2 = 9.80665
R0_M = 6356766.0  # effective Earth radius for geopotential altitude (eq. 18)
P0_US76_PA = 101325.0
T0_US76_K = 288.15
R_US76_J_KGK = 287.05287  # ICAO 1993 value (R* / 28.964420); R* / 28.9644 would be 287.05307
SUTHERLAND_BETA = 1.458e-6  # kg / (m s K^0.5)
SUTHERLAND_S_K = 110.4

# Layer table in geopotential altitude. The last row is not a US76 layer: above the 84.852 km'
# top we continue isothermally at the top temperature so the model is defined everywhere.
_H_BASE_M = np.array([0.0, 11.0e3, 20.0e3, 32.0e3, 47.0e3, 51.0e3, 71.0e3, 84.852e3])
_LAPSE_K_M = np.array([-6.5, 0.0, 1.0, 2.8, 0.0, -2.8, -2.0, 0.0]) * 1e-3
_T_BASE_K = T0_US76_K + np.concatenate(
    [[0.0], np.cumsum(_LAPSE_K_M[:-1] * np.diff(_H_BASE_M))]
)


def _ln_base_pressure_ratios(R):
    """ln(p_b / p0) at each layer base for gas constant R, chained from the formulas."""
    out = [0.0]
    for T_b, L, dH in zip(_T_BASE_K[:-1], _LAPSE_K_M[:-1], np.diff(_H_BASE_M)):
        if L == 0.0:
            out.append(out[-1] - G0_M_S2 * dH / (R * T_b))  # (33b)
        else:
            out.append(out[-1] - G0_M_S2 / (R * L) * np.log1p(L * dH / T_b))  # (33a)
    return np.array(out)


_LN_P_BASE_RATIO = _ln_base_pressure_ratios(R_US76_J_KGK)

_ATM_MODELS = ("constant", "us76", "exponential")


def _check_model(owner: str, model: str, accepted: tuple[str, ...]) -> None:
    if model not in accepted:
        raise ValueError(f"{owner}: model={model!r} is not one of {', '.join(map(repr, accepted))}")


_concrete = concrete_or_none


def _check_positive(name: str, x) -> None:
    v = _concrete(x)
    if v is not None and not np.all(v > 0.0):
        raise ValueError(f"{name} must be > 0 (physical), got {x!r}")



@pytree_dataclass
class Atmosphere:
    """Atmosphere model and its parameters.

    Attributes:
        model: static; ``"constant"``, ``"us76"`` or ``"exponential"``.
        p0_Pa: constant: the pressure; exponential: the pressure at h = 0.
        T0_K: constant and exponential (isothermal) temperature.
        H_m: exponential scale height; rho and p go as ``exp(-h / H)``.
        gamma: ratio of specific heats (all models).
        R_J_kgK: specific gas constant (all models; US76 chains its base pressures with it).
        rho_scale: multiplies the model's density (1 = nominal), a Monte Carlo dispersion.
        T_scale: multiplies the model's temperature (1 = nominal): speed of sound and
            viscosity follow it; the density is ``rho_scale p / (R T_scale T)``. Density and
            temperature are dispersed independently, as atmosphere dispersion models do, so
            with ``rho_scale != 1`` the air no longer satisfies ``p = rho R T`` exactly.

    ``us76`` ignores ``p0_Pa``, ``T0_K`` and ``H_m`` (its sea level is the standard's).

    Build through the classmethods: they check values. The plain constructor checks only
    ``model``, because JAX rebuilds this object with tracers, cotangents and ``in_axes``
    markers as leaves, where a value check would be wrong.
    """

    model: str = static("us76")
    p0_Pa: Array = P0_US76_PA
    T0_K: Array = T0_US76_K
    H_m: Array = 7200.0
    gamma: Array = 1.4
    R_J_kgK: Array = R_US76_J_KGK
    rho_scale: Array = 1.0
    T_scale: Array = 1.0

    def __post_init__(self):
        _check_model("Atmosphere", self.model, _ATM_MODELS)

    @classmethod
    def constant(cls, p_Pa, T_K) -> "Atmosphere":
        """Uniform air at pressure ``p_Pa`` and temperature ``T_K``."""
        _check_positive("p_Pa", p_Pa)
        _check_positive("T_K", T_K)
        return cls(model="constant", p0_Pa=f64(p_Pa), T0_K=f64(T_K))

    @classmethod
    def us76(cls) -> "Atmosphere":
        """US Standard Atmosphere 1976."""
        return cls(model="us76")

    @classmethod
    def exponential(cls, p0_Pa=P0_US76_PA, T0_K=T0_US76_K, H_m=7200.0) -> "Atmosphere":
        """Isothermal exponential atmosphere: ``rho = p0 / (R T0) exp(-h / H_m)``."""
        _check_positive("p0_Pa", p0_Pa)
        _check_positive("T0_K", T0_K)
        _check_positive("H_m", H_m)
        return cls(model="exponential", p0_Pa=f64(p0_Pa), T0_K=f64(T0_K), H_m=f64(H_m))

    @classmethod
    def sea_level(cls) -> "Atmosphere":
        """Constant air at US76 sea level (101325 Pa, 288.15 K)."""
        return cls.constant(P0_US76_PA, T0_US76_K)


class AirState(NamedTuple):
    """Local air properties (each a scalar for a scalar altitude)."""

    rho: Array  # density [kg/m^3]
    p: Array  # static pressure [Pa]
    T: Array  # temperature [K]
    a: Array  # speed of sound sqrt(gamma R T) [m/s]
    mu: Array  # dynamic viscosity, Sutherland [Pa s]


def geopotential_altitude(h_m, r0_m=R0_M):
    """Geopotential altitude ``H = r0 h / (r0 + h)`` [m'] from geometric ``h_m`` (US76 eq. 18)."""
    return r0_m * h_m / (r0_m + h_m)


def _layer_log_pressure(T_b, L, dH, R):
    """``ln(p / p_b)`` at ``dH`` above a layer base, US76 eqs. (33a) (L != 0) and (33b) (L == 0).

    A logarithm, so that the base pressure's exponential and this one are one ``exp`` (and
    the two branches' two): this runs at every RK4 stage."""
    iso = L == 0.0
    # Double where: the power-law branch is evaluated in isothermal layers too, and its
    # 1/L would put NaN into gradients even though the value is discarded.
    L_safe = jnp.where(iso, 1.0, L)
    # (33a) as -g0/(R L) log1p(L dH / T_b); (33b) as -g0 dH / (R T_b)
    return jnp.where(iso, -G0_M_S2 * dH / (R * T_b),
                     -G0_M_S2 / (R * L_safe) * jnp.log1p(L * dH / T_b))


def _us76_p_T(h_m, R):
    H = geopotential_altitude(h_m)
    # Base pressures: every layer's ln(p_b/p0) is proportional to 1/R (eqs. 33a, 33b), so
    # it is tabulated once for the standard R and scaled here, and still exact and
    # differentiable in the leaf R.
    # Layer index: base <= H < next base; below 0 stays in layer 0, above the top in the last.
    # (count_at_or_below: no search loop at every RK4 stage)
    H_bases = jnp.asarray(_H_BASE_M)
    i = count_at_or_below(H_bases[1:], H, jnp)
    H_b, T_b, L = H_bases[i], jnp.asarray(_T_BASE_K)[i], jnp.asarray(_LAPSE_K_M)[i]
    ln_p_b = jnp.asarray(_LN_P_BASE_RATIO)[i] * (R_US76_J_KGK / R)  # ln(p_b / p0)
    T = T_b + L * (H - H_b)  # eq. (23)
    return P0_US76_PA * jnp.exp(ln_p_b + _layer_log_pressure(T_b, L, H - H_b, R)), T


def air_state(atm: Atmosphere, h_m) -> AirState:
    """Air state at geometric altitude ``h_m`` [m] (scalar; jit/vmap/grad-able).

    Arguments:
        atm: the :class:`Atmosphere`.
        h_m: geometric altitude [m], shape ``()``.

    Returns:
        :class:`AirState` with ``rho = p / (R T)``, ``a = sqrt(gamma R T)`` and Sutherland ``mu``.

    Models:
        * ``constant``: ``p = p0``, ``T = T0`` at every altitude.
        * ``exponential``: ``p = p0 exp(-h/H)``, ``T = T0``, so ``rho = p0/(R T0) exp(-h/H)``.
        * ``us76``: US Standard Atmosphere 1976 (module docstring), standard between 0 and
          86 km geometric. Below 0 the first layer continues (the standard's tables go down to
          -5 km with it); above the 84.852 km' top (86 km geometric) the air continues
          isothermally at the top temperature, 186.946 K, with eq. (33b). Derivatives are
          finite everywhere; at a layer base they are those of the layer above.
    """
    require_x64()
    h_m = f64(h_m)
    if callable(atm):  # a model object of its own (env/atmosphere_table.py: TableAtmosphere)
        return atm(h_m)
    R = atm.R_J_kgK
    if atm.model == "us76":
        p, T = _us76_p_T(h_m, R)
    elif atm.model == "exponential":
        p = atm.p0_Pa * jnp.exp(-h_m / atm.H_m)
        T = atm.T0_K + jnp.zeros_like(h_m)
    else:  # constant
        p = atm.p0_Pa + jnp.zeros_like(h_m)
        T = atm.T0_K + jnp.zeros_like(h_m)
    T = T * atm.T_scale  # dispersion scales (1.0 nominal)
    return AirState(
        rho=atm.rho_scale * p / (R * T),
        p=p,
        T=T,
        a=jnp.sqrt(atm.gamma * R * T),
        mu=SUTHERLAND_BETA * T * jnp.sqrt(T) / (T + SUTHERLAND_S_K),  # T^1.5 without pow
    )
