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
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from oracles.interface import direction

from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import STATUS_OK, STATUS_OUT_OF_RANGE, Aero, AeroResult

__all__ = ["Aeroballistic", "AEROBALLISTIC_KEYS"]

#: the model's parameters, in the order of the docstring
AEROBALLISTIC_KEYS = ("C_X0", "C_X2", "C_Na", "C_ma", "C_mq", "C_lp", "C_ma3", "C_npa")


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
        C = jnp.stack([
            C_X0 + self.C_X2 * d2,
            -self.C_Na * vV,
            self.C_Na * wV,
            self.C_lp * fc.p_hat,
            C_m * wV + self.C_mq * fc.q_hat + self.C_npa * fc.p_hat * vV,
            -C_m * vV + self.C_mq * fc.r_hat + self.C_npa * fc.p_hat * wV,
        ])
        status = jnp.where(out, STATUS_OUT_OF_RANGE, STATUS_OK).astype(jnp.int32)
        return AeroResult(C=C, status=status)
