"""RK4 with frozen or re-evaluated aero (paper eqs. 7–8), and ``propagate`` over ``lax.scan``.

``rk4_step`` is the paper's scheme with the fourth stage corrected to
``k4 = f(X + Δt k3, t + Δt)`` (the paper prints k1; docs/design.md section 4). With
``scheme="frozen"`` the aero oracle is asked once per step, at ``X(t_n)``, and its
coefficients are held across the four stages while gravity, the atmosphere and the dynamic
pressure are re-evaluated at each stage (paper section II). With ``scheme="standard"`` the
aero is re-evaluated at every stage: classical 4th-order RK4. Holding the coefficients makes
the aero contribution first order in Δt (the stage values err by O(Δt)), so the frozen scheme
is globally first order whenever the coefficients vary along the trajectory, and keeps 4th
order when they are constant (``tests/core/test_integrate.py`` measures both).

``propagate`` runs ``n_steps`` fixed steps inside ``jit``, saves every ``save_every``-th state,
and stops cleanly on an event: ground impact, a final time, a non-finite state or a failed
oracle. After the event the state is held, later samples are masked (``valid``), and the
trajectory reports which event ended it and when.

Ground impact: the step that takes the altitude below ``stop_alt_m`` is rejected (``x_end``
stays the last state above ground) and, once after the scan, the crossing is found on that
step by a cubic Hermite of the altitude in time, from the altitudes and altitude rates (the
local-vertical component of the Earth-relative velocity) at both ends, solved by bracketed
Newton iterations. ``t_event`` is the crossing time and ``x_event`` the state there: position
and inertial velocity from the cubic Hermite of ``r_I`` (slopes ``v_I``) and its derivative,
the attitude by normalized linear interpolation of the quaternion and the rates linearly
(both first order over the step: the attitude at impact matters less than where and how fast
the vehicle lands). The interpolation is third order locally, like the Hermite dense output
of an RK4 step, and exact when the trajectory over the step is a polynomial of degree <= 3
(a drag-free flat-Earth fall: ``tests/core/test_impact.py``).

What a frozen step holds (``freeze``, static): ``"coefficients"`` (default, the paper's POST2
coupling) holds the six coefficients and re-evaluates the dynamic pressure at each stage, so
the aero load follows Q(t); ``"loads"`` (what the FUN3D 6DOF library does) holds the body-axis
aero force and moment computed at ``X(t_n)``. Both are first order in the aero; they differ by
the stage-to-stage change of Q (``benchmarks/cross_code_anf.py --freeze``; docs/cfd.md).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax import _exported
from sixdof_jax._checks import all_concrete, is_concrete
from sixdof_jax._config import require_x64
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax._xla_flags import ScalarJit
from sixdof_jax.aero.tree import stateful_oracles
from sixdof_jax.aero.base import STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE, AeroResult, loads_B
from sixdof_jax.core.eom import aero_coefficients, state_derivative
from sixdof_jax.env.airdata import air_data
from sixdof_jax.env.planet import (R_EI, R_VE_sc, check_flat_rotation, ecef_to_geodetic_sc,
                                   omega_IE_I)
from sixdof_jax.core.rotations import matvec, quat_normalize
from sixdof_jax.core.events import (
    COMPLETED,
    EVENTS,
    FINAL_TIME,
    GROUND_IMPACT,
    NONFINITE,
    ORACLE_FAILED,
    any_ground_impact,
    is_ok,
    message,
)
from sixdof_jax.core.state import R_IB, State

__all__ = [
    "SCHEMES",
    "FREEZES",
    "EVENTS",
    "COMPLETED",
    "GROUND_IMPACT",
    "FINAL_TIME",
    "NONFINITE",
    "ORACLE_FAILED",
    "rk4_step",
    "propagate",
    "Trajectory",
]

SCHEMES = ("frozen", "standard")
FREEZES = ("coefficients", "loads")


def _flat(x: State):
    """The state as one flat vector, ``[r_I, v_B, att, omega_B]``: (13,) with a quaternion,
    (12,) with Euler angles.

    Why: the RK4 stage arithmetic, the held-state selects and the finiteness test are then
    one elementwise loop each over a (batch, 13) array under ``vmap``, instead of one per
    leaf of four leaves of different shapes (docs/speed.md).
    """
    return jnp.concatenate([x.r_I, x.v_B, x.att, x.omega_B], axis=-1)


def _unflat(y) -> State:
    """Inverse of :func:`_flat` (the attitude's length from the vector's: 13 -> quaternion)."""
    n_att = y.shape[-1] - 9
    return State(r_I=y[..., 0:3], v_B=y[..., 3:6], att=y[..., 6:6 + n_att],
                 omega_B=y[..., 6 + n_att:])


def _renormalize(y):
    """The quaternion of a flat state scaled to unit norm (``quat_normalize``)."""
    if y.shape[-1] != 13:
        return y
    return jnp.concatenate([y[..., 0:6], quat_normalize(y[..., 6:10]), y[..., 10:13]], axis=-1)


def rk4_step(model, x: State, t, dt, *, scheme: str = "frozen", step=0,
             freeze: str = "coefficients", extra_B=None) -> tuple[State, AeroResult]:
    """One RK4 step from ``(x, t)`` to ``t + dt`` (paper eqs. 7–8, k4 corrected).

    Arguments:
        model: a :class:`~sixdof_jax.core.model.Model`.
        x: the state at ``t``.
        t: time [s]; dt: step [s].
        scheme: ``"frozen"`` (aero asked once, at ``X(t_n)``, held across the stages) or
            ``"standard"`` (aero at every stage).
        step: the step index n, passed to the oracle.
        freeze: for the frozen scheme, what is held across the stages: ``"coefficients"``
            (Q re-evaluated per stage) or ``"loads"`` (the aero force and moment at X(t_n)).
        extra_B: optional extra body load ``(F_B, M_B)`` held over the step (jet thrust).

    Returns:
        ``(x_next, aero)``: the new state (quaternion renormalized) and the aero result at
        ``X(t_n)`` (the one a frozen step used; for the standard scheme, its first stage).
    """
    y1, res1 = _rk4_flat(model, _flat(x), t, dt, scheme=scheme, step=step, freeze=freeze,
                         extra_B=extra_B)
    return _unflat(y1), res1


#: RK4 nodes and weights (paper eqs. 7-8, k4 corrected): X_i = X_n + c_i Δt k_{i-1},
#: ΔX = Δt Σ b_i k_i / 6
_RK4_C = (0.0, 0.5, 0.5, 1.0)
_RK4_B = (1.0, 2.0, 2.0, 1.0)


def _rk4_flat(model, y: tuple, t, dt, *, scheme, step, freeze, extra_B=None, rolled=False):
    """:func:`rk4_step` on a flat state vector (:func:`_flat`): the stages are combined as
    one vector; the equations of motion see a :class:`State`.

    ``rolled`` (static): the four stages as a ``fori_loop`` over one traced stage instead
    of four traced copies (the frozen scheme asks the oracle in a ``lax.cond`` on the stage
    index, taken at the first stage only; the index is never batched, so under ``vmap`` it
    stays a branch): the same sums in the same order, so the same numbers to round-off (the
    compiler may contract them differently), and one traced copy of the stage to trace and
    compile instead of four; for one trajectory it runs as fast, for a ``vmap`` batch 5-15%
    slower (it keeps XLA from fusing across stages), so ``propagate`` rolls and
    ``propagate_batch`` does not (docs/speed.md, fifth and sixth rounds).
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme={scheme!r} is not one of {SCHEMES}")
    if freeze not in FREEZES:
        raise ValueError(f"freeze={freeze!r} is not one of {FREEZES}")
    if scheme == "standard" and stateful_oracles(model.aero):  # anywhere in the aero tree
        # a step-keyed stateful oracle (CFD) answers once per step: four stage requests
        # would silently get the same answer, i.e. a frozen step under another name
        raise ValueError("scheme='standard' needs an oracle that can be asked at every RK4 "
                         "stage; this oracle is stateful (stateless = False): use 'frozen'")
    hold_loads = scheme == "frozen" and freeze == "loads"
    if rolled:
        return _rk4_rolled(model, y, t, dt, scheme=scheme, step=step, hold_loads=hold_loads,
                           extra_B=extra_B)
    x = _unflat(y)
    res1, ad1 = aero_coefficients(model, x, t, step, dt)
    C_held, held_B = res1.C, extra_B
    if hold_loads:
        C_held = jnp.zeros_like(res1.C)
        held_B = _held_load(model.vehicle, res1.C, ad1.fc.Q, extra_B)

    def f(ys, ts):
        xs = _unflat(ys)
        if scheme == "frozen":
            return _flat(state_derivative(model, xs, ts, C_held, extra_B=held_B)[0])
        res, ad = aero_coefficients(model, xs, ts, step, dt)
        return _flat(state_derivative(model, xs, ts, res.C, ad, extra_B=extra_B)[0])

    k1 = _flat(state_derivative(model, x, t, res1.C, ad1, extra_B=extra_B)[0])
    k2 = f(y + 0.5 * dt * k1, t + 0.5 * dt)
    k3 = f(y + 0.5 * dt * k2, t + 0.5 * dt)
    k4 = f(y + dt * k3, t + dt)  # erratum: the paper prints k1 here
    incr = (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
    return _renormalize(y + dt * incr), res1


def _held_load(vehicle, C, Q, extra_B):
    """What a frozen step holding loads applies at every stage: the aero load of the
    coefficients ``C`` at dynamic pressure ``Q`` (at X_n), plus the extra load if any."""
    F1, M1 = loads_B(C, Q, vehicle.S_m2, vehicle.L_axes_m)
    return (F1, M1) if extra_B is None else (F1 + extra_B[0], M1 + extra_B[1])


def _rk4_rolled(model, y, t, dt, *, scheme, step, hold_loads, extra_B):
    """The four stages of :func:`_rk4_flat` as one loop (its ``rolled``).

    Stage i evaluates ``X_i = X_n + c_i Δt k_{i-1}`` (``k_0 = 0``, so ``X_1 = X_n``) and
    adds ``b_i k_i`` to a sum that starts at zero: ``0 + k1 + 2 k2 + 2 k3 + k4``, the
    written-out sum. The frozen scheme's oracle answer (and, holding loads, the load it
    gives at ``X_n``) is taken at stage 1 and carried; the standard scheme asks at every
    stage and keeps the first answer to return.
    """
    c, b = jnp.asarray(_RK4_C), jnp.asarray(_RK4_B)
    zero3 = jnp.zeros(3)
    extra = (zero3, zero3) if extra_B is None else extra_B

    def ask(xs, ts, ad):
        return aero_coefficients(model, xs, ts, step, dt, ad=ad)[0]

    def stage(i, carry):
        k, acc, res, held = carry
        ts = t + c[i] * dt
        xs = _unflat(y + c[i] * dt * k)
        ad = air_data(model, xs, ts, model.rates)
        first = i == 0
        if scheme == "standard":
            now = ask(xs, ts, ad)
            res = jax.tree.map(lambda a, r: jnp.where(first, a, r), now, res)
            C, E = now.C, extra_B
        else:  # frozen: the oracle once, at X_n (a branch, not a select, even under vmap)
            res = jax.lax.cond(first, lambda: ask(xs, ts, ad), lambda: res)
            C, E = res.C, extra_B
            if hold_loads:  # stage 1 forms the load at X_n; stages 2-4 hold it
                held = jax.tree.map(lambda a, h: jnp.where(first, a, h),
                                    _held_load(model.vehicle, res.C, ad.fc.Q, extra_B), held)
                C = jnp.where(first, res.C, 0.0)
                E = jax.tree.map(lambda e, h: jnp.where(first, e, h), extra, held)
        k = _flat(state_derivative(model, xs, ts, C, ad, extra_B=E)[0])
        return k, acc + b[i] * k, res, held

    res0 = AeroResult(jnp.zeros(6), jnp.asarray(STATUS_OK, jnp.int32))
    zero = _batched_like(y[0], jnp.zeros_like(y))
    _, acc, res1, _ = jax.lax.fori_loop(0, 4, stage, (zero, zero, _batched_like(y[0], res0),
                                                      _batched_like(y[0], (zero3, zero3))))
    return _renormalize(y + dt * (acc / 6.0)), res1


@pytree_dataclass
class Trajectory:
    """Result of :func:`propagate` (arrays with a leading sample axis where noted).

    Attributes:
        t: (n_save+1,) sample times [s] (held at the end time after an event).
        x: State with a leading (n_save+1,) axis: the state every ``save_every`` steps.
        C: (n_save+1, 6) aero coefficients at each saved state (what the oracle returned there).
        aero_status: (n_save+1,) int32 oracle status at each saved state.
        valid: (n_save+1,) bool; False for samples after the run ended.
        status: int32, the event that ended the run (index into ``EVENTS``).
        t_event: time of the event [s]: the impact time for ground impact (the crossing of
            the stop altitude by a cubic Hermite in time over the impact step, module
            docstring), the end time otherwise.
        t_end: time of the last accepted state [s].
        x_end: the last accepted state.
        x_event: the state at the event: at ground impact the state interpolated to
            ``t_event`` (position and velocity from the cubic Hermite of the position, the
            attitude by normalized linear interpolation of the quaternion, the rates
            linearly); for every other event the last accepted state, ``x_end``.
        n_steps: int32, the number of accepted steps.
        n_out_of_range: int32, accepted steps whose aero was evaluated out of its range.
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
    x_event: State = None  # type: ignore[assignment]

    @property
    def event(self) -> str:
        """Name of the event that ended the run (for an unbatched trajectory)."""
        return EVENTS[int(self.status)]

    @property
    def ok(self) -> bool:
        """True when the run ended normally (completed, final time or ground impact)."""
        return is_ok(self.status)

    @property
    def message(self) -> str:
        """The ending event in words."""
        return message(self.status)


def _altitude(model, x, t):
    """Geodetic altitude [m] of ``x`` at ``t`` (the ground-impact check, once per step)."""
    if model.planet.is_flat:  # static: I = E, h = -z
        return -x.r_I[2]
    return ecef_to_geodetic_sc(model.planet, matvec(R_EI(model.planet, t), x.r_I)).h


def _alt_rate(planet, x, t):
    """Geodetic altitude [m] and its rate [m/s]: minus the local-down component of the
    Earth-relative velocity (paper eq. 24), ``ḣ = -(R_VE v_rel_E)_D``."""
    R = R_EI(planet, t)
    r_E = R @ x.r_I
    g = ecef_to_geodetic_sc(planet, r_E)
    v_I = R_IB(x) @ x.v_B
    v_E = R @ v_I - jnp.cross(omega_IE_I(planet), r_E)
    R_VE_ = R_VE_sc(planet, g.sin_lat, g.cos_lat, g.sin_lon, g.cos_lon)
    return g.h, -(R_VE_ @ v_E)[2], v_I


def _hermite(s, h, y0, d0, y1, d1):
    """Cubic Hermite on a step of length ``h`` at ``s = τ/h``: value and dy/dτ."""
    s2, s3 = s * s, s * s * s
    y = ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * d0 + (-2 * s3 + 3 * s2) * y1
         + (s3 - s2) * h * d1)
    dy = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * h * d0 + (-6 * s2 + 6 * s) * y1
          + (3 * s2 - 2 * s) * h * d1) / h
    return y, dy


_NEWTON_ITERS = 30  # bracketed Newton on a cubic: converges in a handful; bisection fallback


def _crossing(h, a0, ad0, a1, ad1, level):
    """``s`` in [0, 1] where the altitude Hermite crosses ``level`` (a0 >= level > a1).

    Newton from the linear-interpolation guess, kept inside a shrinking bracket
    ``[lo, hi]`` (f(lo) >= 0 > f(hi)); a step that leaves the bracket is replaced by
    bisection, so it converges for any cubic with the end signs of a crossing.
    """
    f = lambda s: _hermite(s, h, a0, ad0, a1, ad1)[0] - level  # noqa: E731
    fp = lambda s: _hermite(s, h, a0, ad0, a1, ad1)[1] * h  # noqa: E731
    den = a0 - a1
    s0 = jnp.clip((a0 - level) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)

    def body(_, c):
        s, lo, hi = c
        fs = f(s)
        lo = jnp.where(fs >= 0, s, lo)
        hi = jnp.where(fs < 0, s, hi)
        d = fp(s)
        sn = s - fs / jnp.where(d != 0, d, 1.0)
        ok = (d != 0) & (sn > lo) & (sn < hi)
        return jnp.where(ok, sn, 0.5 * (lo + hi)), lo, hi

    s, _, _ = jax.lax.fori_loop(0, _NEWTON_ITERS, body, (s0, jnp.asarray(0.0), jnp.asarray(1.0)))
    return jnp.where(a0 <= level, 0.0, jnp.clip(s, 0.0, 1.0))


def _impact_state(planet, xa, ta, xb, tb, level):
    """The state where the impact step ``(xa, ta) -> (xb, tb)`` crosses ``level``.

    Returns ``(t_impact, x_impact)``: the crossing of the cubic Hermite of the altitude
    (values and rates at both ends), the position and inertial velocity from the cubic
    Hermite of ``r_I`` (with ``v_I`` as its slope), the quaternion by normalized linear
    interpolation (Euler angles and rates linearly).
    """
    h = tb - ta
    hs = jnp.where(h > 0, h, 1.0)
    a0, ad0, v0 = _alt_rate(planet, xa, ta)
    a1, ad1, v1 = _alt_rate(planet, xb, tb)
    s = jnp.where(h > 0, _crossing(hs, a0, ad0, a1, ad1, level), 0.0)
    r, v_I = _hermite(s, hs, xa.r_I, v0, xb.r_I, v1)
    if xa.uses_quaternion:
        qb = jnp.where(jnp.dot(xa.att, xb.att) < 0, -xb.att, xb.att)  # the short way round
        att = quat_normalize((1 - s) * xa.att + s * qb)
    else:
        att = (1 - s) * xa.att + s * xb.att
    x = State(r_I=r, v_B=xa.v_B, att=att, omega_B=(1 - s) * xa.omega_B + s * xb.omega_B)
    x = State(r_I=r, v_B=R_IB(x).T @ v_I, att=att, omega_B=x.omega_B)
    return ta + s * h, x


def all_finite(x: State):
    """True when every leaf of ``x`` is finite (the non-finite-state event)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree.leaves(x)]))


