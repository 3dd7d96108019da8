"""The MPI communicator of the served FUN3D backend: the job, JSON messages, two reductions.

Below :mod:`oracles.fun3d.adapter` and :mod:`oracles.fun3d.backend` (which reduce over the
ranks) and :mod:`oracles.fun3d.mpi` (which serves the backend on them). mpi4py is imported
here only, and only when :func:`world` is called (the fun3d backend under ``mpiexec``).

No pickle anywhere: mpi4py's lowercase ``bcast``/``allgather`` pickle, so the messages are JSON
encoded to ``numpy.uint8`` buffers and sent with the uppercase (buffer) calls.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

__all__ = ["world", "launched_size", "Ranks", "failed_ranks", "sum_over_ranks"]

_POLL_S = 0.002  #: a waiting follower's longest sleep between polls [s]

#: environment variables by which MPI launchers give the job's size (MPICH/Intel MPI/srun
#: --mpi=pmi2, Open MPI, MVAPICH)
_SIZE_VARS = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MV2_COMM_WORLD_SIZE")


def launched_size():
    """The job size an MPI launcher announced in the environment, or None (no import)."""
    for var in _SIZE_VARS:
        v = os.environ.get(var, "")
        if v.isdigit():
            return int(v)
    return None


def world():
    """``MPI.COMM_WORLD`` when this process is one of several MPI ranks, else ``None``.

    ``None`` too when mpi4py is not importable and no launcher announced several ranks: then
    the server is one process, as without ``mpiexec``.

    Raises:
        RuntimeError: a launcher announced several ranks but mpi4py cannot be imported (each
            rank would be a server of its own), or an MPI library without
            ``MPI_THREAD_SERIALIZED`` (the server calls FUN3D, hence MPI, from its connection
            thread).
    """
    try:
        from mpi4py import MPI
    except Exception as e:  # noqa: BLE001 - ImportError, or mpi4py finding no MPI library
        n = launched_size()
        if n in (None, 1):
            return None
        raise RuntimeError(f"this is one of {n} MPI ranks, but mpi4py cannot be imported "
                           f"({type(e).__name__}: {e}): install mpi4py built for this MPI, or "
                           "run the server as one process") from None
    comm = MPI.COMM_WORLD
    if comm.Get_size() == 1:
        return None
    if MPI.Query_thread() < MPI.THREAD_SERIALIZED:
        raise RuntimeError(
            f"the MPI library gives thread level {MPI.Query_thread()}; the served FUN3D backend "
            "calls MPI from the server's connection thread and needs MPI_THREAD_SERIALIZED or "
            "MPI_THREAD_MULTIPLE (mpi4py asks for MULTIPLE unless mpi4py.rc.threads is off)")
    return comm


def _wait(req, timeout) -> bool:
    """Complete the request ``req``; False if ``timeout`` seconds (None: no limit) pass first.
    Polls with a backoff from 10 µs to :data:`_POLL_S`: a message that comes at once costs no
    sleep, an idle follower wakes a few hundred times a second."""
    if timeout is None:
        req.Wait()
        return True
    deadline, pause = time.monotonic() + timeout, 1e-5
    while not req.Test():
        if time.monotonic() > deadline:
            return False
        time.sleep(pause)
        pause = min(2.0 * pause, _POLL_S)
    return True


class Ranks:
    """JSON messages among the ranks of ``comm`` (buffers of bytes, never pickle)."""

    def __init__(self, comm):
        self.comm = comm
        self.rank, self.size = comm.Get_rank(), comm.Get_size()

    def bcast(self, obj=None, *, timeout=None):
        """Rank 0's ``obj`` on every rank. Nonblocking underneath (``Ibcast``), so a follower's
        wait is bounded by ``timeout`` seconds: ``None`` is returned when it runs out."""
        n = np.zeros(1, np.int64)
        if self.rank == 0:
            data = np.frombuffer(json.dumps(obj, allow_nan=False).encode(), np.uint8)
            n[0] = data.size
        if not _wait(self.comm.Ibcast(n, root=0), timeout):
            return None
        if self.rank != 0:
            data = np.empty(int(n[0]), np.uint8)
        if not _wait(self.comm.Ibcast(data, root=0), timeout):
            return None
        return obj if self.rank == 0 else json.loads(data.tobytes().decode())

    def allgather(self, obj):
        """Every rank's ``obj`` (JSON), in rank order, on every rank."""
        data = np.frombuffer(json.dumps(obj, allow_nan=False).encode(), np.uint8)
        sizes = np.zeros(self.size, np.int64)
        self.comm.Allgather(np.array([data.size], np.int64), sizes)
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        out = np.empty(int(sizes.sum()), np.uint8)
        self.comm.Allgatherv(data, [out, (sizes.tolist(), offsets.tolist())])
        return [json.loads(out[o:o + s].tobytes().decode()) for o, s in zip(offsets, sizes)]


def failed_ranks(comm, failed: bool) -> list:
    """The ranks of ``comm`` that say they failed (every rank must call it; ``comm`` None: [])."""
    if comm is None:
        return []
    flags = np.zeros(comm.Get_size(), np.int8)
    comm.Allgather(np.array([bool(failed)], np.int8), flags)
    return [int(r) for r in np.flatnonzero(flags)]


def sum_over_ranks(comm, values):
    """``Σ_ranks values`` on every rank (``Allreduce``; ``comm`` None: the values)."""
    values = np.ascontiguousarray(values, dtype=float)
    if comm is None:
        return values
    out = np.empty_like(values)
    comm.Allreduce(values, out)
    return out
