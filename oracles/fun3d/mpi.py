"""The served FUN3D backend on several MPI ranks (``mpiexec -n N``; docs/fun3d.md, "On a cluster").

FUN3D's Python API is collective (docs/design.md section 5): every rank of the communicator
makes the same calls, each on its own partition of the grid. Under ``mpiexec -n N`` the socket
server runs on rank 0 only; ranks 1..N-1 bind nothing and **follow**: rank 0 broadcasts each
backend call (``open``, ``init``, ``evaluate``, ``checkpoint``, ``restore``, ``close``, ``stop``)
as JSON bytes, and every rank runs it on its own :class:`~oracles.fun3d.served.ServedFun3d`.
After each call the ranks exchange their outcomes (``Allgatherv`` of JSON bytes), so an
exception on any rank reaches the client as the error it is, naming the rank, and every rank
takes the same path afterwards (a step that failed on one rank leaves the flow broken on all).

No pickle anywhere: the calls and outcomes travel as JSON (:mod:`oracles.fun3d.communicator`).

Bounded waits: while idle, rank 0 broadcasts a ``ping`` every :data:`HEARTBEAT_S` seconds; a
follower that hears nothing for ``silence_s`` seconds aborts the job (``comm.Abort``), and a
follower exits when rank 0's server stops (``stop``). A rank that dies takes the job down
(mpiexec and srun end the other ranks of a job one of whose ranks failed).

The communicator itself (:func:`~oracles.fun3d.communicator.world`, the JSON messages of
:class:`~oracles.fun3d.communicator.Ranks`, the reductions the backend makes) is
:mod:`oracles.fun3d.communicator`, below the backend; this module, above it, serves the
backend on the ranks.
"""

from __future__ import annotations

import sys
import threading

import numpy as np

from ..interface import FlightCondition, OracleRequest
from .adapter import Fun3dApiError, Fun3dMissingError
from .backend import Fun3dConfigError, Fun3dSolverError, Fun3dStepError

__all__ = ["Collective", "Heartbeat", "follow", "encode_request", "decode_request",
           "HEARTBEAT_S", "SILENCE_S"]

HEARTBEAT_S = 1.0  #: rank 0's ping period while idle [s]
SILENCE_S = 120.0  #: default: a follower aborts the job after this long without word [s]


# -- requests as JSON ---------------------------------------------------------------------------

def encode_request(request) -> dict:
    """An :class:`~oracles.interface.OracleRequest` as JSON-able values (doubles exact)."""
    out = {"t": float(request.t), "step": int(request.step), "dt": float(request.dt),
           "fc": [float(v) for v in request.fc]}
    for field in ("pose", "jets", "substeps"):
        d = getattr(request, field, None)
        if d is not None:
            out[field] = {str(k): np.asarray(v, dtype=float).tolist() for k, v in d.items()}
    return out


def decode_request(d: dict):
    """Inverse of :func:`encode_request`."""
    extra = {f: {k: np.asarray(v, dtype=float) for k, v in d[f].items()}
             for f in ("pose", "jets", "substeps") if f in d}
    return OracleRequest(t=d["t"], step=d["step"], dt=d["dt"], fc=FlightCondition(*d["fc"]),
                         **extra)


# -- one call on every rank ---------------------------------------------------------------------

#: the exceptions a rank's failure is raised again as on rank 0, by name
_ERRORS = {c.__name__: c for c in (Fun3dSolverError, Fun3dStepError, Fun3dConfigError,
                                   Fun3dMissingError, Fun3dApiError, ValueError, RuntimeError,
                                   FileNotFoundError, OSError, TypeError, KeyError)}


