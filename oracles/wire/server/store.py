"""The server's checkpoints, kept per run: ``CHECKPOINT_DIR/<run>/<tag>/``.

A session's run is the key its client sent in ``hello`` (``run``), or the session's own id: two
runs on one server never share a tag, and a restore loads only a checkpoint its own run wrote
(one of another run is refused, naming it). A checkpoint is written into a temporary directory,
fsynced, and renamed into place; one it replaces is moved aside first (``.old-<tag>-*``) and
removed after, so a crash between the two renames leaves the old one to restore.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path

from .. import protocol as P

__all__ = ["CheckpointStore"]

_META = "wire.json"
_MAX_SCAN = 4096  #: run directories looked through to name the run a missing tag belongs to


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class CheckpointStore:
    """Checkpoints under ``root`` (``None``: the server does not checkpoint)."""

    def __init__(self, root):
        self.root = None if root is None else Path(root)

    def can(self, backend) -> bool:
        """Whether ``backend`` can be checkpointed here."""
        return self.root is not None and callable(getattr(backend, "checkpoint", None)) \
            and callable(getattr(backend, "restore", None))

    def _check(self, s):
        if not self.can(s.backend):
            raise P.ProtocolError("checkpoint", "this server does not checkpoint (no "
                                                "--checkpoint-dir, or the backend cannot)")

    def write(self, s, tag: str) -> int:
        """Checkpoint session ``s`` as ``tag`` of its run; returns the step it holds."""
        self._check(s)
        run_dir = self.root / s.run
        run_dir.mkdir(parents=True, exist_ok=True)
        tmp, old = run_dir / f".tmp-{uuid.uuid4().hex}", run_dir / f".old-{tag}-{uuid.uuid4().hex}"
        path = run_dir / tag
        tmp.mkdir()
        try:
            s.backend.checkpoint(tmp)
            with open(tmp / _META, "w") as fh:
                json.dump({"run": s.run, "tag": tag, "first": s.first, "last": s.last,
                           "entry": s.cache.get(s.last)}, fh)
                fh.flush()
                os.fsync(fh.fileno())
            _fsync_dir(tmp)
            if path.exists():
                os.replace(path, old)
            os.replace(tmp, path)
            _fsync_dir(run_dir)
        except Exception as e:  # noqa: BLE001
            shutil.rmtree(tmp, ignore_errors=True)
            raise P.ProtocolError("backend", f"checkpoint {tag!r} failed: {type(e).__name__}: "
                                             f"{e}") from None
        shutil.rmtree(old, ignore_errors=True)
        return s.last

    def _path(self, run: str, tag: str):
        """The directory of ``tag`` of ``run`` (or the one moved aside by a torn overwrite)."""
        path = self.root / run / tag
        if (path / _META).is_file():
            return path
        aside = sorted((self.root / run).glob(f".old-{tag}-*")) if (self.root / run).is_dir() \
            else []
        return next((p for p in aside if (p / _META).is_file()), None)

    def _owners(self, tag: str) -> list:
        """The runs (other than the caller's) holding ``tag``: for the refusal's message."""
        owners = []
        for i, d in enumerate(self.root.iterdir() if self.root.is_dir() else ()):
            if i >= _MAX_SCAN:
                break
            if (d / tag / _META).is_file():
                owners.append(d.name)
        return owners

    def read(self, s, tag: str) -> int:
        """Restore session ``s`` from ``tag`` of its own run; returns the restored step.

        Raises:
            ProtocolError: ``checkpoint``: no such checkpoint of this run (one of another run is
            named); ``backend``: the backend's restore failed.
        """
        self._check(s)
        path = self._path(s.run, tag)
        if path is None:
            others = [o for o in self._owners(tag) if o != s.run]
            if others:
                raise P.ProtocolError(
                    "checkpoint", f"checkpoint {tag!r} was written by another run "
                    f"({others[0][:64]!r}), not this session's run {s.run!r}: a restore loads "
                    "only its own run's checkpoints (send that run's key as hello's 'run')")
            raise P.ProtocolError("checkpoint", f"no checkpoint {tag!r} of run {s.run!r}")
        try:
            with open(path / _META) as fh:
                meta = json.load(fh)
        except (OSError, ValueError) as e:
            raise P.ProtocolError("checkpoint", f"checkpoint {tag!r} is unreadable: {e}") from None
        if not isinstance(meta, dict) or meta.get("run") != s.run:
            raise P.ProtocolError("checkpoint", f"checkpoint {tag!r} was written by another run "
                                                f"(its {_META} does not name run {s.run!r})")
        try:
            s.backend.restore(path)
        except Exception as e:  # noqa: BLE001
            raise P.ProtocolError("backend", f"restore {tag!r} failed: {type(e).__name__}: "
                                             f"{e}") from None
        s.first, s.last = meta["first"], meta["last"]
        s.cache.clear()
        if meta["entry"] is not None:
            s.cache[s.last] = meta["entry"]
        return s.last
