"""Monte Carlo throughput: SIAD shot 2643 (1,337 steps) dispersed, through the runner.

Prints one table, all measured in the same run:

* the runner (:func:`sixdof_jax.montecarlo.run`, in memory): ``--samples`` dispersed
  trajectories (the SIAD surrogate's default uncertainties, initial rates and attitude),
  chunked to ``--memory-gb``, compile included, then again warm;
* a Python loop over single jitted trajectories (``propagate`` of one dispersed sample at a
  time), timed on ``--loop-sample`` samples and extrapolated to ``--samples``;
* ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8) per trajectory on a numpy right-hand side
  (flat Earth, constant air, the same surrogate through numpy), timed on ``--scipy-sample``
  samples and extrapolated.

Peak memory is the process's maximum resident set (``resource.getrusage``), so it includes
everything run before it was read. Several CPU cores need several XLA devices::

    python benchmarks/bench_montecarlo.py [--samples 10000] [--host-devices 2]
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # XLA reads its options before JAX starts, so before `import jax`
    from _timing import host_devices_arg, start_jax  # same folder

    start_jax(host_devices_arg())

import argparse
import platform
import resource
import statistics
import time

import jax
import numpy as np

import sixdof_jax as sj
from sixdof_jax import montecarlo as mc
from sixdof_jax.batch import dispersions as D
from sixdof_jax.core.integrate import propagate


def dispersions(case):
    return D.aero_defaults(case.model) + [
        D.Dispersion("initial.omega_B_deg_s", "normal", sigma=[50.0, 200.0, 200.0]),
        D.Dispersion("initial.euler_deg", "normal", sigma=[0.0, 0.5, 0.5]),
        D.Dispersion("initial.v_NED_m_s", "normal", sigma=[5.0, 0.0, 0.0]),
    ]


def peak_rss_gib() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    return r / (1 << 20)


def scipy_rhs(case, model):
    """A numpy right-hand side of the flat-Earth body-axis 6-DOF with the SIAD surrogate."""
    from oracles.interface import FlightCondition
    from oracles.surrogates import siad

    veh, atm = model.vehicle, model.atmosphere
    m, I = float(veh.m_kg), np.asarray(veh.inertia_tensor())
    Iinv = np.linalg.inv(I)
    S, L, Lax = float(veh.S_m2), float(veh.L_m), np.asarray(veh.L_axes_m)
    R_gas, gam = float(atm.R_J_kgK), float(atm.gamma)
    p, T = float(atm.p0_Pa), float(atm.T0_K)
    rho, a = p / (R_gas * T), np.sqrt(gam * R_gas * T)
    mu = 1.458e-6 * T**1.5 / (T + 110.4)
    params = type(model.aero.params)(*(np.asarray(v) for v in model.aero.params))
    g0 = float(model.planet.g0_m_s2)

    def dcm(q):
        w, x, y, z = q / np.linalg.norm(q)
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])

    def f(t, y):
        v, q, w = y[3:6], y[6:10], y[10:13]
        R = dcm(q)
        V = np.linalg.norm(v)
        alpha, beta = np.arctan2(v[2], v[0]), np.arcsin(v[1] / V)
        rh = w * 0.5 / V * Lax
        fc = FlightCondition(mach=V / a, alpha=alpha, beta=beta,
                             alpha_t=np.arctan2(np.hypot(v[1], v[2]), v[0]),
                             Q=0.5 * rho * V * V, rho=rho, a=a, V=V, Re=rho * V * L / mu,
                             p_hat=rh[0], q_hat=rh[1], r_hat=rh[2])
        C, _ = siad.coefficients(fc, params)
        Q = fc.Q
        F = Q * S * np.array([-C[0], C[1], -C[2]])
        M = Q * S * Lax * np.array([C[3], C[4], C[5]])
        vdot = F / m + R.T @ np.array([0.0, 0.0, g0]) - np.cross(w, v)
        wdot = Iinv @ (M - np.cross(w, I @ w))
        qv = np.concatenate([[0.0], w])
        qdot = 0.5 * np.array([q[0] * qv[0] - q[1:] @ qv[1:],
                               *(q[0] * qv[1:] + qv[0] * q[1:] + np.cross(q[1:], qv[1:]))])
        return np.concatenate([R @ v, vdot, qdot, wdot])

    return f


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--memory-gb", type=float, default=1.5)
    ap.add_argument("--loop-sample", type=int, default=20)
    ap.add_argument("--scipy-sample", type=int, default=3)
    ap.add_argument("--host-devices", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    case = sj.load_case("siad_2643")
    disp = dispersions(case)
    N, n_steps = args.samples, case.n_steps
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"{len(jax.devices())} JAX devices, jax {jax.__version__}")
    print(f"# case {case.name}: {n_steps} steps of {case.dt:g} s, save_every "
          f"{case.save_every}, {len(disp)} dispersed quantities, {N} samples")
    chunk = mc.chunk_size(case, memory_gb=args.memory_gb, n_devices=len(jax.devices()))

    t = time.perf_counter()
    res = mc.run(case, disp, n_samples=N, seed=args.seed, chunk=chunk, progress=False)
    cold = time.perf_counter() - t
    t = time.perf_counter()
    mc.run(case, disp, n_samples=N, seed=args.seed, chunk=chunk, progress=False)
    warm = time.perf_counter() - t
    rss = peak_rss_gib()
    n_bad = res.stats["n_bad"]

    # Python loop over single jitted trajectories (draw, apply and propagate in one jit)
    @jax.jit
    def one(i):
        m, x = D.apply(disp, case.model, case.x0, case.t0, D.draw(disp, args.seed, i))
        return propagate(m, x, dt=case.dt, n_steps=n_steps, save_every=case.save_every,
                         scheme=case.scheme, stop_alt_m=case.stop_alt_m).x_end
    t = time.perf_counter()
    jax.block_until_ready(one(0))
    loop_compile = time.perf_counter() - t
    times = []
    for i in range(1, args.loop_sample + 1):
        t = time.perf_counter()
        jax.block_until_ready(one(i))
        times.append(time.perf_counter() - t)
    loop_per = statistics.median(times)

    # scipy.integrate.solve_ivp per trajectory
    from scipy.integrate import solve_ivp

    T_end = n_steps * case.dt
    s_times = []
    for i in range(args.scipy_sample):
        m, x = D.apply(disp, case.model, case.x0, case.t0, D.draw(disp, args.seed, i))
        y0 = np.concatenate([np.asarray(a) for a in (x.r_I, x.v_B, x.att, x.omega_B)])
        f = scipy_rhs(case, m)
        t = time.perf_counter()
        sol = solve_ivp(f, (0.0, T_end), y0, method="RK45", rtol=1e-8, atol=1e-10)
        s_times.append(time.perf_counter() - t)
        assert sol.success
    s_per = statistics.median(s_times)

    steps = N * n_steps
    rows = [
        ("runner, cold (compile incl.)", cold, steps / cold),
        ("runner, warm", warm, steps / warm),
        (f"loop of jitted singles (x{N} from {args.loop_sample}; +{loop_compile:.1f} s "
         f"compile)", loop_per * N, n_steps / loop_per),
        (f"solve_ivp RK45 per trajectory (x{N} from {args.scipy_sample})", s_per * N,
         n_steps / s_per),
    ]
    print(f"# chunk {chunk} samples ({-(-N // chunk)} chunks), {n_bad} bad samples, peak RSS "
          f"{rss:.2f} GiB (whole process, read after the runner)")
    print(f"{'method':<62} {'wall [s]':>10} {'traj-steps/s':>14} {'wall / runner cold':>19}")
    for name, w, r in rows:
        print(f"{name:<62} {w:>10.2f} {r:>14.3g} {w / cold:>19.2f}")
    print(f"# compile = cold - warm = {cold - warm:.2f} s; aim: {N} in < 6 s wall on 2 cores "
          f"(compile incl.), < 2 GiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
