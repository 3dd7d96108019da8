"""Monte Carlo runner: dispersed samples in vmapped chunks, streamed to disk, resumable.

::

    from sixdof_jax import montecarlo as mc
    res = mc.run(case, dispersions, n_samples=1000, seed=1, out_dir="mc_out")

The samples ``0..N-1`` are cut into chunks of ``chunk`` samples (by default sized to a memory
budget, :func:`~sixdof_jax.montecarlo.chunks.chunk_size`); a chunk is one call of a jitted
program (:mod:`sixdof_jax.montecarlo.chunks`), compiled once per run.

On disk (``out_dir``): ``manifest.json`` (case, seed, sample count, chunk size, the
dispersions, the chunks done), ``chunks/chunk_NNNNN.npz`` (one per chunk, written when it
finishes, by ``numpy.savez``: arrays only, read back with ``allow_pickle=False``), and at the
end ``samples.csv`` (inputs and outcomes per sample), ``statistics.json`` and, with
``plots=True``, ``footprint.png`` and ``histograms.png``. An interrupted run keeps its finished
chunks; ``resume=True`` runs only the missing ones (the settings must match the manifest).

With ``scheduler="tcp://host:port"`` the chunks go to the workers of a Dask distributed
cluster (:mod:`sixdof_jax.montecarlo.dask_runner`); the results are those of the local run.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

from sixdof_jax.batch import dispersions as disp_mod
from sixdof_jax.montecarlo import plots as mc_plots  # `plots` is run's flag
from sixdof_jax.montecarlo.chunks import chunk_size, run_chunk, spec_json
from sixdof_jax.montecarlo.dask_runner import run_chunks_dask
from sixdof_jax.montecarlo.outcomes import PROBABILITIES, statistics

__all__ = ["run", "load_chunk", "MCResult", "MANIFEST_VERSION"]

MANIFEST_VERSION = 1


class MCResult(NamedTuple):
    """What :func:`run` returns: the per-sample table, its statistics and the files written."""

    table: dict
    stats: dict
    files: list


# ---------------------------------------------------------------------------------------------
# files


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _save_chunk(path: Path, row: dict) -> None:
    names = list(row)

    def w(p):
        with open(p, "wb") as fh:
            np.savez(fh, __columns__=np.array(names),
                     **{f"c{i:04d}": np.asarray(row[k]) for i, k in enumerate(names)})
    _atomic_write(path, w)


def load_chunk(path) -> dict[str, np.ndarray]:
    """A chunk file back as ``{column: array}`` (``allow_pickle=False``: arrays only)."""
    with np.load(path, allow_pickle=False) as z:
        return {str(n): z[f"c{i:04d}"] for i, n in enumerate(z["__columns__"])}


def _write_csv(path: Path, table: dict) -> None:
    cols = list(table)

    def w(p):
        with open(p, "w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(cols)
            n = len(table[cols[0]])
            for i in range(n):
                wr.writerow([int(table[c][i]) if c in ("sample", "status", "bad", "n_steps",
                                                        "n_out_of_range")
                             else repr(float(table[c][i])) for c in cols])
    _atomic_write(path, w)


def _manifest(case, dispersions, seed, n_samples, chunk, chunks_done, probabilities):
    return {"version": MANIFEST_VERSION, "case": case.name, "case_file": case.path,
            "seed": int(seed), "n_samples": int(n_samples), "chunk": int(chunk),
            "dispersions": spec_json(dispersions), "probabilities": list(probabilities),
            "chunks_done": sorted(chunks_done)}


def _same_settings(old: dict, new: dict) -> list[str]:
    keys = ("version", "case", "seed", "n_samples", "chunk", "dispersions")
    return [k for k in keys if old.get(k) != new.get(k)]


# ---------------------------------------------------------------------------------------------
# the run


def run(case, dispersions, *, n_samples: int, seed: int, out_dir=None, chunk: int | None = None,
        memory_gb: float | None = None, resume: bool = False, scheduler: str | None = None,
        devices=None, progress: bool = True, plots: bool = False,
        probabilities=PROBABILITIES, timeout_s: float | None = None) -> MCResult:
    """Run a Monte Carlo analysis of ``case`` (module docstring).

    Arguments:
        case: a :class:`~sixdof_jax.io.case.Case`.
        dispersions: list of :class:`~sixdof_jax.batch.dispersions.Dispersion`.
        n_samples: number of samples (> 0); seed: the seed (an int).
        out_dir: directory for the chunk files, manifest and outputs; ``None`` keeps
            everything in memory (no resume).
        chunk: samples per chunk (default: :func:`chunk_size` of ``memory_gb``).
        resume: run only the chunks missing from ``out_dir`` (settings must match).
        scheduler: a Dask scheduler address (``tcp://...``) to run the chunks on.
        devices: devices for each chunk's batch (default: all local devices).
        progress: one tqdm bar for this run, in samples, with samples/s.
        plots: write ``footprint.png`` and ``histograms.png``.
        probabilities: of the footprint ellipses.
        timeout_s: Dask only: give up waiting for the cluster after this long.

    Returns:
        :class:`MCResult` ``(table, stats, files)``.

    Raises:
        ValueError: bad sample count, chunk, a dispersion the case does not have, or
            ``resume`` with settings that differ from the manifest (naming them).
    """
    if not (isinstance(n_samples, (int, np.integer)) and n_samples > 0):
        raise ValueError(f"n_samples must be a positive int, got {n_samples!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    disp_mod.check_targets(dispersions, case.model)
    n_dev = len(devices) if devices is not None else len(jax.devices())
    if chunk is None:
        chunk = chunk_size(case, memory_gb=memory_gb, n_devices=n_dev)
    if not (isinstance(chunk, (int, np.integer)) and chunk > 0):
        raise ValueError(f"chunk must be a positive int, got {chunk!r}")
    chunk = int(min(chunk, n_samples))
    bounds = [(s, min(s + chunk, n_samples)) for s in range(0, n_samples, chunk)]
    out = Path(out_dir) if out_dir is not None else None
    done: dict[int, dict] = {}
    manifest = _manifest(case, dispersions, seed, n_samples, chunk, [], probabilities)
    if out is not None:
        (out / "chunks").mkdir(parents=True, exist_ok=True)
        mpath = out / "manifest.json"
        if mpath.exists():
            old = json.loads(mpath.read_text())
            if not resume:
                raise ValueError(f"{out} already holds a Monte Carlo run (manifest.json): use "
                                 f"resume=True (--resume) to finish it, or another directory")
            diff = _same_settings(old, manifest)
            if diff:
                raise ValueError(f"resume: the settings differ from {mpath} in "
                                 f"{', '.join(diff)}; rerun with the same ones")
            for k in old.get("chunks_done", []):
                f = out / "chunks" / f"chunk_{k:05d}.npz"
                if f.exists():
                    done[k] = load_chunk(f)
        _atomic_write(mpath, lambda p: p.write_text(json.dumps(manifest, indent=1)))

    todo = [k for k in range(len(bounds)) if k not in done]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_samples, initial=sum(len(r["sample"]) for r in done.values()),
                   unit="sample", desc=f"montecarlo {case.name}", smoothing=0.0)

    def finished(k, row):
        done[k] = row
        if out is not None:
            _save_chunk(out / "chunks" / f"chunk_{k:05d}.npz", row)
            manifest["chunks_done"] = sorted(done)
            _atomic_write(out / "manifest.json",
                          lambda p: p.write_text(json.dumps(manifest, indent=1)))
        if bar is not None:
            bar.update(len(row["sample"]))

    try:
        if scheduler is not None:
            run_chunks_dask(scheduler, case, dispersions, seed, bounds, todo, chunk,
                            finished, timeout_s=timeout_s)
        else:
            for k in todo:
                s, e = bounds[k]
                finished(k, run_chunk(case, dispersions, seed, s, e, size=chunk,
                                      devices=devices))
    finally:
        if bar is not None:
            bar.close()

    table = {c: np.concatenate([done[k][c] for k in range(len(bounds))]) for c in done[0]}
    stats = statistics(table, probabilities=probabilities)
    files = []
    if out is not None:
        _write_csv(out / "samples.csv", table)
        _atomic_write(out / "statistics.json",
                      lambda p: p.write_text(json.dumps(stats, indent=1)))
        files += [out / "manifest.json", out / "samples.csv", out / "statistics.json"]
        if plots:
            files += [mc_plots.footprint(table, stats, out / "footprint.png", title=case.name),
                      mc_plots.histograms(table, out / "histograms.png", title=case.name)]
    return MCResult(table=table, stats=stats, files=files)
