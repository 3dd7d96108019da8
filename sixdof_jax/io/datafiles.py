"""Data files named by a case file (aero decks, atmosphere profiles): where they are and their
CSV cells, with one-line errors naming the file, the row (the file's line number) and the
column (``docs/decks.md``).

Where a relative name is looked for: beside the case file that names it (the directory
:data:`CASE_DIR` holds while :func:`sixdof_jax.io.case.parse_case` builds the case), else
the working directory when the case has no file, then among the shipped data
(``sixdof_jax/data/``: ``"decks/anf_deck.csv"``, ``"atmospheres/us76_1km.csv"``).

CSV files are read with the :mod:`csv` module: data only, no ``eval``.
"""

from __future__ import annotations

import contextvars
import csv
import math
import re
from importlib import resources
from pathlib import Path
from typing import NamedTuple

from sixdof_jax.io.reader import CaseError, Table, hint

__all__ = ["CASE_DIR", "CsvData", "resolve", "read_csv", "cell_number", "file_list"]

#: the directory of the case file being built (None: the working directory)
CASE_DIR: contextvars.ContextVar = contextvars.ContextVar("sixdof_case_dir", default=None)

#: the largest data file read [bytes]: a deck or a profile is kilobytes to a few megabytes
MAX_BYTES = 64 * 2**20

_META = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*?)\s*$")


def _shipped():
    return resources.files("sixdof_jax") / "data"


def resolve(t: Table, key: str, name: str) -> Path:
    """The file ``name`` given as ``[table] key``: absolute, beside the case file (or in the
    working directory), or shipped (module docstring); a :class:`CaseError` if none is."""
    p = Path(name)
    if p.is_absolute():
        if p.is_file():
            return p
        raise t.error(key, f"no file {name!r}")
    base = CASE_DIR.get()
    local = (Path(base) / p) if base is not None else p
    if local.is_file():
        return local
    shipped = _shipped() / name
    if shipped.is_file():
        return Path(str(shipped))
    where = f"beside the case file ({base})" if base is not None else "in the working directory"
    raise t.error(key, f"no file {name!r} {where} nor among the shipped data "
                       f"(sixdof_jax/data/, e.g. 'decks/anf_deck.csv')")


def file_list(t: Table, key: str) -> list[str]:
    """``[table] key``: one file name or a non-empty array of them."""
    v = t.data.get(key)
    if v is None:
        raise t.error(key, "missing required key (a file name, or an array of file names)")
    names = [v] if isinstance(v, str) else v
    if not isinstance(names, list) or not names or not all(isinstance(x, str) and x
                                                           for x in names):
        raise t.error(key, f"must be a file name or a non-empty array of file names, got {v!r}")
    return names


class CsvData(NamedTuple):
    """A CSV data file: ``meta`` from its ``# key = value`` lines above the header, the
    header's column names, and the data rows as ``(line number, cells)``."""

    label: str
    meta: dict
    header: list
    rows: list


def read_text(path: Path, label: str) -> str:
    """The UTF-8 text of a data file, or a one-line :class:`CaseError`."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_BYTES:
            raise CaseError(f"{label}: larger than {MAX_BYTES // 2**20} MiB; a data file "
                            f"of a case is kilobytes to a few megabytes")
        text = path.read_bytes().decode("utf-8")
        return text[1:] if text.startswith("\ufeff") else text  # a spreadsheet's BOM
    except UnicodeDecodeError as e:
        raise CaseError(f"{label}: not UTF-8 text (byte offset {e.start}: "
                        f"{e.object[e.start:e.start + 1]!r})") from None
    except OSError as e:
        raise CaseError(f"{label}: cannot read: {e}") from None


def read_csv(path: Path, label: str, meta_keys=()) -> CsvData:
    """Read a CSV data file (comment lines ``#``, blank lines skipped).

    Lines ``# key = value`` before the header are metadata when ``key`` is one of
    ``meta_keys`` (a near miss of one is an error, any other ``#`` line a comment).
    """
    text = read_text(path, label)
    meta, header, rows = {}, None, []
    try:
        for lineno, cells in _lines(text):
            if header is None and cells[0].lstrip().startswith("#"):
                m = _META.match(",".join(cells).strip())
                if m and m.group(1) in meta_keys:
                    meta[m.group(1)] = (lineno, m.group(2).strip().strip('"\''))
                elif m and hint(m.group(1), meta_keys):
                    raise CaseError(f"{label}: row {lineno}: unknown setting "
                                    f"{m.group(1)!r}{hint(m.group(1), meta_keys)}; settings: "
                                    f"{', '.join(meta_keys)}")
                continue
            if cells[0].lstrip().startswith("#") or not any(c.strip() for c in cells):
                continue
            if header is None:
                header = [c.strip() for c in cells]
                _check_header(header, label, lineno)
            else:
                rows.append((lineno, [c.strip() for c in cells]))
    except csv.Error as e:
        raise CaseError(f"{label}: not a readable CSV file: {e}") from None
    if header is None:
        raise CaseError(f"{label}: no header row (the column names) and no data")
    if not rows:
        raise CaseError(f"{label}: a header and no data rows")
    for lineno, cells in rows:
        if len(cells) != len(header):
            if len(cells) < len(header):
                raise CaseError(f"{label}: row {lineno}, column {header[len(cells)]!r}: "
                                f"missing (the row has {len(cells)} cells, the header "
                                f"{len(header)})")
            raise CaseError(f"{label}: row {lineno}, column {len(header) + 1}: the row has "
                            f"{len(cells)} cells, the header {len(header)}")
    return CsvData(label=label, meta=meta, header=header, rows=rows)


def _lines(text: str):
    reader = csv.reader(text.splitlines())
    for cells in reader:
        if cells:
            yield reader.line_num, cells


def _check_header(header: list, label: str, lineno: int) -> None:
    seen = {}
    for j, name in enumerate(header):
        if not name:
            raise CaseError(f"{label}: row {lineno}, column {j + 1}: an empty column name")
        if name in seen:
            raise CaseError(f"{label}: row {lineno}, column {name!r}: given twice (columns "
                            f"{seen[name] + 1} and {j + 1})")
        seen[name] = j


def cell_number(data: CsvData, lineno: int, cells: list, j: int) -> float:
    """Cell ``j`` of a row as a finite float, or a one-line error naming row and column."""
    s = cells[j]
    col = data.header[j]
    if s == "":
        raise CaseError(f"{data.label}: row {lineno}, column {col!r}: missing value (an "
                        f"empty cell)")
    try:
        v = float(s)
    except ValueError:
        raise CaseError(f"{data.label}: row {lineno}, column {col!r}: {s!r} is not a "
                        f"number") from None
    if not math.isfinite(v):
        raise CaseError(f"{data.label}: row {lineno}, column {col!r}: {s!r} is not finite")
    return v


def meta_choice(data: CsvData, key: str, choices, default):
    """A ``# key = value`` setting of the file, checked against ``choices``."""
    if key not in data.meta:
        return default
    lineno, v = data.meta[key]
    if v not in choices:
        raise CaseError(f"{data.label}: row {lineno}: {key} = {v!r} is not one of "
                        f"{', '.join(map(repr, choices))}{hint(v, choices)}")
    return v
