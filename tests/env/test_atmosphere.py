"""Tests for sixdof_jax.env.atmosphere.

Reference values come from:
* ``ambiance`` (ICAO Standard Atmosphere 1993, identical to US76 below 80 km; geometric
  altitude, valid -5004 m to 81020 m), an independent numpy implementation;
* ``ussa1976`` (US76 computed from the formulas, 0 to 86 km here), when installed;
* values printed in US76 (NOAA-S/T 76-1562) Tables 1 and 4;
* closed forms (geopotential altitude, hydrostatic derivatives, constant/exponential air, winds).
"""

import dataclasses

import ambiance
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (enables x64)
from sixdof_jax.env.atmosphere import (
    AirState,
    Atmosphere,
    air_state,
    geopotential_altitude,
)

# US76 Table 4 layer bases [m'] and lapse rates [K/m'], written out here independently.
H_BASE_M = np.array([0.0, 11e3, 20e3, 32e3, 47e3, 51e3, 71e3, 84.852e3])
LAPSE_K_M = np.array([-6.5, 0.0, 1.0, 2.8, 0.0, -2.8, -2.0]) * 1e-3
R0_M = 6356766.0  # US76 eq. 18
G0 = 9.80665
R_AIR = 287.05287  # the default, ICAO 1993 (ambiance's CONST.R)
T_TOP_K = 186.946  # US76 Table 4, molecular-scale temperature at 84.852 km'


def geometric(H_m):
    """Inverse of eq. 18: h = r0 H / (r0 - H)."""
    return R0_M * H_m / (R0_M - H_m)


# --- tolerances --------------------------------------------------------------------------
# T, a, mu: ambiance uses the same equations and constants; only round-off differs
# (measured max 7e-16).
RTOL_SAME_FORMULA = 1e-12
# p, rho: ambiance reads base pressures from ICAO Table D rounded to 6 significant figures,
# e.g. 1.10906e2 Pa at 47 km'; half a unit in the 6th figure is at most 5e-6 relative.
# Measured max 2.05e-6 (in the 47-51 km' layer).
RTOL_P_AMBIANCE = 5e-6
# ussa1976 chains base pressures from the same formulas; with its R = R*/M0 the two agree to
# round-off (measured max 5e-15).
RTOL_USSA = 1e-12

_batched = jax.jit(jax.vmap(air_state, in_axes=(None, 0)))


def _as_np(state):
    return {k: np.asarray(v) for k, v in state._asdict().items()}


def _ambiance_ref(h):
    a = ambiance.Atmosphere(h)
    return dict(
        T=a.temperature, p=a.pressure, rho=a.density, a=a.speed_of_sound, mu=a.dynamic_viscosity
    )


def _check_vs_ambiance(h):
    ours, ref = _as_np(_batched(Atmosphere.us76(), h)), _ambiance_ref(h)
    for k in ("T", "a", "mu"):
        np.testing.assert_allclose(ours[k], ref[k], rtol=RTOL_SAME_FORMULA, atol=0, err_msg=k)
    for k in ("p", "rho"):
        np.testing.assert_allclose(ours[k], ref[k], rtol=RTOL_P_AMBIANCE, atol=0, err_msg=k)


# --- US76 values ---------------------------------------------------------------------------


def test_us76_vs_ambiance_at_layer_boundaries_and_mid_layer():
    H_edges = H_BASE_M[:-1]  # 84.852 km' is above ambiance's 81.02 km range
    H_mid = 0.5 * (H_BASE_M[:-1] + H_BASE_M[1:])
    H_mid = H_mid[geometric(H_mid) < 81e3]
    h = geometric(np.concatenate([[-5000.0], H_edges, H_mid]))
    _check_vs_ambiance(h)


def test_us76_vs_ambiance_dense_sweep():
    h = np.linspace(-5004.0, 81020.0, 4001)
    _check_vs_ambiance(h)
    ours = _as_np(_batched(Atmosphere.us76(), h))
    assert np.all(np.diff(ours["p"]) < 0) and np.all(np.diff(ours["rho"]) < 0)


