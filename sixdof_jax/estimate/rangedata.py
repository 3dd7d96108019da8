"""Ballistic-range station data: the CSV format (``docs/reconstruct.md``), read and validated.

One row per station::

    t_s, x_m, y_m, z_m, phi_deg, theta_deg, psi_deg [, sigma_x_m, ..., sigma_psi_deg]

``x_m, y_m, z_m`` are the CG position in the range frame (the flat planet's NED frame: x
downrange = north, y right = east, z down), ``phi_deg, theta_deg, psi_deg`` the 3-2-1 Euler
angles of the body relative to that frame. A blank cell is a value not measured (roll often
is not); ``sigma_*`` columns, optional, give that station's standard deviation of a column
(blank or absent: the case's ``[fit]`` default). Lines starting with ``#`` are comments.
Everything is checked: each error names the file, the line and the column.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sixdof_jax.io.reader import hint

__all__ = ["RangeData", "RangeDataError", "read_range_csv", "range_data", "CHANNELS",
           "COLUMNS", "SIGMA_COLUMNS", "write_range_csv"]

#: measured channels in the order of ``RangeData.y``: (name, unit scale to SI)
CHANNELS = ("x", "y", "z", "phi", "theta", "psi")
COLUMNS = ("x_m", "y_m", "z_m", "phi_deg", "theta_deg", "psi_deg")
SIGMA_COLUMNS = tuple("sigma_" + c for c in COLUMNS)
_SCALE = np.array([1.0, 1.0, 1.0, math.pi / 180, math.pi / 180, math.pi / 180])
#: the largest |t_s| [s] and |x|, |y|, |z| [m] a station may have: a range shot lasts a
#: fraction of a second indoors and seconds outdoors, over at most kilometres (100 km from its
#: origin a flat range frame is off the curved Earth by 0.8 km); the fit integrates the whole
#: span at its dt_s, so the bound on t also bounds its step count (1e5 steps at 1 ms)
MAX_T_S, MAX_XYZ_M = 100.0, 1.0e5


class RangeDataError(ValueError):
    """Station data that cannot be fitted; the message names file, line and column."""


class RangeData(NamedTuple):
    """One shot's stations, in SI (m, rad).

    Attributes:
        name: the shot's name (the file stem by default).
        t_s: (K,) strictly increasing station times [s].
        y: (K, 6) measured ``x, y, z`` [m] and ``phi, theta, psi`` [rad]; NaN = not measured.
        sigma: (K, 6) per-station standard deviations in SI; NaN = use the fit's default.
        source: where it came from (for messages).
    """

    name: str
    t_s: np.ndarray
    y: np.ndarray
    sigma: np.ndarray
    source: str = "<data>"

    @property
    def n_measured(self) -> int:
        """Number of measured values (non-blank cells)."""
        return int(np.isfinite(self.y).sum())


def _number(text: str, where: str, col: str) -> float:
    s = text.strip()
    if s == "":
        return math.nan
    try:
        v = float(s)
    except ValueError:
        raise RangeDataError(f"{where}, column {col}: {text!r} is not a number (leave the "
                             f"cell blank for a value not measured)") from None
    if not math.isfinite(v):
        raise RangeDataError(f"{where}, column {col}: {text!r} is not a finite number (leave "
                             f"the cell blank for a value not measured)")
    return v


def read_range_csv(path: str | Path, name: str | None = None) -> RangeData:
    """Read and validate one shot's station CSV (module docstring).

    Arguments:
        path: the CSV file.
        name: the shot's name (default: the file stem).

    Returns:
        A :class:`RangeData`.

    Raises:
        RangeDataError: unreadable file, missing or unknown columns, a non-number, a
            non-positive sigma, a station with nothing measured, or times not strictly
            increasing; naming the line and column.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise RangeDataError(f"{p}: not UTF-8 text (byte offset {e.start}: "
                             f"{e.object[e.start:e.start + 1]!r}); station data are a UTF-8 "
                             f"CSV file (docs/reconstruct.md)") from None
    except OSError as e:
        raise RangeDataError(f"{p}: cannot read: {e}") from None
    return parse_range_csv(text, name=name or p.stem, source=str(p))


