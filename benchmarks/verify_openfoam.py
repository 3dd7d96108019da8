"""The paper's cross-code verification (section VI.A, Figs 11–12) redone with OpenFOAM.

The same body (mass, inertia, CG, gravity), mesh, flow and time step, flown two ways:

(a) our propagator driving OpenFOAM through the socket (``sixdof run CASE --oracle tcp://...``
    against ``python -m oracles.wire.server --oracle openfoam``): frozen-aero RK4 steps of
    Δt = k Δt_fs, OpenFOAM advancing k steps of Δt_fs per request along the substep poses;
(b) OpenFOAM's own ``sixDoFRigidBodyMotion`` moving the same grid with the same body, one
    rigid-body update per flow step Δt_fs (Newmark), in the same process as the flow.

Both start from the same static solution (the backend's gated static start at the initial
pose, then k more steps held there: (a)'s step 0), at rest relative to O, and both move the
whole grid rigidly. Compared at t_n = t0 + n Δt: the CG in O (displacement difference) and
the attitude (angle of R_a^T R_b).

    python benchmarks/verify_openfoam.py --k 50 25 10 --t-final 0.002 --freeze both \
        --out results/verify_openfoam [--plot docs/figures]

Prints a table (largest differences over the run, per k and freeze choice) and writes
``verify.json``; ``--plot DIR`` draws ``openfoam_verify_position.png`` and
``openfoam_verify_attitude.png`` (differences over time, the paper's Figs 11–12).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _setup_jax():
    import jax

    jax.config.update("jax_enable_x64", True)


def case_text(base: Path, *, k: int, n_steps: int, freeze: str, dt_fs: float) -> str:
    """The shipped case with k, Δt = k Δt_fs, n_steps and freeze replaced, and without its
    ``[startup]`` history: both sides start from the static solution at t0."""
    out = []
    for ln in base.read_text().split("\n[startup]")[0].splitlines():
        key = ln.split("=")[0].strip()
        if key == "k":
            ln = f"k = {k}"
        elif key == "dt_s":
            ln = f"dt_s = {k * dt_fs!r}"
        elif key == "n_steps":
            ln = f"n_steps = {n_steps}"
        elif key == "freeze":
            ln = f'freeze = "{freeze}"'
        out.append(ln)
    return "\n".join(out) + "\n"


def run_a(tmp: Path, text: str):
    """(a): the coupled run through the socket; the logged states, in step order."""
    from oracles.coordinator import ServerProcess
    from oracles.openfoam.project import copy_case
    from sixdof_jax.cfd.runlog_files import read_log
    from sixdof_jax.cli import main as cli_main

    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "case.toml").write_text(text)
    project = copy_case(tmp / "project_a")
    cmd = [sys.executable, "-u", "-m", "oracles.wire.server", "--oracle", "openfoam",
           "--project", project, "--idle-timeout", "900"]
    with ServerProcess(cmd, ready_timeout=120.0, log=lambda line: None).start() as srv:
        rc = cli_main(["run", str(tmp / "case.toml"), "--out", str(tmp / "out_a"),
                       "--no-cache", "--oracle", srv.address, "--oracle-timeout", "900",
                       "--chunk-steps", "1000"])
    if rc != 0:
        raise RuntimeError(f"run (a) failed, exit status {rc}")
    return read_log(tmp / "out_a" / "coupled")


def poses_a(case, log):
    """(t, CG in O (n, 3), R_OF (n, 3, 3)) of (a)'s logged states (the frame chain)."""
    import sixdof_jax as sj
    from sixdof_jax.cfd.runlog_files import state_of
    from sixdof_jax.io.coupling import case_coupling

    ref = case_coupling(case).ref
    t, r, R = [], [], []
    for row in log:
        p = sj.cfd_pose(case.model.planet, state_of(row), row["t"], ref)
        t.append(row["t"])
        r.append(np.asarray(p.r_O))
        R.append(np.asarray(p.R_OF))
    return np.array(t), np.array(r), np.array(R)


def run_b(tmp: Path, case, k: int, n_steps: int):
    """(b): OpenFOAM's own sixDoFRigidBodyMotion on the body; (CG in O, R_OF) at the t_n."""
    import sixdof_jax as sj
    from oracles.openfoam.adapter import read_sixdof_state, time_dirs, write_sixdof_dict
    from oracles.openfoam.backend import OpenFoamBackend
    from oracles.openfoam.project import copy_case
    from sixdof_jax.env.frames import grid_transform_nd
    from sixdof_jax.io.coupling import case_coupling

    project = copy_case(tmp / "project_b")
    be = OpenFoamBackend(project)
    ref = case_coupling(case).ref
    p0 = sj.cfd_pose(case.model.planet, case.x0, case.t0, ref)
    T0 = np.asarray(grid_transform_nd(p0))
    be.start(T0)                      # the same gated static start as (a)
    be._interval([T0] * k)            # and (a)'s step 0: k steps held at the first pose
    veh = case.model.vehicle
    I_B = np.asarray(veh.inertia_tensor(), float)
    m = float(np.asarray(veh.m_kg))
    g0 = float(np.asarray(case.model.planet.g0_m_s2))
    write_sixdof_dict(project, patch=be.ref["patch"], mass=m, inertia=np.diag(I_B),
                      centre_of_mass=np.asarray(p0.r_O), orientation=T0[:3, :3],
                      g=[0.0, 0.0, -g0], initial_centre_of_mass=be.r_cg)
    t_start = be.time_of(be.n_sub)
    be.adapter.set_control(end_time=be.time_of(be.n_sub + (n_steps - 1) * k), delta_t=be.dt,
                           write_steps=k)
    w = time.perf_counter()
    be.adapter.run(be.ref["solver"])
    wall = time.perf_counter() - w
    r, R = [np.asarray(p0.r_O)], [T0[:3, :3]]
    for t, name in time_dirs(project):
        if t > t_start + 0.5 * be.dt:
            s = read_sixdof_state(Path(project) / name / "uniform" /
                                  "sixDoFRigidBodyMotionState")
            r.append(s["centreOfRotation"])
            R.append(s["orientation"])
    return np.array(r), np.array(R), wall


