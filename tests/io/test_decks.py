"""Aero decks from files (sixdof_jax/io/decks.py, io/jsbsim.py): the CSV long format, the
JSBSim subset, ``[aero] model = "table"`` in a case, the shipped deck and bad files.

References: scipy's interpolators and numpy evaluated here on the numbers the test writes
itself, the ANF surrogate (oracles/surrogates/anf.py) the shipped deck tabulates, and the
definitions of the wind axes.
"""

from __future__ import annotations

import math
import textwrap
import tomllib

import jax
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from oracles.interface import FlightCondition
from oracles.surrogates import SURROGATES
from sixdof_jax.aero.base import AeroContext
from sixdof_jax.aero.table import TableAero
from sixdof_jax.io import decks, load_case, parse_case
from sixdof_jax.io.case import read_toml
from sixdof_jax.io.jsbsim import read_jsbsim
from sixdof_jax.io.reader import CaseError

CTX = AeroContext(t=0.0, step=0, dt=1e-3)
DEG = math.pi / 180.0


def _fc(mach=1.2, alpha=0.1, beta=0.03, p=0.0, q=0.0, r=0.0):
    u, v, w = math.cos(alpha) * math.cos(beta), math.sin(beta), math.sin(alpha) * math.cos(beta)
    return FlightCondition(mach=mach, alpha=alpha, beta=beta, alpha_t=math.acos(u), Q=1e4,
                           rho=1.2, a=340.0, V=340.0 * mach, Re=1e6, p_hat=p, q_hat=q,
                           r_hat=r)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip(), encoding="utf-8")
    return p


GOOD = """\
    # a deck written by hand
    # axes = body
    mach,alpha_deg,C_A,C_N,C_M,C_M_q
    0.5,-10,0.30,-0.80,0.20,-10
    0.5,0,0.28,0.00,0.00,-11
    0.5,10,0.30,0.80,-0.20,-12
    1.5,-10,0.50,-0.70,0.15,-13
    1.5,0,0.45,0.00,0.00,-14
    1.5,10,0.50,0.70,-0.15,-15
    """


def test_csv_deck_against_scipy(tmp_path):
    p = _write(tmp_path, "deck.csv", GOOD)
    tab = decks.read_csv_deck(p, "deck.csv")
    assert tab.variables == ("mach", "alpha") and tab.axes == "body"
    assert tab.outputs == ("C_A", "C_N", "C_M", "C_M*q_hat")
    rows = np.loadtxt(p, delimiter=",", comments="#", skiprows=3)
    M, a = np.unique(rows[:, 0]), np.unique(rows[:, 1])
    ref = RegularGridInterpolator((M, a), rows[:, 2:].reshape(len(M), len(a), 4))
    d = TableAero(tables=(tab,))
    for mach, alpha_deg, q in [(0.7, 3.0, 0.01), (1.2, -7.5, -0.02), (1.5, 10.0, 0.0)]:
        fc = _fc(mach=mach, alpha=alpha_deg * DEG, beta=0.0, q=q)
        C = np.asarray(d(fc, CTX).C)
        e = ref([mach, alpha_deg])[0]
        np.testing.assert_allclose(C[[0, 2, 4]], [e[0], e[1], e[2] + e[3] * q], atol=1e-14)


def test_write_csv_deck_round_trips(tmp_path):
    M, b = np.array([0.5, 1.0, 2.0]), np.array([-5.0, 0.0, 5.0, 10.0])
    vals = np.arange(12.0).reshape(3, 4)
    decks.write_csv_deck(tmp_path / "w.csv", {"mach": M, "beta_deg": b}, {"C_Y": vals},
                         axes="wind", method="pchip")
    tab = decks.read_csv_deck(tmp_path / "w.csv", "w.csv")
    assert tab.axes == "wind" and tab.method == "pchip" and tab.variables == ("mach", "beta")
    np.testing.assert_array_equal(np.asarray(tab.values[..., 0]), vals)
    np.testing.assert_allclose(np.asarray(tab.breaks[1]), b * DEG)


