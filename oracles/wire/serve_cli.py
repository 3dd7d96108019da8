"""The server's command line, shared by ``python -m oracles.wire.server`` and ``sixdof serve``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .server import OracleServer

__all__ = ["add_arguments", "run", "main"]


# ---------------------------------------------------------------------------------------------
# command line


def _value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The server's options (shared with ``sixdof serve``)."""
    from .backends import BACKENDS

    p.add_argument("--oracle", required=True, choices=BACKENDS, help="the backend to serve")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=0, help="port (default 0: any free port)")
    p.add_argument("--token-file", type=Path, help="file holding the shared token")
    p.add_argument("--checkpoint-dir", type=Path, help="directory for checkpoints")
    p.add_argument("--project", type=Path, metavar="DIR",
                   help="the flow solver's project directory (--oracle fun3d: required; "
                        "checkpoints default to DIR/wire_checkpoints)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a backend option (VALUE parsed as JSON if it can be), repeatable")
    p.add_argument("--max-sessions", type=int, default=None,
                   help="concurrent sessions (default 64; a flow solver: 1, the only value)")
    p.add_argument("--idle-timeout", type=float, default=300.0)


def _one_line(e) -> str:
    return " ".join(str(e).split())


def run(args) -> int:
    """Serve until interrupted; prints ``sixdof-wire: listening on HOST:PORT`` when ready."""
    from .backends import make_backend

    options = {}
    for item in args.set:
        key, sep, val = item.partition("=")
        if not sep or not key:
            print(f"error: --set takes KEY=VALUE, got {item!r}", file=sys.stderr)
            return 2
        options[key] = _value(val)
    token = None
    if args.token_file is not None:
        try:
            token = args.token_file.read_text().strip()
        except OSError as e:
            print(f"error: cannot read --token-file: {e}", file=sys.stderr)
            return 2
        if not token:
            print("error: the token file is empty", file=sys.stderr)
            return 2
    from .backends import SOLVER_BACKENDS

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
    try:
        make_backend(args.oracle, project=project, **options)  # fail before listening
        server = OracleServer(lambda: make_backend(args.oracle, project=project, **options),
                              name=args.oracle, host=args.host, port=args.port, token=token,
                              checkpoint_dir=checkpoint_dir, max_sessions=max_sessions,
                              idle_timeout=args.idle_timeout)
    except (ValueError, OSError) as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except (ImportError, RuntimeError) as e:  # fun3d: the module is missing or lacks a call
        print(f"error: {type(e).__name__}: {_one_line(e)}", file=sys.stderr)
        return 2
    host, port = server.address
    if checkpoint_dir is not None:
        print(f"sixdof-wire: checkpoints in {checkpoint_dir}", flush=True)
    print(f"sixdof-wire: listening on {host}:{port} backend={args.oracle}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


def main(argv=None) -> int:
    """``python -m oracles.wire.server``: parse the options and serve."""
    p = argparse.ArgumentParser(prog="python -m oracles.wire.server",
                                description="Serve an aerodynamic oracle over the wire protocol.")
    add_arguments(p)
    return run(p.parse_args(argv))


