"""Tests for the startup procedure (sixdof_jax.cfd.startup) on a stateful lagging oracle.

The oracle, written here, lags a quasi-steady linear model with a time constant τ: at each step
``C ← C_qs + (C − C_qs) e^{−Δt/τ}``, started from the static solution ``C = C_qs`` at its first
request. Reference (closed form): a first-order lag driven by a ramp ``C_qs = c + ċ t`` for
long enough settles at the offset ``−ċ Δt e/(1 − e)``, ``e = e^{−Δt/τ}`` (the discrete lag;
→ ``−ċ τ`` for Δt ≪ τ): the load a long-established motion has at t0.
"""

import math

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
import jax

from tests.helpers import flat_model

from oracles.interface import OracleReply, OracleRequest
from sixdof_jax.aero import Callback
from sixdof_jax.cfd import startup
from sixdof_jax.cfd.coupled import Coupling, propagate_coupled
from sixdof_jax.core.eom import state_derivative
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.core.airdata import air_data

C_A, C_NA, C_MA, C_MQ = 0.3, 10.0, -20.0, -200.0
TAU, DT = 4e-3, 5e-4


def quasi_steady(fc):
    wV = math.sin(fc.alpha) * math.cos(fc.beta)
    vV = math.sin(fc.beta)
    return np.array([C_A, -C_NA * vV, C_NA * wV, 0.0, C_MA * wV + C_MQ * fc.q_hat,
                     -C_MA * vV + C_MQ * fc.r_hat])


class LaggingOracle:
    """Stateful, step-keyed: answers step n once, repeats the cached answer."""

    stateless = False

    def __init__(self, tau):
        self.tau, self.C, self.last, self.reply = tau, None, -1, None
        self.C_qs = []

    def evaluate(self, req):
        if req.step == self.last:
            return self.reply
        assert req.step == self.last + 1, (req.step, self.last)
        C_qs = quasi_steady(req.fc)
        self.C_qs.append(C_qs)
        self.C = C_qs if self.C is None else C_qs + (self.C - C_qs) * math.exp(-req.dt / self.tau)
        self.last, self.reply = req.step, OracleReply(C=self.C.copy())
        return self.reply


def _lin_model():
    from tests.helpers import LinearPitchYaw

    return flat_model(LinearPitchYaw(C_A=C_A, C_Na=C_NA, C_ma=C_MA, C_mq=C_MQ))


@pytest.fixture(scope="module")
def runs():
    x0 = initial_state(_lin_model().planet, lat=0.0, lon=0.0, alt=500.0, v_NED=[600.0, 0, 0],
                       euler=[0.0, math.radians(3.0), 0.0], omega_B=[0.0, 3.0, 0.0])
    n_hist, n = int(6 * TAU / DT), 40
    # derivative estimate at t0 from the quasi-steady model (a surrogate stands in for the CFD)
    lin = _lin_model()
    from sixdof_jax.aero.base import AeroContext

    C0 = lin.aero(air_data(lin, x0, 0.0, lin.rates).fc, AeroContext(0.0, 0, DT)).C
    d = state_derivative(lin, x0, 0.0, C0)[0]
    xdot0 = (d.v_B, d.omega_B)
    hist = startup.history(lin, x0, 0.0, dt=DT, n_hist=n_hist, xdot0=xdot0)
    oracle = LaggingOracle(TAU)
    model = flat_model(Callback(oracle=oracle, jacobian="none"))
    tr = propagate_coupled(model, x0, dt=DT, n_steps=n, coupling=Coupling(k=1), history=hist)
    out = {"startup": dict(tr=tr, C_qs=np.array(oracle.C_qs), n_hist=n_hist)}
    # the cold start: a fresh oracle started from its static solution at t0 and driven along
    # the same free flight (so that only the flow field's history differs)
    cold = LaggingOracle(TAU)
    C_cold = []
    for i in range(n):
        xi = jax.tree.map(lambda a: a[n_hist + i], tr.x)
        fc = air_data(lin, xi, float(tr.t[n_hist + i]), lin.rates).fc
        fc = type(fc)(*(float(v) for v in fc))
        C_cold.append(cold.evaluate(OracleRequest(t=float(tr.t[n_hist + i]), step=i, dt=DT,
                                                  fc=fc)).C)
    out["cold"] = dict(C=np.array(C_cold), C_qs=np.array(cold.C_qs))
    out["hist"], out["x0"], out["xdot0"] = hist, x0, xdot0
    return out


