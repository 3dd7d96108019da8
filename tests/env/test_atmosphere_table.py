"""Tabular atmospheres and winds (sixdof_jax/env/atmosphere_table.py, io/profiles.py).

References: US 1976 from ``ambiance`` (a third-party implementation) as the table and as the
truth between its nodes, scipy's PchipInterpolator, the existing ProfileWind, the
meteorological wind convention, and central finite differences.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from ambiance import Atmosphere as Ambiance
from scipy.interpolate import PchipInterpolator

from sixdof_jax.batch.dispersions import Dispersion, apply, draw
from sixdof_jax.env.atmosphere import R_US76_J_KGK, air_state
from sixdof_jax.env.atmosphere_table import TableAtmosphere, TableWind
from sixdof_jax.env.wind import ProfileWind
from sixdof_jax.io import load_case, parse_case
from sixdof_jax.io.case import read_toml
from sixdof_jax.io.profiles import read_profile
from sixdof_jax.io.reader import CaseError

R0_M = 6356766.0  # US 1976 eq. 18
H_BASES = np.array([0.0, 11e3, 20e3, 32e3, 47e3, 51e3, 71e3])  # geopotential layer bases


def _nodes(spacing_m):
    """Geometric altitudes 0..80 km, the layer bases among them, each layer split evenly."""
    edges = np.append(R0_M * H_BASES / (R0_M - H_BASES), 80e3)
    return np.unique(np.concatenate([
        np.linspace(a, b, int(np.ceil((b - a) / spacing_m)) + 1)
        for a, b in zip(edges[:-1], edges[1:])]))


def _errors(h, method):
    amb = Ambiance(h)
    ta = TableAtmosphere.create(h, T_K=amb.temperature, p_Pa=amb.pressure,
                                rho_kg_m3=amb.density, method=method)
    hq = np.concatenate([h[:-1] + f * np.diff(h) for f in (0.23, 0.5, 0.81)])
    s = jax.jit(jax.vmap(lambda x: air_state(ta, x)))(jnp.asarray(hq))
    ref = Ambiance(hq)
    return (np.max(np.abs(np.asarray(s.T) - ref.temperature)),
            np.max(np.abs(np.asarray(s.p) / ref.pressure - 1.0)),
            np.max(np.abs(np.asarray(s.rho) / ref.density - 1.0)),
            np.max(np.abs(np.asarray(s.a) / ref.speed_of_sound - 1.0)))


def test_us76_fed_its_own_table_converges_at_second_order():
    """Linear T, ln p, ln ρ through US 1976's nodes: between them it is US 1976 to the
    interpolation error, which falls 4x per halving of the spacing (second order)."""
    errs = np.array([_errors(_nodes(s), "linear") for s in (4000.0, 2000.0, 1000.0, 500.0)])
    ratios = errs[:-1] / errs[1:]
    assert np.all(ratios > 3.5) and np.all(ratios < 4.5), ratios
    T_err, p_err, rho_err, a_err = errs[2]  # 1 km spacing
    assert T_err < 1e-3 and p_err < 6e-4 and rho_err < 5e-4 and a_err < 1e-6


def test_pchip_profile_converges_too():
    e = np.array([_errors(_nodes(s), "pchip") for s in (2000.0, 1000.0)])
    assert np.all(e[1] < e[0])  # its kinks (US 1976's layer bases) smoothed: first order in T
    assert e[1][1] < 2e-4  # ln p is smooth: close to the linear table's error or better


def test_shipped_us76_profile_is_us76():
    cols, settings = read_profile(_shipped("us76_1km.csv"), "us76_1km.csv")
    ta = TableAtmosphere.create(cols["h_m"], T_K=cols["T_K"], p_Pa=cols["p_Pa"],
                                rho_kg_m3=cols["rho_kg_m3"])
    hq = np.linspace(100.0, 79900.0, 397)
    s = jax.jit(jax.vmap(lambda x: air_state(ta, x)))(jnp.asarray(hq))
    ref = Ambiance(hq)
    np.testing.assert_allclose(np.asarray(s.rho), ref.density, rtol=1e-3)
    np.testing.assert_allclose(np.asarray(s.T), ref.temperature, atol=1e-3)


def test_two_columns_give_the_third_by_the_gas_law():
    h = np.array([0.0, 2000.0, 5000.0])
    amb = Ambiance(h)
    hq = 3100.0
    full = air_state(TableAtmosphere.create(h, T_K=amb.temperature, p_Pa=amb.pressure), hq)
    np.testing.assert_allclose(float(full.rho), float(full.p) / (R_US76_J_KGK * float(full.T)))
    rho_T = air_state(TableAtmosphere.create(h, T_K=amb.temperature,
                                             rho_kg_m3=amb.density), hq)
    np.testing.assert_allclose(float(rho_T.p), float(rho_T.rho) * R_US76_J_KGK * float(rho_T.T))


def test_outside_the_profile_thins_on_and_holds_temperature():
    h = np.array([0.0, 1000.0, 2000.0])
    T = np.array([288.0, 281.0, 275.0])
    p = np.array([101325.0, 89876.0, 79501.0])
    ta = TableAtmosphere.create(h, T_K=T, p_Pa=p)
    s = air_state(ta, 3000.0)
    assert float(s.T) == 275.0
    # ln p continues along the top segment: p(3000) = p(2000) (p(2000)/p(1000))
    np.testing.assert_allclose(float(s.p), p[2] * p[2] / p[1], rtol=1e-13)


def test_perturbation_of_us76():
    h = np.array([0.0, 5000.0, 10000.0])
    dT = np.array([10.0, 6.0, 0.0])
    ta = TableAtmosphere.create(h, relative_to="us76", dT_K=dT)
    for hq in (1234.0, 7000.0, 15000.0):
        s = air_state(ta, hq)
        ref = Ambiance(hq)
        T = ref.temperature[0] + np.interp(hq, h, dT)
        # our US 1976 and ambiance's agree to a few 1e-6 (tests/env/test_atmosphere.py)
        np.testing.assert_allclose(float(s.T), T, rtol=1e-6)
        np.testing.assert_allclose(float(s.p), ref.pressure[0], rtol=1e-5)
        np.testing.assert_allclose(float(s.rho), ref.pressure[0] / (R_US76_J_KGK * T),
                                   rtol=1e-5)
    rho = TableAtmosphere.create(h, relative_to="us76", drho_rel=np.array([0.1, 0.05, 0.0]))
    np.testing.assert_allclose(float(air_state(rho, 2500.0).rho),
                               Ambiance(2500.0).density[0] * 1.075, rtol=1e-5)


def test_gradients_in_altitude_and_in_the_profile_values():
    h = _nodes(4000.0)
    amb = Ambiance(h)
    ta = TableAtmosphere.create(h, T_K=amb.temperature, p_Pa=amb.pressure, method="pchip")

    def rho(T_nodes, hq):
        return air_state(TableAtmosphere(h_m=ta.h_m, T_K=T_nodes, p_Pa=ta.p_Pa,
                                         method="pchip"), hq).rho

    g = jax.jit(jax.grad(rho, argnums=(0, 1)))
    f = jax.jit(rho)
    hq = 5500.0  # where T falls: PCHIP is not differentiable in its values at flat data
    gT, gh = g(ta.T_K, hq)
    np.testing.assert_allclose(float(gh), (f(ta.T_K, hq + 0.5) - f(ta.T_K, hq - 0.5)),
                               rtol=1e-6)
    k = int(np.searchsorted(h, hq))
    for i in (k - 2, k - 1, k, k + 1, k + 5):
        e = jnp.zeros_like(ta.T_K).at[i].set(1e-4)
        fd = (f(ta.T_K + e, hq) - f(ta.T_K - e, hq)) / 2e-4
        np.testing.assert_allclose(float(gT[i]), float(fd), rtol=1e-6, atol=1e-12)
    assert float(gT[k + 5]) == 0.0 and float(gT[k]) < 0.0


def test_wind_tables_against_profile_wind_and_scipy():
    h = np.array([0.0, 500.0, 1500.0, 3000.0, 6000.0])
    v = np.random.default_rng(1).normal(0.0, 10.0, (5, 3))
    lin, cub = TableWind.create(h, v), TableWind.create(h, v, method="pchip")
    pw = ProfileWind.create(h, v)
    hq = jnp.array([-10.0, 250.0, 1499.0, 4200.0, 7000.0])
    at = jax.jit(lambda w: jax.vmap(w)(hq))
    np.testing.assert_allclose(np.asarray(at(lin)), np.asarray(at(pw)), atol=1e-13)
    want = PchipInterpolator(h, v)(np.clip(np.asarray(hq), h[0], h[-1]))
    np.testing.assert_allclose(np.asarray(at(cub)), want, atol=1e-13)


def test_create_refuses_bad_profiles():
    h = np.array([0.0, 1000.0])
    with pytest.raises(ValueError, match="two or three"):
        TableAtmosphere.create(h, T_K=[288.0, 281.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        TableAtmosphere.create(h[::-1], T_K=[288.0, 281.0], p_Pa=[1e5, 9e4])
    with pytest.raises(ValueError, match="not a profile of relative_to='none'"):
        TableAtmosphere.create(h, dT_K=[1.0, 0.0])
    with pytest.raises(ValueError, match="> 0"):
        TableAtmosphere.create(h, T_K=[288.0, -1.0], p_Pa=[1e5, 9e4])


# --- CSV profiles and case files --------------------------------------------------------------


def _shipped(name):
    from importlib import resources
    return resources.files("sixdof_jax") / "data" / "atmospheres" / name


BAD = {
    "unsorted": ("alt_m,T_K,p_Pa\n0,288,101325\n2000,275,79500\n1000,281,89876\n",
                 r"row 4, column 'alt_m': 1000 after 2000: altitudes must be strictly incr"),
    "repeated": ("alt_m,T_K,p_Pa\n0,288,101325\n0,281,89876\n", r"row 3, column 'alt_m'"),
    "not_a_number": ("alt_m,T_K,p_Pa\n0,288,101325\n1000,hot,89876\n",
                     r"row 3, column 'T_K': 'hot' is not a number"),
    "empty": ("alt_m,T_K,p_Pa\n0,288,101325\n1000,,89876\n",
              r"row 3, column 'T_K': missing value"),
    "negative": ("alt_m,T_K,p_Pa\n0,288,101325\n1000,281,-5\n",
                 r"row 3, column 'p_Pa': -5 must be > 0"),
    "unknown": ("alt_m,T_K,p_pa\n0,288,101325\n1000,281,89876\n",
                r"column 'p_pa': not a profile column \(did you mean 'p_Pa'\?\)"),
    "two_altitudes": ("alt_m,alt_km,T_K\n0,0,288\n1000,1,281\n",
                      r"column 'alt_km': a second altitude column"),
    "no_altitude": ("T_K,p_Pa\n288,101325\n281,89876\n", r"column 'T_K': the first column is "
                                                         r"the altitude"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_profiles_give_one_line_errors(tmp_path, name):
    text, msg = BAD[name]
    p = tmp_path / f"{name}.csv"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(CaseError, match=msg) as e:
        read_profile(p, f"{name}.csv")
    assert "\n" not in str(e.value) and str(e.value).startswith(f"{name}.csv: ")


def _case(atmosphere: dict, wind: dict | None = None) -> dict:
    data = read_toml(load_case("nesc_06").path, "nesc_06.toml")
    data["atmosphere"] = atmosphere
    if wind is not None:
        data["wind"] = wind
    return data


def test_case_tables_read_the_shipped_profiles():
    case = parse_case(_case({"model": "table", "file": "atmospheres/hot_day_winds.csv"},
                            {"model": "table", "file": "atmospheres/hot_day_winds.csv",
                             "method": "pchip"}))
    atm, wind = case.model.atmosphere, case.model.wind
    assert isinstance(atm, TableAtmosphere) and atm.relative_to == "us76"
    T0, (w0, w12) = jax.jit(lambda a, w: (air_state(a, 0.0).T, jax.vmap(w)(
        jnp.array([0.0, 12000.0]))))(atm, wind)
    np.testing.assert_allclose(float(T0), 288.15 + 15.0, rtol=1e-12)
    # 40 m/s from 270° (west) at 12 km: the air moves east
    np.testing.assert_allclose(np.asarray(w12), [0.0, 40.0, 0.0], atol=1e-12)
    # 3 m/s from 200°: towards 20°
    w0 = np.asarray(w0)
    np.testing.assert_allclose(w0[:2], [3.0 * math.cos(math.radians(20.0)),
                                        3.0 * math.sin(math.radians(20.0))], atol=1e-12)


@pytest.mark.parametrize("atm,wind,msg", [
    ({"model": "table"}, None, r"\[atmosphere\] file: must be one file name"),
    ({"model": "table", "file": "atmospheres/us76_1km.csv", "relative_to": "us76"}, None,
     r"column 'T_K': not a profile of relative_to = 'us76'"),
    ({"model": "us76"}, {"model": "table", "file": "atmospheres/us76_1km.csv"},
     r"no wind columns"),
    ({"model": "table", "file": "atmospheres/nope.csv"}, None,
     r"\[atmosphere\] file: no file 'atmospheres/nope.csv'"),
])
def test_case_errors_name_the_key_or_file(atm, wind, msg):
    with pytest.raises(CaseError, match=msg):
        parse_case(_case(atm, wind))


def test_monte_carlo_disperses_the_profile_by_path():
    """[dispersions] targets: a scalar sigma shifts the whole profile by one draw, an (n,)
    sigma each node by its own; rho_scale as for the analytic atmospheres."""
    case = parse_case(_case({"model": "table", "file": "atmospheres/us76_1km.csv"}))
    n = case.model.atmosphere.T_K.shape[0]
    ds = [Dispersion("atmosphere.T_K", sigma=3.0),
          Dispersion("atmosphere.p_Pa", sigma=np.full(n, 0.01), relative=True),
          Dispersion("atmosphere.rho_scale", sigma=0.02, relative=True)]
    deltas = draw(ds, 0, 5)
    m, _ = apply(ds, case.model, case.x0, 0.0, deltas)
    dT = np.asarray(m.atmosphere.T_K - case.model.atmosphere.T_K)
    np.testing.assert_allclose(dT, float(deltas["atmosphere.T_K"]), atol=1e-12)
    rel = np.asarray(m.atmosphere.p_Pa / case.model.atmosphere.p_Pa - 1.0)
    np.testing.assert_allclose(rel, np.asarray(deltas["atmosphere.p_Pa"]), atol=1e-12)
    assert np.std(rel) > 1e-3
    T_at = jax.jit(lambda a: air_state(a, 500.0).T)
    np.testing.assert_allclose(float(T_at(m.atmosphere) - T_at(case.model.atmosphere)),
                               float(deltas["atmosphere.T_K"]), atol=1e-9)
