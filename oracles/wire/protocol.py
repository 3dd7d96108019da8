"""The wire protocol: length-prefixed JSON frames, one message type per verb (``docs/wire.md``).

A frame is a 4-byte big-endian unsigned length ``N`` followed by ``N`` bytes of UTF-8 JSON: one
object with a ``"type"`` member. ``N`` is at most :data:`MAX_FRAME_BYTES`. Floats are JSON
numbers (Python's ``repr`` round-trips every double exactly); a non-finite value is sent as
``null`` (JSON has no NaN). Nothing is ever unpickled or evaluated.

Binary step frames (format :data:`BINARY`, offered by a server's ``hello``): a ``step`` without
a pose, and its reply, as fixed little-endian records of doubles whose body starts with a zero
byte (never the start of JSON): :func:`encode_step_binary`, :func:`encode_reply_binary`;
:func:`decode` reads both kinds of body. JSON stays the protocol's form for everything else.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import time

__all__ = ["PROTOCOL", "VERSION", "BINARY", "MAX_FRAME_BYTES", "TYPES", "ProtocolError",
           "Binary", "encode", "encode_step_binary", "encode_reply_binary", "decode", "send",
           "recv", "floats", "floats_or_nan", "check", "is_number"]

PROTOCOL = "sixdof-wire"
VERSION = 1
#: the binary step frames' format, as a server's ``hello`` offers it (``"binary": 1``)
BINARY = 1
MAX_FRAME_BYTES = 1 << 20  #: 1 MiB: a step message is ~1 kB; anything larger is hostile
TYPES = ("hello", "init", "step", "checkpoint", "restore", "bye", "error")
_HEADER = struct.Struct(">I")
_N_FC = 12
#: binary step request: b"\0q", step (int64), t, dt, fc (12 doubles), flags (bit 0: jacobian)
_BIN_STEP = struct.Struct("<2sqdd12dB")
#: binary step reply: b"\0r", step, C (6 doubles, NaN allowed), status (int8), flags (bit 0:
#: cached, bit 1: J follows as 72 doubles, row-major 6 x 12)
_BIN_REPLY = struct.Struct("<2sq6dbB")
_BIN_J = struct.Struct("<72d")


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


class Binary(dict):
    """A message that arrived in a binary frame (a dict like the JSON one): the server answers
    it in a binary frame too, where the reply has one."""


def encode_step_binary(step: int, t: float, dt: float, fc, jacobian: bool = False) -> bytes:
    """One binary ``step`` frame (no pose). Non-finite values are sent as they are: the server
    refuses them as it refuses them in JSON (``field``).

    Raises:
        ProtocolError: ``step`` is not an int64 or ``fc`` has not 12 values.
    """
    try:
        body = _BIN_STEP.pack(b"\0q", step, t, dt, *fc, 1 if jacobian else 0)
    except struct.error as e:
        raise ProtocolError("field", f"a binary step holds an int64 step, t, dt and 12 fc "
                                     f"values: {e}") from None
    return _HEADER.pack(len(body)) + body


def encode_reply_binary(msg: dict) -> bytes | None:
    """The binary frame of a ``step`` reply, or ``None`` when it has what a binary reply does
    not carry (diagnostics, any other member): then it goes as JSON."""
    if msg.get("type") != "step" or msg.get("diagnostics") or \
            not set(msg) <= {"type", "step", "C", "status", "diagnostics", "cached", "J"}:
        return None
    C, J = msg.get("C"), msg.get("J")
    try:
        flags = (1 if msg.get("cached") else 0) | (2 if J is not None else 0)
        body = _BIN_REPLY.pack(b"\0r", msg["step"], *C, msg["status"], flags)
        if J is not None:
            body += _BIN_J.pack(*(x for row in J for x in row))
    except (struct.error, TypeError, KeyError):
        return None
    return _HEADER.pack(len(body)) + body


def _decode_binary(body: bytes) -> Binary:
    tag = body[:2]
    if tag == b"\0q" and len(body) == _BIN_STEP.size:
        _, step, t, dt, *rest = _BIN_STEP.unpack(body)
        flags = rest.pop()
        if flags & ~1:
            raise ProtocolError("field", f"binary step flags {flags:#x}: only bit 0 (jacobian)")
        return Binary(type="step", step=step, t=t, dt=dt, fc=rest, jacobian=bool(flags & 1))
    if tag == b"\0r" and len(body) in (_BIN_REPLY.size, _BIN_REPLY.size + _BIN_J.size):
        _, step, *C, status, flags = _BIN_REPLY.unpack_from(body)
        msg = Binary(type="step", step=step, C=C, status=status, cached=bool(flags & 1),
                     diagnostics={})
        if (flags & 2) != (len(body) > _BIN_REPLY.size) * 2 or flags & ~3:
            raise ProtocolError("binary", f"binary reply flags {flags:#x} do not match its "
                                          f"length {len(body)}")
        if flags & 2:
            J = _BIN_J.unpack_from(body, _BIN_REPLY.size)
            msg["J"] = [list(J[i * _N_FC:(i + 1) * _N_FC]) for i in range(6)]
        return msg
    raise ProtocolError("binary", f"binary frame of {len(body)} bytes with tag {tag!r}: a binary "
                                  f"step is {_BIN_STEP.size} bytes tagged b'\\0q', a reply "
                                  f"{_BIN_REPLY.size} (or {_BIN_REPLY.size + _BIN_J.size} with "
                                  f"J) tagged b'\\0r'")


def _no_constants(name):
    raise ValueError(f"{name} is not JSON")


def decode(body: bytes) -> dict:
    """The message of one frame body (JSON, or a binary step frame: a :class:`Binary`).

    Raises:
        ProtocolError: not UTF-8 JSON, not an object, or an unknown ``type``; a malformed
            binary frame (code ``binary``).
    """
    if body[:1] == b"\0":
        return _decode_binary(body)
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


def send(sock: socket.socket, msg: dict, *, timeout: float | None = None,
         binary: bool = False) -> int:
    """Encode and send one message (``binary``: as a binary reply where it can be one); returns
    the bytes sent."""
    data = (encode_reply_binary(msg) if binary else None) or encode(msg)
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
