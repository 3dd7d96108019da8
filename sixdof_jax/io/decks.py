"""Aero decks from files: the long-format CSV reader and ``[aero] model = "table"``.

The format, the axes, the choice outside the table and the JSBSim subset are
``docs/decks.md``; the model is :class:`sixdof_jax.aero.table.TableAero`; JSBSim XML is
:mod:`sixdof_jax.io.jsbsim`. Every problem with a file is one :class:`CaseError` line naming
the file, the row (its line number) and the column.

A CSV deck, one row per grid point, breakpoint columns first, then coefficient columns::

    # axes = body            (settings above the header: axes, method, extrapolate)
    mach,alpha_deg,C_A,C_N,C_M,C_M_q
    0.8,0,0.30,0.00,0.00,-20.0
    0.8,5,0.31,0.42,-0.21,-20.0
    ...

Rows run through every combination of the breakpoint values exactly once, the first column
slowest and each increasing (the order ``itertools.product`` of the sorted values gives).
"""

from __future__ import annotations

import numpy as np

from sixdof_jax.aero.table import AXES, EXTRAPOLATE, SLOTS, CoefficientTable, TableAero
from sixdof_jax.io import datafiles as _df
from sixdof_jax.io.builders import register
from sixdof_jax.io.reader import DEG, CaseError, Table, hint

__all__ = ["BREAKPOINTS", "read_csv_deck", "load_deck", "write_csv_deck"]

#: breakpoint column name -> (flight-condition variable, scale to SI)
BREAKPOINTS = {
    "mach": ("mach", 1.0), "Re": ("Re", 1.0),
    "alpha_deg": ("alpha", DEG), "alpha_rad": ("alpha", 1.0),
    "beta_deg": ("beta", DEG), "beta_rad": ("beta", 1.0),
    "alpha_t_deg": ("alpha_t", DEG), "alpha_t_rad": ("alpha_t", 1.0),
    "phi_deg": ("phi", DEG), "phi_rad": ("phi", 1.0),
    "alt_m": ("alt", 1.0), "alt_km": ("alt", 1000.0), "alt_ft": ("alt", 0.3048),
}
#: names that look like altitude breakpoints but are not spelled as the reader's
_REFUSED = {"h_m", "h_ft", "h_km", "altitude", "altitude_m", "alt"}
#: damping-derivative aliases -> SLOT_rate
_ALIASES = {"C_lp": "C_LL_p", "C_lr": "C_LL_r", "C_mq": "C_M_q", "C_nr": "C_LN_r",
            "C_np": "C_LN_p"}
_RATES = {"p": "p_hat", "q": "q_hat", "r": "r_hat"}
METHODS = ("linear", "pchip")
_META_KEYS = ("axes", "method", "extrapolate")


def _output(name: str, axes: str) -> str | None:
    """A coefficient column's output name (``C_M_q`` -> ``C_M*q_hat``), None if not one."""
    name = _ALIASES.get(name, name)
    if name in SLOTS[axes]:
        return name
    slot, _, rate = name.rpartition("_")
    if slot in SLOTS[axes] and rate in _RATES:
        return f"{slot}*{_RATES[rate]}"
    return None


def _coefficient_names(axes: str) -> list[str]:
    return [*SLOTS[axes], *(f"{s}_{r}" for s in SLOTS[axes] for r in _RATES), *_ALIASES]


def read_csv_deck(path, label: str, *, axes=None, method=None) -> CoefficientTable:
    """One :class:`CoefficientTable` from a long-format CSV deck (module docstring).

    ``axes``, ``method``: override the file's settings (default: the file's, else
    ``"body"`` and ``"linear"``).
    """
    return _read_deck(path, label, axes, method)[0]


def _read_deck(path, label, axes, method):
    """``(table, the file's extrapolate setting or None)``."""
    data = _df.read_csv(path, label, meta_keys=_META_KEYS)
    axes = axes or _df.meta_choice(data, "axes", AXES, "body")
    method = method or _df.meta_choice(data, "method", METHODS, "linear")
    extrapolate = _df.meta_choice(data, "extrapolate", EXTRAPOLATE, None)
    hdr, head_line = data.header, data.rows[0][0] - 1
    nb = 0
    while nb < len(hdr) and hdr[nb] in BREAKPOINTS:
        nb += 1
    for j, name in enumerate(hdr):
        if name in _REFUSED:
            raise CaseError(f"{label}: column {name!r}: an altitude breakpoint is named "
                            f"alt_m, alt_km or alt_ft (geodetic altitude)")
        if j >= nb and name in BREAKPOINTS:
            raise CaseError(f"{label}: column {name!r}: a breakpoint column after the "
                            f"coefficient column {hdr[nb]!r}; breakpoint columns come first")
        if j >= nb and _output(name, axes) is None:
            acc = [*BREAKPOINTS, *_coefficient_names(axes)]
            raise CaseError(f"{label}: column {name!r}: not a breakpoint or a {axes}-axes "
                            f"coefficient{hint(name, acc)}; breakpoints: "
                            f"{', '.join(BREAKPOINTS)}; coefficients: "
                            f"{', '.join(_coefficient_names(axes))}")
    if not 1 <= nb <= 4:
        raise CaseError(f"{label}: {nb} breakpoint columns; a deck has 1 to 4 (from "
                        f"{', '.join(BREAKPOINTS)}), first in the header")
    if nb == len(hdr):
        raise CaseError(f"{label}: no coefficient columns after the breakpoints")
    variables = [BREAKPOINTS[h][0] for h in hdr[:nb]]
    for j, v in enumerate(variables):
        if variables.index(v) != j:
            raise CaseError(f"{label}: column {hdr[j]!r}: the variable {v!r} of column "
                            f"{hdr[variables.index(v)]!r} again")
    outputs = [_output(h, axes) for h in hdr[nb:]]
    for j, o in enumerate(outputs):
        if outputs.index(o) != j:
            raise CaseError(f"{label}: column {hdr[nb + j]!r}: the same coefficient as "
                            f"column {hdr[nb + outputs.index(o)]!r}")
    num = np.array([[_df.cell_number(data, ln, cells, j) for j in range(len(hdr))]
                    for ln, cells in data.rows])
    lines = [ln for ln, _ in data.rows]
    breaks = _grid(num[:, :nb], hdr[:nb], lines, label, head_line)
    values = num[:, nb:].reshape(*(len(b) for b in breaks), len(outputs))
    si = [b * BREAKPOINTS[h][1] for b, h in zip(breaks, hdr[:nb])]
    try:
        return CoefficientTable.create(si, values, variables, outputs, axes=axes,
                                       method=method, source=label), extrapolate
    except ValueError as e:
        raise CaseError(str(e)) from None


