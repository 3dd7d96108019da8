"""Aero decks tabulated in altitude and in Reynolds number (sixdof_jax/aero/table.py).

References: ``scipy.interpolate.RegularGridInterpolator`` evaluated at the Mach, altitude and
Re of the propagated states themselves (formed here from each saved state by the air-data
function), and an analytic model written here, multilinear in (Mach, altitude) times α, β and
q̂, which a multilinear deck reproduces exactly.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

import sixdof_jax as sj
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import Aero, AeroContext, ok
from sixdof_jax.aero.table import CoefficientTable, TableAero, deck
from sixdof_jax.core.airdata import air_data
from sixdof_jax.core.integrate import propagate
from sixdof_jax.io import decks, load_case

RNG = np.random.default_rng(11)
N_STEPS, DT = 400, 2e-3


@pytest.fixture(scope="module")
def climb():
    """A climbing shot (40° flight path, 2° pitched up) from 1000 m: altitude, Mach and Re
    all move over the run."""
    case = load_case("anf_drop")
    x0 = sj.initial_state(case.model.planet, lat=0.0, lon=0.0, alt=1000.0,
                          v_NED=680.0 * np.array([math.cos(0.7), 0.0, -math.sin(0.7)]),
                          euler=np.array([0.0, 0.7 + 2.0 * math.pi / 180.0, 0.0]),
                          omega_B=np.array([5.0, 0.0, 0.0]), rates="inertial")
    return case, x0


def _run(model, x0):
    return propagate(model, x0, dt=DT, n_steps=N_STEPS, scheme="standard", stop_alt_m=None)


def _conditions(model, tr):
    ad = jax.vmap(lambda x, t: air_data(model, x, t, model.rates))(tr.x, tr.t)
    return np.asarray(ad.fc.mach), np.asarray(ad.alt), np.asarray(ad.fc.Re)


@pytest.mark.parametrize("var", ["alt", "Re"])
def test_deck_in_mach_and_alt_or_re_matches_scipy_along_the_flight(climb, var):
    case, x0 = climb
    # a first run on the case's own aero to find the span of the flight's conditions
    M0, h0, Re0 = _conditions(case.model, _run(case.model, x0))
    span = h0 if var == "alt" else Re0
    assert np.ptp(span) > 0.1 * np.mean(np.abs(span)) or np.ptp(span) > 200.0
    M = np.linspace(M0.min() - 0.05, M0.max() + 0.05, 5)
    s = np.linspace(span.min() * 0.9, span.max() * 1.1, 6)
    vals = np.stack([0.3 + 0.05 * RNG.standard_normal((5, 6)),  # C_A
                     0.02 * RNG.standard_normal((5, 6)),  # C_N
                     0.01 * RNG.standard_normal((5, 6))], -1)  # C_M
    tab = CoefficientTable.create([M, s], vals, ["mach", var], ["C_A", "C_N", "C_M"])
    model = dataclasses.replace(case.model, aero=deck(tab))
    tr = _run(model, x0)
    assert int(tr.n_out_of_range) == 0 and int(tr.n_steps) == N_STEPS
    Mq, hq, Req = _conditions(model, tr)
    q = hq if var == "alt" else Req
    assert np.ptp(q) > 0.5 * np.ptp(span)  # the query really moved along the second axis
    C = np.asarray(tr.C)
    for k, slot in ((0, 0), (1, 2), (2, 4)):
        ref = RegularGridInterpolator((M, s), vals[..., k], method="linear")(
            np.stack([Mq, q], -1))
        np.testing.assert_allclose(C[:, slot], ref, rtol=1e-12, atol=1e-14)


def _f(M, h):  # multilinear in (Mach, altitude [m])
    return 1.0 + 0.3 * M - 2e-4 * h + 1e-4 * M * h


@pytree_dataclass
class _Analytic(Aero):
    """C_A = 0.2 f, C_N = 8 f α, C_Y = −8 f β, C_M = −3 f α, C_LN = 3 f β, C_M += −40 f q̂."""

    def __call__(self, fc, ctx):
        f = _f(fc.mach, ctx.alt)
        return ok(jnp.stack([0.2 * f, -8.0 * f * fc.beta, 8.0 * f * fc.alpha, 0.0 * f,
                             -3.0 * f * fc.alpha - 40.0 * f * fc.q_hat, 3.0 * f * fc.beta]))


def test_trajectory_on_an_altitude_deck_equals_the_analytic_model(climb):
    case, x0 = climb
    M = np.array([1.0, 1.5, 2.5])
    h = np.array([500.0, 1200.0, 2000.0])
    F = _f(M[:, None], h[None, :])
    vals = np.stack([0.2 * F, -8.0 * F, 8.0 * F, -3.0 * F, -40.0 * F, 3.0 * F], -1)
    tab = CoefficientTable.create([M, h], vals, ["mach", "alt"],
                                  ["C_A", "C_Y*beta", "C_N*alpha", "C_M*alpha", "C_M*q_hat",
                                   "C_LN*beta"])
    tr_a = _run(dataclasses.replace(case.model, aero=_Analytic()), x0)
    tr_d = _run(dataclasses.replace(case.model, aero=deck(tab)), x0)
    assert int(tr_d.n_out_of_range) == 0
    _, h_run, _ = _conditions(case.model, tr_a)
    assert np.ptp(h_run) > 300.0  # the altitude dependence was exercised
    for a, d in zip(jax.tree.leaves(tr_a.x), jax.tree.leaves(tr_d.x)):
        a, d = np.asarray(a), np.asarray(d)
        np.testing.assert_allclose(d, a, rtol=0, atol=1e-11 * max(1.0, np.max(np.abs(a))))
    np.testing.assert_allclose(np.asarray(tr_d.C), np.asarray(tr_a.C), rtol=0, atol=1e-12)


def test_altitude_deck_without_an_altitude_is_a_clear_error():
    tab = CoefficientTable.create([np.array([0.0, 1e3])], np.array([[0.3], [0.4]]), ["alt"],
                                  ["C_A"], source="alt.csv")
    from oracles.interface import FlightCondition
    fc = FlightCondition(mach=2.0, alpha=0.0, beta=0.0, alpha_t=0.0, Q=1e4, rho=1.2, a=340.0,
                         V=680.0, Re=1e6, p_hat=0.0, q_hat=0.0, r_hat=0.0)
    with pytest.raises(ValueError, match=r"alt\.csv: the deck has an altitude breakpoint"):
        TableAero(tables=(tab,))(fc, AeroContext(t=0.0, step=0, dt=1e-3))
    res = TableAero(tables=(tab,))(fc, AeroContext(t=0.0, step=0, dt=1e-3, alt=250.0))
    np.testing.assert_allclose(float(res.C[0]), 0.325, rtol=1e-14)


@pytest.mark.parametrize("col,scale", [("alt_m", 1.0), ("alt_km", 1000.0), ("alt_ft", 0.3048)])
def test_csv_altitude_columns_are_read_in_metres(tmp_path, col, scale):
    p = tmp_path / "d.csv"
    p.write_text(f"mach,{col},C_A\n1,0,0.1\n1,2,0.3\n2,0,0.2\n2,2,0.5\n", encoding="utf-8")
    tab = decks.read_csv_deck(p, "d.csv")
    assert tab.variables == ("mach", "alt")
    np.testing.assert_allclose(np.asarray(tab.breaks[1]), [0.0, 2.0 * scale], rtol=1e-15)
    v, out = tab.evaluate({"mach": 1.5, "alt": 1.0 * scale}, xp=np)
    assert not bool(out)
    np.testing.assert_allclose(float(v[0]), (0.1 + 0.3 + 0.2 + 0.5) / 4, rtol=1e-14)


def test_misspelt_altitude_column_names_the_accepted_ones(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text("mach,altitude,C_A\n1,0,0.1\n", encoding="utf-8")
    with pytest.raises(decks.CaseError, match=r"column 'altitude': .*alt_m, alt_km or alt_ft"):
        decks.read_csv_deck(p, "d.csv")


def test_jsbsim_table_in_altitude_feet(tmp_path):
    """A DRAG function tabulated in ``position/h-sl-ft``: C_D at 1000 m (3280.84 ft) by
    numpy's interpolation in feet; at zero α and β it is C_A."""
    from oracles.interface import FlightCondition
    from sixdof_jax.io.jsbsim import read_jsbsim

    p = tmp_path / "a.xml"
    p.write_text('<aerodynamics><axis name="DRAG"><function name="CD_h"><product>'
                 '<property>aero/qbar-area</property><table>'
                 '<independentVar lookup="row">position/h-sl-ft</independentVar>'
                 '<tableData>0 0.30\n2000 0.28\n5000 0.25\n</tableData></table></product>'
                 '</function></axis></aerodynamics>', encoding="utf-8")
    tabs = read_jsbsim(p, "a.xml")
    assert tabs[0].variables == ("alt",)
    fc = FlightCondition(mach=0.5, alpha=0.0, beta=0.0, alpha_t=0.0, Q=1e4, rho=1.2, a=340.0,
                         V=170.0, Re=1e6, p_hat=0.0, q_hat=0.0, r_hat=0.0)
    C = TableAero(tables=tuple(tabs))(fc, AeroContext(t=0.0, step=0, dt=1e-3, alt=1000.0)).C
    ref = np.interp(1000.0 / 0.3048, [0.0, 2000.0, 5000.0], [0.30, 0.28, 0.25])
    np.testing.assert_allclose(float(C[0]), ref, rtol=1e-13)


