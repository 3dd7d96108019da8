"""The server against an adversary (issue 23, items 3, 4, 6, 7, 8): checkpoints namespaced by
run, one advance per step when its Jacobian fails, a handshake that strangers cannot hold open,
numbers and tags checked to the letter, oracle status codes, the token file's permissions.

Expected flows come from the lagging backend evaluated directly in the test (no server); the
rules come from docs/wire.md.
"""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest

from oracles.interface import OracleReply
from oracles.lagging import LaggingOracle
from oracles.wire import protocol as P
from oracles.wire import serve_cli
from oracles.wire.client import WireClient, WireError
from oracles.wire.server import OracleServer
from tests.wire.helpers import FC, connect, raw_frame, read_reply, request, serve

HELLO = {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION}


class Raw:
    """A hand-driven connection: any member in any message (what a WireClient cannot send)."""

    def __init__(self, server, **hello):
        self.sock = connect(server)
        self.hello = self.call({**HELLO, **hello})

    def call(self, msg):
        self.sock.sendall(raw_frame(msg))
        return read_reply(self.sock)

    def step(self, k, fc=FC, **extra):
        return self.call({"type": "step", "step": k, "t": 1e-3 * k, "dt": 1e-3, "fc": list(fc),
                          **extra})

    def close(self):
        self.sock.close()


def _flow(fcs, tau_s):
    direct = LaggingOracle(tau_s=tau_s)
    return [direct.evaluate(request(k, fc=fc)).C.tolist() for k, fc in enumerate(fcs)]


# ---------------------------------------------------------------------------------------------
# item 3: checkpoints belong to a run


def test_a_second_run_cannot_overwrite_or_lend_its_checkpoint(tmp_path):
    tau = 1e-3
    server, _ = serve("lagging", checkpoint_dir=tmp_path, tau_s=tau)
    fa = [FC._replace(alpha=0.01)] * 4
    fb = [FC._replace(alpha=0.2)] * 4
    try:
        runs = {}
        for key, fcs in (("run-a", fa), ("run-b", fb)):
            r = Raw(server, run=key)
            assert r.call({"type": "init"})["type"] == "init"
            for k in range(3):
                assert r.step(k, fcs[k])["type"] == "step"
            ck = r.call({"type": "checkpoint", "tag": "step000000002"})
            assert ck["type"] == "checkpoint", ck
            runs[key] = r
        # run a resumes in a fresh session: its own flow continues, not run b's
        a2 = Raw(server, run="run-a")
        a2.call({"type": "init"})
        assert a2.call({"type": "restore", "tag": "step000000002"})["type"] == "restore"
        assert a2.step(3, fa[3])["C"] == _flow(fa, tau)[3]
        # a third run (and a session with no run key) is refused run a's tag, and told why
        for hello in ({"run": "run-c"}, {}):
            c = Raw(server, **hello)
            c.call({"type": "init"})
            r = c.call({"type": "restore", "tag": "step000000002"})
            assert r["type"] == "error" and r["code"] == "checkpoint", r
            assert "written by another run" in r["message"], r
            c.close()
        for r in (*runs.values(), a2):
            r.close()
    finally:
        server.stop()


def test_run_key_is_a_tag_and_the_client_sends_it(tmp_path):
    server, _ = serve("lagging", checkpoint_dir=tmp_path)
    try:
        bad = Raw(server, run="../other")
        assert bad.hello["type"] == "error" and bad.hello["code"] == "field", bad.hello
        c = WireClient(server.address, run="fp-0123abcd")
        c.init()
        c.step(request(0), 0)
        c.checkpoint("step0")
        assert (tmp_path / "fp-0123abcd" / "step0" / "wire.json").is_file()
        c.close()
    finally:
        server.stop()


# ---------------------------------------------------------------------------------------------
# item 4: a step advances a stateful backend once, whatever its Jacobian does


class _FlakyJacobian(LaggingOracle):
    """The lagging backend whose Jacobian raises the first time it is asked at step 1."""

    def __init__(self):
        super().__init__(tau_s=2e-3)
        self.j_calls = 0

    def jacobian(self, request):
        self.j_calls += 1
        if request.step == 1 and self.j_calls == 2:
            raise RuntimeError("jacobian solver diverged")
        return super().jacobian(request)


class _NoJacobian:
    """A stateful backend without a Jacobian (the lagging flow, its jacobian hidden)."""

    stateless = False

    def __init__(self):
        self.inner = LaggingOracle(tau_s=2e-3)

    def evaluate(self, request):
        return self.inner.evaluate(request)


def _server_of(cls, **kw):
    made = []

    def factory():
        made.append(cls())
        return made[-1]

    server = OracleServer(factory, name="test", log=lambda *a: None, **kw).start()
    made.clear()
    return server, made


