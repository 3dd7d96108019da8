"""NESC atmospheric check cases (NASA/TM-2015-218675), run from the shipped case files.

Cases 1, 2, 3, 6 and 9 are compared with two of the TM's tools (sims 04 and 06, copied into
``tests/data/nesc`` with their attribution) at every reference time, 0.1 s for 30 s, at the
tolerances of ``tests/data/nesc/README.md``: those of the tight group of tools. The case
files save every 10th step of 0.01 s, so the propagator's own samples fall on the reference
times; nothing is interpolated.

Cases 4, 5, 7, 8 and 10 have no reference data here; they are checked against what can be
worked out independently:

* the cases that stay in the equatorial plane (4 to 9) against a separate planar integration
  in inertial polar coordinates (scipy's DOP853; US76 density from the ``ambiance`` package;
  radial point-mass + J2 gravity; drag on the velocity relative to the rotating air and the
  wind);
* case 4 (round, non-rotating): no horizontal motion; case 5 (round, rotating): the longitude
  drift is the planar integration's; case 7 (steady wind): the drift towards the wind follows
  the drag time constant, ``Δv_E = w (1 − exp(−∫κ dt))``; case 8 (shear): the drift is bounded
  by the winds met on the way down; case 10 (northward): the same trajectory as case 9 turned
  by 90° on a non-rotating sphere, and on the rotating Earth the body attitude, the Coriolis
  cross-range drift and the Eötvös altitude difference to case 9.

Which damping convention the tools use (the README: "sims 04 and 06 split on it"): sim 04
damps the inertial body rates, sim 06 the rates relative to the air mass (the DAVE-ML model's
convention, and the shipped case file's). ``test_case3_damping_convention`` shows it.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid, solve_ivp
from scipy.interpolate import make_interp_spline

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax.io import FT_M, case_path, load_case, parse_case, run_case
from sixdof_jax.env.wind import NoWind, SteadyWind
from sixdof_jax.io.outputs import trajectory_table
from sixdof_jax.core.state import R_IB

DATA = Path(__file__).resolve().parents[1] / "data" / "nesc"
REF_DIRS = {
    1: "Atmos_01_DroppedSphere",
    2: "Atmos_02_TumblingBrickNoDamping",
    3: "Atmos_03_TumblingBrickDamping",
    6: "Atmos_06_DroppedSphereEllipsoidalNoWind",
    9: "Atmos_09_EastwardCannonball",
}
SIMS = (4, 6)
N_REF = 301  # 0 to 30 s every 0.1 s
OMEGA_E = 7.292115e-5  # rad/s, WGS-84

# README tolerances (the tight group of tools): altitude [ft], Earth-relative NED velocity [ft/s]
ALT_TOL_FT = {1: 0.01, 2: 0.01, 3: 0.01, 6: 0.02, 9: 0.5}
VEL_TOL_FT_S = {1: 0.002, 2: 0.002, 3: 0.002, 6: 0.002, 9: 0.02}
EULER2_TOL_DEG = 0.005  # case 2
EULER3_TOL_DEG = 0.1  # case 3, against the tool with the same damping convention

# Every distinct model structure (aero model, wind model, gravity model, damped rates) is a
# separate XLA compile of the propagator, 5-20 s each on two CPU cores; cases 1, 6, 9 and 10
# share one. The tests that need another are the slow tier.
slow = pytest.mark.slow
SLOW_CASES = {2, 3, 4, 5, 7, 8}


def cases(*numbers):
    return [pytest.param(n, marks=slow) if n in SLOW_CASES else n for n in numbers]


def _latlon_tol_deg(case: int) -> float:
    """Latitude/longitude tolerance: the altitude tolerance as a distance along the surface."""
    return math.degrees(ALT_TOL_FT[case] * FT_M / 6378137.0)


def _wrap_deg(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


# ---------------------------------------------------------------------------------------------
# data and runs


def read_ref(case: int, sim: int) -> dict[str, np.ndarray]:
    path = DATA / REF_DIRS[case] / f"Atmos_{case:02d}_sim_{sim:02d}.csv"
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], np.array(rows[1:], dtype=float)
    return {k: body[:, i] for i, k in enumerate(head)}


_RUNS: dict = {}


def run(name: str, *, rates: str | None = None, planet_sphere: bool = False):
    """``(case, table)`` of a shipped case, memoized for the whole module (compile once)."""
    key = (name, rates, planet_sphere)
    if key not in _RUNS:
        if planet_sphere:  # the same case over case 4's non-rotating round Earth
            with open(case_path(name), "rb") as fh:
                data = tomllib.load(fh)
            with open(case_path("nesc_04"), "rb") as fh:
                data["planet"] = tomllib.load(fh)["planet"]
            case = parse_case(data, name=name)
        else:
            case = load_case(name)
        if rates is not None:
            case = case._replace(model=dataclasses.replace(case.model, rates=rates))
        _RUNS[key] = (case, trajectory_table(run_case(case), case.model))
    return _RUNS[key]


def at_ref_times(table, ref):
    """Rows of ``table`` and ``ref`` at the same 0.1 s sample (sim 06's times carry noise)."""
    k_tab = np.rint(np.asarray(table["t_s"]) * 10.0).astype(int)
    k_ref = np.rint(ref["time"] * 10.0).astype(int)
    common, ia, ib = np.intersect1d(k_tab, k_ref, return_indices=True)
    assert len(common) == N_REF, f"only {len(common)} of {N_REF} reference times matched"
    assert np.allclose(table["t_s"][ia], ref["time"][ib], atol=1e-9)
    return {k: v[ia] for k, v in table.items()}, {k: v[ib] for k, v in ref.items()}


def worst(err, t):
    i = int(np.argmax(err))
    return f"{err[i]:.3g} at t = {t[i]:.1f} s"


# ---------------------------------------------------------------------------------------------
# reference data integrity


def test_reference_data_match_manifest():
    with open(DATA / "MANIFEST.csv", newline="") as fh:
        manifest = {Path(r["local_path"]).name: r["sha256"] for r in csv.DictReader(fh)}
    files = sorted(DATA.glob("Atmos_*/*.csv"))
    assert len(files) == 2 * len(REF_DIRS)
    for f in files:
        assert hashlib.sha256(f.read_bytes()).hexdigest() == manifest[f.name], f.name


# ---------------------------------------------------------------------------------------------
# cases with reference data: 1, 2, 3, 6, 9


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize("case", cases(1, 2, 3, 6, 9))
def test_translation_against_references(case, sim):
    """Altitude and Earth-relative NED velocity at every reference time."""
    tab, ref = at_ref_times(run(f"nesc_{case:02d}")[1], read_ref(case, sim))
    t = ref["time"]
    alt_err = np.abs(tab["alt_m"] / FT_M - ref["altitudeMsl_ft"])
    assert alt_err.max() <= ALT_TOL_FT[case], f"altitude error {worst(alt_err, t)} ft"
    for col, rcol in (("v_N_m_s", "feVelocity_ft_s_X"), ("v_E_m_s", "feVelocity_ft_s_Y"),
                      ("v_D_m_s", "feVelocity_ft_s_Z")):
        err = np.abs(tab[col] / FT_M - ref[rcol])
        assert err.max() <= VEL_TOL_FT_S[case], f"{col} error {worst(err, t)} ft/s"


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize("case", [6, 9])
def test_lat_lon_against_references(case, sim):
    tab, ref = at_ref_times(run(f"nesc_{case:02d}")[1], read_ref(case, sim))
    tol = _latlon_tol_deg(case)
    for col, rcol in (("lat_deg", "latitude_deg"), ("lon_deg", "longitude_deg")):
        err = np.abs(tab[col] - ref[rcol])
        assert err.max() <= tol, f"{col} error {worst(err, ref['time'])} deg (tol {tol:.2g})"


def _euler_errors(tab, ref):
    return {c: np.abs(_wrap_deg(tab[f"{c}_deg"] - ref[f"eulerAngle_deg_{c.capitalize()}"]))
            for c in ("roll", "pitch", "yaw")}


@slow
def test_case2_euler_against_sim04():
    """Tumbling brick without aero: every Euler angle within 0.005 deg at every time."""
    tab, ref = at_ref_times(run("nesc_02")[1], read_ref(2, 4))
    for c, err in _euler_errors(tab, ref).items():
        assert err.max() <= EULER2_TOL_DEG, f"{c} error {worst(err, ref['time'])} deg"


@slow
def test_case2_euler_against_sim06():
    """Against sim 06 at every time within the tolerance plus the two references' own spread
    (sim 06 and sim 04 differ by up to 0.0104 deg in roll at 15.4 s), and within the bare
    0.005 deg at t = 30 s, where the README quotes the tools' agreement."""
    tab, ref = at_ref_times(run("nesc_02")[1], read_ref(2, 6))
    _, ref4 = at_ref_times(run("nesc_02")[1], read_ref(2, 4))
    spread = _euler_errors({f"{c}_deg": ref4[f"eulerAngle_deg_{c.capitalize()}"]
                            for c in ("roll", "pitch", "yaw")}, ref)
    for c, err in _euler_errors(tab, ref).items():
        assert err.max() <= EULER2_TOL_DEG + spread[c].max(), (
            f"{c} error {worst(err, ref['time'])} deg; references differ by "
            f"{spread[c].max():.3g}")
        assert err[-1] <= EULER2_TOL_DEG, f"{c} error at 30 s {err[-1]:.3g} deg"


@slow
@pytest.mark.parametrize("sim", SIMS)
def test_case2_body_rates(sim):
    """Torque-free tumbling: inertial body rates within 0.01 deg/s (sims 04 and 06 differ by
    up to 0.0047 deg/s)."""
    tab, ref = at_ref_times(run("nesc_02")[1], read_ref(2, sim))
    for c, rc in (("p", "Roll"), ("q", "Pitch"), ("r", "Yaw")):
        err = np.abs(tab[f"{c}_deg_s"] - ref[f"bodyAngularRateWrtEi_deg_s_{rc}"])
        assert err.max() <= 0.01, f"{c} error {worst(err, ref['time'])} deg/s"


@slow
def test_case3_damping_convention():
    """Sim 04 damps inertial rates, sim 06 air-relative ones: each of our two runs is within
    0.1 deg of its tool at every time, and several times further from the other one."""
    err = {}
    for rates in ("air", "inertial"):
        name_rates = None if rates == "air" else rates  # the case file says "air"
        tab = run("nesc_03", rates=name_rates)[1]
        for sim in SIMS:
            t, r = at_ref_times(tab, read_ref(3, sim))
            err[rates, sim] = max(e.max() for e in _euler_errors(t, r).values())
    assert run("nesc_03")[0].model.rates == "air"
    assert err["air", 6] <= EULER3_TOL_DEG, err
    assert err["inertial", 4] <= EULER3_TOL_DEG, err
    assert err["air", 4] > 5 * err["air", 6], err
    assert err["inertial", 6] > 5 * err["inertial", 4], err


# ---------------------------------------------------------------------------------------------
# independent planar integration for the equatorial cases


def _rho_us76(h_m: float) -> float:
    ambiance = pytest.importorskip("ambiance")
    return float(ambiance.Atmosphere(h_m).density[0])


def equatorial_reference(case, t_eval):
    """Integrate the planar motion in the equatorial plane in inertial polar (r, θ).

    Radial gravity ``μ/r² + 3/2 J2 μ a²/r⁴`` (the J2 field at z = 0), drag ``−κ v_rel`` with
    ``κ = ρ S C_D |v_rel| / (2 m)``, ``v_rel = (ṙ, r θ̇ − ω r − w_E(h))``; on the equator the
    geodetic height is ``r − a``. Returns alt [m], lon [deg], v_E, v_D [m/s] at ``t_eval``.
    """
    model = case.model
    pl, veh = model.planet, model.vehicle
    a, mu, w_e = float(pl.a_m), float(pl.mu_m3_s2), float(pl.omega_rad_s)
    J2 = float(pl.J2) if pl.gravity == "J2" else 0.0
    m, S, C_D = float(veh.m_kg), float(veh.S_m2), float(model.aero.C_D)
    wind = model.wind

    def wind_E(h):
        if isinstance(wind, NoWind):
            return 0.0
        if isinstance(wind, SteadyWind):
            return float(wind.v_NED_m_s[1])
        v0, dvdh = float(wind.v0_NED_m_s[1]), float(wind.dv_dh_NED_1_s[1])
        return v0 + dvdh * (h - float(wind.h_ref_m))

    def f(t, y):
        r, th, rd, thd = y
        h = r - a
        vr, vt = rd, r * thd - w_e * r - wind_E(h)
        k = 0.5 * _rho_us76(h) * S * C_D * math.hypot(vr, vt) / m
        g = mu / r**2 + 1.5 * J2 * mu * a * a / r**4
        return [rd, thd, r * thd**2 - g - k * vr, (-k * vt - 2.0 * rd * thd) / r]

    r_I = np.asarray(case.x0.r_I)
    v_I = np.asarray(R_IB(case.x0) @ case.x0.v_B)
    assert abs(r_I[1]) < 1e-9 and abs(r_I[2]) < 1e-9 and abs(v_I[2]) < 1e-9  # equatorial, lon 0
    r0 = float(r_I[0])
    sol = solve_ivp(f, (0.0, float(t_eval[-1])), [r0, 0.0, v_I[0], v_I[1] / r0], t_eval=t_eval,
                    method="DOP853", rtol=1e-12, atol=[1e-6, 1e-14, 1e-9, 1e-15])
    assert sol.success
    r, th, rd, thd = sol.y
    return {"alt_m": r - a, "lon_deg": np.degrees(th - w_e * t_eval),
            "v_E_m_s": r * (thd - w_e), "v_D_m_s": -rd}


@pytest.mark.parametrize("case", cases(4, 5, 6, 7, 8, 9))
def test_equatorial_cases_against_planar_integration(case):
    """Altitude within 0.01 ft, longitude within 0.01 ft of ground track, v_E and v_D within
    0.002 ft/s (the README's tight-group tolerances) at every saved time, and no motion out of
    the equatorial plane."""
    c, tab = run(f"nesc_{case:02d}")
    ref = equatorial_reference(c, tab["t_s"])
    t = tab["t_s"]
    err = np.abs(tab["alt_m"] - ref["alt_m"]) / FT_M
    assert err.max() <= 0.01, f"altitude error {worst(err, t)} ft"
    err = np.abs(np.radians(tab["lon_deg"] - ref["lon_deg"])) * float(c.model.planet.a_m) / FT_M
    assert err.max() <= 0.01, f"ground-track error {worst(err, t)} ft"
    for col in ("v_E_m_s", "v_D_m_s"):
        err = np.abs(tab[col] - ref[col]) / FT_M
        assert err.max() <= 0.002, f"{col} error {worst(err, t)} ft/s"
    # out of plane: round-off, except for the tumbling spheres of cases 4-5, whose body-axis
    # velocity state carries an RK4 truncation error of the -ω×v term (≈ 2e-8 m/s at 30 s)
    out_of_plane = 1e-6 if case in (4, 5) else 1e-9
    assert np.abs(tab["v_N_m_s"]).max() <= out_of_plane
    assert np.abs(tab["lat_deg"]).max() <= 1e-10


@slow
def test_case4_no_horizontal_motion():
    """Round, non-rotating Earth, dropped at rest: the sphere falls straight down."""
    c, tab = run("nesc_04")
    assert float(c.model.planet.omega_rad_s) == 0.0
    assert np.abs(tab["lat_deg"]).max() <= 1e-10 and np.abs(tab["lon_deg"]).max() <= 1e-10
    assert np.hypot(tab["v_N_m_s"], tab["v_E_m_s"]).max() <= 1e-6  # see the test above
    assert np.all(np.diff(tab["alt_m"]) < 0)
    # no aero moments on a sphere with a spherical inertia: the tumble rates stay as set
    for col, w in (("p_deg_s", 10.0), ("q_deg_s", 20.0), ("r_deg_s", 30.0)):
        assert np.abs(tab[col] - w).max() <= 1e-9


@slow
def test_case5_longitude_drift_is_earth_rotation():
    """Round rotating Earth: the sphere lags the ground eastward (it keeps the angular
    momentum of its release height) by what the planar integration predicts, and drag pulls it
    back towards the rotating air; the drift is eastward and grows."""
    c, tab = run("nesc_05")
    ref = equatorial_reference(c, tab["t_s"])
    assert np.all(np.diff(tab["lon_deg"][1:]) > 0)
    # without drag, angular momentum r² θ̇ = r0² ω would give v_E = ω (r0² − r²) / r (about
    # 2 ω Δh, Coriolis); the drag of the rotating air can only reduce it
    a = float(c.model.planet.a_m)
    r, r0 = a + tab["alt_m"], a + tab["alt_m"][0]
    assert np.all(tab["v_E_m_s"][1:] > 0)
    assert np.all(tab["v_E_m_s"] <= OMEGA_E * (r0**2 - r**2) / r + 1e-9)
    np.testing.assert_allclose(tab["lon_deg"], ref["lon_deg"],
                               atol=math.degrees(0.01 * FT_M / 6371007.0))


@slow
def test_case7_drift_follows_drag_time_constant():
    """Steady 20 ft/s wind from the west: relative to the no-wind drop (case 6) the sphere
    picks up east velocity ``Δv_E = w (1 − exp(−∫κ dt))``, κ = ρ S C_D V / (2m), within 1 %;
    it approaches the wind monotonically and never overtakes it."""
    c7, t7 = run("nesc_07")
    _, t6 = run("nesc_06")
    w = float(c7.model.wind.v_NED_m_s[1])
    assert w == pytest.approx(20.0 * FT_M)
    veh = c7.model.vehicle
    kappa = t7["rho_kg_m3"] * float(veh.S_m2) * float(c7.model.aero.C_D) * t7["V_m_s"] / (
        2.0 * float(veh.m_kg))
    K = cumulative_trapezoid(kappa, t7["t_s"], initial=0.0)
    dv = t7["v_E_m_s"] - t6["v_E_m_s"]
    pred = w * (1.0 - np.exp(-K))
    np.testing.assert_allclose(dv[1:], pred[1:], rtol=0.01)
    assert np.all(np.diff(dv) > 0) and np.all(t7["v_E_m_s"] < w)
    # about one sixth of the way to the wind after 30 s: ∫κ dt ≈ 0.155
    assert 0.1 < K[-1] < 0.2


@slow
def test_case8_drift_bounded_by_shear():
    """Wind shear (east wind +70 ft/s at 30,000 ft, 3e-3 /s): the sphere always moves west
    relative to the air, so drag pushes it east; its east velocity relative to the no-wind drop
    lies between what the weakest and the strongest wind met so far would give."""
    c8, t8 = run("nesc_08")
    _, t6 = run("nesc_06")
    wind = c8.model.wind
    w = float(wind.v0_NED_m_s[1]) + float(wind.dv_dh_NED_1_s[1]) * (t8["alt_m"] - float(
        wind.h_ref_m))
    assert w[0] == pytest.approx(70.0 * FT_M)
    assert np.all(t8["v_E_m_s"] - w < 0)
    veh = c8.model.vehicle
    kappa = t8["rho_kg_m3"] * float(veh.S_m2) * float(c8.model.aero.C_D) * t8["V_m_s"] / (
        2.0 * float(veh.m_kg))
    growth = 1.0 - np.exp(-cumulative_trapezoid(kappa, t8["t_s"], initial=0.0))
    dv = t8["v_E_m_s"] - t6["v_E_m_s"]
    lo = np.minimum.accumulate(w) * growth
    hi = np.maximum.accumulate(w) * growth
    assert np.all(np.diff(dv) > 0)
    assert np.all(dv[1:] >= 0.99 * lo[1:]) and np.all(dv[1:] <= 1.01 * hi[1:])
    # and strictly inside for most of the fall (the wind met changes)
    assert dv[-1] > 1.2 * lo[-1] and dv[-1] < 0.8 * hi[-1]


@slow
def test_case10_is_case9_turned_on_a_nonrotating_sphere():
    """Without Earth rotation (case 4's round planet) the northward and the eastward shots are
    the same trajectory turned by 90 deg: to round-off."""
    _, s9 = run("nesc_09", planet_sphere=True)
    _, s10 = run("nesc_10", planet_sphere=True)
    np.testing.assert_allclose(s10["alt_m"], s9["alt_m"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(s10["v_N_m_s"], s9["v_E_m_s"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s10["v_D_m_s"], s9["v_D_m_s"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s10["lat_deg"], s9["lon_deg"], rtol=0, atol=1e-12)
    assert np.abs(s10["v_E_m_s"]).max() <= 1e-9 and np.abs(s10["lon_deg"]).max() <= 1e-12
    np.testing.assert_allclose(s10["mach"], s9["mach"], rtol=1e-10)


def test_case10_rotating_earth():
    """On the rotating WGS-84 Earth:

    * the ball is at rest relative to the ground at launch and has no moments, so it keeps its
      attitude in E: pitch equals the change in geodetic latitude (the local vertical tilts
      under it), roll the negative longitude change, yaw stays 0 (case 9: pitch = longitude);
    * at the equator a northward velocity feels no Coriolis force, the vertical one does:
      ``dv_E/dt = 2 ω v_D − κ v_E`` (west while climbing), integrated here with κ and v_D from
      the run, within 0.01 ft/s;
    * the eastward shot (case 9) flies higher by the Eötvös effect: its extra upward
      acceleration 2 ω v_E, integrated twice, bounds the difference from above; drag takes off
      a part (less than 30 %).
    """
    c10, t10 = run("nesc_10")
    _, t9 = run("nesc_09")
    t = t10["t_s"]
    assert np.abs(t10["pitch_deg"] - t10["lat_deg"]).max() <= 1e-9
    assert np.abs(t10["roll_deg"] + t10["lon_deg"]).max() <= 1e-9
    assert np.abs(t10["yaw_deg"]).max() <= 1e-9
    assert np.abs(t9["pitch_deg"] - t9["lon_deg"]).max() <= 1e-9
    assert np.abs(_wrap_deg(t9["yaw_deg"] - 90.0)).max() <= 1e-9

    veh = c10.model.vehicle
    kappa = t10["rho_kg_m3"] * float(veh.S_m2) * float(c10.model.aero.C_D) * t10["V_m_s"] / (
        2.0 * float(veh.m_kg))
    vD = make_interp_spline(t, t10["v_D_m_s"], k=3)
    ka = make_interp_spline(t, kappa, k=3)
    sol = solve_ivp(lambda s, y: [2 * OMEGA_E * vD(s) - ka(s) * y[0]], (0.0, t[-1]), [0.0],
                    t_eval=t, rtol=1e-10, atol=1e-12)
    assert np.abs(sol.y[0] - t10["v_E_m_s"]).max() / FT_M <= 0.01
    assert t10["v_E_m_s"][-1] < -1.0 * FT_M  # about 1.06 ft/s west after 30 s

    dh_eotvos = cumulative_trapezoid(cumulative_trapezoid(2 * OMEGA_E * t9["v_E_m_s"], t,
                                                          initial=0.0), t, initial=0.0)
    ratio = (t9["alt_m"][-1] - t10["alt_m"][-1]) / dh_eotvos[-1]
    assert 0.7 < ratio < 1.0, ratio
