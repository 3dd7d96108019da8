"""Tests for RCS jets: the plenum ramp (eq 25), ratios (26–27), nozzle thrust, the coupled driver.

References: the closed form of a slew-rate-limited step (up at k_p+, down at k_p−, substep by
substep); the isentropic convergent-nozzle relations written out here from Anderson,
*Modern Compressible Flow* (sonic throat: p* = p0 (2/(γ+1))^(γ/(γ−1)), ṁ V* = γ p* A); the
rigid-body closed forms (constant torque about a principal axis from rest: ω = M t / I; a
constant body force through the CG: m Δv = F t).
"""

import dataclasses

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
import jax.numpy as jnp

from tests.helpers import flat_model

from oracles import jets as nozzle
from sixdof_jax.aero import NoAero, Surrogate
from sixdof_jax.aero.jet_interaction import JetInteraction
from sixdof_jax.cfd import jets as J
from sixdof_jax.cfd.coupled import Coupling, propagate_coupled
from sixdof_jax.core.rotations import quat_to_dcm
from sixdof_jax.env.kinematics import initial_state

P_INF, T_INF = 101325.0, 288.15
GAM = 1.4


def _thrust_reference(p0, p_inf, A):
    """Anderson's sonic-throat thrust, written independently (choked only)."""
    p_star = p0 * (2 / (GAM + 1)) ** (GAM / (GAM - 1))
    T_ratio = 2 / (GAM + 1)  # T*/T0
    rho_star_a_star2 = GAM * p_star  # ρ* a*² = γ p*
    assert p_star > p_inf and T_ratio > 0
    return rho_star_a_star2 * A + (p_star - p_inf) * A


def test_nozzle_thrust_closed_forms_and_continuity():
    A = 2e-5
    for p0 in (5e5, 2e6):
        assert nozzle.nozzle_thrust(p0, P_INF, A) == pytest.approx(
            _thrust_reference(p0, P_INF, A), rel=1e-14)
    assert nozzle.nozzle_thrust(0.9 * P_INF, P_INF, A) == 0.0
    # unchoked branch: ṁ V_e = ρ V² A = γ p M² A with the isentropic exit Mach
    p0 = 1.3 * P_INF
    Me2 = 2 / (GAM - 1) * ((p0 / P_INF) ** ((GAM - 1) / GAM) - 1)
    assert nozzle.nozzle_thrust(p0, P_INF, A) == pytest.approx(GAM * P_INF * Me2 * A, rel=1e-14)
    # the two branches meet at M_e = 1
    p_c = P_INF / nozzle.critical_pressure_ratio(GAM)
    lo, hi = nozzle.nozzle_thrust(p_c * (1 - 1e-9), P_INF, A), nozzle.nozzle_thrust(p_c, P_INF, A)
    assert hi == pytest.approx(GAM * P_INF * A, rel=1e-12) and lo == pytest.approx(hi, rel=1e-7)
    # choked mass flow times the sonic speed is the momentum flux γ p* A
    T0 = 300.0
    mdot = nozzle.mass_flow(2e6, T0, A)
    a_star = np.sqrt(GAM * nozzle.R_AIR * T0 * 2 / (GAM + 1))
    assert mdot * a_star == pytest.approx(GAM * 2e6 * nozzle.critical_pressure_ratio(GAM) * A,
                                          rel=1e-13)


def _jets(r_B, d_B, **kw):
    base = dict(A_t_m2=2e-5, p0_ref_Pa=2.0e6, T0_ref_K=300.0, k_up_Pa_s=4.0e8,
                k_down_Pa_s=1.0e9)
    base.update(kw)
    return J.Jets.create(r_B=r_B, d_B=d_B, **base)


