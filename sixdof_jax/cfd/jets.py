"""Reaction-control jets on the JAX side: geometry, commands, the plenum ramp (eqs 25–27).

* :class:`Jets`: n jets with exit position (from the CG, B axes), exhaust direction, throat
  area, the gas (γ, R), reference (rated) plenum conditions ``p0_ref``, ``T0_ref``, the ramp
  rates ``k_p+``, ``k_p−`` and, for the FUN3D backend, the 7011 boundary index of each plenum.
* Commands: a :class:`Schedule` (open loop: piecewise-constant levels in time, the commanded
  total pressure ``max(level p0_ref, p_inf)`` and temperature ``T0_ref``) or any pure JAX
  function ``controller(t, x) -> (p0_cmd (n,), T0_cmd (n,))`` of the state (closed loop).
* Equation (25), the plenum total-pressure ramp, per flow-solver substep Δt_fs:
  ``p0 ← p0 + clip(p0_cmd − p0, −k_p− Δt_fs, +k_p+ Δt_fs)`` — the pressure slews towards the
  command at most at ``k_p+`` [Pa/s] up and ``k_p−`` [Pa/s] down. The total temperature is
  not ramped: ``T0 = T0_cmd``.
* Equations (26)–(27): ``PR_i = p0_i / p_inf``, ``TR_i = T0_i / T_inf`` (ratios to the
  freestream static values, what FUN3D's boundary condition 7011 takes).
* The jets' own pressure-and-momentum load (:func:`jet_loads`), from the isentropic nozzle of
  :mod:`oracles.jets`, is added by the propagator as an extra body load; the interaction of the
  plume with the body is the oracle's (the paper's accounting; docs/cfd.md).

An "off" jet is commanded to the ambient pressure: its plenum sits at ``p_inf`` (PR = 1), no
flow. The plenum starts at ``p0_init`` (default: ambient).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from oracles import jets as _nozzle
from oracles.interp import count_at_or_below
from sixdof_jax._pytree import pytree_dataclass, static

__all__ = ["Jets", "Schedule", "plenum_ramp", "ratios", "jet_loads", "commands"]


@pytree_dataclass
class Jets:
    """A set of n RCS jets (array leaves, SI).

    Attributes:
        r_B: (n, 3) nozzle exit positions from the CG, B axes [m].
        d_B: (n, 3) unit exhaust directions, B axes (the vehicle is pushed along −d_B).
        A_t_m2: (n,) throat (= exit) areas [m²].
        p0_ref_Pa: (n,) reference (rated) plenum total pressure [Pa].
        T0_ref_K: (n,) reference plenum total temperature [K].
        k_up_Pa_s: (n,) ramp rate limit up, k_p+ [Pa/s].
        k_down_Pa_s: (n,) ramp rate limit down, k_p− [Pa/s].
        gamma: ratio of specific heats of the jet gas.
        bc: FUN3D boundary indices (BC 7011) of the plenums, one per jet (static).
    """

    r_B: jax.Array
    d_B: jax.Array
    A_t_m2: jax.Array
    p0_ref_Pa: jax.Array
    T0_ref_K: jax.Array
    k_up_Pa_s: jax.Array
    k_down_Pa_s: jax.Array
    gamma: jax.Array
    bc: tuple = static(())

    @property
    def n(self) -> int:
        return self.A_t_m2.shape[-1]

    @classmethod
    def create(cls, *, r_B, d_B, A_t_m2, p0_ref_Pa, T0_ref_K, k_up_Pa_s, k_down_Pa_s,
               gamma=_nozzle.GAMMA_AIR, bc=()) -> "Jets":
        """Validated constructor (directions are normalized).

        Raises:
            ValueError: wrong shapes, a zero direction, or a non-positive area, rate or
                reference condition, naming the field.
        """
        r_B = np.atleast_2d(np.asarray(r_B, dtype=float))
        d_B = np.atleast_2d(np.asarray(d_B, dtype=float))
        n = r_B.shape[0]
        if r_B.shape != (n, 3) or d_B.shape != (n, 3):
            raise ValueError(f"r_B and d_B must be (n, 3); got {r_B.shape}, {d_B.shape}")
        norm = np.linalg.norm(d_B, axis=1)
        if np.any(norm == 0.0):
            raise ValueError("d_B: a jet direction is zero")
        vals = {}
        for name, v in (("A_t_m2", A_t_m2), ("p0_ref_Pa", p0_ref_Pa), ("T0_ref_K", T0_ref_K),
                        ("k_up_Pa_s", k_up_Pa_s), ("k_down_Pa_s", k_down_Pa_s)):
            a = np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()
            if not np.all(np.isfinite(a) & (a > 0)):
                raise ValueError(f"{name} must be finite and > 0 for every jet, got {a}")
            vals[name] = jnp.asarray(a)
        bc = tuple(int(b) for b in bc)
        if bc and len(bc) != n:
            raise ValueError(f"bc: one boundary index per jet ({n}), got {bc}")
        return cls(r_B=jnp.asarray(r_B), d_B=jnp.asarray(d_B / norm[:, None]),
                   gamma=jnp.asarray(float(gamma)), bc=bc, **vals)


@pytree_dataclass
class Schedule:
    """Open-loop command: level ``levels[i]`` (n,) from time ``t_s[i]`` on (piecewise constant).

    Before ``t_s[0]`` the jets are off (level 0). The commanded plenum total pressure is
    ``max(level p0_ref, p_inf)`` (off = ambient); the temperature is ``T0_ref``.
    """

    t_s: jax.Array
    levels: jax.Array

    def level(self, t):
        i = count_at_or_below(self.t_s, t, jnp) - 1  # the last t_s[i] <= t; -1 before
        lv = self.levels[jnp.clip(i, 0, self.levels.shape[0] - 1)]
        return jnp.where(i >= 0, lv, jnp.zeros_like(lv))


def commands(jets: Jets, controller: Any, t, x, p_inf):
    """``(p0_cmd, T0_cmd)`` (n,) each, from a :class:`Schedule` or a function ``controller(t, x)``."""
    if isinstance(controller, Schedule):
        p_cmd = jnp.maximum(controller.level(t) * jets.p0_ref_Pa, p_inf)
        return p_cmd, jets.T0_ref_K
    p_cmd, T_cmd = controller(t, x)
    return jnp.maximum(jnp.asarray(p_cmd, float), p_inf), jnp.asarray(T_cmd, float)


def plenum_ramp(jets: Jets, p0, p0_cmd, dt_fs):
    """Equation (25): one substep of the rate-limited plenum pressure. (n,) -> (n,)."""
    return p0 + jnp.clip(p0_cmd - p0, -jets.k_down_Pa_s * dt_fs, jets.k_up_Pa_s * dt_fs)


def ratios(p0, T0, p_inf, T_inf):
    """Equations (26)–(27): ``PR = p0/p_inf``, ``TR = T0/T_inf``."""
    return p0 / p_inf, T0 / T_inf


def jet_loads(jets: Jets, p0, p_inf):
    """The jets' own force and moment about the CG, B axes [N, N m] (isentropic nozzle)."""
    F = _nozzle.nozzle_thrust(p0, p_inf, jets.A_t_m2, jets.gamma, xp=jnp)
    return _nozzle.jet_loads_B(F, jets.r_B, jets.d_B, xp=jnp)
