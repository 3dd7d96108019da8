"""A Monte Carlo run's manifest and chunk files: what a resume checks before it trusts them.

``manifest.json`` holds the run's settings and its **fingerprint**
(:func:`sixdof_jax._fingerprint.fingerprint`), SHA-256 hashes of the parts that determine every
sample:

* ``model``: every leaf and the static structure of the case's model (so an edited case file
  under the same name, ``m_kg`` changed, is another run),
* ``x0``: the nominal initial state,
* ``integration``: ``dt``, ``n_steps``, ``save_every``, ``scheme``, ``t0``, ``t_final``,
  ``stop_alt_m``,
* ``dispersions``: the dispersions (targets, distributions, parameters),
* ``sampling``: seed, sample count, chunk size.

A resume whose fingerprint differs is refused, naming the parts. Each chunk file holds the
fingerprint's hash and its sample range too: on resume a chunk that cannot be read (a torn or
truncated file), holds another run's hash or other samples is recomputed, with a message on
stderr, instead of being trusted or failing with a zip error.
"""

from __future__ import annotations

import io
import json
import sys
import zipfile

import numpy as np

from sixdof_jax._durable import atomic_write
from sixdof_jax._fingerprint import differing, fingerprint
from sixdof_jax.montecarlo.chunks import spec_json

__all__ = ["MANIFEST_VERSION", "ChunkUnreadable", "make_manifest", "case_fingerprint",
           "read_manifest", "check_resume", "save_chunk", "load_chunk", "load_valid_chunk"]

MANIFEST_VERSION = 2  #: 2: the fingerprint, and chunk files that carry it
_SETTINGS = ("version", "case", "seed", "n_samples", "chunk", "dispersions", "save_every")
_PART_WORDS = {"model": "model (the case's vehicle, aero or environment: a leaf or the "
                        "structure, e.g. an edited m_kg)",
               "x0": "x0 (the nominal initial state)",
               "integration": "integration (dt, n_steps, save_every, scheme, t0, t_final, "
                              "stop_alt_m)",
               "dispersions": "dispersions", "sampling": "sampling (seed, samples, chunk)",
               "fingerprint": "fingerprint (the manifest has none: written by an older "
                              "version)"}


class ChunkUnreadable(ValueError):
    """A chunk file that is not a whole chunk of this run."""


def case_fingerprint(case, dispersions, seed, n_samples, chunk) -> dict:
    """The run's fingerprint (module docstring)."""
    integ = {"dt": float(case.dt), "n_steps": int(case.n_steps),
             "save_every": int(case.save_every), "scheme": case.scheme, "t0": float(case.t0),
             "t_final": None if case.t_final is None else float(case.t_final),
             "stop_alt_m": None if case.stop_alt_m is None else float(case.stop_alt_m)}
    return fingerprint({"model": case.model, "x0": case.x0, "integration": integ,
                        "dispersions": spec_json(dispersions),
                        "sampling": {"seed": int(seed), "n_samples": int(n_samples),
                                     "chunk": int(chunk)}})


def make_manifest(case, dispersions, seed, n_samples, chunk, chunks_done, probabilities, *,
                  save_every=None):
    """The manifest (``save_every``: the saved trajectories' interval, absent when none)."""
    extra = {} if save_every is None else {"save_every": int(save_every)}
    return {**extra, "version": MANIFEST_VERSION, "case": case.name, "case_file": case.path,
            "seed": int(seed), "n_samples": int(n_samples), "chunk": int(chunk),
            "dispersions": spec_json(dispersions), "probabilities": list(probabilities),
            "fingerprint": case_fingerprint(case, dispersions, seed, n_samples, chunk),
            "chunks_done": sorted(chunks_done)}


def read_manifest(path) -> dict | None:
    """The manifest at ``path``, or None (said on stderr) when it is unreadable: then the chunk
    files, which carry the fingerprint, are what the resume checks."""
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(old, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:
        print(f"sixdof: warning: {path} is unreadable ({type(e).__name__}: {e}): the chunk "
              f"files are checked against this run's fingerprint instead, and it is written "
              f"again", file=sys.stderr)
        return None
    return old


def check_resume(path, old: dict, new: dict) -> None:
    """Refuse (ValueError, one line) a resume whose settings or fingerprint differ."""
    diff = [k for k in _SETTINGS if old.get(k) != new.get(k)]
    if diff:
        raise ValueError(f"resume: the settings differ from {path} in {', '.join(diff)}; "
                         f"rerun with the same ones")
    parts = differing(old.get("fingerprint"), new["fingerprint"])
    if parts:
        raise ValueError(f"resume: case {new['case']!r} is not the one of {path}: it differs "
                         f"in " + "; ".join(_PART_WORDS.get(p, p) for p in parts)
                         + "; rerun with the same case file, or in another directory")


def save_chunk(path, row: dict, key: str) -> None:
    """Write one chunk (arrays only), with the run's fingerprint hash, atomically."""
    names = list(row)
    buf = io.BytesIO()
    np.savez(buf, __columns__=np.array(names), __fingerprint__=np.array(key),
             **{f"c{i:04d}": np.asarray(row[k]) for i, k in enumerate(names)})
    atomic_write(path, buf.getvalue())


def load_chunk(path) -> dict[str, np.ndarray]:
    """A chunk file back as ``{column: array}`` (``allow_pickle=False``: arrays only).

    Raises:
        ChunkUnreadable: not a whole chunk file (truncated, torn, not a zip, columns missing).
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            return {str(n): z[f"c{i:04d}"] for i, n in enumerate(z["__columns__"])}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise ChunkUnreadable(f"{path}: not a whole chunk file ({type(e).__name__}: "
                              f"{e})") from None


def _chunk_key(path) -> str | None:
    with np.load(path, allow_pickle=False) as z:
        return str(z["__fingerprint__"]) if "__fingerprint__" in z.files else None


def load_valid_chunk(path, key: str, start: int, stop: int, *, foreign_ok=True):
    """The chunk at ``path`` if it is a whole chunk of this run (fingerprint hash ``key``,
    samples ``start..stop-1``), else None with the reason on stderr (it is recomputed).

    Raises:
        ValueError: with ``foreign_ok=False`` (no readable manifest), a whole chunk of another
            run: this directory holds another run, which is not overwritten.
    """
    try:
        row = load_chunk(path)
        if _chunk_key(path) != key:
            if not foreign_ok:
                raise ValueError(f"resume: {path} belongs to another run (its fingerprint "
                                 f"differs) and the manifest is unreadable: resume with that "
                                 f"run's case and settings, or start in another directory")
            raise ChunkUnreadable(f"{path}: written by another run (its fingerprint differs)")
        n = {len(v) for v in row.values()}
        if not np.array_equal(row.get("sample"), np.arange(start, stop)) or len(n) != 1:
            raise ChunkUnreadable(f"{path}: does not hold samples {start}..{stop - 1}")
    except (ChunkUnreadable, OSError, KeyError, zipfile.BadZipFile) as e:
        print(f"sixdof: warning: {e}: recomputing it", file=sys.stderr)
        return None
    return row
