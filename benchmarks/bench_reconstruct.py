"""Range-fit speed: exact (jacfwd) Jacobians + Levenberg–Marquardt vs finite differences.

One synthetic ANF-like shot at Mach 2.5 (25 stations over 200 m, 3 degrees of yaw, noise
0.5 mm and 0.1 deg; data made by the project's propagator at the true parameters, so both
fits see the same model and data), fitted from guesses 10 % off by

* ``sixdof_jax.estimate.fit``: LM with the Jacobian from ``jax.jacfwd`` through
  ``propagate`` (one compiled function for residual + Jacobian);
* the baseline, measured in the same run: ``scipy.optimize.least_squares`` (``trf``,
  ``x_scale="jac"``) on the same jitted residual function, with its ``2-point``
  finite-difference Jacobian (what range data-reduction codes do).

Prints compile times, iterations, residual and Jacobian evaluations, wall time after
compile (median of ``--repeats``), and the largest difference between the two answers in
units of the reported sigma.

    python benchmarks/bench_reconstruct.py [--repeats 3] [--free C_X0,C_Na,C_ma,C_mq]
        [--fixed phi,p]
"""

from __future__ import annotations

import argparse
import importlib
import math
import platform
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

import sixdof_jax as sj
from sixdof_jax.estimate import FitSettings, range_data
from sixdof_jax.estimate.parameters import aero_values, guess_initial, make_layout

F = importlib.import_module("sixdof_jax.estimate.fit")

D, MASS, I_XX, I_YY = 0.030, 1.588, 1.92526e-4, 9.87035e-3
TRUE = {"C_X0": 0.47, "C_X2": 12.0, "C_Na": 10.0, "C_ma": -17.5, "C_mq": -310.0,
        "C_lp": -18.0}


def _case(aero):
    return sj.parse_case({
        "vehicle": {"m_kg": MASS, "I_B_kg_m2": [I_XX, I_YY, I_YY], "S_m2": math.pi * D * D / 4,
                    "L_m": D},
        "planet": {"model": "flat"},
        "atmosphere": {"model": "constant", "p_Pa": 101325.0, "T_K": 288.15},
        "aero": {"model": "aeroballistic", "rates": "inertial", **aero},
        "initial": {"alt_m": 0.0, "v_NED_m_s": [1.0, 0.0, 0.0]},
        "integration": {"dt_s": 1e-3, "n_steps": 1}})


