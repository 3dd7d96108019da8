"""What an aerodynamic oracle receives and returns (``docs/oracles.md``).

numpy + standard library only. The JAX side builds these records from the vehicle state;
an oracle (a surrogate, a table, a CFD wrapper) turns them into the six body-axis
coefficients about the CG.

Conventions (POST2 body axes): axial C_A (positive aft), side C_Y (+y_B), normal C_N
(positive along -z_B); rolling, pitching, yawing moments C_LL, C_M, C_LN about the CG in B.
Force ``F_B = Q S [-C_A, C_Y, -C_N]``, moment ``M_B = Q S L [C_LL, C_M, C_LN]``.
Rates are nondimensional: ``p_hat = p L / (2 V)`` (likewise q_hat, r_hat).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Optional, Protocol, runtime_checkable

COEFFICIENT_NAMES = ("C_A", "C_Y", "C_N", "C_LL", "C_M", "C_LN")

# Oracle status codes: the one definition, used by the oracle side and by the JAX side
# (``sixdof_jax.aero.base`` re-exports them).
STATUS_OK = 0  #: coefficients valid
STATUS_OUT_OF_RANGE = 1  #: evaluated at a clamped condition (outside the model's range)
STATUS_FAILED = 2  #: the oracle failed; the coefficients are not usable
STATUS_NAMES = ("ok", "out_of_range", "failed")


class FlightCondition(NamedTuple):
    """Flight condition of one vehicle at one instant (SI units, radians).

    A NamedTuple, hence a JAX pytree on the JAX side and plain floats on the oracle side.
    """

    mach: Any  #: Mach number V / a
    alpha: Any  #: angle of attack atan2(w, u) of the air-relative velocity in B [rad]
    beta: Any  #: sideslip asin(v / V) [rad]
    alpha_t: Any  #: total angle of attack acos(u / V) [rad]
    Q: Any  #: dynamic pressure 0.5 rho V^2 [Pa]
    rho: Any  #: air density [kg/m^3]
    a: Any  #: speed of sound [m/s]
    V: Any  #: air-relative speed [m/s]
    Re: Any  #: Reynolds number rho V L / mu (L = reference length)
    p_hat: Any  #: p L / (2 V)
    q_hat: Any  #: q L / (2 V)
    r_hat: Any  #: r L / (2 V)


FLIGHT_CONDITION_FIELDS = FlightCondition._fields


def direction(fc, v_air_B=None, xp=None):
    """``(v/V, w/V)`` = ``(sin β, cos β sin α)``, the air-relative velocity's direction in B
    (the form the coefficient models are written in).

    From the angles of ``fc``; or, when the caller knows the air-relative body velocity
    ``v_air_B = (u, v, w)`` that ``fc`` was formed from (the JAX propagator passes it in
    ``AeroContext.v_air_B``), from its components: the same numbers to round-off for one
    division instead of the five transcendental functions of α, β and their sines and
    cosines (docs/speed.md, "What the step is made of").
    Zero at zero airspeed, with zero derivatives there. ``xp``: ``numpy`` (default) or
    ``jax.numpy``.
    """
    if xp is None:
        import numpy as xp
    if v_air_B is None:
        beta = xp.asarray(fc.beta)
        return xp.sin(beta), xp.cos(beta) * xp.sin(xp.asarray(fc.alpha))
    V = xp.asarray(fc.V)
    moving = V > 0.0
    inv_V = xp.where(moving, 1.0 / xp.where(moving, V, 1.0), 0.0)
    return v_air_B[1] * inv_V, v_air_B[2] * inv_V


class OracleRequest(NamedTuple):
    """One step's question to an oracle (numpy values on the oracle side).

    ``pose`` is present when the propagator runs the CFD frame chain
    (:func:`sixdof_jax.env.frames.cfd_pose`): a dict of arrays ``R_OF`` (3, 3), ``omega_rel_F``,
    ``r_O``, ``r_g_O``, ``v_g_O`` (dimensional, SI) and their nondimensional ``*_nd``
    versions plus ``t_nd``. ``jets`` holds the plenum ratios ``PR``, ``TR`` (eqs 26–27: the
    plenum total pressure and the total temperature over the freestream static values, arrays
    of shape (n_jets,) or (k, n_jets), one row per flow-solver substep) when the vehicle has jets.

    For Δt = k·Δt_fs, ``substeps`` holds the k substep poses: ``T_nd`` (k, 4, 4) grid → O
    homogeneous transforms in grid units (FUN3D's ``input_rigid_transform`` form) and
    ``t_nd`` (k,). The coupled driver (``sixdof_jax/cfd/coupled.py``) sends the same data
    inside ``pose`` as ``sub_T_nd``, ``sub_t_nd``, ``jet_PR``, ``jet_TR`` (and more
    ``sub_*``/``jet_*`` keys), because the callback bridge forwards only ``pose``;
    ``oracles/fun3d/request.py`` reads either form. Both fields are optional (default None),
    so older oracles and requests are unaffected.
    """

    t: float  #: time [s]
    step: int  #: step index n: the oracle answers for X(t_n)
    dt: float  #: propagator step Δt [s]
    fc: FlightCondition
    pose: Optional[dict] = None
    jets: Optional[dict] = None
    substeps: Optional[dict] = None


class OracleReply(NamedTuple):
    """An oracle's answer: the six coefficients in B about the CG, a status, diagnostics."""

    C: Any  #: (6,) ``(C_A, C_Y, C_N, C_LL, C_M, C_LN)``
    status: int = STATUS_OK  #: one of the ``STATUS_*`` codes above
    diagnostics: Optional[dict] = None  #: e.g. CFD residual, iterations


@runtime_checkable
class Oracle(Protocol):
    """What the callback bridge needs from an oracle object.

    ``evaluate`` is required. ``jacobian`` is optional: ``dC/d(fc)``, shape (6, 12) in the
    order of :data:`FLIGHT_CONDITION_FIELDS`; without it the bridge differentiates
    ``evaluate`` by central finite differences, which is only valid for a *stateless* oracle
    (a surrogate or a table). A stateful oracle (a CFD solver) sets ``stateless = False`` and
    either supplies ``jacobian`` or is not differentiable.
    """

    def evaluate(self, request: OracleRequest) -> OracleReply: ...