def test_a_failed_jacobian_does_not_advance_the_flow_twice():
    server, made = _server_of(_FlakyJacobian)
    direct = LaggingOracle(tau_s=2e-3)
    try:
        c = WireClient(server.address)
        c.init()
        c.step(request(0), 0, jacobian=True)
        with pytest.raises(WireError, match="jacobian solver diverged"):
            c.step(request(1), 1, jacobian=True)
        r = c.step(request(1), 1, jacobian=True)  # the retry: the recorded answer, J again
        assert made[0].n_advances == 2
        want = [direct.evaluate(request(k)).C.tolist() for k in range(2)]
        assert r["C"] == want[1] and r["cached"] is True
        np.testing.assert_allclose(r["J"], direct.jacobian(request(1)), rtol=1e-12)
        assert c.step(request(2), 2)["C"] == direct.evaluate(request(2)).C.tolist()
        c.close()
    finally:
        server.stop()


def test_a_jacobian_the_backend_lacks_is_refused_before_the_advance():
    server, made = _server_of(_NoJacobian)
    try:
        c = WireClient(server.address)
        c.init()
        with pytest.raises(WireError, match="no jacobian") as e:
            c.step(request(0), 0, jacobian=True)
        assert e.value.code == "jacobian"
        assert made[0].inner.n_advances == 0
        c.step(request(0), 0)
        assert made[0].inner.n_advances == 1
        c.close()
    finally:
        server.stop()


# ---------------------------------------------------------------------------------------------
# item 6: strangers cannot fill the server


def test_a_frame_before_hello_other_than_hello_is_fatal():
    server, _ = serve("anf")
    try:
        for body in (b"[1, 2]", b"\xff\xfe", b'{"type": "exec"}', b'{"type": "bye"}'):
            with connect(server) as s:
                s.sendall(raw_frame(body))
                r = read_reply(s)
                assert r["type"] == "error" and r["fatal"] is True, (body, r)
                assert read_reply(s) is None, body  # closed
    finally:
        server.stop()


def test_a_silent_connection_is_closed_at_the_handshake_deadline():
    server = OracleServer(LaggingOracle, handshake_timeout=0.5, log=lambda *a: None).start()
    try:
        with connect(server) as s:
            t0 = time.monotonic()
            r = read_reply(s, timeout=5.0)
            assert r["type"] == "error" and r["code"] == "timeout" and r["fatal"], r
            assert read_reply(s) is None
            assert time.monotonic() - t0 < 3.0
    finally:
        server.stop()


def test_a_token_holder_gets_through_a_flood_of_strangers():
    token = "flood-token-0123"
    server = OracleServer(lambda: LaggingOracle(tau_s=2e-3), token=token,
                          log=lambda *a: None).start()
    stop = threading.Event()
    silent = []

    def junk():  # a junk frame every 0.1 s, reconnecting whenever the server hangs up
        while not stop.is_set():
            try:
                with connect(server) as s:
                    while not stop.is_set():
                        s.sendall(raw_frame(b'{"type": "step"}'))
                        time.sleep(0.1)
            except OSError:
                time.sleep(0.01)

    threads = [threading.Thread(target=junk, daemon=True) for _ in range(8)]
    try:
        for _ in range(100):
            silent.append(connect(server))
        for th in threads:
            th.start()
        time.sleep(0.5)
        c = WireClient(server.address, token=token, connect_timeout=5.0)
        c.init()
        assert c.step(request(0), 0)["C"] == LaggingOracle(tau_s=2e-3).evaluate(
            request(0)).C.tolist()
        c.close()
    finally:
        stop.set()
        for s in silent:
            s.close()
        for th in threads:
            th.join(5.0)
        server.stop()


# ---------------------------------------------------------------------------------------------
# item 7: numbers, tags and status to the letter


def test_numbers_too_large_for_a_double_and_strings_get_an_error_naming_the_field(tmp_path):
    server, _ = serve("lagging", checkpoint_dir=tmp_path)
    try:
        r = Raw(server)
        r.call({"type": "init"})
        big = 10 ** 400
        cases = [({"t": big}, "step.t"), ({"dt": -big}, "step.dt"),
                 ({"fc": [big] + list(FC)[1:]}, "step.fc"),
                 ({"pose": {"r_g_O": [0, big, 0]}}, "step.pose.r_g_O"),
                 ({"pose": {"r_g_O": ["1.5", 0, 0]}}, "step.pose.r_g_O"),
                 ({"pose": {"R_OF": [[1, 0, 0], [0, 1, 0], [0, 0, "1"]]}}, "step.pose.R_OF"),
                 ({"pose": {"r_g_O": [True, 0, 0]}}, "step.pose.r_g_O")]
        for extra, field in cases:
            msg = {"type": "step", "step": 0, "t": 0.0, "dt": 1e-3, "fc": list(FC), **extra}
            reply = r.call(msg)
            assert reply is not None, extra  # an answer, not a dropped connection
            assert reply["type"] == "error" and reply["code"] == "field", (extra, reply)
            assert field in reply["message"] and not reply["fatal"], (extra, reply)
        assert r.step(0)["type"] == "step"  # the connection goes on
        assert r.call({"type": "init", "first_step": big})["type"] == "error"
        r.close()
    finally:
        server.stop()


