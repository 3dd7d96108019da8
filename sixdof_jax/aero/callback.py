"""The callback bridge: any numpy oracle called from inside ``jit``/``lax.scan``/``vmap``/``grad``.

:class:`Callback` is an aero model (same ``__call__(fc, ctx)`` as the native ones) that sends
an :class:`~oracles.interface.OracleRequest` to a Python oracle object through
``jax.pure_callback`` and returns its coefficients.

* **Failures**: an oracle that raises, or returns a malformed or non-finite reply, gives a
  *failed step* (status ``STATUS_FAILED``, NaN coefficients): the run ends with the
  ``oracle_failed`` event and keeps every accepted step. The error (exception type and message,
  step index, time) is kept on the Python side, in the Callback's own
  :class:`~sixdof_jax.aero.errors.OracleErrorLog` (no global registry; who shares a log: that
  module's docstring): :func:`oracle_errors` returns the records of every ``Callback`` of a
  model's aero tree, :func:`clear_oracle_errors` forgets them.
  Under ``jax.grad``/``jax.jvp`` the Jacobian fetch is part of the step: an oracle whose
  ``jacobian()`` raises or replies badly, or that fails during the finite differences, makes
  that step a failed step too (recorded with a message starting ``Jacobian``); without a
  derivative no Jacobian is asked for.
* **Timeout**: ``Callback(oracle, timeout_s=S)`` runs each call of the oracle (``evaluate``,
  ``jacobian``, each finite-difference point) in a daemon thread and waits at most ``S``
  seconds: a call that does not answer is a failed step with an
  :class:`~sixdof_jax.aero.errors.OracleTimeout`. Python cannot stop a thread: the hung call
  is left running in its daemon thread, and until it returns every later call of the same
  compiled program fails at once rather than run beside it. ``None`` (default): called
  directly, no limit (a socket oracle has its own: :class:`~sixdof_jax.aero.remote.RemoteOracle`).
* **vmap**: ``vmap_method="sequential"`` (default): under ``jax.vmap`` the oracle is called once
  per batch member, in order, with unbatched values; the only safe choice for an oracle that is
  a single process (a CFD solver). ``"expand_dims"`` / ``"broadcast_all"`` call the oracle once
  per batch with array-valued requests: allowed only for an oracle that declares
  ``batched = True`` (its ``evaluate`` takes a request whose fields are arrays of shape (B,)
  and returns ``C`` of shape (6, B), one row per coefficient, and a status of shape () or (B,)).
* **Derivatives**: ``jax.custom_jvp`` with the tangent computed in JAX as the sum of
  ``J_g @ ġ`` over the inputs ``g`` that carry a tangent: the flight condition (J 6 × 12), the
  time ``t`` (6,), the step ``dt`` (6,) and each pose leaf (6, *shape). Each J comes from a second
  callback: the oracle's own ``jacobian(request)`` for the inputs it lists in ``jacobian_wrt``
  (default ``("fc",)``; a dict reply ``{"fc": .., "t": .., "dt": .., "pose": {leaf: ..}}``, or a
  bare (6, 12) array for ``fc``), else central finite differences of ``evaluate`` (stateless
  oracles only). A tangent reaching an input with neither raises a ``ValueError`` at trace time
  naming the input. Reverse mode transposes the linear map. Second derivatives raise a
  ``ValueError``: the fetched J has no derivative.
* **Re-execution**: JAX may run a callback more than once (``jax.checkpoint``, ``grad``) or
  not at all (unused result). A stateful oracle must therefore key its answers by step index
  (docs/design.md section 5); the bridge passes ``ctx.step`` along for that.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from oracles.interface import (FLIGHT_CONDITION_FIELDS, STATUS_FAILED, FlightCondition,
                               OracleRequest)
from oracles.jacobian import central_difference_jacobian

from sixdof_jax._pytree import Identity
from sixdof_jax.aero.base import Aero, AeroContext, AeroResult, walk
from sixdof_jax.aero.errors import OracleError, OracleErrorLog
from sixdof_jax.aero.host import (_STEP, Layout, _Calls, _failed, _reply_one,
                                  _reply_vector, _request)

__all__ = ["Callback", "VMAP_METHODS", "OracleError", "OracleErrorLog", "callbacks",
           "oracle_errors", "clear_oracle_errors"]

VMAP_METHODS = ("sequential", "expand_dims", "broadcast_all")
JACOBIANS = ("auto", "oracle", "fd", "none")
_N_FC = len(FLIGHT_CONDITION_FIELDS)


# ---------------------------------------------------------------------------------------------
# the error logs of a tree


def callbacks(aero) -> list:
    """Every :class:`Callback` in the aero tree ``aero`` (:func:`~sixdof_jax.aero.base.walk`)."""
    return [m for m in walk(aero) if isinstance(m, Callback)]


def _logs(obj) -> list[OracleErrorLog]:
    """The distinct error logs of the Callbacks of a model, an aero tree or a Callback."""
    aero = getattr(obj, "aero", obj)  # a Model holds its tree as .aero
    if not isinstance(aero, Aero) and callable(getattr(aero, "evaluate", None)):
        raise TypeError(
            f"{type(aero).__name__} is an oracle object: its failures are kept by the Callback "
            f"that calls it; pass that Callback, its aero tree or the model")
    logs, seen = [], set()
    for cb in callbacks(aero):
        if id(cb.error_log) not in seen:  # copies of a Callback share one log
            seen.add(id(cb.error_log))
            logs.append(cb.error_log)
    return logs


def oracle_errors(obj) -> list[OracleError]:
    """The recorded failures of the Callbacks of ``obj``, each log oldest first, the logs in
    tree order (depth first).

    Arguments:
        obj: a :class:`~sixdof_jax.core.model.Model`, an aero model tree (a ``Callback``
            anywhere in ``Sum``s and wrappers) or a ``Callback``.

    Returns:
        A list of :class:`OracleError` (empty when nothing failed since the last
        :func:`clear_oracle_errors`).

    Raises:
        TypeError: ``obj`` is an oracle object (its failures are kept by its Callback).
    """
    return [e for log in _logs(obj) for e in log.errors()]


def clear_oracle_errors(obj) -> None:
    """Forget the recorded failures of the Callbacks of ``obj`` (as for :func:`oracle_errors`)."""
    for log in _logs(obj):
        log.clear()


# ---------------------------------------------------------------------------------------------
# the aero model


@dataclasses.dataclass(frozen=True)
class Callback(Aero):
    """Aero model that asks a numpy oracle object through ``jax.pure_callback``.

    Attributes:
        oracle: the oracle object (``evaluate(request) -> OracleReply``; optional
            ``jacobian(request)``, ``jacobian_wrt``, ``stateless``, ``batched``). Static, keyed by
            identity (an unhashable object is fine).
        jacobian: ``"auto"`` (the oracle's ``jacobian`` for the inputs it declares, finite
            differences for the rest), ``"oracle"``, ``"fd"`` or ``"none"`` (differentiating
            raises).
        fd_rel_step: finite-difference step, relative to ``1 + |x_j|``.
        vmap_method: how ``jax.vmap`` calls the oracle (module docstring).
        frame_reference: a :class:`sixdof_jax.env.frames.FrameReference` to send the CFD pose
            with each request, or ``None``.
        error_log: the :class:`~sixdof_jax.aero.errors.OracleErrorLog` the failures of this
            Callback are kept in (a fresh one by default; copies of the Callback share it).
            Static, compared by identity. Read it with :func:`oracle_errors`.
        timeout_s: the most seconds each oracle call may take, or ``None`` (no limit); a call
            past it is a failed step (module docstring: the hung call's thread is left
            running as a daemon).
        stateless: the oracle's ``stateless`` flag (a property): False only where the oracle
            declares ``stateless = False``, and then the standard RK4 scheme is refused.
            Finite differences are stricter: they need the oracle to declare
            ``stateless = True``.

    Raises:
        TypeError: the oracle has no ``evaluate``.
        ValueError: an unknown ``jacobian``/``vmap_method``, a batched ``vmap_method`` for an
            oracle that does not declare ``batched = True``, or a ``timeout_s`` that is not
            ``None`` or a finite number > 0.
    """

    oracle: Any
    jacobian: str = "auto"
    fd_rel_step: float = 1e-6
    vmap_method: str = "sequential"
    frame_reference: Any = None
    error_log: OracleErrorLog = dataclasses.field(default_factory=OracleErrorLog, repr=False)
    timeout_s: float | None = None

    @property
    def stateless(self) -> bool:
        return getattr(self.oracle, "stateless", True) is not False

    def __post_init__(self):
        if not callable(getattr(self.oracle, "evaluate", None)):
            raise TypeError(
                f"oracle must have an evaluate(request) method, got {type(self.oracle).__name__}"
            )
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian={self.jacobian!r} is not one of {JACOBIANS}")
        if self.vmap_method not in VMAP_METHODS:
            raise ValueError(f"vmap_method={self.vmap_method!r} is not one of {VMAP_METHODS}")
        if self.vmap_method != "sequential" and not getattr(self.oracle, "batched", False):
            raise ValueError(
                f"vmap_method={self.vmap_method!r} hands the oracle array-valued requests; "
                f"{self.oracle!r} does not declare batched = True: use 'sequential'"
            )
        t = self.timeout_s
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                              or not (math.isfinite(t) and t > 0)):
            raise ValueError(f"timeout_s must be None or a finite number of seconds > 0, "
                             f"got {t!r}")

    def __call__(self, fc: FlightCondition, ctx: AeroContext) -> AeroResult:
        fc_vec = jnp.stack([jnp.asarray(v, dtype=float) for v in fc])
        pose = {} if ctx.pose is None else {k: jnp.asarray(v, float)
                                             for k, v in ctx.pose._asdict().items()}
        call = _build_call(self.oracle, self.error_log, self.jacobian, self.fd_rel_step,
                           self.vmap_method, {k: np.shape(v) for k, v in pose.items()},
                           self.timeout_s)
        out = call(fc_vec, jnp.asarray(ctx.t, float), jnp.asarray(ctx.step, jnp.int32),
                   jnp.asarray(ctx.dt, float), pose)
        return AeroResult(C=out[:6], status=out[6].astype(jnp.int32))


def _flatten(cb):
    # the log is static and compared by identity: a program traced for one Callback writes to
    # its log only, and is not reused for another Callback of the same oracle
    return (cb.frame_reference,), (Identity(cb.oracle), cb.jacobian, cb.fd_rel_step,
                                    cb.vmap_method, cb.error_log, cb.timeout_s)


def _unflatten(aux, children):
    ident, jac, fd, vm, log, timeout_s = aux
    obj = object.__new__(Callback)
    for k, v in (("oracle", ident.obj), ("jacobian", jac), ("fd_rel_step", fd),
                 ("vmap_method", vm), ("frame_reference", children[0]), ("error_log", log),
                 ("timeout_s", timeout_s)):
        object.__setattr__(obj, k, v)
    return obj


jax.tree_util.register_pytree_node(Callback, _flatten, _unflatten)


# ---------------------------------------------------------------------------------------------
# host side: the numpy pieces in sixdof_jax/aero/host.py; the callback function here


def _build_call(oracle, log: OracleErrorLog, jacobian: str, fd_rel_step: float,
                vmap_method: str, pose_shapes: dict, timeout_s=None):
    """The custom-JVP callback function for one oracle, its error log and settings (built per
    trace: nothing global keeps the oracle alive beyond JAX's own compilation cache).

    Each ``pure_callback`` gets one argument, the inputs packed into one float64 vector
    (:class:`~sixdof_jax.aero.host.Layout`), and returns one array."""
    ask = _Calls(timeout_s)
    lay = Layout(pose_shapes)
    batched_mode = vmap_method != "sequential"
    has_jac = callable(getattr(oracle, "jacobian", None))
    oracle_wrt = tuple(getattr(oracle, "jacobian_wrt", ("fc",))) if has_jac else ()
    stateless = bool(getattr(oracle, "stateless", False))

    def evaluate_one(row):
        try:
            req = lay.request(row)
            reply = oracle.evaluate(req) if timeout_s is None else ask(oracle.evaluate, req)
            return _reply_one(reply)
        except Exception as e:  # noqa: BLE001 - any oracle failure is a failed step
            log.record(oracle, *lay.where(row), e)
            return _failed()

    def host_evaluate(packed):
        # JAX hands the callback a jax.Array: one conversion to numpy, then numpy and floats
        # only (a jax.Array's tolist, slicing or reshape would be JAX operations)
        packed = np.asarray(packed)
        if packed.ndim == 1:  # one call, one row: the per-step path
            return evaluate_one(packed)
        bshape = packed.shape[:-1]
        rows = packed.reshape(-1, lay.size)
        if not batched_mode:  # batch dimensions the trace itself had: one call per row
            return np.stack([evaluate_one(r) for r in rows]).reshape(bshape + (7,))
        n = rows.shape[0]
        try:
            return _reply_vector(ask(oracle.evaluate, lay.batch_request(rows)),
                                 n).reshape(bshape + (7,))
        except Exception as e:  # noqa: BLE001
            i = int(np.argmin(rows[:, _STEP])) if n else -1
            log.record(oracle, *(lay.where(rows[i]) if n else (-1, math.nan)), e)
            return _failed(bshape)

    def jac_one(row, groups, sources):
        """The Js of one packed row flattened after one another, then 1.0; or zeros and 0.0
        where the oracle failed (recorded)."""
        stage = ["oracle.jacobian()"]  # what was being asked when it failed
        try:
            Js = jac_raw(*lay.unpack(row), groups, sources, stage)
            bad = [g for g, Jg in zip(groups, Js) if not np.all(np.isfinite(Jg))]
            if bad:
                raise ValueError(f"non-finite derivatives with respect to {', '.join(bad)}")
            return np.concatenate([Jg.reshape(-1) for Jg in Js] + [np.ones(1)])
        except Exception as e:  # noqa: BLE001 - as for evaluate: a failed step, recorded
            log.record(oracle, *lay.where(row), e, context=f"Jacobian ({stage[-1]})")
            n = sum(math.prod((6,) + _group_shape(g, pose_shapes)) for g in groups)
            return np.zeros(n + 1)

    def jac_raw(fc_vec, t, step, dt, pose, groups, sources, stage):
        req = _request(fc_vec, t, step, dt, pose)
        out = {}
        if "oracle" in sources.values():
            J = ask(oracle.jacobian, req)
            J = J if isinstance(J, dict) else {"fc": J}
            for g, src in sources.items():
                if src == "oracle":
                    if g.startswith("pose."):
                        out[g] = np.asarray(J["pose"][g[5:]], float)
                    else:
                        out[g] = np.asarray(J[g], float)
        fd = [g for g, src in sources.items() if src == "fd"]
        if fd:
            stage.append("finite differences of evaluate()")
            x0, sizes = [], []
            for g in fd:
                v = _group_value(g, fc_vec, t, dt, pose)
                x0.append(v.reshape(-1))
                sizes.append(v.size)
            x0 = np.concatenate(x0)

            def f(x):
                parts = np.split(x, np.cumsum(sizes)[:-1])
                vals = {g: p for g, p in zip(fd, parts)}
                fcx = vals.get("fc", np.asarray(fc_vec, float))
                tx = vals["t"][0] if "t" in vals else t
                dtx = vals["dt"][0] if "dt" in vals else dt
                px = {k: (vals[f"pose.{k}"].reshape(pose_shapes[k]) if f"pose.{k}" in vals else v)
                      for k, v in pose.items()}
                r = _reply_one(ask(oracle.evaluate, _request(fcx, tx, step, dtx, px)))
                if r[6] == STATUS_FAILED:
                    raise RuntimeError("evaluate() answered with the failed status at a "
                                       "finite-difference point")
                return r[:6]

            Jfd = central_difference_jacobian(f, x0, fd_rel_step)
            for g, cols in zip(fd, np.split(Jfd, np.cumsum(sizes)[:-1], axis=1)):
                out[g] = cols
        res = []
        stage.append("its reply")
        for g in groups:
            shape = (6,) + _group_shape(g, pose_shapes)
            Jg = np.asarray(out[g], float).reshape(shape)
            res.append(Jg)
        return res

    @jax.custom_jvp
    def call(fc_vec, t, step, dt, pose):
        packed = _pack(fc_vec, t, step, dt, pose, pose_shapes)
        out_shape = jax.ShapeDtypeStruct(packed.shape[:-1] + (7,), jnp.float64)
        return jax.pure_callback(host_evaluate, out_shape, packed, vmap_method=vmap_method)

    def call_jvp(primals, tangents):
        fc_vec, t, step, dt, pose = primals
        dfc, dt_t, _, ddt, dpose = tangents
        out = call(fc_vec, t, step, dt, pose)
        live = {"fc": dfc, "t": dt_t, "dt": ddt}
        live.update({f"pose.{k}": v for k, v in dpose.items()})
        live = {g: v for g, v in live.items() if not isinstance(v, SymbolicZero)}
        if not live:
            return out, jnp.zeros_like(out)
        sources = {g: _source(g) for g in live}
        groups = tuple(live)
        *J, ok = _jacobian_callback(groups, sources)(fc_vec, t, step, dt, pose)
        # a Jacobian the oracle failed to give fails the step, as a failed evaluate does
        out = jnp.where(ok[..., None] > 0.5, out, _FAILED_ROW)
        dC = sum(jnp.tensordot(Jg, live[g], axes=jnp.ndim(live[g])) for Jg, g in zip(J, groups))
        return out, jnp.concatenate([dC, jnp.zeros(1, dtype=dC.dtype)])

    call.defjvp(call_jvp, symbolic_zeros=True)

    def _source(g):
        name = "pose" if g.startswith("pose.") else g
        if jacobian in ("auto", "oracle") and name in oracle_wrt:
            return "oracle"
        if jacobian == "oracle":
            raise ValueError(f"jacobian='oracle' but {oracle!r} declares no derivative with "
                             f"respect to {g!r} (jacobian_wrt = {oracle_wrt})")
        if jacobian in ("auto", "fd") and stateless:
            return "fd"
        if g == "fc":
            raise ValueError(
                f"cannot differentiate through {oracle!r}: it supplies no jacobian() and is not "
                "marked stateless (finite differences would advance a stateful solver)"
                if not has_jac else
                f"cannot differentiate through {oracle!r} with jacobian={jacobian!r}")
        raise ValueError(
            f"a derivative with respect to the oracle input {g!r} is needed, but {oracle!r} "
            f"declares none (jacobian_wrt = {oracle_wrt}) and is not stateless, so finite "
            f"differences are not allowed; add {name!r} to its jacobian_wrt or do not "
            f"differentiate with respect to what {name!r} depends on")

    def _jacobian_callback(groups, sources):
        # the Jacobians, then a flag: 1.0 where the oracle gave them, 0.0 where it failed;
        # one packed argument in, one flat vector out
        shapes = [(6,) + _group_shape(g, pose_shapes) for g in groups]
        ends = np.cumsum([math.prod(s) for s in shapes]).tolist()
        size = ends[-1] + 1

        def host(packed):
            packed = np.asarray(packed)  # one conversion, as in host_evaluate
            if packed.ndim == 1:
                return jac_one(packed, groups, sources)
            rows = packed.reshape(-1, lay.size)
            return np.stack([jac_one(r, groups, sources) for r in rows]).reshape(
                packed.shape[:-1] + (size,))

        @jax.custom_jvp
        def jac(fc_vec, t, step, dt, pose):
            packed = _pack(fc_vec, t, step, dt, pose, pose_shapes)
            bs = packed.shape[:-1]
            flat = jax.pure_callback(host, jax.ShapeDtypeStruct(bs + (size,), jnp.float64),
                                     packed, vmap_method=vmap_method)
            starts = [0] + ends[:-1]
            return [flat[..., a:b].reshape(bs + s) for a, b, s in zip(starts, ends, shapes)] + [
                flat[..., size - 1]]

        def jac_jvp(primals, tangents):
            if any(not isinstance(v, SymbolicZero) for v in jax.tree.leaves(
                    tangents, is_leaf=lambda v: isinstance(v, SymbolicZero))):
                raise ValueError(
                    f"second derivatives through the callback bridge are not supported "
                    f"({oracle!r}): the oracle's Jacobian is fetched from the host and has no "
                    "derivative itself; differentiate once (jax.grad, jax.jvp, jax.jacfwd)")
            J = jac(*primals)
            return J, [jnp.zeros_like(j) for j in J]

        jac.defjvp(jac_jvp, symbolic_zeros=True)
        return jac

    return call


def _pack(fc_vec, t, step, dt, pose, pose_shapes):
    """The one float64 argument of a callback: ``[fc, t, step, dt, pose leaves]`` along the
    last axis (:class:`~sixdof_jax.aero.host.Layout`), batch dimensions broadcast first."""
    head = [jnp.asarray(fc_vec, float), jnp.asarray(t, float)[..., None],
            jnp.asarray(step).astype(float)[..., None], jnp.asarray(dt, float)[..., None]]
    # in the Layout's order (pose_shapes'), not the dict's: a dict that went through a JAX
    # transformation comes back with its keys sorted
    leaves = [(jnp.asarray(pose[k], float), tuple(s)) for k, s in pose_shapes.items()]
    batch = np.broadcast_shapes(*[jnp.shape(a)[:-1] for a in head],
                                *[jnp.shape(v)[:jnp.ndim(v) - len(s)] for v, s in leaves])
    parts = [jnp.broadcast_to(a, batch + jnp.shape(a)[-1:]) for a in head]
    parts += [jnp.broadcast_to(v, batch + s).reshape(batch + (math.prod(s),)) for v, s in leaves]
    return jnp.concatenate(parts, axis=-1)


_FAILED_ROW = np.array([np.nan] * 6 + [STATUS_FAILED], dtype=float)


def _group_shape(g, pose_shapes):
    if g == "fc":
        return (_N_FC,)
    if g in ("t", "dt"):
        return ()
    return tuple(pose_shapes[g[5:]])


def _group_value(g, fc_vec, t, dt, pose):
    if g == "fc":
        return np.asarray(fc_vec, float)
    if g == "t":
        return np.asarray(t, float).reshape(1)
    if g == "dt":
        return np.asarray(dt, float).reshape(1)
    return np.asarray(pose[g[5:]], float)
