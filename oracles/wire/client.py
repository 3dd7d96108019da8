"""The propagator's side of the wire protocol: one connection, one session (``docs/wire.md``)."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

from . import protocol as P

__all__ = ["WireClient", "WireError", "ServerGone", "parse_address"]


class WireError(RuntimeError):
    """The server answered with an ``error`` message (``code``, ``step`` as sent)."""

    def __init__(self, code, message, step=None):
        super().__init__(message)
        self.code, self.step = code, step


class ServerGone(RuntimeError):
    """The connection failed: the server closed it, timed out or sent something unreadable."""


def parse_address(address) -> tuple[str, int]:
    """``"tcp://HOST:PORT"``, ``"HOST:PORT"`` or ``(host, port)`` -> ``(host, port)``.

    Raises:
        ValueError: anything else.
    """
    if isinstance(address, (tuple, list)) and len(address) == 2:
        return str(address[0]), int(address[1])
    text = str(address)
    if text.startswith("tcp://"):
        text = text[len("tcp://"):]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"oracle address {address!r}: expected tcp://HOST:PORT")
    return host.strip("[]"), int(port)


class WireClient:
    """A connection to an oracle server, handshake done.

    Arguments:
        address: ``tcp://HOST:PORT`` (or ``(host, port)``).
        token: the server's token, if it has one.
        timeout: seconds to wait for each reply (a step of a slow solver needs more).
        connect_timeout: seconds to connect and shake hands.
        run: the run key sent in ``hello``: the server keeps this session's checkpoints under
            it, and a later session restores them only with the same key (``None``: the
            server's id of this session, so no other session can restore them).
        binary: send each step without a pose as a binary frame when the server's ``hello``
            offers them (``"binary": 1``, docs/wire.md "Binary step frames"); ``False``: JSON
            only. The answers are the same doubles either way.

    Attributes:
        hello: the server's handshake reply (backend name, ``stateless``, ``jacobian``, ...).
        binary: whether steps without a pose go as binary frames (asked and offered).
        t_encode, t_socket: accumulated seconds spent encoding/decoding and on the socket.

    Raises:
        ServerGone: no server, or the handshake failed; WireError: the server refused us.
    """

    def __init__(self, address, *, token=None, timeout=60.0, connect_timeout=10.0, run=None,
                 binary=True):
        self.host, self.port = parse_address(address)
        self.url = f"tcp://{self.host}:{self.port}"
        self.timeout = timeout
        self.t_encode = self.t_socket = 0.0
        # one request/reply exchange at a time: XLA may run host callbacks (an evaluation and
        # a Jacobian) on several threads at once, and interleaved frames would desynchronize
        # the length-prefixed stream
        self._lock = threading.RLock()
        try:
            self.sock = socket.create_connection((self.host, self.port), timeout=connect_timeout)
        except OSError as e:
            raise ServerGone(f"cannot connect to the oracle server {self.url}: {e}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        hello = {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION}
        if token is not None:
            hello["token"] = token
        if run is not None:
            hello["run"] = str(run)
        self.hello = self.call(hello, timeout=connect_timeout)
        offered = self.hello.get("binary")
        self.binary = bool(binary) and type(offered) is int and offered == P.BINARY

    def call(self, msg: dict, *, timeout=None, what=None) -> dict:
        """Send ``msg`` and return the reply of the same type (thread-safe: one exchange at a
        time on the connection).

        Raises:
            WireError: an ``error`` reply; ServerGone: the connection failed or timed out.
        """
        with self._lock:
            return self._call(msg, timeout=timeout, what=what)

    def _call(self, msg: dict, *, timeout=None, what=None, data=None) -> dict:
        """One exchange: ``msg`` (or its frame ``data``, already encoded) and the reply."""
        timeout = self.timeout if timeout is None else timeout
        what = what or msg["type"]
        t0 = time.perf_counter()
        if data is None:
            data = P.encode(msg)
        t1 = time.perf_counter()
        try:
            self.sock.settimeout(timeout)
            self.sock.sendall(data)
            head = self._recv_exact(4, timeout)
            n = int.from_bytes(head, "big")
            if n > P.MAX_FRAME_BYTES:
                raise P.ProtocolError("size", f"reply frame length {n} exceeds the limit")
            body = self._recv_exact(n, timeout)
        except (socket.timeout, TimeoutError):
            self._close()
            raise ServerGone(f"the oracle server {self.url} did not answer {what} within "
                             f"{timeout:g} s (timeout)") from None
        except (OSError, P.ProtocolError) as e:
            self._close()
            raise ServerGone(f"connection to the oracle server {self.url} lost during {what}: "
                             f"{e}") from None
        t2 = time.perf_counter()
        try:
            reply = P.decode(body)
        except P.ProtocolError as e:
            self._close()
            raise ServerGone(f"the oracle server {self.url} sent an unreadable reply to {what}: "
                             f"{e}") from None
        self.t_encode += (t1 - t0) + (time.perf_counter() - t2)
        self.t_socket += t2 - t1
        if reply["type"] == "error":
            raise WireError(reply.get("code"), f"the oracle server refused {what}: "
                                               f"{reply.get('message')}", reply.get("step"))
        if reply["type"] != msg["type"]:
            self._close()
            raise ServerGone(f"the oracle server {self.url} answered {what} with a "
                             f"{reply['type']!r} message")
        return reply

    def _recv_exact(self, n, timeout):
        deadline = time.monotonic() + timeout
        buf = bytearray()
        while len(buf) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise socket.timeout()
            self.sock.settimeout(left)
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("the server closed the connection")
            buf += chunk
        return bytes(buf)

    def init(self, config=None, first_step=0) -> dict:
        """Open the session (``init``)."""
        return self.call({"type": "init", "config": config or {}, "first_step": int(first_step)})

    def step(self, request, step: int, *, jacobian=False) -> dict:
        """Ask step ``step`` for an :class:`~oracles.interface.OracleRequest`; the reply dict
        with ``C`` (NaN where the server sent null) and, if asked, ``J``."""
        msg = {"type": "step", "step": int(step), "t": float(request.t),
               "dt": float(request.dt), "fc": [float(v) for v in request.fc]}
        data = None
        if request.pose:
            msg["pose"] = {k: np.asarray(v, dtype=float).tolist() for k, v in request.pose.items()}
        elif self.binary:
            t0 = time.perf_counter()
            data = P.encode_step_binary(msg["step"], msg["t"], msg["dt"], msg["fc"], jacobian)
            self.t_encode += time.perf_counter() - t0
        if jacobian:
            msg["jacobian"] = True
        with self._lock:
            reply = self._call(msg, what=f"step {step}", data=data)
        try:
            if isinstance(reply, P.Binary):  # already doubles (NaN where non-finite)
                if len(reply["C"]) != 6:
                    raise P.ProtocolError("field", "step.C must hold 6 numbers")
            else:
                reply["C"] = P.floats_or_nan(reply.get("C"), 6, "step.C")
            if reply.get("step") != step:
                raise P.ProtocolError("field", f"reply for step {reply.get('step')!r}")
            if jacobian:
                J = np.asarray(reply.get("J"), dtype=float)
                if J.shape != (6, 12):
                    raise P.ProtocolError("field", f"J of shape {J.shape}")
                reply["J"] = J
        except (P.ProtocolError, TypeError, ValueError) as e:
            raise ServerGone(f"the oracle server {self.url} sent a malformed reply to step "
                             f"{step}: {e}") from None
        return reply

    def checkpoint(self, tag: str) -> dict:
        """Ask the server to checkpoint its backend under ``tag``."""
        return self.call({"type": "checkpoint", "tag": tag})

    def restore(self, tag: str) -> dict:
        """Ask the server to restore its backend from checkpoint ``tag``."""
        return self.call({"type": "restore", "tag": tag})

    def close(self) -> None:
        """Say bye (best effort) and close."""
        if self.sock is None:
            return
        try:
            self.call({"type": "bye"}, timeout=2.0)
        except (WireError, ServerGone):
            pass
        self._close()

    def _close(self):
        if self.sock is not None:
            try:
                self.sock.close()
            except OSError:
                pass
            self.sock = None
