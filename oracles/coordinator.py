"""Start, watch and stop an oracle server process (numpy-free, standard library only).

::

    with ServerProcess(oracle="lagging", checkpoint_dir=run_dir / "checkpoints") as server:
        oracle = RemoteOracle(server.address)
        ...

The default launch command is this Python running ``python -m oracles.wire.server`` on this
host. A real flow solver is started otherwise (``mpiexec -n 64 python fun3d_server.py ...``, a
batch script): pass ``command`` (a list of arguments); it must print the readiness line
``sixdof-wire: listening on HOST:PORT`` to its standard output once it accepts connections.
:func:`connect` stands for a server that is already running (nothing to start or stop).

The process runs in its own session (process group); ``stop`` ends the whole group, on exit of
the ``with`` block, on error and at interpreter exit, so no server is left behind.
"""

from __future__ import annotations

import atexit
import collections
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

__all__ = ["ServerProcess", "ServerDied", "connect", "READY"]

READY = re.compile(r"sixdof-wire: listening on (\S+):(\d+)")
_LIVE: set = set()


class ServerDied(RuntimeError):
    """The server process exited (or never became ready); the message holds its last log lines."""


def connect(address: str) -> str:
    """An already running server: its address, checked for the ``tcp://HOST:PORT`` form."""
    from .wire.client import parse_address

    host, port = parse_address(address)
    return f"tcp://{host}:{port}"


class ServerProcess:
    """An oracle server as a child process.

    Arguments:
        command: the launch command (list of arguments); default: this Python running
            ``oracles.wire.server`` with the options below.
        oracle, host, port, token_file, checkpoint_dir, options: the default command's
            ``--oracle``, ``--host``, ``--port``, ``--token-file``, ``--checkpoint-dir`` and
            ``--set KEY=VALUE`` for each of ``options``.
        ready_timeout: seconds to wait for the readiness line.
        log: a function called with each line the server prints (default: to stderr, prefixed
            ``[server]``); ``log_path``: also append the lines to this file.
        env, cwd: for the process (``PYTHONPATH`` gets this package's root added).

    Raises:
        ServerDied: (from :meth:`start`) the process exited or was not ready in time.
    """

    def __init__(self, command=None, *, oracle="anf", host="127.0.0.1", port=0, token_file=None,
                 checkpoint_dir=None, options=None, ready_timeout=60.0, log=None, log_path=None,
                 env=None, cwd=None, keep_lines=50):
        if command is None:
            command = [sys.executable, "-u", "-m", "oracles.wire.server", "--oracle", oracle,
                       "--host", host, "--port", str(port)]
            if token_file is not None:
                command += ["--token-file", str(token_file)]
            if checkpoint_dir is not None:
                command += ["--checkpoint-dir", str(checkpoint_dir)]
            for k, v in (options or {}).items():
                command += ["--set", f"{k}={v}"]
        self.command = [str(c) for c in command]
        self.ready_timeout = ready_timeout
        self.log = log or (lambda line: print(f"[server] {line}", file=sys.stderr, flush=True))
        self.log_path = None if log_path is None else Path(log_path)
        self.env = dict(os.environ if env is None else env)
        root = str(Path(__file__).resolve().parent.parent)
        self.env["PYTHONPATH"] = os.pathsep.join(
            [root] + ([self.env["PYTHONPATH"]] if self.env.get("PYTHONPATH") else []))
        self.cwd = cwd
        self.lines = collections.deque(maxlen=keep_lines)
        self.proc = None
        self.address = None
        self._ready = threading.Event()

    # -- lifecycle ------------------------------------------------------------------------------

    def start(self) -> "ServerProcess":
        """Launch and wait until the server is ready; returns ``self``."""
        self.proc = subprocess.Popen(self.command, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.env, cwd=self.cwd, start_new_session=True,
                                     text=True, bufsize=1)
        _LIVE.add(self)
        self._reader = threading.Thread(target=self._forward, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + self.ready_timeout
        while not self._ready.wait(0.05):
            if self.proc.poll() is not None:
                self.drain()  # the last lines, for the message
                self._cleanup()
                raise ServerDied(self._dead_message("exited before it was ready"))
            if time.monotonic() > deadline:
                self.stop()
                raise ServerDied(self._dead_message(
                    f"was not ready within {self.ready_timeout:g} s"))
        return self

    def drain(self, timeout: float = 5.0) -> bool:
        """Wait (at most ``timeout`` s) until the process's output is read to its end, so that
        :attr:`lines` holds its last lines once it has exited; False if the output is still
        open (a live process, or a child holding the pipe)."""
        reader = getattr(self, "_reader", None)
        if reader is None:
            return True
        reader.join(timeout)
        return not reader.is_alive()

    def _forward(self):
        fh = open(self.log_path, "a") if self.log_path else None
        try:
            for line in self.proc.stdout:
                line = line.rstrip("\n")
                self.lines.append(line)
                if fh:
                    fh.write(line + "\n")
                    fh.flush()
                m = READY.search(line)
                if m and not self._ready.is_set():
                    self.address = f"tcp://{m.group(1)}:{m.group(2)}"
                    self._ready.set()
                try:
                    self.log(line)
                except Exception:  # noqa: BLE001 - a broken log sink must not stop the reader
                    pass
        finally:
            if fh:
                fh.close()

    def alive(self) -> bool:
        """Whether the process is still running."""
        return self.proc is not None and self.proc.poll() is None

    def check(self) -> None:
        """Raise :class:`ServerDied` (with its last log lines) if the process has exited."""
        if self.proc is not None and self.proc.poll() is not None:
            self.drain(1.0)
            raise ServerDied(self._dead_message("is dead"))

    def _dead_message(self, what):
        rc = None if self.proc is None else self.proc.poll()
        tail = "\n  ".join(self.lines) or "(no output)"
        return (f"oracle server {' '.join(self.command[:6])}{' ...' if len(self.command) > 6 else ''}"
                f" {what} (exit status {rc}); its last log lines:\n  {tail}")

    @property
    def pid(self):
        return None if self.proc is None else self.proc.pid

    def kill(self) -> None:
        """Kill the server group at once (SIGKILL), as a crash would (tests, notebooks)."""
        if self.alive():
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(5)

    def stop(self, timeout: float = 5.0) -> None:
        """End the server: SIGTERM to its process group, SIGKILL after ``timeout`` seconds."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            for sig, wait in ((signal.SIGTERM, timeout), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._cleanup()

    def _cleanup(self):
        try:
            # children the launch command left in the group (an mpiexec's ranks)
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        _LIVE.discard(self)

    def __enter__(self):
        return self.start() if self.proc is None else self

    def __exit__(self, *exc):
        self.stop()
        return False


@atexit.register
def _stop_all():
    for s in list(_LIVE):
        s.stop(timeout=1.0)