def angle(Ra, Rb):
    """The rotation angle of Ra^T Rb [rad], per pair (n, 3, 3)."""
    c = (np.einsum("nij,nij->n", Ra, Rb) - 1.0) / 2.0
    s = np.linalg.norm(np.stack([(Ra.transpose(0, 2, 1) @ Rb - Rb.transpose(0, 2, 1) @ Ra)
                                 [:, i, j] for i, j in ((2, 1), (0, 2), (1, 0))], 1), axis=1)
    return np.arctan2(s / 2.0, c)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default=str(ROOT / "sixdof_jax/data/cases/openfoam_diamond.toml"))
    p.add_argument("--k", type=int, nargs="+", default=[50, 25, 10])
    p.add_argument("--t-final", type=float, default=0.002, help="flight time [s]")
    p.add_argument("--freeze", choices=("coefficients", "loads", "both"), default="both")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--plot", type=Path, default=None, help="folder for the figures")
    args = p.parse_args(argv)
    _setup_jax()
    from sixdof_jax.io import load_case

    dt_fs = 2e-6
    freezes = ("coefficients", "loads") if args.freeze == "both" else (args.freeze,)
    out = args.out or Path(tempfile.mkdtemp(prefix="verify_openfoam_"))
    results = []
    for k in args.k:
        n_steps = int(round(args.t_final / (k * dt_fs)))
        b = None
        for fz in freezes:
            tmp = out / f"k{k}_{fz}"
            text = case_text(Path(args.case), k=k, n_steps=n_steps, freeze=fz, dt_fs=dt_fs)
            w = time.perf_counter()
            log = run_a(tmp, text)
            wall_a = time.perf_counter() - w
            case = load_case(tmp / "case.toml")
            t, r_a, R_a = poses_a(case, log)
            if b is None:
                b = run_b(out / f"k{k}_b", case, k, n_steps)
            r_b, R_b, wall_b = b
            n = min(len(r_a), len(r_b))
            dr = np.linalg.norm(r_a[:n] - r_b[:n], axis=1)
            dq = angle(R_a[:n], R_b[:n])
            res = {"k": k, "dt_s": k * dt_fs, "freeze": fz, "n_steps": n,
                   "t_s": (t[:n] - t[0]).tolist(), "dr_m": dr.tolist(), "dtheta_rad": dq.tolist(),
                   "max_dr_m": float(dr.max()), "max_dtheta_rad": float(dq.max()),
                   "pitch_a_deg": np.degrees(np.arctan2(R_a[:n, 0, 2], R_a[:n, 0, 0])).tolist(),
                   "pitch_b_deg": np.degrees(np.arctan2(R_b[:n, 0, 2], R_b[:n, 0, 0])).tolist(),
                   "wall_a_s": wall_a, "wall_b_s": wall_b}
            results.append(res)
            print(f"k = {k:3d} (dt = {k * dt_fs:.1e} s), freeze = {fz:12s}: max |dr| = "
                  f"{res['max_dr_m']:.3e} m, max dtheta = {res['max_dtheta_rad']:.3e} rad over "
                  f"{n} steps ({wall_a:.0f} s (a), {wall_b:.0f} s (b))", flush=True)
    (out / "verify.json").write_text(json.dumps(results))
    print(f"wrote {out / 'verify.json'}")
    try:
        up = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True).stdout.strip()
        print(f"commit {commit}; {up}")
    except OSError:
        pass
    if args.plot is not None:
        plot(results, args.plot)
    return 0


def plot(results, folder: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    for key, name, label in (("dr_m", "position", "|CG(a) − CG(b)| [m]"),
                             ("dtheta_rad", "attitude", "attitude difference [rad]")):
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        for r in results:
            ax.semilogy(np.asarray(r["t_s"]) * 1e3, np.maximum(r[key], 1e-18),
                        ls="-" if r["freeze"] == "coefficients" else "--",
                        label=f"k = {r['k']} (Δt = {r['dt_s'] * 1e6:.0f} µs), {r['freeze']}")
        ax.set_xlabel("time of flight [ms]")
        ax.set_ylabel(label)
        ax.set_title(f"{name}: our propagator via the socket (a) − OpenFOAM's own "
                     "sixDoFRigidBodyMotion (b)", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(folder / f"openfoam_verify_{name}.png", dpi=110)
        plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
