"""The wire protocol and server without JAX (docs/wire.md): frames, handshake, token, step
semantics, checkpoints, and 10,000+ hostile frames while a well-behaved client keeps going.

Expected answers come from the backend object evaluated directly in the test (an independent
path: no socket, no server), and from the specification's rules.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import threading
import time

import numpy as np
import pytest

from oracles.lagging import LaggingOracle
from oracles.wire import protocol as P
from oracles.wire.client import WireClient, WireError
from oracles.wire.server import OracleServer
from tests.wire.helpers import FC, connect, raw_frame, read_reply, request, serve

HELLO = {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION}


def test_frames_round_trip_doubles_exactly_and_nan_as_null():
    xs = [0.1, 1 / 3, 2.0 ** -1074, 1.7976931348623157e308, -0.0, 6.02e23]
    msg = P.decode(P.encode({"type": "step", "C": xs + [math.nan, math.inf]})[4:])
    assert msg["C"][:6] == xs and msg["C"][6:] == [None, None]
    assert math.isnan(P.floats_or_nan(msg["C"], 8, "C")[6])
    with pytest.raises(P.ProtocolError, match="not UTF-8 JSON"):
        P.decode(b'{"type": "step", "C": NaN}')  # JSON has no NaN: refused, not evaluated
    with pytest.raises(P.ProtocolError, match="not UTF-8 JSON"):
        P.decode(b"\x80\x04\x95pickle")
    with pytest.raises(P.ProtocolError, match="unknown message type"):
        P.decode(b'{"type": "exec"}')
    with pytest.raises(P.ProtocolError, match="JSON object"):
        P.decode(b"[1, 2]")


def test_nonloopback_bind_without_token_is_refused():
    with pytest.raises(ValueError, match="not a loopback address.*token"):
        OracleServer(lambda: LaggingOracle(), host="0.0.0.0")


def test_handshake_version_and_token():
    server, _ = serve("anf", token="s3cret-token")
    try:
        for hello, code in [({**HELLO, "version": 2}, "version"),
                            ({**HELLO, "protocol": "other"}, "version"),
                            (HELLO, "auth"), ({**HELLO, "token": "s3cret-tokeN"}, "auth"),
                            ({**HELLO, "token": 12}, "auth")]:
            with connect(server) as s:
                s.sendall(raw_frame(hello))
                r = read_reply(s)
                assert r["type"] == "error" and r["code"] == code and r["fatal"], (hello, r)
                assert read_reply(s) is None  # and the connection is closed
        with pytest.raises(WireError, match="bad or missing token"):
            WireClient(server.address, token="wrong")
        c = WireClient(server.address, token="s3cret-token")
        assert c.hello["backend"] == "anf" and c.hello["stateless"] is True
        c.init()
        assert len(c.step(request(0), 0)["C"]) == 6
        c.close()
    finally:
        server.stop()


def test_stateful_step_semantics_advance_once():
    server, made = serve("lagging", tau_s=2e-3)
    direct = LaggingOracle(tau_s=2e-3)
    try:
        c = WireClient(server.address)
        c.init()
        for k in range(4):
            assert c.step(request(k), k)["C"] == direct.evaluate(request(k)).C.tolist()
        backend = made[0]
        assert backend.n_advances == 4
        for k in (3, 1, 0):  # repeats: cached, no advance
            r = c.step(request(k), k)
            assert r["cached"] is True
        assert backend.n_advances == 4
        with pytest.raises(WireError, match="step 6 out of order: expected step 4") as e:
            c.step(request(6), 6)
        assert e.value.code == "order" and e.value.step == 6
        with pytest.raises(WireError, match="repeated with another state"):
            c.step(request(2, fc=FC._replace(alpha=0.3)), 2)
        assert backend.n_advances == 4
        r = c.step(request(4), 4, jacobian=True)  # the next step still works, with J
        assert r["C"] == direct.evaluate(request(4)).C.tolist()
        np.testing.assert_allclose(r["J"], direct.jacobian(request(4)), rtol=1e-12)
        c.close()
    finally:
        server.stop()


def test_checkpoint_and_restore_resume_the_flow(tmp_path):
    server, made = serve("lagging", checkpoint_dir=tmp_path, tau_s=1e-3)
    try:
        c = WireClient(server.address)
        c.init()
        fcs = [FC._replace(alpha=0.01 * (1 + k % 3)) for k in range(8)]
        answers = [c.step(request(k, fc=fcs[k]), k)["C"] for k in range(8)]
        c2 = WireClient(server.address, run="run-1")  # a fresh session, as after a crash
        c2.init()
        for k in range(5):
            c2.step(request(k, fc=fcs[k]), k)
        assert c2.checkpoint("step4") == {"type": "checkpoint", "tag": "step4", "step": 4}
        with pytest.raises(WireError, match="checkpoint tag"):
            c2.checkpoint("../escape")
        c3 = WireClient(server.address, run="run-1")  # the same run key: its checkpoints
        c3.init()
        assert c3.restore("step4")["step"] == 4
        assert c3.step(request(4, fc=fcs[4]), 4)["cached"] is True
        resumed = [c3.step(request(k, fc=fcs[k]), k)["C"] for k in range(5, 8)]
        assert resumed == answers[5:]  # the restored flow continues bit for bit
        with pytest.raises(WireError, match="no checkpoint 'nothing'"):
            c3.restore("nothing")
        for cl in (c, c2, c3):
            cl.close()
    finally:
        server.stop()


def test_backend_errors_are_reported_and_the_session_goes_on():
    server, _ = serve("lagging", fail_at_step=2, fail_mode="raise")
    try:
        c = WireClient(server.address)
        c.init()
        c.step(request(0), 0)
        c.step(request(1), 1)
        with pytest.raises(WireError, match="backend failed at step 2: RuntimeError: .*injected"):
            c.step(request(2), 2)
        with pytest.raises(WireError, match="step 3 out of order: expected step 2"):
            c.step(request(3), 3)
        c.close()
    finally:
        server.stop()


# ---------------------------------------------------------------------------------------------
# hostile input


def _hostile_bodies(rng):
    """Well-framed but bad messages (the connection survives each)."""
    k = int(rng.integers(-5, 50))
    good = {"type": "step", "step": k, "t": 0.001 * k, "dt": 1e-3, "fc": list(FC)}
    choices = [
        lambda: bytes(rng.integers(0, 256, int(rng.integers(0, 64)), dtype=np.uint8)),
        lambda: b"[1, 2, 3]",
        lambda: b'"step"',
        lambda: b'{"type": "exec", "code": "import os"}',
        lambda: b'{"type": "step", "step": 1, "fc": [NaN]}',
        lambda: json.dumps({**good, "step": "one"}).encode(),
        lambda: json.dumps({**good, "step": True}).encode(),
        lambda: json.dumps({**good, "fc": list(FC)[:11]}).encode(),
        lambda: json.dumps({**good, "fc": ["x"] * 12}).encode(),
        lambda: json.dumps({**good, "t": None}).encode(),
        lambda: json.dumps({**good, "pose": {"R_OF": [[1, 2], [3]]}}).encode(),
        lambda: json.dumps({**good, "pose": {"big": list(range(1000))}}).encode(),
        lambda: json.dumps({**good, "pose": [1, 2]}).encode(),
        lambda: json.dumps(good).encode(),  # out of order for this session (or its first step)
        lambda: json.dumps({**good, "jacobian": "yes"}).encode(),
        lambda: json.dumps({"type": "checkpoint", "tag": "/etc/passwd"}).encode(),
        lambda: json.dumps({"type": "restore", "tag": 5}).encode(),
        lambda: json.dumps({"type": "error", "message": "from a client"}).encode(),
        lambda: json.dumps({"type": "init"}).encode(),  # twice
        lambda: b"[" * 5000 + b"]" * 5000,  # deep nesting
        lambda: json.dumps({"type": "hello"}).encode(),  # twice
    ]
    return choices[int(rng.integers(len(choices)))]()


def _fatal_opening(rng, token):
    """A connection opening that the server must end: returns (bytes, counts as frames)."""
    kind = int(rng.integers(6))
    if kind == 0:  # oversized length
        return struct.pack(">I", int(rng.integers(P.MAX_FRAME_BYTES + 1, 2**32))) + b"xx", 1
    if kind == 1:  # truncated frame, then close
        return struct.pack(">I", 500) + b'{"type": "hel', 1
    if kind == 2:
        return raw_frame({**HELLO, "version": int(rng.integers(2, 99)), "token": token}), 1
    if kind == 3:
        return raw_frame({**HELLO, "token": token[:-1] + "x"}), 1
    if kind == 4:  # a step before the handshake
        return raw_frame({"type": "step", "step": 0, "t": 0, "dt": 1e-3, "fc": list(FC)}), 1
    return bytes(rng.integers(0, 256, 3, dtype=np.uint8)), 1  # a torn header


@pytest.mark.slow
def test_fuzz_10000_hostile_frames_while_a_good_client_runs():
    token = "fuzz-token-123"
    server, made = serve("lagging", token=token, frame_timeout=0.5, idle_timeout=5.0, tau_s=2e-3)
    rng = np.random.default_rng(20261216)
    n_good = 300
    good_answers, good_error = [], []

    def good_client():
        try:
            c = WireClient(server.address, token=token)
            c.init()
            for k in range(n_good):
                good_answers.append(c.step(request(k), k)["C"])
                time.sleep(0.002)
            c.close()
        except Exception as e:  # noqa: BLE001 - reported by the main thread
            good_error.append(repr(e))

    def slow_writer():
        s = connect(server)
        frame = raw_frame(HELLO | {"token": token})
        try:
            for b in frame[:12]:  # a byte every 0.2 s: the frame deadline (0.5 s) passes
                s.sendall(bytes([b]))
                time.sleep(0.2)
        except OSError:
            pass
        r = read_reply(s, timeout=3.0)
        s.close()
        return r

    good = threading.Thread(target=good_client)
    good.start()
    slow = [None] * 4
    slow_threads = [threading.Thread(target=lambda i=i: slow.__setitem__(i, slow_writer()))
                    for i in range(4)]
    for th in slow_threads:
        th.start()
    counts = {"frames": 0, "error_replies": 0, "closed": 0, "connections": 0}
    t_end = time.monotonic() + 40.0  # a bound, not an expectation
    while counts["frames"] < 10_500 and time.monotonic() < t_end:
        counts["connections"] += 1
        with connect(server) as s:
            if rng.random() < 0.4:  # a connection that must be closed by the server
                data, n = _fatal_opening(rng, token)
                s.sendall(data)
                counts["frames"] += n
                if len(data) < 4 or data[4:5] == b'{' and b"hel" in data and len(data) < 30:
                    s.shutdown(socket.SHUT_WR)
                r = read_reply(s, timeout=3.0)
                if r is not None:
                    assert r["type"] == "error", r
                    counts["error_replies"] += 1
                    r = read_reply(s, timeout=3.0)
                assert r is None  # closed
                counts["closed"] += 1
                continue
            s.sendall(raw_frame({**HELLO, "token": token}))
            assert read_reply(s)["type"] == "hello"
            if rng.random() < 0.7:
                s.sendall(raw_frame({"type": "init", "first_step": int(rng.integers(0, 3))}))
                assert read_reply(s)["type"] == "init"
            for _ in range(int(rng.integers(20, 150))):
                s.sendall(raw_frame(_hostile_bodies(rng)))
                counts["frames"] += 1
                r = read_reply(s)
                assert r is not None and r["type"] in ("error", "step", "init", "hello"), r
                counts["error_replies"] += r["type"] == "error"
    good.join(60)
    for th in slow_threads:
        th.join(10)
    print(f"fuzz counts: {counts}; server stats {server.stats}")
    assert counts["frames"] >= 10_000
    assert not good_error, good_error
    # the well-behaved client's answers are those of the backend evaluated directly
    direct = LaggingOracle(tau_s=2e-3)
    assert good_answers == [direct.evaluate(request(k)).C.tolist() for k in range(n_good)]
    assert all(r is not None and r["code"] == "timeout" for r in slow), slow
    # the server still serves
    c = WireClient(server.address, token=token)
    c.init()
    assert c.step(request(0), 0)["C"] == good_answers[0]
    c.close()
    server.stop()
