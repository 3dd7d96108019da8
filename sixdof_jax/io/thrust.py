"""Thrust-curve files and the ``[thrust]`` table of a case file (``docs/propulsion.md``).

A thrust file is a CSV with a header line; lines starting with ``#`` and blank lines are
skipped. Two kinds, told apart by their columns (SI units in the names):

* a **time curve**: ``t_s`` (time since ignition, ≥ 0, strictly increasing), ``thrust_N``
  (≥ 0), optionally ``mdot_kg_s`` (mass flow out, ≥ 0; else ``[thrust] Isp_s`` gives it as
  ``F/(g0 Isp)``) and ``p_e_Pa`` (nozzle-exit pressure per row, else ``[thrust] p_e_Pa``);
* a **Mach/altitude table** in long format: breakpoint columns ``mach`` and/or ``alt_m``,
  then ``thrust_N``; every combination of the breakpoints exactly once (any row order).

Every error is one line naming the file, the row (the data row, first after the header
being 1, and its line in the file) and the column. Nothing is evaluated: numbers are read
with ``float``.
"""

from __future__ import annotations

import csv
import io
import math
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sixdof_jax.core.propulsion import PropelledVehicle, ThrustCurve, ThrustTable
from sixdof_jax.env.planet import G0
from sixdof_jax.io.reader import SLUG_FT2, SLUG_KG, CaseError, Table, f64, hint

__all__ = ["ThrustData", "read_thrust_csv", "parse_thrust_csv", "propelled_vehicle",
           "list_thrust_curves", "THRUST_KEYS", "TIME_COLUMNS", "TABLE_COLUMNS"]

TIME_COLUMNS = ("t_s", "thrust_N", "mdot_kg_s", "p_e_Pa")
TABLE_COLUMNS = ("mach", "alt_m", "thrust_N")
#: the keys of the ``[thrust]`` table
THRUST_KEYS = ("file", "Isp_s", "mdot_kg_s", "A_e_m2", "p_e_Pa", "direction_B", "r_B_m",
               "t_ignition_s")
_DRY = {"m_dry_kg": 1.0, "m_dry_slug": SLUG_KG}
_I_DRY = {"I_dry_B_kg_m2": 1.0, "I_dry_B_slug_ft2": SLUG_FT2}
_NOT_WITH_THRUST = ("mdot_kg_s", "Idot_B_kg_m2_s", "t_ref_s")
_NONNEG = ("t_s", "thrust_N", "mdot_kg_s", "p_e_Pa", "mach")


class ThrustData(NamedTuple):
    """A parsed thrust file: ``columns`` maps each column name to its values (file order for a
    time curve; for a table, ``mach``/``alt_m`` hold the sorted breakpoints and ``thrust_N``
    the grid, shape (n_M,), (n_h,) or (n_M, n_h))."""

    kind: str  #: "time" or "table"
    columns: dict
    source: str


def _thrust_dir():
    return resources.files("sixdof_jax") / "data" / "thrust"


def list_thrust_curves() -> list[str]:
    """Names of the thrust files shipped in ``sixdof_jax/data/thrust`` (without ``.csv``)."""
    return sorted(p.name[:-4] for p in _thrust_dir().iterdir() if p.name.endswith(".csv"))