def test_checkpoint_tags_are_matched_whole_and_at_most_64_characters(tmp_path):
    server, _ = serve("lagging", checkpoint_dir=tmp_path)
    try:
        r = Raw(server, run="tags")
        r.call({"type": "init"})
        r.step(0)
        for tag in ("abc\n", "a" * 65, "a" * 64 + "\n", ".hidden", "-x", "", "a/b"):
            reply = r.call({"type": "checkpoint", "tag": tag})
            assert reply["type"] == "error" and reply["code"] == "field", (tag, reply)
        assert r.call({"type": "checkpoint", "tag": "a" * 64})["type"] == "checkpoint"
        assert sorted(p.name for p in (tmp_path / "tags").iterdir()) == ["a" * 64]
        r.close()
    finally:
        server.stop()


class _Status:
    """A stateless backend answering a fixed status."""

    stateless = True
    status = 7

    def evaluate(self, request):
        return OracleReply(C=np.zeros(6), status=self.status)


def test_a_backend_status_outside_0_1_2_is_an_error_not_a_step():
    server, _ = _server_of(_Status)
    try:
        c = WireClient(server.address)
        c.init()
        with pytest.raises(WireError, match="status 7") as e:
            c.step(request(0), 0)
        assert e.value.code == "backend"
        c.close()
    finally:
        server.stop()


def _fake_server(status):
    """A one-connection server that shakes hands and answers every step with ``status``."""
    ls = socket.create_server(("127.0.0.1", 0))
    ls.settimeout(10.0)

    def run():
        conn, _ = ls.accept()
        with conn:
            for _ in range(3):
                msg = P.recv(conn, timeout=10.0)
                if msg["type"] == "hello":
                    out = {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION,
                           "stateless": True, "jacobian": False, "checkpoint": False}
                elif msg["type"] == "init":
                    out = {"type": "init", "first_step": 0, "info": {}}
                else:
                    out = {"type": "step", "step": msg["step"], "C": [0.0] * 6,
                           "status": status, "diagnostics": {}}
                P.send(conn, out)
        ls.close()

    threading.Thread(target=run, daemon=True).start()
    return ls.getsockname()


@pytest.mark.parametrize("status", [3, -1, 1.0])
def test_remote_oracle_refuses_a_status_outside_0_1_2(status):
    from sixdof_jax.aero.remote import RemoteOracle

    o = RemoteOracle(_fake_server(status), timeout=10.0)
    with pytest.raises(ValueError, match=f"status {status!r}"):
        o.evaluate(request(0))
    o.client._close()


@pytest.mark.parametrize("status", [3, -1, 0.5])
def test_the_bridge_refuses_a_status_outside_0_1_2(status):
    from sixdof_jax.aero.host import _reply_vector

    with pytest.raises(ValueError, match="status"):
        _reply_vector(OracleReply(C=np.zeros(6), status=status))
    assert _reply_vector(OracleReply(C=np.zeros(6), status=1))[6] == 1.0


# ---------------------------------------------------------------------------------------------
# item 8: a token file others can read is refused on a public bind


class _NoServer(Exception):
    pass


def _no_bind(*a, **kw):
    raise _NoServer("the server would start here")


@pytest.mark.parametrize("mode", [0o644, 0o620, 0o604])
def test_an_open_token_file_is_refused_on_a_public_bind(tmp_path, monkeypatch, capsys, mode):
    token = tmp_path / "token"
    token.write_text("a-long-shared-secret\n")
    os.chmod(token, mode)
    monkeypatch.setattr(serve_cli, "OracleServer", _no_bind)  # nothing ever binds here
    rc = serve_cli.main(["--oracle", "anf", "--host", "0.0.0.0", "--token-file", str(token)])
    err = capsys.readouterr().err
    assert rc == 2 and f"{mode:o}" in err and "--allow-open-token-file" in err, err
    # told otherwise, or on loopback, or with a private file, it gets as far as binding
    for argv, m in ((["--host", "0.0.0.0", "--allow-open-token-file"], mode),
                    (["--host", "127.0.0.1"], mode), (["--host", "0.0.0.0"], 0o600)):
        os.chmod(token, m)
        with pytest.raises(_NoServer):
            serve_cli.main(["--oracle", "anf", "--token-file", str(token), *argv])


def test_remote_oracle_binds_its_run_and_keeps_it_across_sessions(tmp_path):
    from sixdof_jax.aero.remote import RemoteOracle

    server, made = serve("lagging", checkpoint_dir=tmp_path, tau_s=1e-3)
    try:
        o = RemoteOracle(server.address, timeout=10.0)
        o.bind_run("fp-1")  # a new session with the key, before any step
        for k in range(3):
            o.evaluate(request(k))
        o.checkpoint("step2")
        o.close()
        assert (tmp_path / "fp-1" / "step2").is_dir()
        again = RemoteOracle(server.address, timeout=10.0, run_key="fp-1")
        assert again.restore("step2")["step"] == 2
        assert again.evaluate(request(3)).C.tolist() == _flow([FC] * 4, 1e-3)[3]
        again.close()
        other = RemoteOracle(server.address, timeout=10.0, run_key="fp-2")
        with pytest.raises(WireError, match="written by another run .'fp-1'."):
            other.restore("step2")
        other.close()
    finally:
        server.stop()
