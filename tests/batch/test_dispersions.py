"""Dispersions: the distributions against scipy, sample i a pure function of (seed, i), the
initial-condition offsets in closed form, and the [dispersions] table's errors."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats as sps

import sixdof_jax as sj
from sixdof_jax.batch import dispersions as D
from sixdof_jax.io import CaseError
from tests.helpers import FLAT_DROP, case_toml


DISP = (D.Dispersion("a", "uniform", lo=-1.0, hi=3.0),
        D.Dispersion("b", "truncnormal", mean=0.5, sigma=2.0, lo=-1.0, hi=4.0),
        D.Dispersion("c", "normal", mean=[1.0, -2.0], sigma=[0.5, 3.0]),
        D.Dispersion("d", "fixed", value=0.25))


@pytest.fixture(scope="module")
def draws():
    n = 20000
    f = jax.jit(jax.vmap(lambda i: D.draw(DISP, 7, i)))
    return f(jnp.arange(n)), f


def test_distributions_match_scipy(draws):
    d, _ = draws
    n = d["a"].shape[0]
    a, b, c = np.asarray(d["a"]), np.asarray(d["b"]), np.asarray(d["c"])
    assert a.min() >= -1.0 and a.max() < 3.0 and b.min() >= -1.0 and b.max() <= 4.0
    # Kolmogorov-Smirnov against scipy's distributions (independent implementations)
    assert sps.kstest(a, sps.uniform(loc=-1.0, scale=4.0).cdf).pvalue > 1e-3
    tn = sps.truncnorm((-1.0 - 0.5) / 2.0, (4.0 - 0.5) / 2.0, loc=0.5, scale=2.0)
    assert sps.kstest(b, tn.cdf).pvalue > 1e-3
    for k, (m, s) in enumerate([(1.0, 0.5), (-2.0, 3.0)]):
        assert sps.kstest(c[:, k], sps.norm(m, s).cdf).pvalue > 1e-3
    assert abs(np.corrcoef(c[:, 0], c[:, 1])[0, 1]) < 4 / math.sqrt(n)
    assert np.all(np.asarray(d["d"]) == 0.25)


def test_sample_i_is_a_pure_function_of_seed_and_i(draws):
    d, f = draws
    # the same indices in another batch, out of order: the same numbers, bit for bit
    idx = jnp.array([19999, 3, 12345, 0])
    sub = f(idx)
    one = D.draw(DISP, 7, 12345)  # unbatched
    for k in d:
        np.testing.assert_array_equal(np.asarray(sub[k]), np.asarray(d[k])[np.asarray(idx)])
        np.testing.assert_array_equal(np.asarray(one[k]), np.asarray(d[k])[12345])
    # adding a dispersion leaves the others' draws alone; another seed changes them
    more = D.draw(DISP + (D.Dispersion("e", "normal", sigma=1.0),), 7, 3)
    np.testing.assert_array_equal(np.asarray(more["a"]), np.asarray(d["a"])[3])
    assert float(D.draw(DISP, 8, 3)["a"]) != float(d["a"][3])


def test_initial_offsets_in_closed_form():
    case = sj.parse_case(FLAT_DROP)
    disp = [D.Dispersion("initial.v_NED_m_s", "fixed", value=[1.0, 2.0, -3.0]),
            D.Dispersion("initial.euler_deg", "fixed", value=[0.0, 2.0, 0.0]),
            D.Dispersion("initial.position_NED_m", "fixed", value=[10.0, -5.0, -20.0]),
            D.Dispersion("initial.omega_B_deg_s", "fixed", value=[0.0, 0.0, 90.0]),
            D.Dispersion("vehicle.m_kg", "fixed", value=0.1, relative=True)]
    m, x = D.apply(disp, case.model, case.x0, 0.0, D.draw(disp, 0, 0))
    th = math.radians(2.0)  # pitch up 2 deg about y: q = [cos 1deg, 0, sin 1deg, 0]
    np.testing.assert_allclose(np.asarray(x.att), [math.cos(th / 2), 0, math.sin(th / 2), 0],
                               atol=1e-15)
    v_NED = np.array([51.0, 2.0, -3.0])
    R_BV = np.array([[math.cos(th), 0, -math.sin(th)], [0, 1, 0],
                     [math.sin(th), 0, math.cos(th)]])
    np.testing.assert_allclose(np.asarray(x.v_B), R_BV @ v_NED, rtol=1e-14, atol=1e-13)
    np.testing.assert_allclose(np.asarray(x.r_I), [10.0, -5.0, -1020.0], atol=1e-12)
    np.testing.assert_allclose(np.asarray(x.omega_B), [0, 0, math.pi / 2], atol=1e-15)
    assert float(m.vehicle.m_kg) == pytest.approx(1.1 * float(case.model.vehicle.m_kg))
    # zero offsets rebuild the nominal state to round-off
    zero = [D.Dispersion(k, "fixed", value=[0.0, 0.0, 0.0]) for k in D.INITIAL]
    _, x0 = D.apply(zero, case.model, case.x0, 0.0, D.draw(zero, 0, 0))
    for a, b in zip(jax.tree.leaves(x0), jax.tree.leaves(case.x0)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)


def test_surrogate_defaults_come_from_uncertainty():
    from oracles.surrogates import anf

    case = sj.parse_case(FLAT_DROP)
    out = D.parse_dispersions({"aero": "surrogate"}, case.model)
    by = {d.target: d for d in out}
    assert set(by) == {f"aero.params.{k}" for k in anf.Params._fields}
    # anf: one relative sigma per curve (RELATIVE_SIGMA), one draw moving every node
    d = by["aero.params.C_ma"]
    assert d.relative and d.shape == () and float(d.sigma) == anf.RELATIVE_SIGMA["C_ma"]


def test_dispersions_table_parses_dotted_and_nested_keys():
    case = sj.parse_case(FLAT_DROP)
    out = D.parse_dispersions({"vehicle": {"m_kg": {"dist": "normal", "sigma": 0.01}},
                               "initial.v_NED_m_s": {"dist": "uniform", "lo": [-1, -1, 0],
                                                     "hi": [1, 1, 1e-9]},
                               "atmosphere.rho_scale": {"dist": "truncnormal", "sigma": 0.05,
                                                        "lo": -0.1, "hi": 0.1}},
                              case.model)
    assert [d.target for d in out] == ["vehicle.m_kg", "initial.v_NED_m_s",
                                       "atmosphere.rho_scale"]


@pytest.mark.parametrize("table, key, words", [
    ({"vehicle.m_kg": {"dist": "gamma", "sigma": 1.0}}, "dist", "not one of"),
    ({"vehicle.m_kg": {"dist": "normal", "sigma": -1.0}}, "vehicle.m_kg", "sigma: must be >= 0"),
    ({"vehicle.m_kg": {"dist": "truncnormal", "sigma": 1.0, "mean": 2.0, "lo": -1.0,
                       "hi": 1.0}}, "vehicle.m_kg", "exclude the mean"),
    ({"vehicle.m_kg": {"dist": "uniform", "lo": 1.0, "hi": -1.0}}, "vehicle.m_kg", "lo < hi"),
    ({"vehicle.mass": {"dist": "normal", "sigma": 1.0}}, "vehicle.mass", "no such quantity"),
    ({"wind.v_NED_m_s": {"dist": "normal", "sigma": 1.0}}, "wind.v_NED_m_s",
     "no such quantity"),
    ({"initial.speed": {"dist": "normal", "sigma": 1.0}}, "initial.speed",
     "not an initial-condition quantity"),
    ({"vehicle.m_kg": {"dist": "normal", "sigma": [1.0, 2.0]}}, "vehicle.m_kg",
     "does not fit"),
    ({"vehicle.m_kg": {"dist": "normal"}}, "vehicle.m_kg", "sigma: missing"),
    ({"vehicle.m_kg": {"dist": "normal", "sigma": 1.0, "hi": 2.0}}, "vehicle.m_kg",
     "not a parameter"),
    ({"vehicle.m_kg": {"dist": "normal", "sigma": 1.0, "sd": 2.0}}, "sd", "unknown key"),
    ({"vehicle.m_kg": 3.0}, "vehicle.m_kg", "inline table"),
    ({"aero": "defaults"}, "aero", "only aero default"),
])
def test_bad_dispersions_name_the_key(table, key, words):
    case = sj.parse_case(FLAT_DROP)
    with pytest.raises(CaseError) as e:
        D.parse_dispersions(table, case.model, source="c.toml")
    msg = str(e.value)
    assert msg.startswith("c.toml: [dispersions") and key in msg and words in msg, msg


def test_a_case_file_with_a_dispersions_table_loads(tmp_path):
    import tomllib

    text = case_toml(FLAT_DROP) + ('\n[dispersions]\n'
                                   '"vehicle.m_kg" = {dist = "normal", sigma = 0.01}\n')
    p = tmp_path / "drop.toml"
    p.write_text(text)
    assert tomllib.loads(text)["dispersions"]
    case = sj.load_case(p)
    out = D.load_dispersions(case)
    assert len(out) == 1 and out[0].target == "vehicle.m_kg"


def test_atmosphere_scales_in_closed_form():
    from sixdof_jax.env.atmosphere import Atmosphere, air_state

    p, T, R = 19870.0, 294.2, 287.05287
    atm = Atmosphere.constant(p, T)
    nominal = air_state(atm, 0.0)
    assert float(nominal.rho) == p / (R * T)  # the scales at 1 change nothing, bit for bit
    s = air_state(sj.replace(atm, {"rho_scale": 1.1, "T_scale": 0.9}), 0.0)
    assert float(s.T) == pytest.approx(0.9 * T, rel=1e-15)
    assert float(s.rho) == pytest.approx(1.1 * p / (R * 0.9 * T), rel=1e-14)
    assert float(s.a) == pytest.approx(math.sqrt(1.4 * R * 0.9 * T), rel=1e-14)
    assert float(s.p) == p
