"""What a served object must implement, and the backends ``sixdof serve`` knows by name.

A **backend** is any object with the :class:`~oracles.interface.Oracle` interface
(``evaluate(request) -> OracleReply``) and a ``stateless`` attribute; optionally

* ``jacobian(request)`` -> (6, 12) ``dC/dfc`` at the step just answered;
* ``init(config: dict) -> dict`` once per session, with the client's configuration;
* ``checkpoint(path)`` writes its state into the empty directory ``path``; ``restore(path)``
  reads it back;
* ``close()`` at the end of the session.

For a stateful backend (``stateless = False``) the server calls ``evaluate`` exactly once per
step, in order (the step semantics of docs/wire.md); a stateless one is asked every time.
"""

from __future__ import annotations

__all__ = ["BACKENDS", "SOLVER_BACKENDS", "SERIAL_SOLVER_BACKENDS", "make_backend"]

BACKENDS = ("anf", "siad", "lagging", "fun3d", "openfoam")
#: Backends that drive one flow solver: one session at a time, and a project directory.
SOLVER_BACKENDS = ("fun3d", "openfoam")
#: Solver backends that run as one process (no MPI communicator).
SERIAL_SOLVER_BACKENDS = ("openfoam",)


def make_backend(name: str, project=None, comm=None, **options):
    """A new backend object by name.

    Arguments:
        name: ``"anf"`` or ``"siad"`` (the stateless surrogates), ``"lagging"`` (the stateful
            test backend, options as for :class:`oracles.lagging.LaggingOracle`) or ``"fun3d"``
            (FUN3D through its Python API, :class:`oracles.fun3d.served.ServedFun3d`) or
            ``"openfoam"`` (an OpenFOAM case, :class:`oracles.openfoam.served.ServedOpenFoam`).
        project: the solver's project or case directory (``fun3d``, ``openfoam``: required).
        comm: the MPI communicator FUN3D runs on (``fun3d`` only; ``oracles/fun3d/mpi.py``).
        options: keyword options for the backend.

    Raises:
        ValueError: an unknown name, options the backend does not take, a project directory
            given to a backend that has none or missing for one that needs it (for fun3d also
            a bad project, ``Fun3dConfigError``); ImportError / RuntimeError: the ``fun3d``
            module is missing or lacks a call (``Fun3dMissingError`` / ``Fun3dApiError``).
    """
    if name == "fun3d":
        if project is None:
            raise ValueError("backend 'fun3d' needs --project DIR (the FUN3D project directory "
                             "with fun3d.nml and moving_body.input)")
        from ..fun3d.served import ServedFun3d

        try:
            return ServedFun3d(project, comm=comm, **options)
        except TypeError as e:
            raise ValueError(f"backend 'fun3d': {e}") from None
    if name == "openfoam":
        if project is None:
            raise ValueError("backend 'openfoam' needs --project DIR (an OpenFOAM case set up "
                             "for it, e.g. a copy of oracles/openfoam/case/diamond2d)")
        if comm is not None:
            raise ValueError("backend 'openfoam' is one process (OpenFOAM runs as programs "
                             "on the case): run it without mpiexec")
        from ..openfoam.served import ServedOpenFoam

        return ServedOpenFoam(project, **options)
    if comm is not None:
        multi = [b for b in SOLVER_BACKENDS if b not in SERIAL_SOLVER_BACKENDS]
        raise ValueError(f"backend {name!r} is one process: only {', '.join(multi)} "
                         "runs on several MPI ranks")
    if project is not None:
        raise ValueError(f"backend {name!r} takes no --project (only {', '.join(SOLVER_BACKENDS)} "
                         "does)")
    if name in ("anf", "siad"):
        from ..surrogate_oracle import SurrogateOracle

        if options:
            raise ValueError(f"backend {name!r} takes no options, got {sorted(options)}")
        return SurrogateOracle(name)
    if name == "lagging":
        from ..lagging import LaggingOracle

        try:
            return LaggingOracle(**options)
        except TypeError as e:
            raise ValueError(f"backend 'lagging': {e}") from None
    raise ValueError(f"backend {name!r} is not one of {BACKENDS}")