def test_coupled_startup_derivatives_read_an_altitude_deck_at_the_start():
    """A coupled case's startup history with C0 from the case's own aero (``C0 = "surrogate"``)
    on an altitude deck: the history equals the one built from the deck's value at the start's
    Mach and altitude, interpolated here by scipy."""
    from sixdof_jax.cfd.startup import history
    from sixdof_jax.io.coupling import case_history

    case = load_case("anf_rcs_pulse")
    M, h = np.array([1.0, 3.0]), np.array([-100.0, 100.0])
    vals = np.array([[[0.30, 0.01], [0.32, 0.02]], [[0.40, 0.03], [0.44, 0.05]]])
    tab = CoefficientTable.create([M, h], vals, ["mach", "alt"], ["C_A", "C_N"])
    case = case._replace(model=dataclasses.replace(case.model, aero=deck(tab)))
    ad = air_data(case.model, case.x0, case.t0, case.model.rates)
    q = [[float(ad.fc.mach), float(ad.alt)]]
    C0 = np.zeros(6)
    C0[0], C0[2] = (RegularGridInterpolator((M, h), vals[..., k])(q)[0] for k in (0, 1))
    spec = case.startup
    ref = history(case.model, case.x0, case.t0, dt=case.dt, n_hist=spec.n_hist,
                  C0=jnp.asarray(C0), tau_s=spec.tau_s, n_sub=spec.n_sub)
    got = case_history(case)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-13)
