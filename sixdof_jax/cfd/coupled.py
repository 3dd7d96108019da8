"""The coupled driver: propagator ↔ flow solver with Δt = k·Δt_fs, jets and the startup history.

:func:`propagate_coupled` runs the staggered coupling of docs/design.md section 4 inside one
``jit``/``lax.scan``: at t_n the flow solver receives the k substep poses between X(t_{n−1})
and X(t_n) (:mod:`sixdof_jax.cfd.interpolate`) and the k substep plenum ratios (the ramp of
equation 25, :mod:`sixdof_jax.cfd.jets`), advances its flow to t_n and returns C(t_n); RK4 with
C(t_n) frozen (``freeze = "coefficients" | "loads"``) plus the jets' own thrust gives
X(t_{n+1}). Any aero model is the oracle: a :class:`~sixdof_jax.aero.callback.Callback` around
a numpy backend (the FUN3D backend, :mod:`oracles.fun3d`), or a native model.

What the oracle is sent (``ctx.pose``, a :class:`CoupledPose`; through the callback bridge it
arrives as ``OracleRequest.pose``, a dict of arrays): the frame chain's pose at t_n (the
:class:`~sixdof_jax.env.frames.CFDPose` fields) and, per substep j = 1..k, ``sub_t_nd`` (k,),
``sub_T_nd`` (k, 4, 4) grid → O transforms in grid units, ``sub_R_OF``, ``sub_r_g_O_nd``,
``sub_v_g_O_nd``, ``sub_omega_rel_F_nd``, and the jets' ``jet_p0`` [Pa], ``jet_PR``, ``jet_TR``
(k, n_jets). ``oracles.fun3d.request.substeps`` reads them on the oracle side.

The first request (step 0) is the flow solver's start: its k substeps all sit at the first
state (no motion, no ramp). With a startup history (:mod:`sixdof_jax.cfd.startup`) the first
``n_hist`` steps are forced motion along the history (the oracle is asked, the state is
prescribed), then the vehicle flies free from X(t0).

For the quintic (C²) interpolation the end acceleration at X(t_n) comes from the equations of
motion with the previous step's coefficients (C(t_n) is what is being asked for) and is carried
to the next interval, so both intervals meeting at a knot use the same one.

Stops on an oracle failure or a non-finite state (state held, later samples masked); no ground
event (use :func:`sixdof_jax.core.integrate.propagate` for that).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._pytree import pytree_dataclass, static
from sixdof_jax.aero.base import (STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE, Aero,
                                  AeroContext, AeroResult)
from sixdof_jax.cfd import jets as _jets
from sixdof_jax.env.frames import CFDPose, cfd_pose, grid_transform_nd, make_reference
from sixdof_jax.cfd.interpolate import ORDERS, end_accelerations, substep_states
from sixdof_jax.aero.callback import clear_oracle_errors
from sixdof_jax.core.integrate import (FREEZES, RunState, Trajectory, all_finite, check_settings,
                                      finish, settle)
from sixdof_jax.core.rk4 import rk4_step
from sixdof_jax.core.state import State
from sixdof_jax.core.airdata import air_data

__all__ = ["Coupling", "CoupledPose", "CoupledTrajectory", "CoupledCarry", "propagate_coupled",
           "start", "advance", "as_trajectory"]

SUB_FIELDS = ("sub_t_nd", "sub_T_nd", "sub_R_OF", "sub_r_g_O_nd", "sub_v_g_O_nd",
              "sub_omega_rel_F_nd", "jet_p0", "jet_PR", "jet_TR")


class CoupledPose(NamedTuple):
    """What the flow solver is sent each step (the CFDPose at t_n plus the substeps)."""

    R_OF: jax.Array
    omega_rel_F: jax.Array
    r_O: jax.Array
    r_g_O: jax.Array
    v_g_O: jax.Array
    r_O_nd: jax.Array
    r_g_O_nd: jax.Array
    v_g_O_nd: jax.Array
    omega_rel_F_nd: jax.Array
    t_nd: jax.Array
    sub_t_nd: jax.Array  #: (k,) nondimensional substep times
    sub_T_nd: jax.Array  #: (k, 4, 4) grid → O transforms, grid units
    sub_R_OF: jax.Array  #: (k, 3, 3)
    sub_r_g_O_nd: jax.Array  #: (k, 3)
    sub_v_g_O_nd: jax.Array  #: (k, 3)
    sub_omega_rel_F_nd: jax.Array  #: (k, 3)
    jet_p0: jax.Array  #: (k, n_jets) plenum total pressure [Pa]
    jet_PR: jax.Array  #: (k, n_jets) eq 26
    jet_TR: jax.Array  #: (k, n_jets) eq 27


@pytree_dataclass
class Coupling:
    """Settings of a coupled run.

    Attributes:
        ref: the frame chain's :class:`~sixdof_jax.env.frames.FrameReference` (``None``:
            built from the initial state with the CG at the grid origin, L_grid = 1 per
            reference length, a_ref the initial speed of sound).
        k: flow-solver substeps per propagator step (Δt = k Δt_fs), static.
        order: ``"cubic"`` (paper, C¹) or ``"quintic"`` (C²) substep interpolation, static.
        freeze: ``"coefficients"`` or ``"loads"`` held across the RK4 stages, static.
        jets: :class:`~sixdof_jax.cfd.jets.Jets` or ``None``.
        controller: an open-loop :class:`~sixdof_jax.cfd.jets.Schedule` (a pytree), or
        control_fn: a pure JAX function ``(t, x) -> (p0_cmd [Pa], T0_cmd [K])`` of the state
            (closed loop; static, hashed by identity). One of them is needed with jets.
        p0_init_Pa: (n_jets,) initial plenum pressures, or ``None`` (ambient).
    """

    ref: Any = None
    k: int = static(1)
    order: str = static("cubic")
    freeze: str = static("coefficients")
    jets: Any = None
    controller: Any = None
    p0_init_Pa: Any = None
    control_fn: Any = static(None)


@pytree_dataclass
class CoupledTrajectory(Trajectory):
    """Result of :func:`propagate_coupled`: a :class:`~sixdof_jax.core.integrate.Trajectory`
    with one sample per oracle request (leading axis N), and what the coupling sent.

    The :class:`~sixdof_jax.core.integrate.Trajectory` fields mean what they mean there:
    ``t``, ``x``, ``C``, ``aero_status`` and ``valid`` per request (forced history first, then
    free flight); ``status`` the event that ended the run (completed, a failed oracle or a
    non-finite state: the coupled driver has no ground stop), ``t_event = t_end`` and
    ``x_event = x_end`` the time and state after the last step, ``n_steps`` the steps taken
    (history included). Beyond them:

    Attributes:
        forced: (N,) True for the startup history's forced-motion steps.
        p0: (N, k, n_jets) plenum pressures at the substeps; PR, TR: eqs 26–27 there.
        T_nd: (N, k, 4, 4) the substep transforms sent.
        F_jet_B, M_jet_B: (N, 3) the jets' own load used for the step from t_n [N, N m].
    """

    forced: jax.Array = None  # type: ignore[assignment]
    p0: jax.Array = None  # type: ignore[assignment]
    PR: jax.Array = None  # type: ignore[assignment]
    TR: jax.Array = None  # type: ignore[assignment]
    T_nd: jax.Array = None  # type: ignore[assignment]
    F_jet_B: jax.Array = None  # type: ignore[assignment]
    M_jet_B: jax.Array = None  # type: ignore[assignment]


@pytree_dataclass
class _Held(Aero):
    """An aero model that returns a fixed result (the coefficients of this step)."""

    res: AeroResult

    def __call__(self, fc, ctx):
        return self.res


def _where(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


class CoupledCarry(NamedTuple):
    """What one step of the coupled driver hands to the next (the scan's carry).

    A chunked run (:func:`advance`) starts from the carry where the previous chunk ended, so
    it is the same arithmetic as one uninterrupted run; :mod:`sixdof_jax.cfd.runlog` writes it
    at each checkpoint (JSON floats, exact) so that a resume restores it.
    """

    x_prev: State  #: X(t_{n−1}): the start of the interval the substeps interpolate
    x: State  #: X(t_n): the state the next request is for
    t: jax.Array  #: t_n [s] (carried, not recomputed)
    acc_a: tuple  #: (a_I, ω̇_B) at X(t_{n−1}): the quintic's start acceleration
    p0: jax.Array  #: (n_jets,) plenum pressures after the last substep [Pa]
    C_prev: jax.Array  #: (6,) the previous request's coefficients
    extra_prev: tuple  #: (F_B, M_B) the jets' own load of the previous step
    run: RunState  #: the event bookkeeping, as ``propagate``'s (``run.n``: global request index)

    @property
    def n(self):
        """int32 global request index (history steps included)."""
        return self.run.n

    @property
    def done(self):
        """bool: the run stopped."""
        return self.run.done

    @property
    def status(self):
        """int32 :class:`~sixdof_jax.core.events.Event` code."""
        return self.run.status


def _air(model, x, t):
    return air_data(model, x, t, model.rates)


@jax.jit
def _start_carry(model, x0, dt, t0, coupling, hist_x):
    cp, jets = coupling, coupling.jets
    n_hist = 0 if hist_x is None else hist_x.r_I.shape[0]
    t_start = t0 - n_hist * jnp.asarray(dt, float)
    first = x0 if hist_x is None else jax.tree.map(lambda a: a[0], hist_x)
    a0 = _air(model, first, t_start).air
    p0_init = (jnp.zeros(0) if jets is None else
               (jnp.broadcast_to(a0.p, (jets.n,)) if cp.p0_init_Pa is None
                else jnp.asarray(cp.p0_init_Pa, float)))
    zero3 = jnp.zeros(3)
    acc0 = end_accelerations(model, first, t_start, jnp.zeros(6))
    t_start = jnp.asarray(t_start, float)
    return CoupledCarry(first, first, t_start, acc0, p0_init, jnp.zeros(6), (zero3, zero3),
                        RunState.start(t_start))


def _forced_inputs(x0, hist_x, start: int, n: int):
    """The prescribed state after each of requests ``start .. start+n−1``: history ``i+1`` while
    in the history, then X(t0) (also the unused filler of the free steps)."""
    ext = jax.tree.map(lambda a: a[None], x0) if hist_x is None else jax.tree.map(
        lambda h, a: jnp.concatenate([h, a[None]]), hist_x, x0)
    n_hist = ext.r_I.shape[0] - 1
    idx = np.minimum(np.arange(start, start + n) + 1, n_hist)
    return jax.tree.map(lambda a: a[idx], ext)


@functools.partial(jax.jit, static_argnames=("n_hist",))
def _run(model, dt, coupling, carry0, forced_next, *, n_hist):
    cp = coupling
    k, jets = cp.k, cp.jets
    dt = jnp.asarray(dt, float)

    def air(x, t):
        return _air(model, x, t)

    zero3 = jnp.zeros(3)

    def body(carry, xs_in):
        x_prev, x, t, acc_a, p0, C_prev, extra_prev, rs = carry
        n, done = rs.n, rs.done
        x_forced = xs_in
        started = n > 0
        # -- substeps between X(t_{n-1}) and X(t_n); the start: all at X(t_0), no ramp
        if cp.order == "quintic":
            acc_b = end_accelerations(model, x, t, C_prev, extra_prev)
            kw = dict(order=cp.order, acc_a=acc_a, acc_b=acc_b)
        else:
            kw = {}
        sub = substep_states(_where(started, x_prev, x), x, dt, k, **kw)
        sub = _where(started, sub, jax.tree.map(lambda a: jnp.broadcast_to(a, (k,) + a.shape), x))
        t_sub = t - dt + dt * jnp.arange(1, k + 1) / k
        t_sub = jnp.where(started, t_sub, t)
        poses = jax.vmap(lambda xs, ts: cfd_pose(model.planet, xs, ts, cp.ref))(sub, t_sub)
        T_nd = jax.vmap(grid_transform_nd)(poses)
        # -- the plenum ramp (eq 25) per substep, ratios (26)-(27)
        dt_fs = jnp.where(started, dt / k, 0.0)

        def ramp(p, j):
            xs_j = jax.tree.map(lambda a: a[j], sub)
            air_j = air(xs_j, t_sub[j]).air
            if jets is None:
                return p, (p, p, p)
            ctrl = cp.controller if cp.controller is not None else cp.control_fn
            p_cmd, T_cmd = _jets.commands(jets, ctrl, t_sub[j], xs_j, air_j.p)
            p = _jets.plenum_ramp(jets, p, p_cmd, dt_fs)
            PR, TR = _jets.ratios(p, T_cmd, air_j.p, air_j.T)
            return p, (p, PR, TR)

        p0_new, (p_sub, PR, TR) = jax.lax.scan(ramp, p0, jnp.arange(k))
        pose_n = cfd_pose(model.planet, x, t, cp.ref)
        ctx_pose = CoupledPose(*pose_n, sub_t_nd=poses.t_nd, sub_T_nd=T_nd, sub_R_OF=poses.R_OF,
                               sub_r_g_O_nd=poses.r_g_O_nd, sub_v_g_O_nd=poses.v_g_O_nd,
                               sub_omega_rel_F_nd=poses.omega_rel_F_nd,
                               jet_p0=p_sub, jet_PR=PR, jet_TR=TR)
        ad = air(x, t)
        # once the run has ended the flow solver is not asked again (a CFD step costs
        # minutes, and a failed solver would only fail again); those samples are masked
        res = jax.lax.cond(
            done, lambda: AeroResult(jnp.zeros(6), jnp.asarray(STATUS_OK, jnp.int32)),
            lambda: model.aero(ad.fc, AeroContext(t=t, step=n, dt=dt, pose=ctx_pose,
                                                  v_air_B=ad.v_air_B, alt=ad.alt)))
        # -- the jets' own load, held over the step
        if jets is None:
            extra = (zero3, zero3)
        else:
            extra = _jets.jet_loads(jets, p0_new, ad.air.p)
        held = dataclasses.replace(model, aero=_Held(res))
        x_rk, _ = rk4_step(held, x, t, dt, freeze=cp.freeze, extra_B=extra)
        # the acceleration at X(t_n) that starts the next interval: the one this interval
        # ended with (C² across the knot); at the start, with the coefficients just returned
        if cp.order == "quintic":
            acc_next = _where(started, acc_b, end_accelerations(model, x, t, res.C, extra))
        else:
            acc_next = acc_a
        forced = n + 1 <= n_hist
        x1 = _where(forced, x_forced, x_rk)
        # the event bookkeeping of propagate's step loop (no ground stop, no final time)
        go, rs1 = settle(rs, t=t, t1=t + dt, failed=res.status == STATUS_FAILED,
                         bad=~all_finite(x1), out_of_range=res.status == STATUS_OUT_OF_RANGE)
        out = (t, x, res.C, res.status, n < n_hist, ~done, p_sub, PR, TR, T_nd, extra[0],
               extra[1])
        carry = CoupledCarry(
            _where(go, x, x_prev), _where(go, x1, x), jnp.where(go, t + dt, t),
            _where(go, acc_next, acc_a), jnp.where(go, p0_new, p0),
            jnp.where(go, res.C, C_prev), _where(go, extra, extra_prev), rs1)
        return carry, out

    carry, out = jax.lax.scan(body, carry0, forced_next)
    t, x, C, st, forced, valid, p_sub, PR, TR, T_nd, Fj, Mj = out
    rs = carry.run
    return CoupledTrajectory(
        t=t, x=x, C=C, aero_status=st, valid=valid, status=rs.status, t_event=carry.t,
        t_end=carry.t, x_end=carry.x, n_steps=rs.n, n_out_of_range=rs.n_out_of_range,
        x_event=carry.x, forced=forced, p0=p_sub, PR=PR, TR=TR, T_nd=T_nd, F_jet_B=Fj,
        M_jet_B=Mj), carry


def _checked(model, x0: State, t0, coupling: Coupling) -> Coupling:
    """Validate the settings; fill in the default frame reference from X(t0)."""
    cp = coupling
    if not isinstance(cp, Coupling):
        raise ValueError(f"coupling must be a sixdof_jax.cfd.coupled.Coupling, got "
                         f"{type(cp).__name__}")
    if cp.order not in ORDERS:
        raise ValueError(f"coupling.order={cp.order!r} is not one of {ORDERS}")
    if cp.freeze not in FREEZES:
        raise ValueError(f"coupling.freeze={cp.freeze!r} is not one of {FREEZES}")
    if not (isinstance(cp.k, int) and cp.k >= 1):
        raise ValueError(f"coupling.k must be a positive int (substeps per step), got {cp.k!r}")
    if cp.jets is not None and (cp.controller is None) == (cp.control_fn is None):
        raise ValueError("coupling.jets needs exactly one of controller (a jets.Schedule) and "
                         "control_fn (a function (t, x) -> (p0_cmd, T0_cmd))")
    if not x0.uses_quaternion:
        raise ValueError("propagate_coupled needs a quaternion state (attitude = 'quaternion')")
    if cp.ref is None:
        a = air_data(model, x0, t0, model.rates).fc.a
        cp = dataclasses.replace(cp, ref=make_reference(
            model.planet, x0, t0, r_cg_F=jnp.zeros(3), L_grid=1.0, L_ref=model.vehicle.L_m,
            a_ref=a))
    return cp


def _n_hist(history) -> int:
    return 0 if history is None else int(history.r_I.shape[0])


def start(model, x0: State, *, dt, t0=0.0, coupling: Coupling, history=None):
    """The settings (frame reference filled in) and the carry before the first request.

    Returns:
        ``(coupling, carry)``: the :class:`Coupling` to pass to :func:`advance` and the
        :class:`CoupledCarry` at the first state (the history's first, or X(t0)).
    """
    check_settings(dt=dt, n_steps=1)
    cp = _checked(model, x0, t0, coupling)
    return cp, _start_carry(model, x0, dt, jnp.asarray(t0, float), cp, history)


def advance(model, carry: CoupledCarry, *, dt, n_steps: int, coupling: Coupling, x0: State,
            history=None):
    """``n_steps`` requests of the coupled driver from ``carry`` (a chunk of a longer run).

    ``coupling`` is the one :func:`start` returned; ``x0`` and ``history`` are the run's (they
    prescribe the forced steps). Chunks in sequence are the same arithmetic as one
    :func:`propagate_coupled` call of their total length, history boundaries included.

    Returns:
        ``(trajectory, carry)``: the chunk's :class:`CoupledTrajectory` and its final carry.
    """
    check_settings(dt=dt, n_steps=n_steps)
    n_hist = _n_hist(history)
    forced = _forced_inputs(x0, history, int(carry.n), n_steps)
    return _run(model, dt, coupling, carry, forced, n_hist=n_hist)


def propagate_coupled(model, x0: State, *, dt, n_steps: int, t0=0.0, coupling: Coupling,
                      history=None, throw: bool = False) -> CoupledTrajectory:
    """Propagate with a (stateful) flow-solver oracle, substeps, jets and a startup history.

    Arguments:
        model: the :class:`~sixdof_jax.core.model.Model`; ``model.aero`` is the oracle.
        x0: the state at ``t0`` (quaternion attitude).
        dt: propagator step Δt [s] (the flow solver steps Δt/k).
        n_steps: free-flight steps (static).
        t0: time of ``x0`` [s].
        coupling: a :class:`Coupling`.
        history: ``None`` (cold start: the flow solver starts at X(t0)) or the states of a
            startup history (:func:`sixdof_jax.cfd.startup.history`), a State with a leading
            (n_hist,) axis at ``t0 − n_hist Δt … t0 − Δt``.

        throw: raise :class:`~sixdof_jax.core.errors.PropagationError` for a run that ends
            early (a failed oracle or a non-finite state), as ``propagate`` does.

    Returns:
        A :class:`CoupledTrajectory` with ``n_hist + n_steps`` samples. (The same run in
        chunks with a durable log: :func:`sixdof_jax.cfd.runlog.run_coupled`.)

    Raises:
        RuntimeError: JAX's double precision is off.
        ValueError: a bad order, freeze, k, step count (as ``propagate``'s), a ``dt`` that is
            not finite and > 0, or jets without a controller.
    """
    check_settings(dt=dt, n_steps=n_steps)  # as propagate's: x64, dt > 0, the step count
    cp, carry = start(model, x0, dt=dt, t0=t0, coupling=coupling, history=history)
    clear_oracle_errors(model.aero)  # this run's failures go on its trajectory
    tr, _ = advance(model, carry, dt=dt, n_steps=_n_hist(history) + n_steps, coupling=cp,
                    x0=x0, history=history)
    return finish(tr, model, throw=throw)


def as_trajectory(tr: CoupledTrajectory) -> Trajectory:
    """The :class:`~sixdof_jax.core.integrate.Trajectory` part of a coupled run (the outputs of
    :mod:`sixdof_jax.io.outputs` read only those fields)."""
    return Trajectory(**{f.name: getattr(tr, f.name) for f in dataclasses.fields(Trajectory)})


# CoupledPose starts with CFDPose's fields, in its order (built as CoupledPose(*pose, ...))
assert CoupledPose._fields[: len(CFDPose._fields)] == CFDPose._fields