def test_history_matches_value_and_derivative_at_t0(runs):
    """One step back: v_B, ω_B exactly linear; r_I and q_IB to second order in Δt."""
    from sixdof_jax.core.rotations import quat_exp, quat_mul, quat_to_dcm

    hist, x0, (vdot, wdot) = runs["hist"], runs["x0"], runs["xdot0"]
    x1 = jax.tree.map(lambda a: np.asarray(a[-1]), hist)
    np.testing.assert_allclose(x1.v_B, x0.v_B - vdot * DT, rtol=1e-14)
    np.testing.assert_allclose(x1.omega_B, x0.omega_B - wdot * DT, rtol=0, atol=1e-12)
    R0 = np.asarray(quat_to_dcm(x0.att))
    v_I0 = R0 @ np.asarray(x0.v_B)
    w, v, vd, wd = (np.asarray(a) for a in (x0.omega_B, x0.v_B, vdot, wdot))
    a_B = np.cross(w, v) + vd  # r'' = R a_B
    j_B = np.cross(w, a_B) + np.cross(wd, v) + np.cross(w, vd)  # d3r/dt3 = R j_B (v_B is linear)
    r_taylor = np.asarray(x0.r_I) - v_I0 * DT + R0 @ a_B * DT**2 / 2 - R0 @ j_B * DT**3 / 6
    # the fourth-order remainder: ~ |ω̇| |ω| |v| Δt⁴/8 ≈ 1e-9 m (the third-order term is 6e-6 m)
    assert np.linalg.norm(x1.r_I - r_taylor) < 2e-8
    q_taylor = quat_mul(x0.att, quat_exp(0.5 * (-w * DT + 0.5 * wd * DT**2)))
    assert np.linalg.norm(x1.att - np.asarray(q_taylor)) < 1e-6  # O(|ω||ω̇|Δt³) ≈ 2e-7


def test_startup_gives_established_loads_and_cold_start_a_transient(runs):
    su, cold = runs["startup"], runs["cold"]
    nh = su["n_hist"]
    C_su = np.asarray(su["tr"].C)
    C_cold = cold["C"]
    # the established load at t0: quasi-steady value minus the discrete ramp lag, with the
    # ramp rate ċ of C_qs along the forced motion at t0 (second-order backward difference)
    qs = su["C_qs"]
    np.testing.assert_allclose(cold["C_qs"], qs[nh:], rtol=1e-12, atol=1e-15)  # same motion
    cdot = (3 * qs[nh] - 4 * qs[nh - 1] + qs[nh - 2]) / (2 * DT)
    e = math.exp(-DT / TAU)
    lag = -cdot * DT * e / (1 - e)
    established = qs[nh] + lag
    rows = []
    for i, name in ((2, "C_N"), (4, "C_M")):
        mis_su = abs(C_su[nh, i] - established[i])
        mis_cold = abs(C_cold[0, i] - established[i])
        rows.append((name, qs[nh, i], lag[i], mis_su, mis_cold))
        # startup: within 5 % of the lag it corrects; cold start: misses by the whole lag
        assert mis_su < 0.05 * abs(lag[i])
        assert mis_cold == pytest.approx(abs(lag[i]), rel=0.05)
    print("\nloads at t0: quasi-steady, lag of an established motion, mismatch of each start:")
    for name, q, lg, a, b in rows:
        print(f"{name}: C_qs = {q:+.5f}  lag = {lg:+.5f}  |startup - established| = {a:.2e}  "
              f"|cold - established| = {b:.2e} ({a / abs(lg):.1%} vs {b / abs(lg):.1%} of the lag)")
    # the transient the startup avoids: along the same motion the two flow fields differ by
    # d_n = d_0 e^{-n Δt/τ} (a linear lag forgets its initial state at its own rate)
    d = C_cold - C_su[nh:]
    decay = np.exp(-np.arange(d.shape[0]) * DT / TAU)
    np.testing.assert_allclose(d, d[:1] * decay[:, None], rtol=1e-9, atol=1e-14)
    m = int(2 * TAU / DT)
    print(f"cold - startup C_N: {d[0, 2]:+.3e} at t0, {d[m, 2]:+.3e} after 2 tau "
          f"(= e^-2 x, as a first-order lag forgets)")


def test_bad_history_settings_are_named():
    lin = _lin_model()
    x0 = initial_state(lin.planet, lat=0.0, lon=0.0, alt=500.0, v_NED=[600.0, 0, 0],
                       euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="n_hist must be a positive int"):
        startup.history(lin, x0, 0.0, dt=DT, n_hist=0)
    with pytest.raises(ValueError, match="tau_s must be > 0"):
        startup.history(lin, x0, 0.0, dt=DT, n_hist=3, tau_s=-1.0)
