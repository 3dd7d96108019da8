"""``sixdof target CASE.toml --out DIR``: solve a case's ``[target]`` problem (docs/targeting.md).

Writes ``DIR/target.json`` (the solution in the case file's own terms, the constraint values,
the convergence history, the multipliers), the final trajectory as ``sixdof run`` writes it
(``trajectory.csv``, ``summary.json``: :mod:`sixdof_jax.io.outputs`) and ``convergence.png``.
Exit 0 when converged, 1 when not (every output still written) or when the outputs cannot
be written, 2 for a bad command line, case file or ``[target]`` table.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from sixdof_jax.cli._common import err as _err


def add_parser(sub) -> None:
    r = sub.add_parser("target", help="solve a case's [target] problem (targeting or "
                                      "optimization) with exact derivatives",
                       description="Solve the [target] table of a case file and write "
                                   "target.json, trajectory.csv, summary.json and "
                                   "convergence.png.")
    r.add_argument("case", help="a case file (.toml) with a [target] table, or the name of a "
                                "shipped one (shell_155)")
    r.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output directory (created if missing)")
    r.add_argument("--method", choices=("lm", "slsqp", "trust-constr", "auglag"),
                   help="override [target] method")
    r.add_argument("--no-plot", action="store_true", help="skip convergence.png")


def main(args) -> int:
    from sixdof_jax.io import CaseError
    from sixdof_jax.optimize import ProblemError, solve
    from sixdof_jax.optimize.casefile import load_target_case

    try:
        case, problem, method, options = load_target_case(args.case)
        if case.is_coupled:
            raise CaseError(f"case {case.name!r} has [coupling]/[startup] (the coupled "
                            f"driver); sixdof target runs the plain propagator only")
        method = args.method or method
        if args.method == "auglag" and "max_iterations" in options:
            options = {"max_outer": options.pop("max_iterations")}
        elif args.method and args.method != "auglag" and "max_outer" in options:
            options = {"max_iterations": options.pop("max_outer")}
        if args.out.exists() and not args.out.is_dir():
            raise CaseError(f"--out {str(args.out)!r} is a file, not a directory")
    except (CaseError, ProblemError) as e:
        _err(str(e))
        return 2
    wall0 = time.perf_counter()
    try:
        res = solve(problem, method=method, **options)
    except ProblemError as e:
        _err(f"{case.name}: [target]: {e}")
        return 2
    wall = time.perf_counter() - wall0
    try:
        written = write_outputs(args.out, case, res, wall_s=wall, plot=not args.no_plot)
    except OSError as e:
        _err(f"cannot write outputs to {str(args.out)!r}: {e}")
        return 1
    print(f"case {case.name}: {method}: {'converged' if res.converged else 'NOT converged'} "
          f"after {res.n_iterations} iterations, {res.n_fun} evaluations, {res.n_jac} "
          f"derivative evaluations, {wall:.2f} s wall (compile included)")
    for name, v in res.x.items():
        print(f"  {name} = {v if isinstance(v, list) else format(v, '.10g')}")
    for row in res.constraints:
        print(f"  {row['label']} = {row['value']:.10g} ({row['kind']} {row['bound']:.10g}: "
              f"{'met' if row['met'] else 'MISSED by ' + format(row['violation'], '.4g')})")
    if res.cost is not None:
        print(f"  cost {problem.cost.quantity} = {res.cost:.10g}")
    print("  wrote " + ", ".join(str(p) for p in written))
    if not res.converged:
        _err(res.message)
        return 1
    return 0


def write_outputs(out: Path, case, res, *, wall_s=None, plot: bool = True) -> list[Path]:
    """target.json, trajectory.csv, summary.json (as ``sixdof run``) and convergence.png."""
    import jax

    from sixdof_jax.io import outputs

    out.mkdir(parents=True, exist_ok=True)
    ev = res.evaluator
    model = ev.unpack(res.z, ev.args())[0]
    traj = jax.block_until_ready(ev.final_trajectory(res.z))
    table = outputs.trajectory_table(traj, model, event_row=True)
    summ = outputs.summary(traj, model, name=case.name, description=case.description,
                           table=table, dt_s=case.dt, scheme=case.scheme, case_file=case.path)
    d = res.to_dict()
    d.update(case=case.name, case_file=case.path, wall_time_s=wall_s)
    p_json = out / "target.json"
    p_json.write_text(json.dumps(d, indent=2, allow_nan=False) + "\n")
    written = [p_json, outputs.write_csv(out / "trajectory.csv", table),
               outputs.write_summary(out / "summary.json", summ)]
    if plot:
        written.append(plot_convergence(res, out / "convergence.png", title=case.name))
    return written


def plot_convergence(res, path: Path, *, title: str = "") -> Path:
    """The largest constraint violation (and the cost) per iteration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [h["iteration"] for h in res.history]
    viol = [max(h["max_violation"], 1e-16) for h in res.history]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(it, viol, "o-", label="largest constraint violation")
    ax.set_xlabel("iteration")
    ax.set_ylabel("violation (physical units)")
    costs = [h.get("cost") for h in res.history]
    if res.cost is not None and all(c is not None and math.isfinite(c) for c in costs):
        ax2 = ax.twinx()
        ax2.plot(it, costs, "s--", color="C1", label="cost")
        ax2.set_ylabel("cost")
    ax.set_title(f"{title}: {res.method}, {'converged' if res.converged else 'not converged'}")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