def _all_finite_flat(y):
    """:func:`all_finite` of a flat state vector (one test over one vector)."""
    return jnp.all(jnp.isfinite(y))


def _batched_like(ref, tree):
    """``tree``, unchanged in value, made to depend on the scalar ``ref``: under ``vmap`` its
    leaves are then batched wherever ``ref`` is (outside ``vmap``, and once compiled, it is
    the identity: XLA folds ``select(p, a, a)`` to ``a``).

    Why: ``vmap`` of a ``lax.scan`` whose carry starts partly unbatched batches the loop body
    once, finds that the carry becomes batched, and batches it again; nested scans multiply
    that. Starting the step loop's carry batched like the state batches the RK4 step (and
    the ``lax.cond`` around it) once instead of four times: docs/speed.md, fifth round.
    """
    keep = ref == ref  # True, also for a NaN ref: the value never depends on it
    return jax.tree.map(lambda v: jnp.where(keep, v, v), tree)


def _scan_keep_first(step, carry, n, y0):
    """Run ``carry, y = step(carry)`` ``n`` times in one ``lax.scan``; return the last carry
    and the first ``y`` (``y0``: any value of y's structure, shapes and dtypes).

    The same as ``lax.scan`` over ``n`` steps followed by ``ys[0]``, without stacking all ``n``
    outputs (for a batch with ``save_every = n_steps`` that stack is n_steps x batch x 6
    doubles, written at every step; here one selected copy is carried instead).
    """
    def body(c, i):
        c, y_first = c
        c, y = step(c)
        return (c, jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), y, y_first)), None

    (carry, y_first), _ = jax.lax.scan(body, (carry, y0), jnp.arange(n))
    return carry, y_first