def test_plenum_ramp_step_up_and_down_substep_by_substep():
    """A step command through the coupled driver: eq 25 closed form at every substep."""
    jets = _jets([[-0.1, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    dt, k, n = 1e-3, 4, 12
    dt_fs = dt / k
    t_off = 5.5 * dt + 0.5 * dt_fs  # between substeps
    sched = J.Schedule(t_s=jnp.array([0.0, t_off]), levels=jnp.array([[1.0], [0.0]]))
    model = flat_model(NoAero())
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[300.0, 0, 0],
                       euler=[0, 0, 0], omega_B=[0, 0, 0])
    tr = propagate_coupled(model, x0, dt=dt, n_steps=n,
                           coupling=Coupling(k=k, jets=jets, controller=sched))
    p = np.asarray(tr.p0)[:, :, 0]  # (n, k)
    # step 0 is the flow solver's start: plenum at its initial (ambient) state
    np.testing.assert_array_equal(p[0], P_INF)
    # substep m = 1, 2, ... at t_m = m dt_fs (steps 1.. cover (t_{n-1}, t_n])
    m = np.arange(1, (n - 1) * k + 1)
    t_m = m * dt_fs
    up = np.minimum(P_INF + m * 4.0e8 * dt_fs, 2.0e6)
    m_off = int(np.ceil(t_off / dt_fs))  # first substep with the command off
    peak = up[m_off - 2]
    down = np.maximum(peak - (m - m_off + 1) * 1.0e9 * dt_fs, P_INF)
    expect = np.where(t_m < t_off, up, down)
    print("\nplenum pressure [MPa] per substep:", np.round(p[1:].ravel() / 1e6, 4))
    np.testing.assert_allclose(p[1:].ravel(), expect, rtol=1e-14, atol=0)
    assert expect.max() == 2.0e6 and expect[-1] == P_INF  # saturates up, returns to ambient
    # eqs 26-27: ratios to the freestream static values (constant sea-level air)
    np.testing.assert_allclose(np.asarray(tr.PR)[1:, :, 0].ravel(), expect / P_INF, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(tr.TR)[1:, :, 0], 300.0 / T_INF, rtol=1e-14)


@pytest.fixture(scope="module")
def jet_run():
    """ANF surrogate at Mach 2 with a pitch jet held on (plenum established)."""
    jets = _jets([[-0.12, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    model = flat_model(Surrogate.default("anf"), g0=9.80665)
    veh = model.vehicle
    K_F, K_M = 1.6, 1.3
    aero = JetInteraction(inner=model.aero, jets=jets, K_F=jnp.asarray(K_F),
                          K_M=jnp.asarray(K_M), S_m2=veh.S_m2, L_axes_m=veh.L_axes_m)
    model = dataclasses.replace(model, aero=aero)
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=1000.0, v_NED=[680.0, 0, 0],
                       euler=[0, 0, 0], omega_B=[0, 0, 0])
    sched = J.Schedule(t_s=jnp.array([0.0]), levels=jnp.array([[1.0]]))
    dt = 2e-5
    tr = propagate_coupled(model, x0, dt=dt, n_steps=6, coupling=Coupling(
        k=2, jets=jets, controller=sched, p0_init_Pa=jnp.array([2.0e6])))
    return dict(model=model, jets=jets, K_F=K_F, K_M=K_M, tr=tr, dt=dt, x0=x0)


def test_jet_attitude_response_on_a_surrogate(jet_run):
    r = jet_run
    tr, veh = r["tr"], r["model"].vehicle
    # the air at 1000 m is not sea level: p_inf from the recorded ratio (eq 26, p0/PR)
    p_inf = 2.0e6 / float(tr.PR[1, -1, 0])
    F = _thrust_reference(2.0e6, p_inf, 2e-5)
    # jet at r = (-0.12, 0, 0) m blowing along +z_B pushes with f = (0, 0, -F):
    # (r × f)_y = r_z f_x - r_x f_z = -0.12 F (nose down)
    M_y_jet = -0.12 * F
    alpha_dot_expect = r["K_M"] * M_y_jet / float(veh.inertia_tensor()[1, 1])
    # measured: pitch rate after the first free step over dt (zero aero pitch moment at α = 0,
    # q = 0 at t0; the aero damping enters at O(dt))
    q1 = float(tr.x.omega_B[1, 1])
    measured = q1 / r["dt"]
    print(f"\npitch acceleration at t0: expected {alpha_dot_expect:.6e}, "
          f"measured (q(dt)/dt) {measured:.6e} rad/s^2")
    assert measured == pytest.approx(alpha_dot_expect, rel=2e-3)
    assert alpha_dot_expect < 0  # nose down: the jet pushes the tail up (along -z_B)


def test_momentum_bookkeeping_adds_up(jet_run):
    """Propagator's share (the jet's own load) + oracle's share (interaction) = K F_jet."""
    r = jet_run
    tr, model = r["tr"], r["model"]
    veh = model.vehicle
    p_inf = 2.0e6 / float(tr.PR[1, -1, 0])
    F = _thrust_reference(2.0e6, p_inf, 2e-5)
    from sixdof_jax.aero.base import AeroContext, loads_B
    from sixdof_jax.core.airdata import air_data

    for n in (1, 3):
        tr_x = type(tr.x)(*(np.asarray(getattr(tr.x, f))[n] for f in ("r_I", "v_B", "att",
                                                                       "omega_B")))
        ad = air_data(model, tr_x, tr.t[n], model.rates)
        C_inner = model.aero.inner(ad.fc, AeroContext(t=tr.t[n], step=n, dt=r["dt"])).C
        F_int, M_int = loads_B(tr.C[n] - C_inner, ad.fc.Q, veh.S_m2, veh.L_axes_m)
        F_total = np.asarray(tr.F_jet_B[n]) + np.asarray(F_int)
        M_total = np.asarray(tr.M_jet_B[n]) + np.asarray(M_int)
        np.testing.assert_allclose(F_total, [0.0, 0.0, -r["K_F"] * F], rtol=0, atol=1e-12 * F)
        np.testing.assert_allclose(M_total, [0.0, r["K_M"] * (-0.12) * F, 0.0], rtol=0,
                                   atol=1e-12 * F)
        np.testing.assert_allclose(tr.F_jet_B[n], [0.0, 0.0, -F], rtol=1e-13)


def test_momentum_through_the_cg_integrates_exactly():
    """No gravity, no aero, a jet through the CG: m Δv_I = K_F F t (RK4 is exact here)."""
    jets = _jets([[0.0, 0.0, 0.0]], [[-1.0, 0.0, 0.0]])
    model = flat_model(NoAero(), g0=0.0)
    veh = model.vehicle
    K_F = 1.25
    aero = JetInteraction(inner=NoAero(), jets=jets, K_F=jnp.asarray(K_F), K_M=jnp.asarray(1.0),
                          S_m2=veh.S_m2, L_axes_m=veh.L_axes_m)
    model = dataclasses.replace(model, aero=aero)
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[100.0, 0, 0],
                       euler=[0, 0, 0], omega_B=[0, 0, 0])
    sched = J.Schedule(t_s=jnp.array([0.0]), levels=jnp.array([[1.0]]))
    dt, n = 1e-3, 5
    tr = propagate_coupled(model, x0, dt=dt, n_steps=n, coupling=Coupling(
        k=3, jets=jets, controller=sched, p0_init_Pa=jnp.array([2.0e6]), freeze="loads"))
    F = _thrust_reference(2.0e6, P_INF, 2e-5)
    v_I = np.asarray(quat_to_dcm(tr.x_end.att) @ tr.x_end.v_B)
    dv = v_I - np.array([100.0, 0, 0])
    np.testing.assert_allclose(float(veh.m_kg) * dv, [K_F * F * n * dt, 0, 0], rtol=1e-12,
                               atol=1e-12)


def test_bad_jets_are_named():
    with pytest.raises(ValueError, match="A_t_m2 must be finite and > 0"):
        _jets([[0, 0, 0]], [[1, 0, 0]], A_t_m2=0.0)
    with pytest.raises(ValueError, match="direction is zero"):
        _jets([[0, 0, 0]], [[0, 0, 0]])
    model = flat_model(NoAero())
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[100.0, 0, 0],
                       euler=[0, 0, 0], omega_B=[0, 0, 0])
    with pytest.raises(ValueError, match="exactly one of controller"):
        propagate_coupled(model, x0, dt=1e-3, n_steps=2,
                          coupling=Coupling(jets=_jets([[0, 0, 0]], [[1, 0, 0]])))
