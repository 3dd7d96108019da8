"""The oracle server: serves a backend over the wire protocol (``docs/wire.md``).

``python -m oracles.wire.server --oracle anf|siad|lagging|fun3d [--project DIR] [--host H]
[--port P] [--token-file F]``
(also ``sixdof serve``; the options: :mod:`oracles.wire.serve_cli`, which this package's
``__main__`` runs). numpy + standard library only, so it runs in a flow solver's Python.

* Binds to loopback by default; a non-loopback bind needs a token, checked in the handshake with
  ``hmac.compare_digest``.
* A connection has ``handshake_timeout`` seconds to shake hands, and any frame before its
  ``hello`` other than a good ``hello`` ends it; connections still shaking hands are not counted
  against ``max_connections`` but kept to ``max_handshakes`` (the oldest dropped when a new one
  comes), so strangers cannot crowd out a client that holds the token.
* One thread per connection, each with an idle timeout and a per-frame deadline; every fault of
  a connection is confined to it (an error reply, or that connection closed).
* One session per connection, each with its own backend object from the factory (at most
  ``max_sessions`` at once: 1 for a flow solver that is one process).
* Step semantics for a stateful backend: step k is computed once; a repeat of an answered step
  gets the cached answer; any other k is an error, never a second advance (:mod:`.steps`).
* Checkpoints are kept per run (:mod:`.store`); the request's fields are checked in
  :mod:`.fields`.
"""

from __future__ import annotations

import hmac
import ipaddress
import socket
import sys
import threading
import time
import uuid
from collections import OrderedDict

from .. import protocol as P
from ..faults import InjectRawReply
from . import fields
from .steps import Session, jsonable
from .store import CheckpointStore

__all__ = ["OracleServer", "is_loopback"]