def test_us76_vs_ussa1976_to_86km():
    ussa1976 = pytest.importorskip("ussa1976")
    c = ussa1976.constants
    # Up to just below 86 km: ussa1976 switches to isothermal at 86 km geometric
    # (84852.046 m'), we at 84852 m' exactly; that 4.6 cm is checked separately below.
    z = np.unique(np.concatenate([geometric(H_BASE_M[:-1]), np.linspace(0.0, 85.95e3, 1720)]))
    ds = ussa1976.compute(z=z, variables=["t", "p", "rho", "cs", "mu"])
    ref = dict(
        T=ds["t"].values,
        p=ds["p"].values,
        rho=ds["rho"].values,
        a=ds["cs"].values,
        # ussa1976 0.3.4 has BETA = 1.458e6 (should be 1.458e-6 kg/(m s K^0.5)); rescale.
        mu=ds["mu"].values * (1.458e-6 / c.BETA),
    )
    atm = dataclasses.replace(Atmosphere.us76(), R_J_kgK=c.R / c.M0)
    ours = _as_np(_batched(atm, z))
    for k in ref:
        np.testing.assert_allclose(ours[k], ref[k], rtol=RTOL_USSA, atol=0, err_msg=k)

    # With the default R (ICAO 287.05287 vs ussa1976's 287.052822), ln p shifts by
    # ln(p/p0) dR/R (eq. 33a: the exponent is g0/(R L)).
    ours_default = _as_np(_batched(Atmosphere.us76(), z))
    bound = np.abs(np.log(ref["p"] / 101325.0)) * abs(R_AIR / (c.R / c.M0) - 1) * 1.01 + 1e-13
    assert np.all(np.abs(ours_default["p"] / ref["p"] - 1) <= bound)

    # At 86 km: ussa1976 continues the -2 K/km' layer 0.046 m' past 84852 m'.
    ds86 = ussa1976.compute(z=np.array([86e3]), variables=["t"])
    gap_K = 2e-3 * (geopotential_altitude(86e3) - 84852.0)
    assert abs(float(air_state(atm, 86e3).T) - ds86["t"].values[0]) <= gap_K + 1e-12


def test_us76_published_table_values():
    # US76 Table 1: sea level and 86 km (p and rho are unaffected by the 80-86 km M/M0 term).
    s0 = air_state(Atmosphere.us76(), 0.0)
    np.testing.assert_allclose(float(s0.rho), 1.2250, rtol=5e-5)
    np.testing.assert_allclose(float(s0.a), 340.294, rtol=2e-6)
    np.testing.assert_allclose(float(s0.mu), 1.7894e-5, rtol=5e-5)
    s86 = air_state(Atmosphere.us76(), 86e3)
    np.testing.assert_allclose(float(s86.p), 3.7338e-1, rtol=2e-5)
    np.testing.assert_allclose(float(s86.rho), 6.958e-6, rtol=1e-4)
    np.testing.assert_allclose(float(s86.T), T_TOP_K, rtol=1e-6)


def test_us76_isothermal_above_top_and_first_layer_below_zero():
    atm = Atmosphere.us76()
    h_top = geometric(84852.0)
    top = air_state(atm, h_top)
    for h in (90e3, 120e3, 300e3):
        s = air_state(atm, h)
        np.testing.assert_allclose(float(s.T), T_TOP_K, rtol=1e-12)
        dH = geopotential_altitude(h) - 84852.0
        np.testing.assert_allclose(
            float(s.p), float(top.p) * np.exp(-G0 * dH / (R_AIR * T_TOP_K)), rtol=1e-12
        )
    # Continuous across the top.
    # (1e-9 m apart: the hydrostatic slope contributes 4e-13 relative.)
    below, above = air_state(atm, h_top - 5e-10), air_state(atm, h_top + 5e-10)
    np.testing.assert_allclose(float(below.p), float(above.p), rtol=1e-11)
    # Below 0 the first layer continues: T = 288.15 - 6.5e-3 H (H < 0).
    h = -10e3
    np.testing.assert_allclose(
        float(air_state(atm, h).T), 288.15 - 6.5e-3 * geopotential_altitude(h), rtol=1e-14
    )


