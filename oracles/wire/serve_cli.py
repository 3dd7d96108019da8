"""The server's command line, shared by ``python -m oracles.wire.server`` and ``sixdof serve``."""

from __future__ import annotations

import argparse
import json
import os
import stat
import sys
import threading
from pathlib import Path

from ..fun3d import communicator, mpi
from .backends import BACKENDS, SERIAL_SOLVER_BACKENDS, SOLVER_BACKENDS, make_backend
from .server import OracleServer, is_loopback

__all__ = ["add_arguments", "read_token", "run", "main"]


# ---------------------------------------------------------------------------------------------
# command line


def _value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The server's options (shared with ``sixdof serve``)."""
    p.add_argument("--oracle", required=True, choices=BACKENDS, help="the backend to serve")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=0, help="port (default 0: any free port)")
    p.add_argument("--token-file", type=Path, help="file holding the shared token (on an "
                   "address that is not loopback: readable and writable by its owner only)")
    p.add_argument("--allow-open-token-file", action="store_true",
                   help="use a token file that others can read or write on a public bind")
    p.add_argument("--checkpoint-dir", type=Path, help="directory for checkpoints")
    p.add_argument("--project", type=Path, metavar="DIR",
                   help="the flow solver's project directory (--oracle fun3d, openfoam: "
                        "required; "
                        "checkpoints default to DIR/wire_checkpoints)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a backend option (VALUE parsed as JSON if it can be), repeatable")
    p.add_argument("--max-sessions", type=int, default=None,
                   help="concurrent sessions (default 64; a flow solver: 1, the only value)")
    p.add_argument("--idle-timeout", type=float, default=300.0)
    p.add_argument("--handshake-timeout", type=float, default=5.0, metavar="S",
                   help="seconds a new connection has to send its hello (default 5)")
    p.add_argument("--mpi-silence", type=float, default=None, metavar="S",
                   help="under mpiexec -n N (--oracle fun3d): seconds a follower rank waits "
                        "without word from rank 0 before it aborts the job (default 120)")


def _one_line(e) -> str:
    return " ".join(str(e).split())


def read_token(path: Path, host: str, allow_open: bool = False) -> str:
    """The token in ``path`` (its text, stripped: as the client reads it).

    On an address that is not loopback the file must be private (no permission bits for group
    or others, ``mode & 0o077 == 0``), as ssh requires of a key: anyone who can read it can
    drive the solver, anyone who can write it can lock its owner out.

    Raises:
        ValueError: unreadable, empty, or open to others on a public bind without
        ``allow_open``.
    """
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
        token = path.read_text().strip()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read --token-file: {e}") from None
    if not token:
        raise ValueError("the token file is empty")
    if mode & 0o077 and not allow_open and not is_loopback(host):
        raise ValueError(f"the token file {str(path)!r} has mode {mode:o}: group or others can "
                         f"read or write it, and --host {host} is not loopback; chmod 600 it, "
                         "or give --allow-open-token-file")
    return token


def run(args) -> int:
    """Serve until interrupted; prints ``sixdof-wire: listening on HOST:PORT`` when ready."""
    options = {}
    for item in args.set:
        key, sep, val = item.partition("=")
        if not sep or not key:
            print(f"error: --set takes KEY=VALUE, got {item!r}", file=sys.stderr)
            return 2
        if key in ("project", "comm"):  # make_backend's own arguments, not backend options
            print(f"error: --set {key}=...: not a backend option ("
                  + ("give --project DIR" if key == "project" else
                     "the MPI communicator comes from mpiexec") + ")", file=sys.stderr)
            return 2
        options[key] = _value(val)
    token = None
    if args.token_file is not None:
        try:
            token = read_token(args.token_file, args.host, args.allow_open_token_file)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if not args.handshake_timeout > 0:
        print(f"error: --handshake-timeout must be > 0 seconds, got {args.handshake_timeout:g}",
              file=sys.stderr)
        return 2
    project = getattr(args, "project", None)
    max_sessions = args.max_sessions
    checkpoint_dir = args.checkpoint_dir
    if args.oracle in SOLVER_BACKENDS:
        # one solver per server: its flow state is one trajectory
        if max_sessions not in (None, 1):
            print(f"error: --oracle {args.oracle} drives one flow solver: --max-sessions must be "
                  f"1, got {max_sessions}", file=sys.stderr)
            return 2
        max_sessions = 1
        if checkpoint_dir is None and project is not None:
            checkpoint_dir = project / "wire_checkpoints"
    elif max_sessions is None:
        max_sessions = 64
    if args.mpi_silence is not None and not args.mpi_silence > 0:
        print(f"error: --mpi-silence must be > 0 seconds, got {args.mpi_silence:g}",
              file=sys.stderr)
        return 2
    comm = None
    if args.oracle in SOLVER_BACKENDS and args.oracle not in SERIAL_SOLVER_BACKENDS:
        try:
            comm = communicator.world()  # None: one process (no mpiexec, -n 1, or no mpi4py)
        except RuntimeError as e:
            print(f"error: {_one_line(e)}", file=sys.stderr)
            return 2
    elif (launched_size := communicator.launched_size()) not in (None, 1):
        print(f"error: --oracle {args.oracle} is one process, but this is one of "
              f"{launched_size} MPI ranks: run it without mpiexec (only "
              f"{', '.join(b for b in SOLVER_BACKENDS if b not in SERIAL_SOLVER_BACKENDS)} "
              "runs on several ranks)", file=sys.stderr)
        return 2

    def make():
        return make_backend(args.oracle, project=project, comm=comm, **options)

    if comm is None:
        return _serve(args, make, token, checkpoint_dir, max_sessions)
    return _serve_ranks(args, comm, make, token, checkpoint_dir, max_sessions)


