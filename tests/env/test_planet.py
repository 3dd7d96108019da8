"""Tests for sixdof_jax.env.planet: geodesy against pymap3d, R_EI (eq 18), R_VE (eq 14), gravity.

References: pymap3d (an independent geodesy library) for geodetic ↔ ECEF and the NED rotation;
closed forms written out here for R_EI, spherical geodesy, the radii of curvature and gravity
at the equator and pole; gravity as minus the gradient of the potential
``U = −μ/r [1 − J2 (a/r)² P2(sin φc)]`` written out here. Batches go through a few jitted,
vmapped kernels.
"""

import itertools
from functools import partial

import numpy as np
import pymap3d
import pytest

import sixdof_jax  # noqa: F401  (enables x64)
import jax
import jax.numpy as jnp

from sixdof_jax.env.planet import G0, R_EI, R_VE, Planet, ecef_to_geodetic, geodetic_to_ecef, gravity_I, omega_IE_I

WGS84 = Planet.wgs84()
# Each kernel here is compiled once: XLA's backend optimizations would only add compile time.
jit = partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})
RNG = np.random.default_rng(7)

# Tolerances. Positions of 6.4e6 m … 4.2e7 m carry double round-off of about eps·|r| ≈ 1e-9 … 1e-8 m.
POS_REL = 1e-15  # relative position agreement of two closed forms (measured 4e-16)
ROUNDOFF = 4e-15  # rotation matrices, unit vectors
LAT_RT = 1e-14  # rad: our ECEF → geodetic round trip (Bowring, 3 passes); measured 2e-16 … 3e-15
H_RT = 2e-8  # m: same, height (measured 1e-8 m at 4.2e7 m, 1e-9 m near the surface)
# pymap3d's ecef2geodetic (You 2000, non-iterative) against the exact input, up to 100 km:
# measured 2.1e-13 rad and 1.9e-9 m; we allow about 5x its spread
PM_LAT = 1e-12  # rad
PM_H = 1e-8  # m
GRAV_REL = 1e-12  # against the gradient of the written-out potential

LATS_DEG = np.array([-90.0, -89.999, -60.0, -30.0, -1e-7, 0.0, 30.0, 45.0, 60.0, 89.999, 90.0])
LONS_DEG = np.array([-180.0, -90.0, 0.0, 45.0, 135.0, 179.9])
ALTS_M = np.array([-1000.0, 0.0, 1000.0, 1e4, 1e5, 3.6e7])  # the last: geostationary, far out
GRID = np.array(list(itertools.product(LATS_DEG, LONS_DEG, ALTS_M)))  # (N, 3): deg, deg, m

to_ecef = jit(jax.vmap(lambda g: geodetic_to_ecef(WGS84, jnp.radians(g[0]), jnp.radians(g[1]), g[2])))
to_geo = jit(jax.vmap(lambda r: jnp.stack(ecef_to_geodetic(WGS84, r))))
ned_rot = jit(jax.vmap(lambda g: R_VE(WGS84, jnp.radians(g[0]), jnp.radians(g[1]))))


@pytest.fixture(scope="module")
def ecef():
    return np.asarray(to_ecef(GRID))


# -- geodetic ↔ ECEF -----------------------------------------------------------------------
def test_geodetic_to_ecef_matches_pymap3d(ecef):
    ref = np.stack(pymap3d.geodetic2ecef(GRID[:, 0], GRID[:, 1], GRID[:, 2]), axis=1)
    err = np.abs(ecef - ref).max(axis=1) / np.linalg.norm(ref, axis=1)
    assert err.max() < POS_REL


def test_ecef_to_geodetic_round_trip_and_pymap3d(ecef):
    geo = np.asarray(to_geo(ecef))
    lat, lon, h = geo.T
    lat_in, lon_in, h_in = np.radians(GRID[:, 0]), np.radians(GRID[:, 1]), GRID[:, 2]
    assert np.abs(lat - lat_in).max() < LAT_RT
    assert np.abs(h - h_in).max() < H_RT
    # longitude modulo 2π; at the poles it carries no position (any finite value will do)
    off_pole = np.abs(GRID[:, 0]) < 90.0
    dlon = np.angle(np.exp(1j * (lon - lon_in)))[off_pole]
    assert np.abs(dlon).max() < LAT_RT / np.cos(np.radians(89.999))
    assert np.all(np.isfinite(lon))
    # independent forward map of our answer lands on the input, far-out point included
    back = np.stack(pymap3d.geodetic2ecef(lat, lon, h, deg=False), axis=1)
    assert (np.abs(back - ecef).max(axis=1) / np.linalg.norm(ecef, axis=1)).max() < 2 * POS_REL
    # pymap3d's own inverse (You 2000, one correction step) is approximate far out
    # (1.9e-6 rad at 3.6e7 m): compare up to 100 km, where it is exact to its round-off
    near = GRID[:, 2] <= 1e5
    pm_lat, _, pm_h = pymap3d.ecef2geodetic(*ecef[near].T, deg=False)
    assert np.abs(lat[near] - pm_lat).max() < PM_LAT
    assert np.abs(h[near] - pm_h).max() < PM_H


