"""The oracle server: serves a backend over the wire protocol (``docs/wire.md``).

``python -m oracles.wire.server --oracle anf|siad|lagging|fun3d [--project DIR] [--host H]
[--port P] [--token-file F]``
(also ``sixdof serve``; the options: :mod:`oracles.wire.serve_cli`, which this package's
``__main__`` runs). numpy + standard library only, so it runs in a flow solver's Python.

* Binds to loopback by default; a non-loopback bind needs a token, checked in the handshake with
  ``hmac.compare_digest``.
* One thread per connection, each with an idle timeout and a per-frame deadline; every fault of
  a connection is confined to it (an error reply, or that connection closed).
* One session per connection, each with its own backend object from the factory (at most
  ``max_sessions`` at once: 1 for a flow solver that is one process).
* Step semantics for a stateful backend: step k is computed once; a repeat of an answered step
  gets the cached answer; any other k is an error, never a second advance.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import math
import os
import re
import shutil
import socket
import sys
import threading
import uuid
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ...interface import FLIGHT_CONDITION_FIELDS, FlightCondition, OracleReply, OracleRequest
from .. import protocol as P
from ..faults import InjectRawReply

__all__ = ["OracleServer", "is_loopback"]

_TAG = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")
# a coupled step sends ~20 pose arrays; the largest is sub_T_nd (k, 4, 4): 1024 numbers fit
# k <= 64 substeps per step and keep a step frame under ~0.5 MiB
_MAX_POSE_KEYS, _MAX_POSE_SIZE = 32, 1024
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


def _jsonable(obj, depth=0):
    if depth > 4:
        return str(obj)[:200]
    if isinstance(obj, dict):
        return {str(k)[:64]: _jsonable(v, depth + 1) for k, v in list(obj.items())[:64]}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v, depth + 1) for v in list(obj)[:256]]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist(), depth)
    return str(obj)[:200]


class _Session:
    """One client's backend and its step bookkeeping."""

    def __init__(self, backend, first_step: int, cache_size: int):
        self.backend = backend
        self.stateless = bool(getattr(backend, "stateless", False))
        self.first = first_step
        self.last = None  # the last answered step (stateful)
        self.cache: OrderedDict[int, dict] = OrderedDict()
        self.cache_size = cache_size


