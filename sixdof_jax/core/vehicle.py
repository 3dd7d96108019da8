"""Vehicle mass properties and aerodynamic reference quantities."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._checks import is_concrete as _is_concrete
from sixdof_jax._pytree import pytree_dataclass

__all__ = ["Vehicle", "VehicleError", "DEFAULT_DRY_FRACTION", "MASS_STRUCTURES"]

#: what :meth:`Vehicle.mass_structure` reports and :meth:`Vehicle.specialized` accepts
MASS_STRUCTURES = ("general", "constant", "constant-diagonal")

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
    """Mass properties (possibly varying linearly in time) and reference geometry.

    Attributes:
        m_kg: mass at ``t_ref_s`` [kg].
        I_B_kg_m2: (3, 3) inertia tensor about the CG in B axes at ``t_ref_s`` [kg m^2].
        S_m2: aerodynamic reference area [m^2].
        L_m: aerodynamic reference length (d for projectiles; Reynolds number) [m].
        L_axes_m: (3,) moment reference lengths per body axis, ``[b, c̄, b]`` (span for roll
            and yaw, chord for pitch, as in the NESC check cases); ``[L, L, L]`` by default.
            They scale both the moments ``M_B = Q S L_axes C_mom`` and the rates
            ``p̂ = p b/(2V)``, ``q̂ = q c̄/(2V)``, ``r̂ = r b/(2V)``.
        mdot_kg_s: mass rate ṁ [kg/s] (paper eq. 1); zero for a constant mass.
        Idot_B_kg_m2_s: (3, 3) inertia rate İ_B (paper eq. 3).
        t_ref_s: time at which ``m_kg`` and ``I_B_kg_m2`` hold [s].
        m_dry_kg: dry mass [kg]; ``None`` (a constant-mass vehicle built without
            :meth:`create`) means no limit. When the mass reaches it the mass flow ends.
        I_dry_B_kg_m2: (3, 3) inertia at burnout, when the mass reaches ``m_dry_kg``.

    Burnout: with ``ṁ < 0`` the mass and inertia change linearly until the burnout time
    ``t_b = t_ref + (m_dry − m)/ṁ``; after it ``m = m_dry``, ``I_B = I_dry``, and the flow
    terms of eqs. (1) and (3) vanish (``ṁ = 0``, ``İ_B = 0``): :meth:`mass_rate`,
    :meth:`inertia_rate` (off from ``t_b`` on). An RK4 step that contains ``t_b``, inside
    or at its end, sees the kink and is first order there (that one step; the error is
    ``O(|ṁ|/m v Δt)``, ``tests/core/test_impact.py``).
    """

    m_kg: jax.Array
    I_B_kg_m2: jax.Array
    S_m2: jax.Array
    L_m: jax.Array
    L_axes_m: jax.Array = None  # type: ignore[assignment]
    mdot_kg_s: jax.Array = 0.0
    Idot_B_kg_m2_s: jax.Array = None  # type: ignore[assignment]
    t_ref_s: jax.Array = 0.0
    m_dry_kg: jax.Array = None  # type: ignore[assignment]
    I_dry_B_kg_m2: jax.Array = None  # type: ignore[assignment]

    @classmethod
    def create(cls, *, m_kg, I_B_kg_m2, S_m2, L_m, b_m=None, c_m=None, mdot_kg_s=0.0,
               Idot_B_kg_m2_s=None, t_ref_s=0.0, m_dry_kg=None,
               I_dry_B_kg_m2=None) -> "Vehicle":
        """Validated constructor: every physical check of a vehicle, in one place.

        ``I_B_kg_m2`` may be a (3,) principal-moment vector or a full symmetric (3, 3)
        tensor; it must be positive definite and satisfy the triangle inequalities of a
        physical body (I_xx + I_yy >= I_zz and cyclic). Case files build vehicles through
        this too (:mod:`sixdof_jax.io.builders`), so the checks are the same either way.

        Mass flow (class docstring, "Burnout"): ``mdot_kg_s`` must be <= 0 (a vehicle that
        gains mass is not modelled). ``m_dry_kg`` must be in (0, m_kg]; with ``ṁ < 0`` and no
        ``m_dry_kg`` the dry mass defaults to ``DEFAULT_DRY_FRACTION`` (1 %) of ``m_kg``, a
        guard that keeps the mass positive, not a model: give the real one. The inertia
        flows until the same burnout time: give ``Idot_B_kg_m2_s`` or ``I_dry_B_kg_m2``
        (then ``İ = (I_dry − I)/(t_b − t_ref)``), or both if they agree; the inertia at
        burnout must be a physical inertia (checked as ``I_B_kg_m2`` is). A non-zero
        ``Idot_B_kg_m2_s`` needs ``ṁ < 0``, which sets when it ends.

        Raises:
            VehicleError: a ``ValueError`` whose ``arg`` is the offending argument's name.
        """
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
        I_dry = I + Idot * (burn_s or 0.0)
        f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
        return cls(m_kg=f(m), I_B_kg_m2=f(I), S_m2=f(S_m2), L_m=f(L_m),
                   L_axes_m=f([b_m, c_m, b_m]), mdot_kg_s=f(mdot),
                   Idot_B_kg_m2_s=f(Idot), t_ref_s=f(t_ref_s), m_dry_kg=f(m_dry),
                   I_dry_B_kg_m2=f(I_dry))

    def mass_structure(self) -> str:
        """What a propagator may assume of the mass properties, read from concrete values
        (any batch shape): ``"constant-diagonal"`` (no mass flow and a diagonal inertia),
        ``"constant"`` (no mass flow) or ``"general"``; ``"general"`` when the leaves are
        traced (values unknown).
        """
        leaves = (self.mdot_kg_s, self.Idot_B_kg_m2_s, self.I_B_kg_m2)
        if not all(v is None or _is_concrete(v) for v in leaves):
            return "general"
        mdot = np.asarray(self.mdot_kg_s, float)
        Idot = None if self.Idot_B_kg_m2_s is None else np.asarray(self.Idot_B_kg_m2_s, float)
        if np.any(mdot != 0.0) or (Idot is not None and np.any(Idot != 0.0)):
            return "general"
        I = np.asarray(self.I_B_kg_m2, float)
        off = I * (1.0 - np.eye(3))
        return "constant-diagonal" if not np.any(off) else "constant"

    def specialized(self, structure: str) -> "Vehicle":
        """This vehicle for a propagator told its :meth:`mass_structure` (static).

        ``"constant"``: the mass-flow fields are dropped (``mdot_kg_s = None`` marks it), so
        :meth:`mass` and :meth:`inertia` are the stored values and the ṁ and İ terms of
        eqs. (1) and (3) are not formed; ``"constant-diagonal"`` also keeps only the principal
        moments, ``I_B_kg_m2`` of shape (3,) (the equations of motion then divide instead of
        solving). Why: these terms are zero, yet at every RK4 stage they cost a time-dependent
        (3, 3) inertia and a general 3x3 solve per trajectory (docs/speed.md). The values are
        the same; only round-off differs.
        """
        if structure not in MASS_STRUCTURES:
            raise ValueError(f"structure={structure!r} is not one of {MASS_STRUCTURES}")
        if structure == "general":
            return self
        I = self.I_B_kg_m2
        if structure == "constant-diagonal":
            I = jnp.stack([I[..., 0, 0], I[..., 1, 1], I[..., 2, 2]], axis=-1)
        return Vehicle(m_kg=self.m_kg, I_B_kg_m2=I, S_m2=self.S_m2, L_m=self.L_m,
                       L_axes_m=self.L_axes_m, mdot_kg_s=None, Idot_B_kg_m2_s=None,
                       t_ref_s=self.t_ref_s, m_dry_kg=None, I_dry_B_kg_m2=None)

    @property
    def constant_mass(self) -> bool:
        """True for a :meth:`specialized` constant-mass vehicle (a static property)."""
        return self.mdot_kg_s is None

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
        if self.constant_mass:
            return self.m_kg
        s, _ = self._burning(t)
        m = self.m_kg + self.mdot_kg_s * s
        if self.m_dry_kg is None:
            return m
        # max: round-off at burnout (and a dispersed m_kg below m_dry_kg) stays at dry mass
        return jnp.where(self.mdot_kg_s < 0.0, jnp.maximum(m, self.m_dry_kg), m)

    def inertia(self, t):
        """I_B(t) = I_B + İ_B (t − t_ref), held at its burnout value after burnout. -> (3, 3)
        ((3,) principal moments for a ``"constant-diagonal"`` :meth:`specialized` vehicle)."""
        if self.constant_mass:
            return self.I_B_kg_m2
        s, _ = self._burning(t)
        return self.I_B_kg_m2 + self._Idot() * s

    def mass_rate(self, t):
        """ṁ at ``t`` (eq. 1): ``mdot_kg_s`` before burnout, 0 after."""
        if self.constant_mass:
            return jnp.zeros_like(jnp.asarray(t, float))
        _, on = self._burning(t)
        return jnp.where(on, self.mdot_kg_s, 0.0)

    def inertia_rate(self, t):
        """İ_B at ``t`` (eq. 3): ``Idot_B_kg_m2_s`` before burnout, 0 after. -> (3, 3)."""
        if self.constant_mass:
            return jnp.zeros((3, 3))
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