def test_geopotential_altitude_closed_form():
    assert float(geopotential_altitude(0.0)) == 0.0
    np.testing.assert_allclose(float(geopotential_altitude(R0_M)), R0_M / 2, rtol=1e-15)
    h = geometric(H_BASE_M)
    H = np.asarray(geopotential_altitude(h))
    np.testing.assert_allclose(H, H_BASE_M, rtol=1e-14, atol=1e-9)
    np.testing.assert_allclose(
        np.asarray(geopotential_altitude(h)), ambiance.Atmosphere.geom2geop_height(h), rtol=1e-14
    )
    np.testing.assert_allclose(float(geopotential_altitude(2.0, r0_m=2.0)), 1.0)


# --- derivatives, jit, vmap -----------------------------------------------------------------


def _dH_dh(h):
    return (R0_M / (R0_M + h)) ** 2


def test_grad_finite_at_breakpoints():
    atm = Atmosphere.us76()
    d_rho = jax.jit(jax.vmap(jax.grad(lambda h: air_state(atm, h).rho)))
    d_T = jax.jit(jax.vmap(jax.grad(lambda h: air_state(atm, h).T)))
    h = geometric(H_BASE_M)
    g_rho, g_T = np.asarray(d_rho(h)), np.asarray(d_T(h))
    assert np.all(np.isfinite(g_rho)) and np.all(np.isfinite(g_T))
    # At a base the derivative is one side's (which side depends on the last bit of H).
    L_below = np.concatenate([[LAPSE_K_M[0]], LAPSE_K_M])
    L_above = np.concatenate([LAPSE_K_M, [0.0]])
    for gT, lb, la, hb in zip(g_T, L_below, L_above, h):
        assert np.isclose(gT, lb * _dH_dh(hb), rtol=1e-12, atol=1e-15) or np.isclose(
            gT, la * _dH_dh(hb), rtol=1e-12, atol=1e-15
        )


def test_grad_mid_layer_vs_hydrostatics_and_finite_differences():
    atm = Atmosphere.us76()
    H_mid = 0.5 * (H_BASE_M[:-1] + H_BASE_M[1:])
    h = geometric(np.concatenate([H_mid, [-3000.0, 100e3]]))
    L = np.concatenate([LAPSE_K_M, [LAPSE_K_M[0], 0.0]])
    rho_fn = lambda x: air_state(atm, x).rho  # noqa: E731
    g_rho = np.asarray(jax.jit(jax.vmap(jax.grad(rho_fn)))(h))
    g_T = np.asarray(jax.jit(jax.vmap(jax.grad(lambda x: air_state(atm, x).T)))(h))
    s = _as_np(_batched(atm, h))
    # Hydrostatics: d ln p / dH = -g0/(R T), d ln T / dH = L/T, rho = p/(R T).
    np.testing.assert_allclose(g_T, L * _dH_dh(h), rtol=1e-12, atol=1e-18)
    expected = -s["rho"] * (G0 / (R_AIR * s["T"]) + L / s["T"]) * _dH_dh(h)
    np.testing.assert_allclose(g_rho, expected, rtol=1e-11)
    # Central differences, step 1 m: truncation ~ (1 m / 6 km)^2 / 6 ~ 5e-9 relative.
    step = 1.0
    batched_rho = jax.jit(jax.vmap(rho_fn))
    fd = (np.asarray(batched_rho(h + step)) - np.asarray(batched_rho(h - step))) / (2 * step)
    np.testing.assert_allclose(g_rho, fd, rtol=1e-6)


def test_grad_wrt_parameters_has_no_nan():
    # Each layer, isothermal ones included: no NaN leaks from the unused power-law branch.
    h = geometric(0.5 * (H_BASE_M[:-1] + H_BASE_M[1:]))
    d_rho = jax.jit(jax.vmap(jax.grad(lambda atm, x: air_state(atm, x).rho), in_axes=(None, 0)))
    for model in (Atmosphere.us76(), Atmosphere.exponential(), Atmosphere.sea_level()):
        g = d_rho(model, h)  # one trace per model kind (the kind is static)
        for leaf in jax.tree.leaves(g):
            assert np.all(np.isfinite(np.asarray(leaf)))