def parse_range_csv(text: str, *, name: str = "shot", source: str = "<data>") -> RangeData:
    """As :func:`read_range_csv`, from the text of a CSV file."""
    numbered = [(i + 1, ln) for i, ln in enumerate(io.StringIO(text))
                if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise RangeDataError(f"{source}: no header line (want columns t_s, "
                             f"{', '.join(COLUMNS)})")
    try:
        return _parse(numbered, name, source)
    except csv.Error as e:  # a NUL byte, an over-long field: not a CSV of numbers
        raise RangeDataError(f"{source}: not a CSV file of numbers ({e})") from None


def _parse(numbered, name, source) -> RangeData:
    reader = csv.reader([ln for _, ln in numbered])
    header = [h.strip() for h in next(reader)]
    accepted = ["t_s", *COLUMNS, *SIGMA_COLUMNS]
    for h in header:
        if h not in accepted:
            raise RangeDataError(f"{source}, line {numbered[0][0]}: unknown column {h!r}"
                                 f"{hint(h, accepted)}; accepted: {', '.join(accepted)}")
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise RangeDataError(f"{source}, line {numbered[0][0]}: column {dup[0]!r} appears "
                             f"more than once")
    missing = [c for c in ("t_s", *COLUMNS) if c not in header]
    if missing:
        raise RangeDataError(f"{source}: missing column(s) {', '.join(missing)} (required: "
                             f"t_s, {', '.join(COLUMNS)}; leave cells blank where not "
                             f"measured)")
    idx = {h: i for i, h in enumerate(header)}
    t, y, sig = [], [], []
    for (line, _), row in zip(numbered[1:], reader):
        where = f"{source}, line {line}"
        if len(row) != len(header):
            raise RangeDataError(f"{where}: {len(row)} cells, the header has {len(header)}")
        ti = _number(row[idx["t_s"]], where, "t_s")
        if math.isnan(ti):
            raise RangeDataError(f"{where}, column t_s: blank; every station needs a time")
        yi = [_number(row[idx[c]], where, c) for c in COLUMNS]
        si = [_number(row[idx[c]], where, c) if c in idx else math.nan for c in SIGMA_COLUMNS]
        for c, s in zip(SIGMA_COLUMNS, si):
            if not (math.isnan(s) or s > 0):
                raise RangeDataError(f"{where}, column {c}: must be > 0, got {s!r}")
        if all(math.isnan(v) for v in yi):
            raise RangeDataError(f"{where}: no measured value in {', '.join(COLUMNS)}")
        t.append(ti), y.append(yi), sig.append(si)
    if not t:
        raise RangeDataError(f"{source}: no station rows after the header")
    return range_data(t, np.asarray(y) * _SCALE, np.asarray(sig) * _SCALE, name=name,
                      source=source, _lines=[ln for ln, _ in numbered[1:]])


def range_data(t_s, y, sigma=None, *, name: str = "shot", source: str = "<arrays>",
               _lines=None) -> RangeData:
    """A :class:`RangeData` from arrays in SI (m, rad), validated like a file.

    Arguments:
        t_s: (K,) station times [s], strictly increasing.
        y: (K, 6) ``x, y, z`` [m], ``phi, theta, psi`` [rad]; NaN where not measured.
        sigma: (K, 6) standard deviations in SI, NaN for the fit's default; None: all default.

    Raises:
        RangeDataError: bad shapes, infinite values, a time beyond :data:`MAX_T_S` or a
            position beyond :data:`MAX_XYZ_M`, a station with nothing measured, times not
            strictly increasing, a non-positive sigma; naming the station.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    sigma = np.full_like(y, np.nan) if sigma is None else np.asarray(sigma, dtype=float)
    if t.ndim != 1 or y.shape != (t.size, 6) or sigma.shape != y.shape:
        raise RangeDataError(f"{source}: want t_s (K,), y and sigma (K, 6); got "
                             f"{t.shape}, {y.shape}, {sigma.shape}")
    lines = _lines or [None] * t.size

    def where(k):
        return f"{source}, line {lines[k]}" if lines[k] else f"{source}, station {k}"

    for k in range(t.size):
        if not np.isfinite(t[k]):
            raise RangeDataError(f"{where(k)}, column t_s: not finite ({t[k]!r})")
        if np.any(np.isinf(y[k])):
            raise RangeDataError(f"{where(k)}: infinite value in {COLUMNS}")
        if not abs(t[k]) <= MAX_T_S:
            raise RangeDataError(f"{where(k)}, column t_s: {float(t[k])!r} s is beyond "
                                 f"+-{MAX_T_S:g} s (a range shot lasts seconds)")
        far = np.abs(y[k, :3]) > MAX_XYZ_M
        if np.any(far):
            j = int(np.argmax(far))
            raise RangeDataError(f"{where(k)}, column {COLUMNS[j]}: {float(y[k, j])!r} m is "
                                 f"beyond +-{MAX_XYZ_M:g} m (the range frame is flat: a range "
                                 f"is at most kilometres long)")
        if not np.any(np.isfinite(y[k])):
            raise RangeDataError(f"{where(k)}: no measured value (a station with nothing "
                                 f"measured, all NaN)")
        bad = ~np.isnan(sigma[k]) & ~(sigma[k] > 0)
        if np.any(bad):
            c = SIGMA_COLUMNS[int(np.argmax(bad))]
            raise RangeDataError(f"{where(k)}, column {c}: must be > 0, got {sigma[k]!r}")
        if k and not t[k] > t[k - 1]:
            raise RangeDataError(f"{where(k)}, column t_s: time {t[k]!r} s is not after the "
                                 f"previous station's {t[k - 1]!r} s (times must be strictly "
                                 f"increasing)")
    return RangeData(name=name, t_s=t, y=y, sigma=sigma, source=source)


def write_range_csv(path: str | Path, data: RangeData, *, sigmas: bool = True) -> Path:
    """Write ``data`` in the station CSV format (blank cells where not measured)."""
    p = Path(path)
    cols = ["t_s", *COLUMNS] + (list(SIGMA_COLUMNS) if sigmas else [])
    fmt = lambda v: "" if not np.isfinite(v) else repr(float(v))  # noqa: E731
    with open(p, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(data.t_s.size):
            row = [repr(float(data.t_s[k]))] + [fmt(v) for v in data.y[k] / _SCALE]
            if sigmas:
                row += [fmt(v) for v in data.sigma[k] / _SCALE]
            w.writerow(row)
    return p
