"""Thrust: a motor's force and moment on the body, its mass flow, and burnout by dry mass.

Two thrust models, both pytrees whose every number is a leaf (dispersed, fitted or
differentiated like any other), and the vehicle that carries one (``docs/propulsion.md``):

* :class:`ThrustCurve`: thrust ``F(τ)`` and mass flow ``ṁ(τ) ≥ 0`` tabulated in the time since
  ignition ``τ = t − t_ign``, piecewise linear between the rows, zero outside them. The
  propellant burnt by ``τ`` is the exact integral of the piecewise-linear ``ṁ`` (a quadratic
  on each interval), so the mass is exact at any time, not integrated.
* :class:`ThrustTable`: thrust tabulated in Mach number and/or altitude (multilinear, held at
  the table's edges), with a constant mass flow from ignition on.

The thrust on the body (both models)::

    T = max(0, F + A_e (p_e − p_∞(h)))        nozzle-exit pressure correction
    F_T,B = T e_B,   M_T,B = r_B × F_T,B       about the CG, body axes

with ``e_B`` the unit thrust direction and ``r_B`` the point of application from the CG. With
``A_e = 0`` the tabulated thrust is used as it is; ``p_e = 0`` makes the table a vacuum thrust
(``T = F_vac − A_e p_∞``); ``p_e = 101325 Pa`` a sea-level one.

:class:`PropelledVehicle` burns until the propellant ``m − m_dry`` is spent (burnout by dry
mass) or the curve ends, whichever is first; then ``T = 0``, ``ṁ = 0`` and the mass stays
``m_dry``. Its inertia goes linearly with the burnt mass from ``I_B`` to ``I_dry``.

Equations of motion (:mod:`sixdof_jax.core.eom`): the thrust is the exhaust's force on the
body, the momentum flux ``ṁ v_e`` included, so for a propelled vehicle eq. (1) is
``m v̇_B = F_aero + F_T + m g − m ω × v_B`` without the ``−ṁ v_B`` term of the paper's
``d(m v)/dt`` form (that term is the momentum of mass left at rest; with it a rocket in
vacuum would gain ``v_e (m_0 − m)/m`` instead of Tsiolkovsky's ``v_e ln(m_0/m)``,
``tests/core/test_propulsion.py``). Eq. (3) keeps its ``−İ_B ω`` term; jet damping is not
modelled.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.core.vehicle import Vehicle

__all__ = ["ThrustCurve", "ThrustTable", "PropelledVehicle", "thrust_B"]


def _segment(xp, x):
    """(index i of the interval [xp[i], xp[i+1]] holding ``x``, clipped to the table)."""
    return jnp.clip(jnp.searchsorted(xp, x, side="right") - 1, 0, xp.shape[0] - 2)


def _interp_zero(x, xp, fp):
    """Piecewise-linear ``fp`` at ``x``, zero outside ``[xp[0], xp[-1]]``."""
    return jnp.interp(x, xp, fp, left=0.0, right=0.0)


def _interp_held(x, xp):
    """(index, weight) of ``x`` in the breakpoints ``xp``: linear, held outside."""
    i = _segment(xp, x)
    w = jnp.clip((x - xp[i]) / (xp[i + 1] - xp[i]), 0.0, 1.0)
    return i, w


@pytree_dataclass
class ThrustCurve:
    """Thrust and mass flow tabulated in the time since ignition (module docstring).

    Attributes:
        t_s: (n,) times since ignition [s], n ≥ 2, strictly increasing, ≥ 0.
        F_N: (n,) thrust [N] (≥ 0) at those times.
        mdot_kg_s: (n,) mass flow out of the vehicle [kg/s] (≥ 0): tabulated, or ``F/(g0
            Isp)`` (the case reader, :mod:`sixdof_jax.io.thrust`).
        p_e_Pa: nozzle-exit pressure [Pa], a scalar or (n,) at the times ``t_s``.
        A_e_m2: nozzle-exit area [m²] (0: no pressure correction).
        e_B: (3,) unit thrust direction in body axes.
        r_B_m: (3,) point of application from the CG in body axes [m].
        t_ign_s: ignition time [s] (the run's clock).
    """

    t_s: jax.Array
    F_N: jax.Array
    mdot_kg_s: jax.Array
    p_e_Pa: jax.Array = 0.0
    A_e_m2: jax.Array = 0.0
    e_B: jax.Array = None  # type: ignore[assignment]
    r_B_m: jax.Array = None  # type: ignore[assignment]
    t_ign_s: jax.Array = 0.0

    def consumed(self, t):
        """Propellant burnt by ``t`` [kg]: ``∫ ṁ dτ``, exact for the piecewise-linear ṁ."""
        ts, md = self.t_s, self.mdot_kg_s
        h = jnp.diff(ts)
        cum = jnp.concatenate([jnp.zeros(1), jnp.cumsum(0.5 * h * (md[1:] + md[:-1]))])
        tau = t - self.t_ign_s
        i = _segment(ts, tau)
        s = jnp.clip(tau - ts[i], 0.0, h[i])
        return cum[i] + md[i] * s + 0.5 * (md[i + 1] - md[i]) / h[i] * s * s

    def total(self):
        """Propellant the whole curve burns [kg]."""
        return jnp.sum(0.5 * jnp.diff(self.t_s) * (self.mdot_kg_s[1:] + self.mdot_kg_s[:-1]))

    def active(self, t):
        """True within the curve's times."""
        tau = t - self.t_ign_s
        return (tau >= self.t_s[0]) & (tau <= self.t_s[-1])

    def flow(self, t):
        """``ṁ`` out of the vehicle at ``t`` [kg/s] (≥ 0; before burnout by dry mass)."""
        return _interp_zero(t - self.t_ign_s, self.t_s, self.mdot_kg_s)

    def force(self, t, ad):
        """``F + A_e (p_e − p_∞)`` at ``t`` (before clipping at 0 and burnout) [N]."""
        tau = t - self.t_ign_s
        p_e = self.p_e_Pa
        if jnp.ndim(p_e) == 1:  # a column of the curve (static shape)
            p_e = jnp.interp(tau, self.t_s, p_e)
        return _interp_zero(tau, self.t_s, self.F_N) + self.A_e_m2 * (p_e - ad.air.p)


@pytree_dataclass
class ThrustTable:
    """Thrust tabulated in Mach number and/or altitude, with a constant mass flow.

    Attributes:
        mach: (n_M,) Mach breakpoints (strictly increasing), or None.
        alt_m: (n_h,) geodetic-altitude breakpoints [m] (strictly increasing), or None.
        F_N: thrust [N] on the grid: (n_M,), (n_h,) or (n_M, n_h); multilinear, held outside.
        mdot_kg_s: constant mass flow out [kg/s] (> 0) from ignition to burnout.
        p_e_Pa, A_e_m2, e_B, r_B_m, t_ign_s: as :class:`ThrustCurve`'s (``p_e_Pa`` a scalar).
    """

    F_N: jax.Array
    mdot_kg_s: jax.Array
    mach: jax.Array | None = None
    alt_m: jax.Array | None = None
    p_e_Pa: jax.Array = 0.0
    A_e_m2: jax.Array = 0.0
    e_B: jax.Array = None  # type: ignore[assignment]
    r_B_m: jax.Array = None  # type: ignore[assignment]
    t_ign_s: jax.Array = 0.0

    def consumed(self, t):
        """Propellant burnt by ``t`` [kg]: ``ṁ (t − t_ign)`` after ignition."""
        return self.mdot_kg_s * jnp.maximum(t - self.t_ign_s, 0.0)

    def total(self):
        """Propellant the table would burn: unbounded (it burns until the dry mass)."""
        return jnp.inf

    def active(self, t):
        """True from ignition on."""
        return t >= self.t_ign_s

    def flow(self, t):
        """``ṁ`` out of the vehicle [kg/s] (before burnout by dry mass)."""
        return jnp.where(self.active(t), self.mdot_kg_s, 0.0)

    def force(self, t, ad):
        """Tabulated ``F(M, h) + A_e (p_e − p_∞)`` [N] (before clipping and burnout)."""
        F = self.F_N
        axes = [(bp, q) for bp, q in ((self.mach, ad.fc.mach), (self.alt_m, ad.alt))
                if bp is not None]
        if len(axes) == 1:
            i, w = _interp_held(axes[0][1], axes[0][0])
            F = F[i] + w * (F[i + 1] - F[i])
        else:
            (i, wi), (j, wj) = (_interp_held(q, bp) for bp, q in axes)
            lo = F[i, j] + wj * (F[i, j + 1] - F[i, j])
            hi = F[i + 1, j] + wj * (F[i + 1, j + 1] - F[i + 1, j])
            F = lo + wi * (hi - lo)
        return F + self.A_e_m2 * (self.p_e_Pa - ad.air.p)


@pytree_dataclass
class PropelledVehicle(Vehicle):
    """A vehicle with a motor (module docstring): :class:`Vehicle`'s fields, whose ``m_kg``
    and ``I_B_kg_m2`` are the masses before ignition, plus:

    Attributes:
        thrust: a :class:`ThrustCurve` or :class:`ThrustTable`.
        m_dry_kg: the mass at burnout [kg], < ``m_kg``.
        I_dry_B_kg_m2: (3, 3) inertia at burnout, or None (the inertia stays ``I_B_kg_m2``).
    """

    thrust: object = None
    m_dry_kg: jax.Array = None  # type: ignore[assignment]
    I_dry_B_kg_m2: jax.Array | None = None

    burns = True

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, thrust, m_dry_kg, I_dry_B_kg_m2=None):
        """``vehicle`` (a constant-mass :class:`Vehicle`) with the motor ``thrust``."""
        f = lambda v: None if v is None else jnp.asarray(v, dtype=float)  # noqa: E731
        return cls(m_kg=vehicle.m_kg, I_B_kg_m2=vehicle.I_B_kg_m2, S_m2=vehicle.S_m2,
                   L_m=vehicle.L_m, L_axes_m=vehicle.L_axes_m, thrust=thrust,
                   m_dry_kg=f(m_dry_kg), I_dry_B_kg_m2=f(I_dry_B_kg_m2))

    def _on(self, t):
        """True while the motor burns: within the curve and before the dry mass."""
        return self.thrust.active(t) & (self.thrust.consumed(t) < self.m_kg - self.m_dry_kg)

    def mass(self, t):
        """``m − ∫ṁ``, held at ``m_dry_kg`` after burnout."""
        return jnp.maximum(self.m_kg - self.thrust.consumed(t), self.m_dry_kg)

    def mass_rate(self, t):
        """``ṁ`` (eq. 1, negative: mass flows out) before burnout, 0 after."""
        return jnp.where(self._on(t), -self.thrust.flow(t), 0.0)

    def _burnt_fraction_rate(self):
        """``(I_dry − I_B)/(m − m_dry)``: the inertia change per kg burnt. -> (3, 3)."""
        I = self.I_B_kg_m2
        I = jnp.diag(I) if I.ndim == 1 else I
        return (self.I_dry_B_kg_m2 - I) / (self.m_kg - self.m_dry_kg)

    def inertia(self, t):
        """``I_B + (I_dry − I_B)(m − m(t))/(m − m_dry)``; constant without ``I_dry``."""
        if self.I_dry_B_kg_m2 is None:
            return self.I_B_kg_m2
        I = self.I_B_kg_m2
        I = jnp.diag(I) if I.ndim == 1 else I
        return I + self._burnt_fraction_rate() * (self.m_kg - self.mass(t))

    def inertia_rate(self, t):
        """``İ_B`` (eq. 3): ``(I_dry − I_B)/(m − m_dry) (−ṁ)``. -> (3, 3)."""
        if self.I_dry_B_kg_m2 is None:
            return jnp.zeros((3, 3))
        return self._burnt_fraction_rate() * (-self.mass_rate(t))

    def thrust_loads(self, t, ad):
        """``(F_T,B, M_T,B)`` [N, N m about the CG, body axes] at ``t`` (module docstring);
        ``ad``: the :class:`~sixdof_jax.core.airdata.AirData` (ambient pressure, Mach,
        altitude)."""
        T = jnp.where(self._on(t), jnp.maximum(self.thrust.force(t, ad), 0.0), 0.0)
        F = T * self.thrust.e_B
        return F, jnp.cross(self.thrust.r_B_m, F)


def thrust_B(model, x, t):
    """The thrust force and moment ``(F_T,B, M_T,B)`` of ``model``'s vehicle at state ``x``
    and time ``t`` (zeros for a vehicle without a motor): for outputs and checks."""
    from sixdof_jax.core.airdata import air_data

    veh = model.vehicle
    if not isinstance(veh, PropelledVehicle):
        return jnp.zeros(3), jnp.zeros(3)
    return veh.thrust_loads(t, air_data(model, x, t, model.rates))
