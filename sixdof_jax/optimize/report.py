"""What a solve returns: the solution in the problem's own terms, and how it got there.

A :class:`Result` carries the variables (physical units, by name), the cost, every
constraint's value, bound, violation and whether it is met, the convergence history, the
counts (iterations, function evaluations, Jacobian or gradient evaluations), the variables
at a bound, the Lagrange multipliers and a message. ``to_dict`` is ``target.json``'s
content (``docs/targeting.md``).

**Multipliers** are reported as POST2 users read them: the sensitivity of the optimal cost
to each active constraint's value or bound, ``λ_i = ∂J*/∂b_i`` (physical units: cost unit
per constraint unit), from the Karush-Kuhn-Tucker condition ``∇J = Σ λ_i ∇c_i`` over the
equalities, the active bounds of constraints (within its tolerance or 1 % of its scale:
an interior-point method stops just inside) and the variables at a bound, solved in the
least-squares sense (:func:`kkt_multipliers`); inactive constraints have 0.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sixdof_jax.core.events import Event

__all__ = ["Result", "violations", "kkt_multipliers", "active_bounds", "constraint_table"]


class Result(NamedTuple):
    """The outcome of :func:`~sixdof_jax.optimize.solve` (see the module docstring)."""

    converged: bool
    message: str
    method: str
    x: dict  #: {variable name: value (float, or list for an array leaf)}
    z: np.ndarray  #: the scaled variable vector
    cost: float | None
    constraints: list  #: one dict per constraint row
    history: list  #: one dict per iteration
    n_iterations: int
    n_fun: int
    n_jac: int
    active_bounds: list  #: [{"name", "side"}]
    multipliers: dict  #: {constraint label: ∂cost/∂bound} (empty for targeting)
    event: str
    t_event_s: float
    evaluator: Any = None  #: for the final trajectory (``evaluator.trajectory(z)``)
    extra: dict = {}

    @property
    def max_violation(self) -> float:
        return max((r["violation"] for r in self.constraints), default=0.0)

    def to_dict(self) -> dict:
        """JSON-ready: everything but the evaluator."""
        d = self._asdict()
        d.pop("evaluator")
        d["z"] = [float(v) for v in self.z]
        d["max_violation"] = self.max_violation
        return _clean(d)


def _clean(o):
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if np.isfinite(v) else str(v)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    return o


def violations(rows, c) -> np.ndarray:
    """Each row's violation in physical units (>= 0; 0 when met exactly or inside)."""
    c = np.asarray(c, float)
    v = np.zeros(len(rows.labels))
    for i, k in enumerate(rows.kinds):
        d = c[i] - rows.bound[i]
        v[i] = abs(d) if k == "eq" else (max(0.0, -d) if k == "lo" else max(0.0, d))
    return np.where(np.isfinite(c), v, np.inf)


def constraint_table(rows, c, multipliers=None) -> list:
    viol = violations(rows, c)
    out = []
    for i, lab in enumerate(rows.labels):
        out.append(dict(label=lab, kind=rows.kinds[i], value=float(c[i]),
                        bound=float(rows.bound[i]), violation=float(viol[i]),
                        tol=float(rows.tol[i]), met=bool(viol[i] <= rows.tol[i]),
                        multiplier=None if multipliers is None else
                        float(multipliers.get(lab, 0.0))))
    return out


def active_bounds(layout, z, rtol: float = 1e-9) -> list:
    theta = np.asarray(z, float) * layout.scale
    out = []
    for i, name in enumerate(layout.names):
        for side, b in (("lo", layout.lo[i]), ("hi", layout.hi[i])):
            if np.isfinite(b) and abs(theta[i] - b) <= rtol * max(1.0, abs(b)) + 1e-12:
                out.append(dict(name=name, side=side, value=float(theta[i])))
    return out


def kkt_multipliers(rows, layout, z, c, dcost_dz, dc_dz) -> dict:
    """``{label: ∂J*/∂b}`` over the active rows (module docstring); z-space derivatives."""
    # an interior-point solver (trust-constr) stops just inside an active bound: within 1 %
    # of its scale counts as active here
    near = np.where(np.array(rows.kinds) == "eq", rows.tol, np.maximum(rows.tol,
                                                                      0.01 * rows.scale))
    viol_ok = np.abs(np.asarray(c) - rows.bound) <= near
    act = [i for i, k in enumerate(rows.kinds) if k == "eq" or viol_ok[i]]
    if not act:
        return {lab: 0.0 for lab in rows.labels}
    theta = np.asarray(z) * layout.scale
    at_bound = np.array([(np.isfinite(layout.lo[j]) and abs(theta[j] - layout.lo[j])
                          <= 1e-9 * max(1.0, abs(layout.lo[j])))
                         or (np.isfinite(layout.hi[j]) and abs(theta[j] - layout.hi[j])
                             <= 1e-9 * max(1.0, abs(layout.hi[j])))
                         for j in range(len(layout.names))], bool)
    free = ~at_bound  # a variable at its bound: its row of the KKT condition has its own
    A = np.asarray(dc_dz)[act][:, free].T  # multiplier, so only free variables' rows count
    g = np.asarray(dcost_dz)[free]
    lam = np.linalg.lstsq(A, g, rcond=None)[0] if A.size else np.zeros(len(act))
    out = {lab: 0.0 for lab in rows.labels}
    for i, lv in zip(act, lam):
        out[rows.labels[i]] = float(lv)
    return out


def event_name(status) -> str:
    try:
        return Event.of(np.asarray(status)).name.lower()
    except Exception:  # noqa: BLE001 - a report must not fail on a strange status
        return str(status)
