"""``propagate``: fixed-step RK4 (:mod:`sixdof_jax.core.rk4`) over ``lax.scan``, with events.

``propagate`` runs ``n_steps`` fixed steps inside ``jit``, saves every ``save_every``-th state,
and stops cleanly on an event (:class:`~sixdof_jax.core.events.Event`): ground impact, a final
time, a non-finite state or a failed oracle. After the event the state is held, later samples
are masked (``valid``), and the trajectory reports which event ended it and when. At ground
impact the step that crosses the stop altitude is rejected and the crossing is found on it
afterwards (:mod:`sixdof_jax.core.impact`).

``propagate`` is one plain function for every caller: called on values, under ``jit``,
``vmap``, ``grad`` or ``jacfwd`` it traces the same program (:func:`run`, the one runner that
``propagate_batch`` maps too). The event bookkeeping of a step (:func:`settle`) is shared with
the coupled driver (:mod:`sixdof_jax.cfd.coupled`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._checks import all_concrete, is_concrete
from sixdof_jax._config import require_x64
from sixdof_jax._pytree import pytree_dataclass, static
from sixdof_jax.aero.base import (STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE, AeroResult,
                                  stateful_oracles)
from sixdof_jax.aero.callback import clear_oracle_errors, oracle_errors
from sixdof_jax.core.eom import aero_coefficients
from sixdof_jax.core.errors import PropagationError
from sixdof_jax.core.events import (COMPLETED, FINAL_TIME, GROUND_IMPACT, NONFINITE,
                                    ORACLE_FAILED, Event)
from sixdof_jax.core.impact import altitude, refine_impact
from sixdof_jax.core.memory import check_saved_size, sample_bytes
from sixdof_jax.core.progress import as_progress
from sixdof_jax.core.rk4 import FREEZES, SCHEMES, batched_like, check_scheme, flat, step_flat, unflat
from sixdof_jax.core.state import State
from sixdof_jax.env.planet import check_flat_rotation

__all__ = ["Trajectory", "Settings", "RunState", "propagate", "prepare", "run", "settle",
           "finish",
           "check_settings", "all_finite", "SCHEMES", "FREEZES", "MAX_STEPS"]


@pytree_dataclass
class Trajectory:
    """Result of :func:`propagate` (arrays with a leading sample axis where noted).

    Attributes:
        t: (n_save+1,) sample times [s] (held at the end time after an event).
        x: State with a leading (n_save+1,) axis: the state every ``save_every`` steps.
        C: (n_save+1, 6) aero coefficients at each saved state (what the oracle returned there).
        aero_status: (n_save+1,) int32 oracle status at each saved state.
        valid: (n_save+1,) bool; False for samples after the run ended.
        status: int32, the :class:`~sixdof_jax.core.events.Event` that ended the run.
        t_event: time of the event [s]: the impact time for ground impact (the crossing of
            the stop altitude, :mod:`sixdof_jax.core.impact`), the end time otherwise.
        t_end: time of the last accepted state [s].
        x_end: the last accepted state.
        n_steps: int32, the number of accepted steps.
        n_out_of_range: int32, accepted steps whose aero was evaluated out of its range.
        x_event: the state at the event: at ground impact the state interpolated to
            ``t_event``; for every other event the last accepted state, ``x_end``.
        oracle_errors: the failures the model's oracles reported during the run (a tuple of
            :class:`~sixdof_jax.aero.errors.OracleError`; static). Filled in by a call on
            values; under ``jit`` it stays empty (read ``sixdof_jax.oracle_errors(model)``).
    """

    t: jax.Array
    x: State
    C: jax.Array
    aero_status: jax.Array
    valid: jax.Array
    status: jax.Array
    t_event: jax.Array
    t_end: jax.Array
    x_end: State
    n_steps: jax.Array
    n_out_of_range: jax.Array
    x_event: State
    oracle_errors: tuple = static(())

    @property
    def event(self) -> Event:
        """The :class:`~sixdof_jax.core.events.Event` that ended the run (unbatched)."""
        return Event.of(self.status)

    @property
    def ok(self) -> bool:
        """True when the run ended normally (completed, final time or ground impact)."""
        return self.event.ok

    @property
    def message(self) -> str:
        """The ending event in words, with the first oracle error where one was recorded."""
        text = self.event.message
        return f"{text}: {self.oracle_errors[0]}" if self.oracle_errors else text


class Settings(NamedTuple):
    """The static settings of :func:`run` (hashable: part of the compiled program).

    ``rolled``: the RK4 stages as a loop (one trajectory) or written out (a batch; the same
    arithmetic, :mod:`sixdof_jax.core.rk4`). ``refine``: refine a ground crossing inside the
    program; a caller that runs :func:`~sixdof_jax.core.impact.refine_impact` itself, only
    after an impact, turns it off and receives ``(trajectory, x_hit)``. ``progress``: an object
    with ``update(n)`` (:mod:`sixdof_jax.core.progress`), or None. ``reduce``: None, or a
    reduction carried in the step loop (static; hashable): an object with ``init(model, x0,
    t0) -> acc`` and ``update(acc, model, x, t, valid) -> acc``, given the state at the start
    of every ``reduce_every``-th step (``valid``: the run had not ended there) and the final
    state (valid): the samples a run with ``save_every = reduce_every`` saves, so the result
    is that of the same reduction over them, without saving them (``save_every`` must be a
    multiple of ``reduce_every``). :func:`run` then returns ``(its result, acc)``.
    """

    n_steps: int
    save_every: int = 1
    scheme: str = "frozen"
    freeze: str = "coefficients"
    ground_stop: bool = True
    has_t_final: bool = False
    rolled: bool = True
    refine: bool = True
    progress: Any = None
    reduce: Any = None
    reduce_every: int = 1


class RunState(NamedTuple):
    """The event bookkeeping a step loop carries (:func:`settle`)."""

    n: jax.Array  #: int32 accepted steps
    done: jax.Array  #: bool: an event ended the run
    status: jax.Array  #: int32 Event code
    t_event: jax.Array  #: time of the event [s]
    n_out_of_range: jax.Array  #: int32 accepted steps with aero out of range

    @classmethod
    def start(cls, t0) -> "RunState":
        return cls(jnp.int32(0), jnp.asarray(False), jnp.int32(COMPLETED), t0, jnp.int32(0))


def settle(rs: RunState, *, t, t1, failed, bad, out_of_range, hit=False, reached=False):
    """One step's outcome: ``(accept, RunState after it)``.

    A step is rejected for a failed oracle (reported first: it explains a NaN state it
    caused), a non-finite state, or a ground impact (``hit``, at the end of the step ``t1``:
    the crossing is refined afterwards). An accepted step that ``reached`` the final time ends
    the run there. Nothing changes once ``rs.done``.
    """
    status = jnp.where(failed, ORACLE_FAILED, jnp.where(bad, NONFINITE, COMPLETED))
    reject = bad | failed
    hit = hit & ~reject
    status = jnp.where(hit, GROUND_IMPACT, status)
    t_event = jnp.where(hit, t1, t)
    reject = reject | hit
    accept = ~rs.done & ~reject
    ended = ~rs.done & reject
    reached = accept & reached
    status = jnp.where(reached, FINAL_TIME, status)
    t_event = jnp.where(reached, t1, t_event)
    ended = ended | reached
    return accept, RunState(
        rs.n + accept.astype(jnp.int32), rs.done | ended,
        jnp.where(ended, status, rs.status).astype(jnp.int32),
        jnp.where(ended, t_event, rs.t_event),
        rs.n_out_of_range + (accept & out_of_range).astype(jnp.int32))


def all_finite(x: State):
    """True when every leaf of ``x`` is finite (the non-finite-state event)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree.leaves(x)]))


