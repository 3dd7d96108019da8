"""Constrained optimization by ``scipy.optimize.minimize`` (SLSQP, trust-constr) with exact
derivatives: the cost's gradient and the constraints' Jacobian from one ``jax.jacfwd`` pass
through the propagator per iterate (cached: scipy asks for the value, the gradient and each
constraint at the same point, and gets them from one propagation).

The solver sees the scaled variables ``z = value/scale`` inside their bounds, the cost
``±cost/s_J`` (minus to maximize) and the constraints ``(c - b)/s`` = 0 (equalities) or
``(c - lo)/s``, ``(hi - c)/s`` >= 0 (bounds). The reported multipliers are the KKT
sensitivities ``∂J*/∂b`` in physical units (:mod:`sixdof_jax.optimize.report`).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import BFGS, Bounds, NonlinearConstraint, minimize

from sixdof_jax.optimize.lm import values_by_name
from sixdof_jax.optimize.problem import default_scale
from sixdof_jax.optimize.report import (Result, active_bounds, constraint_table, event_name,
                                        kkt_multipliers, violations)

__all__ = ["solve_nlp", "scaled_functions"]


class _Cache:
    """One forward-mode pass per distinct point, shared by the cost and the constraints."""

    def __init__(self, ev):
        self.ev, self.key, self.out = ev, None, None
        self.points = 0

    def __call__(self, z):
        k = np.asarray(z, float).tobytes()
        if k != self.key:
            self.key, self.out = k, self.ev.fj(z)
            self.points += 1
        return self.out


def scaled_functions(ev, cache):
    """``(f, df, g_eq, dg_eq, g_in, dg_in)`` on ``z``: the solver's scaled problem."""
    rows, p = ev.rows, ev.problem
    kinds = np.array(rows.kinds)
    eq, lo, hi = kinds == "eq", kinds == "lo", kinds == "hi"
    sign = -1.0 if (p.cost is not None and p.cost.maximize) else 1.0
    s_J = (p.cost.scale or default_scale(p.cost.quantity)) if p.cost is not None else 1.0

    def f(z):
        return sign * cache(z)[0] / s_J

    def df(z):
        return sign * cache(z)[2] / s_J

    def g_eq(z):
        return ((cache(z)[1] - rows.bound) / rows.scale)[eq]

    def dg_eq(z):
        return (cache(z)[3] / rows.scale[:, None])[eq]

    def g_in(z):
        d = (cache(z)[1] - rows.bound) / rows.scale
        return np.concatenate([d[lo], -d[hi]])

    def dg_in(z):
        J = cache(z)[3] / rows.scale[:, None]
        return np.concatenate([J[lo], -J[hi]])

    return f, df, g_eq, dg_eq, g_in, dg_in, eq.any(), (lo | hi).any()


def solve_nlp(ev, *, method: str = "slsqp", max_iterations: int = 100, ftol: float = 1e-10,
              callback=None) -> Result:
    """Minimize with ``method`` ``"slsqp"`` or ``"trust-constr"`` (module docstring)."""
    L, rows = ev.layout, ev.rows
    cache = _Cache(ev)
    f, df, g_eq, dg_eq, g_in, dg_in, has_eq, has_in = scaled_functions(ev, cache)
    z0 = L.guess / L.scale
    bounds = Bounds(L.lo / L.scale, L.hi / L.scale)
    history, t0 = [], time.perf_counter()

    def record(z):
        cost, c, *_ = cache(z)
        v = violations(rows, c)
        history.append(dict(iteration=len(history), cost=cost,
                            max_violation=float(v.max()) if len(v) else 0.0,
                            wall_s=time.perf_counter() - t0))
        if callback:
            callback(history[-1])

    record(z0)
    if method == "slsqp":
        cons = []
        if has_eq:
            cons.append(dict(type="eq", fun=g_eq, jac=dg_eq))
        if has_in:
            cons.append(dict(type="ineq", fun=g_in, jac=dg_in))
        res = minimize(f, z0, jac=df, bounds=bounds, constraints=cons, method="SLSQP",
                       options=dict(maxiter=max_iterations, ftol=ftol),
                       callback=lambda zk: record(zk))
    elif method == "trust-constr":
        cons = []
        if has_eq:
            cons.append(NonlinearConstraint(g_eq, 0.0, 0.0, jac=dg_eq))
        if has_in:
            cons.append(NonlinearConstraint(g_in, 0.0, np.inf, jac=dg_in))
        res = minimize(f, z0, jac=df, hess=BFGS(), bounds=bounds, constraints=cons,
                       method="trust-constr",
                       options=dict(maxiter=max_iterations * 10, gtol=1e-10, xtol=1e-12,
                                    barrier_tol=1e-10, initial_barrier_parameter=1e-3),
                       callback=lambda zk, state: record(zk))
    else:
        raise ValueError(f"method {method!r} is not 'slsqp' or 'trust-constr'")
    z = np.clip(np.asarray(res.x, float), bounds.lb, bounds.ub)
    cost, c, dcost, dc, aux = cache(z)
    viol = violations(rows, c)
    feasible = bool(np.all(viol <= rows.tol))
    mult = kkt_multipliers(rows, L, z, c, dcost, dc)
    converged = bool(res.success) and feasible
    if converged:
        msg = f"converged ({method}: {res.message})"
    elif not feasible:
        i = int(np.argmax(viol))
        msg = (f"infeasible at the closest point found: {rows.labels[i]} = {c[i]:.6g} "
               f"misses its {rows.kinds[i]} {rows.bound[i]:.6g} by {viol[i]:.6g} (tolerance "
               f"{rows.tol[i]:.3g}); {method} says: {res.message}")
    else:
        msg = f"not converged: {method} says: {res.message}"
    return Result(converged=converged, message=msg, method=method, x=values_by_name(ev, z),
                  z=z, cost=float(cost), constraints=constraint_table(rows, c, mult),
                  history=history, n_iterations=int(getattr(res, "nit", len(history) - 1)),
                  n_fun=cache.points, n_jac=cache.points,
                  active_bounds=active_bounds(L, z, rtol=1e-7), multipliers=mult,
                  event=event_name(aux[0]), t_event_s=float(aux[1]), evaluator=ev)