def test_sphere_geodesy_is_spherical():
    sphere = Planet.sphere(R_m=6.0e6)
    r = RNG.normal(size=(64, 3)) * 7e6
    r[0] = [0.0, 0.0, 6.5e6]  # pole

    @jit
    def run(r):
        geo = jax.vmap(lambda r: jnp.stack(ecef_to_geodetic(sphere, r)))(r)
        return geo, jax.vmap(lambda g: geodetic_to_ecef(sphere, g[0], g[1], g[2]))(geo)

    geo, back = map(np.asarray, run(r))
    rn = np.linalg.norm(r, axis=1)
    np.testing.assert_allclose(geo[:, 0], np.arcsin(r[:, 2] / rn), atol=LAT_RT)
    np.testing.assert_allclose(geo[:, 2], rn - 6.0e6, atol=H_RT)
    np.testing.assert_allclose(back, r, atol=POS_REL * 3e7)


# -- NED (eq 14) ---------------------------------------------------------------------------
def test_R_VE_is_orthonormal_and_matches_pymap3d_ned(ecef):
    R = np.asarray(ned_rot(GRID))
    assert np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() < ROUNDOFF
    assert np.abs(np.linalg.det(R) - 1.0).max() < ROUNDOFF
    # a point 1 km away in a random direction: NED coordinates from R_VE (r − r0) vs pymap3d
    d = RNG.normal(size=(len(GRID), 3)) * 1e3
    target = ecef + d
    ours = np.einsum("nij,nj->ni", R, d)
    ref = np.stack(pymap3d.ecef2ned(*target.T, GRID[:, 0], GRID[:, 1], GRID[:, 2]), axis=1)
    # pymap3d subtracts its own r0 (same closed form): the difference carries eps·|r0|
    assert np.abs(ours - ref).max() < 2 * POS_REL * np.abs(ecef).max()
    refv = np.stack(pymap3d.ecef2nedv(*d.T, GRID[:, 0], GRID[:, 1]), axis=1)
    assert np.abs(ours - refv).max() < ROUNDOFF * 1e3
    back = np.stack(pymap3d.ned2ecef(*ours.T, GRID[:, 0], GRID[:, 1], GRID[:, 2]), axis=1)
    assert np.abs(back - target).max() < 2 * POS_REL * np.abs(ecef).max()


