"""sixdof_jax/aero/table.py: an aero deck's axes, damping tables, status, and a propagated deck
against the analytic model it was tabulated from.

References: the physical definitions of the axes (drag along −v̂, lift and side force at
right angles to it, the aeroballistic normal force against the crossflow), an analytic model
written here (multilinear in Mach, α, β, so a multilinear deck reproduces it exactly), and
central finite differences through a trajectory.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oracles.interface import FlightCondition
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import (STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE, Aero,
                                  AeroContext, ok)
from sixdof_jax.aero.models import DragCoefficient
from sixdof_jax.aero.table import CoefficientTable, TableAero, deck
from sixdof_jax.core.integrate import propagate
from sixdof_jax.io import load_case

DEG = math.pi / 180.0
CTX = AeroContext(t=0.0, step=0, dt=1e-3)
RNG = np.random.default_rng(7)


def _fc(mach=2.0, alpha=0.1, beta=-0.05, p=0.0, q=0.0, r=0.0):
    u, v, w = math.cos(alpha) * math.cos(beta), math.sin(beta), math.sin(alpha) * math.cos(beta)
    return FlightCondition(mach=mach, alpha=alpha, beta=beta, alpha_t=math.acos(u), Q=1e4,
                           rho=1.2, a=340.0, V=340.0 * mach, Re=1e6, p_hat=p, q_hat=q,
                           r_hat=r), np.array([u, v, w])


def _const(axes, **cols):
    """A deck of constant columns over Mach (two nodes, linear)."""
    names = list(cols)
    vals = np.array([[cols[k]] * 2 for k in names]).T
    return deck(CoefficientTable.create([np.array([0.0, 10.0])], vals, ["mach"], names,
                                        axes=axes))


def _force(C):
    return np.array([-C[0], C[1], -C[2]])  # F_B / (Q S)


@pytest.mark.parametrize("alpha,beta", [(0.2, -0.1), (-0.4, 0.3), (1.2, 0.05)])
def test_wind_axes_forces_point_where_drag_lift_and_side_force_do(alpha, beta):
    fc, vhat = _fc(alpha=alpha, beta=beta)
    C_drag = np.asarray(_const("wind", C_D=0.7)(fc, CTX).C)
    np.testing.assert_allclose(C_drag, np.asarray(DragCoefficient(C_D=0.7)(fc, CTX).C),
                               atol=1e-15)
    F = _force(np.asarray(_const("wind", C_L=0.9)(fc, CTX).C))
    assert abs(F @ vhat) < 1e-15 and abs(F[1]) < 1e-15  # ⟂ v̂, in the plane of symmetry
    assert np.isclose(np.linalg.norm(F), 0.9) and F[2] < 0  # up (−z_B) for a positive C_L
    F = _force(np.asarray(_const("wind", C_Y=0.4)(fc, CTX).C))
    z_w = np.array([-math.sin(alpha), 0.0, math.cos(alpha)])
    assert abs(F @ vhat) < 1e-15 and abs(F @ z_w) < 1e-15 and F[1] > 0
    assert np.isclose(np.linalg.norm(F), 0.4)
    # wind-axes moments are body moments
    C = np.asarray(_const("wind", C_LL=0.1, C_M=-0.2, C_LN=0.3)(fc, CTX).C)
    np.testing.assert_allclose(C[3:], [0.1, -0.2, 0.3], atol=1e-15)


@pytest.mark.parametrize("alpha,beta", [(0.1, 0.0), (0.05, 0.12), (-0.2, -0.07)])
def test_aeroballistic_axes_against_the_crossflow(alpha, beta):
    """C_N' = k α_t against the crossflow, C_m' = m α_t nose into it (as the aeroballistic
    model's C_Na, C_ma signs), tabulated in α_t: body components from the crossflow."""
    fc, (u, v, w) = _fc(alpha=alpha, beta=beta)
    k, m = 12.0, -3.0
    at = np.radians([0.0, 10.0, 20.0])
    tab = CoefficientTable.create([at], np.stack([k * at, m * at], axis=1), ["alpha_t"],
                                  ["C_N", "C_M"], axes="aeroballistic")
    C = np.asarray(deck(tab)(fc, CTX).C)
    cross = math.hypot(v, w)
    a_t = fc.alpha_t
    np.testing.assert_allclose(C[1:3], [-k * a_t * v / cross, k * a_t * w / cross], atol=1e-13)
    np.testing.assert_allclose(C[4:], [m * a_t * w / cross, -m * a_t * v / cross], atol=1e-13)


def _fc_of(vB):
    """The flight condition of the air-relative body velocity ``vB`` (as core/airdata.py)."""
    from sixdof_jax.core.rotations import safe_atan2, safe_norm

    V = safe_norm(vB)
    return FlightCondition(mach=V / 340.0, alpha=safe_atan2(vB[2], vB[0]),
                           beta=jnp.arcsin(vB[1] / V), alpha_t=safe_atan2(safe_norm(vB[1:]),
                                                                          vB[0]),
                           Q=1e4, rho=1.2, a=340.0, V=V, Re=1e6, p_hat=0.0, q_hat=0.0,
                           r_hat=0.0)


def test_aeroballistic_deck_is_smooth_through_zero_yaw():
    """At exactly zero yaw the Jacobian in the crossflow is the table's slope (C_Na, C_ma),
    as the aeroballistic model's (sixdof_jax/aero/aeroballistic.py, written in v/V, w/V);
    the values run on continuously through the small-yaw switch."""
    from sixdof_jax.aero.aeroballistic import Aeroballistic

    k, m = 12.0, -3.0
    at = np.radians([0.0, 10.0, 20.0])
    tab = CoefficientTable.create([at], np.stack([k * at, m * at], axis=1), ["alpha_t"],
                                  ["C_N", "C_M"], axes="aeroballistic")
    ref = Aeroballistic(C_X0=0.0, C_Na=k, C_ma=m)

    def C(model, vB):
        return model(_fc_of(vB), AeroContext(t=0.0, step=0, dt=1e-3, v_air_B=vB)).C

    jac = jax.jit(jax.jacfwd(C, argnums=1))
    for vB in (jnp.array([600.0, 0.0, 0.0]), jnp.array([600.0, 1e-3, -2e-3])):
        np.testing.assert_allclose(np.asarray(jac(deck(tab), vB)), np.asarray(jac(ref, vB)),
                                   rtol=1e-6, atol=1e-12)
    f = jax.jit(lambda w: C(deck(tab), jnp.array([600.0, 0.0, w]))[2])
    for w in (6.1e-5, 5.9e-5, 1e-3):  # α_t = w/V about the switch at 1e-7 rad, and above
        np.testing.assert_allclose(float(f(w)), k * w / 600.0, rtol=1e-8)


def test_damping_tables_are_rates_times_derivatives_in_any_axes():
    fc, _ = _fc(alpha=0.07, beta=0.11, p=0.02, q=-0.01, r=0.03)
    for axes in ("body", "aeroballistic"):
        names = ["C_LL*p_hat", "C_M*q_hat", "C_LN*r_hat"]
        vals = np.array([[-5.0, -5.0], [-300.0, -300.0], [-300.0, -300.0]]).T
        d = deck(CoefficientTable.create([np.array([0.0, 10.0])], vals, ["mach"], names,
                                         axes=axes))
        C = np.asarray(d(fc, CTX).C)
        # a symmetric body's damping is the same in any roll orientation of the frame
        np.testing.assert_allclose(C, [0, 0, 0, -5 * 0.02, -300 * -0.01, -300 * 0.03],
                                   atol=1e-14)


def test_phi_breakpoint_is_the_aerodynamic_roll_angle():
    fc, (u, v, w) = _fc(alpha=0.05, beta=0.08)
    phi = np.radians([-180.0, 180.0])
    d = deck(CoefficientTable.create([phi], phi[:, None], ["phi"], ["C_LL"]))
    assert np.isclose(float(d(fc, CTX).C[3]), math.atan2(v, w), atol=1e-14)


def test_outside_the_table_is_counted_or_an_error():
    tab = CoefficientTable.create([np.array([1.0, 3.0])], np.array([[0.3], [0.5]]), ["mach"],
                                  ["C_A"])
    inside, _ = _fc(mach=2.0)
    outside, _ = _fc(mach=3.5)
    assert int(deck(tab)(inside, CTX).status) == STATUS_OK
    r = deck(tab)(outside, CTX)
    assert int(r.status) == STATUS_OUT_OF_RANGE and float(r.C[0]) == 0.5  # held
    assert int(deck(tab, extrapolate="error")(outside, CTX).status) == STATUS_FAILED
    with pytest.raises(ValueError, match="extrapolate"):
        deck(tab, extrapolate="linear")


def test_create_refuses_bad_tables():
    b = [np.array([0.0, 1.0])]
    with pytest.raises(ValueError, match="not one of"):
        CoefficientTable.create(b, np.zeros((2, 1)), ["altitude"], ["C_A"])
    with pytest.raises(ValueError, match="SLOT"):
        CoefficientTable.create(b, np.zeros((2, 1)), ["mach"], ["C_D"])  # not a body slot
    with pytest.raises(ValueError, match="SLOT"):
        CoefficientTable.create(b, np.zeros((2, 1)), ["mach"], ["C_M*w_hat"])
    with pytest.raises(ValueError, match="increasing"):
        CoefficientTable.create([np.array([1.0, 0.0])], np.zeros((2, 1)), ["mach"], ["C_A"])


# --- a propagated deck against the analytic model it tabulates ------------------------------

K = dict(a0=0.30, a1=0.05, na0=9.0, na1=-1.0, yb=-8.5, ma0=-2.5, ma1=0.2, nb=2.4, lp=-6.0,
         mq0=-300.0, mq1=20.0, nr=-280.0)


@pytree_dataclass
class _Analytic(Aero):
    """Body coefficients multilinear in (M, α, β), damping linear in M (written here)."""

    s: jax.Array = 1.0

    def __call__(self, fc, ctx):
        M, a, b = fc.mach, fc.alpha, fc.beta
        return ok(self.s * jnp.stack([
            K["a0"] + K["a1"] * M, K["yb"] * b, (K["na0"] + K["na1"] * M) * a,
            K["lp"] * fc.p_hat, (K["ma0"] + K["ma1"] * M) * a + (K["mq0"] + K["mq1"] * M)
            * fc.q_hat, K["nb"] * b + K["nr"] * fc.r_hat]))


def _tabulated():
    M = np.array([1.0, 2.0, 3.0])
    a = np.radians([-20.0, 0.0, 20.0])
    b = np.radians([-20.0, 0.0, 20.0])
    MM, AA, BB = np.meshgrid(M, a, b, indexing="ij")
    cols = {"C_A": K["a0"] + K["a1"] * MM, "C_Y": K["yb"] * BB,
            "C_N": (K["na0"] + K["na1"] * MM) * AA, "C_M": (K["ma0"] + K["ma1"] * MM) * AA,
            "C_LN": K["nb"] * BB}
    static = CoefficientTable.create([M, a, b], np.stack(list(cols.values()), -1),
                                     ["mach", "alpha", "beta"], list(cols))
    damp = CoefficientTable.create(
        [M], np.stack([K["lp"] + 0 * M, K["mq0"] + K["mq1"] * M, K["nr"] + 0 * M], -1),
        ["mach"], ["C_LL*p_hat", "C_M*q_hat", "C_LN*r_hat"], method="pchip")
    return deck((static, damp))


@pytest.fixture(scope="module")
def anf_case():
    case = load_case("anf_drop")
    x0 = case.x0
    # a disturbed start: yawing and rolling, so every coefficient and rate plays a part
    x0 = dataclasses.replace(x0, omega_B=jnp.array([30.0, 8.0, -6.0]))
    return case, x0


def _run(model, x0, case, n_steps=150):
    return propagate(model, x0, dt=case.dt, n_steps=n_steps, scheme="standard",
                     stop_alt_m=None)


def test_propagated_deck_reproduces_the_analytic_model(anf_case):
    case, x0 = anf_case
    tr_a = _run(dataclasses.replace(case.model, aero=_Analytic()), x0, case)
    tr_d = _run(dataclasses.replace(case.model, aero=_tabulated()), x0, case)
    assert int(tr_d.n_out_of_range) == 0
    for a, d in zip(jax.tree.leaves(tr_a.x), jax.tree.leaves(tr_d.x)):
        a, d = np.asarray(a), np.asarray(d)
        np.testing.assert_allclose(d, a, rtol=0, atol=1e-11 * max(1.0, np.max(np.abs(a))))
    # the run did turn: the angles of attack and sideslip moved off zero
    assert np.max(np.abs(np.asarray(tr_a.x.omega_B)[:, 1] - 8.0)) > 0.5


@pytest.mark.slow  # a forward-mode program of its own (~15 s)
def test_gradient_through_a_trajectory_in_the_table_values(anf_case):
    """d(final pitch rate)/d(a common scale of the static table's values), forward mode,
    against central finite differences: a fit can move the nodes."""
    case, x0 = anf_case
    d0 = _tabulated()

    def final_q(s):
        st = d0.tables[0]
        tabs = (dataclasses.replace(st, values=st.values * s), d0.tables[1])
        tr = _run(dataclasses.replace(case.model, aero=TableAero(tables=tabs)), x0, case,
                  n_steps=60)
        return tr.x_end.omega_B[1]

    g = jax.jit(jax.jacfwd(final_q))(1.0)
    f = jax.jit(final_q)
    h = 1e-5
    fd = (f(1.0 + h) - f(1.0 - h)) / (2 * h)
    assert abs(float(g)) > 1e-3
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-6)


@pytest.mark.slow  # a program of its own
def test_a_run_outside_the_deck_ends_on_the_error():
    """The shipped ANF deck stops at α_t = 10°: pitched up 15° with extrapolate = "error",
    the run ends at once with oracle_failed (the clamped status is counted as any
    out-of-range step: tests/core)."""
    import sixdof_jax as sj

    case = load_case("anf_drop_deck")
    x0 = sj.initial_state(case.model.planet, lat=0.0, lon=0.0, alt=0.0,
                          v_NED=np.array([680.0, 0.0, 0.0]), euler=np.radians([0.0, 15.0, 0.0]),
                          omega_B=np.zeros(3), rates="inertial")
    model = dataclasses.replace(case.model, aero=TableAero(tables=case.model.aero.tables,
                                                           extrapolate="error"))
    tr = propagate(model, x0, dt=case.dt, n_steps=50, scheme=case.scheme, stop_alt_m=None)
    assert tr.event == sj.Event.ORACLE_FAILED and int(tr.n_steps) == 0
