"""Bad range data and bad [fit] tables get clear errors naming the line, column or key."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from oracles.interface import FlightCondition
from sixdof_jax.aero import AeroContext
from sixdof_jax.estimate import (
    FitError,
    FitSettings,
    ParameterError,
    RangeDataError,
    fit,
    parse_fit_case,
    range_data,
)
from sixdof_jax.estimate.rangedata import parse_range_csv, read_range_csv, write_range_csv
from sixdof_jax.io import CaseError
from tests.estimate import range_sim as rs

HEADER = "t_s,x_m,y_m,z_m,phi_deg,theta_deg,psi_deg"


def _csv(*rows, header=HEADER):
    return "\n".join([header, *rows]) + "\n"


def test_reads_blanks_as_not_measured_and_converts_degrees():
    d = parse_range_csv(_csv("0.0,0,0.001,-1.5,,1.0,-2.0,", "0.01,8.5,0.002,-1.5,,1.5,-1.0,",
                             header=HEADER + ",sigma_theta_deg"), name="a")
    assert d.t_s.tolist() == [0.0, 0.01]
    assert np.isnan(d.y[:, 3]).all()
    assert d.y[1, 4] == pytest.approx(math.radians(1.5), rel=1e-15)
    assert np.isnan(d.sigma).all() and d.n_measured == 10


def test_sigma_column_values_are_used_and_round_trip(tmp_path):
    text = _csv("0.0,0,0,0,,1.0,2.0,0.2", "0.01,1,0,0,,1.0,2.0,", header=HEADER +
                ",sigma_psi_deg")
    d = parse_range_csv(text)
    assert d.sigma[0, 5] == pytest.approx(math.radians(0.2)) and np.isnan(d.sigma[1, 5])
    back = read_range_csv(write_range_csv(tmp_path / "s.csv", d))
    np.testing.assert_allclose(back.y, d.y, rtol=1e-15)
    np.testing.assert_allclose(back.sigma, d.sigma, rtol=1e-15)


@pytest.mark.parametrize("text, words", [
    (_csv("0,0,0,0,0,0", header="t_s,x_m,y_m,z_m,phi_deg,theta_deg"), ["missing column",
                                                                        "psi_deg"]),
    (_csv("0,0,0,0,0,0,0,1", header=HEADER + ",sigma_q"), ["unknown column", "sigma_q"]),
    (_csv("0,0,0,0,0,0,0", "0.02,1,0,0,0,0,0", "0.01,2,0,0,0,0,0"),
     ["line 4", "t_s", "strictly increasing"]),
    (_csv("0,0,0,0,0,0,0", "0.01,nan,0,0,0,0,0"), ["line 3", "x_m", "not a finite number"]),
    (_csv("0,0,0,0,0,0,0", "0.01,,,,,,"), ["line 3", "no measured value"]),
    (_csv("0,0,0,0,0,0,0", "0.01,abc,0,0,0,0,0"), ["line 3", "x_m", "not a number"]),
    (_csv("0,0,0,0,0,0,0,-1", header=HEADER + ",sigma_x_m"), ["sigma_x_m", "> 0"]),
    (_csv(",0,0,0,0,0,0"), ["t_s", "blank"]),
    (_csv("0,0,0,0,0,0"), ["6 cells", "header has 7"]),
    (_csv(), ["no station rows"]),
])
def test_bad_csv_is_named(text, words):
    with pytest.raises(RangeDataError) as e:
        parse_range_csv(text, source="shot.csv")
    for w in words:
        assert w in str(e.value), str(e.value)


def test_nan_station_from_arrays_is_named():
    y = np.zeros((3, 6))
    y[1] = np.nan
    with pytest.raises(RangeDataError, match="station 1: no measured value"):
        range_data([0.0, 0.1, 0.2], y)


def _case(fit_table=None, **aero):
    return rs.case_dict(aero or {"C_X0": 0.5, "C_Na": 10.0, "C_ma": -17.0, "C_mq": -300.0},
                        fit=fit_table)


def test_fewer_stations_than_free_parameters_is_an_error_before_any_compile():
    case, st = parse_fit_case(_case())
    t = np.linspace(0.0, 0.05, 6)  # 6 stations, 4 aero + 12 initial free
    d = range_data(t, np.column_stack([850 * t, 0 * t, 0 * t - 1.5, 0 * t, 0 * t, 0 * t]))
    with pytest.raises(FitError, match="6 stations .* fewer than the 16 free parameters"):
        fit(case.model, [d], st)


def test_free_parameter_the_model_does_not_have():
    with pytest.raises(CaseError, match=r"\[fit\] free: 'C_nr' is not a parameter"):
        parse_fit_case(_case({"free": ["C_X0", "C_nr"]}))
    case, _ = parse_fit_case(_case())
    d = range_data([0.0, 0.1], np.zeros((2, 6)))
    with pytest.raises(ParameterError, match="'C_Nb' is not a parameter .*did you mean "
                                             "'C_Na'"):
        fit(case.model, [d], FitSettings(free=("C_Nb",)))


@pytest.mark.parametrize("fit_table, words", [
    ({"fixed_initial": ["roll"]}, ["fixed_initial", "'roll'", "phi"]),
    ({"lossy": "huber"}, ["[fit] lossy", "unknown key"]),
    ({"loss": "cauchy"}, ["[fit] loss", "'huber'"]),
    ({"initial": {"p_rad_s": 1.0}}, ["[fit.initial] p_rad_s", "p_deg_s"]),
    ({"sigma_x_m": -1.0}, ["sigma_x_m", "> 0"]),
    ({"free": "C_X0"}, ["[fit] free", "array of strings"]),
])
def test_bad_fit_table_is_named(fit_table, words):
    with pytest.raises(CaseError) as e:
        parse_fit_case(_case(fit_table))
    for w in words:
        assert w in str(e.value), str(e.value)


def test_fit_table_defaults_free_to_the_aero_keys_given_and_converts_units():
    case, st = parse_fit_case(_case({"initial": {"p_deg_s": 180.0}, "sigma_psi_deg": 0.2}))
    assert st.free == ("C_X0", "C_Na", "C_ma", "C_mq")
    assert st.initial == {"p": pytest.approx(math.pi)}
    assert st.sigma[5] == pytest.approx(math.radians(0.2)) and st.sigma[0] == 0.5e-3


def test_a_round_planet_is_refused():
    d = _case()
    d["planet"] = {"model": "sphere"}
    d["initial"] = {"lat_deg": 0.0, "lon_deg": 0.0, "alt_m": 0.0, "v_NED_m_s": [1.0, 0, 0]}
    with pytest.raises(CaseError, match="flat"):
        parse_fit_case(d)


def test_a_mach_table_c_x0_cannot_be_free():
    with pytest.raises(CaseError, match="Mach table"):
        parse_fit_case(_case({"free": ["C_X0"]}, C_X0=[0.5, 0.4], mach=[2.0, 3.0]))


# --- the second parameter model: scale factors on the surrogates


@pytest.mark.parametrize("name", ["anf", "siad"])
def test_scaled_surrogate_scales_each_coefficient_group(name):
    base = sj.Surrogate.default(name)
    fields = type(base.params)._fields
    data = rs.case_dict({})
    data["aero"] = {"model": "surrogate_scaled", "name": name, "rates": "inertial",
                    "scale_C_Na": 1.2, "scale_C_mq": 0.5}
    case, st = parse_fit_case(data)
    assert st.free == ("scale_C_Na", "scale_C_mq")
    assert set(case.model.aero.scales) == set(fields)
    M = 2.5 if name == "anf" else 10.0
    fc = FlightCondition(mach=M, alpha=0.05, beta=0.03, alpha_t=0.058, Q=1e5, rho=1.2,
                         a=340.0, V=M * 340.0, Re=1e6, p_hat=0.01, q_hat=0.002,
                         r_hat=-0.003)
    ctx = AeroContext(t=0.0, step=0, dt=1e-3)
    C0 = np.asarray(base(fc, ctx).C)
    C1 = np.asarray(case.model.aero(fc, ctx).C)
    # C_Y, C_N scale with C_Na; the damping parts of C_M, C_LN with C_mq; C_A, C_LL unchanged
    np.testing.assert_allclose(C1[[0, 3]], C0[[0, 3]], rtol=1e-13)
    np.testing.assert_allclose(C1[1:3], 1.2 * C0[1:3], rtol=1e-13)
    zero_rates = fc._replace(q_hat=0.0, r_hat=0.0)
    dmp0 = C0[4:] - np.asarray(base(zero_rates, ctx).C)[4:]
    dmp1 = C1[4:] - np.asarray(case.model.aero(zero_rates, ctx).C)[4:]
    np.testing.assert_allclose(dmp1, 0.5 * dmp0, rtol=1e-12)
    with pytest.raises(CaseError, match="scale_C_X9"):
        data["aero"]["scale_C_X9"] = 1.0
        parse_fit_case(data)
    assert jnp.ndim(case.model.aero.scales["C_Na"]) == 0


def test_station_file_not_utf8_or_not_csv_is_a_range_data_error(tmp_path):
    p = tmp_path / "shot.csv"
    p.write_bytes(("# tir \u00e0 Bourges\n" + _csv("0.0,0,0,0,,0,0")).encode("latin-1"))
    with pytest.raises(RangeDataError, match=r"shot\.csv: not UTF-8 text \(byte offset 6: "
                                             r"b'\\xe0'\); station data are a UTF-8 CSV"):
        read_range_csv(p)
    with pytest.raises(RangeDataError, match=r"<data>: not a CSV file of numbers \(field "
                                             r"larger than field limit"):
        parse_range_csv(_csv("0.0,0,0,0,,0,0", "0.01," + "1" * 200_000 + ",0,0,,0,0"))


def test_station_times_and_positions_within_a_range():
    from sixdof_jax.estimate.rangedata import MAX_T_S, MAX_XYZ_M

    assert (MAX_T_S, MAX_XYZ_M) == (100.0, 1e5)
    parse_range_csv(_csv("-100.0,0,0,0,,0,0", "100.0,1e5,-1e5,0,,0,0"))  # the bounds: accepted
    with pytest.raises(RangeDataError, match=r"line 3, column t_s: 1e\+300 s is beyond "
                                             r"\+-100 s"):
        parse_range_csv(_csv("0.0,0,0,0,,0,0", "1e300,5,0,0,,0,0"))
    with pytest.raises(RangeDataError, match=r"line 2, column z_m: -100000\.5 m is beyond "
                                             r"\+-100000 m"):
        parse_range_csv(_csv("0.0,0,0,-100000.5,,0,0"))
