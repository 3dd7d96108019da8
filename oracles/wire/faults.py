"""Fault injection for the socket tests: what a backend raises to make the server misbehave.

Below both the server (which catches it) and the test backends (which raise it), so neither
imports the other.
"""

from __future__ import annotations

__all__ = ["InjectRawReply"]


class InjectRawReply(Exception):
    """Raised by a fault-injection backend: the server sends ``data`` raw instead of a reply."""

    def __init__(self, data: bytes):
        super().__init__("raw reply")
        self.data = bytes(data)
