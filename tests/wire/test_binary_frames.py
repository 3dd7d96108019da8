"""Binary step frames (docs/wire.md, "Binary step frames"): the fixed little-endian records of
a step without a pose and of its reply carry exactly the doubles the JSON frames carry; a
server offers them in its ``hello`` and answers a binary step in kind; JSON clients are
unaffected; malformed binary frames get an ``error`` and the connection goes on.

Expected values: the records are unpacked here with ``struct`` from the layout the document
states (an independent reading), and answers are compared with the same server's JSON answers
and with the backend object evaluated directly.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from oracles.lagging import LaggingOracle
from oracles.surrogate_oracle import SurrogateOracle
from oracles.wire import protocol as P
from oracles.wire.client import WireClient
from oracles.wire.server import OracleServer
from tests.wire.helpers import FC, connect, raw_frame, read_reply, request, serve

HELLO = {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION}
ODD = [0.1, 1 / 3, 2.0 ** -1074, 1.7976931348623157e308, -0.0, 6.02e23, -2.5e-300, 7.0,
       1e16 + 2, math.pi, -math.e, 123456789.123456789]


def _read_frame(sock):
    head = b""
    while len(head) < 4:
        head += sock.recv(4 - len(head))
    n = struct.unpack(">I", head)[0]
    body = b""
    while len(body) < n:
        body += sock.recv(n - len(body))
    return body


def test_step_record_is_the_documented_layout_and_round_trips_every_double():
    frame = P.encode_step_binary(2 ** 53 - 1, ODD[0], ODD[2], ODD, jacobian=True)
    (n,) = struct.unpack(">I", frame[:4])
    body = frame[4:]
    assert n == len(body) == 2 + 8 + 8 + 8 + 12 * 8 + 1
    assert body[:2] == b"\x00q"
    step, t, dt = struct.unpack_from("<qdd", body, 2)
    fc = struct.unpack_from("<12d", body, 26)
    assert (step, t, dt, list(fc), body[-1]) == (2 ** 53 - 1, ODD[0], ODD[2], ODD, 1)
    msg = P.decode(body)
    assert isinstance(msg, P.Binary)
    assert msg == {"type": "step", "step": 2 ** 53 - 1, "t": ODD[0], "dt": ODD[2], "fc": ODD,
                   "jacobian": True}
    assert math.copysign(1.0, msg["fc"][4]) == -1.0  # -0.0 stays negative


def test_reply_record_carries_nan_and_the_jacobian_row_major():
    J = np.arange(72.0).reshape(6, 12) / 7.0
    C = [0.55, math.nan, -0.0, math.inf, 1e-310, -3.25]
    frame = P.encode_reply_binary({"type": "step", "step": -4, "C": C, "status": 2,
                                   "diagnostics": {}, "cached": True, "J": J.tolist()})
    body = frame[4:]
    assert body[:2] == b"\x00r" and len(body) == 2 + 8 + 48 + 1 + 1 + 72 * 8
    step, *c = struct.unpack_from("<q6d", body, 2)
    status, flags = struct.unpack_from("<bB", body, 58)
    assert step == -4 and status == 2 and flags == 3
    assert np.array_equal(np.array(c), np.array(C), equal_nan=True)
    assert np.array_equal(np.array(struct.unpack_from("<72d", body, 60)).reshape(6, 12), J)
    msg = P.decode(body)
    assert msg["cached"] is True and msg["status"] == 2 and np.array_equal(msg["J"], J)
    assert np.array_equal(msg["C"], C, equal_nan=True)
    # what a binary reply cannot carry goes as JSON
    assert P.encode_reply_binary({"type": "step", "step": 1, "C": [0.0] * 6, "status": 0,
                                  "diagnostics": {"residual": 1e-9}}) is None
    assert P.encode_reply_binary({"type": "init", "backend": "anf"}) is None


@pytest.mark.parametrize("body, words", [
    (b"\x00", "binary frame of 1 bytes"),
    (b"\x00q" + bytes(20), "a binary step is 123 bytes"),
    (b"\x00x" + bytes(121), "tag"),
    (b"\x00q" + bytes(120) + b"\x04", "flags 0x4"),
    (b"\x00r" + bytes(56) + b"\x00\x02", "do not match its length"),
])
def test_malformed_binary_bodies_are_refused_by_name(body, words):
    with pytest.raises(P.ProtocolError, match=words):
        P.decode(body)


def test_served_binary_and_json_answers_are_the_same_doubles():
    server, _ = serve("anf")
    try:
        cj = WireClient(server.address, binary=False)
        cb = WireClient(server.address)
        assert server.backend_info and cb.hello["binary"] == P.BINARY
        assert cb.binary and not cj.binary
        cj.init(), cb.init()
        rng = np.random.default_rng(7)
        direct = SurrogateOracle("anf")
        for k in range(40):
            fc = type(FC)(*(np.asarray(FC) * (1 + 0.3 * rng.standard_normal(12))).tolist())
            req = request(k, fc=fc)
            a, b = cj.step(req, k), cb.step(req, k)
            want = direct.evaluate(req)
            assert a["C"] == b["C"] == np.asarray(want.C).tolist(), k
            assert a["status"] == b["status"] == want.status
        cj.close(), cb.close()
    finally:
        server.stop()


def test_stateful_backend_binary_steps_jacobian_cache_and_diagnostics():
    server, made = serve("lagging")
    try:
        c = WireClient(server.address)
        c.init()
        assert c.binary
        ref = LaggingOracle()
        for k in range(3):
            r = c.step(request(k), k, jacobian=True)
            want = ref.evaluate(request(k))
            assert r["C"] == np.asarray(want.C).tolist()
            assert np.array_equal(r["J"], ref.jacobian(request(k)))
            assert r["diagnostics"] == want.diagnostics  # diagnostics: the reply came as JSON
        again = c.step(request(2), 2)
        assert again["cached"] is True and again["C"] == r["C"]
        assert made[0].n_advances == 3
        c.close()
    finally:
        server.stop()


def test_raw_binary_step_on_a_json_session_and_errors_keep_the_connection():
    server, _ = serve("anf")
    try:
        s = connect(server)
        s.sendall(raw_frame(HELLO))
        hello = read_reply(s)
        assert hello["type"] == "hello" and hello["binary"] == P.BINARY
        s.sendall(raw_frame({"type": "init"}))
        assert read_reply(s)["type"] == "init"
        s.sendall(P.encode_step_binary(5, 0.005, 1e-3, list(FC)))
        body = _read_frame(s)
        assert body[:2] == b"\x00r"
        step, *C = struct.unpack_from("<q6d", body, 2)
        want = SurrogateOracle("anf").evaluate(request(5))
        assert step == 5 and C == np.asarray(want.C).tolist()
        # a JSON step on the same connection is answered in JSON, with the same doubles
        s.sendall(raw_frame({"type": "step", "step": 5, "t": 0.005, "dt": 1e-3,
                             "fc": list(FC)}))
        assert read_reply(s)["C"] == C
        # malformed or refused binary frames: an error each, and the connection goes on
        for bad, code in [(b"\x00q" + bytes(5), "binary"),
                          (P.encode_step_binary(6, math.nan, 1e-3, list(FC))[4:], "field"),
                          (P.encode_step_binary(6, 0.0, 1e-3, list(FC), True)[4:], "jacobian")]:
            s.sendall(raw_frame(bad))
            r = read_reply(s)
            assert r["type"] == "error" and r["code"] == code and not r["fatal"], (code, r)
        s.sendall(raw_frame({"type": "bye"}))
        assert read_reply(s)["type"] == "bye"
        s.close()
    finally:
        server.stop()


def test_binary_frame_before_hello_ends_the_connection():
    server, _ = serve("anf")
    try:
        s = connect(server)
        s.sendall(P.encode_step_binary(0, 0.0, 1e-3, list(FC)))
        r = read_reply(s)
        assert r["type"] == "error" and r["code"] == "order" and r["fatal"]
        assert read_reply(s) is None
    finally:
        server.stop()


def test_a_server_that_offers_no_binary_frames_gets_json(monkeypatch):
    """A server of before the binary frames (its hello has no ``binary``): the client's steps
    go as JSON, and the answers are the same."""
    hello = OracleServer._hello

    def old_hello(self, msg, state):
        reply = hello(self, msg, state)
        reply.pop("binary")
        return reply

    monkeypatch.setattr(OracleServer, "_hello", old_hello)
    sent = []
    real_encode = P.encode_step_binary
    monkeypatch.setattr(P, "encode_step_binary", lambda *a, **k: sent.append(a) or real_encode(
        *a, **k))
    server, _ = serve("anf")
    try:
        c = WireClient(server.address)
        c.init()
        assert not c.binary
        assert c.step(request(1), 1)["C"] == np.asarray(
            SurrogateOracle("anf").evaluate(request(1)).C).tolist()
        assert sent == []
        c.close()
    finally:
        server.stop()