class _Rank:
    """This rank's backend object and the calls rank 0 broadcasts, run the same on every rank."""

    def __init__(self, ranks, make):
        self.ranks, self.make, self.served = ranks, make, None

    def run(self, op, arg):
        """Run ``op`` here, agree on the outcome with the other ranks, and return the result
        (rank 0: raise the first failure; a follower: its failure was reported by rank 0)."""
        try:
            result, err = self._call(op, arg), None
        except Exception as e:  # noqa: BLE001 - every rank's failure goes to the client
            result, err = None, [type(e).__name__, str(e)]
            local = e
        outcomes = self.ranks.allgather(err)
        failed = [(r, o) for r, o in enumerate(outcomes) if o is not None]
        if not failed:
            return result
        # the rank whose own solver failed first, not those told so (Fun3dPeerError)
        failed.sort(key=lambda f: f[1][0] == "Fun3dPeerError")
        r, (name, message) = failed[0]
        if op in ("evaluate", "restore") and len(failed) < self.ranks.size:
            # the flow states of the ranks now differ: refuse steps on all until a restore
            where = f"{op} failed on MPI rank {r} of {self.ranks.size}: {name}: {message}"
            be = getattr(self.served, "backend", None)
            if be is not None:
                be.broken = be.broken or where
        if self.ranks.rank == 0:
            if r == 0:
                raise local
            raise _ERRORS.get(name, RuntimeError)(
                f"on MPI rank {r} of {self.ranks.size}: {message}" if name in _ERRORS
                else f"on MPI rank {r} of {self.ranks.size}: {name}: {message}")
        return None

    def _call(self, op, arg):
        if op == "open":
            self.served = self.make()
            return None
        if self.served is None:
            raise RuntimeError(f"MPI rank {self.ranks.rank}: {op} before open")
        if op == "init":
            return self.served.init(arg)
        if op == "evaluate":
            return self.served.evaluate(decode_request(arg) if self.ranks.rank else arg)
        if op in ("checkpoint", "restore"):
            return getattr(self.served, op)(arg)
        if op == "close":
            served, self.served = self.served, None
            return served.close()
        raise ValueError(f"unknown collective call {op!r}")


class Collective:
    """Rank 0's backend object: each call is broadcast, then run on every rank.

    Arguments:
        ranks: the :class:`Ranks` of the job (rank 0 here).
        make: ``make() -> ServedFun3d`` for this rank (``comm`` passed to FUN3D).
        lock: serializes the collective calls of this rank with the heartbeat.
    """

    stateless = False

    def __init__(self, ranks, make, lock):
        self._rank, self._lock = _Rank(ranks, make), lock
        self._op("open", None)

    def _op(self, op, arg, local=None):
        with self._lock:
            self._rank.ranks.bcast({"op": op, "arg": arg})
            if local is not None:  # rank 0 runs the call on the object it was handed
                arg = local
            return self._rank.run(op, arg)

    def init(self, config):
        info = self._op("init", dict(config or {}))
        return dict(info, mpi_ranks=self._rank.ranks.size)

    def evaluate(self, request):
        return self._op("evaluate", encode_request(request), local=request)

    def checkpoint(self, path):
        self._op("checkpoint", str(path))

    def restore(self, path):
        self._op("restore", str(path))

    def close(self):
        self._op("close", None)


class Heartbeat:
    """Rank 0: ``ping`` every :data:`HEARTBEAT_S` while idle; :meth:`stop` tells the
    followers to exit."""

    def __init__(self, ranks, lock):
        self.ranks, self.lock = ranks, lock
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)
        self._thread.start()

    def _beat(self):
        while not self._stop.wait(HEARTBEAT_S):
            if self.lock.acquire(blocking=False):  # a call in progress is word enough
                try:
                    if not self._stop.is_set():
                        self.ranks.bcast({"op": "ping"})
                finally:
                    self.lock.release()

    def stop(self):
        self._stop.set()
        self._thread.join(HEARTBEAT_S + 5.0)
        if not self.lock.acquire(timeout=10.0):  # a call hangs in the solver: end the job
            self.ranks.comm.Abort(1)
        try:
            self.ranks.bcast({"op": "stop"})
        finally:
            self.lock.release()


def follow(ranks, make, *, silence_s=SILENCE_S, log=None) -> int:
    """A follower rank's life: run rank 0's broadcast calls until ``stop``; exit status 0.

    A follower that hears nothing from rank 0 for ``silence_s`` seconds (rank 0 hung, or gone
    without the launcher ending the job) aborts the job: no rank waits forever.
    """
    log = log or (lambda *a: print(*a, file=sys.stderr, flush=True))
    me = _Rank(ranks, make)
    while True:
        msg = ranks.bcast(timeout=silence_s)
        if msg is None:
            log(f"sixdof-wire: MPI rank {ranks.rank}: no word from rank 0 in {silence_s:g} s; "
                "aborting the job")
            ranks.comm.Abort(3)
            return 3
        op = msg["op"]
        if op == "stop":  # as a one-process server that stops: no post() of an open session
            return 0
        if op == "ping":
            continue
        me.run(op, msg.get("arg"))
