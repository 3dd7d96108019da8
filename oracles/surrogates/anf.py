"""Army-Navy Basic Finner (ANF) surrogate: range-measured coefficients, smooth in Mach.

Built on the DREV aeroballistic-range 6-DOF multiple-fit group values (Dupuis & Hathaway,
DREV-TM-9703, 1997, Table IX, as transcribed; ``oracles/data/anf/``). Per radian, reference
length d = 30 mm, reference area pi d^2/4, moments about the CG 5.5 d from the nose, rates
p_hat = p d / (2V). Formulas, sign derivation, sources and limits: ``docs/surrogates.md``.

With the air-relative velocity direction in B, ``v/V = sin(beta)``, ``w/V = cos(beta) sin(alpha)``
and ``sin^2(alpha_t) = (v/V)^2 + (w/V)^2`` (exact, and smooth at alpha_t = 0)::

    C_A  = C_X0(M) + C_Xd2(M) sin^2(alpha_t)
    C_Y  = -C_Na(M) v/V                 C_N  = C_Na(M) w/V
    C_LL = C_lp(M) p_hat
    C_M  =  C_ma(M) w/V + C_mq(M) q_hat C_LN = -C_ma(M) v/V + C_mq(M) r_hat

Each X(M) is the monotone cubic (PCHIP) through the Table IX nodes; C_Xd2 is converted from the
published quadratic *drag* C_Ddelta^2 (see :func:`default_params`). Outside ``MACH_RANGE`` Mach
is clamped and ``out_of_range`` is set; so it is when alpha_t exceeds ``ALPHA_T_MAX``.
"""

from __future__ import annotations

import csv
import io
import math
from importlib import resources
from typing import Any, NamedTuple

import numpy

from oracles.interface import direction
from oracles import interp

TABLE_IX = "anf_drev_table_ix_multifit.csv"


def read_table(name: str) -> list[dict[str, str]]:
    """Rows of a packaged ANF CSV (``#`` comment lines skipped) as dicts of strings."""
    text = (resources.files("oracles") / "data" / "anf" / name).read_text(encoding="utf-8")
    lines = [ln for ln in io.StringIO(text) if not ln.lstrip().startswith("#")]
    return list(csv.DictReader(lines))


_ROWS = read_table(TABLE_IX)
MACH_NODES = numpy.array([float(r["mach"]) for r in _ROWS])  #: Table IX Mach groups
_NODES = {
    key: numpy.array([float(r[col]) for r in _ROWS])
    for key, col in (("C_X0", "CX0"), ("C_Na", "CNa"), ("C_ma", "Cma"),
                     ("C_mq", "cmq_sum"), ("C_lp", "Clp"))
}

#: Published quadratic drag C_D = C_D0 + C_Ddelta2 delta^2 (DREV-TM-9703 Table VII, two shots,
#: quoted in the header of anf_drev_table_vii_linear.csv): (Mach, C_Ddelta2).
CD_DELTA2 = ((1.056, 23.14), (2.348, 15.21))

#: Range of validity: the Mach span of the range data all coefficients come from.
MACH_RANGE = (float(MACH_NODES[0]), float(MACH_NODES[-1]))
#: Largest total angle of attack the small-yaw range fits are trusted to (out_of_range beyond).
ALPHA_T_MAX = math.radians(10.0)

_D_M = 0.030
REFERENCE = {
    "d_m": _D_M,  # reference diameter
    "L_m": _D_M,  # reference length for moments and rate nondimensionalization
    "S_m2": math.pi * _D_M**2 / 4.0,
    "x_cg_over_d": 5.5,
    "x_cg_from_nose_m": 5.5 * _D_M,
}

#: 1-sigma shot-to-shot scatter of the range fits, relative (data README).
RELATIVE_SIGMA = {"C_X0": 0.03, "C_Na": 0.03, "C_ma": 0.02, "C_mq": 0.12, "C_lp": 0.04,
                  "C_Xd2": 0.5}


class Params(NamedTuple):
    """Node values of the ANF model (per radian). Arrays of shape (8,) at ``MACH_NODES``;
    ``C_Xd2`` has shape (2,) at the Mach numbers of ``CD_DELTA2``."""

    C_X0: Any  #: zero-yaw axial force
    C_Na: Any  #: normal-force slope
    C_ma: Any  #: pitching-moment slope about the CG (5.5 d)
    C_mq: Any  #: pitch damping sum C_mq + C_malpha_dot, rates q d / (2V)
    C_lp: Any  #: roll damping, rates p d / (2V)
    C_Xd2: Any  #: quadratic axial force, per sin^2(alpha_t)


def _pchip_np(m, key):
    mc, _ = interp.clamp(m, *MACH_RANGE, numpy)
    return float(interp.pchip(mc, MACH_NODES, _NODES[key], numpy))


