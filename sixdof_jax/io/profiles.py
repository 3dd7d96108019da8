"""Atmosphere profiles from CSV: ``[atmosphere] model = "table"`` and ``[wind] model = "table"``.

One CSV file holds a profile in geometric altitude, one row per altitude, strictly
increasing (``docs/decks.md``)::

    # relative_to = none       (settings above the header: relative_to, method)
    alt_m,T_K,p_Pa,rho_kg_m3,wind_north_m_s,wind_east_m_s
    0,288.15,101325,1.225,0,5
    1000,281.65,89876.3,1.11166,1,7
    ...

Columns: the altitude first (``alt_m`` | ``alt_ft`` | ``alt_km``); absolute profiles
``T_K``, ``p_Pa``, ``rho_kg_m3`` (two or three) or perturbations of US 1976 ``dT_K``,
``dp_rel``, ``drho_rel`` (``relative_to = "us76"``); winds (the NED velocity the air moves
to) ``wind_north_m_s``, ``wind_east_m_s``, ``wind_down_m_s`` (absent ones zero), or
meteorological ``wind_speed_m_s`` with ``wind_from_deg`` (the direction it blows from,
clockwise from north). The same file may serve ``[atmosphere]`` and ``[wind]``; each reads
its own columns. Every problem is one :class:`CaseError` line naming file, row (its line
number) and column.
"""

from __future__ import annotations

import numpy as np

from sixdof_jax.env.atmosphere import R_US76_J_KGK
from sixdof_jax.env.atmosphere_table import METHODS, RELATIVE_TO, TableAtmosphere, TableWind
from sixdof_jax.io import datafiles as _df
from sixdof_jax.io.builders import register
from sixdof_jax.io.reader import FT_M, CaseError, Table, hint

__all__ = ["read_profile", "ALTITUDES", "THERMO", "WINDS"]

ALTITUDES = {"alt_m": 1.0, "alt_ft": FT_M, "alt_km": 1000.0}
THERMO = ("T_K", "p_Pa", "rho_kg_m3", "dT_K", "dp_rel", "drho_rel")
WINDS = ("wind_north_m_s", "wind_east_m_s", "wind_down_m_s", "wind_speed_m_s",
         "wind_from_deg")
_META_KEYS = ("relative_to", "method")


def read_profile(path, label: str) -> tuple[dict, dict]:
    """``(columns, settings)``: each column's values (altitude as ``h_m`` in metres) and the
    file's ``# key = value`` settings."""
    data = _df.read_csv(path, label, meta_keys=_META_KEYS)
    hdr = data.header
    if hdr[0] not in ALTITUDES:
        raise CaseError(f"{label}: column {hdr[0]!r}: the first column is the altitude, "
                        f"one of {', '.join(ALTITUDES)}")
    known = (*THERMO, *WINDS)
    for name in hdr[1:]:
        if name in ALTITUDES:
            raise CaseError(f"{label}: column {name!r}: a second altitude column (the first "
                            f"is {hdr[0]!r})")
        if name not in known:
            raise CaseError(f"{label}: column {name!r}: not a profile column"
                            f"{hint(name, known)}; accepted: {', '.join(known)} after "
                            f"the altitude")
    num = np.array([[_df.cell_number(data, ln, cells, j) for j in range(len(hdr))]
                    for ln, cells in data.rows])
    h = num[:, 0] * ALTITUDES[hdr[0]]
    for r in range(1, len(h)):
        if not h[r] > h[r - 1]:
            raise CaseError(f"{label}: row {data.rows[r][0]}, column {hdr[0]!r}: "
                            f"{num[r, 0]:g} after {num[r - 1, 0]:g}: altitudes must be "
                            f"strictly increasing (sort the profile)")
    if len(h) < 2:
        raise CaseError(f"{label}: one altitude; a profile needs at least 2")
    cols = {"h_m": h, **{name: num[:, j] for j, name in enumerate(hdr) if j > 0}}
    for name in ("T_K", "p_Pa", "rho_kg_m3", "wind_speed_m_s"):
        if name in cols and not np.all(cols[name] > 0.0 if name != "wind_speed_m_s"
                                       else cols[name] >= 0.0):
            r = int(np.argmin(cols[name] > 0.0 if name != "wind_speed_m_s"
                              else cols[name] >= 0.0))
            raise CaseError(f"{label}: row {data.rows[r][0]}, column {name!r}: "
                            f"{cols[name][r]:g} must be {'>= 0' if 'wind' in name else '> 0'}")
    for name in ("dp_rel", "drho_rel"):
        if name in cols and not np.all(cols[name] > -1.0):
            r = int(np.argmin(cols[name] > -1.0))
            raise CaseError(f"{label}: row {data.rows[r][0]}, column {name!r}: "
                            f"{cols[name][r]:g} must be > -1 (a relative change)")
    settings = {"relative_to": _df.meta_choice(data, "relative_to", RELATIVE_TO, None),
                "method": _df.meta_choice(data, "method", METHODS, None)}
    return cols, settings