def _no_aero():
    return AeroResult(jnp.zeros(6), jnp.asarray(STATUS_OK, jnp.int32))


def _scan_keep_first(step, carry, n, y0):
    """Run ``carry, y = step(carry)`` ``n`` times in one ``lax.scan``; return the last carry
    and the first ``y`` (``y0``: any value of y's structure), without stacking all ``n``."""
    def body(c, i):
        c, y_first = c
        c, y = step(c)
        return (c, jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), y, y_first)), None

    (carry, y_first), _ = jax.lax.scan(body, (carry, y0), jnp.arange(n))
    return carry, y_first


@functools.partial(jax.jit, static_argnames=("settings",))
def run(model, x0: State, dt, t0, t_final, stop_alt_m, final_aero=True, *,
        settings: Settings):
    """The compiled propagation (the one runner of ``propagate`` and ``propagate_batch``).

    ``t_final`` and ``stop_alt_m`` are read only where ``settings`` says they exist.
    ``final_aero`` (a bool, may be traced): ask the aero model for the coefficients at the
    final state (``C[-1]``, one more oracle call, at step ``n``); False: ``C[-1]`` is NaN
    (:func:`prepare` passes False for a stateful oracle, which that call would advance once
    more than the run needs).
    Returns a :class:`Trajectory`, or ``(trajectory, x_hit)`` with ``settings.refine`` off
    and a ground stop (``x_hit``: the rejected state past the ground, for
    :func:`~sixdof_jax.core.impact.refine_impact`).
    """
    s = settings
    dt = jnp.asarray(dt, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    eps_t = 1e-9 * dt  # a step shorter than this is round-off, not a step

    def one_step(carry):
        y, t, rs, a0, y_hit = carry
        h = jnp.clip(t_final - t, 0.0, dt) if s.has_t_final else dt
        y1, res = jax.lax.cond(
            rs.done, lambda: (y, _no_aero()),
            lambda: step_flat(model, y, t, h, scheme=s.scheme, step=rs.n, freeze=s.freeze,
                              rolled=s.rolled))
        t1 = t + h
        a1, hit = a0, False
        if s.ground_stop:
            a1 = altitude(model, unflat(y1), t1)
            hit = a1 < stop_alt_m
        reached = (t1 >= t_final - eps_t) if s.has_t_final else False
        accept, rs1 = settle(rs, t=t, t1=t1, failed=res.status == STATUS_FAILED,
                             bad=~jnp.all(jnp.isfinite(y1)),
                             out_of_range=res.status == STATUS_OUT_OF_RANGE, hit=hit,
                             reached=reached)
        hit_now = rs1.done & ~rs.done & (rs1.status == GROUND_IMPACT)
        carry = (jnp.where(accept, y1, y), jnp.where(accept, t1, t), rs1,
                 jnp.where(accept, a1, a0),
                 jnp.where(hit_now, y1, y_hit))  # the rejected state past the ground
        return carry, res

    def block(carry, k):
        # the first step of a block gives the coefficients at the saved state
        y, t, rs = carry[0], carry[1], carry[2]
        carry, res0 = _scan_keep_first(one_step, carry, s.save_every,
                                       batched_like(t, _no_aero()))
        if s.progress is not None:
            jax.debug.callback(lambda _: s.progress.update(1), k, ordered=True)
        return carry, (unflat(y), t, res0.C, res0.status, ~rs.done)

    def reduce_block(carry, k):
        # settings.reduce: the reduction at every reduce_every-th step's start, in the loop
        c, acc = carry
        y, t, rs = c[0], c[1], c[2]

        def part(ca):
            c, acc = ca
            acc = s.reduce.update(acc, model, unflat(c[0]), c[1], ~c[2].done)
            if s.reduce_every == 1:  # no loop of one step (a loop costs a carry copy)
                c, res0 = one_step(c)
            else:
                c, res0 = _scan_keep_first(one_step, c, s.reduce_every,
                                           batched_like(c[1], _no_aero()))
            return (c, acc), res0

        (c, acc), res0 = _scan_keep_first(part, (c, acc), s.save_every // s.reduce_every,
                                          batched_like(t, _no_aero()))
        return (c, acc), (unflat(y), t, res0.C, res0.status, ~rs.done)

    a_init = altitude(model, x0, t0) if s.ground_stop else jnp.asarray(0.0)
    y0 = flat(x0)
    carry0 = (y0, *batched_like(y0[0], (t0, RunState.start(t0), a_init)), y0)
    body = block
    if s.reduce is not None:
        body, carry0 = reduce_block, (carry0, batched_like(y0[0], s.reduce.init(model, x0, t0)))
    carry, (xs, ts, Cs, sts, valid) = jax.lax.scan(body, carry0,
                                                   jnp.arange(s.n_steps // s.save_every))
    if s.reduce is not None:
        carry, acc = carry
    y_end, t_end, rs, _, y_hit = carry
    x_end, x_hit = unflat(y_end), unflat(y_hit)
    t_event, x_event = rs.t_event, x_end
    if s.ground_stop and s.refine:
        t_event, x_event = refine_impact(model.planet, x_end, t_end, x_hit, t_event,
                                         rs.status, stop_alt_m)
    # coefficients at the final state: one more oracle call, for step n (a CFD oracle
    # advances its flow once more, to t_end, to answer it: not asked unless final_aero)
    res_end = jax.lax.cond(
        jnp.asarray(final_aero, bool),
        lambda: aero_coefficients(model, x_end, t_end, rs.n, dt)[0],
        lambda: AeroResult(jnp.full_like(Cs[-1], jnp.nan), jnp.asarray(STATUS_OK, jnp.int32)))
    cat = lambda a, b: jnp.concatenate([a, b[None]])  # noqa: E731
    traj = Trajectory(
        t=cat(ts, t_end), x=jax.tree.map(cat, xs, x_end), C=cat(Cs, res_end.C),
        aero_status=cat(sts, res_end.status), valid=cat(valid, jnp.asarray(True)),
        status=rs.status, t_event=jnp.where(rs.done, t_event, t_end), t_end=t_end,
        x_end=x_end, n_steps=rs.n, n_out_of_range=rs.n_out_of_range, x_event=x_event)
    out = (traj, x_hit) if s.ground_stop and not s.refine else traj
    if s.reduce is not None:  # the final state: the last saved sample, always valid
        return out, s.reduce.update(acc, model, x_end, t_end, jnp.asarray(True))
    return out


#: the most steps of one run: the step counter (``RunState.n``, the oracle's step) is int32
MAX_STEPS = 2**31 - 1


def check_settings(*, dt, n_steps, save_every=1, scheme="frozen", freeze="coefficients",
                   aero=None) -> None:
    """Validate :func:`propagate`'s settings (``dt`` only where it is concrete).

    Raises:
        RuntimeError: JAX's double precision is off.
        ValueError: naming the setting, what it was and what is accepted.
    """
    require_x64()
    check_scheme(scheme, freeze, aero)
    if isinstance(n_steps, bool) or not (isinstance(n_steps, (int, np.integer)) and n_steps > 0):
        raise ValueError(f"n_steps must be a positive int, got {n_steps!r}")
    if isinstance(save_every, bool) or not (isinstance(save_every, (int, np.integer))
                                            and save_every > 0):
        raise ValueError(f"save_every must be a positive int, got {save_every!r}")
    if n_steps % save_every:
        raise ValueError(f"n_steps={n_steps} is not a multiple of save_every={save_every}")
    if n_steps > MAX_STEPS:
        n = (f"about 10^{int(int(n_steps).bit_length() * 0.30103)}" if n_steps > 10**15
             else n_steps)
        raise ValueError(f"n_steps={n} is more than {MAX_STEPS}: the step counter is a "
                         f"32-bit integer; run the steps in several calls")
    if is_concrete(dt) and not (np.all(np.isfinite(dt)) and np.all(np.asarray(dt) > 0)):
        raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")


def _check_x0(x0: State) -> None:
    if all_concrete(x0):
        bad = [f for f in ("r_I", "v_B", "att", "omega_B")
               if not np.all(np.isfinite(np.asarray(getattr(x0, f))))]
        if bad:
            raise ValueError(f"initial state has non-finite {', '.join(bad)}")


def finish(traj: Trajectory, model, *, throw: bool = False):
    """A run's trajectory with the oracle errors recorded in the model's error logs (cleared
    when the run started: :func:`propagate`), raising if asked. With ``throw``, a run that
    ended early raises :class:`PropagationError` (on values: carrying the trajectory and its
    errors; traced: at run time, through a host callback).
    """
    if all_concrete(traj):
        errs = tuple(oracle_errors(model.aero))
        if errs:
            traj = dataclasses.replace(traj, oracle_errors=errs)
        if throw and not bool(np.all([Event(int(c)).ok for c in np.ravel(traj.status)])):
            raise PropagationError(traj)
    elif throw:
        jax.debug.callback(_raise_if_early, traj.status)
    return traj


def _raise_if_early(status) -> None:
    codes = {int(c) for c in np.ravel(np.asarray(status))}
    early = sorted(Event(c) for c in codes if not Event(c).ok)
    if early:
        raise PropagationError(None, event=early[0])


def propagate(
    model,
    x0: State,
    *,
    dt,
    n_steps: int,
    save_every: int = 1,
    t0=0.0,
    scheme: str = "frozen",
    t_final=None,
    stop_alt_m="auto",
    freeze: str = "coefficients",
    progress=None,
    throw: bool = False,
    final_aero=None,
) -> Trajectory:
    """Propagate one vehicle with fixed-step RK4 inside ``jit``.

    Batch with ``jax.vmap`` over ``x0`` and/or any array leaf of ``model`` (or
    :func:`~sixdof_jax.batch.propagate_batch`); differentiate with ``jax.grad``/``jax.jacfwd``
    with respect to both.

    Arguments:
        model: a :class:`~sixdof_jax.core.model.Model`.
        x0: initial :class:`~sixdof_jax.core.state.State` at ``t0``.
        dt: step [s], > 0 (may be traced).
        n_steps: number of steps (static), a multiple of ``save_every``.
        save_every: keep every N-th state (static).
        t0: initial time [s] since epoch (E = I at t = 0).
        scheme: ``"frozen"`` (paper: aero once per step) or ``"standard"`` RK4 (static).
        t_final: stop at this time [s]; the last step is shortened to land on it. ``None``:
            run ``n_steps``.
        stop_alt_m: stop at ground impact when the geodetic altitude falls below this [m];
            ``None`` disables the check. The default, ``"auto"``, is what the start implies:
            0 m (sea level, the ground plane) for a start above 0 m, and no ground stop for
            a start at or below 0 m (a range shot fired at ground level would otherwise end
            as a ground impact after zero steps); a case's own ``stop_alt_m`` is a number.
        freeze: what a frozen step holds (static): ``"coefficients"`` or ``"loads"``
            (:mod:`sixdof_jax.core.rk4`).
        progress: ``True`` for a tqdm bar, or an object with ``start(total)``, ``update(n)``
            and ``close()`` (:mod:`sixdof_jax.core.progress`; static and keyed by identity,
            so pass one object to reuse the compiled program across runs; under ``jit`` it
            is driven each time the program runs). ``None``/``False``: none.
        throw: raise :class:`~sixdof_jax.core.errors.PropagationError` when the run ends early
            (a non-finite state or a failed oracle) instead of returning it as data.
        final_aero: ask the aero model for the coefficients at the final state (``C[-1]``).
            ``None`` (default): yes, unless the aero tree holds a stateful oracle, which the
            call would advance once more than the ``n_steps`` it needs; then ``C[-1]`` is NaN.

    Returns:
        A :class:`Trajectory`.

    Raises:
        RuntimeError: JAX's double precision is off.
        ValueError: for a non-positive or non-finite ``dt``, a bad ``scheme`` or ``freeze``,
            ``n_steps`` not a positive multiple of ``save_every`` or above :data:`MAX_STEPS`,
            a non-finite initial state, or (a call on values) saved samples that would not
            fit in memory (:mod:`sixdof_jax.core.memory`).
        PropagationError: with ``throw=True``, for a run that ended early.
    """
    args, settings = prepare(model, x0, dt=dt, n_steps=n_steps, save_every=save_every, t0=t0,
                             scheme=scheme, t_final=t_final, stop_alt_m=stop_alt_m,
                             freeze=freeze, progress=progress, final_aero=final_aero)
    clear_oracle_errors(model.aero)  # this run's failures go on its trajectory
    bar, total = settings.progress, n_steps // save_every
    if bar is not None and not all_concrete(args):
        # traced (jit, vmap, grad): the reporter starts and closes when the program runs,
        # in order with its updates, not once at trace time
        jax.debug.callback(lambda: bar.start(total), ordered=True)
        traj = run(*args, settings=settings)
        jax.debug.callback(bar.close, ordered=True)
        return finish(traj, model, throw=throw)
    if bar is not None:
        bar.start(total)
    try:
        traj = run(*args, settings=settings)
        if bar is not None:
            jax.block_until_ready(traj)
    finally:
        if bar is not None:
            bar.close()
    return finish(traj, model, throw=throw)


def prepare(model, x0: State, *, dt, n_steps: int, save_every: int = 1, t0=0.0,
            scheme: str = "frozen", t_final=None, stop_alt_m="auto",
            freeze: str = "coefficients", progress=None,
            final_aero=None) -> tuple[tuple, Settings]:
    """:func:`propagate`'s arguments checked: ``(args, settings)`` for
    ``run(*args, settings=settings)`` (the command line runs that through a kept program).

    Raises:
        as :func:`propagate`.
    """
    check_settings(dt=dt, n_steps=n_steps, save_every=save_every, scheme=scheme, freeze=freeze,
                   aero=model.aero)
    check_flat_rotation(model.planet)
    _check_x0(x0)
    if all_concrete((model, x0, dt)):  # on values: refuse a run whose samples cannot fit
        check_saved_size(n_steps, save_every, sample_bytes(x0))
    if final_aero is None:
        final_aero = not stateful_oracles(model.aero)
    settings = Settings(n_steps=int(n_steps), save_every=int(save_every), scheme=scheme,
                        freeze=freeze, ground_stop=stop_alt_m is not None,
                        has_t_final=t_final is not None, progress=as_progress(progress))
    return (model, x0, dt, t0, t_final, _stop_level(model, x0, t0, stop_alt_m),
            jnp.asarray(final_aero, bool)), settings


#: the ground-stop level of ``stop_alt_m="auto"`` for a start at or below 0 m: never reached
_NO_STOP_M = -1.0e30


def _stop_level(model, x0: State, t0, stop_alt_m):
    """The stop altitude ``run`` is given: ``stop_alt_m`` itself, or for ``"auto"`` 0 m where
    the start is above 0 m and a level never reached where it is not (works traced: each
    member of a vmapped batch by its own start)."""
    if not isinstance(stop_alt_m, str):
        return stop_alt_m
    if stop_alt_m != "auto":
        raise ValueError(f"stop_alt_m must be a height [m], None or 'auto', got {stop_alt_m!r}")
    a0 = altitude(model, x0, jnp.asarray(t0, dtype=float))
    return jnp.where(a0 > 0.0, 0.0, _NO_STOP_M)