class OracleServer:
    """Serve a backend over TCP.

    Arguments:
        factory: ``factory() -> backend``, called once per session (docs/wire.md, "Backend").
        name: the backend's name, reported in the handshake.
        host, port: where to listen (port 0: any free port, see :attr:`address`).
        token: the shared secret clients must present, or ``None`` (loopback only).
        checkpoint_dir: where ``checkpoint`` writes (``None``: checkpoints refused).
        max_connections: concurrent connections; more are told "busy" and closed.
        max_sessions: concurrent sessions (initialized connections).
        idle_timeout: seconds a connection may wait between frames.
        frame_timeout: seconds a started frame has to arrive in full.
        log: a ``print``-like function for the server log (default: stderr).

    Raises:
        ValueError: a non-loopback ``host`` without a token.
    """

    def __init__(self, factory, *, name="backend", host="127.0.0.1", port=0, token=None,
                 checkpoint_dir=None, max_connections=64, max_sessions=64, idle_timeout=300.0,
                 frame_timeout=10.0, cache_size=1 << 16, log=None):
        if not is_loopback(host) and not token:
            raise ValueError(f"refusing to listen on {host!r} (not a loopback address) without a "
                             "token: give --token-file, or bind to 127.0.0.1")
        self.factory, self.name, self.token = factory, name, token
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.max_connections, self.max_sessions = max_connections, max_sessions
        self.idle_timeout, self.frame_timeout = idle_timeout, frame_timeout
        self.cache_size = cache_size
        self._log = log or (lambda *a: print(*a, file=sys.stderr, flush=True))
        self._lock = threading.Lock()
        self._n_conn = self._n_sessions = 0
        #: counters: connections, error replies, backend evaluations ("steps"), step requests
        #: (cached answers included), connections closed for a fatal fault
        self.stats = {"connections": 0, "errors": 0, "steps": 0, "step_requests": 0,
                      "closed_fatal": 0}
        self._stop = threading.Event()
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(fam, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self._sock.listen(64)
        self._sock.settimeout(0.2)
        self.address = self._sock.getsockname()[:2]
        self._thread = None
        self.backend_info = self._probe()

    def _probe(self):
        b = self.factory()
        info = {"stateless": bool(getattr(b, "stateless", False)),
                "jacobian": callable(getattr(b, "jacobian", None)),
                "checkpoint": callable(getattr(b, "checkpoint", None))
                and callable(getattr(b, "restore", None)) and self.checkpoint_dir is not None}
        close = getattr(b, "close", None)
        if callable(close):
            close()
        return info

    # -- lifecycle ------------------------------------------------------------------------------

    def serve_forever(self) -> None:
        """Accept connections until :meth:`stop` (each served in its own thread)."""
        while not self._stop.is_set():
            try:
                conn, peer = self._sock.accept()
            except (socket.timeout, TimeoutError):
                continue
            except OSError:
                if self._stop.is_set():
                    break
                continue
            with self._lock:
                busy = self._n_conn >= self.max_connections
                if not busy:
                    self._n_conn += 1
                    self.stats["connections"] += 1
            if busy:
                self._reject(conn, "busy", f"too many connections (limit {self.max_connections})")
                continue
            threading.Thread(target=self._serve_connection, args=(conn, peer), daemon=True).start()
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

    def _reject(self, conn, code, message):
        try:
            P.send(conn, {"type": "error", "code": code, "message": message, "fatal": True},
                   timeout=1.0)
        except OSError:
            pass
        conn.close()

    # -- one connection -------------------------------------------------------------------------

    def _serve_connection(self, conn: socket.socket, peer) -> None:
        state = {"hello": False, "session": None, "errors": 0}
        try:
            while not self._stop.is_set():
                try:
                    msg = P.recv(conn, timeout=self.idle_timeout, frame_timeout=self.frame_timeout)
                except P.ProtocolError as e:
                    if e.code == "size":  # the stream cannot be resynchronized
                        raise _Fatal("size", str(e)) from None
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
                if reply is None:
                    break
                P.send(conn, reply, timeout=self.frame_timeout)
                if reply["type"] == "bye":
                    break
        except _Fatal as e:
            with self._lock:
                self.stats["closed_fatal"] += 1
            self._error(conn, state, e.code, str(e), fatal=True)
        except (socket.timeout, TimeoutError):
            self._error(conn, state, "timeout", "connection idle or frame incomplete past its "
                        "deadline; closing", fatal=True)
        except (ConnectionError, OSError):
            pass
        except Exception as e:  # noqa: BLE001 - a server bug stays in this connection
            self._log(f"sixdof-wire: connection {peer}: internal error {type(e).__name__}: {e}")
        finally:
            s = state["session"]
            if s is not None:
                close = getattr(s.backend, "close", None)
                try:
                    if callable(close):
                        close()
                except Exception as e:  # noqa: BLE001
                    self._log(f"sixdof-wire: backend close failed: {e}")
            with self._lock:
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
        if isinstance(step, int) and not isinstance(step, bool):
            msg["step"] = step
        try:
            P.send(conn, msg, timeout=1.0)
        except (OSError, P.ProtocolError):
            pass
        return fatal

    # -- verbs ----------------------------------------------------------------------------------

    def _handle(self, msg: dict, state: dict):
        kind = msg["type"]
        if kind == "bye":
            return {"type": "bye"}
        if kind == "hello":
            return self._hello(msg, state)
        if not state["hello"]:
            raise _Fatal("order", f"{kind} before hello: the handshake comes first")
        if kind == "init":
            return self._init(msg, state)
        s = state["session"]
        if s is None:
            raise P.ProtocolError("order", f"{kind} before init")
        if kind == "step":
            return self._step(msg, s)
        if kind == "checkpoint":
            return self._checkpoint(msg, s)
        if kind == "restore":
            return self._restore(msg, s)
        raise P.ProtocolError("type", f"a client does not send {kind!r} messages")

    def _hello(self, msg, state):
        if state["hello"]:
            raise P.ProtocolError("order", "hello twice")
        proto, version = msg.get("protocol"), msg.get("version")
        if proto != P.PROTOCOL or version != P.VERSION or isinstance(version, bool):
            raise _Fatal("version", f"this server speaks {P.PROTOCOL} version {P.VERSION}; got "
                                    f"{str(proto)[:40]!r} version {str(version)[:20]!r}")
        if self.token is not None:
            given = msg.get("token")
            if not isinstance(given, str) or not hmac.compare_digest(
                    given.encode("utf-8", "replace"), self.token.encode()):
                raise _Fatal("auth", "bad or missing token")
        state["hello"] = True
        return {"type": "hello", "protocol": P.PROTOCOL, "version": P.VERSION,
                "backend": self.name, "max_frame_bytes": P.MAX_FRAME_BYTES, **self.backend_info}

    def _init(self, msg, state):
        if state["session"] is not None:
            raise P.ProtocolError("order", "init twice on one connection")
        config = P.check(msg, "config", dict, optional=True) or {}
        first = P.check(msg, "first_step", int, optional=True) or 0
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
        state["session"] = _Session(backend, first, self.cache_size)
        return {"type": "init", "backend": self.name, "first_step": first,
                "info": _jsonable(info or {})}

    def _request(self, msg) -> OracleRequest:
        k = P.check(msg, "step", int)
        t, dt = P.check(msg, "t", float), P.check(msg, "dt", float)
        fc = FlightCondition(*P.floats(msg.get("fc"), len(FLIGHT_CONDITION_FIELDS), "step.fc"))
        pose = msg.get("pose")
        if pose is not None:
            if not isinstance(pose, dict) or len(pose) > _MAX_POSE_KEYS:
                raise P.ProtocolError("field", f"step.pose must be an object of at most "
                                               f"{_MAX_POSE_KEYS} arrays")
            arrays = {}
            for key, v in pose.items():
                try:
                    a = np.asarray(v, dtype=float)
                except (TypeError, ValueError):
                    raise P.ProtocolError("field", f"step.pose.{key[:40]} is not a numeric "
                                                   "array") from None
                if a.size > _MAX_POSE_SIZE or not np.all(np.isfinite(a)):
                    raise P.ProtocolError("field", f"step.pose.{key[:40]} must hold at most "
                                                   f"{_MAX_POSE_SIZE} finite numbers")
                arrays[key] = a
            pose = arrays
        return OracleRequest(t=t, step=k, dt=dt, fc=fc, pose=pose)

    def _evaluate(self, s: _Session, req: OracleRequest, want_J: bool) -> dict:
        try:
            reply = s.backend.evaluate(req)
            if not isinstance(reply, OracleReply):
                reply = OracleReply(*reply) if isinstance(reply, tuple) else OracleReply(C=reply)
            C = np.asarray(reply.C, dtype=float).reshape(-1)
            if C.shape != (6,):
                raise ValueError(f"backend returned coefficients of shape {C.shape}; "
                                 "expected (6,)")
            out = {"type": "step", "step": req.step, "C": C.tolist(),
                   "status": int(reply.status), "diagnostics": _jsonable(reply.diagnostics or {})}
        except InjectRawReply:
            raise
        except Exception as e:  # noqa: BLE001 - the backend's failure, reported to the client
            raise P.ProtocolError("backend", f"backend failed at step {req.step}: "
                                             f"{type(e).__name__}: {e}") from None
        if want_J:
            out["J"] = self._jacobian(s, req)
        with self._lock:
            self.stats["steps"] += 1
        return out

    def _jacobian(self, s, req):
        jac = getattr(s.backend, "jacobian", None)
        if not callable(jac):
            raise P.ProtocolError("jacobian", "this backend supplies no jacobian")
        try:
            J = np.asarray(jac(req), dtype=float)
        except Exception as e:  # noqa: BLE001
            raise P.ProtocolError("backend", f"backend jacobian failed at step {req.step}: {e}")
        if J.shape != (6, len(FLIGHT_CONDITION_FIELDS)):
            raise P.ProtocolError("backend", f"backend jacobian has shape {J.shape}; "
                                             "expected (6, 12)")
        return J.tolist()

    def _step(self, msg, s: _Session):
        req = self._request(msg)
        with self._lock:
            self.stats["step_requests"] += 1
        want_J = P.check(msg, "jacobian", bool, optional=True) or False
        k = req.step
        if s.stateless:
            return self._evaluate(s, req, want_J)
        if k in s.cache:
            entry = s.cache[k]
            if not np.allclose(entry["fc"], list(req.fc), rtol=1e-9, atol=0.0) or \
                    not math.isclose(entry["t"], req.t, rel_tol=1e-12, abs_tol=1e-15):
                raise P.ProtocolError("mismatch", f"step {k} repeated with another state than "
                                                  "the one answered (a stateful backend serves "
                                                  "one trajectory)")
            reply = dict(entry["reply"], cached=True)
            if want_J and "J" not in reply:
                if k != s.last:
                    raise P.ProtocolError("jacobian", f"jacobian of step {k} asked after the "
                                                      f"backend moved on to step {s.last}")
                entry["reply"]["J"] = reply["J"] = self._jacobian(s, req)
            return reply
        expected = s.first if s.last is None else s.last + 1
        if k != expected:
            raise P.ProtocolError("order", f"step {k} out of order: expected step {expected} "
                                           "or a repeat of an answered step")
        out = self._evaluate(s, req, want_J)
        s.last = k
        s.cache[k] = {"fc": list(req.fc), "t": req.t, "reply": out}
        while len(s.cache) > s.cache_size:
            s.cache.popitem(last=False)
        return dict(out, cached=False)

    def _tag_path(self, msg, s):
        tag = P.check(msg, "tag", str)
        if not _TAG.match(tag):
            raise P.ProtocolError("field", "a checkpoint tag is 1-64 characters of "
                                           "[A-Za-z0-9_.-] not starting with '.' or '-'")
        if self.checkpoint_dir is None or not (callable(getattr(s.backend, "checkpoint", None))
                                               and callable(getattr(s.backend, "restore", None))):
            raise P.ProtocolError("checkpoint", "this server does not checkpoint (no "
                                                "--checkpoint-dir, or the backend cannot)")
        return tag, self.checkpoint_dir / tag

    def _checkpoint(self, msg, s):
        tag, path = self._tag_path(msg, s)
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.checkpoint_dir / f".tmp-{uuid.uuid4().hex}"
        tmp.mkdir()
        try:
            s.backend.checkpoint(tmp)
            entry = s.cache.get(s.last)
            with open(tmp / "wire.json", "w") as fh:
                json.dump({"first": s.first, "last": s.last, "entry": entry}, fh)
                fh.flush()
                os.fsync(fh.fileno())
            if path.exists():
                shutil.rmtree(path)
            os.replace(tmp, path)
        except Exception as e:  # noqa: BLE001
            shutil.rmtree(tmp, ignore_errors=True)
            raise P.ProtocolError("backend", f"checkpoint {tag!r} failed: {type(e).__name__}: {e}")
        return {"type": "checkpoint", "tag": tag, "step": s.last}

    def _restore(self, msg, s):
        tag, path = self._tag_path(msg, s)
        try:
            with open(path / "wire.json") as fh:
                meta = json.load(fh)
            s.backend.restore(path)
        except FileNotFoundError:
            raise P.ProtocolError("checkpoint", f"no checkpoint {tag!r}") from None
        except Exception as e:  # noqa: BLE001
            raise P.ProtocolError("backend", f"restore {tag!r} failed: {type(e).__name__}: {e}")
        s.first, s.last = meta["first"], meta["last"]
        s.cache.clear()
        if meta["entry"] is not None:
            s.cache[s.last] = meta["entry"]
        return {"type": "restore", "tag": tag, "step": s.last}

