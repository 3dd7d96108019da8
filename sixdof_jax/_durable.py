"""Writes that a crash or a power loss cannot tear, and a JSON-lines reader that says what it
drops.

* :func:`atomic_write`: a replaced file is written to ``NAME.tmp`` in the same directory,
  flushed and fsync'd, renamed over ``NAME`` (``os.replace``, atomic on POSIX) and the
  directory fsync'd, so ``NAME`` is always either the old or the new content, on disk.
* :func:`append_lines`: lines appended, flushed and fsync'd (and the directory, when the file
  is new). A crash can leave only the last line cut short.
* :func:`read_jsonl`: the rows of a JSON-lines file. A bad *last* line is what a crash leaves
  (a torn write, or the zeros a power loss leaves in a file's tail): it is dropped, with a
  message on stderr naming the file and what was dropped, and ``repair=True`` cuts it from
  the file. A bad line *before* the last one is damage no crash makes: :class:`LogCorrupt`,
  naming the file and the line, and nothing is cut.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

__all__ = ["atomic_write", "append_lines", "read_jsonl", "fsync_dir", "LogCorrupt"]


class LogCorrupt(ValueError):
    """A JSON-lines file damaged before its last line (or a row without a required key)."""


def fsync_dir(path) -> None:
    """fsync a directory (a rename or a new file in it is on disk after this)."""
    try:
        fd = os.open(str(path), os.O_RDONLY)
    except OSError:  # a platform without directory handles (Windows): nothing to do
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path, data) -> None:
    """Replace ``path`` by ``data`` (bytes, or str as UTF-8) atomically and durably."""
    path = Path(path)
    body = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(body)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


def append_lines(path, lines) -> None:
    """Append ``lines`` (str, without newlines) to ``path``, flushed and fsync'd."""
    if not lines:
        return
    path = Path(path)
    new = not path.exists()
    with open(path, "a", encoding="utf-8") as fh:
        fh.write("".join(line + "\n" for line in lines))
        fh.flush()
        os.fsync(fh.fileno())
    if new:
        fsync_dir(path.parent)


def _row(line: bytes, require):
    """The row of one line, or None when it is not a JSON object with the required keys."""
    try:
        row = json.loads(line)
    except ValueError:
        return None
    if not isinstance(row, dict) or any(k not in row for k in require):
        return None
    return row


def read_jsonl(path, *, repair: bool = False, require=(), warn=None) -> list[dict]:
    """The rows of a JSON-lines file (module docstring); ``[]`` when it does not exist.

    Arguments:
        path: the file.
        repair: cut a torn last line from the file (after saying so).
        require: keys every row must have (a row without one is a bad line).
        warn: where the message about a dropped last line goes (default: stderr).

    Raises:
        LogCorrupt: a bad line before the last one (file and line named).
    """
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()  # the newline that ends the last complete line
    rows, good_end, pos = [], 0, 0
    for i, line in enumerate(lines):
        pos += len(line) + 1
        row = _row(line, require)
        if row is None:
            if i < len(lines) - 1:
                what = "not a JSON object" if _row(line, ()) is None else \
                    f"a row without {', '.join(k for k in require if k not in json.loads(line))}"
                raise LogCorrupt(f"{str(path)!r} line {i + 1} of {len(lines)} is {what}: the "
                                 f"file is damaged before its end (no crash does that); "
                                 f"nothing was read or cut: restore the file or start a new "
                                 f"run")
            break
        rows.append(row)
        good_end = min(pos, len(data))
    if rows and good_end == len(data) and not data.endswith(b"\n"):
        # the last row is whole (a JSON object cannot be cut and still parse) but its newline
        # was not written: give it one, so the next append starts a line of its own
        if repair:
            with open(path, "ab") as fh:
                fh.write(b"\n")
                fh.flush()
                os.fsync(fh.fileno())
    elif good_end < len(data):
        dropped = len(data) - good_end
        msg = (f"{path}: dropped a torn last line ({dropped} bytes after line {len(rows)}: "
               f"a write cut short by a crash)" + ("; cut from the file" if repair else ""))
        print(f"sixdof: warning: {msg}", file=sys.stderr if warn is None else warn)
        if repair:
            with open(path, "r+b") as fh:
                fh.truncate(good_end)
                fh.flush()
                os.fsync(fh.fileno())
    return rows