def _timed(fn) -> float:
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--free", default="C_X0,C_X2,C_Na,C_ma,C_mq,C_lp")
    ap.add_argument("--fixed", default="", help="fixed initial components, e.g. phi,p")
    a = ap.parse_args()
    free = tuple(a.free.split(","))
    fixed = tuple(x for x in a.fixed.split(",") if x)
    settings = FitSettings(free=free, fixed_initial=fixed)

    # synthetic data from the project's model at the truth (3 deg of yaw)
    t = np.linspace(0.0, 0.235, 25)
    y3 = math.radians(3.0)
    init = np.array([0.0, 0.0, -1.5, 850.0, 0.0, 0.0, 0.2, 0.6 * y3, -0.4 * y3, 30.0,
                     60 * y3, 90 * y3])
    truth_model = _case(TRUE).model
    lay_all = make_layout(truth_model.aero, tuple(TRUE), (), ["s"])
    data, n = F._stack([range_data(t, np.zeros((25, 6)))], settings.sigma, settings.dt_s)
    th_true = jnp.asarray(np.concatenate([[TRUE[k] for k in TRUE], init]))
    t0 = time.perf_counter()  # compiles the fit's function when --free is the default
    _, _, exact = F._shot_jacobian(th_true, truth_model, jnp.asarray(init), data[0],
                                   lay_all.paths, lay_all.free_init[0], n)
    jax.block_until_ready(exact)
    compile_first = time.perf_counter() - t0
    sig = np.array(settings.sigma)
    rng = np.random.default_rng(0)
    y = np.asarray(exact) + rng.normal(0.0, 1.0, (25, 6)) * sig
    if "phi" in fixed:
        y[:, 3] = np.nan
    shot = range_data(t, y, name="shot")
    guess = _case({k: 1.1 * v for k, v in TRUE.items()}).model

    # --- the baseline's residual function: the same whitened residual, jitted alone
    lay = make_layout(guess.aero, free, fixed, ["shot"])
    d1, n1 = F._stack([shot], settings.sigma, settings.dt_s)
    base = jnp.asarray(guess_initial(shot.t_s, shot.y))
    resid_j = jax.jit(lambda th: F._shot_whitened(th, guess, base, d1[0], lay.paths,
                                                  lay.free_init[0], n1)[0])
    th0 = np.concatenate([aero_values(guess, lay), np.asarray(base)[lay.init_index()]])
    count = [0]

    def resid(th):
        count[0] += 1
        return np.asarray(resid_j(jnp.asarray(th)))

    t0 = time.perf_counter()
    resid(th0)
    compile_fd = time.perf_counter() - t0
    # the exact Jacobian's compile (residual + jacfwd in one function): the first call
    t0 = time.perf_counter()
    F.predict(guess, guess_initial(shot.t_s, shot.y), t, settings)
    compile_jax = max(time.perf_counter() - t0, compile_first)

    def run_fd():
        count[0] = 0
        return least_squares(resid, th0, jac="2-point", method="trf", x_scale="jac",
                             xtol=1e-10, ftol=1e-12, gtol=1e-12, max_nfev=2000)

    # interleaved repeats: these machines are shared, the load drifts
    t_jax, t_fd = [], []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        res = F.fit(guess, [shot], settings)
        t_jax.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        out = run_fd()
        t_fd.append(time.perf_counter() - t0)
    wall_jax, wall_fd = statistics.median(t_jax), statistics.median(t_fd)
    n_res_fd = count[0]
    # cost of one evaluation of each kind, after compile (median of 10)
    jth = jnp.asarray(th0)
    t_r = statistics.median([_timed(lambda: resid_j(jth)) for _ in range(10)])
    t_j = statistics.median([_timed(lambda: F._shot_jacobian(
        jth, guess, base, d1[0], lay.paths, lay.free_init[0], n1)) for _ in range(10)])

    dz = np.abs(out.x - res.value) / res.sigma
    print(f"# range fit: {lay.n} parameters ({', '.join(lay.names())}), 25 stations, "
          f"{n} RK4 steps; {platform.processor() or platform.machine()}, "
          f"jax {jax.__version__}, repeats {a.repeats} (median)")
    print(f"{'solver':42s} {'compile_s':>9s} {'iter':>5s} {'res_evals':>9s} {'jac_evals':>9s} "
          f"{'wall_s':>8s} {'ratio':>6s}")
    print(f"{'sixdof LM + jacfwd (exact)':42s} {compile_jax:9.1f} {res.iterations:5d} "
          f"{res.n_fev:9d} {res.n_jev:9d} {wall_jax:8.3f} {1.0:6.2f}")
    print(f"{'scipy least_squares trf + 2-point FD':42s} {compile_fd:9.1f} {out.njev:5d} "
          f"{n_res_fd:9d} {out.njev:9d} {wall_fd:8.3f} {wall_fd / wall_jax:6.2f}")
    print(f"# same answer: max |theta_fd - theta_jax| / sigma = {dz.max():.2e} "
          f"({res.names[int(np.argmax(dz))]}); cost jax {res.cost:.6f}, fd {out.cost:.6f}; "
          f"converged: jax {res.converged} ({res.message}), fd {out.status > 0} "
          f"({out.message})")
    print(f"# one residual {t_r * 1e3:.1f} ms; one residual + jacfwd Jacobian {t_j * 1e3:.1f} ms "
          f"({t_j / t_r:.1f} residuals; a 2-point FD Jacobian costs {lay.n} residuals)")
    print("# iter: LM iterations (jax) / Jacobian evaluations (fd); res_evals: every residual "
          "evaluation, those of the FD Jacobians included; jax evaluates r and J together")


if __name__ == "__main__":
    from _timing import start_jax  # same folder

    start_jax()
    main()