def _grid(X, names, lines, label, head_line) -> list:
    """The breakpoints of rows ``X`` (r, d) that must run through the full grid in order."""
    for r in range(1, X.shape[0]):
        diff = np.nonzero(X[r] != X[r - 1])[0]
        if diff.size == 0:
            raise CaseError(f"{label}: row {lines[r]}: the same breakpoints as row "
                            f"{lines[r - 1]} ({_point(names, X[r])})")
        j = diff[0]  # the first column that changes must increase (lexicographic order)
        if X[r, j] < X[r - 1, j]:
            raise CaseError(
                f"{label}: row {lines[r]}, column {names[j]!r}: {X[r, j]:g} after "
                f"{X[r - 1, j]:g}: breakpoints must increase (every combination once, "
                f"the first column slowest, each increasing)")
    breaks = [np.unique(X[:, j]) for j in range(X.shape[1])]
    shape = tuple(len(b) for b in breaks)
    total = int(np.prod(shape))
    for r in range(total):
        want = np.array([b[i] for b, i in zip(breaks, np.unravel_index(r, shape))])
        if r >= X.shape[0] or np.any(X[r] != want):
            at = f"row {lines[r]}" if r < X.shape[0] else f"after row {lines[-1]}"
            j = int(np.nonzero(X[r] != want)[0][0]) if r < X.shape[0] else 0
            raise CaseError(
                f"{label}: {at}, column {names[j]!r}: a ragged grid: no row for "
                f"{_point(names, want)} ({X.shape[0]} rows for a grid of "
                f"{' x '.join(map(str, shape))} = {total} points; a deck needs every "
                f"combination of its breakpoint values)")
    return breaks


def _point(names, x) -> str:
    return ", ".join(f"{n}={v:g}" for n, v in zip(names, x))


def write_csv_deck(path, breakpoints: dict, coefficients: dict, *, axes="body",
                   method=None, comment: str = "") -> None:
    """Write a long-format CSV deck (the inverse of :func:`read_csv_deck`).

    ``breakpoints``: ``{column name: 1-D nodes}`` in file units; ``coefficients``:
    ``{column name: array of the grid's shape}``. For making decks from models or data.
    """
    import itertools

    names = list(breakpoints)
    grids = [np.asarray(breakpoints[n], float) for n in names]
    shape = tuple(len(g) for g in grids)
    cols = {k: np.asarray(v, float).reshape(shape) for k, v in coefficients.items()}
    with open(path, "w", encoding="utf-8", newline="") as fh:
        for line in comment.splitlines():
            fh.write(f"# {line}\n")
        fh.write(f"# axes = {axes}\n")
        if method:
            fh.write(f"# method = {method}\n")
        fh.write(",".join([*names, *cols]) + "\n")
        for idx in itertools.product(*(range(n) for n in shape)):
            row = [repr(float(g[i])) for g, i in zip(grids, idx)]
            row += [repr(float(c[idx])) for c in cols.values()]
            fh.write(",".join(row) + "\n")


def load_deck(t: Table) -> TableAero:
    """``[aero] model = "table"``: the files of ``file``, the settings of the table."""
    from sixdof_jax.io import jsbsim

    axes = t.string("axes", choices=AXES) if t.has("axes") else None
    method = t.string("method", choices=METHODS) if t.has("method") else None
    extrapolate = (t.string("extrapolate", choices=EXTRAPOLATE) if t.has("extrapolate")
                   else None)
    unsupported = t.string("unsupported", default="error", choices=("error", "skip"))
    tables, file_extrapolate = [], []
    names = _df.file_list(t, "file")
    for i, name in enumerate(names):
        if name in names[:i]:
            raise t.error("file", f"{name!r} given twice (its coefficients would count twice)")
    for name in names:
        p = _df.resolve(t, "file", name)
        if p.suffix.lower() == ".xml":
            if axes is not None:
                raise t.error("axes", "a JSBSim file declares its axes per <axis>; drop axes")
            tables.extend(jsbsim.read_jsbsim(p, name, method=method, unsupported=unsupported))
            continue
        table, ext = _read_deck(p, name, axes, method)
        tables.append(table)
        file_extrapolate.append(ext)
    chosen = {e for e in file_extrapolate if e is not None}
    if extrapolate is None:
        if len(chosen) > 1:
            raise t.error("extrapolate", f"the files choose different extrapolations "
                                         f"({', '.join(sorted(chosen))}); choose one here")
        extrapolate = chosen.pop() if chosen else "clamp"
    return TableAero(tables=tuple(tables), extrapolate=extrapolate)


@register("aero", "table", keys=["file", "axes", "method", "extrapolate", "unsupported"])
def _aero_table(t: Table):
    return load_deck(t)
