"""Batched propagation: ``vmap`` over trajectories, split over devices when there are several.

:func:`propagate_batch` is ``jax.vmap(propagate)`` with the batch axis 0 of the initial states
and of whichever model leaves you disperse (the ground crossings refined member by member,
``core.impact.refine_impact``, by a second program run only when a member hit the ground).
When JAX sees more than one device it also splits the batch across them with
``jax.shard_map`` (each device runs its share of the trajectories; the results agree with one
device's to round-off). On a CPU, XLA runs one program on one thread, so to use several cores
start Python with, e.g.::

    XLA_FLAGS=--xla_force_host_platform_device_count=2 python my_monte_carlo.py

(the flag must be set before JAX initializes; ``benchmarks/bench_propagate.py
--host-devices 2`` shows the effect).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from sixdof_jax._checks import all_concrete
from sixdof_jax.aero.callback import clear_oracle_errors
from sixdof_jax.batch import kept
from sixdof_jax.core.events import any_ground_impact
from sixdof_jax.core.impact import refine_impact
from sixdof_jax.core.integrate import (Settings, Trajectory, _stop_level, check_settings,
                                       finish, run)
from sixdof_jax.core.memory import check_saved_size, sample_bytes
from sixdof_jax.env.planet import check_flat_rotation

__all__ = ["propagate_batch"]


def _is_axis(a):
    return a is None or isinstance(a, int)


def _full_axes(axes, tree):
    """Expand an ``in_axes``-style prefix (None, 0 or a pytree of them) to one per leaf.

    Returns the flat list of per-leaf axes, in ``jax.tree.leaves(tree)`` order.
    """
    if _is_axis(axes):
        return [axes] * len(jax.tree.leaves(tree))
    subtrees = jax.tree.leaves(axes, is_leaf=_is_axis)
    parts = jax.tree.structure(axes, is_leaf=_is_axis).flatten_up_to(tree)
    return [a for a, sub in zip(subtrees, parts) for _ in jax.tree.leaves(sub)]


def _unflatten_like(tree, flat):
    return jax.tree.unflatten(jax.tree.structure(tree), flat)


def _batch_size(tree, axes):
    sizes = {np.shape(x)[0] for x, a in zip(jax.tree.leaves(tree), axes) if a == 0}
    if len(sizes) > 1:
        raise ValueError(f"batched leaves disagree on the batch size: {sorted(sizes)}")
    return sizes.pop() if sizes else None


def _pad(tree, axes, n_pad):
    """Repeat the last batch member ``n_pad`` times along axis 0 of the batched leaves."""
    if n_pad == 0:
        return tree
    flat = [jnp.concatenate([x, jnp.repeat(x[-1:], n_pad, axis=0)]) if a == 0 else x
            for x, a in zip(jax.tree.leaves(tree), axes)]
    return _unflatten_like(tree, flat)


def propagate_batch(model, x0, *, model_axes=None, x0_axes=0, devices=None, chunk_size=None,
                    reduce=None, reduce_every: int | None = None,
                    **propagate_kwargs) -> Trajectory:
    """Propagate a batch of trajectories.

    Arguments:
        model: a :class:`~sixdof_jax.core.model.Model`, with a leading batch axis on the leaves
            that ``model_axes`` marks 0.
        x0: initial states, batched along axis 0 where ``x0_axes`` is 0.
        model_axes, x0_axes: ``jax.vmap``-style ``in_axes`` prefixes (``None``: shared by the
            whole batch, ``0``: batched along axis 0). At least one leaf must be batched.
        devices: the devices to split the batch over (default ``jax.devices()``); one device
            means plain ``vmap``.
        chunk_size: ``None`` (default): the whole batch in one call. An int: run the batch in
            chunks of this many trajectories (rounded up to a multiple of the number of
            devices), one compiled program reused for every chunk, so that the working memory
            is that of one chunk (the last chunk is padded). The results are the same.
        reduce, reduce_every: a reduction carried in the step loop
            (:class:`~sixdof_jax.core.integrate.Settings`: ``init`` and ``update``, evaluated
            at the start of every ``reduce_every``-th step and at the final state, default
            ``reduce_every = save_every``); ``save_every`` must be a multiple of it. With
            ``save_every = n_steps`` only the start and the end are saved.
        **propagate_kwargs: as for :func:`~sixdof_jax.core.integrate.propagate` (``dt``,
            ``n_steps``, ...). Array-valued ones are shared by the batch. ``stop_alt_m``
            defaults to ``"auto"`` as there: a ground stop at 0 m for each member that starts
            above 0 m, none for one that starts at or below it.

    Returns:
        A :class:`~sixdof_jax.core.integrate.Trajectory` whose leaves have a leading batch axis;
        with ``reduce``, ``(trajectory, reduced)`` (the reduction's result, batched).

    Raises:
        ValueError: when no leaf is batched, batch sizes disagree, an axis other than
            ``None``/``0`` is given, ``chunk_size`` is not a positive int, or (a call on
            values) the batch's saved samples would not fit in memory
            (:mod:`sixdof_jax.core.memory`; ``chunk_size`` does not help there: the chunks
            are joined into one result).
    """
    if chunk_size is not None and not (isinstance(chunk_size, (int, np.integer))
                                       and chunk_size > 0):
        raise ValueError(f"chunk_size must be None or a positive int, got {chunk_size!r}")
    m_axes, x_axes = _full_axes(model_axes, model), _full_axes(x0_axes, x0)
    for a in m_axes + x_axes:
        if a not in (None, 0):
            raise ValueError(f"batch axes must be None or 0, got {a!r}")
    sizes = {s for s in (_batch_size(model, m_axes), _batch_size(x0, x_axes)) if s is not None}
    if not sizes:
        raise ValueError("nothing is batched: give x0_axes=0 and/or model_axes with a 0 leaf")
    if len(sizes) > 1:
        raise ValueError(f"model and x0 batch sizes disagree: {sorted(sizes)}")
    B = sizes.pop()
    if all(a is None for a in x_axes):
        # one initial state for every member: give each its copy (B x 13 numbers), so that
        # the step loop's carry starts batched and vmap batches the step once
        # (integrate._batched_like)
        x0 = jax.tree.map(lambda v: jnp.broadcast_to(v, (B, *jnp.shape(v))), x0)
        x_axes = [0] * len(x_axes)
    check_flat_rotation(model.planet)
    kw = dict(propagate_kwargs)
    unknown = set(kw) - set(_KWARGS)
    if unknown:
        raise TypeError(f"propagate_batch got unexpected arguments {sorted(unknown)}; it takes "
                        f"{', '.join(_KWARGS)} (as propagate does)")
    if "dt" not in kw or "n_steps" not in kw:
        raise TypeError("propagate_batch needs dt= and n_steps=")
    throw = bool(kw.pop("throw", False))
    if kw.pop("progress", None) not in (None, False):
        raise ValueError("progress is for one trajectory (propagate); a batch has none")
    check_settings(aero=model.aero, **{k: kw[k] for k in ("dt", "n_steps", "save_every",
                                                           "scheme", "freeze") if k in kw})
    stop_alt_m = kw.pop("stop_alt_m", "auto")
    # "auto" (propagate's default): a ground stop at 0 m for a member starting above it, none
    # for one starting at or below it, member by member inside the program
    auto = isinstance(stop_alt_m, str)
    if auto and stop_alt_m != "auto":
        raise ValueError(f"stop_alt_m must be a height [m], None or 'auto', got {stop_alt_m!r}")
    if auto:
        stop_alt_m = 0.0
    t_final = kw.pop("t_final", None)
    # the RK4 stages written out: under vmap XLA fuses across them (core.rk4); the ground
    # crossings refined afterwards, member by member, and only when a member hit the ground
    settings = Settings(n_steps=int(kw.pop("n_steps")), save_every=int(kw.pop("save_every", 1)),
                        scheme=kw.pop("scheme", "frozen"),
                        freeze=kw.pop("freeze", "coefficients"),
                        ground_stop=stop_alt_m is not None, has_t_final=t_final is not None,
                        rolled=False, refine=False)
    if reduce is not None:
        every = settings.save_every if reduce_every is None else reduce_every
        if isinstance(every, bool) or not (isinstance(every, (int, np.integer)) and every > 0
                                           and settings.save_every % every == 0):
            raise ValueError(f"reduce_every must be a positive int dividing save_every="
                             f"{settings.save_every}, got {reduce_every!r}")
        settings = settings._replace(reduce=reduce, reduce_every=int(every))
    dynamic = dict(dt=kw.pop("dt"), t0=kw.pop("t0", 0.0), t_final=t_final, stop_alt_m=stop_alt_m)
    devices = tuple(jax.devices() if devices is None else devices)
    nd = len(devices)
    chunk = B if chunk_size is None else min(chunk_size, B)
    chunk += -chunk % nd
    n_pad = -B % chunk  # every device gets the same share of every chunk
    model, x0 = _pad(model, m_axes, n_pad), _pad(x0, x_axes, n_pad)
    fn, refine = _compiled(jax.tree.structure(model), tuple(m_axes), jax.tree.structure(x0),
                           tuple(x_axes), settings, devices, auto)
    level = stop_alt_m
    # what determines the two programs besides their inputs (a kept program's key)
    static = kept.static_text((tuple(m_axes), tuple(x_axes), settings, len(devices), auto))
    # the ground crossings: refined by a second program, on values only for a chunk in which
    # a member hit the ground (statuses read back); traced, both run as one
    concrete = all_concrete((model, x0, dynamic))
    if concrete:  # on values: refuse a batch whose samples cannot fit, before compiling
        # one member's shapes (not x[0]: indexing an array compiles a program of its own)
        member = _unflatten_like(x0, [jax.ShapeDtypeStruct(np.shape(v)[1:], v.dtype)
                                      if a == 0 else v
                                      for v, a in zip(jax.tree.leaves(x0), x_axes)])
        check_saved_size(settings.n_steps, settings.save_every, sample_bytes(member),
                         batch=B + n_pad)
    clear_oracle_errors(model.aero)  # this batch's failures go on its trajectory

    def part(m, x):
        dyn = dynamic
        if concrete:  # inputs committed to one device (a kept program's outputs): to the mesh
            m, x, dyn = _placed((m, x, dynamic), (m_axes, x_axes, None), devices)
        out = kept.call("batch", fn, (m, x, dyn), static)
        if reduce is not None:
            out, acc = out
        if level is not None:
            traj, x_hit = out
            out = traj if concrete and not any_ground_impact(traj.status) else kept.call(
                "refine", refine, (m, traj, x_hit, level), static)
        return out if reduce is None else (out, acc)

    if chunk == B + n_pad:
        out = part(model, x0)
    else:
        parts = [part(_take(model, m_axes, i, chunk), _take(x0, x_axes, i, chunk))
                 for i in range(0, B + n_pad, chunk)]
        out = jax.tree.map(lambda *v: jnp.concatenate(v), *parts)
    out = jax.tree.map(lambda v: v[:B], out) if n_pad else out
    if reduce is not None:
        return finish(out[0], model, throw=throw), out[1]
    return finish(out, model, throw=throw)


def _placed(trees, axes, devices):
    """``trees`` on ``devices``: the batched leaves (axis 0) split over them, the others
    replicated, as the compiled program takes them (on one device: on that device). A leaf
    committed to another device (an output of a program run there) would be refused."""
    if len(devices) == 1:
        return jax.device_put(trees, devices[0])
    from jax.sharding import NamedSharding

    mesh = Mesh(np.array(devices), ("batch",))
    split, rep = NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())
    out = []
    for tree, ax in zip(trees, axes):
        flat = jax.tree.leaves(tree)
        ax = [None] * len(flat) if ax is None else ax
        out.append(_unflatten_like(tree, [jax.device_put(_host(v), split if a == 0 else rep)
                                          for v, a in zip(flat, ax)]))
    return tuple(out)


def _host(v):
    """``v``, from the host when it is an array on one device: moving it to a mesh from
    there is a copy, from the device a resharding program compiled for every shape."""
    if (isinstance(v, jax.Array) and len(v.sharding.device_set) == 1 and v.committed
            and not v.aval.weak_type):  # numpy has no weak types: those go as they are
        return np.asarray(v)
    return v


def _take(tree, axes, i, n):
    """Members ``i .. i+n-1`` of the batched leaves."""
    flat = [x[i:i + n] if a == 0 else x for x, a in zip(jax.tree.leaves(tree), axes)]
    return _unflatten_like(tree, flat)


_KWARGS = ("dt", "n_steps", "save_every", "t0", "scheme", "t_final", "stop_alt_m", "freeze",
           "progress", "throw")


@functools.lru_cache(maxsize=32)
def _compiled(m_def, m_axes, x_def, x_axes, settings, devices, auto=False):
    """The jitted batched programs, built once per structure, axes, settings and devices:
    the run, returning ``(trajectory, x_hit)`` with the ground crossings not yet refined, and
    the refinement, ``(model, trajectory, x_hit, level) -> trajectory``."""
    def one(m, x, dyn):
        level = dyn["stop_alt_m"]
        if auto:  # the member's own level: 0 m, or never reached (then never refined)
            level = _stop_level(m, x, dyn["t0"], "auto")
        return run(m, x, dyn["dt"], dyn["t0"], dyn["t_final"], level, settings=settings)

    # per-leaf axes as pytrees: vmap reads None leaves of an in_axes tree as "broadcast"
    m_axes_tree = m_def.unflatten(m_axes)
    vmapped = jax.vmap(one, in_axes=(m_axes_tree, x_def.unflatten(x_axes), None))
    planet_axes = jax.tree.leaves(m_axes_tree.planet, is_leaf=lambda a: a is None)

    def refined(m, traj, x_hit, level):
        # the ground crossing, member by member (integrate.refine_impact: why); a dispersed
        # planet goes with each member
        ends = (traj.x_end, traj.t_end, x_hit, traj.t_event, traj.status)
        if all(a is None for a in planet_axes):
            t_ev, x_ev = jax.lax.map(lambda e: refine_impact(m.planet, *e, level), ends)
        else:
            planets = _member_planets(m.planet, planet_axes, traj.t_end.shape[0])
            t_ev, x_ev = jax.lax.map(lambda e: refine_impact(*e, level), (planets, *ends))
        return dataclasses.replace(traj, t_event=t_ev, x_event=x_ev)

    if len(devices) == 1:
        return jax.jit(vmapped), jax.jit(refined)
    mesh = Mesh(np.array(devices), ("batch",))
    spec = lambda a: PartitionSpec("batch") if a == 0 else PartitionSpec()  # noqa: E731
    m_spec = m_def.unflatten([spec(a) for a in m_axes])
    x_spec = x_def.unflatten([spec(a) for a in x_axes])
    batch, shared = PartitionSpec("batch"), PartitionSpec()

    def split(m, x, dyn):
        # check_vma=False: the propagator's post-event branch holds constants that JAX's
        # replication checker would flag, though every value in it is per-trajectory
        return jax.shard_map(vmapped, mesh=mesh,
                             in_specs=(m_spec, x_spec, jax.tree.map(lambda _: shared, dyn)),
                             out_specs=batch, check_vma=False)(m, x, dyn)

    def split_refined(m, traj, x_hit, level):
        return jax.shard_map(refined, mesh=mesh, in_specs=(m_spec, batch, batch, shared),
                             out_specs=batch, check_vma=False)(m, traj, x_hit, level)

    return jax.jit(split), jax.jit(split_refined)


def _member_planets(planet, axes, n):
    """The planet of every member: its batched leaves as they are, the others broadcast."""
    leaves, tree = jax.tree.flatten(planet)
    return tree.unflatten([v if a == 0 else jnp.broadcast_to(v, (n, *jnp.shape(v)))
                           for v, a in zip(leaves, axes)])