def _setup_error(e) -> str:
    if isinstance(e, (ValueError, OSError)):
        return _one_line(e)
    return f"{type(e).__name__}: {_one_line(e)}"  # fun3d: the module or a call is missing


def _server(args, factory, token, checkpoint_dir, max_sessions):
    return OracleServer(factory, name=args.oracle, host=args.host, port=args.port, token=token,
                        checkpoint_dir=checkpoint_dir, max_sessions=max_sessions,
                        idle_timeout=args.idle_timeout, handshake_timeout=args.handshake_timeout)


def _ready(args, server, checkpoint_dir, extra=""):
    host, port = server.address
    if checkpoint_dir is not None:
        print(f"sixdof-wire: checkpoints in {checkpoint_dir}", flush=True)
    print(f"sixdof-wire: listening on {host}:{port} backend={args.oracle}{extra}", flush=True)


def _serve(args, make, token, checkpoint_dir, max_sessions) -> int:
    """One process: this one serves."""
    try:
        make()  # fail before listening
        server = _server(args, make, token, checkpoint_dir, max_sessions)
    except (ValueError, OSError, ImportError, RuntimeError) as e:
        print(f"error: {_setup_error(e)}", file=sys.stderr)
        return 2
    _ready(args, server, checkpoint_dir)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


def _serve_ranks(args, comm, make, token, checkpoint_dir, max_sessions) -> int:
    """Under ``mpiexec -n N``: rank 0 serves, the others follow its broadcasts
    (``oracles/fun3d/mpi.py``)."""
    ranks = communicator.Ranks(comm)
    try:  # every rank checks its setup before rank 0 listens
        make()
        err = None
    except (ValueError, OSError, ImportError, RuntimeError) as e:
        err = _setup_error(e)
    failed = [(r, e) for r, e in enumerate(ranks.allgather(err)) if e is not None]
    if failed:
        if ranks.rank == 0:
            r, e = failed[0]
            print(f"error: {e} (MPI rank {r} of {ranks.size})", file=sys.stderr)
        return 2
    if ranks.rank != 0:
        return mpi.follow(ranks, make, silence_s=args.mpi_silence or mpi.SILENCE_S)
    lock = threading.Lock()
    heartbeat = mpi.Heartbeat(ranks, lock)
    try:
        try:
            server = _server(args, lambda: mpi.Collective(ranks, make, lock), token,
                             checkpoint_dir, max_sessions)
        except (ValueError, OSError, ImportError, RuntimeError) as e:
            print(f"error: {_setup_error(e)}", file=sys.stderr)
            return 2
        _ready(args, server, checkpoint_dir,
               f" mpi_ranks={ranks.size} (rank 0 serves; ranks 1-{ranks.size - 1} follow)")
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            pass
        return 0
    finally:
        heartbeat.stop()  # the followers exit


def main(argv=None) -> int:
    """``python -m oracles.wire.server``: parse the options and serve."""
    p = argparse.ArgumentParser(prog="python -m oracles.wire.server",
                                description="Serve an aerodynamic oracle over the wire protocol.")
    add_arguments(p)
    return run(p.parse_args(argv))


