"""Generate the shipped synthetic ballistic-range data set (``sixdof_jax/data/range/``).

An INDEPENDENT simulator: numpy and scipy only (nothing from ``sixdof_jax`` or ``oracles``),
a rigid body on a flat, non-rotating range (x downrange = north, y right = east, z down),
uniform gravity, still constant air, the linear aeroballistic coefficients of range data
reduction written out from their textbook form (Chapman & Kirk, "A method for extracting
aerodynamic coefficients from free-flight data", AIAA J. 8 (4), 1970; the sign convention of
``docs/design.md`` section 3: F_B = Q S [-C_A, C_Y, -C_N], M_B = Q S d [C_l, C_m, C_n]), a
scalar-first quaternion attitude, integrated by ``scipy.integrate.solve_ivp`` (DOP853,
rtol = atol = 1e-12) and sampled at the stations. Gaussian noise of known sigma (seeded) is
added; the exact values, the true parameters and the noise are written to the truth file.

Run from the repository root (it overwrites the shipped files; the output is deterministic):

    python tools/make_range_data.py [--out sixdof_jax/data/range]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

# -- the range and the model (the Army-Navy Basic Finner of the seed paper's Table 1) ----------
G = 9.80665                                  # m/s^2, down
P_PA, T_K, R_GAS, GAMMA = 101325.0, 288.15, 287.05287, 1.4
RHO = P_PA / (R_GAS * T_K)
SOUND = math.sqrt(GAMMA * R_GAS * T_K)
DIAM = 0.030                                 # m, reference length
AREA = math.pi * DIAM ** 2 / 4.0             # m^2
MASS = 1.588                                 # kg
INERTIA = np.array([1.92526e-4, 9.87035e-3, 9.87035e-3])   # kg m^2, principal

#: the hidden truth: a finner at Mach 2.5 (per radian; C_mq stands for C_mq + C_ma_dot)
TRUTH = {"C_X0": 0.52, "C_X2": 11.0, "C_Na": 10.6, "C_ma": -18.3, "C_mq": -295.0,
         "C_lp": -16.5}

#: the stations: 25 over 200 m at 850 m/s (0.235 s), as in an indoor-outdoor range
T_STATIONS = np.linspace(0.0, 0.235, 25)
#: the noise: 0.5 mm on position, 0.1 deg on the angles (one sigma)
SIGMA = np.array([0.5e-3, 0.5e-3, 0.5e-3, 0.1, 0.1, 0.1])   # m, m, m, deg, deg, deg
SEED = 20251223

#: three shots at 850 m/s with growing yaw: (x, y, z [m], u, v, w NED [m/s], phi, theta, psi
#: [deg], p, q, r [deg/s]) at the first station
SHOTS = {
    "anf_shot1": [0.0, 0.0, -1.5, 850.0, 0.4, -0.3, 10.0, 0.6, -0.4, 1700.0, 250.0, 400.0],
    "anf_shot2": [0.0, 0.0, -1.5, 845.0, -0.8, 0.5, -20.0, 1.2, -0.9, 1500.0, -550.0, 800.0],
    "anf_shot3": [0.0, 0.0, -1.5, 855.0, 1.1, -1.0, 5.0, -1.8, 1.5, 1900.0, 900.0, -1100.0],
}


def body_to_ned(q):
    """Direction cosines of the body axes in NED from the unit quaternion (w, x, y, z)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])


def quaternion_321(phi, theta, psi):
    """The quaternion of 3-2-1 Euler angles: yaw psi, then pitch theta, then roll phi."""
    def axis(k, a):
        q = np.zeros(4)
        q[0], q[k] = math.cos(a / 2), math.sin(a / 2)
        return q

    def mul(a, b):
        a0, av, b0, bv = a[0], a[1:], b[0], b[1:]
        return np.concatenate([[a0 * b0 - av @ bv], a0 * bv + b0 * av + np.cross(av, bv)])

    return mul(mul(axis(3, psi), axis(2, theta)), axis(1, phi))


def euler_321(R):
    """(phi, theta, psi) [rad] of a body-to-NED matrix."""
    return (math.atan2(R[2, 1], R[2, 2]), -math.asin(float(np.clip(R[2, 0], -1, 1))),
            math.atan2(R[1, 0], R[0, 0]))


