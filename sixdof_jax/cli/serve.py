"""``sixdof serve --oracle anf|siad|lagging|fun3d|openfoam [--project DIR]``: serve an oracle.

The same server as ``python -m oracles.wire.server`` (which needs no JAX): loopback by
default, a token required for any other address (docs/wire.md).
"""

from __future__ import annotations


def add_parser(sub) -> None:
    from oracles.wire.serve_cli import add_arguments

    s = sub.add_parser("serve", help="serve an aerodynamic oracle over a socket",
                       description="Serve an oracle backend over the wire protocol "
                                   "(docs/wire.md); prints 'sixdof-wire: listening on HOST:PORT'.")
    add_arguments(s)


def main(args) -> int:
    from oracles.wire.serve_cli import run

    return run(args)
