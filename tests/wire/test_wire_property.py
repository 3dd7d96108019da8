"""A property test of the wire validator and the server (hypothesis): random frames (JSON
values, mutated good messages, random bytes, truncated frames, oversized lengths), before and
after the handshake, never crash the server and never get an answer other than ``error``
unless they are valid.

"Valid" is decided by :func:`_valid`, an independent reading of docs/wire.md written here (not
the server's code). The backend is the stateless ``anf`` surrogate without checkpoints, so every
valid ``step`` is answered and nothing depends on the order of the examples.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import sys

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oracles.wire import protocol as P
from tests.wire.helpers import FC, connect, raw_frame, read_reply, serve

HELLO = {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION}
GOOD_STEP = {"type": "step", "step": 3, "t": 0.003, "dt": 1e-3, "fc": list(FC),
             "pose": {"R_OF": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "r_g_O": [0.0, 0.0, 0.0]}}


def _num(x) -> bool:
    if type(x) is float:
        return math.isfinite(x)
    return type(x) is int and abs(x) <= sys.float_info.max  # a double holds it (bool: not int)


def _shape(v):
    """The shape of a rectangular nested list of numbers, else None."""
    if not isinstance(v, list):
        return () if _num(v) else None
    shapes = {_shape(x) for x in v}
    if len(shapes) > 1 or None in shapes:
        return None
    return (len(v),) + (shapes.pop() if shapes else ())


def _valid(msg, stage: str) -> bool:
    """Whether docs/wire.md says ``msg`` gets a non-error answer at ``stage`` (``"new"``: no
    hello yet; ``"open"``: hello and init done, on a stateless backend without J or
    checkpoints)."""
    if not isinstance(msg, dict):
        return False
    kind = msg.get("type")
    if stage == "new":
        run = msg.get("run")
        return kind == "hello" and msg.get("protocol") == P.PROTOCOL and \
            type(msg.get("version")) is int and msg["version"] == P.VERSION and \
            (run is None or isinstance(run, str) and 1 <= len(run) <= 64 and
             all(c.isascii() and (c.isalnum() or c in "_.-") for c in run) and run[0] not in ".-")
    if kind == "bye":
        return True
    if kind != "step":  # hello and init twice, checkpoints (none here), error, unknown types
        return False
    if type(msg.get("step")) is not int or abs(msg["step"]) >= 2 ** 53:
        return False
    if not (_num(msg.get("t")) and _num(msg.get("dt"))):
        return False
    fc = msg.get("fc")
    if not (isinstance(fc, list) and len(fc) == 12 and all(_num(x) for x in fc)):
        return False
    if msg.get("jacobian", False) is not False:  # absent or false: anf has no Jacobian
        return False
    pose = msg.get("pose")
    if pose is None:
        return True
    if not isinstance(pose, dict) or len(pose) > 32:
        return False
    for v in pose.values():
        shape = _shape(v)
        if shape is None or math.prod(shape) > 1024:
            return False
    return True


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10 ** 400, 10 ** 400)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=5),
    max_leaves=20)
keys = st.sampled_from(["type", "step", "t", "dt", "fc", "pose", "jacobian", "tag", "run",
                        "protocol", "version", "config", "first_step", "token"])
types = st.sampled_from(list(P.TYPES) + ["exec", "", "STEP"])


@st.composite
def messages(draw):
    """A good message with some members replaced, removed or added at random."""
    base = dict(draw(st.sampled_from([GOOD_STEP, HELLO, {"type": "bye"}, {"type": "init"},
                                      {"type": "checkpoint", "tag": "a"}])))
    for _ in range(draw(st.integers(0, 3))):
        key = draw(keys)
        action = draw(st.integers(0, 3))
        if action == 0:
            base.pop(key, None)
        elif action == 1 and key == "type":
            base[key] = draw(types)
        elif action == 1 and key == "pose":
            base[key] = draw(st.dictionaries(st.text(max_size=6), json_values, max_size=3))
        else:
            base[key] = draw(json_values)
    return base


def _body(msg) -> bytes:
    return json.dumps(msg).encode()


frames = st.one_of(
    messages().map(lambda m: ("msg", m)),
    json_values.map(lambda v: ("msg", v)),
    st.binary(max_size=64).map(lambda b: ("bytes", b)),
    st.tuples(messages(), st.integers(1, 40)).map(lambda mt: ("truncated", mt)),
    st.integers(P.MAX_FRAME_BYTES + 1, 2 ** 32 - 1).map(lambda n: ("oversized", n)),
)


def _send(sock, frame):
    """Send one frame; returns the message it carries (``None``: no valid message)."""
    kind, x = frame
    if kind == "msg":
        sock.sendall(raw_frame(_body(x)))
        return x
    if kind == "bytes":
        sock.sendall(raw_frame(x))
        try:
            return json.loads(x.decode("utf-8"), parse_constant=lambda c: None)
        except (UnicodeDecodeError, ValueError, RecursionError):
            return None
    if kind == "truncated":
        body = _body(x[0])
        sock.sendall(struct.pack(">I", len(body) + x[1]) + body)  # promises more than it sends
    else:
        sock.sendall(struct.pack(">I", x) + b"{}")
    try:
        sock.shutdown(socket.SHUT_WR)
    except OSError:  # the server has already closed (an oversized length is fatal at once)
        pass
    return None


def test_random_frames_never_crash_the_server_nor_pass_unless_valid():
    logged = []
    server, _ = serve("anf", frame_timeout=2.0)
    server._log = logged.append
    seen = {"answered": 0, "errors": 0}

    @settings(max_examples=250, deadline=5000, database=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(frame=frames, opened=st.booleans())
    def check(frame, opened):
        with connect(server) as s:
            if opened:
                s.sendall(raw_frame(HELLO) + raw_frame({"type": "init"}))
                assert read_reply(s)["type"] == "hello"
                assert read_reply(s)["type"] == "init"
            msg = _send(s, frame)
            r = read_reply(s, timeout=5.0)
            if r is None:  # closed without a word: only for a frame that never arrived whole
                assert frame[0] == "truncated", frame
                return
            if r["type"] == "error":
                seen["errors"] += 1
                # before hello every refusal is fatal: the connection is closed after it
                if not opened:
                    assert r["fatal"] is True and read_reply(s) is None, (frame, r)
                return
            seen["answered"] += 1
            assert msg is not None and _valid(msg, "open" if opened else "new"), (frame, r)
            assert r["type"] == msg["type"], (frame, r)

    try:
        check()
        # the server still serves, and no frame reached a server bug (an internal error)
        with connect(server) as s:
            s.sendall(raw_frame(HELLO) + raw_frame({"type": "init"}) + raw_frame(GOOD_STEP))
            assert [read_reply(s)["type"] for _ in range(3)] == ["hello", "init", "step"]
        assert not [m for m in logged if "internal error" in str(m)], logged
        assert seen["answered"] > 0 and seen["errors"] > 0, seen  # both sides were reached
    finally:
        server.stop()