def derivative(_t, s, c):
    """d/dt of (r_NED, v_B, q, omega_B): Newton-Euler in body axes, principal inertia."""
    v_B, q, om = s[3:6], s[6:10], s[10:13]
    R = body_to_ned(q)
    u, v, w = v_B
    V = float(np.linalg.norm(v_B))
    qbar = 0.5 * RHO * V * V
    yaw2 = (v * v + w * w) / (V * V)            # sin^2 of the total angle of attack
    k = DIAM / (2.0 * V)                         # p_hat = p d / (2 V)
    force = qbar * AREA * np.array([
        -(c["C_X0"] + c["C_X2"] * yaw2),         # axial, positive aft
        -c["C_Na"] * v / V,                      # side
        -c["C_Na"] * w / V,                      # minus the normal force (positive up)
    ]) + MASS * (R.T @ np.array([0.0, 0.0, G]))
    moment = qbar * AREA * DIAM * np.array([
        c["C_lp"] * om[0] * k,
        c["C_ma"] * w / V + c["C_mq"] * om[1] * k,
        -c["C_ma"] * v / V + c["C_mq"] * om[2] * k,
    ])
    dv = force / MASS - np.cross(om, v_B)
    dom = (moment - np.cross(om, INERTIA * om)) / INERTIA
    w0, x, y, z = q
    p, qq, r = om
    dq = 0.5 * np.array([-x * p - y * qq - z * r, w0 * p + y * r - z * qq,
                         w0 * qq + z * p - x * r, w0 * r + x * qq - y * p])
    return np.concatenate([R @ v_B, dv, dq, dom])


def fly(init, t, coeffs=TRUTH):
    """Exact station values (K, 6): x, y, z [m] and phi, theta, psi [deg]."""
    init = np.asarray(init, float)
    d2r = math.pi / 180
    q0 = quaternion_321(*(init[6:9] * d2r))
    s0 = np.concatenate([init[0:3], body_to_ned(q0).T @ init[3:6], q0, init[9:12] * d2r])
    sol = solve_ivp(derivative, (t[0], t[-1]), s0, method="DOP853", t_eval=t, rtol=1e-12,
                    atol=1e-12, args=(coeffs,))
    if not sol.success:
        raise RuntimeError(sol.message)
    out = np.empty((len(t), 6))
    for i in range(len(t)):
        s = sol.y[:, i]
        out[i, :3] = s[:3]
        out[i, 3:] = np.degrees(euler_321(body_to_ned(s[6:10])))
    return out


def write_shot(path, t, y, roll_every=2):
    """Station CSV (docs/reconstruct.md): roll read at every ``roll_every``-th station."""
    with open(path, "w", newline="") as fh:
        fh.write(f"# synthetic range shot {path.stem}: tools/make_range_data.py (scipy DOP853, "
                 f"independent of sixdof_jax); truth in truth.json\n")
        w = csv.writer(fh)
        w.writerow(["t_s", "x_m", "y_m", "z_m", "phi_deg", "theta_deg", "psi_deg"])
        for i, (ti, row) in enumerate(zip(t, y)):
            cells = [f"{v:.6f}" if j < 3 else f"{v:.4f}" for j, v in enumerate(row)]
            if i % roll_every:
                cells[3] = ""
            w.writerow([f"{ti:.6f}", *cells])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("sixdof_jax/data/range"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    truth = {"generator": "tools/make_range_data.py", "integrator": "scipy solve_ivp DOP853, "
             "rtol = atol = 1e-12", "seed": SEED, "aero": TRUTH,
             "vehicle": {"m_kg": MASS, "I_B_kg_m2": INERTIA.tolist(), "S_m2": AREA,
                         "L_m": DIAM},
             "air": {"p_Pa": P_PA, "T_K": T_K, "R_J_kgK": R_GAS, "rho_kg_m3": RHO,
                     "a_m_s": SOUND},
             "g_m_s2": G, "sigma": dict(zip(["x_m", "y_m", "z_m", "phi_deg", "theta_deg",
                                             "psi_deg"], SIGMA.tolist())),
             "initial_columns": ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "phi_deg",
                                 "theta_deg", "psi_deg", "p_deg_s", "q_deg_s", "r_deg_s"],
             "shots": {}}
    for name, init in SHOTS.items():
        exact = fly(init, T_STATIONS)
        noisy = exact + rng.normal(0.0, 1.0, exact.shape) * SIGMA
        write_shot(args.out / f"{name}.csv", T_STATIONS, noisy)
        truth["shots"][name] = {"initial": init, "exact": exact.round(12).tolist(),
                                "t_s": T_STATIONS.tolist()}
    (args.out / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    print(f"wrote {len(SHOTS)} shots and truth.json to {args.out}")


if __name__ == "__main__":
    main()