@functools.partial(
    ScalarJit, static_argnames=("n_steps", "save_every", "scheme", "ground_stop", "progress",
                                "freeze", "mass_structure", "rolled_stages", "defer_impact")
)
def _propagate(model, x0, dt, t0, t_final, stop_alt_m, *, n_steps, save_every, scheme,
               ground_stop, progress, freeze="coefficients", mass_structure="general",
               rolled_stages=False, defer_impact=False):
    # zero mass-flow terms and a diagonal inertia, known from concrete values before jit, are
    # not formed at every stage (Vehicle.specialized; the same values to round-off)
    model = dataclasses.replace(model, vehicle=model.vehicle.specialized(mass_structure))
    dt = jnp.asarray(dt, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    has_t_final = t_final is not None
    eps_t = 1e-9 * dt  # a step shorter than this is round-off, not a step

    def one_step(carry):
        x, t, n, done, status, t_event, n_oor, a0, x_hit = carry
        h = jnp.clip(t_final - t, 0.0, dt) if has_t_final else dt

        def advance(_):
            return _rk4_flat(model, x, t, h, scheme=scheme, step=n, freeze=freeze,
                             rolled=rolled_stages)

        def hold(_):
            return x, AeroResult(jnp.zeros(6), jnp.asarray(STATUS_OK, jnp.int32))

        x1, res = jax.lax.cond(done, hold, advance, None)
        t1 = t + h
        bad = ~_all_finite_flat(x1)
        failed = res.status == STATUS_FAILED
        # the oracle's own failure explains a NaN state it caused, so it is reported first
        new_status = jnp.where(failed, ORACLE_FAILED, jnp.where(bad, NONFINITE, COMPLETED))
        reject = bad | failed
        new_t_event = t
        a1 = a0
        hit = jnp.asarray(False)
        if ground_stop:
            a1 = _altitude(model, _unflat(x1), t1)
            hit = (a1 < stop_alt_m) & ~reject
            new_status = jnp.where(hit, GROUND_IMPACT, new_status)
            # the end of the impact step; the crossing itself is refined once, after the scan
            new_t_event = jnp.where(hit, t1, new_t_event)
            reject = reject | hit
        accept = ~done & ~reject
        ended = ~done & reject
        if has_t_final:
            reached = accept & (t1 >= t_final - eps_t)
            new_status = jnp.where(reached, FINAL_TIME, new_status)
            new_t_event = jnp.where(reached, t1, new_t_event)
            ended = ended | reached
        x_next = jnp.where(accept, x1, x)
        carry = (
            x_next,
            jnp.where(accept, t1, t),
            n + accept.astype(jnp.int32),
            done | ended,
            jnp.where(ended, new_status, status).astype(jnp.int32),
            jnp.where(ended, new_t_event, t_event),
            n_oor + (accept & (res.status == STATUS_OUT_OF_RANGE)).astype(jnp.int32),
            jnp.where(accept, a1, a0),
            # the rejected state past the ground, kept for the impact interpolation
            jnp.where(~done & hit, x1, x_hit),
        )
        return carry, res

    def block(carry, k):
        # one compiled step body; the first step of a block gives the coefficients at the
        # saved state
        x, t, done = carry[0], carry[1], carry[3]
        res_zero = _batched_like(t, AeroResult(jnp.zeros(6), jnp.asarray(STATUS_OK, jnp.int32)))
        carry, res0 = _scan_keep_first(one_step, carry, save_every, res_zero)
        if progress:
            jax.debug.callback(_progress_update, k, ordered=True)
        return carry, (_unflat(x), t, res0.C, res0.status, ~done)

    n_save = n_steps // save_every
    a_init = _altitude(model, x0, t0) if ground_stop else jnp.asarray(0.0)
    # the state travels through the scan as one flat vector (_flat: why)
    y0 = _flat(x0)
    carry0 = (y0, *_batched_like(y0[0], (t0, jnp.int32(0), jnp.asarray(False),
                                         jnp.int32(COMPLETED), t0, jnp.int32(0), a_init)), y0)
    carry, (xs, ts, Cs, sts, valid) = jax.lax.scan(block, carry0, jnp.arange(n_save))
    y_end, t_end, n_acc, done, status, t_event, n_oor, _, y_hit = carry
    x_end, x_hit = _unflat(y_end), _unflat(y_hit)
    x_event = x_end
    if ground_stop and not defer_impact:
        t_event, x_event = refine_impact(model.planet, x_end, t_end, x_hit, t_event, status,
                                         stop_alt_m)
    # coefficients at the final state: one more oracle call, for step n_acc (a CFD oracle
    # advances its flow once more, to t_end, to answer it)
    res_end, _ = aero_coefficients(model, x_end, t_end, n_acc, dt)
    t_event = jnp.where(done, t_event, t_end)
    cat = lambda a, b: jnp.concatenate([a, b[None]])  # noqa: E731
    traj = Trajectory(
        t=cat(ts, t_end),
        x=jax.tree.map(cat, xs, x_end),
        C=cat(Cs, res_end.C),
        aero_status=cat(sts, res_end.status),
        valid=cat(valid, jnp.asarray(True)),
        status=status,
        t_event=t_event,
        t_end=t_end,
        x_end=x_end,
        n_steps=n_acc,
        n_out_of_range=n_oor,
        x_event=x_event,
    )
    return (traj, x_hit) if defer_impact else traj


def refine_impact(planet, x_end, t_end, x_hit, t_event, status, level):
    """``(t_event, x_event)`` of a run, the ground crossing refined on the impact step.

    For a run that ended at ground impact (``status``), ``t_event`` on entry is the end of
    the impact step, ``x_end`` its start and ``x_hit`` the rejected state past the ground;
    otherwise ``t_event`` and ``x_end`` are returned unchanged. ``propagate`` calls it once
    at the end; ``propagate_batch`` maps it over the members one at a time (``lax.map``):
    run once per trajectory, it need not be vectorized, and its batched form took more than
    a third of a batch's compile (docs/speed.md, sixth round).
    """
    is_hit = status == GROUND_IMPACT
    t_imp, x_imp = _impact_state(planet, x_end, t_end, x_hit,
                                 jnp.where(is_hit, t_event, t_end), level)
    return (jnp.where(is_hit, t_imp, t_event),
            jax.tree.map(lambda a, b: jnp.where(is_hit, b, a), x_end, x_imp))


_refine_impact = ScalarJit(refine_impact)


def _refined(traj_hit, planet, level) -> Trajectory:
    """The trajectory of a ``defer_impact`` run, with its ground crossing refined when it
    has one (:func:`refine_impact`, as its own program: compiled only then)."""
    traj, x_hit = traj_hit
    if not any_ground_impact(traj.status):
        return traj
    t_event, x_event = _exported.call(
        "refine_impact", _refine_impact,
        (planet, traj.x_end, traj.t_end, x_hit, traj.t_event, traj.status, level), {},
        out_like=(0.0, traj.x_end))
    return dataclasses.replace(traj, t_event=t_event, x_event=x_event)


def _trajectory_like(x0: State) -> Trajectory:
    """A :class:`Trajectory` of ``_propagate``'s output structure (placeholder leaves)."""
    z = 0.0
    return Trajectory(t=z, x=x0, C=z, aero_status=z, valid=z, status=z, t_event=z, t_end=z,
                      x_end=x0, n_steps=z, n_out_of_range=z, x_event=x0)


# The open progress bar of the running `propagate` call. It lives at module level because the
# jitted program is cached across calls and must not close over a per-call object; it is set
# and cleared around each call with progress=True.
_PBAR: dict[str, Any] = {}


def _progress_update(k):
    bar = _PBAR.get("bar")
    if bar is not None:
        bar.update(1)


def check_settings(*, dt, n_steps, save_every=1, scheme="frozen", freeze="coefficients") -> None:
    """Validate :func:`propagate`'s settings (``dt`` only where it is concrete).

    Raises:
        ValueError: naming the setting, what it was and what is accepted.
    """
    require_x64()
    if scheme not in SCHEMES:
        raise ValueError(f"scheme={scheme!r} is not one of {SCHEMES}")
    if freeze not in FREEZES:
        raise ValueError(f"freeze={freeze!r} is not one of {FREEZES}")
    if not (isinstance(n_steps, (int, np.integer)) and n_steps > 0):
        raise ValueError(f"n_steps must be a positive int, got {n_steps!r}")
    if not (isinstance(save_every, (int, np.integer)) and save_every > 0):
        raise ValueError(f"save_every must be a positive int, got {save_every!r}")
    if n_steps % save_every:
        raise ValueError(f"n_steps={n_steps} is not a multiple of save_every={save_every}")
    if is_concrete(dt) and not (np.all(np.isfinite(dt)) and np.all(np.asarray(dt) > 0)):
        raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")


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
    stop_alt_m=0.0,
    progress: bool = False,
    freeze: str = "coefficients",
    _mass_structure: str | None = None,
    _rolled_stages: bool = True,
    _defer_impact: bool = False,
) -> Trajectory:
    """Propagate one vehicle with fixed-step RK4 inside ``jit``.

    Batch with ``jax.vmap`` over ``x0`` and/or any array leaf of ``model``; differentiate
    with ``jax.grad``/``jax.jacfwd`` with respect to both.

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
        stop_alt_m: stop at ground impact when the geodetic altitude falls below this [m]
            (default 0: sea level; a run that starts there going down ends at its first
            step, so pass a case's own ``stop_alt_m``); ``None`` disables the check. Called
            on concrete values, a run with the check waits for its end state before
            returning: the crossing is refined by a second small program, compiled only for a
            run that hit the ground.
        progress: show a tqdm progress bar (unbatched runs only).
        freeze: what a frozen step holds (static): ``"coefficients"`` or ``"loads"`` (see
            :func:`rk4_step`).
        _mass_structure: internal (:func:`~sixdof_jax.batch.sharded.propagate_batch`): the
            vehicle's :meth:`~sixdof_jax.core.vehicle.Vehicle.mass_structure` read from
            concrete values by a caller that traces this function; by default it is read
            here, ``"general"`` when the vehicle is traced.
        _rolled_stages: internal: the four RK4 stages as a loop (default; a smaller program,
            the same numbers) or written out (``propagate_batch``: faster under ``vmap``);
            see ``_rk4_flat``.
        _defer_impact: internal (``propagate_batch``): return ``(trajectory, x_hit)`` with
            the ground crossing not yet refined, for :func:`refine_impact`.

    Returns:
        A :class:`Trajectory`.

    Raises:
        ValueError: for a non-positive or non-finite ``dt``, a bad ``scheme``, ``n_steps``
            not a positive multiple of ``save_every``, or a non-finite initial state.
    """
    check_settings(dt=dt, n_steps=n_steps, save_every=save_every, scheme=scheme, freeze=freeze)
    check_flat_rotation(model.planet)
    x0_concrete = all_concrete(x0)
    if x0_concrete:
        bad = [f for f in ("r_I", "v_B", "att", "omega_B")
               if not np.all(np.isfinite(np.asarray(getattr(x0, f))))]
        if bad:
            raise ValueError(f"initial state has non-finite {', '.join(bad)}")
    ground_stop = stop_alt_m is not None
    # Called on concrete values, the ground crossing is refined by a second, small program,
    # and only when the run hit the ground (its status read back): a run that ends otherwise
    # never compiles the refinement (half a second of XLA). Under jit, vmap or grad it stays
    # in the one program.
    refine_after = (ground_stop and not _defer_impact and x0_concrete
                    and all_concrete((model, dt, t0, t_final, stop_alt_m)))
    defer = bool(_defer_impact or refine_after)
    if _mass_structure is None:
        _mass_structure = model.vehicle.mass_structure()
    if progress:
        from tqdm.auto import tqdm

        _PBAR["bar"] = tqdm(total=n_steps // save_every, unit="block", desc="propagate")
    try:
        # through a serialized program when the command line keeps them (_exported)
        traj = _exported.call(
            "propagate", _propagate,
            (model, x0, dt, t0, t_final, stop_alt_m if ground_stop else 0.0),
            dict(n_steps=int(n_steps), save_every=int(save_every), scheme=scheme,
                 ground_stop=ground_stop, progress=progress, freeze=freeze,
                 mass_structure=_mass_structure, rolled_stages=bool(_rolled_stages),
                 defer_impact=defer),
            out_like=(_trajectory_like(x0), x0) if defer else _trajectory_like(x0))
        if refine_after:
            traj = _refined(traj, model.planet, stop_alt_m)
        if progress:
            jax.block_until_ready(traj)
    finally:
        bar = _PBAR.pop("bar", None)
        if bar is not None:
            bar.close()
    return traj
