"""A jet-interaction wrapper for aero models that know nothing of jets (surrogates).

:class:`JetInteraction` adds the amplification-factor interaction load of :mod:`oracles.jets`
(``(K_F − 1) F_jet``, ``(K_M − 1) M_jet``) to an inner aero model's coefficients. The plenum
state comes from the request: the coupled driver (:mod:`sixdof_jax.cfd.coupled`) puts the
substep plenum pressures ``jet_p0`` and ratios ``jet_PR`` in ``ctx.pose``; the last substep
(the flow at t_n) is used. The jets' own thrust is not here: the propagator adds it
(:func:`sixdof_jax.cfd.jets.jet_loads`), so propagator + oracle = ``K_F F_jet``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from oracles import jets as _nozzle
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import Aero, AeroResult

__all__ = ["JetInteraction"]


@pytree_dataclass
class JetInteraction(Aero):
    """Inner aero model plus a surrogate jet-interaction load.

    Attributes:
        inner: the aero model (e.g. :class:`~sixdof_jax.aero.surrogate.Surrogate`).
        jets: the :class:`~sixdof_jax.cfd.jets.Jets`.
        K_F, K_M: force and moment amplification factors (1: no interaction).
        S_m2: the vehicle's reference area; L_axes_m: (3,) its moment reference lengths.
    """

    inner: Any
    jets: Any
    K_F: jax.Array
    K_M: jax.Array
    S_m2: jax.Array
    L_axes_m: jax.Array

    def children(self) -> tuple:
        return (self.inner,)

    def __call__(self, fc, ctx) -> AeroResult:
        res = self.inner(fc, ctx)
        pose = ctx.pose
        if pose is None or not hasattr(pose, "jet_p0"):
            raise ValueError("JetInteraction needs the plenum state in ctx.pose (jet_p0, "
                             "jet_PR): run it with sixdof_jax.cfd.coupled.propagate_coupled")
        p0 = pose.jet_p0[-1]
        p_inf = p0 / pose.jet_PR[-1]
        F = _nozzle.nozzle_thrust(p0, p_inf, self.jets.A_t_m2, self.jets.gamma, xp=jnp)
        F_B, M_B = _nozzle.interaction_loads_B(F, self.jets.r_B, self.jets.d_B, self.K_F,
                                               self.K_M, xp=jnp)
        QS = fc.Q * self.S_m2
        dC = jnp.concatenate([jnp.stack([-F_B[0], F_B[1], -F_B[2]]) / QS,
                              M_B / (QS * self.L_axes_m)])
        return AeroResult(C=res.C + dC, status=res.status)
