"""The callback bridge: any numpy oracle called from inside ``jit``/``lax.scan``/``vmap``/``grad``.

:class:`Callback` is an aero model (same ``__call__(fc, ctx)`` as the native ones) that sends
an :class:`~oracles.interface.OracleRequest` to a Python oracle object through
``jax.pure_callback`` and returns its coefficients.

* **vmap**: ``vmap_method="sequential"`` (the default and the stated behaviour): under
  ``jax.vmap`` the oracle is called once per batch member, in order, with unbatched values.
  This is the only safe choice for an oracle that is a single process (a CFD solver). An
  oracle that accepts batched inputs may be used with ``"expand_dims"`` or
  ``"broadcast_all"`` (see ``jax.pure_callback``).
* **Derivatives**: the call is wrapped in ``jax.custom_jvp``; the tangent is computed in JAX as
  ``J @ ḟc`` with ``J = dC/d(fc)`` (6 × 12) fetched by a second callback, either the
  oracle's own ``jacobian(request)`` or central finite differences of ``evaluate`` (valid for
  stateless oracles only; a stateful oracle without ``jacobian`` raises). Reverse mode
  (``jax.grad``) transposes the linear map ``J @ ·``.
* **Re-execution**: JAX may run a callback more than once (``jax.checkpoint``, ``grad``) or
  not at all (unused result). A stateful oracle must therefore key its answers by step index
  (docs/design.md section 5); the bridge passes ``ctx.step`` along for that.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from oracles.interface import (
    FLIGHT_CONDITION_FIELDS,
    FlightCondition,
    OracleReply,
    OracleRequest,
)
from oracles.jacobian import central_difference_jacobian

from sixdof_jax._pytree import pytree_dataclass, static
from sixdof_jax.aero.base import AeroContext, AeroResult

__all__ = ["Callback", "VMAP_METHODS"]

VMAP_METHODS = ("sequential", "expand_dims", "broadcast_all")
JACOBIANS = ("auto", "oracle", "fd", "none")
_N_FC = len(FLIGHT_CONDITION_FIELDS)


@pytree_dataclass
class Callback:
    """Aero model that asks a numpy oracle object through ``jax.pure_callback``.

    Attributes:
        oracle: the oracle object (``evaluate(request) -> OracleReply``; optional
            ``jacobian(request)`` and ``stateless``). Static: hashed by identity.
        jacobian: ``"auto"`` (the oracle's ``jacobian`` if it has one, else finite
            differences), ``"oracle"``, ``"fd"`` or ``"none"`` (differentiating raises).
        fd_rel_step: finite-difference step, relative to ``1 + |fc_j|``.
        vmap_method: how ``jax.vmap`` calls the oracle (see module docstring).
        frame_reference: a :class:`sixdof_jax.cfd.frames.FrameReference` to send the CFD pose
            with each request, or ``None``.
    """

    oracle: Any = static()
    jacobian: str = static("auto")
    fd_rel_step: float = static(1e-6)
    vmap_method: str = static("sequential")
    frame_reference: Any = None

    def __post_init__(self):
        if not callable(getattr(self.oracle, "evaluate", None)):
            raise TypeError(
                f"oracle must have an evaluate(request) method, got {type(self.oracle).__name__}"
            )
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian={self.jacobian!r} is not one of {JACOBIANS}")
        if self.vmap_method not in VMAP_METHODS:
            raise ValueError(f"vmap_method={self.vmap_method!r} is not one of {VMAP_METHODS}")

    def __call__(self, fc: FlightCondition, ctx: AeroContext) -> AeroResult:
        fc_vec = jnp.stack([jnp.asarray(v, dtype=float) for v in fc])
        pose = {} if ctx.pose is None else dict(ctx.pose._asdict())
        out = _oracle_call(self.oracle, self.jacobian, self.fd_rel_step, self.vmap_method)(
            fc_vec, jnp.asarray(ctx.t, float), jnp.asarray(ctx.step, jnp.int32),
            jnp.asarray(ctx.dt, float), pose
        )
        return AeroResult(C=out[:6], status=out[6].astype(jnp.int32))


def _request(fc_vec, t, step, dt, pose) -> OracleRequest:
    # callback arguments arrive as jax Arrays: one np.asarray each, then plain Python scalars
    fc = FlightCondition(*np.asarray(fc_vec, dtype=float).tolist())
    pose = {k: np.asarray(v) for k, v in pose.items()} or None
    return OracleRequest(t=np.asarray(t).item(), step=int(np.asarray(step).item()),
                         dt=np.asarray(dt).item(), fc=fc, pose=pose)


def _reply_vector(reply) -> np.ndarray:
    if not isinstance(reply, OracleReply):
        reply = OracleReply(*reply) if isinstance(reply, tuple) else OracleReply(C=reply)
    C = np.asarray(reply.C, dtype=float).reshape(-1)
    if C.shape != (6,):
        raise ValueError(f"oracle returned coefficients of shape {C.shape}; expected (6,)")
    return np.concatenate([C, [float(reply.status)]])


@functools.lru_cache(maxsize=None)
def _oracle_call(oracle, jacobian: str, fd_rel_step: float, vmap_method: str):
    """Build (once per oracle and settings) the custom-JVP callback function."""

    def host_evaluate(fc_vec, t, step, dt, pose):
        return _reply_vector(oracle.evaluate(_request(fc_vec, t, step, dt, pose)))

    def host_jacobian(fc_vec, t, step, dt, pose):
        req = _request(fc_vec, t, step, dt, pose)
        use_oracle = jacobian == "oracle" or (
            jacobian == "auto" and callable(getattr(oracle, "jacobian", None))
        )
        if use_oracle:
            J = np.asarray(oracle.jacobian(req), dtype=float)
            if J.shape != (6, _N_FC):
                raise ValueError(f"oracle jacobian has shape {J.shape}; expected (6, {_N_FC})")
            return J
        if jacobian == "none" or not getattr(oracle, "stateless", False):
            raise ValueError(
                f"cannot differentiate through {oracle!r}: it supplies no jacobian() and is not "
                "marked stateless (finite differences would advance a stateful solver)"
            )

        def f(x):
            r = _request(x, t, step, dt, pose)
            return _reply_vector(oracle.evaluate(r._replace(fc=FlightCondition(*map(float, x)))))[:6]

        return central_difference_jacobian(f, np.asarray(fc_vec, float), fd_rel_step)

    out_shape = jax.ShapeDtypeStruct((7,), jnp.float64)
    jac_shape = jax.ShapeDtypeStruct((6, _N_FC), jnp.float64)

    @jax.custom_jvp
    def call(fc_vec, t, step, dt, pose):
        return jax.pure_callback(host_evaluate, out_shape, fc_vec, t, step, dt, pose,
                                 vmap_method=vmap_method)

    @call.defjvp
    def call_jvp(primals, tangents):
        fc_vec, t, step, dt, pose = primals
        out = call(fc_vec, t, step, dt, pose)
        J = jax.pure_callback(host_jacobian, jac_shape, fc_vec, t, step, dt, pose,
                              vmap_method=vmap_method)
        dC = J @ tangents[0]
        # the status carries no derivative; t and the pose enter only through fc
        return out, jnp.concatenate([dC, jnp.zeros(1, dtype=dC.dtype)])

    return call
