"""Shared pieces of the wire tests: servers started here on 127.0.0.1, raw frames."""

from __future__ import annotations

import json
import socket
import struct

from oracles.interface import FlightCondition, OracleRequest
from oracles.wire.backends import make_backend
from oracles.wire.server import OracleServer

FC = FlightCondition(2.0, 0.01, 0.002, 0.0102, 2.8e5, 1.225, 340.3, 680.6, 1.4e6, 0.0, 0.001, 0.0)


def request(k, dt=1e-3, fc=FC):
    return OracleRequest(t=k * dt, step=k, dt=dt, fc=fc)


def serve(name="lagging", *, token=None, checkpoint_dir=None, frame_timeout=10.0,
          idle_timeout=900.0, **options):
    """An in-process server (a thread) and the list of backends it made."""
    made = []

    def factory():
        b = make_backend(name, **options)
        made.append(b)
        return b

    server = OracleServer(factory, name=name, token=token, checkpoint_dir=checkpoint_dir,
                          frame_timeout=frame_timeout, idle_timeout=idle_timeout,
                          log=lambda *a: None).start()
    made.clear()  # the handshake probe's instance
    return server, made


def raw_frame(obj) -> bytes:
    body = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
    return struct.pack(">I", len(body)) + body


def read_reply(sock, timeout=5.0):
    """One reply frame as a dict, or None when the server closed (or reset) the connection."""
    try:
        return _read_reply(sock, timeout)
    except ConnectionResetError:
        return None


def _read_reply(sock, timeout):
    sock.settimeout(timeout)
    head = b""
    while len(head) < 4:
        chunk = sock.recv(4 - len(head))
        if not chunk:
            return None
        head += chunk
    n = struct.unpack(">I", head)[0]
    body = b""
    while len(body) < n:
        chunk = sock.recv(n - len(body))
        if not chunk:
            return None
        body += chunk
    return json.loads(body)


def connect(server):
    s = socket.create_connection(tuple(server.address), timeout=5.0)
    return s