def test_jit_vmap_match_eager():
    atm = Atmosphere.us76()
    h = np.array([-4000.0, 15e3, 48e3, 95e3])
    batched = _as_np(_batched(atm, h))
    jitted = jax.jit(air_state)
    for i, hi in enumerate(h):
        eager, jit_i = air_state(atm, hi), jitted(atm, hi)
        for k in AirState._fields:
            np.testing.assert_allclose(float(getattr(eager, k)), batched[k][i], rtol=1e-14)
            np.testing.assert_allclose(float(getattr(jit_i, k)), batched[k][i], rtol=1e-14)


def test_vmap_over_a_batch_of_atmospheres():
    p = jnp.array([5e4, 1e5]), jnp.array([250.0, 300.0])
    atms = jax.vmap(Atmosphere.constant)(*p)
    s = jax.vmap(air_state, in_axes=(0, None))(atms, 1000.0)
    np.testing.assert_allclose(np.asarray(s.rho), np.asarray(p[0] / (R_AIR * p[1])), rtol=1e-14)


# --- constant and exponential ---------------------------------------------------------------


def _sutherland(T):
    return 1.458e-6 * T**1.5 / (T + 110.4)


def test_constant_closed_form():
    atm = Atmosphere.constant(19870.0, 294.2)  # the SIAD shot 2643 condition
    for h in (-100.0, 0.0, 5e3, 1e5):
        s = air_state(atm, h)
        assert float(s.p) == 19870.0 and float(s.T) == 294.2
        np.testing.assert_allclose(float(s.rho), 19870.0 / (R_AIR * 294.2), rtol=1e-15)
        np.testing.assert_allclose(float(s.a), np.sqrt(1.4 * R_AIR * 294.2), rtol=1e-15)
        np.testing.assert_allclose(float(s.mu), _sutherland(294.2), rtol=1e-15)


def test_sea_level_matches_ambiance_at_zero():
    s, ref = _as_np(air_state(Atmosphere.sea_level(), 0.0)), _ambiance_ref(np.array([0.0]))
    for k in AirState._fields:
        np.testing.assert_allclose(s[k], ref[k][0], rtol=1e-12, err_msg=k)


def test_exponential_closed_form():
    p0, T0, H = 1e5, 250.0, 8000.0
    atm = Atmosphere.exponential(p0, T0, H)
    for h in (0.0, 3e3, 4e4):
        s = air_state(atm, h)
        np.testing.assert_allclose(float(s.rho), p0 / (R_AIR * T0) * np.exp(-h / H), rtol=1e-14)
        np.testing.assert_allclose(float(s.p), p0 * np.exp(-h / H), rtol=1e-14)
        assert float(s.T) == T0
    d = jax.grad(lambda x: air_state(atm, x).rho)(2e3)
    np.testing.assert_allclose(float(d), -p0 / (R_AIR * T0) * np.exp(-2e3 / H) / H, rtol=1e-14)


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, key",
    [
        (lambda: Atmosphere(model="us67"), "model"),
        (lambda: Atmosphere.constant(0.0, 288.15), "p_Pa"),
        (lambda: Atmosphere.constant(101325.0, -1.0), "T_K"),
        (lambda: Atmosphere.exponential(-1.0, 288.15, 7200.0), "p0_Pa"),
        (lambda: Atmosphere.exponential(101325.0, 0.0, 7200.0), "T0_K"),
        (lambda: Atmosphere.exponential(101325.0, 288.15, 0.0), "H_m"),
    ],
)
def test_bad_input_raises_with_key_name(make, key):
    with pytest.raises(ValueError, match=key):
        make()


def test_bad_model_message_lists_accepted_values():
    with pytest.raises(ValueError, match="'constant', 'us76', 'exponential'"):
        Atmosphere(model="US76")