BAD = {  # file text -> what the one-line error must say (row = the file's line number)
    "non_monotone": ("mach,alpha_deg,C_A\n0.5,0,1\n0.5,10,1\n0.5,5,1\n",
                     r"row 4, column 'alpha_deg': 5 after 10: breakpoints must increase"),
    "mach_down": ("mach,alpha_deg,C_A\n1.5,0,1\n1.5,5,1\n0.5,0,1\n0.5,5,1\n",
                  r"row 4, column 'mach': 0.5 after 1.5"),
    "empty_cell": ("mach,C_A,C_N\n0.5,1,\n1.5,1,2\n", r"row 2, column 'C_N': missing value"),
    "short_row": ("mach,C_A,C_N\n0.5,1,2\n1.5,1\n", r"row 3, column 'C_N': missing"),
    "not_a_number": ("mach,C_A\n0.5,1\n1.5,abc\n", r"row 3, column 'C_A': 'abc' is not a num"),
    "not_finite": ("mach,C_A\n0.5,1\n1.5,nan\n", r"row 3, column 'C_A': 'nan' is not finite"),
    "ragged": ("mach,alpha_deg,C_A\n0.5,0,1\n0.5,5,1\n1.5,0,1\n",
               r"after row 4, column 'mach': a ragged grid: no row for mach=1.5, alpha_deg=5"),
    "ragged_mid": ("mach,alpha_deg,C_A\n0.5,0,1\n0.5,5,1\n1.5,5,1\n2.5,0,1\n2.5,5,1\n",
                   r"row 4, column 'alpha_deg': a ragged grid: no row for mach=1.5, "
                   r"alpha_deg=0"),
    "duplicate": ("mach,C_A\n0.5,1\n0.5,2\n", r"row 3: the same breakpoints as row 2"),
    "unknown_column": ("mach,C_AA\n0.5,1\n1.5,1\n",
                       r"column 'C_AA': not a breakpoint or a body-axes coefficient \(did "
                       r"you mean 'C_A'\?\)"),
    "altitude": ("h_m,C_A\n0,1\n1000,1\n", r"column 'h_m': an altitude breakpoint is named"),
    "late_breakpoint": ("mach,C_A,beta_deg\n0.5,1,0\n",
                        r"column 'beta_deg': a breakpoint column after"),
    "no_coefficients": ("mach,alpha_deg\n0.5,0\n", r"no coefficient columns"),
    "bad_setting": ("# axes = stability\nmach,C_A\n0.5,1\n1.5,1\n",
                    r"row 1: axes = 'stability' is not one of"),
    "misspelt_setting": ("# axis = body\nmach,C_A\n0.5,1\n1.5,1\n",
                         r"row 1: unknown setting 'axis' \(did you mean 'axes'\?\)"),
    "one_node": ("mach,C_A\n0.5,1\n", r"at least 2"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_csv_decks_give_one_line_errors(tmp_path, name):
    text, msg = BAD[name]
    p = tmp_path / f"{name}.csv"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(CaseError, match=msg) as e:
        decks.read_csv_deck(p, f"{name}.csv")
    assert "\n" not in str(e.value) and str(e.value).startswith(f"{name}.csv")


def test_not_utf8_is_one_line(tmp_path):
    p = tmp_path / "latin.csv"
    p.write_bytes("mach,C_A\n0.5,1\n1.5,\xe9\n".encode("latin-1"))
    with pytest.raises(CaseError, match="not UTF-8"):
        decks.read_csv_deck(p, "latin.csv")


# --- JSBSim -------------------------------------------------------------------------------


def _shipped_xml():
    from importlib import resources
    return resources.files("sixdof_jax") / "data" / "decks" / "example_jsbsim.xml"


def test_jsbsim_example_against_its_numbers():
    """The shipped example's functions, evaluated here with numpy/scipy from the numbers in
    the file, in wind axes turned to body axes by the definition of the wind frame."""
    d = TableAero(tables=tuple(read_jsbsim(_shipped_xml(), "example_jsbsim.xml")))
    mach, alpha, beta, p, q, r = 1.1, 6.0 * DEG, -2.0 * DEG, 0.01, -0.02, 0.015
    C = np.asarray(d(_fc(mach, alpha, beta, p, q, r), CTX).C)
    cd0 = np.interp(mach, [0.0, 0.8, 1.0, 1.5, 3.0], [0.020, 0.022, 0.045, 0.035, 0.030])
    cda = RegularGridInterpolator(([-20.0, 0.0, 20.0], [0.5, 1.5, 3.0]),
                                  [[0.30, 0.35, 0.28], [0, 0, 0], [0.30, 0.35, 0.28]])(
        [alpha / DEG, mach])[0]
    C_D, C_Y, C_L = cd0 + cda, -0.6 * beta, np.interp(mach, [0.5, 1.5, 3.0],
                                                      [4.5, 3.9, 2.8]) * alpha
    x_w = np.array([math.cos(alpha) * math.cos(beta), math.sin(beta),
                    math.sin(alpha) * math.cos(beta)])
    z_w = np.array([-math.sin(alpha), 0.0, math.cos(alpha)])
    y_w = np.cross(z_w, x_w)
    F = -C_D * x_w + C_Y * y_w - C_L * z_w  # F_B / (Q S)
    np.testing.assert_allclose(C[:3], [-F[0], F[1], -F[2]], atol=1e-14)
    np.testing.assert_allclose(C[3:], [-0.4 * p, -0.5 * alpha - 12.0 * q,
                                       0.1 * beta - 0.15 * r], atol=1e-14)


XML_3D = """\
    <fdm_config><aerodynamics><axis name="X">
      <function name="CX3">
        <product><property>aero/qbar-psf</property><property>metrics/Sw-sqft</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <independentVar lookup="column">velocities/mach</independentVar>
            <independentVar lookup="table">aero/beta-deg</independentVar>
            <tableData breakPoint="-5">
                   0.5  2.0
              0.0  -0.3 -0.5
              0.2  -0.2 -0.4
            </tableData>
            <tableData breakPoint="5">
                   0.5  2.0
              0.0  -0.31 -0.52
              0.2  -0.22 -0.43
            </tableData>
          </table></product></function></axis></aerodynamics></fdm_config>
    """


def test_jsbsim_3d_table_and_body_x_sign(tmp_path):
    p = _write(tmp_path, "x3.xml", XML_3D)
    (tab,) = read_jsbsim(p, "x3.xml")
    assert tab.variables == ("beta", "alpha", "mach")
    vals = np.array([[[-0.3, -0.5], [-0.2, -0.4]], [[-0.31, -0.52], [-0.22, -0.43]]])
    ref = RegularGridInterpolator(([-5.0, 5.0], [0.0, 0.2], [0.5, 2.0]), vals)
    fc = _fc(mach=1.3, alpha=0.07, beta=1.5 * DEG)
    C = np.asarray(TableAero(tables=(tab,))(fc, CTX).C)
    assert np.isclose(C[0], -ref([1.5, 0.07, 1.3])[0], atol=1e-14)  # C_A = −X


@pytest.mark.parametrize("inner,msg", [
    ("<product><property>aero/qbar-psf</property><property>metrics/Sw-sqft</property>"
     "<property>fcs/elevator-pos-rad</property><value>0.3</value></product>",
     "property fcs/elevator-pos-rad is not read"),
    ("<sum><value>1</value></sum>", "only a single <product> is read"),
    ("<product><property>aero/qbar-psf</property><value>0.3</value></product>",
     "lacks metrics/Sw-sqft"),
    ("<product><property>aero/qbar-psf</property><property>metrics/Sw-sqft</property>"
     "<table><independentVar>aero/h_b-mac-ft</independentVar><tableData>0 1\n1 2"
     "</tableData></table></product>", "table variable 'aero/h_b-mac-ft'"),
])
def test_jsbsim_refuses_what_it_cannot_map(tmp_path, inner, msg):
    good = ('<function name="ok"><product><property>aero/qbar-area</property>'  # q S
            '<value>0.02</value></product></function>')
    text = (f'<aerodynamics><axis name="DRAG">{good}<function name="bad">{inner}</function>'
            f'</axis></aerodynamics>')
    p = _write(tmp_path, "r.xml", text)
    with pytest.raises(CaseError, match=msg) as e:
        read_jsbsim(p, "r.xml")
    assert '<function name="bad">' in str(e.value) and "\n" not in str(e.value)
    with pytest.warns(UserWarning, match="skipped 1 JSBSim functions"):
        (tab,) = read_jsbsim(p, "r.xml", unsupported="skip")
    assert tab.outputs == ("C_D",) and np.all(np.asarray(tab.values) == 0.02)


def test_jsbsim_refuses_entities_and_ragged_tables(tmp_path):
    p = _write(tmp_path, "e.xml", '<!DOCTYPE a [<!ENTITY x "y">]><aerodynamics/>')
    with pytest.raises(CaseError, match="ENTITY"):
        read_jsbsim(p, "e.xml")
    ragged = XML_3D.replace("0.2  -0.2 -0.4", "0.2  -0.2")
    p = _write(tmp_path, "g.xml", ragged)
    with pytest.raises(CaseError, match="row 3, 2 cells; 3 expected"):
        read_jsbsim(p, "g.xml")
    down = XML_3D.replace("0.2  -0.2 -0.4", "-0.1  -0.2 -0.4").replace(
        "0.2  -0.22 -0.43", "-0.1  -0.22 -0.43")
    p = _write(tmp_path, "d.xml", down)
    with pytest.raises(CaseError, match="strictly increasing"):
        read_jsbsim(p, "d.xml")


# --- in a case file -------------------------------------------------------------------------


def _case(tmp_path, aero: str) -> dict:
    """anf_drop's tables with the [aero] table ``aero`` (TOML text)."""
    data = read_toml(load_case("anf_drop").path, "anf_drop.toml")
    data["aero"] = tomllib.loads(aero)["aero"]
    return data


def test_case_reads_a_deck_beside_the_case_file(tmp_path):
    (tmp_path / "sub").mkdir()
    _write(tmp_path / "sub", "deck.csv", GOOD)
    data = _case(tmp_path, '[aero]\nmodel = "table"\nfile = "deck.csv"\nmethod = "pchip"\n')
    case = parse_case(data, path=str(tmp_path / "sub" / "c.toml"))
    assert isinstance(case.model.aero, TableAero)
    assert case.model.aero.tables[0].method == "pchip"  # the case's key overrides the file
    with pytest.raises(CaseError, match=r"\[aero\] file: no file 'deck.csv' beside the case"):
        parse_case(data, path=str(tmp_path / "c.toml"))
    terms = _case(tmp_path, '[[aero.terms]]\nmodel = "table"\nfile = "deck.csv"\n'
                            '[[aero.terms]]\nmodel = "drag"\nC_D = 0.1\n')
    case = parse_case(terms, path=str(tmp_path / "sub" / "c.toml"))
    assert isinstance(case.model.aero.terms[0], TableAero)


@pytest.mark.parametrize("aero,msg", [
    ('[aero]\nmodel = "table"\n', r"\[aero\] file: missing required key"),
    ('[aero]\nmodel = "table"\nfile = "decks/anf_deck.csv"\nextrapolate = "linear"\n',
     r"\[aero\] extrapolate: 'linear' is not one of 'clamp', 'error'"),
    ('[aero]\nmodel = "table"\nfile = []\n', r"\[aero\] file: must be a file name"),
    ('[aero]\nmodel = "table"\nfile = ["decks/anf_deck.csv", "decks/anf_deck.csv"]\n',
     r"\[aero\] file: 'decks/anf_deck.csv' given twice"),
    ('[aero]\nmodel = "table"\nfile = "decks/example_jsbsim.xml"\naxes = "body"\n',
     r"\[aero\] axes: a JSBSim file declares its axes"),
    ('[aero]\nmodel = "table"\nfile = "decks/anf_deck.csv"\naxis = "body"\n',
     r"\[aero\] axis: unknown key .*did you mean 'axes'"),
])
def test_case_errors_name_the_key(tmp_path, aero, msg):
    with pytest.raises(CaseError, match=msg):
        parse_case(_case(tmp_path, aero), path=str(tmp_path / "c.toml"))


def test_shipped_deck_is_the_anf_surrogate():
    """decks/anf_deck.csv: the ANF surrogate tabulated (PCHIP in Mach through the surrogate's
    own Mach nodes, so between them too), within 1e-4 of it in α_t, at any roll angle."""
    case = load_case("anf_drop_deck")
    d = case.model.aero
    sur = SURROGATES["anf"]
    params = sur.default_params()
    rng = np.random.default_rng(3)
    deck_C = jax.jit(lambda fc: d(fc, CTX).C)
    for _ in range(20):
        mach = rng.uniform(1.1, 2.4)
        a_t, phi = rng.uniform(0.0, 9.5) * DEG, rng.uniform(-math.pi, math.pi)
        beta = math.asin(math.sin(a_t) * math.sin(phi))
        alpha = math.atan2(math.sin(a_t) * math.cos(phi), math.cos(a_t))
        p, q, r = rng.normal(0.0, 0.01, 3)
        fc = _fc(mach, alpha, beta, p, q, r)
        want = np.asarray(sur.coefficients(fc, params)[0], float)
        got = np.asarray(deck_C(fc))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-4 * np.max(np.abs(want)))


@pytest.mark.slow  # two trajectories (two compiled programs)
def test_shipped_deck_case_flies_as_the_surrogate_case():
    import sixdof_jax as sj

    a, b = load_case("anf_drop"), load_case("anf_drop_deck")
    ta, tb = sj.run_case(a), sj.run_case(b)
    assert int(tb.n_out_of_range) == 0
    np.testing.assert_allclose(np.asarray(tb.x_end.r_I), np.asarray(ta.x_end.r_I), rtol=0,
                               atol=1e-6)
    np.testing.assert_allclose(np.asarray(tb.x_end.v_B), np.asarray(ta.x_end.v_B), rtol=0,
                               atol=1e-4)
    assert jax.numpy.all(tb.x.v_B[:, 0] > 600.0)
