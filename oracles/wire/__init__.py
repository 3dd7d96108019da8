"""The oracle over a socket (numpy + standard library only): protocol, server, client.

* :mod:`oracles.wire.protocol` — frames and messages (the specification is ``docs/wire.md``);
* :mod:`oracles.wire.server` — :class:`~oracles.wire.server.OracleServer`, serving any backend
  (``python -m oracles.wire.server --oracle anf|siad|lagging``);
* :mod:`oracles.wire.client` — :class:`~oracles.wire.client.WireClient`, the propagator's side;
* :mod:`oracles.wire.backends` — the backend interface and the served test backends;
* :mod:`oracles.wire.serve_cli` — the server's command line (also ``sixdof serve``);
* :mod:`oracles.wire.faults` — what a test backend raises to make the server misbehave.
"""

from .protocol import MAX_FRAME_BYTES, PROTOCOL, VERSION, ProtocolError

__all__ = ["PROTOCOL", "VERSION", "MAX_FRAME_BYTES", "ProtocolError"]
