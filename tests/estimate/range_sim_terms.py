"""An independent 6-DOF range simulator with the range-reduction terms (numpy + scipy only).

As tests/estimate/range_sim.py (flat range, x north = downrange, z down, uniform gravity,
constant air, a body-axis quaternion state, scipy's DOP853 at rtol = atol = 1e-12), for any
axisymmetric vehicle, with the aeroballistic coefficients and the range-reduction terms
written out again from their textbook form: trim C_m0, C_n0 (body-fixed), fin cant C_l_delta
delta_f, Magnus force C_Ypa and moment C_npa (at right angles to the plane of yaw), C_Nq,
cubic C_Na3 and C_ma3. Sign convention of docs/design.md section 3: F_B = QS[-C_A, C_Y,
-C_N], M_B = QSd[C_l, C_m, C_n]. Nothing here calls sixdof_jax.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from tests.estimate.range_sim import G, RHO, _euler_to_quat, _quat_to_dcm


def _rhs(_t, s, c, veh):
    m, d, I_x, I_y = veh["m"], veh["d"], veh["I_x"], veh["I_y"]
    S = math.pi * d * d / 4
    v_B, q, w = s[3:6], s[6:10], s[10:13]
    R = _quat_to_dcm(q / np.linalg.norm(q))  # body -> NED
    u, v, ww = v_B
    V = math.sqrt(u * u + v * v + ww * ww)
    Q = 0.5 * RHO * V * V
    d2 = (v * v + ww * ww) / (V * V)
    h = d / (2 * V)
    p_h, q_h, r_h = w[0] * h, w[1] * h, w[2] * h
    g = lambda k: c.get(k, 0.0)  # noqa: E731
    C_N_a = g("C_Na") + g("C_Na3") * d2  # cubic normal force
    C_m_a = g("C_ma") + g("C_ma3") * d2
    C_A = g("C_X0") + g("C_X2") * d2
    # normal force opposes the crossflow (v, w); Magnus force along V x x_B = (0, w, -v)/V
    C_Y = -C_N_a * v / V + g("C_Nq") * r_h + g("C_Ypa") * p_h * ww / V
    C_N = C_N_a * ww / V + g("C_Nq") * q_h + g("C_Ypa") * p_h * v / V
    C_l = g("C_lp") * p_h + g("C_l_delta") * g("delta_f")
    # static moment about (0, w, -v), Magnus moment along the crossflow (0, v, w)
    C_m = C_m_a * ww / V + g("C_mq") * q_h + g("C_npa") * p_h * v / V + g("C_m0")
    C_n = -C_m_a * v / V + g("C_mq") * r_h + g("C_npa") * p_h * ww / V + g("C_n0")
    F = Q * S * np.array([-C_A, C_Y, -C_N]) + m * R.T @ np.array([0.0, 0.0, G])
    M = Q * S * d * np.array([C_l, C_m, C_n])
    I = np.array([I_x, I_y, I_y])
    v_dot = F / m - np.cross(w, v_B)
    w_dot = (M - np.cross(w, I * w)) / I
    q_dot = 0.5 * np.array([-q[1] * w[0] - q[2] * w[1] - q[3] * w[2],
                            q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
                            q[0] * w[1] + q[3] * w[0] - q[1] * w[2],
                            q[0] * w[2] + q[1] * w[1] - q[2] * w[0]])
    return np.concatenate([R @ v_B, v_dot, q_dot, w_dot])


def simulate(init, t_s, aero, veh):
    """Exact station values (K, 6): x, y, z [m], phi, theta, psi [rad] at times ``t_s``;
    ``init`` as range_sim.simulate's, ``veh`` = {m, d, I_x, I_y} (SI)."""
    init = np.asarray(init, float)
    q0 = _euler_to_quat(*init[6:9])
    R0 = _quat_to_dcm(q0)
    s0 = np.concatenate([init[0:3], R0.T @ init[3:6], q0, init[9:12]])
    sol = solve_ivp(_rhs, (t_s[0], t_s[-1]), s0, method="DOP853", t_eval=t_s, rtol=1e-12,
                    atol=1e-12, args=(aero, veh))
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


def case_dict(aero, veh):
    """A case-file dict (as parsed TOML) for ``veh`` on the flat range with ``aero``."""
    from tests.estimate.range_sim import P_AIR, R_AIR, T_AIR

    d = veh["d"]
    return {
        "vehicle": {"m_kg": veh["m"], "I_B_kg_m2": [veh["I_x"], veh["I_y"], veh["I_y"]],
                    "S_m2": math.pi * d * d / 4, "L_m": d},
        "planet": {"model": "flat", "g0_m_s2": G},
        "atmosphere": {"model": "constant", "p_Pa": P_AIR, "T_K": T_AIR, "R_J_kgK": R_AIR},
        "aero": {"model": "aeroballistic", "rates": "inertial", **aero},
        "initial": {"alt_m": 0.0, "v_NED_m_s": [1.0, 0.0, 0.0]},
        "integration": {"dt_s": 1e-3, "n_steps": 1},
    }
