"""SIAD ballistic-range model surrogate: a SYNTHETIC, representative blunt-body model.

No published SIAD coefficients were at hand (docs/design.md section 6). This model has the shape of
a 70-degree sphere-cone entry body's aerodynamics, with magnitudes set so that shot 2643 of the
seed paper (Ernst et al., Table 3) comes out right in its gross features: C_A near 1.4-1.5 at
Mach 2-4, and with the kg*mm^2 inertia reading (I_yy = 2.11e-6 kg m^2) and d = 25 mm, a pitch
frequency near 60 Hz. Where every number comes from: ``docs/surrogates.md``.

Reference length d (default 25 mm), area pi d^2/4, moments about the CG at x_cg/d = 0.161 from
the nose, rates p_hat = p d / (2V). With v/V = sin(beta), w/V = cos(beta) sin(alpha),
s2 = sin^2(alpha_t) = (v/V)^2 + (w/V)^2::

    C_A  = K Cp_max(M) + f_base 2/(gamma M^2) + C_A2 s2      (modified Newtonian + base)
    C_Y  = -C_Na v/V                      C_N  = C_Na w/V
    C_LL = C_lp p_hat
    C_M  =  (C_ma + C_m3 s2) w/V + C_mq q_hat
    C_LN = -(C_ma + C_m3 s2) v/V + C_mq r_hat

The moment is C_m(alpha_t) = C_ma sin(alpha_t) + C_m3 sin^3(alpha_t) resolved along the
crossflow; written as above it needs no sqrt, so it is smooth at alpha_t = 0.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy

from oracles.interface import direction
from oracles import interp

GAMMA = 1.4  #: ratio of specific heats of the range air
MACH_RANGE = (1.5, 4.5)  #: stated validity of this synthetic model (shots spanned Mach 2-4)
ALPHA_T_MAX = math.radians(25.0)  #: beyond the paper's 18.4 deg amplitude, with margin
D_M_DEFAULT = 0.025  #: reference diameter; not in the paper (docs/design.md section 6)
X_CG_OVER_D = 0.161  #: seed paper Table 2


def reference(d_m: float = D_M_DEFAULT) -> dict:
    """Aero reference quantities for a model of diameter ``d_m`` (a case parameter)."""
    return {
        "d_m": d_m,
        "L_m": d_m,
        "S_m2": math.pi * d_m**2 / 4.0,
        "x_cg_over_d": X_CG_OVER_D,
        "x_cg_from_nose_m": X_CG_OVER_D * d_m,
    }


REFERENCE = reference()


class Params(NamedTuple):
    """Parameters of the SIAD surrogate (scalars; per radian)."""

    K_fore: Any  #: forebody axial force / Cp_max (modified Newtonian shape factor)
    f_base: Any  #: base pressure deficit as a fraction of the vacuum limit 2/(gamma M^2)
    C_A2: Any  #: axial force change per sin^2(alpha_t)
    C_Na: Any  #: normal-force slope per sin(alpha_t)
    C_ma: Any  #: linear pitching-moment slope about the CG
    C_m3: Any  #: cubic pitching-moment term, per sin^3(alpha_t)
    C_mq: Any  #: pitch damping C_mq + C_malpha_dot, rates q d / (2V)
    C_lp: Any  #: roll damping, rates p d / (2V)


def default_params() -> Params:
    """Representative values; derivations in ``docs/surrogates.md``."""
    return Params(K_fore=0.80, f_base=0.25, C_A2=-1.3, C_Na=0.18, C_ma=-0.15, C_m3=0.075,
                  C_mq=-0.2, C_lp=-0.005)


def uncertainty() -> Params:
    """1-sigma of each parameter, absolute. A judgement for a synthetic model: wide enough that
    C_mq reaches the weakly undamped values blunt bodies can show, and C_m3 either sign."""
    return Params(K_fore=0.04, f_base=0.15, C_A2=0.4, C_Na=0.09, C_ma=0.03, C_m3=0.075,
                  C_mq=0.2, C_lp=0.005)


def cp_max(mach, gamma=GAMMA):
    """Stagnation pressure coefficient behind a normal shock (Rayleigh pitot formula), M > 1.

    ``Cp_max = (p02/p_inf - 1) 2/(gamma M^2)``,
    ``p02/p_inf = [(g+1)^2 M^2 / (4 g M^2 - 2(g-1))]^(g/(g-1)) (1 - g + 2 g M^2)/(g+1)``.
    """
    m2 = mach * mach
    ratio = ((gamma + 1.0) ** 2 * m2 / (4.0 * gamma * m2 - 2.0 * (gamma - 1.0))) ** (
        gamma / (gamma - 1.0)
    ) * (1.0 - gamma + 2.0 * gamma * m2) / (gamma + 1.0)
    return (ratio - 1.0) * 2.0 / (gamma * m2)


def coefficients(fc, params: Params, xp=numpy, v_air_B=None):
    """Six body-axis coefficients of one vehicle (the contract of
    :func:`oracles.surrogates.anf.coefficients`).

    Returns ``(C, out_of_range)``; out_of_range is True when Mach is outside ``MACH_RANGE``
    (evaluated at the clamped Mach), non-finite, or alpha_t > ``ALPHA_T_MAX``.
    """
    return evaluate(fc, prepare(params, xp), xp, v_air_B)


def prepare(params: Params, xp=numpy) -> Params:
    """The parameters as arrays of ``xp``: all :func:`evaluate` needs (nothing is tabulated;
    the same API as :func:`oracles.surrogates.anf.prepare`)."""
    return Params(*(xp.asarray(v) for v in params))


def evaluate(fc, p: Params, xp=numpy, v_air_B=None):
    """:func:`coefficients` from the prepared parameters of :func:`prepare`."""
    mach, off_mach = interp.clamp(fc.mach, *MACH_RANGE, xp)
    v_V, w_V = direction(fc, v_air_B, xp)
    s2 = v_V * v_V + w_V * w_V

    c_a0 = p.K_fore * cp_max(mach) + p.f_base * 2.0 / (GAMMA * mach * mach)
    c_m_over_sin = p.C_ma + p.C_m3 * s2  # C_m(alpha_t) / sin(alpha_t)
    C = xp.stack([
        c_a0 + p.C_A2 * s2,
        -p.C_Na * v_V,
        p.C_Na * w_V,
        p.C_lp * fc.p_hat,
        c_m_over_sin * w_V + p.C_mq * fc.q_hat,
        -c_m_over_sin * v_V + p.C_mq * fc.r_hat,
    ])
    off_alpha = xp.logical_not(s2 <= math.sin(ALPHA_T_MAX) ** 2)
    return C, off_mach | off_alpha
