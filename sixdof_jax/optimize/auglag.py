"""Many variables: an augmented-Lagrangian method on optax, with reverse-mode gradients.

For problems with tens or hundreds of variables (a control schedule's knots) forward mode
costs one tangent per variable; reverse mode (``jax.value_and_grad`` through the
propagator) gives the gradient of one scalar at the cost of a few propagations, whatever
the number of variables. The scalar is the augmented Lagrangian (Powell-Hestenes-Rockafellar)

    L(z; λ, μ) = f(z) + Σ_eq (λ_i g_i + μ/2 g_i²) + 1/(2μ) Σ_in (max(0, λ_i + μ g_i)² − λ_i²)

with the scaled cost ``f = ±J/s_J``, equalities ``g = (c − b)/s = 0`` and inequalities
``g <= 0`` (``(lo − c)/s``, ``(c − hi)/s``). A box-bounded variable is ``z = lo + (hi −
lo)(1 + tanh w)/2`` (bounds always held), others are ``z = w`` clipped to a one-sided bound.

Inner loop: L-BFGS directions from ``optax.scale_by_lbfgs`` with an Armijo backtracking on
L (values only: primal propagations), until the gradient or the decrease is small. Outer
loop: ``λ_eq += μ g``, ``λ_in = max(0, λ_in + μ g)``; μ grows fourfold when the worst
violation did not fall by four. Converged when every constraint is within its tolerance and
the inner loop converged or the cost changed by less than ``ftol`` (relative) over the
outer iteration. The multipliers are reported as ``∂J*/∂b`` in physical units.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sixdof_jax.optimize.lm import values_by_name
from sixdof_jax.optimize.problem import default_scale
from sixdof_jax.optimize.report import (Result, active_bounds, constraint_table, event_name,
                                        violations)

__all__ = ["solve_auglag"]

_PROGRAMS: dict = {}


def _setup(ev):
    rows, L, p = ev.rows, ev.layout, ev.problem
    kinds = np.array(rows.kinds)
    eq, lo, hi = kinds == "eq", kinds == "lo", kinds == "hi"
    sign = -1.0 if (p.cost is not None and p.cost.maximize) else 1.0
    s_J = (p.cost.scale or default_scale(p.cost.quantity)) if p.cost is not None else 1.0
    zlo, zhi = L.lo / L.scale, L.hi / L.scale
    box = np.isfinite(zlo) & np.isfinite(zhi)
    b, s = jnp.asarray(rows.bound), jnp.asarray(rows.scale)
    box_j, zlo_j, zhi_j = jnp.asarray(box), jnp.asarray(np.where(box, zlo, 0.0)), \
        jnp.asarray(np.where(box, zhi, 1.0))
    cl_lo, cl_hi = jnp.asarray(zlo), jnp.asarray(zhi)

    def to_z(w):
        zb = zlo_j + (zhi_j - zlo_j) * 0.5 * (1.0 + jnp.tanh(w))
        return jnp.where(box_j, zb, jnp.clip(w, cl_lo, cl_hi))

    def parts(w, args):
        (cost, c), aux = ev._values(to_z(w), args)
        g = (c - b) / s
        g_eq = g[eq]
        g_in = jnp.concatenate([-g[lo], g[hi]])
        return sign * cost / s_J, g_eq, g_in, cost, c, aux

    def al(w, lam_eq, lam_in, mu, args):
        f, g_eq, g_in, cost, c, aux = parts(w, args)
        pen = (jnp.dot(lam_eq, g_eq) + 0.5 * mu * jnp.dot(g_eq, g_eq)
               + 0.5 / mu * jnp.sum(jnp.maximum(0.0, lam_in + mu * g_in) ** 2 - lam_in ** 2))
        return f + pen, (g_eq, g_in, cost, c, aux)

    key = ev.key()
    if key not in _PROGRAMS:
        _PROGRAMS[key] = (jax.jit(jax.value_and_grad(al, has_aux=True)),
                          jax.jit(lambda *a: al(*a)[0]))
    vg, val = _PROGRAMS[key]
    w_of = lambda z: np.where(box, np.arctanh(np.clip(  # noqa: E731
        2 * (z - np.where(box, zlo, 0)) / np.where(box, zhi - zlo, 1) - 1, -1 + 1e-12,
        1 - 1e-12)), z)
    return dict(vg=vg, val=val, to_z=jax.jit(to_z), w_of=w_of, eq=eq, lo=lo, hi=hi,
                sign=sign, s_J=s_J)


def solve_auglag(ev, *, max_outer: int = 12, max_inner: int = 40, mu0: float = 10.0,
                 gtol: float = 1e-6, ftol: float = 1e-4, memory: int = 10,
                 callback=None) -> Result:
    """Minimize with the augmented-Lagrangian method (module docstring)."""
    S = _setup(ev)
    rows, L = ev.rows, ev.layout
    args = ev.args()
    z = L.guess / L.scale
    w = jnp.asarray(S["w_of"](z))
    lam_eq = jnp.zeros(int(S["eq"].sum()))
    lam_in = jnp.zeros(int(S["lo"].sum() + S["hi"].sum()))
    mu = float(mu0)
    history, t0 = [], time.perf_counter()
    n_val = n_grad = 0
    prev_v, converged, inner_ok, outer = np.inf, False, False, 0
    prev_cost = np.inf
    c = cost = aux = None
    tx = optax.scale_by_lbfgs(memory_size=memory)
    update = jax.jit(tx.update)  # eager, its loops would be traced and compiled every call
    for outer in range(1, max_outer + 1):
        state = tx.init(w)
        inner_ok = False
        for _ in range(max_inner):
            (v, (g_eq, g_in, cost, c, aux)), g = S["vg"](w, lam_eq, lam_in, mu, args)
            n_grad += 1
            gn = float(jnp.max(jnp.abs(g)))
            if gn < gtol:
                inner_ok = True
                break
            d, state = update(g, state, w)
            slope = float(jnp.dot(g, d))
            if not slope > 0:  # not a descent direction: restart from the gradient
                state, d, slope = tx.init(w), g, float(jnp.dot(g, g))
            a, accepted = 1.0, False
            for _ls in range(30):
                v_new = float(S["val"](w - a * d, lam_eq, lam_in, mu, args))
                n_val += 1
                if np.isfinite(v_new) and v_new <= float(v) - 1e-4 * a * slope:
                    accepted = True
                    break
                a *= 0.5
            if not accepted:
                inner_ok = True  # no decrease possible along the direction: stationary
                break
            w = w - a * d
            if abs(float(v) - v_new) <= 1e-12 * (1.0 + abs(float(v))):
                inner_ok = True
                break
        (v, (g_eq, g_in, cost, c, aux)), g = S["vg"](w, lam_eq, lam_in, mu, args)
        n_grad += 1
        viol = violations(rows, np.asarray(c))
        worst = float(viol.max()) if len(viol) else 0.0
        history.append(dict(iteration=outer, cost=float(cost), max_violation=worst, mu=mu,
                            wall_s=time.perf_counter() - t0))
        if callback:
            callback(history[-1])
        settled = inner_ok or abs(float(cost) - prev_cost) <= ftol * (1.0 + abs(float(cost)))
        if np.all(viol <= rows.tol) and settled:
            converged = True
            break
        prev_cost = float(cost)
        lam_eq = lam_eq + mu * g_eq
        lam_in = jnp.maximum(0.0, lam_in + mu * g_in)
        if worst > 0.25 * prev_v:
            mu *= 4.0
        prev_v = worst
    z = np.asarray(S["to_z"](w))
    viol = violations(rows, np.asarray(c))
    mult = _multipliers(rows, S, np.asarray(lam_eq), np.asarray(lam_in))
    if converged:
        msg = f"converged (augmented Lagrangian, {outer} outer iterations)"
    else:
        i = int(np.argmax(viol)) if len(viol) else 0
        msg = (f"not converged after {outer} outer iterations: the closest point found "
               f"misses {rows.labels[i]} by {viol[i]:.6g} (tolerance {rows.tol[i]:.3g})"
               if len(viol) and viol[i] > rows.tol[i] else
               f"not converged after {outer} outer iterations (the inner minimization did "
               f"not settle)")
    return Result(converged=converged, message=msg, method="auglag", x=values_by_name(ev, z),
                  z=z, cost=float(cost), constraints=constraint_table(rows, np.asarray(c), mult),
                  history=history, n_iterations=outer, n_fun=n_val, n_jac=n_grad,
                  active_bounds=active_bounds(L, z, rtol=1e-6), multipliers=mult,
                  event=event_name(aux[0]), t_event_s=float(aux[1]), evaluator=ev,
                  extra=dict(mu=mu))


def _multipliers(rows, S, lam_eq, lam_in) -> dict:
    """``∂J*/∂b`` per row from the AL multipliers (module docstring)."""
    out = {lab: 0.0 for lab in rows.labels}
    k = S["sign"] * S["s_J"]
    ie = np.nonzero(S["eq"])[0]
    il = np.nonzero(S["lo"])[0]
    ih = np.nonzero(S["hi"])[0]
    for j, i in enumerate(ie):
        out[rows.labels[i]] = float(-k * lam_eq[j] / rows.scale[i])
    for j, i in enumerate(il):
        out[rows.labels[i]] = float(k * lam_in[j] / rows.scale[i])
    for j, i in enumerate(ih):
        out[rows.labels[i]] = float(-k * lam_in[len(il) + j] / rows.scale[i])
    return out
