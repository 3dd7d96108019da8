"""``sixdof run CASE --out DIR``: propagate a case and write its outputs."""

from __future__ import annotations

import math
import time
from pathlib import Path

from sixdof_jax.cli._common import err as _err
from sixdof_jax.core.events import is_ok, message


def add_parser(sub) -> None:
    r = sub.add_parser("run", help="propagate a case and write its outputs",
                       description="Propagate a case and write trajectory.csv and summary.json.")
    r.add_argument("case", help="a case file (.toml) or the name of a shipped case")
    r.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output directory (created if missing)")
    r.add_argument("--progress", action="store_true", help="show a progress bar")
    r.add_argument("--plot", action="store_true", help="also write trajectory.png")
    r.add_argument("--no-cache", action="store_true",
                   help="do not use the persistent compilation cache (default: on, in "
                        "~/.cache/sixdof_jax/jax; SIXDOF_JAX_CACHE=off|DIR turns it off or "
                        "moves it)")
    c = r.add_argument_group("coupled run against an oracle server (docs/wire.md)")
    c.add_argument("--oracle", metavar="tcp://HOST:PORT",
                   help="run the case's aero on this oracle server instead")
    c.add_argument("--token-file", type=Path, metavar="F", help="file holding the server's token")
    c.add_argument("--oracle-timeout", type=float, default=60.0, metavar="S",
                   help="seconds to wait for each step's answer (default 60)")
    c.add_argument("--chunk-steps", type=int, default=50, metavar="N",
                   help="steps between log flushes (default 50)")
    c.add_argument("--checkpoint-every", type=int, metavar="N",
                   help="checkpoint the oracle every N steps (default: every chunk)")
    c.add_argument("--resume", type=Path, metavar="DIR",
                   help="resume the coupled run logged in DIR (default log: OUT/coupled)")
    c.add_argument("--cfd-pose", action="store_true",
                   help="a coupled case (in process or served): also write cfd_pose.csv, the pose "
                        "sent to the flow solver per substep (docs/outputs.md)")


def main(args) -> int:
    from sixdof_jax.cli import _kept
    from sixdof_jax.cli._cache import enable_compilation_cache
    from sixdof_jax.io import CaseError, load_case

    enable_compilation_cache(not getattr(args, "no_cache", False))

    try:
        case = load_case(args.case, initial_state=_kept.initial_state)
    except CaseError as e:
        _err(str(e))
        return 2

    import jax

    from sixdof_jax.io import outputs, plots, run_case

    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        _err(f"cannot create output directory {str(args.out)!r}: {e}")
        return 1
    wall0 = time.perf_counter()
    errors, coupled_tr = [], None
    if args.oracle or args.resume:
        from sixdof_jax.cli._coupled import run_remote

        res = run_remote(case, args)
        if isinstance(res, int):
            return res
        traj, errors = res.trajectory, res.errors
        coupled_tr = res.coupled if case.is_coupled else None  # jets.csv, cfd_pose.csv
    else:
        # the outputs table compiles in a thread while the trajectory is computed (a cold
        # cache: started once the propagator is lowered, its tracing and compile hide under
        # the propagator's compile on two cores)
        if case.is_coupled:  # the driver's whole result: jets and poses are outputs too
            from sixdof_jax.cfd.coupled import as_trajectory
            from sixdof_jax.io.coupled_outputs import run_coupled_case

            coupled_tr = run_coupled_case(case)
            traj = as_trajectory(coupled_tr)
        else:
            n_samples = case.n_steps // case.save_every + 1
            traj = _kept.propagate_case(case, progress=args.progress, meanwhile=lambda: (
                _kept.prepare_table(case.model, case.x0, n_samples)))
        errors = list(traj.oracle_errors)
    jax.block_until_ready(traj)
    wall = time.perf_counter() - wall0
    table = event = _kept.trajectory_table(traj, case.model)
    if outputs.ends_at_ground(traj):  # the last row: the impact point (the same program)
        event = _kept.trajectory_table(outputs.event_trajectory(traj), case.model)
        table = outputs.append_rows(table, event)
    summ = outputs.summary(traj, case.model, name=case.name, description=case.description,
                           wall_time_s=wall, table=table, event_table=event, dt_s=case.dt,
                           scheme=case.scheme, case_file=case.path)
    try:
        written = [outputs.write_csv(args.out / "trajectory.csv", table),
                   outputs.write_summary(args.out / "summary.json", summ)]
        if args.plot:
            title = f"{case.name}: {case.description}" if case.description else case.name
            written.append(plots.plot_trajectory(table, args.out / "trajectory.png",
                                                   title=title))
        written += _coupled_files(case, coupled_tr, args)
    except OSError as e:
        _err(f"cannot write outputs to {str(args.out)!r}: {e}")
        return 1

    f = summ["final"]
    speed = math.hypot(f["v_N_m_s"], f["v_E_m_s"], f["v_D_m_s"])  # no overflow: inf at worst
    print(f"case {case.name}" + (f": {case.description}" if case.description else ""))
    print(f"  event {summ['event']} at t = {summ['t_event_s']:.6g} s after {summ['n_steps']} "
          f"steps of {case.dt:g} s ({case.scheme} RK4), {summ['n_samples']} samples, "
          f"{wall:.2f} s wall (compile included)")
    print(f"  final: lat {f['lat_deg']:.6f} deg, lon {f['lon_deg']:.6f} deg, "
          f"alt {f['alt_m']:.3f} m; Earth-relative speed {speed:.3f} m/s, Mach {f['mach']:.3f}")
    if case.is_coupled:
        cp = case.coupling
        n_hist = 0 if case.startup is None else case.startup.n_hist
        print(f"  coupled driver: k = {1 if cp is None else cp.k} substeps per step, "
              f"{'cubic' if cp is None else cp.order} substep curves, "
              f"{0 if cp is None or cp.jets is None else cp.jets.n} jets, {n_hist} startup "
              f"history steps before t0 (the samples include them)")
    if summ["n_out_of_range"]:
        print(f"  warning: {summ['n_out_of_range']} steps evaluated the aero outside its range")
    print("  wrote " + ", ".join(str(p) for p in written))
    for e in errors:
        _err(str(e))
    if not is_ok(summ["event"]):
        _err(f"the run ended early: {summ['event']} at t = {summ['t_event_s']:.6g} s "
             f"({message(summ['event'])})")
        return 1
    return 0


def _coupled_files(case, coupled_tr, args) -> list:
    """``jets.csv`` (a coupled case with jets) and, with ``--cfd-pose``, ``cfd_pose.csv``."""
    from sixdof_jax.io import coupled_outputs, outputs

    if coupled_tr is None:
        if case.is_coupled:  # served, resumed past step 0: the earlier requests are not here
            _err("a resumed coupled run: jets.csv and cfd_pose.csv not written (they need "
                 "every request; the steps are in the run's log)")
        elif getattr(args, "cfd_pose", False):
            _err("--cfd-pose: only a coupled case ([coupling]/[startup]) sends CFD poses; "
                 "cfd_pose.csv not written")
        return []
    out = []
    jets = None if case.coupling is None else case.coupling.jets
    if jets is not None:
        out.append(outputs.write_csv(args.out / "jets.csv",
                                     coupled_outputs.jets_table(coupled_tr, jets, case.dt)))
    if getattr(args, "cfd_pose", False):
        out.append(outputs.write_csv(args.out / "cfd_pose.csv",
                                     coupled_outputs.pose_table(coupled_tr, case.dt)))
    return out