def _one_file(t: Table):
    v = t.data.get("file")
    if not isinstance(v, str) or not v:
        raise t.error("file", f"must be one file name (a CSV profile), got {v!r}")
    return v, _df.resolve(t, "file", v)


@register("atmosphere", "table", keys=["file", "relative_to", "method", "gamma", "R_J_kgK"])
def _atmosphere_table(t: Table) -> TableAtmosphere:
    name, p = _one_file(t)
    cols, settings = read_profile(p, name)
    rel = (t.string("relative_to", choices=RELATIVE_TO) if t.has("relative_to")
           else settings["relative_to"] or "none")
    method = (t.string("method", choices=METHODS) if t.has("method")
              else settings["method"] or "linear")
    want = ("T_K", "p_Pa", "rho_kg_m3") if rel == "none" else ("dT_K", "dp_rel", "drho_rel")
    wrong = [k for k in THERMO if k in cols and k not in want]
    if wrong:
        other = "us76" if rel == "none" else "none"
        raise CaseError(f"{name}: column {wrong[0]!r}: not a profile of relative_to = "
                        f"{rel!r} (it takes {', '.join(want)}; {wrong[0]} needs relative_to "
                        f"= {other!r})")
    given = {k: cols[k] for k in want if k in cols}
    if rel == "none" and len(given) < 2:
        raise CaseError(f"{name}: {len(given)} of the columns T_K, p_Pa, rho_kg_m3; an "
                        f"absolute profile needs two or three (or set relative_to = \"us76\" "
                        f"for dT_K, dp_rel, drho_rel)")
    if rel == "us76" and not given:
        raise CaseError(f"{name}: none of dT_K, dp_rel, drho_rel, the perturbations of "
                        f"relative_to = \"us76\"")
    gamma = t.number("gamma", default=1.4, positive=True)
    R = t.number("R_J_kgK", default=R_US76_J_KGK, positive=True)
    try:
        return TableAtmosphere.create(cols["h_m"], relative_to=rel, method=method,
                                      gamma=gamma, R_J_kgK=R, **given)
    except ValueError as e:
        raise CaseError(f"{name}: {e}") from None


@register("wind", "table", keys=["file", "method"])
def _wind_table(t: Table) -> TableWind:
    name, p = _one_file(t)
    cols, settings = read_profile(p, name)
    method = (t.string("method", choices=METHODS) if t.has("method")
              else settings["method"] or "linear")
    h = cols["h_m"]
    polar = [k for k in ("wind_speed_m_s", "wind_from_deg") if k in cols]
    ned = [k for k in WINDS[:3] if k in cols]
    if polar and (len(polar) == 1 or set(ned) & set(WINDS[:2])):
        raise CaseError(f"{name}: give the wind as wind_speed_m_s with wind_from_deg, or as "
                        f"wind_north_m_s, wind_east_m_s (not a mix); got "
                        f"{', '.join(polar + ned)}")
    if not polar and not ned:
        raise CaseError(f"{name}: no wind columns (wind_north_m_s, wind_east_m_s, "
                        f"wind_down_m_s, or wind_speed_m_s with wind_from_deg)")
    zero = np.zeros_like(h)
    if polar:
        d = np.radians(cols["wind_from_deg"])
        vN, vE = -cols["wind_speed_m_s"] * np.cos(d), -cols["wind_speed_m_s"] * np.sin(d)
    else:
        vN, vE = cols.get("wind_north_m_s", zero), cols.get("wind_east_m_s", zero)
    v = np.stack([vN, vE, cols.get("wind_down_m_s", zero)], axis=1)
    return TableWind.create(h, v, method=method)

