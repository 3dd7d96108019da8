"""Will a run's saved trajectory fit in memory? Checked before compiling, on values only.

A run keeps ``n_steps // save_every + 1`` samples, each the state (its leaves' bytes), the time,
six coefficients, the oracle status and the valid flag: 165 bytes for the usual 13-number
state. XLA holds two copies at the end of the program (the scan's stacked output and the
trajectory it is joined into: a 1e6-step run grows by twice its 165 MB), so a run whose
samples are more than :data:`MEMORY_FRACTION` of the available memory is refused with a
``ValueError`` saying what to do, instead of failing after the compile with XLA's
``RESOURCE_EXHAUSTED`` (a 3e9-step run asks for 144 GB).

The available memory is the accelerator's free memory (``memory_stats``) where JAX runs on
one, else the host's: ``MemAvailable`` of ``/proc/meminfo`` (free plus reclaimable cache),
else ``SC_AVPHYS_PAGES * SC_PAGE_SIZE``, and never more than a cgroup's ``memory.max`` less
its ``memory.current`` (a container's limit). Where none can be read nothing is refused.
Only a call on values is checked: under ``jit``/``vmap``/``grad`` the caller owns the
program's size.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np

__all__ = ["MEMORY_FRACTION", "available_bytes", "sample_bytes", "check_saved_size"]

#: the largest share of the available memory the saved samples may take: the peak is about
#: twice the samples, so this keeps it under 80 % and leaves room for the program itself
MEMORY_FRACTION = 0.4

#: per sample besides the state: t (8), C (6 x 8), aero_status (4), valid (1)
_EXTRA_BYTES = 8 + 6 * 8 + 4 + 1


def _meminfo_available(path="/proc/meminfo") -> int | None:
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_room(root="/sys/fs/cgroup") -> int | None:
    try:
        limit = Path(root, "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int(Path(root, "memory.current").read_text().strip()))
    except (OSError, ValueError):
        return None


def _host_available() -> int | None:
    avail = _meminfo_available()
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    room = _cgroup_room()
    if room is not None:
        avail = room if avail is None else min(avail, room)
    return avail


def available_bytes() -> int | None:
    """The memory a new program can use, in bytes (module docstring), or None if unknown."""
    try:
        dev = jax.devices()[0]
        if dev.platform != "cpu":
            stats = dev.memory_stats() or {}
            if "bytes_limit" in stats:
                return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    except Exception:  # noqa: BLE001 - no device statistics: fall back on the host's
        pass
    return _host_available()


def sample_bytes(x0, batch_ndim: int = 0) -> int:
    """Bytes of one saved sample of one trajectory from the initial state ``x0`` (its leading
    ``batch_ndim`` axes are the batch)."""
    state = 0
    for leaf in jax.tree.leaves(x0):
        shape = np.shape(leaf)[batch_ndim:]
        state += int(np.prod(shape, dtype=np.int64)) * np.dtype(
            getattr(leaf, "dtype", np.float64)).itemsize
    return state + _EXTRA_BYTES


def check_saved_size(n_steps: int, save_every: int, per_sample: int, *, batch: int = 1,
                     available: int | None = None) -> None:
    """Raise ``ValueError`` when ``batch`` trajectories of ``n_steps // save_every + 1``
    samples of ``per_sample`` bytes exceed :data:`MEMORY_FRACTION` of ``available`` bytes
    (default: :func:`available_bytes`; unknown: no check)."""
    available = available_bytes() if available is None else available
    if available is None:
        return
    n_save = int(n_steps) // int(save_every) + 1
    need = n_save * int(per_sample) * int(batch)
    if need <= MEMORY_FRACTION * available:
        return
    per_traj = int(per_sample) * int(batch)
    fit = int(MEMORY_FRACTION * available // per_traj)  # samples per trajectory that fit
    todo = [f"raise save_every (keep every N-th state; here to >= "
            f"{-(-int(n_steps) // (fit - 1))})" if fit > 1 else "raise save_every"]
    if batch > 1:
        todo.append("run fewer trajectories at once (Monte Carlo's --chunk, or chunk= of "
                    "sixdof_jax.montecarlo.run)")
    todo.append("for a coupled run, fewer steps per call (--chunk-steps)")
    who = f"{batch} trajectories of " if batch > 1 else ""
    raise ValueError(
        f"n_steps={int(n_steps)} with save_every={int(save_every)} keeps {who}{n_save} samples "
        f"of {int(per_sample)} bytes = {_gb(need)}, more than {MEMORY_FRACTION:.0%} of the "
        f"{_gb(available)} of memory available, so the run would fail after compiling: "
        + "; ".join(todo))


def _gb(n: int) -> str:
    return f"{n / 1e9:.3g} GB"