def default_params() -> Params:
    """Table IX node values, and C_Xd2 converted from the published drag C_Ddelta^2.

    Range drag is along the flight path: C_D = C_A cos(alpha_t) + C_N sin(alpha_t). With
    C_A = C_X0 + C_Xd2 sin^2 and C_N = C_Na sin this is C_X0 + (C_Xd2 + C_Na - C_X0/2) sin^2
    + O(sin^4), so C_Xd2 = C_Ddelta2 - C_Na + C_X0/2 with this model's C_Na, C_X0 at that Mach
    (clamped to MACH_RANGE for M 1.056). That gives 5.10 and 4.85: nearly constant.
    """
    cxd2 = [cdd2 - _pchip_np(m, "C_Na") + 0.5 * _pchip_np(m, "C_X0") for m, cdd2 in CD_DELTA2]
    return Params(**{k: v.copy() for k, v in _NODES.items()}, C_Xd2=numpy.array(cxd2))


def uncertainty() -> Params:
    """1-sigma of each node value, absolute, same structure as :func:`default_params`.

    ``RELATIVE_SIGMA`` times |node|: 3 % C_X0 and C_Na, 2 % C_ma, 12 % C_mq, 4 % C_lp (the
    range fits' shot-to-shot scatter, data README) and 50 % C_Xd2 (a judgement: the two shots
    had mean-squared yaw of 0.3-0.4 deg^2, where the quadratic term changes the drag by ~0.3 %).
    How to correlate the nodes is the user's choice (one draw per field keeps each curve's shape).
    """
    p = default_params()
    return Params(*(RELATIVE_SIGMA[k] * numpy.abs(v) for k, v in zip(Params._fields, p)))


class Tables(NamedTuple):
    """What :func:`coefficients` needs of :class:`Params` that does not change between calls:
    the five Table IX curves as one (8, 5) table with its PCHIP node slopes (one
    :func:`oracles.interp.pchip_slopes`), and the C_Xd2 end values. A NamedTuple of arrays,
    hence a JAX pytree: the same object serves numpy and JAX (:func:`prepare`)."""

    x: Any  #: (8,) the Mach nodes
    y: Any  #: (8, 5) node values of C_X0, C_Na, C_ma, C_mq, C_lp (``CURVES``)
    d: Any  #: (8, 5) their PCHIP slopes
    C_Xd2: Any  #: (2,) at the Mach numbers of ``CD_DELTA2``


#: the order of the Table IX curves in :class:`Tables` ``y`` and ``d``
CURVES = ("C_X0", "C_Na", "C_ma", "C_mq", "C_lp")


def prepare(params: Params, xp=numpy) -> Tables:
    """The :class:`Tables` of ``params`` in namespace ``xp``: the work :func:`coefficients`
    does once per call, done once (a host oracle keeps it; in JAX it is part of the trace, so
    derivatives with respect to the node values flow through the slopes)."""
    x = xp.asarray(MACH_NODES)
    # the five Table IX curves share their nodes: one (8, 5) PCHIP
    y = xp.stack([xp.asarray(getattr(params, k)) for k in CURVES], axis=1)
    return Tables(x=x, y=y, d=interp.pchip_slopes(x, y, xp), C_Xd2=xp.asarray(params.C_Xd2))


def coefficients(fc, params: Params, xp=numpy, v_air_B=None):
    """Six body-axis coefficients of one vehicle.

    Arguments:
        fc: :class:`oracles.interface.FlightCondition` with scalar fields; reads mach, alpha,
            beta, p_hat, q_hat, r_hat (alpha_t is recomputed from alpha and beta).
        params: :class:`Params` (numpy or JAX arrays).
        xp: array namespace, ``numpy`` or ``jax.numpy``.
        v_air_B: optional (u, v, w) air-relative body velocity that ``fc`` was formed from:
            then v/V and w/V come from it, not from alpha and beta
            (:func:`oracles.interface.direction`; the same values to round-off).

    Returns:
        ``(C, out_of_range)``: C of shape (6,) ordered (C_A, C_Y, C_N, C_LL, C_M, C_LN);
        out_of_range a bool scalar, True when Mach is outside ``MACH_RANGE`` (then evaluated at
        the clamped Mach), non-finite, or alpha_t > ``ALPHA_T_MAX``.
    """
    return evaluate(fc, prepare(params, xp), xp, v_air_B)


def evaluate(fc, tables: Tables, xp=numpy, v_air_B=None):
    """:func:`coefficients` from the :class:`Tables` of :func:`prepare` (the same arithmetic:
    ``coefficients(fc, p, xp) == evaluate(fc, prepare(p, xp), xp)``)."""
    mach, off_mach = interp.clamp(fc.mach, *MACH_RANGE, xp)
    c = dict(zip(CURVES, interp.hermite(mach, tables.x, tables.y, tables.d, xp)))
    cxd2 = tables.C_Xd2
    c_xd2 = interp.smoothstep(mach, CD_DELTA2[0][0], CD_DELTA2[1][0], cxd2[0], cxd2[1], xp)

    v_V, w_V = direction(fc, v_air_B, xp)
    sin2_at = v_V * v_V + w_V * w_V

    C = xp.stack([
        c["C_X0"] + c_xd2 * sin2_at,
        -c["C_Na"] * v_V,
        c["C_Na"] * w_V,
        c["C_lp"] * fc.p_hat,
        c["C_ma"] * w_V + c["C_mq"] * fc.q_hat,
        -c["C_ma"] * v_V + c["C_mq"] * fc.r_hat,
    ])
    off_alpha = xp.logical_not(sin2_at <= math.sin(ALPHA_T_MAX) ** 2)
    return C, off_mach | off_alpha
