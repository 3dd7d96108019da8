"""The linear aeroballistic coefficient model of range data reduction (Chapman–Kirk form).

In the project's coefficient convention (POST2 body axes, ``docs/design.md`` section 3), with
the air-relative body velocity ``(u, v, w)``, ``V = |(u, v, w)|``, the total yaw
``δ² = (v² + w²)/V²`` and the rates ``p̂ = p d/(2V)`` (likewise q̂, r̂)::

    C_A  = C_X0(M) + C_X2 δ²
    C_Y  = −C_Na v/V
    C_N  =  C_Na w/V
    C_LL =  C_lp p̂
    C_M  =  (C_ma + C_ma3 δ²) w/V + C_mq q̂ + C_npa p̂ v/V
    C_LN = −(C_ma + C_ma3 δ²) v/V + C_mq r̂ + C_npa p̂ w/V

``C_mq`` stands for ``C_mq + C_mα̇`` (range data cannot separate them). ``C_ma3`` makes the
static moment cubic in δ (``C_ma δ + C_ma3 δ³`` in the plane of yaw); ``C_npa`` is the Magnus
moment, ``C_npa p̂ δ`` at right angles to the plane of yaw (positive: the nose turns towards
the direction of spin, as for a right-hand-spinning shell with a positive ``C_npa``; zero for
a finner by default). All derivatives are per radian. ``C_X0`` is a constant or, with
``mach``, a table in Mach number, interpolated linearly and held outside (a status of
out-of-range is reported there), as the roofline benchmark's axial force.

With ``v/V = sin β`` and ``w/V = sin α cos β`` from the flight condition, ``δ² = sin² α_t``.

**Range-reduction terms** (each off unless given: a field left ``None`` is not formed, so a
model without them computes exactly the six lines above; ``docs/reconstruct.md``)::

    C_Y  += −C_Na3 δ² v/V + C_Nq r̂ + C_Ypa p̂ w/V      cubic normal force, C_Nq, Magnus force
    C_N  +=  C_Na3 δ² w/V + C_Nq q̂ + C_Ypa p̂ v/V
    C_LL +=  C_l_delta δ_f                               fin-cant roll driving
    C_M  +=  C_m0                                         trim (body-fixed)
    C_LN +=  C_n0

``C_Na3`` makes the normal force cubic in δ as ``C_ma3`` does the moment. ``C_Nq`` is the
normal force of the pitch (yaw) rate, positive for a finned body (the tail's angle of attack
grows with q). The Magnus force ``C_Ypa p̂ δ`` is at right angles to the plane of yaw, along
``V̂ × x̂`` for ``C_Ypa p̂ > 0``; acting at a point ``x_M`` ahead of the CG it gives the Magnus
moment ``C_npa = C_Ypa x_M/d`` in the sign convention above. Fin cant ``δ_f`` [rad] drives the
roll; with the damping ``C_lp`` the steady roll rate is ``p̂_ss = p d/(2V) = −C_l_delta δ_f /
C_lp``. The trim moments ``C_m0, C_n0`` are fixed in the body (they roll with it); a
non-rolling body without normal force trims at ``w/V = −C_m0/C_ma``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from oracles.interface import direction

from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import STATUS_OK, STATUS_OUT_OF_RANGE, Aero, AeroResult

__all__ = ["Aeroballistic", "AEROBALLISTIC_KEYS", "RANGE_TERM_KEYS"]

#: the model's parameters, in the order of the docstring
AEROBALLISTIC_KEYS = ("C_X0", "C_X2", "C_Na", "C_ma", "C_mq", "C_lp", "C_ma3", "C_npa")
#: the range-reduction terms, each ``None`` (not formed) unless given; ``delta_f`` is the fin
#: cant angle [rad] that ``C_l_delta`` multiplies
RANGE_TERM_KEYS = ("C_m0", "C_n0", "C_l_delta", "delta_f", "C_Ypa", "C_Nq", "C_Na3")


#: tables up to this length are interpolated by a chain of selects, longer ones by jnp.interp
_SELECT_CHAIN_MAX = 16


def _interp_short(x, xp, fp):
    """``jnp.interp(x, xp, fp)`` (held ends) for a short table, as a chain of selects.

    The same formula as ``jnp.interp`` on the same segment (``fp[i-1] + (x - xp[i-1])/dx df``),
    so the same values; why: ``jnp.interp`` finds the segment by a binary-search loop that,
    inside the propagator's step loop and under ``vmap``, is a nested while loop over the
    batch, while the chain is a handful of elementwise operations that fuse with the rest of
    the step (docs/speed.md).
    """
    n = xp.shape[-1]
    if n > _SELECT_CHAIN_MAX or n < 2:
        return jnp.interp(x, xp, fp)
    f = None
    for i in range(1, n):
        seg = fp[i - 1] + ((x - xp[i - 1]) / (xp[i] - xp[i - 1])) * (fp[i] - fp[i - 1])
        f = seg if f is None else jnp.where(x >= xp[i - 1], seg, f)
    f = jnp.where(x < xp[0], fp[0], f)
    return jnp.where(x > xp[-1], fp[-1], f)


@pytree_dataclass
class Aeroballistic(Aero):
    """Linear aeroballistic coefficients (module docstring); every field is a leaf.

    Attributes:
        C_X0: zero-yaw axial force, a scalar, or (n,) values at the Mach numbers ``mach``.
        C_X2: yaw-drag coefficient (of δ²).
        C_Na: normal-force derivative [1/rad].
        C_ma: pitching-moment derivative about the CG [1/rad].
        C_mq: pitch-damping sum C_mq + C_mα̇ [1/rad].
        C_lp: roll damping [1/rad].
        C_ma3: cubic static moment [1/rad³] (default 0).
        C_npa: Magnus moment derivative [1/rad²] (default 0).
        mach: ``None`` for a constant C_X0, or (n,) strictly increasing Mach numbers.
        C_m0, C_n0: trim pitching and yawing moments (body-fixed).
        C_l_delta: roll moment per radian of fin cant [1/rad]; delta_f: the cant angle
            [rad] (both or neither).
        C_Ypa: Magnus force derivative [1/rad²].
        C_Nq: normal force due to pitch (yaw) rate [1/rad].
        C_Na3: cubic normal force [1/rad³].
        (The range-reduction terms: ``None``, the default, means the term is not formed.)
    """

    C_X0: jax.Array
    C_X2: jax.Array = 0.0
    C_Na: jax.Array = 0.0
    C_ma: jax.Array = 0.0
    C_mq: jax.Array = 0.0
    C_lp: jax.Array = 0.0
    C_ma3: jax.Array = 0.0
    C_npa: jax.Array = 0.0
    mach: jax.Array | None = None
    C_m0: jax.Array | None = None
    C_n0: jax.Array | None = None
    C_l_delta: jax.Array | None = None
    delta_f: jax.Array | None = None
    C_Ypa: jax.Array | None = None
    C_Nq: jax.Array | None = None
    C_Na3: jax.Array | None = None

    def _C_X0(self, M):
        if self.mach is None:
            return jnp.asarray(self.C_X0, float), jnp.asarray(False)
        mt, ct = jnp.asarray(self.mach, float), jnp.asarray(self.C_X0, float)
        out = (M < mt[0]) | (M > mt[-1])
        return _interp_short(M, mt, ct), out

    def __call__(self, fc, ctx) -> AeroResult:
        # from ctx.v_air_B when the propagator passes it: no trigonometry (direction())
        vV, wV = direction(fc, getattr(ctx, "v_air_B", None), jnp)
        d2 = vV * vV + wV * wV
        C_X0, out = self._C_X0(fc.mach)
        C_m = self.C_ma + self.C_ma3 * d2
        C_N = self.C_Na if self.C_Na3 is None else self.C_Na + self.C_Na3 * d2
        C = [
            C_X0 + self.C_X2 * d2,
            -C_N * vV,
            C_N * wV,
            self.C_lp * fc.p_hat,
            C_m * wV + self.C_mq * fc.q_hat + self.C_npa * fc.p_hat * vV,
            -C_m * vV + self.C_mq * fc.r_hat + self.C_npa * fc.p_hat * wV,
        ]
        C = jnp.stack(_range_terms(self, C, fc, vV, wV))
        status = jnp.where(out, STATUS_OUT_OF_RANGE, STATUS_OK).astype(jnp.int32)
        return AeroResult(C=C, status=status)


def _range_terms(m: Aeroballistic, C: list, fc, vV, wV) -> list:
    """The coefficients ``C`` (a list of six) with the range-reduction terms that ``m`` has
    (module docstring; a term left ``None`` adds nothing, not even a zero)."""
    if m.C_Nq is not None:
        C[1], C[2] = C[1] + m.C_Nq * fc.r_hat, C[2] + m.C_Nq * fc.q_hat
    if m.C_Ypa is not None:
        C[1], C[2] = C[1] + m.C_Ypa * fc.p_hat * wV, C[2] + m.C_Ypa * fc.p_hat * vV
    if (m.C_l_delta is None) != (m.delta_f is None):  # static: checked when traced
        raise ValueError("Aeroballistic: fin-cant roll driving needs both C_l_delta and "
                         "delta_f (the cant angle, rad), or neither")
    if m.C_l_delta is not None:
        C[3] = C[3] + m.C_l_delta * m.delta_f
    if m.C_m0 is not None:
        C[4] = C[4] + m.C_m0
    if m.C_n0 is not None:
        C[5] = C[5] + m.C_n0
    return C
