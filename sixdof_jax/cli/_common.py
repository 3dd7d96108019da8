"""What the subcommands share."""

from __future__ import annotations

import sys


def err(msg: str) -> None:
    """Print ``sixdof: error: msg`` to stderr (no traceback: the message says what to fix)."""
    print(f"sixdof: error: {msg}", file=sys.stderr)
