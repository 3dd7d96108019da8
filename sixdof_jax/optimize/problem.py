"""A targeting or optimization problem: variables, constraints, cost (POST2's three lists).

* :class:`Variable`: an independent variable by name, with a guess, bounds and a scale:
  ``initial.<term>`` (a :class:`~sixdof_jax.optimize.launch.Launch` term: ``elevation_deg``,
  ``azimuth_deg``, ``speed_m_s``, ``lat_deg``, ...), ``model.<path>`` (any array leaf of the
  model by its :func:`sixdof_jax.replace` path, a whole array, or one element as
  ``model.aero.C_X0[3]``; a control schedule's knots are such leaves:
  :mod:`sixdof_jax.aero.schedule`), ``t_final_s`` (the final time) or ``phases.<k>.t_s``
  (the end time of phase ``k`` of a :class:`~sixdof_jax.optimize.phases.Phases` runner).
* :class:`Constraint`: an event quantity (:mod:`sixdof_jax.optimize.quantities`) at
  ``"impact"`` (the ground crossing), ``"final"`` (how the run ended: impact or final
  time) or a crossing (``"alt:5000:down"``, ``"mach:1.0:up"``:
  :mod:`sixdof_jax.optimize.crossing`), or a path quantity over the saved samples
  (``at="path"``, aggregated by KS or kept per sample), as an equality (``eq``) or
  bounds (``lo``/``hi``); each with a scale (the unit the solvers see) and a tolerance.
* :class:`Cost`: an event or path quantity to minimize (``maximize=True`` for the other
  way), or ``None`` for pure targeting.

:func:`check` refuses an ill-posed problem before anything is computed (one-line
:class:`ProblemError`); :mod:`sixdof_jax.optimize.evaluate` turns a problem into one
compiled function of the scaled variables.
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable, NamedTuple

import numpy as np

from sixdof_jax.optimize.crossing import parse_event
from sixdof_jax.optimize.launch import LAUNCH_TERMS
from sixdof_jax.optimize.quantities import EVENT_QUANTITIES, PATH_QUANTITIES

__all__ = ["Variable", "Constraint", "Cost", "Problem", "ProblemError", "check", "EVENTS",
           "AGGREGATES", "default_scale"]

EVENTS = ("impact", "final", "path")
AGGREGATES = ("ks", "samples")


class ProblemError(ValueError):
    """A problem that cannot be solved as given (named variable or constraint, what is
    accepted)."""


class Variable(NamedTuple):
    """An independent variable: ``initial.<term>``, ``model.<path>[index]`` or ``t_final_s``.

    ``guess``, ``lo``, ``hi`` and ``scale`` are in the variable's own units (a number, or an
    array for a whole array leaf); ``lo``/``hi`` ``None``: unbounded. The solvers work in
    ``value / scale``.
    """

    name: str
    guess: Any
    lo: Any = None
    hi: Any = None
    scale: Any = 1.0


class Constraint(NamedTuple):
    """A constraint on a quantity: ``eq`` (equality) or ``lo``/``hi`` (bounds).

    ``at``: ``"impact"``, ``"final"``, ``"path"`` or a crossing
    ``"alt:<m>:<down|up>"``/``"mach:<M>:<down|up>"``. ``scale``: the quantity's unit for the
    solvers (default :func:`default_scale`); ``tol``: how far from the value or bound it may
    be and count as met (default ``1e-3 * scale``). Path constraints: ``aggregate="ks"``
    (one smooth upper bound of the maximum, ``rho`` its sharpness: overestimate at most
    ``scale * ln(n_samples) / rho``) or ``"samples"`` (one constraint per saved sample;
    upper bound ``hi`` only). ``fn``: instead of a named quantity, a function
    ``fn(model, traj) -> scalar`` of the trajectory (``quantity`` then only names it).
    """

    quantity: str
    at: str = "impact"
    eq: float | None = None
    lo: float | None = None
    hi: float | None = None
    scale: float | None = None
    tol: float | None = None
    aggregate: str = "ks"
    rho: float = 50.0
    fn: Callable | None = None

    @property
    def label(self) -> str:
        return f"{self.quantity}@{self.at}"


class Cost(NamedTuple):
    """The quantity to minimize (``maximize=True``: maximize), at an event or over the path
    (KS aggregate), or ``fn(model, traj) -> scalar``; ``scale`` its unit for the solvers."""

    quantity: str
    at: str = "impact"
    maximize: bool = False
    scale: float | None = None
    rho: float = 50.0
    fn: Callable | None = None


class Problem(NamedTuple):
    """A case (model, initial state, integration settings) and what to solve on it.

    ``origin``: ``(lat_deg, lon_deg, alt_m)`` of the point ``north_m``/``east_m``/
    ``range_m`` are measured from (default: the launch point of the guess).
    """

    case: Any
    variables: tuple
    constraints: tuple = ()
    cost: Cost | None = None
    origin: tuple | None = None


_SCALES = {"m": 1.0, "deg": 1.0, "s": 1.0, "m_s": 1.0, "Pa": 1.0e3, "deg_s": 1.0}


def default_scale(quantity: str) -> float:
    """The default scale of a quantity: 1 m, 1 deg (lat/lon: 1e-5 deg, about a metre),
    1 s, 1 m/s, 1 kPa, 0.01 Mach, 1 g, 1 deg/s, 1e6 heating units."""
    if quantity in ("lat_deg", "lon_deg"):
        return 1.0e-5
    if quantity == "mach":
        return 0.01
    if quantity == "load_factor":
        return 1.0
    if quantity == "heating":
        return 1.0e6
    for unit, s in sorted(_SCALES.items(), key=lambda kv: -len(kv[0])):
        if quantity.endswith("_" + unit):
            return s
    return 1.0


_INDEX = re.compile(r"^(?P<path>[^\[\]]+)(\[(?P<index>[0-9, ]+)\])?$")


def parse_name(name: str):
    """``(kind, path, index)`` of a variable name: kind ``initial``/``model``/``t_final``."""
    if not isinstance(name, str):
        raise ProblemError(f"a variable name is a string such as 'initial.elevation_deg', "
                           f"got {name!r}")
    if name == "t_final_s":
        return "t_final", None, None
    ph = name.split(".")
    if len(ph) == 3 and ph[0] == "phases" and ph[2] == "t_s" and ph[1].isdigit():
        return "phase_time", int(ph[1]), None
    head, _, rest = name.partition(".")
    if head == "initial":
        if rest not in LAUNCH_TERMS:
            raise ProblemError(f"variable {name!r}: no initial term {rest!r}; accepted: "
                               f"{', '.join('initial.' + t for t in LAUNCH_TERMS)}")
        return "initial", rest, None
    if head == "model" and rest:
        m = _INDEX.match(rest)
        if not m:
            raise ProblemError(f"variable {name!r}: a model path is dotted names with an "
                               f"optional [i] or [i, j] index, e.g. 'model.aero.C_X0[3]'")
        idx = m.group("index")
        index = None if idx is None else tuple(int(i) for i in idx.split(","))
        return "model", m.group("path"), index
    raise ProblemError(f"variable {name!r}: accepted are initial.<term> "
                       f"({', '.join(LAUNCH_TERMS)}), model.<path>[index] (a model leaf, "
                       f"sixdof_jax.replace paths), t_final_s and phases.<k>.t_s (a phase's "
                       f"end time)")


def _finite(x) -> bool:
    return bool(np.all(np.isfinite(np.asarray(x, float))))


def check(problem: Problem, *, method: str = "lm") -> None:
    """Refuse an ill-posed problem before anything is computed.

    Raises:
        ProblemError: naming the variable or constraint: an unknown name or quantity, a
            duplicate, a guess outside its bounds, empty bounds, a non-positive scale, a
            constraint with no or two kinds of limits, no variables, nothing to solve, or
            (``method`` other than ``"lm"``) more equality constraints than variables.
    """
    if not problem.variables:
        raise ProblemError("the problem has no variables: give at least one [target] "
                           "variable (initial.<term>, model.<path> or t_final_s)")
    seen = set()
    for v in problem.variables:
        parse_name(v.name)
        if v.name in seen:
            raise ProblemError(f"variable {v.name!r} is given twice")
        seen.add(v.name)
        g = np.asarray(v.guess, float)
        if not _finite(g):
            raise ProblemError(f"variable {v.name!r}: guess {v.guess!r} is not finite")
        s = np.asarray(v.scale, float)
        if not (_finite(s) and np.all(s > 0)):
            raise ProblemError(f"variable {v.name!r}: scale {v.scale!r} must be finite and > 0")
        lo = -np.inf if v.lo is None else np.asarray(v.lo, float)
        hi = np.inf if v.hi is None else np.asarray(v.hi, float)
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise ProblemError(f"variable {v.name!r}: a bound is NaN")
        if np.any(lo >= hi):
            raise ProblemError(f"variable {v.name!r}: lower bound {v.lo!r} is not below the "
                               f"upper bound {v.hi!r}")
        if np.any(g < lo) or np.any(g > hi):
            raise ProblemError(f"variable {v.name!r}: the guess {_fmt(v.guess)} is outside "
                               f"its bounds [{_fmt(v.lo)}, {_fmt(v.hi)}]; move the guess "
                               f"inside (nothing was computed)")
    labels = set()
    n_eq = 0
    for c in problem.constraints:
        _check_quantity(c.quantity, c.at, c.fn, f"constraint {c.label!r}")
        if c.label in labels:
            raise ProblemError(f"constraint {c.label!r} is given twice (give eq, or lo and "
                               f"hi, in one)")
        labels.add(c.label)
        has_b = c.lo is not None or c.hi is not None
        if (c.eq is None) == (not has_b):
            raise ProblemError(f"constraint {c.label!r}: give either eq (an equality) or "
                               f"lo and/or hi (bounds), not {'both' if has_b else 'neither'}")
        for k in ("eq", "lo", "hi", "scale", "tol"):
            val = getattr(c, k)
            if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val)):
                raise ProblemError(f"constraint {c.label!r}: {k} = {val!r} is not a finite "
                                   f"number")
        if c.lo is not None and c.hi is not None and c.lo > c.hi:
            raise ProblemError(f"constraint {c.label!r}: lo = {c.lo} is above hi = {c.hi}")
        for k in ("scale", "tol"):
            if getattr(c, k) is not None and not getattr(c, k) > 0:
                raise ProblemError(f"constraint {c.label!r}: {k} must be > 0")
        if c.at == "path":
            if c.aggregate not in AGGREGATES:
                raise ProblemError(f"constraint {c.label!r}: aggregate {c.aggregate!r} is "
                                   f"not one of {AGGREGATES}")
            if c.eq is not None or c.lo is not None:
                raise ProblemError(f"constraint {c.label!r}: a path constraint is an upper "
                                   f"bound (hi) on the path's maximum")
            if not c.rho > 0:
                raise ProblemError(f"constraint {c.label!r}: rho must be > 0")
        n_eq += c.eq is not None
    if problem.cost is not None:
        _check_quantity(problem.cost.quantity, problem.cost.at, problem.cost.fn, "cost")
    elif not problem.constraints:
        raise ProblemError("nothing to solve: give constraints (targeting) or a cost")
    n_var = sum(int(np.size(v.guess)) for v in problem.variables)
    if method != "lm" and n_eq > n_var:
        raise ProblemError(f"{n_eq} equality constraints for {n_var} variables: "
                           f"over-determined, no point meets them all in general; drop "
                           f"equalities, add variables, or target with method 'lm' (least "
                           f"squares)")
    if method == "lm" and problem.cost is not None:
        raise ProblemError("method 'lm' is targeting (constraints, no cost); minimize a cost "
                           "with 'slsqp', 'trust-constr' or 'auglag'")


def _check_quantity(q, at, fn, what) -> None:
    if at not in EVENTS:
        try:
            parse_event(at)
        except ValueError as e:
            raise ProblemError(f"{what}: {e}") from None
    if fn is not None:
        if not callable(fn):
            raise ProblemError(f"{what}: fn must be callable (model, traj) -> scalar")
        return
    allowed = PATH_QUANTITIES if at == "path" else EVENT_QUANTITIES
    if q not in allowed:
        raise ProblemError(f"{what}: no {'path' if at == 'path' else 'event'} quantity "
                           f"{q!r}; accepted: {', '.join(allowed)}")


def _fmt(v) -> str:
    if v is None:
        return "none"
    a = np.asarray(v, float)
    return f"{float(a):.6g}" if a.ndim == 0 else np.array2string(a, precision=6)
