"""Experiment (issue #12): a batch-major (structure-of-arrays) carry for the batched scan.

``propagate_batch`` is ``jax.vmap(propagate)``: its scan carries the batch state as a
(batch, 13) array, each component a strided column. Here the scan carries (13, batch) (each
component a contiguous (batch,) row) and every per-trajectory leaf of the carry with the
batch axis last; the step is the single-trajectory step ``vmap``-ed with ``in_axes=-1,
out_axes=-1``. The samples and the end of the run (impact refinement, coefficients at the
final state) are moved back to a leading batch axis once, after the scan.

Measured slower or no faster than the default (docs/speed.md, "Third round"), so it is kept
here for the benchmarks (``bench_layout.py``, ``bench_roofline.py --variants``,
``hlo_layout.py``) and not in the package. ``_one_step`` and ``_finish`` are copies of the
scan body and the post-scan part of ``sixdof_jax.core.integrate._propagate`` (as of this
commit); the benchmarks print the largest difference of the final states from
``propagate_batch``'s (round-off: 1e-13 on the roofline case).

Only ``x0`` is batched (axis 0); the model is shared, as in the roofline benchmark.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

import sixdof_jax as sj
from sixdof_jax.aero.base import STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE, AeroResult
from sixdof_jax.core.eom import aero_coefficients
from sixdof_jax.core.events import (
    COMPLETED,
    FINAL_TIME,
    GROUND_IMPACT,
    NONFINITE,
    ORACLE_FAILED,
)
from sixdof_jax.core.integrate import (
    Trajectory,
    _all_finite_flat,
    _altitude,
    _flat,
    _impact_state,
    _rk4_flat,
    _unflat,
)

__all__ = ["propagate_batch_layout"]


def _one_step(model, carry, dt, t_final, stop_alt_m, *, scheme, freeze, ground_stop):
    """One step and its event bookkeeping, one trajectory (copy of ``_propagate``'s body)."""
    has_t_final = t_final is not None
    eps_t = 1e-9 * dt
    x, t, n, done, status, t_event, n_oor, a0, x_hit = carry
    h = jnp.clip(t_final - t, 0.0, dt) if has_t_final else dt
    x1, res = jax.lax.cond(
        done, lambda _: (x, AeroResult(jnp.zeros(6), jnp.asarray(STATUS_OK, jnp.int32))),
        lambda _: _rk4_flat(model, x, t, h, scheme=scheme, step=n, freeze=freeze), None)
    t1 = t + h
    bad = ~_all_finite_flat(x1)
    failed = res.status == STATUS_FAILED
    new_status = jnp.where(failed, ORACLE_FAILED, jnp.where(bad, NONFINITE, COMPLETED))
    reject = bad | failed
    new_t_event, a1, hit = t, a0, jnp.asarray(False)
    if ground_stop:
        a1 = _altitude(model, _unflat(x1), t1)
        hit = (a1 < stop_alt_m) & ~reject
        new_status = jnp.where(hit, GROUND_IMPACT, new_status)
        new_t_event = jnp.where(hit, t1, new_t_event)
        reject = reject | hit
    accept = ~done & ~reject
    ended = ~done & reject
    if has_t_final:
        reached = accept & (t1 >= t_final - eps_t)
        new_status = jnp.where(reached, FINAL_TIME, new_status)
        new_t_event = jnp.where(reached, t1, new_t_event)
        ended = ended | reached
    return (jnp.where(accept, x1, x), jnp.where(accept, t1, t), n + accept.astype(jnp.int32),
            done | ended, jnp.where(ended, new_status, status).astype(jnp.int32),
            jnp.where(ended, new_t_event, t_event),
            n_oor + (accept & (res.status == STATUS_OUT_OF_RANGE)).astype(jnp.int32),
            jnp.where(accept, a1, a0), jnp.where(~done & hit, x1, x_hit)), res


def _finish(model, carry, dt, stop_alt_m, ground_stop):
    """Impact refinement and the coefficients at the final state, one trajectory."""
    y_end, t_end, n_acc, done, status, t_event, n_oor, _, y_hit = carry
    x_end, x_hit = _unflat(y_end), _unflat(y_hit)
    x_event = x_end
    if ground_stop:
        is_hit = status == GROUND_IMPACT
        t_imp, x_imp = _impact_state(model.planet, x_end, t_end, x_hit,
                                     jnp.where(is_hit, t_event, t_end), stop_alt_m)
        t_event = jnp.where(is_hit, t_imp, t_event)
        x_event = jax.tree.map(lambda a, b: jnp.where(is_hit, b, a), x_end, x_imp)
    res_end, _ = aero_coefficients(model, x_end, t_end, n_acc, dt)
    t_event = jnp.where(done, t_event, t_end)
    return status, t_event, t_end, x_end, n_acc, n_oor, x_event, res_end


def _run(model, x0, dt, t0, t_final, stop_alt_m, *, n_steps, save_every, scheme, freeze,
         ground_stop, mass_structure, unroll):
    """The batch-major program on one device: x0 with a leading batch axis."""
    model = dataclasses.replace(model, vehicle=model.vehicle.specialized(mass_structure))
    dt, t0 = jnp.asarray(dt, dtype=float), jnp.asarray(t0, dtype=float)
    kw = dict(scheme=scheme, freeze=freeze, ground_stop=ground_stop)
    # batch axis last on every carry leaf: y is (13, N), the per-trajectory scalars (N,)
    step = jax.vmap(lambda c: _one_step(model, c, dt, t_final, stop_alt_m, **kw),
                    in_axes=-1, out_axes=-1)

    def carry0(x):
        a = _altitude(model, x, t0) if ground_stop else jnp.asarray(0.0)
        y = _flat(x)
        return (y, t0, jnp.int32(0), jnp.asarray(False), jnp.int32(COMPLETED), t0,
                jnp.int32(0), a, y)

    c0 = jax.vmap(carry0, out_axes=-1)(x0)
    nb = c0[1].shape[-1]

    def inner(c, i):
        c, first = c
        c, res = step(c)
        return (c, jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), res, first)), None

    def block(c, k):
        y, t, done = c[0], c[1], c[3]
        res_zero = AeroResult(jnp.zeros((6, nb)), jnp.full((nb,), STATUS_OK, jnp.int32))
        (c, res0), _ = jax.lax.scan(inner, (c, res_zero), jnp.arange(save_every),
                                    unroll=unroll)
        return c, (y, t, res0.C, res0.status, ~done)

    c, (ys, ts, Cs, sts, valid) = jax.lax.scan(block, c0, jnp.arange(n_steps // save_every))
    status, t_event, t_end, x_end, n_acc, n_oor, x_event, res_end = jax.vmap(
        lambda cc: _finish(model, cc, dt, stop_alt_m, ground_stop), in_axes=-1)(c)
    cat = lambda a, b: jnp.concatenate([a, b[:, None]], axis=1)  # noqa: E731
    y_all = jnp.concatenate([jnp.moveaxis(ys, -1, 0), jnp.moveaxis(c[0], -1, 0)[:, None]], 1)
    return Trajectory(t=cat(ts.T, t_end), x=_unflat(y_all),
                      C=cat(jnp.moveaxis(Cs, -1, 0), res_end.C),
                      aero_status=cat(sts.T, res_end.status),
                      valid=cat(valid.T, jnp.ones((nb,), bool)), status=status,
                      t_event=t_event, t_end=t_end, x_end=x_end, n_steps=n_acc,
                      n_out_of_range=n_oor, x_event=x_event)


@functools.lru_cache(maxsize=16)
def _program(devices, static_items):
    static = dict(static_items)
    f = functools.partial(_run, **static)
    if len(devices) == 1:
        return jax.jit(f)
    mesh = Mesh(np.array(devices), ("batch",))
    B = PartitionSpec("batch")

    def split(model, x0, dt, t0, t_final, stop):
        return jax.shard_map(lambda x: f(model, x, dt, t0, t_final, stop), mesh=mesh,
                             in_specs=(B,), out_specs=B, check_vma=False)(x0)

    return jax.jit(split)


def propagate_batch_layout(model, x0, *, devices, layout="batch-major", unroll=1,
                           chunk_size=None, dt, n_steps, save_every=1, t0=0.0,
                           scheme="frozen", t_final=None, stop_alt_m=0.0,
                           freeze="coefficients"):
    """``propagate_batch(model, x0, ...)`` for a batched ``x0`` and a shared ``model``, with
    the carry ``layout`` ``"vmap"`` (the package's path, ``unroll`` ignored) or
    ``"batch-major"`` (this module). ``chunk_size``: run the batch in chunks of this size
    (a multiple of the number of devices; the batch a multiple of it)."""
    if layout == "vmap":
        return sj.propagate_batch(model, x0, devices=devices, chunk_size=chunk_size, dt=dt,
                                  n_steps=n_steps, save_every=save_every, t0=t0,
                                  scheme=scheme, t_final=t_final, stop_alt_m=stop_alt_m,
                                  freeze=freeze)
    static = dict(n_steps=n_steps, save_every=save_every, scheme=scheme, freeze=freeze,
                  ground_stop=stop_alt_m is not None,
                  mass_structure=model.vehicle.mass_structure(), unroll=unroll)
    fn = _program(tuple(devices), tuple(sorted(static.items())))
    stop = 0.0 if stop_alt_m is None else stop_alt_m
    B = x0.r_I.shape[0]
    k = chunk_size or B
    if B % k or k % len(devices):
        raise ValueError("the experiment needs batch % chunk == 0 and chunk % devices == 0")
    parts = [fn(model, jax.tree.map(lambda a: a[i:i + k], x0), dt, t0, t_final, stop)
             for i in range(0, B, k)]
    return parts[0] if len(parts) == 1 else jax.tree.map(lambda *v: jnp.concatenate(v), *parts)
