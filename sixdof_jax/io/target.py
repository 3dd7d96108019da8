"""The ``[target]`` table of a case file: a targeting or optimization problem, read.

Only reading and checking here (numbers, strings, shapes, known keys: one-line
:class:`~sixdof_jax.io.reader.CaseError` naming ``[target...] key``); the names of variables
and quantities are the optimizer's to check (``sixdof_jax.optimize``, which is above this
layer). Schema: ``docs/cases.md`` ([target]) and ``docs/targeting.md``.
"""

from __future__ import annotations

from typing import NamedTuple

from sixdof_jax.io.reader import CaseError, Table, typename

__all__ = ["TargetTable", "parse_target", "TARGET_KEYS", "METHODS"]

METHODS = ("lm", "slsqp", "trust-constr", "auglag")
TARGET_KEYS = ["method", "max_iterations", "origin", "variables", "constraints", "cost"]
VARIABLE_KEYS = ["name", "guess", "lo", "hi", "scale"]
CONSTRAINT_KEYS = ["quantity", "at", "eq", "lo", "hi", "scale", "tol", "aggregate", "rho"]
COST_KEYS = ["quantity", "at", "maximize", "scale", "rho"]


class TargetTable(NamedTuple):
    """``[target]`` as plain data (SI units and degrees as in the names)."""

    method: str
    max_iterations: int | None
    origin: tuple | None  #: (lat_deg, lon_deg, alt_m)
    variables: list  #: dicts with name, guess (None: the case's value), lo, hi, scale
    constraints: list  #: dicts with quantity, at, eq, lo, hi, scale, tol, aggregate, rho
    cost: dict | None


def _value(t: Table, key):
    """A number, or an array of numbers (a whole array leaf's guess or bounds)."""
    if not t.has(key):
        return None
    v = t.data[key]
    if isinstance(v, list):
        return t.array(key, [(-1,), (-1, -1)]).tolist()
    return t.number(key)


def _tables(t: Table, key: str) -> list[Table]:
    v = t.data.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise t.error(key, f"must be an array of tables ([[target.{key}]]), got {typename(v)}")
    return [Table(t.source, f"target.{key}.{i}", d) for i, d in enumerate(v)]


def parse_target(data: dict, source: str = "<case>") -> TargetTable:
    """Read a case's ``[target]`` table (``data``: its dict)."""
    if not isinstance(data, dict) or not data:
        raise CaseError(f"{source}: no [target] table: give [target] with "
                        f"[[target.variables]] and [[target.constraints]] or [target.cost] "
                        f"(docs/targeting.md)")
    t = Table(source, "target", data)
    t.allow(TARGET_KEYS)
    method = t.string("method", default="lm", choices=METHODS)
    max_it = t.number("max_iterations", integer=True)
    if max_it is not None and max_it < 1:
        raise t.error("max_iterations", f"must be a positive integer, got {max_it!r}")
    origin = None
    o = t.table("origin", "an inline table {lat_deg, lon_deg, alt_m}")
    if o is not None:
        o.allow(["lat_deg", "lon_deg", "alt_m"])
        origin = (o.number("lat_deg", required=True, lo=-90.0, hi=90.0),
                  o.number("lon_deg", required=True), o.number("alt_m", default=0.0))
    variables = []
    for vt in _tables(t, "variables"):
        vt.allow(VARIABLE_KEYS)
        variables.append(dict(name=vt.string("name"), guess=_value(vt, "guess"),
                              lo=_value(vt, "lo"), hi=_value(vt, "hi"),
                              scale=_value(vt, "scale") or 1.0, where=vt.where()))
    if not variables:
        raise t.error("variables", "missing: give at least one [[target.variables]] with a "
                                   "name (initial.<term>, model.<path>, t_final_s)")
    constraints = []
    for ct in _tables(t, "constraints"):
        ct.allow(CONSTRAINT_KEYS)
        constraints.append(dict(
            quantity=ct.string("quantity"), at=ct.string("at", default="impact"),
            eq=ct.number("eq"), lo=ct.number("lo"), hi=ct.number("hi"),
            scale=ct.number("scale", positive=True), tol=ct.number("tol", positive=True),
            aggregate=ct.string("aggregate", default="ks"),
            rho=ct.number("rho", default=50.0, positive=True), where=ct.where()))
    cost = None
    kt = t.table("cost", "a table ([target.cost])")
    if kt is not None:
        kt.allow(COST_KEYS)
        m = kt.data.get("maximize", False)
        if not isinstance(m, bool):
            raise kt.error("maximize", f"must be true or false, got {typename(m)} {m!r}")
        cost = dict(quantity=kt.string("quantity"), at=kt.string("at", default="impact"),
                    maximize=m, scale=kt.number("scale", positive=True),
                    rho=kt.number("rho", default=50.0, positive=True), where=kt.where())
    if not constraints and cost is None:
        raise t.error("constraints", "nothing to solve: give [[target.constraints]] "
                                     "(targeting) or [target.cost] (optimization)")
    return TargetTable(method, max_it, origin, variables, constraints, cost)