def test_R_VE_axes_are_the_geodetic_north_east_down():
    # columns of R_EV = R_VEᵀ are north, east, down: ∂r/∂Φ/|·|, ∂r/∂λ/|·|, −∂r/∂h, and
    # |∂r/∂Φ| = M + h, |∂r/∂λ| = (N + h) cos Φ (meridian and prime-vertical radii, closed form)
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    g = np.array([[0.3, -2.0, 500.0], [-1.2, 0.4, 9e4], [1.5, 3.0, -800.0]])

    @jit
    def run(g):
        J = jax.vmap(jax.jacfwd(lambda v: geodetic_to_ecef(WGS84, v[0], v[1], v[2])))(g)
        return J, jax.vmap(lambda v: R_VE(WGS84, v[0], v[1]))(g)

    J, R = map(np.asarray, run(g))
    for (lat, _, h), Jn, Rn in zip(g, J, R):
        w = 1 - e2 * np.sin(lat) ** 2
        M, Nr = a * (1 - e2) / w**1.5, a / np.sqrt(w)
        np.testing.assert_allclose(Jn[:, 0], (M + h) * Rn[0], rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(Jn[:, 1], (Nr + h) * np.cos(lat) * Rn[1], rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(Jn[:, 2], -Rn[2], atol=ROUNDOFF)


def test_ecef_to_geodetic_gradients_closed_form_and_finite_at_the_poles():
    a, f = 6378137.0, 1 / 298.257223563
    e2, b = f * (2 - f), a * (1 - f)
    poles = np.array([[0.0, 0.0, b], [0.0, 0.0, -b], [0.0, 0.0, b + 1e5], [1e-6, 0.0, b], [0.0, -1e-9, -b - 10.0]])
    generic = np.array(pymap3d.geodetic2ecef([35.0, -70.0], [20.0, 100.0], [1e3, 5e4])).T
    geo_generic = np.radians([[35.0, 20.0], [-70.0, 100.0]])

    @jit
    def run(r):
        f = lambda r: jnp.stack(ecef_to_geodetic(WGS84, r))
        return jax.vmap(f)(r), jax.vmap(jax.jacfwd(f))(r), jax.vmap(lambda g: R_VE(WGS84, g[0], g[1]))(geo_generic)

    geo, J, R_generic = map(np.asarray, run(np.concatenate([poles, generic])))
    assert np.all(np.isfinite(J)) and np.all(np.isfinite(geo))
    np.testing.assert_allclose(geo[:2], [[np.pi / 2, 0.0, 0.0], [-np.pi / 2, 0.0, 0.0]], atol=1e-9)
    # away from the poles: ∇h = up, ∇Φ = north / (M + h), ∇λ = east / ((N + h) cos Φ)
    for (lat, lon), h, R, Jn in zip(geo_generic, [1e3, 5e4], R_generic, J[len(poles):]):
        w = 1 - e2 * np.sin(lat) ** 2
        M, Nr = a * (1 - e2) / w**1.5, a / np.sqrt(w)
        np.testing.assert_allclose(Jn[2], -R[2], atol=1e-12)
        np.testing.assert_allclose(Jn[0], R[0] / (M + h), atol=1e-12 / a)
        np.testing.assert_allclose(Jn[1], R[1] / ((Nr + h) * np.cos(lat)), atol=1e-12 / a)
    # at the poles the height gradient is still the vertical
    np.testing.assert_allclose(J[0, 2], [0, 0, 1], atol=ROUNDOFF)
    np.testing.assert_allclose(J[1, 2], [0, 0, -1], atol=ROUNDOFF)


# -- rotation (eq 18) ----------------------------------------------------------------------
def test_R_EI_is_equation_18_and_rotates_with_the_earth():
    w = WGS84.omega_rad_s
    t = np.array([0.0, 1.0, 3600.0, 2 * np.pi / w, -5000.0])
    r_E = np.array([4e6, -3e6, 4.2e6])
    r_I_of = lambda t: R_EI(WGS84, t).T @ r_E  # a point fixed in E

    @jit
    def run():
        return jax.vmap(lambda t: R_EI(WGS84, t))(t), r_I_of(777.0), jax.jacfwd(r_I_of)(777.0), omega_IE_I(WGS84)

    R, r_I, v_I, omega = map(np.asarray, run())
    c, s = np.cos(w * t), np.sin(w * t)
    o, l = np.zeros_like(t), np.ones_like(t)
    expected = np.stack([np.stack([c, s, o], -1), np.stack([-s, c, o], -1), np.stack([o, o, l], -1)], 1)
    np.testing.assert_allclose(R, expected, atol=ROUNDOFF)
    np.testing.assert_array_equal(R[0], np.eye(3))
    np.testing.assert_allclose(R[3], np.eye(3), atol=ROUNDOFF)  # one turn
    np.testing.assert_allclose(omega, [0, 0, w])
    # ... moves in I at ω × r_I
    np.testing.assert_allclose(v_I, np.cross([0, 0, w], r_I), rtol=1e-13)


def test_flat_planet_is_a_fixed_ned_frame():
    flat = Planet.flat()
    assert flat.is_flat

    @jit
    def run():
        return (R_EI(flat, 123.0), R_VE(flat, 0.4, 1.0), geodetic_to_ecef(flat, 0.4, 1.0, 250.0),
                jnp.stack(ecef_to_geodetic(flat, jnp.array([10.0, -3.0, -250.0]))),
                gravity_I(flat, jnp.array([1.0, 2.0, -3.0])), omega_IE_I(flat))

    R_EI_, R_VE_, r_E, geo, g, omega = map(np.asarray, run())
    np.testing.assert_array_equal(R_EI_, np.eye(3))
    np.testing.assert_array_equal(R_VE_, np.eye(3))
    np.testing.assert_array_equal(r_E, [0, 0, -250.0])
    np.testing.assert_array_equal(geo, [0.0, 0.0, 250.0])
    np.testing.assert_array_equal(g, [0, 0, G0])
    np.testing.assert_array_equal(omega, [0, 0, 0])


# -- gravity -------------------------------------------------------------------------------
def potential(planet, r):
    """U = −μ/r [1 − J2 (a/r)² P2(sin φc)], P2(x) = (3x² − 1)/2, φc the geocentric latitude."""
    rn = jnp.sqrt(r @ r)
    P2 = 0.5 * (3 * (r[2] / rn) ** 2 - 1)
    return -planet.mu_m3_s2 / rn * (1 - planet.J2 * (planet.a_m / rn) ** 2 * P2)


def test_gravity_is_minus_the_gradient_of_the_potential():
    u = RNG.normal(size=(64, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:3] = [[0, 0, 1], [0, 0, -1], [1, 0, 0]]  # poles and equator
    r = u * RNG.uniform(6.3e6, 4.2e7, (64, 1))
    point = Planet.sphere(R_m=6.0e6, mu_m3_s2=3.9e14)
    assert point.gravity == "point" and point.J2 == 0.0  # so U reduces to −μ/r

    @jit
    def run(r):
        g = [jax.vmap(lambda r: gravity_I(p, r))(r) for p in (WGS84, point)]
        U = [jax.vmap(jax.grad(lambda r: potential(p, r)))(r) for p in (WGS84, point)]
        return g, U

    (g_J2, g_pt), (dU_J2, dU_pt) = jax.tree.map(np.asarray, run(r))
    for g, dU in ((g_J2, dU_J2), (g_pt, dU_pt)):
        np.testing.assert_allclose(g, -dU, rtol=GRAV_REL, atol=GRAV_REL * np.abs(dU).max())
    # the J2 part is resolved: it is ~1e-3 of g near the surface, far above GRAV_REL
    assert np.abs(g_J2 - g_pt * (WGS84.mu_m3_s2 / point.mu_m3_s2)).max() > 1e-6 * np.abs(g_J2).max()


def test_J2_gravity_at_equator_and_pole_and_pseudo_flat_g0():
    mu, a, J2 = WGS84.mu_m3_s2, WGS84.a_m, WGS84.J2
    b = a * (1 - WGS84.f)
    pf = Planet.pseudo_flat()
    assert pf.omega_rad_s == 0.0 and pf.gravity == "point"

    @jit
    def run():
        return (gravity_I(WGS84, jnp.array([a, 0.0, 0.0])), gravity_I(WGS84, jnp.array([0.0, 0.0, b])),
                gravity_I(pf, jnp.array([0.0, 1e9, 0.0])))

    g_eq, g_pole, g_pf = map(np.asarray, run())
    np.testing.assert_allclose(g_eq, [-mu / a**2 * (1 + 1.5 * J2), 0, 0], rtol=1e-14)
    np.testing.assert_allclose(g_pole, [0, 0, -mu / b**2 * (1 - 3 * J2 * (a / b) ** 2)], rtol=1e-14)
    # the familiar 9.814 m/s² (gravitation only, no centrifugal term) at the equator
    assert abs(-g_eq[0] - 9.8143) < 1e-3
    # the paper's flat-Earth stand-in: g0 at the surface of a 1e9 m sphere
    np.testing.assert_allclose(g_pf, [0, -G0, 0], rtol=1e-15)


# -- constructor ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(shape="round"), "shape"),
        (dict(gravity="Newton"), "gravity"),
        (dict(shape="flat"), "flat"),  # flat needs uniform gravity
        (dict(gravity="uniform"), "round"),  # a round planet needs point or J2
    ],
)
def test_planet_constructor_rejects_bad_choices(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Planet(**kwargs)


def test_named_planets():
    assert WGS84.shape == "ellipsoid" and WGS84.gravity == "J2"
    s = Planet.sphere(J2=1e-3)
    assert s.f == 0.0 and s.gravity == "J2"
    assert Planet.sphere().gravity == "point"


def test_a_flat_planet_refuses_a_rotation_rate_and_its_frames_stay_inertial():
    """I = E on a flat planet (R_EI is the identity), so a rotation rate is refused at the
    entry points (propagate, propagate_batch), ω_IE is zero whatever the leaf holds, and JAX
    may still rebuild a flat planet with nonzero tangents or basis vectors (jacfwd)."""
    import sixdof_jax as sj

    case = sj.load_case("roofline")
    spun = sj.replace(case.model, "planet.omega_rad_s", 7.292115e-5)
    msg = "a flat planet does not rotate: omega_rad_s must be 0"
    with pytest.raises(ValueError, match=msg):
        sj.propagate(spun, case.x0, dt=case.dt, n_steps=2)
    x2 = jax.tree.map(lambda v: jnp.stack([v, v]), case.x0)
    with pytest.raises(ValueError, match=msg):
        sj.propagate_batch(spun, x2, dt=case.dt, n_steps=2)
    flat = Planet.flat()
    basis = jax.tree.map(lambda v: jnp.ones_like(v), flat)  # as jacfwd builds its tangents
    np.testing.assert_array_equal(np.asarray(jax.jit(omega_IE_I)(basis)), np.zeros(3))
    np.testing.assert_array_equal(np.asarray(R_EI(flat, 100.0)), np.eye(3))