def read_thrust_csv(path: str | Path) -> ThrustData:
    """Read and validate a thrust file (module docstring). Raises :class:`CaseError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise CaseError(f"{p}: not UTF-8 text (byte offset {e.start}); a thrust file is a "
                        f"UTF-8 CSV (docs/propulsion.md)") from None
    except OSError as e:
        raise CaseError(f"{p}: cannot read: {e}") from None
    return parse_thrust_csv(text, source=str(p))


def parse_thrust_csv(text: str, *, source: str = "<thrust>") -> ThrustData:
    """As :func:`read_thrust_csv`, from the text of a CSV file."""
    numbered = [(i + 1, ln) for i, ln in enumerate(io.StringIO(text))
                if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise CaseError(f"{source}: no header line (want columns t_s, thrust_N[, mdot_kg_s, "
                        f"p_e_Pa] or mach and/or alt_m, thrust_N)")
    try:
        rows = list(csv.reader([ln for _, ln in numbered]))
    except csv.Error as e:
        raise CaseError(f"{source}: not a CSV file of numbers ({e})") from None
    header = [h.strip() for h in rows[0]]
    hline = numbered[0][0]
    accepted = TIME_COLUMNS if "t_s" in header else TABLE_COLUMNS
    if "t_s" in header and any(h in header for h in ("mach", "alt_m")):
        raise CaseError(f"{source}, line {hline}: columns t_s and mach/alt_m together; a "
                        f"thrust file is a time curve or a Mach/altitude table, not both")
    for col, h in enumerate(header, 1):
        if h not in accepted:
            raise CaseError(f"{source}, line {hline}, column {col}: unknown column {h!r}"
                            f"{hint(h, (*TIME_COLUMNS, *TABLE_COLUMNS))}; accepted: "
                            f"{', '.join(TIME_COLUMNS)} (a time curve) or "
                            f"{', '.join(TABLE_COLUMNS)} (a table)")
        if header.count(h) > 1:
            raise CaseError(f"{source}, line {hline}: column {h!r} appears more than once")
    kind = "time" if "t_s" in header else "table"
    need = ["t_s", "thrust_N"] if kind == "time" else ["thrust_N"]
    missing = [c for c in need if c not in header]
    if kind == "table" and not any(h in header for h in ("mach", "alt_m")):
        missing.insert(0, "t_s or mach and/or alt_m")
    if missing:
        raise CaseError(f"{source}, line {hline}: missing column(s) {', '.join(missing)}")
    data = np.empty((len(rows) - 1, len(header)))
    for r, (row, (line, _)) in enumerate(zip(rows[1:], numbered[1:]), 1):
        where = f"{source}, row {r} (line {line})"
        if len(row) != len(header):
            raise CaseError(f"{where}: {len(row)} cells, the header has {len(header)}")
        for c, (h, cell) in enumerate(zip(header, row)):
            data[r - 1, c] = _cell(cell, f"{where}, column {h}", h)
    if data.shape[0] < 2:
        raise CaseError(f"{source}: {data.shape[0]} data row(s); a thrust file needs at "
                        f"least 2")
    cols = {h: data[:, c] for c, h in enumerate(header)}
    lines = [ln for ln, _ in numbered[1:]]
    if kind == "time":
        t = cols["t_s"]
        for r in range(1, len(t)):
            if not t[r] > t[r - 1]:
                raise CaseError(f"{source}, row {r + 1} (line {lines[r]}), column t_s: "
                                f"{float(t[r])!r} is not after the previous row's "
                                f"{float(t[r - 1])!r} "
                                f"(times must increase strictly)")
        return ThrustData("time", cols, source)
    return ThrustData("table", _grid(cols, [h for h in ("mach", "alt_m") if h in cols],
                                     lines, source), source)


def _cell(text: str, where: str, col: str) -> float:
    s = text.strip()
    if s == "":
        raise CaseError(f"{where}: blank; every cell of a thrust file is a number")
    try:
        v = float(s)
    except ValueError:
        raise CaseError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise CaseError(f"{where}: {text!r} is not a finite number")
    if col in _NONNEG and v < 0:
        what = ("is negative; times are seconds since ignition, >= 0" if col == "t_s"
                else "is negative; it must be >= 0")
        raise CaseError(f"{where}: {v!r} {what}")
    return v


def _grid(cols: dict, axes: list, lines: list, source: str) -> dict:
    """The long-format table as sorted breakpoints and a thrust grid."""
    bps = [np.unique(cols[a]) for a in axes]
    for a, bp in zip(axes, bps):
        if bp.size < 2:
            raise CaseError(f"{source}, column {a}: {bp.size} distinct value(s); a table "
                            f"axis needs at least 2 breakpoints")
    idx = [np.searchsorted(bp, cols[a]) for a, bp in zip(axes, bps)]
    shape = tuple(bp.size for bp in bps)
    F = np.full(shape, np.nan)
    seen = np.zeros(shape, dtype=int)
    for r in range(len(lines)):
        k = tuple(int(ix[r]) for ix in idx)
        if seen[k]:
            at = ", ".join(f"{a} = {float(cols[a][r])!r}" for a in axes)
            raise CaseError(f"{source}, row {r + 1} (line {lines[r]}), column "
                            f"{' / '.join(axes)}: {at} is given twice (first in row "
                            f"{seen[k]}); each breakpoint combination appears once")
        seen[k] = r + 1
        F[k] = cols["thrust_N"][r]
    if not seen.all():
        k = np.argwhere(seen == 0)[0]
        at = ", ".join(f"{a} = {float(bp[i])!r}" for a, bp, i in zip(axes, bps, k))
        raise CaseError(f"{source}, column thrust_N: no row for {at}; a table gives every "
                        f"combination of its breakpoints ({' x '.join(map(str, shape))} "
                        f"rows), got {len(lines)}")
    return {**dict(zip(axes, bps)), "thrust_N": F}


# ---------------------------------------------------------------------------------------------
# [thrust]


def _thrust_file(t: Table, case_file: str | None) -> ThrustData:
    name = t.string("file")
    p = Path(name)
    if p.suffix == ".csv":
        base = Path(case_file).parent if case_file else Path(".")
        p = p if p.is_absolute() else base / p
        if not p.is_file():
            raise t.error("file", f"no thrust file {str(p)!r}")
        return read_thrust_csv(p)
    shipped = _thrust_dir() / f"{name}.csv"
    if not shipped.is_file():
        names = list_thrust_curves()
        raise t.error("file", f"{name!r} is not a shipped thrust curve{hint(name, names)}; "
                              f"shipped: {', '.join(names) or 'none'}, or give a path to a "
                              f".csv")
    return read_thrust_csv(Path(str(shipped)))


def _unit_vector(t: Table, key: str, default) -> np.ndarray:
    if not t.has(key):
        return np.asarray(default, float)
    v = t.array(key, [(3,)])
    n = float(np.linalg.norm(v))
    if not n > 0.0:
        raise t.error(key, f"must be a non-zero direction, got {t.data[key]!r}")
    return v / n


def propelled_vehicle(t: Table, vt: Table, *, t0: float = 0.0,
                      case_file: str | None = None) -> PropelledVehicle:
    """``[thrust]`` with the ``[vehicle]`` table ``vt``: the vehicle with its motor.

    ``m_dry_kg`` | ``m_dry_slug`` and ``I_dry_B_kg_m2`` | ``I_dry_B_slug_ft2`` of ``[vehicle]``
    are the burnout mass and inertia; a time curve's dry mass defaults to ``m − ∫ṁ``.
    """
    from sixdof_jax.io import builders

    t.allow(THRUST_KEYS)
    for k in _NOT_WITH_THRUST:
        if vt.has(k):
            raise vt.error(k, "not with a [thrust] table: the motor gives the mass flow and "
                              "its end (give m_dry_kg and I_dry_B_kg_m2 for burnout)")
    dry = {**_DRY, **_I_DRY}
    base = builders.vehicle(Table(vt.source, vt.name,
                                  {k: v for k, v in vt.data.items() if k not in dry}))
    data = _thrust_file(t, case_file)
    c = data.columns
    geom = dict(A_e_m2=f64(t.number("A_e_m2", default=0.0, nonneg=True)),
                e_B=f64(_unit_vector(t, "direction_B", [1.0, 0.0, 0.0])),
                r_B_m=f64(t.array("r_B_m", [(3,)]) if t.has("r_B_m") else np.zeros(3)),
                t_ign_s=f64(t.number("t_ignition_s", default=t0)))
    if "p_e_Pa" in c and t.has("p_e_Pa"):
        raise t.error("p_e_Pa", f"given twice: {data.source} has a p_e_Pa column")
    p_e = c["p_e_Pa"] if "p_e_Pa" in c else t.number("p_e_Pa", default=0.0, nonneg=True)
    if data.kind == "time":
        if ("mdot_kg_s" in c) == t.has("Isp_s"):
            raise t.error("Isp_s", f"give the mass flow one way: an mdot_kg_s column in "
                                   f"{data.source} or Isp_s here (mdot = F/(g0 Isp)), "
                                   f"{'not both' if t.has('Isp_s') else 'neither is given'}")
        if t.has("mdot_kg_s"):
            raise t.error("mdot_kg_s", "a constant mass flow is for a Mach/altitude table; a "
                                       "time curve takes an mdot_kg_s column or Isp_s")
        mdot = (c["mdot_kg_s"] if "mdot_kg_s" in c
                else c["thrust_N"] / (G0 * t.number("Isp_s", positive=True)))
        motor = ThrustCurve(t_s=f64(c["t_s"]), F_N=f64(c["thrust_N"]), mdot_kg_s=f64(mdot),
                            p_e_Pa=f64(p_e), **geom)
    else:
        if t.has("Isp_s"):
            raise t.error("Isp_s", "a Mach/altitude table takes a constant mdot_kg_s (its "
                                   "mass flow cannot follow the thrust of a state it does "
                                   "not know yet); a time curve takes Isp_s")
        mdot = t.number("mdot_kg_s", required=True, positive=True)
        motor = ThrustTable(F_N=f64(c["thrust_N"]), mdot_kg_s=f64(mdot),
                            mach=f64(c["mach"]) if "mach" in c else None,
                            alt_m=f64(c["alt_m"]) if "alt_m" in c else None,
                            p_e_Pa=f64(p_e), **geom)
    return _with_dry(vt, base, motor, data)


def _with_dry(vt: Table, base, motor, data: ThrustData) -> PropelledVehicle:
    m = float(base.m_kg)
    total = float(motor.total())
    dk, m_dry = vt.alternatives(_DRY, positive=True)
    if m_dry is None:
        if not math.isfinite(total):
            raise vt.error("m_dry_kg | m_dry_slug", "missing: a Mach/altitude thrust table "
                                                    "burns until the dry mass")
        m_dry = m - total
        if not m_dry > 0.0:
            raise vt.error("m_kg", f"= {m!r} kg, but {data.source} burns {total:.6g} kg of "
                                   f"propellant: the mass must exceed it")
    if not m_dry < m:
        raise vt.error(dk, f"must be < m_kg = {m!r} with a [thrust] motor, got {m_dry!r}")
    if total < (m - m_dry) * (1.0 - 1e-6):
        raise vt.error(dk, f"= {m_dry!r} kg, but {data.source} burns only {total:.6g} kg "
                           f"(the integral of its mass flow), so the mass would end at "
                           f"{m - total:.6g} kg, never at the dry mass; set {dk} = "
                           f"{m - total:.6g} or leave it out")
    ik, I_dry = vt.array_alternatives(_I_DRY, [(3,), (3, 3)], what="inertia")
    if I_dry is not None:
        from sixdof_jax.core.vehicle import VehicleError, _inertia

        try:
            I_dry = _inertia(ik, I_dry)
        except VehicleError as e:
            raise vt.error(ik, e.msg) from None
    return PropelledVehicle.from_vehicle(base, motor, m_dry, I_dry)
