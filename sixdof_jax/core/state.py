"""The vehicle state and its attitude matrix (the bottom layer: no planet, no frames).

The state (paper section II) is the inertial position of the CG ``r_I``, the inertial
velocity in body axes ``v_B``, the attitude, and the inertial angular velocity in body axes
``omega_B``. The attitude is a unit quaternion ``q_IB`` (shape (4,), the default) or the
paper's inertial 3-2-1 Euler angles ``(φ_I, θ_I, ψ_I)`` (shape (3,), equation 4); which one is
read from the array's shape, a static property, so both compile to branch-free code.

The derivative of a state is a :class:`State` too, so RK4 is ``tree_map`` arithmetic.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.core.rotations import euler321_to_dcm, quat_to_dcm

__all__ = ["State", "R_IB"]


@pytree_dataclass
class State:
    """Rigid-body state of one vehicle (all SI, radians).

    Attributes:
        r_I: (3,) CG position in I [m].
        v_B: (3,) inertial velocity of the CG in B axes [m/s].
        att: (4,) quaternion ``q_IB``, or (3,) inertial Euler angles ``(φ_I, θ_I, ψ_I)``.
        omega_B: (3,) inertial angular velocity of B in B axes [rad/s].
    """

    r_I: jax.Array
    v_B: jax.Array
    att: jax.Array
    omega_B: jax.Array

    @property
    def uses_quaternion(self) -> bool:
        return self.att.shape[-1] == 4


def R_IB(x: State):
    """Body → inertial rotation from either attitude representation (paper eq. 5). -> (3, 3)."""
    if x.uses_quaternion:
        return quat_to_dcm(x.att)
    return euler321_to_dcm(x.att[0], x.att[1], x.att[2])
