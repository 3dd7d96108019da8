"""Vehicle mass properties and aerodynamic reference quantities: two types.

:class:`Vehicle` has a constant mass and inertia; :class:`BurningVehicle` adds the mass flow
of paper eqs. (1) and (3) and its burnout. Which one a propagator sees is a property of the
type, so the ṁ and İ terms are formed only for a burning vehicle, whatever the values (a
traced, dispersed or differentiated mass is fine for either). :meth:`Vehicle.create`
validates the physics and picks the type from the arguments it is given.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._config import require_x64
from sixdof_jax._pytree import pytree_dataclass

__all__ = ["Vehicle", "BurningVehicle", "VehicleError", "DEFAULT_DRY_FRACTION"]

#: dry mass as a fraction of the initial mass when ``ṁ < 0`` and no ``m_dry_kg`` is given
DEFAULT_DRY_FRACTION = 0.01


class VehicleError(ValueError):
    """A vehicle that cannot exist; ``arg`` names the argument (``"I_B_kg_m2"``, ...)."""

    def __init__(self, arg: str, msg: str):
        self.arg, self.msg = arg, msg
        super().__init__(f"{arg}: {msg}")


def _finite_scalar(name: str, v) -> float:
    try:
        x = float(np.asarray(v))
    except (TypeError, ValueError):
        raise VehicleError(name, f"must be a number, got {v!r}") from None
    if not np.isfinite(x):
        raise VehicleError(name, f"must be finite, got {v!r}")
    return x


@pytree_dataclass
class Vehicle:
    """Constant mass properties and reference geometry.

    Attributes:
        m_kg: mass [kg].
        I_B_kg_m2: the inertia about the CG in B axes [kg m^2]: a (3, 3) tensor, or (3,)
            principal moments when B is the body's principal axes (as given to
            :meth:`create`; the equations of motion then divide instead of solving, a static
            choice by the array's shape). :meth:`inertia_tensor` is (3, 3) either way.
        S_m2: aerodynamic reference area [m^2].
        L_m: aerodynamic reference length (d for projectiles; Reynolds number) [m].
        L_axes_m: (3,) moment reference lengths per body axis, ``[b, c̄, b]`` (span for roll
            and yaw, chord for pitch, as in the NESC check cases); :meth:`create` fills it.
            They scale both the moments ``M_B = Q S L_axes C_mom`` and the rates
            ``p̂ = p b/(2V)``, ``q̂ = q c̄/(2V)``, ``r̂ = r b/(2V)``.
    """

    m_kg: jax.Array
    I_B_kg_m2: jax.Array
    S_m2: jax.Array
    L_m: jax.Array
    L_axes_m: jax.Array = None  # type: ignore[assignment]

    #: whether mass flows (a class property: the ṁ and İ terms are formed only when True)
    burns = False

    @classmethod
    def create(cls, *, m_kg, I_B_kg_m2, S_m2, L_m, b_m=None, c_m=None, mdot_kg_s=0.0,
               Idot_B_kg_m2_s=None, t_ref_s=0.0, m_dry_kg=None,
               I_dry_B_kg_m2=None) -> "Vehicle":
        """Validated constructor: every physical check of a vehicle, in one place.

        ``I_B_kg_m2`` may be a (3,) principal-moment vector (kept as (3,) for a constant
        mass: B is then the principal axes, whatever is later put in the leaf) or a full
        symmetric (3, 3) tensor (kept as (3, 3)); it must be positive definite and satisfy the triangle
        inequalities of a physical body (I_xx + I_yy >= I_zz and cyclic). Case files build
        vehicles through this too (:mod:`sixdof_jax.io.builders`).

        Returns a :class:`Vehicle` when no mass flows (``mdot_kg_s == 0`` and no inertia
        rate), else a :class:`BurningVehicle`. Mass flow (:class:`BurningVehicle`,
        "Burnout"): ``mdot_kg_s`` must be <= 0 (a vehicle that gains mass is not modelled).
        ``m_dry_kg`` must be in (0, m_kg]; with ``ṁ < 0`` and no ``m_dry_kg`` the dry mass
        defaults to ``DEFAULT_DRY_FRACTION`` (1 %) of ``m_kg``, a guard that keeps the mass
        positive, not a model: give the real one. The inertia flows until the same burnout
        time: give ``Idot_B_kg_m2_s`` or ``I_dry_B_kg_m2`` (then ``İ = (I_dry − I)/(t_b −
        t_ref)``), or both if they agree; the inertia at burnout must be a physical inertia
        (checked as ``I_B_kg_m2`` is). A non-zero ``Idot_B_kg_m2_s`` needs ``ṁ < 0``.

        Raises:
            VehicleError: a ``ValueError`` whose ``arg`` is the offending argument's name.
        """
        require_x64()
        m = _finite_scalar("m_kg", m_kg)
        if m <= 0.0:
            raise VehicleError("m_kg", f"must be > 0, got {m_kg!r}")
        I = _inertia("I_B_kg_m2", I_B_kg_m2)
        b_m = L_m if b_m is None else b_m
        c_m = L_m if c_m is None else c_m
        for name, v in (("S_m2", S_m2), ("L_m", L_m), ("b_m", b_m), ("c_m", c_m)):
            if not _finite_scalar(name, v) > 0.0:
                raise VehicleError(name, f"must be > 0, got {v!r}")
        mdot = _finite_scalar("mdot_kg_s", mdot_kg_s)
        if mdot > 0.0:
            raise VehicleError("mdot_kg_s", f"must be <= 0 (mass flows out; a vehicle that "
                                            f"gains mass is not modelled), got {mdot_kg_s!r}")
        _finite_scalar("t_ref_s", t_ref_s)
        if m_dry_kg is None:
            m_dry = m * DEFAULT_DRY_FRACTION if mdot < 0.0 else m
        else:
            m_dry = _finite_scalar("m_dry_kg", m_dry_kg)
            if not 0.0 < m_dry <= m:
                raise VehicleError("m_dry_kg", f"must be in (0, m_kg = {m!r}] kg, got "
                                               f"{m_dry_kg!r}")
        burn_s = (m_dry - m) / mdot if mdot < 0.0 else None  # t_b - t_ref
        Idot = None
        if Idot_B_kg_m2_s is not None:
            Idot = np.asarray(Idot_B_kg_m2_s, float)
            if Idot.shape == (3,):
                Idot = np.diag(Idot)
            if Idot.shape != (3, 3) or not np.all(np.isfinite(Idot)):
                raise VehicleError("Idot_B_kg_m2_s", f"must be a finite (3,) or (3, 3) array, "
                                                     f"got shape {Idot.shape}")
            if burn_s is None and np.any(Idot != 0.0):
                raise VehicleError("Idot_B_kg_m2_s", "a non-zero inertia rate needs a mass "
                                                     "flow mdot_kg_s < 0 (it ends at burnout)")
        if I_dry_B_kg_m2 is not None:
            I_dry = _inertia("I_dry_B_kg_m2", I_dry_B_kg_m2)
            if burn_s is None or burn_s == 0.0:
                if not np.allclose(I_dry, I, rtol=1e-9, atol=0.0):
                    raise VehicleError("I_dry_B_kg_m2", "differs from I_B_kg_m2 but the mass "
                                                        "never changes (mdot_kg_s = 0 or "
                                                        "m_dry_kg = m_kg)")
            else:
                implied = (I_dry - I) / burn_s
                if Idot is not None and not np.allclose(Idot, implied, rtol=1e-6,
                                                        atol=1e-12 * np.abs(I).max()):
                    raise VehicleError("I_dry_B_kg_m2", f"disagrees with Idot_B_kg_m2_s: "
                                                        f"burnout after {burn_s!r} s implies "
                                                        f"Idot = {implied.tolist()}")
                Idot = implied
        Idot = np.zeros((3, 3)) if Idot is None else Idot
        if burn_s is not None:
            _inertia("Idot_B_kg_m2_s" if I_dry_B_kg_m2 is None else "I_dry_B_kg_m2",
                     I + Idot * burn_s, what=f"the inertia at burnout ({burn_s:g} s after "
                                               f"t_ref, at m_dry_kg = {m_dry:g} kg)")
        f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
        common = dict(m_kg=f(m), I_B_kg_m2=f(I), S_m2=f(S_m2), L_m=f(L_m),
                      L_axes_m=f([b_m, c_m, b_m]))
        if burn_s is None:
            if np.shape(I_B_kg_m2) == (3,):  # principal axes, as given
                common["I_B_kg_m2"] = f(np.diag(I))
            return Vehicle(**common)
        return BurningVehicle(**common, mdot_kg_s=f(mdot), Idot_B_kg_m2_s=f(Idot),
                              t_ref_s=f(t_ref_s), m_dry_kg=f(m_dry),
                              I_dry_B_kg_m2=f(I + Idot * burn_s))

    def inertia_tensor(self, t=0.0):
        """I_B at ``t`` as a (3, 3) tensor, whichever form is stored."""
        I = self.inertia(t)
        return jnp.diag(I) if I.shape[-1:] == (3,) and I.ndim == 1 else I

    def mass(self, t):
        """m [kg] at ``t`` (constant)."""
        return self.m_kg

    def inertia(self, t):
        """I_B [kg m^2] at ``t`` (constant), (3, 3) or (3,) principal moments."""
        return self.I_B_kg_m2

    def mass_rate(self, t):
        """ṁ at ``t`` (eq. 1): zero."""
        return jnp.zeros_like(jnp.asarray(t, float))

    def inertia_rate(self, t):
        """İ_B at ``t`` (eq. 3): zero. -> (3, 3)."""
        return jnp.zeros((3, 3))


@pytree_dataclass
class BurningVehicle(Vehicle):
    """A vehicle whose mass and inertia change linearly in time until burnout.

    Attributes (beyond :class:`Vehicle`'s, whose ``m_kg`` and ``I_B_kg_m2`` hold at
    ``t_ref_s``):
        mdot_kg_s: mass rate ṁ < 0 [kg/s] (paper eq. 1).
        Idot_B_kg_m2_s: (3, 3) inertia rate İ_B (paper eq. 3).
        t_ref_s: time at which ``m_kg`` and ``I_B_kg_m2`` hold [s].
        m_dry_kg: dry mass [kg]: when the mass reaches it the mass flow ends.
        I_dry_B_kg_m2: (3, 3) inertia at burnout.

    Burnout: the mass and inertia change linearly until the burnout time
    ``t_b = t_ref + (m_dry − m)/ṁ``; after it ``m = m_dry``, ``I_B = I_dry``, and the flow
    terms of eqs. (1) and (3) vanish (``ṁ = 0``, ``İ_B = 0``). An RK4 step that contains
    ``t_b``, inside or at its end, sees the kink and is first order there (that one step;
    the error is ``O(|ṁ|/m v Δt)``, ``tests/core/test_impact.py``).
    """

    mdot_kg_s: jax.Array = 0.0
    Idot_B_kg_m2_s: jax.Array = None  # type: ignore[assignment]
    t_ref_s: jax.Array = 0.0
    m_dry_kg: jax.Array = None  # type: ignore[assignment]
    I_dry_B_kg_m2: jax.Array = None  # type: ignore[assignment]

    burns = True

    def _burning(self, t):
        """(time since t_ref clamped at burnout, True while the mass flows)."""
        s = t - self.t_ref_s
        if self.m_dry_kg is None:
            return s, jnp.asarray(True)
        mdot = self.mdot_kg_s
        flowing = mdot < 0.0
        s_b = (self.m_dry_kg - self.m_kg) / jnp.where(flowing, mdot, -1.0)
        s_b = jnp.where(flowing, s_b, jnp.inf)
        return jnp.minimum(s, s_b), s < s_b

    def mass(self, t):
        """m(t) = m + ṁ (t − t_ref), held at ``m_dry_kg`` after burnout."""
        s, _ = self._burning(t)
        m = self.m_kg + self.mdot_kg_s * s
        if self.m_dry_kg is None:
            return m
        # max: round-off at burnout (and a dispersed m_kg below m_dry_kg) stays at dry mass
        return jnp.where(self.mdot_kg_s < 0.0, jnp.maximum(m, self.m_dry_kg), m)

    def inertia(self, t):
        """I_B(t) = I_B + İ_B (t − t_ref), held at its burnout value after burnout. -> (3, 3)."""
        s, _ = self._burning(t)
        I = self.I_B_kg_m2
        I = jnp.diag(I) if I.ndim == 1 else I  # (3,) principal moments put in the leaf
        return I + self._Idot() * s

    def mass_rate(self, t):
        """ṁ at ``t`` (eq. 1): ``mdot_kg_s`` before burnout, 0 after."""
        _, on = self._burning(t)
        return jnp.where(on, self.mdot_kg_s, 0.0)

    def inertia_rate(self, t):
        """İ_B at ``t`` (eq. 3): ``Idot_B_kg_m2_s`` before burnout, 0 after. -> (3, 3)."""
        _, on = self._burning(t)
        return jnp.where(on, self._Idot(), 0.0)

    def _Idot(self):
        return jnp.zeros((3, 3)) if self.Idot_B_kg_m2_s is None else self.Idot_B_kg_m2_s


def _inertia(name: str, value, what: str | None = None) -> np.ndarray:
    """A physical inertia tensor from (3,) principal moments or (3, 3), or VehicleError."""
    I = np.asarray(value, dtype=float)
    if I.shape == (3,):
        I = np.diag(I)
    if I.shape != (3, 3):
        raise VehicleError(name, f"must have shape (3,) (principal moments) or (3, 3), got "
                                 f"{I.shape}")
    label = f"{what} " if what else ""
    if not np.all(np.isfinite(I)):
        raise VehicleError(name, f"{label}must be finite, got {I.tolist()}")
    if not np.allclose(I, I.T, rtol=1e-12, atol=0.0):
        raise VehicleError(name, f"{label}must be symmetric, got {I.tolist()}")
    eig = np.linalg.eigvalsh(I)
    if eig.min() <= 0.0:
        raise VehicleError(name, f"{label}must be positive definite (all principal moments "
                                 f"> 0), got principal moments {eig.tolist()} kg m^2")
    tol = 1e-9 * eig.sum()
    if eig[0] + eig[1] < eig[2] - tol:
        raise VehicleError(name, f"{label}violates the triangle inequality of a rigid body "
                                 f"(principal moments {eig.tolist()} kg m^2)")
    return I
