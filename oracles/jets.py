"""Reaction-control jets: the isentropic-nozzle thrust and a jet-interaction surrogate.

numpy + standard library; the formulas take ``xp`` (numpy or ``jax.numpy``) so that the JAX
side (:mod:`sixdof_jax.cfd.jets`) and the oracle side share one definition.

Thrust of a convergent (sonic-throat) nozzle fed from a plenum at total pressure ``p0`` and
total temperature ``T0`` exhausting into ambient static pressure ``p_inf`` (ideal gas, ratio
of specific heats γ, isentropic flow to the exit, exit area = throat area ``A_t``):

* choked, ``p_inf <= p0 π*`` with ``π* = (2/(γ+1))^(γ/(γ−1))``: the exit is sonic at
  ``p* = p0 π*``; momentum flux ``ṁ V* = γ p* A_t`` and pressure thrust ``(p* − p_inf) A_t``,
  so ``F = A_t (p* (1 + γ) − p_inf)``;
* unchoked, ``p_inf < p0 < p_inf/π*``: the exit is subsonic at ``p_e = p_inf`` with
  ``M_e² = 2/(γ−1) ((p0/p_inf)^((γ−1)/γ) − 1)``, ``F = ṁ V_e = γ p_inf M_e² A_t``;
* ``p0 <= p_inf``: no flow, ``F = 0``.

The two branches meet at ``γ p_inf A_t`` (M_e = 1), so F is continuous in p0. The mass flow is
``ṁ = A_t p0 sqrt(γ/(R T0)) (2/(γ+1))^((γ+1)/(2(γ−1)))`` when choked (returned for the
bookkeeping; the vehicle's mass is not reduced).

Jet interaction (for surrogates, which know nothing of jets): the jet plume changes the
pressure on the body around it. The paper's accounting leaves that to the oracle (a CFD sees it
on the body surface) and puts the jet's own thrust in the propagator. The surrogate model here
is the usual amplification factor: the interaction force is ``(K_F − 1)`` times the jet's own
force and acts through the jet's position with moment ``(K_M − 1)`` times the jet's own moment,
so the total is ``K_F F_jet`` and ``K_M M_jet`` (K = 1: no interaction).
"""

from __future__ import annotations

import numpy as np

__all__ = ["critical_pressure_ratio", "nozzle_thrust", "mass_flow", "jet_loads_B",
           "interaction_loads_B", "GAMMA_AIR", "R_AIR"]

GAMMA_AIR = 1.4
R_AIR = 287.05287  #: J/(kg K), as the US76 atmosphere


def critical_pressure_ratio(gamma):
    """π* = p*/p0 = (2/(γ+1))^(γ/(γ−1))."""
    return (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))


def nozzle_thrust(p0, p_inf, A_t, gamma=GAMMA_AIR, xp=np):
    """Thrust of a sonic-throat nozzle [N] (module docstring). Broadcasts over jets."""
    pi_c = critical_pressure_ratio(gamma)
    ratio = xp.maximum(p0 / p_inf, 1.0)
    choked = A_t * (p0 * pi_c * (1.0 + gamma) - p_inf)
    Me2 = 2.0 / (gamma - 1.0) * (ratio ** ((gamma - 1.0) / gamma) - 1.0)
    unchoked = gamma * p_inf * Me2 * A_t
    return xp.where(p0 * pi_c >= p_inf, choked, xp.where(p0 > p_inf, unchoked, 0.0 * p0))


def mass_flow(p0, T0, A_t, gamma=GAMMA_AIR, R=R_AIR, xp=np):
    """Choked mass flow ``A_t p0 sqrt(γ/(R T0)) (2/(γ+1))^((γ+1)/(2(γ−1)))`` [kg/s]."""
    return A_t * p0 * xp.sqrt(gamma / (R * T0)) * (2.0 / (gamma + 1.0)) ** (
        (gamma + 1.0) / (2.0 * (gamma - 1.0)))


def jet_loads_B(F, r_B, d_B, xp=np):
    """The jets' own force and moment on the vehicle, B axes, about the CG.

    Arguments:
        F: (n,) thrust magnitudes [N]; r_B: (n, 3) exit positions from the CG [m];
        d_B: (n, 3) unit exhaust directions (where the gas goes; the vehicle is pushed along −d).

    Returns:
        ``(F_B, M_B)``, two (3,) arrays (sums over the jets).
    """
    f = -F[:, None] * d_B
    return f.sum(axis=0), xp.cross(r_B, f).sum(axis=0)


def interaction_loads_B(F, r_B, d_B, K_F, K_M, xp=np):
    """Surrogate jet-interaction load ``((K_F − 1) F_jet, (K_M − 1) M_jet)`` (module docstring)."""
    F_B, M_B = jet_loads_B(F, r_B, d_B, xp=xp)
    return (K_F - 1.0) * F_B, (K_M - 1.0) * M_B
