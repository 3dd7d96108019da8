"""Vehicle mass properties and aerodynamic reference quantities."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._pytree import pytree_dataclass

__all__ = ["Vehicle", "VehicleError"]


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
    """

    m_kg: jax.Array
    I_B_kg_m2: jax.Array
    S_m2: jax.Array
    L_m: jax.Array
    L_axes_m: jax.Array = None  # type: ignore[assignment]
    mdot_kg_s: jax.Array = 0.0
    Idot_B_kg_m2_s: jax.Array = None  # type: ignore[assignment]
    t_ref_s: jax.Array = 0.0

    @classmethod
    def create(cls, *, m_kg, I_B_kg_m2, S_m2, L_m, b_m=None, c_m=None, mdot_kg_s=0.0,
               Idot_B_kg_m2_s=None, t_ref_s=0.0) -> "Vehicle":
        """Validated constructor: every physical check of a vehicle, in one place.

        ``I_B_kg_m2`` may be a (3,) principal-moment vector or a full symmetric (3, 3)
        tensor; it must be positive definite and satisfy the triangle inequalities of a
        physical body (I_xx + I_yy >= I_zz and cyclic). Case files build vehicles through
        this too (:mod:`sixdof_jax.io.builders`), so the checks are the same either way.

        Raises:
            VehicleError: a ``ValueError`` whose ``arg`` is the offending argument's name.
        """
        m = _finite_scalar("m_kg", m_kg)
        if m <= 0.0:
            raise VehicleError("m_kg", f"must be > 0, got {m_kg!r}")
        I = np.asarray(I_B_kg_m2, dtype=float)
        if I.shape == (3,):
            I = np.diag(I)
        if I.shape != (3, 3):
            raise VehicleError("I_B_kg_m2", f"must have shape (3,) (principal moments) or "
                                            f"(3, 3), got {I.shape}")
        if not np.all(np.isfinite(I)):
            raise VehicleError("I_B_kg_m2", f"must be finite, got {I.tolist()}")
        if not np.allclose(I, I.T, rtol=1e-12, atol=0.0):
            raise VehicleError("I_B_kg_m2", f"must be symmetric, got {I.tolist()}")
        eig = np.linalg.eigvalsh(I)
        if eig.min() <= 0.0:
            raise VehicleError("I_B_kg_m2", "must be positive definite (all principal moments "
                                            f"> 0), got principal moments {eig.tolist()} kg m^2")
        tol = 1e-9 * eig.sum()
        if eig[0] + eig[1] < eig[2] - tol:
            raise VehicleError("I_B_kg_m2", "violates the triangle inequality of a rigid body "
                                            f"(principal moments {eig.tolist()} kg m^2)")
        b_m = L_m if b_m is None else b_m
        c_m = L_m if c_m is None else c_m
        for name, v in (("S_m2", S_m2), ("L_m", L_m), ("b_m", b_m), ("c_m", c_m)):
            if not _finite_scalar(name, v) > 0.0:
                raise VehicleError(name, f"must be > 0, got {v!r}")
        _finite_scalar("mdot_kg_s", mdot_kg_s)
        _finite_scalar("t_ref_s", t_ref_s)
        Idot = np.zeros((3, 3)) if Idot_B_kg_m2_s is None else np.asarray(Idot_B_kg_m2_s, float)
        if Idot.shape == (3,):
            Idot = np.diag(Idot)
        if Idot.shape != (3, 3) or not np.all(np.isfinite(Idot)):
            raise VehicleError("Idot_B_kg_m2_s", f"must be a finite (3,) or (3, 3) array, got "
                                                 f"shape {Idot.shape}")
        f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
        return cls(m_kg=f(m), I_B_kg_m2=f(I), S_m2=f(S_m2), L_m=f(L_m),
                   L_axes_m=f([b_m, c_m, b_m]), mdot_kg_s=f(mdot_kg_s),
                   Idot_B_kg_m2_s=f(Idot), t_ref_s=f(t_ref_s))

    def mass(self, t):
        """m(t) = m + ṁ (t − t_ref)."""
        return self.m_kg + self.mdot_kg_s * (t - self.t_ref_s)

    def inertia(self, t):
        """I_B(t) = I_B + İ_B (t − t_ref). -> (3, 3)."""
        return self.I_B_kg_m2 + self._Idot() * (t - self.t_ref_s)

    def _Idot(self):
        return jnp.zeros((3, 3)) if self.Idot_B_kg_m2_s is None else self.Idot_B_kg_m2_s
