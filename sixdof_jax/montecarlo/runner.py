"""Monte Carlo runner: dispersed samples in vmapped chunks, streamed to disk, resumable.

::

    from sixdof_jax import montecarlo as mc
    res = mc.run(case, dispersions, n_samples=1000, seed=1, out_dir="mc_out")

The samples ``0..N-1`` are cut into chunks of ``chunk`` samples (by default sized to a memory
budget, :func:`~sixdof_jax.montecarlo.chunks.chunk_size`); a chunk is one call of a jitted
program (:mod:`sixdof_jax.montecarlo.chunks`), compiled once per run.

On disk (``out_dir``): ``manifest.json`` (case, seed, sample count, chunk size, the
dispersions, the run's fingerprint, the chunks done), ``chunks/chunk_NNNNN.npz`` (one per
chunk, written when it finishes, by ``numpy.savez``: arrays only, read back with
``allow_pickle=False``; each holds the run's fingerprint and its sample range), and at the end
``samples.csv`` (inputs and outcomes per sample), ``statistics.json`` and, with ``plots=True``,
``footprint.png`` and ``histograms.png``. Every file is replaced atomically and fsync'd (file,
then directory: :mod:`sixdof_jax._durable`).

An interrupted run keeps its finished chunks; ``resume=True`` runs only the missing ones. The
settings and the fingerprint (:mod:`sixdof_jax.montecarlo.manifest`: the case's model, initial
state and integration settings, the dispersions, seed, sample count and chunk size) must match
the manifest, else the resume is refused naming what differs. A chunk file that cannot be read,
or holds another run's fingerprint or other samples, is recomputed (said on stderr).

With ``scheduler="tcp://host:port"`` the chunks go to the workers of a Dask distributed
cluster (:mod:`sixdof_jax.montecarlo.dask_runner`); the results are those of the local run.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

from sixdof_jax._durable import atomic_write
from sixdof_jax.batch import dispersions as disp_mod
from sixdof_jax.montecarlo import plots as mc_plots  # `plots` is run's flag
from sixdof_jax.config import use_compilation_cache
from sixdof_jax.montecarlo.chunks import (balanced, check_save_every, chunk_size, collect_chunk,
                                          start_chunk)
from sixdof_jax.montecarlo.dask_runner import run_chunks_dask
from sixdof_jax.montecarlo.manifest import (MANIFEST_VERSION, ChunkUnreadable, check_resume,
                                            load_chunk, load_valid_chunk, make_manifest,
                                            read_manifest, save_chunk)
from sixdof_jax.montecarlo.outcomes import PROBABILITIES, statistics

__all__ = ["run", "load_chunk", "MCResult", "MANIFEST_VERSION", "ChunkUnreadable"]


class MCResult(NamedTuple):
    """What :func:`run` returns: the per-sample table, its statistics, the files written and
    (``save_every`` without ``out_dir``) the trajectories, ``{name: (N, n_save + 1, ...)}``."""

    table: dict
    stats: dict
    files: list
    trajectories: dict | None = None


def _csv_text(table: dict) -> str:
    cols = list(table)
    buf = io.StringIO(newline="")
    wr = csv.writer(buf)
    wr.writerow(cols)
    for i in range(len(table[cols[0]])):
        wr.writerow([int(table[c][i]) if c in ("sample", "status", "bad", "n_steps",
                                                "n_out_of_range")
                     else repr(float(table[c][i])) for c in cols])
    return buf.getvalue()


# ---------------------------------------------------------------------------------------------
# the run


def _run_local(case, dispersions, seed, bounds, todo, chunk, devices, save_every, finished):
    """The chunks ``todo`` in this process, each dispatched before the one before it is read
    and saved (``finished``): the host's share of a chunk (its random bits, reading the
    results, writing the chunk file) overlaps the devices' run of the next. A chunk that ran
    is saved even when starting the next one fails. With ``save_every`` (trajectories kept,
    the chunk sized to the memory budget) one chunk at a time: two would need twice it."""
    pending = None
    try:
        for k in todo:
            s, e = bounds[k]
            started = (k, start_chunk(case, dispersions, seed, s, e, size=chunk,
                                      devices=devices, save_every=save_every))
            if pending is not None:
                (k0, p), pending = pending, None
                finished(k0, collect_chunk(p))
            pending = started
            if save_every is not None:
                (k0, p), pending = pending, None
                finished(k0, collect_chunk(p))
    finally:
        if pending is not None:
            (k0, p), pending = pending, None
            finished(k0, collect_chunk(p))


def run(case, dispersions, *, n_samples: int, seed: int, out_dir=None, chunk: int | None = None,
        memory_gb: float | None = None, resume: bool = False, scheduler: str | None = None,
        devices=None, progress: bool = True, plots: bool = False,
        probabilities=PROBABILITIES, timeout_s: float | None = None,
        save_every: int | None = None, compilation_cache=None) -> MCResult:
    """Run a Monte Carlo analysis of ``case`` (module docstring).

    Arguments:
        case: a :class:`~sixdof_jax.io.case.Case`.
        dispersions: list of :class:`~sixdof_jax.batch.dispersions.Dispersion`.
        n_samples: number of samples (> 0); seed: the seed (an int).
        out_dir: directory for the chunk files, manifest and outputs; ``None`` keeps
            everything in memory (no resume).
        chunk: samples per chunk (the last chunk is padded). Default: :func:`chunk_size` of
            ``memory_gb`` balanced: the ``ceil(N / size)`` chunks that size needs, of
            ``ceil(N / n_chunks)`` samples each (:func:`~sixdof_jax.montecarlo.chunks.balanced`).
        resume: run only the chunks missing from ``out_dir`` (settings must match).
        scheduler: a Dask scheduler address (``tcp://...``) to run the chunks on.
        devices: devices for each chunk's batch (default: all local devices).
        progress: one tqdm bar for this run, in samples, with samples/s.
        plots: write ``footprint.png`` and ``histograms.png``.
        probabilities: of the footprint ellipses.
        timeout_s: Dask only: give up waiting for the cluster after this long.
        save_every: also keep each sample's trajectory, every this many steps (a multiple of
            the case's ``save_every``, which sets the peaks' resolution either way): in the
            chunk files (``traj:*`` arrays, :data:`~sixdof_jax.montecarlo.chunks.TRAJECTORY`),
            and in ``MCResult.trajectories`` when ``out_dir`` is None. ``None`` (default):
            none is saved; the outcomes are reduced in the step loop.
        compilation_cache: JAX's persistent compilation cache for this process: ``True`` for
            the ``sixdof`` command's directory (``SIXDOF_JAX_CACHE``, default
            ``~/.cache/sixdof_jax/jax``), a path for that directory; ``None`` (default)
            leaves JAX's configuration as it is.

    Returns:
        :class:`MCResult` ``(table, stats, files, trajectories)``.

    Raises:
        ValueError: bad sample count, chunk, a dispersion the case does not have, or
            ``resume`` with settings or a case that differ from the manifest (naming them),
            or an unreadable manifest.
    """
    if not (isinstance(n_samples, (int, np.integer)) and n_samples > 0):
        raise ValueError(f"n_samples must be a positive int, got {n_samples!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    disp_mod.check_targets(dispersions, case.model)
    check_save_every(case, save_every)
    if compilation_cache not in (None, False):
        use_compilation_cache(None if compilation_cache is True else compilation_cache)
    n_dev = len(devices) if devices is not None else len(jax.devices())
    if chunk is None:  # the budget's size, balanced: ceil(N / n_chunks) each
        chunk = balanced(int(n_samples), chunk_size(case, memory_gb=memory_gb, n_devices=n_dev,
                                                    save_every=save_every), n_dev)
    if not (isinstance(chunk, (int, np.integer)) and chunk > 0):
        raise ValueError(f"chunk must be a positive int, got {chunk!r}")
    chunk = int(min(chunk, n_samples))
    bounds = [(s, min(s + chunk, n_samples)) for s in range(0, n_samples, chunk)]
    out = Path(out_dir) if out_dir is not None else None
    done: dict[int, dict] = {}
    manifest = make_manifest(case, dispersions, seed, n_samples, chunk, [], probabilities,
                             save_every=save_every)
    key = manifest["fingerprint"]["sha256"]
    if out is not None:
        (out / "chunks").mkdir(parents=True, exist_ok=True)
        mpath = out / "manifest.json"
        if mpath.exists():
            if not resume:
                raise ValueError(f"{out} already holds a Monte Carlo run (manifest.json): use "
                                 f"resume=True (--resume) to finish it, or another directory")
            old = read_manifest(mpath)
            if old is not None:
                check_resume(mpath, old, manifest)
            # every chunk file present is a candidate (one written just before a crash may
            # miss from chunks_done); each is checked against the fingerprint and its samples
            for k, (s, e) in enumerate(bounds):
                f = out / "chunks" / f"chunk_{k:05d}.npz"
                if f.exists():
                    row = load_valid_chunk(f, key, s, e, foreign_ok=old is not None)
                    if row is not None:
                        done[k] = row
        atomic_write(mpath, json.dumps({**manifest, "chunks_done": sorted(done)}, indent=1))

    todo = [k for k in range(len(bounds)) if k not in done]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_samples, initial=sum(len(r["sample"]) for r in done.values()),
                   unit="sample", desc=f"montecarlo {case.name}", smoothing=0.0)

    def finished(k, row):
        done[k] = row
        if out is not None:
            save_chunk(out / "chunks" / f"chunk_{k:05d}.npz", row, key)
            manifest["chunks_done"] = sorted(done)
            atomic_write(out / "manifest.json", json.dumps(manifest, indent=1))
        if bar is not None:
            bar.update(len(row["sample"]))

    try:
        if scheduler is not None:
            run_chunks_dask(scheduler, case, dispersions, seed, bounds, todo, chunk,
                            finished, timeout_s=timeout_s, save_every=save_every)
        else:
            _run_local(case, dispersions, seed, bounds, todo, chunk, devices, save_every,
                       finished)
    finally:
        if bar is not None:
            bar.close()

    table = {c: np.concatenate([done[k][c] for k in range(len(bounds))]) for c in done[0]
             if not c.startswith("traj:")}
    trajectories = None
    if save_every is not None and out is None:
        trajectories = {c[5:]: np.concatenate([done[k][c] for k in range(len(bounds))])
                        for c in done[0] if c.startswith("traj:")}
    stats = statistics(table, probabilities=probabilities)
    files = []
    if out is not None:
        atomic_write(out / "samples.csv", _csv_text(table))
        atomic_write(out / "statistics.json", json.dumps(stats, indent=1))
        files += [out / "manifest.json", out / "samples.csv", out / "statistics.json"]
        if plots:
            files += [mc_plots.footprint(table, stats, out / "footprint.png", title=case.name),
                      mc_plots.histograms(table, out / "histograms.png", title=case.name)]
    return MCResult(table=table, stats=stats, files=files, trajectories=trajectories)
