"""The file format of kept programs, shared by the command line's executables
(:mod:`sixdof_jax.cli._exported`) and the batch's exports (:mod:`sixdof_jax.batch.kept`).

A file is the format's ``magic`` line, the SHA-256 of the rest, a 4-byte little-endian length,
a JSON header and the payload (bytes that XLA or ``jax.export`` wrote). :func:`read` returns
the header and payload only when the magic and the digest match: a truncated, corrupt or
foreign file is a miss (``None``), never an error, and nothing in it is unpickled or
evaluated. :func:`write` replaces a file atomically (a reader sees the old file or the new one).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import threading
from pathlib import Path

__all__ = ["source_digest", "write", "read", "discard", "usable_directory"]


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """A SHA-256 of every ``.py`` file of ``sixdof_jax`` and ``oracles`` (paths and bytes): any
    change of the code makes new keys."""
    h = hashlib.sha256()
    for pkg in ("sixdof_jax", "oracles"):
        root = Path(__import__(pkg).__file__).resolve().parent
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def usable_directory(directory) -> Path | None:
    """``directory`` made if needed, or ``None`` (off) when it is None or cannot be made."""
    if directory is None:
        return None
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return Path(directory)


def write(path: Path, magic: bytes, header: dict, payload: bytes) -> bool:
    """Write one kept file; returns whether it was written (an unwritable directory, a full
    disk: the run goes on without it)."""
    try:
        head = json.dumps(header).encode()
        body = len(head).to_bytes(4, "little") + head + bytes(payload)
        tmp = path.with_suffix(f".tmp{os.getpid()}.{threading.get_ident()}")
        tmp.write_bytes(magic + hashlib.sha256(body).digest() + body)
        os.replace(tmp, path)
        return True
    except Exception:  # noqa: BLE001 - a full disk, a read-only cache: the run goes on
        return False


def read(path: Path, magic: bytes) -> tuple[dict, bytes] | None:
    """``(header, payload)`` of the kept file at ``path``, or ``None`` (a miss): no file,
    another format, a digest that does not match, a header that is no JSON object."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    n = len(magic)
    if data[:n] != magic or len(data) < n + 36:
        return None
    digest, body = data[n:n + 32], data[n + 32:]
    if hashlib.sha256(body).digest() != digest:
        return None
    try:
        m = int.from_bytes(body[:4], "little")
        header = json.loads(body[4:4 + m].decode())
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(header, dict):
        return None
    return header, body[4 + m:]


def discard(path: Path) -> None:
    """Remove a kept file that must not be used again (a miss is rebuilt)."""
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass
