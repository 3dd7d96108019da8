"""Targeting: damped Gauss-Newton / Levenberg-Marquardt on the constraint residuals.

The residual is ``r_i = (c_i - b_i)/s_i`` for each equality (value ``b_i``, scale ``s_i``)
and, for a bound, the scaled amount by which it is broken (0 inside): square or least
squares. Its Jacobian ``J = ∂r/∂z`` comes with ``r`` from one forward-mode pass
(``jax.jacfwd`` through the propagator, the event time's sensitivity included). The step
solves Marquardt's ``(JᵀJ + λ diag(JᵀJ)) δ = −Jᵀr`` (λ starts at ``lambda0``, divided by 3
after a step that lowers ``|r|``, multiplied by 4 after one that does not); a step that
leaves the variables' bounds is cut to the box (projection), so the iterates are always
feasible in the bounds. Converged when every constraint is within its tolerance. Not
converged after ``max_iterations`` or when λ passes 1e12 without a decrease: the closest
point found is returned with a message saying how far it is (for an impact-point target,
how far beyond or short of what the variables reach at their bounds).
"""

from __future__ import annotations

import time

import numpy as np

from sixdof_jax.optimize.report import (Result, active_bounds, constraint_table, event_name,
                                        violations)

__all__ = ["solve_lm"]


def _residual(rows, c, dc=None):
    c = np.asarray(c, float)
    d = (c - rows.bound) / rows.scale
    kinds = np.array(rows.kinds)
    w = np.ones_like(d)
    w = np.where(kinds == "lo", (d < 0).astype(float), w)
    w = np.where(kinds == "hi", (d > 0).astype(float), w)
    r = w * d
    if dc is None:
        return r
    return r, (w / rows.scale)[:, None] * dc


def solve_lm(ev, *, max_iterations: int = 20, lambda0: float = 1e-3, callback=None) -> Result:
    """Target with :class:`~sixdof_jax.optimize.evaluate.Evaluator` ``ev``'s constraints."""
    L, rows = ev.layout, ev.rows
    lo, hi = L.lo / L.scale, L.hi / L.scale
    z = L.guess / L.scale
    t0 = time.perf_counter()
    _, c, _, dc, aux = ev.fj(z)
    r, J = _residual(rows, c, dc)
    best = (z, c, aux)
    lam = lambda0
    history = [_entry(0, rows, c, np.nan, lam, t0)]
    converged, it, stalled = False, 0, False
    if callback:
        callback(history[-1])
    while True:
        viol = violations(rows, c)
        if np.all(viol <= rows.tol):
            converged = True
            break
        if it >= max_iterations:
            break
        if not np.all(np.isfinite(r)) or not np.all(np.isfinite(J)):
            break
        it += 1
        A = J.T @ J
        g = J.T @ r
        D = np.maximum(np.diag(A), 1e-12 * max(1.0, np.max(np.diag(A))))
        accepted = False
        while lam < 1e12:
            try:
                delta = -np.linalg.solve(A + lam * np.diag(D), g)
            except np.linalg.LinAlgError:
                lam *= 4.0
                continue
            z_new = np.clip(z + delta, lo, hi)
            _, c_new, _, dc_new, aux_new = ev.fj(z_new)
            r_new, J_new = _residual(rows, c_new, dc_new)
            if np.all(np.isfinite(r_new)) and r_new @ r_new < r @ r:
                step = float(np.max(np.abs(z_new - z)))
                z, c, r, J, aux = z_new, c_new, r_new, J_new, aux_new
                best = (z, c, aux)
                lam = max(lam / 3.0, 1e-12)
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            stalled = True
            break
        history.append(_entry(it, rows, c, step, lam, t0))
        if callback:
            callback(history[-1])
    z, c, aux = best
    table = constraint_table(rows, c)
    msg = ("converged: every constraint within its tolerance" if converged
           else _not_converged(ev, z, c, it, max_iterations, stalled))
    return Result(converged=converged, message=msg, method="lm", x=values_by_name(ev, z),
                  z=np.asarray(z), cost=None, constraints=table, history=history,
                  n_iterations=it, n_fun=ev.n_fun, n_jac=ev.n_jac,
                  active_bounds=active_bounds(L, z), multipliers={},
                  event=event_name(aux[0]), t_event_s=float(aux[1]), evaluator=ev)


def _entry(it, rows, c, step, lam, t0):
    v = violations(rows, c)
    i = int(np.argmax(v)) if len(v) else 0
    return dict(iteration=it, cost=None, max_violation=float(v.max()) if len(v) else 0.0,
                worst=rows.labels[i] if len(v) else None, step=step, damping=lam,
                wall_s=time.perf_counter() - t0)


def values_by_name(ev, z) -> dict:
    theta = np.asarray(z, float) * ev.layout.scale
    out = {}
    for v, (a, b, shape) in zip(ev.problem.variables, ev.layout.slices):
        out[v.name] = theta[a:b].reshape(shape).tolist() if shape else float(theta[a])
    return out


def _not_converged(ev, z, c, it, max_it, stalled) -> str:
    rows = ev.rows
    viol = violations(rows, c)
    i = int(np.argmax(viol))
    why = (f"no step lowers the miss any more after {it} iterations" if stalled
           else f"not converged after {it} iterations (max_iterations = {max_it})")
    at = active_bounds(ev.layout, z)
    where = (" with " + ", ".join(f"{b['name']} at its {'lower' if b['side'] == 'lo' else 'upper'}"
                                  f" bound {b['value']:.6g}" for b in at)) if at else ""
    miss = _impact_miss(ev, c)
    if miss:
        return f"{why}: {miss}{where}"
    return (f"{why}: the closest point found{where} misses {rows.labels[i]} by {viol[i]:.6g} "
            f"(tolerance {rows.tol[i]:.3g}); the problem may be infeasible")


def _impact_miss(ev, c) -> str | None:
    """For an impact-point target (north_m and east_m, or range_m), the target's distance
    against the distance reached: 'target 3.2 km beyond the maximum range 11.8 km'."""
    rows = ev.rows
    idx = {lab: i for i, lab in enumerate(rows.labels) if rows.kinds[i] == "eq"}
    if "north_m@impact" in idx and "east_m@impact" in idx:
        n_i, e_i = idx["north_m@impact"], idx["east_m@impact"]
        d_t = float(np.hypot(rows.bound[n_i], rows.bound[e_i]))
        d_c = float(np.hypot(c[n_i], c[e_i]))
        miss = float(np.hypot(c[n_i] - rows.bound[n_i], c[e_i] - rows.bound[e_i]))
    elif "range_m@impact" in idx:
        i = idx["range_m@impact"]
        d_t, d_c = float(rows.bound[i]), float(c[i])
        miss = abs(d_t - d_c)
    else:
        return None
    if d_t > d_c:
        return (f"target {(d_t - d_c) / 1e3:.1f} km beyond the maximum range "
                f"{d_c / 1e3:.1f} km at these bounds (target at {d_t / 1e3:.1f} km; the "
                f"closest impact found misses it by {miss:.1f} m)")
    return (f"the closest impact found misses the target by {miss:.1f} m (target at "
            f"{d_t / 1e3:.1f} km, impact at {d_c / 1e3:.1f} km from the origin)")
