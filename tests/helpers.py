"""Shared test helpers: small models built by hand and an independent numpy 6-DOF reference."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import ok as _ok
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.wind import NoWind
from sixdof_jax.core.model import Model
from sixdof_jax.env.planet import Planet
from sixdof_jax.core.vehicle import Vehicle

P_SL, T_SL = 101325.0, 288.15
RHO_SL = P_SL / (287.05287 * T_SL)  # kg/m^3, ideal gas with the US76 R


@pytree_dataclass
class LinearPitchYaw:
    """Axisymmetric linear aero (test-local): normal force, static and damping moments."""

    C_A: float
    C_Na: float
    C_ma: float
    C_mq: float

    def __call__(self, fc, ctx):
        vV = jnp.sin(fc.beta)
        wV = jnp.sin(fc.alpha) * jnp.cos(fc.beta)
        z = 0.0 * vV
        return _ok(jnp.stack([self.C_A + z, -self.C_Na * vV, self.C_Na * wV, z,
                              self.C_ma * wV + self.C_mq * fc.q_hat,
                              -self.C_ma * vV + self.C_mq * fc.r_hat]))


def finner_vehicle():
    d = 0.03
    return Vehicle.create(m_kg=1.588, I_B_kg_m2=[1.92526e-4, 9.87035e-3, 9.87035e-3],
                          S_m2=np.pi * d * d / 4, L_m=d)


def flat_model(aero, vehicle=None, g0=9.80665):
    return Model(vehicle=vehicle or finner_vehicle(), planet=Planet.flat(g0_m_s2=g0),
                 atmosphere=Atmosphere.constant(P_SL, T_SL), wind=NoWind(), aero=aero,
                 rates="inertial")


def paper_eq5(phi, theta, psi):
    """R_IB as printed in the paper, equation (5), element by element."""
    c, s = np.cos, np.sin
    return np.array(
        [
            [c(psi) * c(theta), c(psi) * s(phi) * s(theta) - c(phi) * s(psi),
             s(phi) * s(psi) + c(phi) * c(psi) * s(theta)],
            [c(theta) * s(psi), c(phi) * c(psi) + s(phi) * s(psi) * s(theta),
             c(phi) * s(psi) * s(theta) - c(psi) * s(phi)],
            [-s(theta), c(theta) * s(phi), c(phi) * c(theta)],
        ]
    )


# --- an independent numpy implementation of the flat-Earth 6-DOF with LinearPitchYaw aero ----

def _qmul(p, q):
    pw, pv = p[0], p[1:]
    qw, qv = q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


def _qdcm(q):
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def reference_rhs_flat(m, I, S, d, rho, g0, C_A, C_Na, C_ma, C_mq):
    """Right-hand side y' = f(t, y) with y = [r_I, v_B, q_IB, omega_B] (13,), written from
    Etkin's body-axis equations without using any sixdof_jax code."""
    I = np.asarray(I, float)
    Iinv = np.linalg.inv(I)

    def f(t, y):
        r, v, q, w = y[0:3], y[3:6], y[6:10], y[10:13]
        R = _qdcm(q)
        V = np.linalg.norm(v)
        Q = 0.5 * rho * V * V
        vV, wV = v[1] / V, v[2] / V
        qh, rh = w[1] * d / (2 * V), w[2] * d / (2 * V)
        F = Q * S * np.array([-C_A, -C_Na * vV, -C_Na * wV])
        M = Q * S * d * np.array([0.0, C_ma * wV + C_mq * qh, -C_ma * vV + C_mq * rh])
        g_B = R.T @ np.array([0.0, 0.0, g0])
        vdot = F / m + g_B - np.cross(w, v)
        wdot = Iinv @ (M - np.cross(w, I @ w))
        qdot = 0.5 * _qmul(q, np.concatenate([[0.0], w]))
        return np.concatenate([R @ v, vdot, qdot, wdot])

    return f


# --- a flat-Earth drop of the ANF as a case dict, and a TOML writer for such dicts ----------

FLAT_DROP = {"vehicle": {"use": "anf"}, "planet": {"model": "flat"},
             "atmosphere": {"model": "constant", "p_Pa": 101325.0, "T_K": 288.15},
             "aero": {"model": "surrogate", "name": "anf", "rates": "inertial"},
             "initial": {"north_m": 0.0, "east_m": 0.0, "alt_m": 1000.0,
                         "v_NED_m_s": [50.0, 0.0, 0.0]},
             "integration": {"dt_s": 100.0, "n_steps": 1}}


def case_toml(data: dict) -> str:
    """A tiny TOML writer for the flat tables of a case given as a dict."""
    lines = []
    for t, kv in data.items():
        lines.append(f"[{t}]")
        for k, v in kv.items():
            lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def _toml_value(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def run_kill_plan(tmp_path, plan: dict):
    """Run tests/montecarlo/kill_anywhere.py on ``plan`` (in a child process, as a fresh
    process would) and return ``(result, stderr)``; the result is the driver's JSON report."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    out = subprocess.run([sys.executable, str(root / "tests/montecarlo/kill_anywhere.py"),
                          str(tmp_path / "plan.json")], cwd=root, capture_output=True,
                         text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((tmp_path / "plan.json.out").read_text())
    print(f"\n{res['kills']} kills in {res['tries']} tries, {len(res['cuts'])} files cut: "
          f"{res['cuts']}")
    assert res["kills"] >= 20 and len(res["cuts"]) >= 10
    return res, out.stderr


def richardson(ev, z0, j, h):
    """Central difference of an optimize ``Evaluator``'s values ``ev.f(z)[1]`` in variable
    ``j`` at ``z0``, with one Richardson step (truncation O(h^4))."""
    def d(step):
        e = np.zeros_like(z0)
        e[j] = step
        return (ev.f(z0 + e)[1] - ev.f(z0 - e)[1]) / (2 * step)
    return (4 * d(h / 2) - d(h)) / 3


def short_rcs_case(tmp_path):
    """The shipped ``anf_rcs_pulse`` coupled case cut to 3 steps, 2 history steps and k = 2,
    written to ``tmp_path / "short.toml"``: each replaced text must occur exactly once."""
    from sixdof_jax.io.case import case_path

    text = case_path("anf_rcs_pulse").read_text()
    for old, new in (("n_steps = 60", "n_steps = 3"), ("n_hist = 8", "n_hist = 2"),
                     ("\nk = 4 ", "\nk = 2 ")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / "short.toml"
    path.write_text(text)
    return path
