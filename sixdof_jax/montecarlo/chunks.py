"""One Monte Carlo chunk: the draws, dispersed models and states, the batch, the outcomes.

A chunk is one call of a jitted program over the samples ``start..stop-1``: their draws
(:func:`~sixdof_jax.batch.dispersions.draw`), the dispersed models and initial states,
:func:`~sixdof_jax.batch.sharded.propagate_batch` (``vmap``, split over the devices when there
are several) and the per-sample :mod:`~sixdof_jax.montecarlo.outcomes`. Every chunk of a run has
the same size (the last is padded and trimmed), so the program compiles once per run.

Used by the runner (:mod:`sixdof_jax.montecarlo.runner`) and by the Dask workers
(:mod:`sixdof_jax.montecarlo.dask_runner`), which receive the dispersions as JSON
(:func:`spec_json`).
"""

from __future__ import annotations

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._pytree import replace
from sixdof_jax.batch import dispersions as disp_mod
from sixdof_jax.batch import kept
from sixdof_jax.batch.sharded import propagate_batch
from sixdof_jax.montecarlo.outcomes import OUTCOMES, PEAKS, outcomes

__all__ = ["run_chunk", "start_chunk", "collect_chunk", "dispersed", "chunk_size", "balanced",
           "check_save_every", "input_columns", "spec_json", "dispersions_from_json",
           "MAX_CHUNK", "TRAJECTORY"]

MAX_CHUNK = 2048  #: more samples per chunk gain little on a CPU and coarsen the progress bar


# ---------------------------------------------------------------------------------------------
# dispersions as JSON (the manifest, and what Dask workers receive)


def spec_json(dispersions) -> list[dict]:
    """Dispersions as JSON-able dicts (arrays as nested lists)."""
    out = []
    for d in dispersions:
        e = {"target": d.target, "dist": d.dist, "relative": d.relative}
        for k in ("mean", "sigma", "lo", "hi", "value"):
            v = getattr(d, k)
            if v is not None:
                e[k] = np.asarray(v).tolist()
        out.append(e)
    return out


def dispersions_from_json(spec: list[dict]) -> list:
    """Inverse of :func:`spec_json`."""
    return [disp_mod.Dispersion(**e) for e in spec]


def input_columns(dispersions) -> list[tuple[str, str, tuple]]:
    """``(column, target, index)`` for every drawn number: ``vehicle.m_kg``,
    ``initial.v_NED_m_s[0]``, ..."""
    cols = []
    for d in dispersions:
        shape = d.shape
        if shape == ():
            cols.append((f"d:{d.target}", d.target, ()))
        else:
            for idx in np.ndindex(*shape):
                cols.append((f"d:{d.target}[{','.join(map(str, idx))}]", d.target, idx))
    return cols


# ---------------------------------------------------------------------------------------------
# one chunk


