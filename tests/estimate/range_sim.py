"""An independent 6-DOF range simulator for the reconstruction tests (numpy + scipy only).

Flat Earth (x north = downrange, y east, z down), uniform gravity, constant air, a body-axis
quaternion state, and the linear aeroballistic coefficients written out again from their
textbook form (range data reduction's Chapman–Kirk model; sign convention of
``docs/design.md`` section 3: F_B = QS[-C_A, C_Y, -C_N], M_B = QSd[C_l, C_m, C_n]). Integrated
with scipy's DOP853 at rtol = atol = 1e-12. Nothing here calls sixdof_jax.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

G = 9.80665  # m/s^2
R_AIR, P_AIR, T_AIR = 287.05287, 101325.0, 288.15
RHO = P_AIR / (R_AIR * T_AIR)  # kg/m^3
A_SOUND = math.sqrt(1.4 * R_AIR * T_AIR)

# ANF-like vehicle (paper Table 1) and its Mach 2.5 coefficients (DREV Table IX magnitudes)
D = 0.030
S = math.pi * D * D / 4
MASS = 1.588
I_XX, I_YY = 1.92526e-4, 9.87035e-3
TRUE_AERO = {"C_X0": 0.47, "C_X2": 12.0, "C_Na": 10.0, "C_ma": -17.5, "C_mq": -310.0,
             "C_lp": -18.0}


def _quat_to_dcm(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _euler_to_quat(phi, theta, psi):
    # q = q_z(psi) q_y(theta) q_x(phi), scalar first
    cf, sf = math.cos(phi / 2), math.sin(phi / 2)
    ct, st = math.cos(theta / 2), math.sin(theta / 2)
    cp, sp = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([cp * ct * cf + sp * st * sf, cp * ct * sf - sp * st * cf,
                     cp * st * cf + sp * ct * sf, sp * ct * cf - cp * st * sf])


def _rhs(_t, s, c):
    v_B, q, w = s[3:6], s[6:10], s[10:13]
    R = _quat_to_dcm(q / np.linalg.norm(q))  # body -> NED
    u, v, ww = v_B
    V = math.sqrt(u * u + v * v + ww * ww)
    Q = 0.5 * RHO * V * V
    d2 = (v * v + ww * ww) / (V * V)
    h = D / (2 * V)
    C_A = c["C_X0"] + c["C_X2"] * d2
    C_Y = -c["C_Na"] * v / V
    C_N = c["C_Na"] * ww / V
    C_l = c["C_lp"] * w[0] * h
    C_m = c["C_ma"] * ww / V + c["C_mq"] * w[1] * h
    C_n = -c["C_ma"] * v / V + c["C_mq"] * w[2] * h
    F = Q * S * np.array([-C_A, C_Y, -C_N]) + MASS * R.T @ np.array([0.0, 0.0, G])
    M = Q * S * D * np.array([C_l, C_m, C_n])
    I = np.array([I_XX, I_YY, I_YY])
    v_dot = F / MASS - np.cross(w, v_B)
    w_dot = (M - np.cross(w, I * w)) / I
    q_dot = 0.5 * np.array([-q[1] * w[0] - q[2] * w[1] - q[3] * w[2],
                            q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
                            q[0] * w[1] + q[3] * w[0] - q[1] * w[2],
                            q[0] * w[2] + q[1] * w[1] - q[2] * w[0]])
    return np.concatenate([R @ v_B, v_dot, q_dot, w_dot])


def simulate(init, t_s, aero=TRUE_AERO):
    """Exact station values (K, 6): x, y, z [m], phi, theta, psi [rad] at times ``t_s``.

    ``init``: x, y, z, vx, vy, vz (NED), phi, theta, psi, p, q, r at ``t_s[0]`` (SI).
    """
    init = np.asarray(init, float)
    q0 = _euler_to_quat(*init[6:9])
    R0 = _quat_to_dcm(q0)
    s0 = np.concatenate([init[0:3], R0.T @ init[3:6], q0, init[9:12]])
    sol = solve_ivp(_rhs, (t_s[0], t_s[-1]), s0, method="DOP853", t_eval=t_s, rtol=1e-12,
                    atol=1e-12, args=(aero,))
    assert sol.success, sol.message
    out = np.empty((len(t_s), 6))
    for k in range(len(t_s)):
        s = sol.y[:, k]
        R = _quat_to_dcm(s[6:10] / np.linalg.norm(s[6:10]))
        out[k, :3] = s[:3]
        out[k, 3] = math.atan2(R[2, 1], R[2, 2])
        out[k, 4] = -math.asin(max(-1.0, min(1.0, R[2, 0])))
        out[k, 5] = math.atan2(R[1, 0], R[0, 0])
    return out


def shot_init(yaw_deg, p_rad_s=30.0, speed=850.0):
    """An initial state with about ``yaw_deg`` of yaw (angular rate kick + angle offset)."""
    y = math.radians(yaw_deg)
    return np.array([0.0, 0.0, -1.5, speed, 0.0, 0.0, 0.2, 0.6 * y, -0.4 * y, p_rad_s,
                     60.0 * y, 90.0 * y])


def case_dict(aero_guess, fit=None):
    """A case-file dict (as parsed TOML) for the ANF-like vehicle on the flat range."""
    return {
        "vehicle": {"m_kg": MASS, "I_B_kg_m2": [I_XX, I_YY, I_YY], "S_m2": S, "L_m": D},
        "planet": {"model": "flat", "g0_m_s2": G},
        "atmosphere": {"model": "constant", "p_Pa": P_AIR, "T_K": T_AIR, "R_J_kgK": R_AIR},
        "aero": {"model": "aeroballistic", "rates": "inertial", **aero_guess},
        "initial": {"alt_m": 0.0, "v_NED_m_s": [1.0, 0.0, 0.0]},
        "integration": {"dt_s": 1e-3, "n_steps": 1},
        **({"fit": fit} if fit is not None else {}),
    }
