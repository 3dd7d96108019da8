"""An independent point-mass model of the shipped shell (numpy, scipy, pymap3d, ambiance).

Written for the tests from the textbook equations, not from sixdof_jax: the shell is a point
mass with drag ``½ ρ V² S C_X0(M)`` along the air-relative velocity (C_X0 interpolated
linearly in the case file's own Mach table), WGS-84 gravity with J2 (the published constants
of NIMA TR8350.2), the US Standard Atmosphere 1976 (``ambiance``), integrated in the rotating
Earth-fixed frame with the Coriolis and centrifugal terms (``scipy.integrate.solve_ivp``,
DOP853, tight tolerances), to the crossing of the ellipsoid (geodetic height 0, ``pymap3d``).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import ambiance
import numpy as np
import pymap3d
from scipy.integrate import solve_ivp

CASES = Path(__file__).resolve().parents[2] / "sixdof_jax" / "data" / "cases"
MU = 3.986004418e14  # TR8350.2 GM [m^3/s^2]
A_E = 6378137.0
J2 = 1.08262998905e-3  # TR8350.2: -sqrt(5) C20, C20 = -4.84166774985e-4
OMEGA = 7.292115e-5
W = np.array([0.0, 0.0, OMEGA])


def shell_data(name="shell_155"):
    with open(CASES / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


_H = np.linspace(0.0, 20000.0, 20001)
_ATM = ambiance.Atmosphere(_H)
_RHO, _A = _ATM.density, _ATM.speed_of_sound  # tabulated once, every metre


def geodetic_height(r):
    """Heikkinen's closed-form ECEF -> geodetic height (WGS-84), exact to micrometres."""
    f = 1 / 298.257223563
    b = A_E * (1 - f)
    e2 = f * (2 - f)
    x, y, z = r
    p = math.hypot(x, y)
    F = 54 * b * b * z * z
    G = p * p + (1 - e2) * z * z - e2 * (A_E * A_E - b * b)
    c = e2 * e2 * F * p * p / G ** 3
    s = (1 + c + math.sqrt(c * c + 2 * c)) ** (1 / 3)
    P = F / (3 * (s + 1 / s + 1) ** 2 * G * G)
    Q = math.sqrt(1 + 2 * e2 * e2 * P)
    r0 = (-P * e2 * p / (1 + Q)
          + math.sqrt(0.5 * A_E * A_E * (1 + 1 / Q) - P * (1 - e2) * z * z / (Q * (1 + Q))
                      - 0.5 * P * p * p))
    U = math.hypot(p - e2 * r0, z)
    V = math.sqrt((p - e2 * r0) ** 2 + (1 - e2) * z * z)
    return U * (1 - b * b / (A_E * V))


def _gravity(r):
    x, y, z = r
    rn = math.sqrt(x * x + y * y + z * z)
    k = 1.5 * J2 * (A_E / rn) ** 2
    zz = 5.0 * z * z / (rn * rn)
    f = -MU / rn ** 3
    return f * np.array([x * (1 + k * (1 - zz)), y * (1 + k * (1 - zz)), z * (1 + k * (3 - zz))])


def impact(elev_deg, azim_deg, data=None, *, speed=None, rtol=1e-11):
    """``(north, east, t)`` of the impact relative to the launch point, for a gun elevation
    and azimuth (degrees)."""
    d = shell_data() if data is None else data
    ini, veh, aer = d["initial"], d["vehicle"], d["aero"]
    lat0, lon0, h0 = ini["lat_deg"], ini["lon_deg"], ini["alt_m"]
    v0 = ini["speed_m_s"] if speed is None else speed
    m, S = veh["m_kg"], veh["S_m2"]
    mach_t, cx_t = np.array(aer["mach"]), np.array(aer["C_X0"])
    r0 = np.array(pymap3d.geodetic2ecef(lat0, lon0, h0))
    g, c = math.radians(elev_deg), math.radians(azim_deg)
    e, n, u = v0 * math.cos(g) * math.sin(c), v0 * math.cos(g) * math.cos(c), v0 * math.sin(g)
    v0e = np.array(pymap3d.enu2uvw(e, n, u, lat0, lon0))

    alt = geodetic_height

    def rhs(t, y):
        r, v = y[:3], y[3:]
        h = max(alt(r), 0.0)
        V = math.sqrt(v @ v)
        M = V / np.interp(h, _H, _A)
        cx = np.interp(M, mach_t, cx_t)
        a_d = -0.5 * np.interp(h, _H, _RHO) * V * S * cx / m * v
        a = _gravity(r) + a_d - 2 * np.cross(W, v) - np.cross(W, np.cross(W, r))
        return np.concatenate([v, a])

    def hit(t, y):
        return alt(y[:3])
    hit.terminal, hit.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 200.0), np.concatenate([r0, v0e]), method="DOP853",
                    rtol=rtol, atol=1e-6, events=hit)
    t_i = sol.t_events[0][0]
    r_i = sol.y_events[0][0][:3]
    lat, lon, h = pymap3d.ecef2geodetic(*r_i)
    nn, ee, _ = pymap3d.geodetic2ned(lat, lon, h, lat0, lon0, h0)
    return float(nn), float(ee), float(t_i)
