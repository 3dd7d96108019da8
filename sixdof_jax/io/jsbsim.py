"""JSBSim aerodynamics XML: the ``<function>`` terms that map onto our coefficients.

What is read (``docs/decks.md`` says the same, with an example): the ``<aerodynamics>``
element (the root, or inside ``<fdm_config>``), its ``<axis>`` elements and in each its
``<function>`` elements of the form ``<product>`` of

* the dynamic pressure ``aero/qbar-psf`` and the area ``metrics/Sw-sqft``, or their
  product ``aero/qbar-area`` (required: a force ``q S C``), and for a moment the length ``metrics/bw-ft`` (ROLL, YAW) or
  ``metrics/cbarw-ft`` (PITCH), so the product is ``q S L C`` with our C;
* optionally a rate factor: ``aero/bi2vel`` (b/2V) with ``velocities/p-aero-rad_sec`` or
  ``velocities/r-aero-rad_sec`` (also ``p-rad_sec``, ``r-rad_sec``), ``aero/ci2vel`` (c̄/2V)
  with ``velocities/q-aero-rad_sec`` (or ``q-rad_sec``): a damping derivative times p̂, q̂ or
  r̂ (which body rates, air-relative or inertial, is the case's ``[aero] rates``); or
  ``aero/alpha-rad`` or ``aero/beta-rad``: a derivative times α or β;
* ``<value>`` constants (multiplied in), and at most one ``<table>`` of 1 to 3 independent
  variables among ``velocities/mach``, ``aero/alpha-rad``, ``aero/alpha-deg``,
  ``aero/beta-rad``, ``aero/beta-deg``, ``aero/Re``, ``position/h-sl-meters``,
  ``position/h-sl-ft`` (altitude, read as geodetic) (rows, columns, ``breakPoint`` tables).

Axes: ``DRAG SIDE LIFT`` (wind axes; drag and lift positive against x_W and z_W),
``AXIAL SIDE NORMAL`` or ``X Y Z`` (body; X and Z are forward and down, so C_A = −X,
C_N = −Z) and ``ROLL PITCH YAW`` (body moments). Refused, with the function named: any other
property (control surfaces ``fcs/...``, ground effect, ``aero/qbarUW-psf``...), an
operation other than ``<product>`` (``<sum>``, ``<quotient>``...), a table lookup by name,
an ``<axis>`` with a ``frame`` other than BODY, ``SIDE`` with both the wind and the body
forces. ``unsupported = "skip"`` drops refused functions with a warning listing them
instead. JSBSim holds its tables' end values outside their range: our ``clamp``.

Parsed with :mod:`xml.etree.ElementTree` (no external entities; the file's own
``<!ENTITY`` declarations are refused, so no entity expansion): for local files.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET

import numpy as np

from sixdof_jax.aero.table import CoefficientTable
from sixdof_jax.io.datafiles import read_text
from sixdof_jax.io.reader import CaseError

__all__ = ["read_jsbsim", "TABLE_VARIABLES"]

#: JSBSim property of a table's independent variable -> (our variable, scale to SI)
TABLE_VARIABLES = {"velocities/mach": ("mach", 1.0), "aero/alpha-rad": ("alpha", 1.0),
                   "aero/alpha-deg": ("alpha", math.pi / 180.0),
                   "aero/beta-rad": ("beta", 1.0), "aero/beta-deg": ("beta", math.pi / 180.0),
                   "aero/Re": ("Re", 1.0), "position/h-sl-meters": ("alt", 1.0),
                   "position/h-sl-ft": ("alt", 0.3048)}
_RATE = {"velocities/p-aero-rad_sec": ("p_hat", "aero/bi2vel"),
         "velocities/p-rad_sec": ("p_hat", "aero/bi2vel"),
         "velocities/r-aero-rad_sec": ("r_hat", "aero/bi2vel"),
         "velocities/r-rad_sec": ("r_hat", "aero/bi2vel"),
         "velocities/q-aero-rad_sec": ("q_hat", "aero/ci2vel"),
         "velocities/q-rad_sec": ("q_hat", "aero/ci2vel")}
_ANGLE = {"aero/alpha-rad": "alpha", "aero/beta-rad": "beta"}
_REFERENCE = {"aero/qbar-psf", "metrics/Sw-sqft", "metrics/bw-ft", "metrics/cbarw-ft",
              "aero/bi2vel", "aero/ci2vel"}
#: axis -> (axes, slot, sign, the length its product needs)
_AXES = {"DRAG": ("wind", "C_D", 1.0, None), "LIFT": ("wind", "C_L", 1.0, None),
         "AXIAL": ("body", "C_A", 1.0, None), "NORMAL": ("body", "C_N", 1.0, None),
         "X": ("body", "C_A", -1.0, None), "Y": ("body", "C_Y", 1.0, None),
         "Z": ("body", "C_N", -1.0, None),
         "ROLL": ("body", "C_LL", 1.0, "metrics/bw-ft"),
         "PITCH": ("body", "C_M", 1.0, "metrics/cbarw-ft"),
         "YAW": ("body", "C_LN", 1.0, "metrics/bw-ft")}


class _Refused(Exception):
    pass


def read_jsbsim(path, label: str, *, method=None, unsupported: str = "error") -> list:
    """The :class:`CoefficientTable` of each readable function of a JSBSim aerodynamics file.

    ``unsupported``: ``"error"`` (a refused function is a :class:`CaseError` naming it) or
    ``"skip"`` (dropped, with one warning listing them all).
    """
    text = read_text(path, label)
    if "<!ENTITY" in text:
        raise CaseError(f"{label}: declares XML entities (<!ENTITY); refused (a JSBSim "
                        f"aerodynamics file needs none)")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise CaseError(f"{label}: not well-formed XML: {e}") from None
    aero = root if root.tag == "aerodynamics" else root.find(".//aerodynamics")
    if aero is None:
        raise CaseError(f"{label}: no <aerodynamics> element")
    axis_names = [a.get("name", "").upper() for a in aero.findall("axis")]
    side_axes = "wind" if {"DRAG", "LIFT"} & set(axis_names) else "body"
    if side_axes == "wind" and {"AXIAL", "NORMAL", "X", "Z"} & set(axis_names):
        raise CaseError(f"{label}: mixes wind-axis forces (DRAG, LIFT) with body-axis ones "
                        f"(AXIAL, NORMAL, X, Z): SIDE would be ambiguous")
    out, skipped = [], []
    for ax in aero.findall("axis"):
        name = ax.get("name", "").upper()
        for k, fn in enumerate(ax.findall("function")):
            fname = fn.get("name") or f"function {k + 1}"
            where = f"{label}: <axis name=\"{name}\"> <function name=\"{fname}\">"
            try:
                if ax.get("frame", "BODY").upper() != "BODY":
                    raise _Refused(f"axis frame {ax.get('frame')!r} (only BODY is read)")
                if name == "SIDE":
                    spec = (side_axes, "C_Y", 1.0, None)
                elif name in _AXES:
                    spec = _AXES[name]
                else:
                    raise _Refused(f"axis {name!r} is not one of SIDE, "
                                   f"{', '.join(_AXES)}")
                out.append(_function(fn, spec, method or "linear", where))
            except _Refused as e:
                if unsupported == "error":
                    raise CaseError(f"{where}: {e}; refused ([aero] unsupported = \"skip\" "
                                    f"drops such functions)") from None
                skipped.append(f"{name}/{fname} ({e})")
    if skipped:
        warnings.warn(f"{label}: skipped {len(skipped)} JSBSim functions: "
                      + "; ".join(skipped), stacklevel=2)
    if not out:
        raise CaseError(f"{label}: no function that maps onto our coefficients")
    return out


def _function(fn, spec, method, where) -> CoefficientTable:
    axes, slot, sign, length = spec
    kids = list(fn)
    kids = [c for c in kids if c.tag != "description"]
    if len(kids) != 1 or kids[0].tag != "product":
        raise _Refused(f"the function is {' '.join('<' + c.tag + '>' for c in kids) or 'empty'}"
                       f"; only a single <product> is read")
    props, values, tables = [], [], []
    for c in kids[0]:
        if c.tag == "property":
            props.append((c.text or "").strip())
        elif c.tag == "value":
            try:
                values.append(float((c.text or "").strip()))
            except ValueError:
                raise _Refused(f"<value> {c.text!r} is not a number") from None
        elif c.tag == "table":
            tables.append(c)
        elif c.tag != "description":
            raise _Refused(f"<{c.tag}> inside the product (only <property>, <value>, <table>)")
    if len(tables) > 1:
        raise _Refused("more than one <table> in the product")
    factor = None
    rest = set(props)
    for p in props:
        if p in _RATE:
            factor, need = _RATE[p]
            if need not in rest:
                raise _Refused(f"{p} without {need}")
            rest -= {p, need}
        elif p in _ANGLE and factor is None:
            factor = _ANGLE[p]
            rest.discard(p)
    if "aero/qbar-area" in rest:  # JSBSim's q S in one property
        rest = (rest - {"aero/qbar-area"}) | {"aero/qbar-psf", "metrics/Sw-sqft"}
    needed = {"aero/qbar-psf", "metrics/Sw-sqft"} | ({length} if length else set())
    if not needed <= rest:
        raise _Refused(f"the product lacks {', '.join(sorted(needed - rest))} (a coefficient "
                       f"is read from q S C or q S L C)")
    extra = rest - needed
    if extra:
        bad = sorted(extra - _REFERENCE) or sorted(extra)
        raise _Refused(f"property {', '.join(bad)} is not read")
    scale = sign * float(np.prod(values)) if values else sign
    out = [f"{slot}*{factor}" if factor else slot]
    if not tables:  # a constant: one table in Mach over every Mach number
        return CoefficientTable.create([np.array([0.0, 1.0e6])], np.full((2, 1), scale),
                                       ["mach"], out, axes=axes, method="linear",
                                       source=where)
    breaks, variables, vals = _table(tables[0], where)
    try:
        return CoefficientTable.create(breaks, scale * vals, variables, out, axes=axes,
                                       method=method, source=where)
    except ValueError as e:
        raise CaseError(str(e)) from None


def _numbers(text: str, where: str):
    rows = []
    for i, line in enumerate((text or "").strip().splitlines()):
        if not line.strip():
            continue
        try:
            rows.append([float(x) for x in line.split()])
        except ValueError:
            raise CaseError(f"{where} <tableData>: row {i + 1}: {line.strip()!r} has a "
                            f"cell that is not a number") from None
    return rows


def _table(tab, where):
    if tab.get("name") and not list(tab):
        raise _Refused("a table looked up by name")
    ivs = tab.findall("independentVar")
    order = {"row": 0, "column": 1, "table": 2}
    by = {}
    for k, iv in enumerate(ivs):
        look = iv.get("lookup", "row" if k == 0 else ("column" if k == 1 else "table"))
        prop = (iv.text or "").strip()
        if prop not in TABLE_VARIABLES:
            raise _Refused(f"table variable {prop!r} (read: {', '.join(TABLE_VARIABLES)})")
        if look not in order or look in by:
            raise CaseError(f"{where}: <independentVar lookup={look!r}> repeated or unknown")
        by[look] = TABLE_VARIABLES[prop]
    if not ivs or set(by) not in ({"row"}, {"row", "column"}, {"row", "column", "table"}):
        raise CaseError(f"{where}: a table needs a row, row and column, or row, column and "
                        f"table independentVar")
    datas = tab.findall("tableData")
    if "table" in by:
        bps = [float(d.get("breakPoint", "nan")) for d in datas]
        grids = [_grid2(_numbers(d.text, where), where, f" breakPoint {d.get('breakPoint')}")
                 for d in datas]
        rb, cb = grids[0][0], grids[0][1]
        for g, bp in zip(grids, bps):
            if g[0].shape != rb.shape or np.any(g[0] != rb) or np.any(g[1] != cb):
                raise CaseError(f"{where} <tableData breakPoint=\"{bp:g}\">: the row and "
                                f"column breakpoints differ from the first table's")
        axes = [("table", np.array(bps)), ("row", rb), ("column", cb)]
        vals = np.stack([g[2] for g in grids])
    elif "column" in by:
        if len(datas) != 1:
            raise CaseError(f"{where}: a 2-D table has one <tableData>")
        rb, cb, vals = _grid2(_numbers(datas[0].text, where), where, "")
        axes = [("row", rb), ("column", cb)]
    else:
        if len(datas) != 1:
            raise CaseError(f"{where}: a 1-D table has one <tableData>")
        rows = _numbers(datas[0].text, where)
        for i, r in enumerate(rows):
            if len(r) != 2:
                raise CaseError(f"{where} <tableData>: row {i + 1}, {len(r)} cells; a 1-D "
                                f"table has 2 (breakpoint, value)")
        a = np.array(rows)
        axes, vals = [("row", a[:, 0])], a[:, 1]
    _increasing(axes, where)
    breaks = [b * by[k][1] for k, b in axes]
    return breaks, [by[k][0] for k, _ in axes], vals


def _grid2(rows, where, what):
    if len(rows) < 2:
        raise CaseError(f"{where} <tableData{what}>: a 2-D table has a line of column "
                        f"breakpoints and at least one row")
    cb = np.array(rows[0])
    for i, r in enumerate(rows[1:]):
        if len(r) != len(cb) + 1:
            raise CaseError(f"{where} <tableData{what}>: row {i + 2}, {len(r)} cells; "
                            f"{len(cb) + 1} expected (row breakpoint, then one value per "
                            f"column), a ragged table")
    a = np.array(rows[1:])
    return a[:, 0], cb, a[:, 1:]


def _increasing(axes, where):
    for k, b in axes:
        d = np.diff(b)
        if b.size < 2 or np.any(d <= 0):
            i = int(np.argmax(d <= 0)) + 1 if b.size >= 2 else 0
            raise CaseError(f"{where} <tableData>: {k} breakpoints must be at least 2 and "
                            f"strictly increasing; breakpoint {i + 1} is {b[i]:g} after "
                            f"{b[i - 1] if i else float('nan'):g}")
