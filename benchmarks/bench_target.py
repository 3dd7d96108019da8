"""Targeting and optimization on exact derivatives against scipy on finite differences.

The same problems, the same compiled propagation, in one run (``docs/targeting.md``):

* **hit**: the shipped 155 mm shell aimed at a point 14.9 km away from a guess 2 deg off
  (2 variables, 2 equalities). Ours: Levenberg-Marquardt on ``jax.jacfwd``
  (``sixdof_jax.optimize``, ``method="lm"``); baseline: ``scipy.optimize.least_squares``
  (``trf``) with its ``2-point`` finite-difference Jacobian of the same jitted function.
* **max range**: the shell's range maximized under a 3000 m ceiling (1 variable, a KS path
  constraint). Ours: SLSQP on exact derivatives; baseline: SLSQP with scipy's own
  finite-difference gradient and constraint Jacobian of the same jitted function.
* **coning** (``sixdof_jax.optimize.controls.coning_problem``): 24 jet-moment knots damping a
  disturbed ANF shot for the least impulse (3 final-time constraints, 5 rows). Ours: SLSQP
  on exact derivatives (one forward-mode pass per iterate) and the augmented Lagrangian on
  optax (reverse mode); baseline: SLSQP on finite differences.

Evaluations count propagations: ours, one per iterate (values and derivatives together);
the baseline, each primal run scipy asked for. Wall times exclude the compile (every
program is warmed first) and are medians of ``--repeats``; load and commit are printed.
XLA:CPU's small-loop option is on (``sixdof_jax.config.small_loops``, docs/speed.md).

    python benchmarks/bench_target.py [--repeats 3] [--skip-auglag]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import time

from sixdof_jax import config as _config

# XLA:CPU's small-loop option, as the sixdof command and docs/speed.md recommend for one
# trajectory (both sides get it; SIXDOF_JAX_SMALL_LOOP_BYTES=off to compare without it)
_config.small_loops()

import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import least_squares, minimize  # noqa: E402

jax.config.update("jax_enable_x64", True)

import sixdof_jax as sj  # noqa: E402
from sixdof_jax.optimize import Constraint, Cost, Problem, Variable, solve  # noqa: E402
from sixdof_jax.optimize.controls import coning_problem  # noqa: E402
from sixdof_jax.optimize.evaluate import Evaluator  # noqa: E402
from sixdof_jax.optimize.nlp import scaled_functions  # noqa: E402
from sixdof_jax.optimize.report import violations  # noqa: E402


class Counted:
    """The evaluator's compiled primal, counted (the baseline's function)."""

    def __init__(self, ev):
        self.ev, self.n = ev, 0

    def __call__(self, z):
        self.n += 1
        return self.ev.f(z)


def hit_problem(case):
    return Problem(case, variables=(Variable("initial.elevation_deg", 36.2, 5.0, 70.0),
                                    Variable("initial.azimuth_deg", 45.6, 0.0, 90.0)),
                   constraints=(Constraint("north_m", eq=10000.0, tol=0.01),
                                Constraint("east_m", eq=11000.0, tol=0.01)))


def range_problem(case):
    return Problem(case, variables=(Variable("initial.elevation_deg", 30.0, 5.0, 70.0),),
                   constraints=(Constraint("alt_m", at="path", hi=3000.0),),
                   cost=Cost("range_m", maximize=True, scale=1000.0))


def fd_hit(prob):
    ev = Evaluator(prob)
    f = Counted(ev)
    rows = ev.rows
    r = least_squares(lambda z: (f(z)[1] - rows.bound) / rows.scale, ev.layout.guess,
                      jac="2-point", method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                      bounds=(ev.layout.lo, ev.layout.hi))
    miss = float(np.max(np.abs(f(r.x)[1] - rows.bound)))
    return dict(iterations=r.nfev, evaluations=f.n, ok=miss < 0.01, note=f"miss {miss:.2g} m")


def fd_nlp(prob, maxiter=200):
    ev = Evaluator(prob, method="slsqp")
    f = Counted(ev)
    fun, _, g_eq, _, g_in, _, has_eq, has_in = scaled_functions(ev, _PrimalCache(f))
    cons = ([dict(type="eq", fun=g_eq)] if has_eq else []) + \
           ([dict(type="ineq", fun=g_in)] if has_in else [])
    L = ev.layout
    r = minimize(fun, L.guess / L.scale, method="SLSQP", constraints=cons,
                 bounds=list(zip(L.lo / L.scale, L.hi / L.scale)),
                 options=dict(maxiter=maxiter, ftol=1e-10))
    cost, c, _ = ev.f(r.x)
    viol = violations(ev.rows, c)
    return dict(iterations=r.nit, evaluations=f.n, ok=bool(np.all(viol <= ev.rows.tol)),
                note=f"cost {cost:.6g}")


class _PrimalCache:
    """``cache(z)`` -> (cost, c, None, None, aux) from the counted primal, once per point."""

    def __init__(self, f):
        self.f, self.key, self.out = f, None, None

    def __call__(self, z):
        k = np.asarray(z, float).tobytes()
        if k != self.key:
            cost, c, aux = self.f(z)
            self.key, self.out = k, (cost, c, None, None, aux)
        return self.out


def ours(prob, method, **kw):
    r = solve(prob, method=method, **kw)
    return dict(iterations=r.n_iterations, evaluations=r.n_jac + r.n_fun if method == "auglag"
                else r.n_jac, ok=r.converged,
                note=f"cost {r.cost:.6g}" if r.cost is not None else
                f"miss {r.max_violation:.2g} m")


def timed(fn, repeats):
    fn()  # warm: compile
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-auglag", action="store_true")
    a = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    print(f"commit {commit}; load {os.getloadavg()}; jax {jax.__version__}; "
          f"{jax.devices()[0].platform}; XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")
    shell = sj.load_case("shell_155")
    cone = coning_problem()
    runs = [
        ("hit (2 var)", "LM, jacfwd", lambda: ours(hit_problem(shell), "lm")),
        ("hit (2 var)", "scipy trf, FD", lambda: fd_hit(hit_problem(shell))),
        ("max range (1 var)", "SLSQP, exact", lambda: ours(range_problem(shell), "slsqp")),
        ("max range (1 var)", "SLSQP, FD", lambda: fd_nlp(range_problem(shell))),
        ("coning (24 var)", "SLSQP, exact", lambda: ours(cone, "slsqp")),
        ("coning (24 var)", "SLSQP, FD", lambda: fd_nlp(cone)),
    ]
    if not a.skip_auglag:
        runs.append(("coning (24 var)", "auglag optax, reverse",
                     lambda: ours(cone, "auglag")))
    rows = []
    for prob, meth, fn in runs:
        out, wall = timed(fn, a.repeats)
        rows.append((prob, meth, out, wall))
        print(f"  done {prob} {meth}: {wall:.3f} s", flush=True)
    print(f"\n{'problem':20s} {'method':24s} {'iter':>5s} {'evals':>6s} {'wall s':>8s} "
          f"{'ok':>4s}  note")
    base = {}
    for prob, meth, out, wall in rows:
        if "FD" in meth:
            base[prob] = wall
    for prob, meth, out, wall in rows:
        ratio = f"  {base[prob] / wall:5.1f}x faster than FD" if "FD" not in meth and \
            prob in base else ""
        print(f"{prob:20s} {meth:24s} {out['iterations']:5d} {out['evaluations']:6d} "
              f"{wall:8.3f} {str(out['ok']):>4s}  {out['note']}{ratio}")
    print(f"\nload after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
