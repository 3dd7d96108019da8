"""The wire protocol: length-prefixed JSON frames, one message type per verb (``docs/wire.md``).

A frame is a 4-byte big-endian unsigned length ``N`` followed by ``N`` bytes of UTF-8 JSON: one
object with a ``"type"`` member. ``N`` is at most :data:`MAX_FRAME_BYTES`. Floats are JSON
numbers (Python's ``repr`` round-trips every double exactly); a non-finite value is sent as
``null`` (JSON has no NaN). Nothing is ever unpickled or evaluated.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import time

__all__ = ["PROTOCOL", "VERSION", "MAX_FRAME_BYTES", "TYPES", "ProtocolError", "encode",
           "decode", "send", "recv", "floats", "floats_or_nan", "check", "is_number"]

PROTOCOL = "sixdof-wire"
VERSION = 1
MAX_FRAME_BYTES = 1 << 20  #: 1 MiB: a step message is ~1 kB; anything larger is hostile
TYPES = ("hello", "init", "step", "checkpoint", "restore", "bye", "error")
_HEADER = struct.Struct(">I")


class ProtocolError(Exception):
    """A frame or message that breaks the protocol (the peer's fault). ``code`` names the rule."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


def _finite_or_null(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_null(v) for v in obj]
    return obj


def encode(msg: dict) -> bytes:
    """One frame for ``msg`` (a dict with ``"type"``); non-finite floats become ``null``.

    Raises:
        ProtocolError: the message is not a dict with a known type, or too large.
    """
    if not isinstance(msg, dict) or msg.get("type") not in TYPES:
        raise ProtocolError("type", f"a message is a dict with type in {TYPES}")
    body = json.dumps(_finite_or_null(msg), allow_nan=False, separators=(",", ":")).encode()
    if len(body) > MAX_FRAME_BYTES:
        raise ProtocolError("size", f"message of {len(body)} bytes exceeds {MAX_FRAME_BYTES}")
    return _HEADER.pack(len(body)) + body


def _no_constants(name):
    raise ValueError(f"{name} is not JSON")


def decode(body: bytes) -> dict:
    """The message of one frame body.

    Raises:
        ProtocolError: not UTF-8 JSON, not an object, or an unknown ``type``.
    """
    try:
        msg = json.loads(body.decode("utf-8"), parse_constant=_no_constants)
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise ProtocolError("json", f"frame is not UTF-8 JSON: {str(e)[:120]}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("type", f"a message is a JSON object, got {type(msg).__name__}")
    if msg.get("type") not in TYPES:
        raise ProtocolError("type", f"unknown message type {str(msg.get('type'))[:40]!r}; "
                                    f"accepted: {', '.join(TYPES)}")
    return msg


def _recv_exact(sock: socket.socket, n: int, deadline: float | None) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise socket.timeout(f"frame incomplete after its deadline ({len(buf)}/{n} bytes)")
            sock.settimeout(left)
        chunk = sock.recv(min(n - len(buf), 1 << 16))
        if not chunk:
            raise ConnectionError(f"peer closed the connection ({len(buf)}/{n} bytes of a frame)")
        buf += chunk
    return bytes(buf)


def recv(sock: socket.socket, *, timeout: float | None, frame_timeout: float | None = None,
         max_bytes: int = MAX_FRAME_BYTES, deadline: float | None = None) -> dict:
    """Read one frame and decode it.

    Arguments:
        sock: a connected socket.
        timeout: seconds to wait for the first byte of the frame (``None``: forever).
        frame_timeout: seconds for the whole frame once it has started (slow writers).
        max_bytes: the size limit.
        deadline: a ``time.monotonic()`` time by which the whole frame must have arrived (the
            server's handshake deadline), besides ``timeout`` and ``frame_timeout``.

    Raises:
        socket.timeout: nothing (or not all of the frame) arrived in time.
        ConnectionError: the peer closed the connection.
        ProtocolError: an oversized length or a bad body.
    """
    if deadline is not None:
        left = deadline - time.monotonic()
        if left <= 0:
            raise socket.timeout("no frame before the deadline")
        timeout = left if timeout is None else min(timeout, left)
    sock.settimeout(timeout)
    first = sock.recv(1)
    if not first:
        raise ConnectionError("peer closed the connection")
    if frame_timeout is not None:
        ends = time.monotonic() + frame_timeout
        deadline = ends if deadline is None else min(deadline, ends)
    head = first + _recv_exact(sock, _HEADER.size - 1, deadline)
    (n,) = _HEADER.unpack(head)
    if n > max_bytes:
        raise ProtocolError("size", f"frame length {n} exceeds the limit of {max_bytes} bytes")
    return decode(_recv_exact(sock, n, deadline))


def send(sock: socket.socket, msg: dict, *, timeout: float | None = None) -> int:
    """Encode and send one message; returns the bytes sent."""
    data = encode(msg)
    sock.settimeout(timeout)
    sock.sendall(data)
    return len(data)


# ---------------------------------------------------------------------------------------------
# field checks (the receiving side validates every field it uses)


def is_number(v) -> bool:
    """Whether ``v`` is a JSON number that is a finite double (not a bool, not a string, not an
    integer like ``10**400`` that no double holds)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond the doubles
        return False


def check(msg: dict, key: str, kind, *, optional=False):
    """``msg[key]`` if it has the accepted kind, else :class:`ProtocolError` naming it.

    ``kind`` is ``int`` (not bool), ``float`` (a JSON number), ``str``, ``dict``, ``list`` or
    ``bool``.
    """
    if key not in msg:
        if optional:
            return None
        raise ProtocolError("field", f"{msg.get('type')} message lacks {key!r}")
    v = msg[key]
    ok = {
        int: isinstance(v, int) and not isinstance(v, bool),
        float: is_number(v),
        str: isinstance(v, str),
        dict: isinstance(v, dict),
        list: isinstance(v, list),
        bool: isinstance(v, bool),
    }[kind]
    if not ok:
        name = {float: "finite number"}.get(kind, kind.__name__)
        raise ProtocolError("field", f"{msg.get('type')}.{key} must be a {name}, got "
                                     f"{str(v)[:40]!r}")
    return float(v) if kind is float else v


def floats(v, n: int | None, what: str) -> list:
    """A list of ``n`` finite JSON numbers (or of any length for ``n=None``)."""
    if not isinstance(v, list) or (n is not None and len(v) != n) or not all(
            is_number(x) for x in v):
        raise ProtocolError("field", f"{what} must be a list of {n or 'some'} finite numbers")
    return [float(x) for x in v]


def floats_or_nan(v, n: int, what: str) -> list:
    """A list of ``n`` numbers where ``null`` stands for a non-finite value (replies)."""
    if not isinstance(v, list) or len(v) != n or not all(x is None or is_number(x) for x in v):
        raise ProtocolError("field", f"{what} must be a list of {n} numbers (or null)")
    return [math.nan if x is None else float(x) for x in v]
