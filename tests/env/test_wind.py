"""Wind models (``sixdof_jax.env.wind``): closed forms, derivatives at knots, bad input."""

import jax
import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (enables x64)
from sixdof_jax.env.wind import LinearShearWind, NoWind, ProfileWind, SteadyWind, wind_NED


# --- closed forms ----------------------------------------------------------------------------------


def test_wind_none_and_steady():
    np.testing.assert_array_equal(np.asarray(wind_NED(NoWind(), 123.0)), np.zeros(3))
    np.testing.assert_array_equal(np.asarray(wind_NED(NoWind(), 0.0)), np.zeros(3))
    v = np.array([3.0, -4.0, 0.5])
    for h in (0.0, 1e4):
        np.testing.assert_array_equal(np.asarray(wind_NED(SteadyWind.create(v), h)), v)


def test_wind_linear_shear():
    v0, dv = np.array([1.0, 2.0, 0.0]), np.array([1e-3, -2e-3, 0.0])
    w = LinearShearWind.create(v0, dv, h_ref_m=500.0)
    for h in (0.0, 500.0, 2500.0):
        np.testing.assert_allclose(np.asarray(wind_NED(w, h)), v0 + dv * (h - 500.0), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.jacfwd(lambda x: wind_NED(w, x)))(7.0)), dv)


def test_wind_profile_interpolates_and_clamps():
    h_tab = np.array([0.0, 1000.0, 3000.0])
    v_tab = np.array([[0.0, 0.0, 0.0], [10.0, -2.0, 0.0], [20.0, 2.0, 1.0]])
    w = ProfileWind.create(h_tab, v_tab)
    f = jax.jit(lambda x: wind_NED(w, x))
    for h, v in [
        (0.0, v_tab[0]),
        (1000.0, v_tab[1]),
        (3000.0, v_tab[2]),
        (250.0, 0.25 * v_tab[1]),
        (2000.0, 0.5 * (v_tab[1] + v_tab[2])),
        (-50.0, v_tab[0]),  # held constant below
        (1e4, v_tab[2]),  # and above
    ]:
        np.testing.assert_allclose(np.asarray(f(h)), v, rtol=1e-15, atol=1e-15, err_msg=str(h))
    slope = jax.jit(jax.jacfwd(lambda x: wind_NED(w, x)))
    np.testing.assert_allclose(np.asarray(slope(1500.0)), (v_tab[2] - v_tab[1]) / 2000.0)
    np.testing.assert_array_equal(np.asarray(slope(5000.0)), np.zeros(3))
    np.testing.assert_array_equal(np.asarray(slope(-5000.0)), np.zeros(3))
    # At a knot: the slope of one adjoining interval (here the upper one), not an average.
    np.testing.assert_allclose(np.asarray(slope(1000.0)), (v_tab[2] - v_tab[1]) / 2000.0)
    np.testing.assert_allclose(np.asarray(slope(0.0)), v_tab[1] / 1000.0)
    np.testing.assert_allclose(np.asarray(slope(3000.0)), (v_tab[2] - v_tab[1]) / 2000.0)


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, key",
    [
        (lambda: SteadyWind.create([1.0, 2.0]), "v_NED"),
        (lambda: LinearShearWind.create([1.0, 2.0, 3.0], [1.0], 0.0), "dv_dh_NED"),
        (lambda: ProfileWind.create([0.0, 1.0, 1.0], np.zeros((3, 3))), "h_m"),
        (lambda: ProfileWind.create([0.0], np.zeros((1, 3))), "h_m"),
        (lambda: ProfileWind.create([0.0, 1.0], np.zeros((3, 3))), "v_NED"),
    ],
)
def test_bad_input_raises_with_key_name(make, key):
    with pytest.raises(ValueError, match=key):
        make()


def test_not_a_wind_model_is_named_with_the_accepted_models():
    # the string-switched Wind(model=...) is gone: a wrong object is caught at the edge
    with pytest.raises(TypeError, match="NoWind, SteadyWind, LinearShearWind, ProfileWind"):
        wind_NED("shear", 0.0)