def chunk_size(case, *, memory_gb: float | None = None, n_devices: int = 1,
               save_every: int | None = None) -> int:
    """Samples per chunk that fit ``memory_gb`` (default: a quarter of the physical memory).

    The estimate per sample is the saved trajectory (state, coefficients, flags: 24 doubles
    per saved sample: every ``save_every`` steps, or only the start and end when nothing is
    saved, ``None``) about three times over (the batched output, its copies and the
    program's temporaries), plus 64 kB. Rounded down to a multiple of ``n_devices``, capped
    at :data:`MAX_CHUNK`, at least ``n_devices``.
    """
    if memory_gb is None:
        try:
            total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):
            total = 4 << 30
        budget = 0.25 * total
    else:
        if not memory_gb > 0:
            raise ValueError(f"memory_gb must be > 0, got {memory_gb!r}")
        budget = memory_gb * (1 << 30)
    n_save = 2 if save_every is None else case.n_steps // save_every + 1
    per_sample = 3 * 24 * 8 * n_save + 65536
    n = int(budget // per_sample)
    n = min(n, MAX_CHUNK)
    return max(n_devices, n - n % n_devices)


def balanced(n_samples: int, chunk: int, n_devices: int = 1) -> int:
    """The chunk size that cuts ``n_samples`` into as few chunks as chunks of at most
    ``chunk`` need, all as equal as may be: ``ceil(N / ceil(N / chunk))``, rounded up to a
    multiple of ``n_devices`` (so every device gets the same share) where that stays within
    ``chunk``; never more than ``n_samples``."""
    n = -(-n_samples // max(1, min(chunk, n_samples)))
    size = -(-n_samples // n)
    up = size + (-size % n_devices)
    return min(n_samples, up if up <= max(chunk, n_devices) else size)


def _uncommitted(tree):
    """``tree`` with every array committed to a device (an output of a program run there, as
    the command line's kept programs give a case) made uncommitted, so that a program on
    other devices takes it (values, dtypes and weak types unchanged)."""
    def free(a):
        if not (isinstance(a, jax.Array) and a.committed):
            return a
        v = np.asarray(a)
        return jnp.asarray(v.item() if a.aval.weak_type and v.ndim == 0 else v)

    return jax.tree.map(free, tree)


@functools.partial(jax.jit, static_argnames=("dist", "shape"))
def _draw(bits, params, *, dist, shape):
    """One quantity's draws from their random bits (:func:`~sixdof_jax.batch.dispersions.
    random_bits`, computed in numpy: no program holds a random-number hash). One small
    program per distribution and draw shape, the parameters its arguments: the SIAD set's 13
    quantities are 3 programs to compile (one with all 13 compiled 2x longer)."""
    return disp_mod.offsets(dist, shape, bits, params)


@functools.partial(jax.jit, static_argnames=("disp",))
def _draw_constant(bits, *, disp):
    """The draws of a truncated normal, its parameters constants of the program: XLA folds
    the error function of its bounds at compile time, in arithmetic of its own, and the
    draws are ``jax.random``'s only when that happens here too."""
    (d,) = disp
    return d.from_bits(bits)


@functools.partial(jax.jit, static_argnames=("disp", "targets"))
def _prepare(deltas, model, x0, t0, *, disp, targets):
    """The dispersed model leaves and initial states of a chunk's draws. A program of its
    own: joined with the draws, XLA compiled them 1.5x longer than apart."""
    def one(d):
        m, x = disp_mod.apply(disp, model, x0, t0, d)
        return {p: disp_mod.leaf(m, p) for p in targets}, x

    return jax.vmap(one)(deltas)


def _targets(disp) -> tuple[str, ...]:
    """The dispersed model leaves (the ``initial.*`` quantities are the states')."""
    return tuple(d.target for d in disp if not d.target.startswith("initial."))


def dispersed(case, disp, seed: int, idx):
    """``(deltas, changes, x0)`` of the samples ``idx`` (B,): the draws ``{target: (B,
    ...)}``, the dispersed model leaves ``{path: (B, ...)}`` and initial states (batched);
    the random bits in numpy, then the draw programs (:func:`_draw`) and the dispersion's
    (:func:`_prepare`), kept on the command line."""
    disp = tuple(disp)
    bits = disp_mod.random_bits(disp, seed, idx)
    deltas = {d.target: _kept("draw", _draw_constant, (bits[d.target],), disp=(d,))
              if d.dist == "truncnormal" else
              _kept("draw", _draw, (bits[d.target], d.params()), dist=d.dist, shape=d.shape)
              for d in disp}
    changes, x0 = _kept("prepare", _prepare, (deltas, _uncommitted(case.model),
                                              _uncommitted(case.x0), case.t0),
                        disp=disp, targets=_targets(disp))
    return deltas, changes, x0


def _axes(model, targets):
    axes = jax.tree.map(lambda _: None, model)
    return replace(axes, {p: 0 for p in targets}) if targets else axes


@functools.partial(jax.jit, static_argnames=("targets",))
def _reduce(model, changes, traj, peaks, t0, x0, *, targets):
    m = replace(model, changes) if changes else model
    return outcomes(m, traj, t0=t0, x0_nominal=x0, model_axes=_axes(model, targets),
                    peaks=peaks)


def _kept(name, fn, args, **static):
    """``fn(*args, **static)``, through a kept program (:mod:`sixdof_jax.batch.kept`) when
    the command line keeps them."""
    if kept.directory() is None:
        return fn(*args, **static)
    text = json.dumps({k: spec_json(v) if k == "disp" else v if isinstance(v, str) else list(v)
                       for k, v in static.items()}, sort_keys=True)
    return kept.call(name, _bound(fn, tuple(sorted(static.items()))), args, text)


@functools.lru_cache(maxsize=16)
def _bound(fn, static):
    """``fn`` with its static arguments bound, jitted (one per program and statics)."""
    return jax.jit(functools.partial(fn, **dict(static)))


def _run_idx(case, disp, idx, seed, devices, save_every=None):
    """Deltas, outcomes and (with ``save_every``) the trajectories of the samples ``idx``
    (compiled once per structure and shape). The peaks are carried in the step loop
    (:data:`~sixdof_jax.montecarlo.outcomes.PEAKS`, at the case's ``save_every``); the
    trajectory is saved every ``save_every`` steps, or only its start and end."""
    model, x0 = _uncommitted(case.model), _uncommitted(case.x0)
    targets = _targets(disp)
    deltas, changes, xb = dispersed(case, disp, seed, idx)
    if not any(d.target.startswith("initial.") for d in disp):
        # a batched leaf is needed: the nominal state, B times
        xb = jax.tree.map(lambda a: jnp.broadcast_to(a, (len(idx),) + a.shape), x0)
    mb = replace(model, changes) if changes else model
    kw = dict(dt=case.dt, n_steps=case.n_steps,
              save_every=case.n_steps if save_every is None else save_every,
              scheme=case.scheme, t0=case.t0, t_final=case.t_final,
              stop_alt_m=case.stop_alt_m, reduce=PEAKS, reduce_every=case.save_every)
    if devices is not None:
        kw["devices"] = devices
    traj, peaks = propagate_batch(mb, xb, model_axes=_axes(model, targets), x0_axes=0, **kw)
    outs = _kept("reduce", _reduce, (model, changes, traj, peaks, case.t0, x0), targets=targets)
    return deltas, outs, (traj if save_every is not None else None)


#: the saved trajectory's columns in a chunk (``traj:<name>``, each (n, n_save + 1, ...))
TRAJECTORY = ("t", "r_I", "v_B", "att", "omega_B", "C", "aero_status", "valid")


def check_save_every(case, save_every) -> None:
    """Raise ``ValueError`` unless ``save_every`` is None or a positive multiple of the case's
    ``save_every`` (the peaks' interval) that divides ``n_steps``."""
    if save_every is None:
        return
    if (isinstance(save_every, bool) or not isinstance(save_every, (int, np.integer))
            or save_every < 1 or save_every % case.save_every or case.n_steps % save_every):
        raise ValueError(f"save_every must be a multiple of the case's save_every "
                         f"({case.save_every}) that divides its n_steps ({case.n_steps}), "
                         f"got {save_every!r}")


def run_chunk(case, dispersions, seed: int, start: int, stop: int, *, size: int | None = None,
              devices=None, save_every: int | None = None) -> dict[str, np.ndarray]:
    """Samples ``start..stop-1``: their drawn inputs and outcomes, as numpy arrays.

    Arguments:
        case: a :class:`~sixdof_jax.io.case.Case`.
        dispersions: a list of :class:`~sixdof_jax.batch.dispersions.Dispersion`.
        seed: the run's seed.
        start, stop: the sample range.
        size: pad the batch to this many samples (one compiled shape for every chunk).
        devices: devices to split the batch over (default: all of JAX's).
        save_every: also return the trajectories, saved every this many steps
            (:func:`check_save_every`); ``None``: none (the outcomes need none).

    Returns:
        ``{"sample": (n,), "d:<target>[...]": (n,), <outcome>: (n,)}``, and with
        ``save_every`` the columns ``traj:<name>`` of :data:`TRAJECTORY`.
    """
    return collect_chunk(start_chunk(case, dispersions, seed, start, stop, size=size,
                                     devices=devices, save_every=save_every))


def start_chunk(case, dispersions, seed: int, start: int, stop: int, *,
                size: int | None = None, devices=None, save_every: int | None = None):
    """:func:`run_chunk` up to its programs' dispatch: what :func:`collect_chunk` turns into
    the chunk's row once they have run (JAX runs them asynchronously, so a runner can start
    the next chunk before it reads and saves this one)."""
    check_save_every(case, save_every)
    n = stop - start
    size = max(size or n, n)
    idx = np.arange(start, start + size, dtype=np.int64)
    idx[n:] = stop - 1  # padding repeats the last sample; trimmed below
    return (dispersions, start, stop) + _run_idx(case, dispersions, idx, seed, devices,
                                                 save_every)


def collect_chunk(started) -> dict[str, np.ndarray]:
    """The row of a chunk :func:`start_chunk` dispatched (waits for its programs)."""
    dispersions, start, stop, deltas, outs, traj = started
    n = stop - start
    row = {"sample": np.arange(start, stop, dtype=np.int64)}
    for col, target, ix in input_columns(dispersions):
        row[col] = np.asarray(deltas[target])[(slice(0, n),) + ix]
    for k, _ in OUTCOMES:
        row[k] = np.asarray(outs[k])[:n]
    if traj is not None:
        for k in TRAJECTORY:
            v = getattr(traj.x, k) if k in ("r_I", "v_B", "att", "omega_B") else getattr(traj, k)
            row[f"traj:{k}"] = np.asarray(v)[:n]
    return row