_MAX_ERRORS_PER_CONNECTION = 1000


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` resolves to is a loopback address."""
    try:
        infos = socket.getaddrinfo(host, None)
    except socket.gaierror:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


class _Fatal(Exception):
    """End this connection after replying with an error."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


class OracleServer:
    """Serve a backend over TCP.

    Arguments:
        factory: ``factory() -> backend``, called once per session (docs/wire.md, "Backend").
        name: the backend's name, reported in the handshake.
        host, port: where to listen (port 0: any free port, see :attr:`address`).
        token: the shared secret clients must present, or ``None`` (loopback only).
        checkpoint_dir: where ``checkpoint`` writes, one directory per run (``None``:
            checkpoints refused).
        max_connections: concurrent connections past their handshake; more are told "busy".
        max_handshakes: concurrent connections still shaking hands; when a new one comes and
            this many wait, the oldest is dropped.
        max_sessions: concurrent sessions (initialized connections).
        handshake_timeout: seconds a new connection has to complete its ``hello``.
        idle_timeout: seconds a connection may wait between frames (after its ``hello``).
        frame_timeout: seconds a started frame has to arrive in full.
        log: a ``print``-like function for the server log (default: stderr).

    Raises:
        ValueError: a non-loopback ``host`` without a token.
    """

    def __init__(self, factory, *, name="backend", host="127.0.0.1", port=0, token=None,
                 checkpoint_dir=None, max_connections=64, max_handshakes=64, max_sessions=64,
                 handshake_timeout=5.0, idle_timeout=300.0, frame_timeout=10.0,
                 cache_size=1 << 16, log=None):
        if not is_loopback(host) and not token:
            raise ValueError(f"refusing to listen on {host!r} (not a loopback address) without a "
                             "token: give --token-file, or bind to 127.0.0.1")
        if not handshake_timeout > 0:
            raise ValueError(f"handshake_timeout must be > 0 seconds, got {handshake_timeout!r}")
        self.factory, self.name, self.token = factory, name, token
        self.store = CheckpointStore(checkpoint_dir)
        self.checkpoint_dir = self.store.root
        self.max_connections, self.max_sessions = max_connections, max_sessions
        self.max_handshakes = max_handshakes
        self.handshake_timeout = handshake_timeout
        self.idle_timeout, self.frame_timeout = idle_timeout, frame_timeout
        self.cache_size = cache_size
        self._log = log or (lambda *a: print(*a, file=sys.stderr, flush=True))
        self._lock = threading.Lock()
        self._n_conn = self._n_sessions = 0  # past the handshake; sessions
        self._pending: OrderedDict[int, socket.socket] = OrderedDict()  # shaking hands
        #: counters: connections, error replies, backend evaluations ("steps"), step requests
        #: (cached answers included), connections closed for a fatal fault, connections dropped
        #: while shaking hands to make room for a newer one
        self.stats = {"connections": 0, "errors": 0, "steps": 0, "step_requests": 0,
                      "closed_fatal": 0, "dropped_handshakes": 0}
        self._stop = threading.Event()
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(fam, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self._sock.listen(128)
        self._sock.settimeout(0.2)
        self.address = self._sock.getsockname()[:2]
        self._thread = None
        self.backend_info = self._probe()

    def _probe(self):
        b = self.factory()
        info = {"stateless": bool(getattr(b, "stateless", False)),
                "jacobian": callable(getattr(b, "jacobian", None)),
                "checkpoint": self.store.can(b)}
        close = getattr(b, "close", None)
        if callable(close):
            close()
        return info

    # -- lifecycle ------------------------------------------------------------------------------

    def serve_forever(self) -> None:
        """Accept connections until :meth:`stop` (each served in its own thread)."""
        cid = 0
        while not self._stop.is_set():
            try:
                conn, peer = self._sock.accept()
            except (socket.timeout, TimeoutError):
                continue
            except OSError:
                if self._stop.is_set():
                    break
                continue
            cid += 1
            with self._lock:
                self.stats["connections"] += 1
                dropped = None
                if len(self._pending) >= self.max_handshakes:
                    _, dropped = self._pending.popitem(last=False)
                    self.stats["dropped_handshakes"] += 1
                self._pending[cid] = conn
            if dropped is not None:
                try:  # its thread sees the end of the stream and ends
                    dropped.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
            threading.Thread(target=self._serve_connection, args=(conn, peer, cid),
                             daemon=True).start()
        self._sock.close()

    def start(self) -> "OracleServer":
        """Serve in a background thread (tests, notebooks); returns ``self``."""
        self._thread = threading.Thread(target=self.serve_forever, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop accepting; open connections end at their next timeout or frame."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)

    # -- one connection -------------------------------------------------------------------------

    def _serve_connection(self, conn: socket.socket, peer, cid: int) -> None:
        state = {"hello": False, "session": None, "errors": 0, "run": None, "cid": cid}
        shake_until = time.monotonic() + self.handshake_timeout
        try:
            while not self._stop.is_set():
                try:
                    msg = P.recv(conn, timeout=self.idle_timeout, frame_timeout=self.frame_timeout,
                                 deadline=None if state["hello"] else shake_until)
                except P.ProtocolError as e:
                    # an oversized length cannot be resynchronized; before hello, nothing but
                    # a good hello is taken
                    if e.code == "size" or not state["hello"]:
                        raise _Fatal(e.code, str(e)) from None
                    if self._error(conn, state, e.code, str(e)):
                        break
                    continue
                try:
                    reply = self._handle(msg, state)
                except P.ProtocolError as e:
                    if self._error(conn, state, e.code, str(e), step=msg.get("step")):
                        break
                    continue
                except InjectRawReply as e:
                    conn.sendall(e.data)
                    break
                # a binary step is answered in a binary frame where the reply fits one
                P.send(conn, reply, timeout=self.frame_timeout, binary=isinstance(msg, P.Binary))
                if reply["type"] == "bye":
                    break
        except _Fatal as e:
            with self._lock:
                self.stats["closed_fatal"] += 1
            self._error(conn, state, e.code, str(e), fatal=True)
        except (socket.timeout, TimeoutError):
            what = ("connection idle or frame incomplete past its deadline" if state["hello"] else
                    f"no hello within the handshake deadline ({self.handshake_timeout:g} s)")
            self._error(conn, state, "timeout", f"{what}; closing", fatal=True)
        except (ConnectionError, OSError):
            pass
        except Exception as e:  # noqa: BLE001 - a server bug stays in this connection
            self._log(f"sixdof-wire: connection {peer}: internal error {type(e).__name__}: {e}")
        finally:
            s = state["session"]
            if s is not None:
                s.close(self._log)
            with self._lock:
                if self._pending.pop(cid, None) is None and state["hello"]:
                    self._n_conn -= 1
                if s is not None:
                    self._n_sessions -= 1
            try:
                conn.close()
            except OSError:
                pass

    def _error(self, conn, state, code, message, *, fatal=False, step=None) -> bool:
        """Send an error reply; True when the connection must close."""
        with self._lock:
            self.stats["errors"] += 1
        state["errors"] += 1
        if state["errors"] > _MAX_ERRORS_PER_CONNECTION:
            fatal = True
            message = f"{message} (too many errors on this connection)"
        msg = {"type": "error", "code": code, "message": message[:500], "fatal": fatal}
        if isinstance(step, int) and not isinstance(step, bool) and \
                -fields.MAX_STEP < step < fields.MAX_STEP:
            msg["step"] = step
        try:
            P.send(conn, msg, timeout=1.0)
        except (OSError, P.ProtocolError):
            pass
        return fatal

    # -- verbs ----------------------------------------------------------------------------------

    def _handle(self, msg: dict, state: dict):
        kind = msg["type"]
        if not state["hello"]:
            if kind != "hello":
                raise _Fatal("order", f"{kind} before hello: the handshake comes first")
            return self._hello(msg, state)
        if kind == "bye":
            return {"type": "bye"}
        if kind == "hello":
            raise P.ProtocolError("order", "hello twice")
        if kind == "init":
            return self._init(msg, state)
        s = state["session"]
        if s is None:
            raise P.ProtocolError("order", f"{kind} before init")
        if kind == "step":
            req = fields.step_request(msg)
            want_J = P.check(msg, "jacobian", bool, optional=True) or False
            with self._lock:
                self.stats["step_requests"] += 1
            return s.step(req, want_J)
        if kind == "checkpoint":
            tag = fields.tag(msg)
            return {"type": "checkpoint", "tag": tag, "step": self.store.write(s, tag)}
        if kind == "restore":
            tag = fields.tag(msg)
            return {"type": "restore", "tag": tag, "step": self.store.read(s, tag)}
        raise P.ProtocolError("type", f"a client does not send {kind!r} messages")

    def _hello(self, msg, state):
        proto, version = msg.get("protocol"), msg.get("version")
        if proto != P.PROTOCOL or version != P.VERSION or isinstance(version, bool):
            raise _Fatal("version", f"this server speaks {P.PROTOCOL} version {P.VERSION}; got "
                                    f"{str(proto)[:40]!r} version {str(version)[:20]!r}")
        if self.token is not None:
            given = msg.get("token")
            if not isinstance(given, str) or not hmac.compare_digest(
                    given.encode("utf-8", "replace"), self.token.encode()):
                raise _Fatal("auth", "bad or missing token")
        try:
            run = fields.run_key(msg)
        except P.ProtocolError as e:
            raise _Fatal(e.code, str(e)) from None
        with self._lock:
            if self._n_conn >= self.max_connections:
                raise _Fatal("busy", f"too many connections (limit {self.max_connections})")
            if self._pending.pop(state["cid"], None) is None:  # dropped meanwhile
                raise ConnectionError("dropped while shaking hands")
            self._n_conn += 1
            state["hello"] = True
        state["run"] = run
        return {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION,
                "backend": self.name, "max_frame_bytes": P.MAX_FRAME_BYTES, "binary": P.BINARY,
                **self.backend_info}

    def _init(self, msg, state):
        if state["session"] is not None:
            raise P.ProtocolError("order", "init twice on one connection")
        config = P.check(msg, "config", dict, optional=True) or {}
        first = fields.first_step(msg)
        with self._lock:
            if self._n_sessions >= self.max_sessions:
                raise _Fatal("busy", f"the backend serves at most {self.max_sessions} session(s) "
                                     "at a time" + (" (one flow solver per server) and it is busy"
                                                    if self.max_sessions == 1 else ""))
            self._n_sessions += 1
        try:
            backend = self.factory()
            init = getattr(backend, "init", None)
            info = init(config) if callable(init) else {}
        except Exception as e:  # noqa: BLE001
            with self._lock:
                self._n_sessions -= 1
            raise _Fatal("backend", f"backend init failed: {type(e).__name__}: {e}") from None

        def counted():
            with self._lock:
                self.stats["steps"] += 1

        run = state["run"] or f"session-{uuid.uuid4().hex[:16]}"
        state["session"] = Session(backend, first, self.cache_size, run, counted)
        return {"type": "init", "backend": self.name, "first_step": first, "run": run,
                "info": jsonable(info or {})}
