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
import os

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._pytree import replace
from sixdof_jax.batch import dispersions as disp_mod
from sixdof_jax.batch.sharded import propagate_batch
from sixdof_jax.montecarlo.outcomes import OUTCOMES, outcomes

__all__ = ["run_chunk", "chunk_size", "input_columns", "spec_json", "dispersions_from_json",
           "MAX_CHUNK"]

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


def chunk_size(case, *, memory_gb: float | None = None, n_devices: int = 1) -> int:
    """Samples per chunk that fit ``memory_gb`` (default: a quarter of the physical memory).

    The estimate per sample is the saved trajectory (state, coefficients, flags: 24 doubles
    per saved sample) about three times over (the batched output, the air data of the peak
    search and the program's temporaries), plus 64 kB. Rounded down to a multiple of
    ``n_devices``, capped at :data:`MAX_CHUNK`, at least ``n_devices``.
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
    n_save = case.n_steps // case.save_every + 1
    per_sample = 3 * 24 * 8 * n_save + 65536
    n = int(budget // per_sample)
    n = min(n, MAX_CHUNK)
    return max(n_devices, n - n % n_devices)


@functools.partial(jax.jit, static_argnames=("disp", "targets"))
def _prepare(idx, seed, model, x0, t0, *, disp, targets):
    """Draws, dispersed model leaves and initial states of the samples ``idx``."""
    def one(i):
        d = disp_mod.draw(disp, seed, i)
        m, x = disp_mod.apply(disp, model, x0, t0, d)
        return d, {p: disp_mod.leaf(m, p) for p in targets}, x

    return jax.vmap(one)(idx)


def _axes(model, targets):
    axes = jax.tree.map(lambda _: None, model)
    return replace(axes, {p: 0 for p in targets}) if targets else axes


@functools.partial(jax.jit, static_argnames=("targets",))
def _reduce(model, changes, traj, t0, x0, *, targets):
    m = replace(model, changes) if changes else model
    return outcomes(m, traj, t0=t0, x0_nominal=x0, model_axes=_axes(model, targets))


def _run_idx(case, disp, idx, seed, devices):
    """Deltas and outcomes of the samples ``idx`` (compiled once per structure and shape)."""
    model, x0, t0 = case.model, case.x0, case.t0
    targets = tuple(d.target for d in disp if not d.target.startswith("initial."))
    deltas, changes, xb = _prepare(jnp.asarray(idx), seed, model, x0, t0, disp=tuple(disp),
                                   targets=targets)
    if not any(d.target.startswith("initial.") for d in disp):
        # a batched leaf is needed: the nominal state, B times
        xb = jax.tree.map(lambda a: jnp.broadcast_to(a, (len(idx),) + a.shape), x0)
    mb = replace(model, changes) if changes else model
    kw = dict(dt=case.dt, n_steps=case.n_steps, save_every=case.save_every,
              scheme=case.scheme, t0=case.t0, t_final=case.t_final,
              stop_alt_m=case.stop_alt_m)
    if devices is not None:
        kw["devices"] = devices
    traj = propagate_batch(mb, xb, model_axes=_axes(model, targets), x0_axes=0, **kw)
    return deltas, _reduce(model, changes, traj, t0, x0, targets=targets)


def run_chunk(case, dispersions, seed: int, start: int, stop: int, *, size: int | None = None,
              devices=None) -> dict[str, np.ndarray]:
    """Samples ``start..stop-1``: their drawn inputs and outcomes, as numpy arrays.

    Arguments:
        case: a :class:`~sixdof_jax.io.case.Case`.
        dispersions: a list of :class:`~sixdof_jax.batch.dispersions.Dispersion`.
        seed: the run's seed.
        start, stop: the sample range.
        size: pad the batch to this many samples (one compiled shape for every chunk).
        devices: devices to split the batch over (default: all of JAX's).

    Returns:
        ``{"sample": (n,), "d:<target>[...]": (n,), <outcome>: (n,)}``.
    """
    n = stop - start
    size = max(size or n, n)
    idx = np.arange(start, start + size, dtype=np.int64)
    idx[n:] = stop - 1  # padding repeats the last sample; trimmed below
    deltas, outs = _run_idx(case, dispersions, idx, seed, devices)
    row = {"sample": np.arange(start, stop, dtype=np.int64)}
    for col, target, ix in input_columns(dispersions):
        row[col] = np.asarray(deltas[target])[(slice(0, n),) + ix]
    for k, _ in OUTCOMES:
        row[k] = np.asarray(outs[k])[:n]
    return row
