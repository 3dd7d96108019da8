"""Tests for sixdof_jax.env.frames: the CFD frame chain (paper eqs 11–24, 28); loads: test_loads.py.

References: closed forms written out here (eq 13 for R_PV0, eq 14 for R_VE, eq 5 for R_VB, the
180° turns), the paper's route through V (geodetic latitude and longitude of the current
position from pymap3d, relative Euler angles), pymap3d for the geodetic/NED pieces, states built
by hand along known motions (no integrator), automatic derivatives in t checked against the
pose's own rates, and central differences for the gradients.

Each planet's random batch (with the edge cases appended: γ = ±89.9°, ±90°, zero airspeed with
and without wind, the poles, t0 ≠ 0) runs through one jit(vmap(...)) bundle: three planets,
two compilations (the sphere and WGS-84 share a tree structure).
"""

from functools import partial

import numpy as np
import pymap3d
import pytest

import sixdof_jax  # noqa: F401  (enables x64)
import jax
import jax.numpy as jnp

from tests.helpers import paper_eq5

from sixdof_jax.env import frames as fr
from sixdof_jax.env.planet import R_EI, R_VE, Planet
from sixdof_jax.core.rotations import dcm_to_euler321, euler321_to_dcm, quat_exp, quat_mul, quat_to_dcm
from sixdof_jax.core.state import State, R_IB
from sixdof_jax.env.kinematics import euler_rel, initial_state, v_rel_E

OMEGA_E = 7.292115e-5
PLANETS = {
    "flat": Planet.flat(),
    # round and rotating; gravity="J2" with J2 = 0 only so that it shares WGS-84's tree structure
    "sphere": Planet(a_m=6.0e6, f=0.0, mu_m3_s2=3.6e14, J2=0.0, omega_rad_s=OMEGA_E, gravity="J2"),
    "wgs84": Planet.wgs84(),
}

# Tolerances (measured values in the comments; margins about 3x-10x).
ROT = 1e-14  # rotation matrices: orthonormality, chains, closed forms (measured 1.3e-15)
# CG position in O: the chain subtracts ECEF positions of |r| ~ 6.4e6 m rotated by R_EI, so the
# round-off floor is a few eps·|r_E| ≈ 1e-9 m on a round planet (measured 2e-9 m); on the flat
# Earth positions reach 1e5 m (measured 1.4e-10 m)
POS = {"flat": 1e-9, "sphere": 2e-8, "wgs84": 2e-8}
# velocities: v_I carries ω_e × r ≈ 465 m/s and speeds reach 3 km/s (measured 3.5e-12 m/s)
VEL = 1e-10
RATE = 2e-14  # rad/s, body rates of a few rad/s (measured 5e-15)
ANGLE = 1e-12  # rad: recovered Ψ, γ (measured 3.4e-13, at γ = ±89.9° where Ψ is ill-conditioned)
PM_ANGLE = 1e-11  # rad: lat0/lon0 against pymap3d's ecef2geodetic (its own spread is 2e-13)
# gradients against Richardson-extrapolated central differences: the loss carries ~3e-10 of
# position round-off, so the difference quotient is good to ~3e-7 (measured 2.5e-7)
FD_REL = 1e-6

S_FAR = fr.VERTICAL_TOL  # below this relative horizontal airspeed, Ψ falls back to 0


# -- cases ---------------------------------------------------------------------------------
ALPHA = 0.1  # angle of attack of the last row [rad]


def make_params(kind, n, seed):
    rng = np.random.default_rng(seed)
    p = {
        "lat": rng.uniform(-1.4, 1.4, n),
        "lon": rng.uniform(-np.pi, np.pi, n),
        "alt": rng.uniform(-500.0, 1e5, n),
        "Psi": rng.uniform(-np.pi, np.pi, n),
        "gamma": rng.uniform(-1.5, 1.5, n),
        "s": rng.uniform(50.0, 3000.0, n),
        "euler": np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.4, 1.4, n), rng.uniform(-np.pi, np.pi, n)], 1),
        "omega_rel": rng.normal(size=(n, 3)) * 3.0,  # body rate relative to E, B axes [rad/s]
        "wind": rng.normal(size=(n, 3)) * 10.0 * (rng.uniform(size=(n, 1)) < 0.5),
        "dv": rng.normal(size=(n, 3)) * 20.0 * (rng.uniform(size=(n, 1)) < 0.7),  # extra velocity, V0 axes
        "acc": rng.normal(size=(n, 3)) * 50.0,  # for the curved motion, V0 axes
        "t0": rng.uniform(0.0, 5000.0, n) * (rng.uniform(size=n) < 0.7),
        "dt": rng.uniform(0.0, 2.0, n),
        "north": rng.uniform(-1e4, 1e4, n),
        "east": rng.uniform(-1e4, 1e4, n),
        "r_cg_F": np.stack([rng.uniform(0.01, 2.0, n), rng.normal(size=n) * 1e-3, rng.normal(size=n) * 1e-3], 1),
        "r_cg0_O": rng.normal(size=(n, 3)),
        "L_grid": rng.uniform(0.5, 20.0, n),
        "L_ref": rng.uniform(0.01, 5.0, n),
        "a_ref": rng.uniform(280.0, 350.0, n),
    }
    deg = np.radians
    specials = [
        dict(gamma=deg(89.9)), dict(gamma=deg(-89.9)), dict(gamma=np.pi / 2), dict(gamma=-np.pi / 2),
        dict(s=0.0, wind=np.zeros(3)), dict(s=0.0, wind=np.array([5.0, -3.0, 1.0])),
        dict(gamma=np.pi / 2, wind=np.array([5.0, -3.0, 1.0])),
    ]
    if kind != "flat":
        specials += [dict(lat=np.pi / 2, t0=0.0), dict(lat=-np.pi / 2, t0=0.0, gamma=deg(-30.0))]
    for i, sp in enumerate(specials):
        for k, v in sp.items():
            p[k][i] = v
    # the last two rows: body x along the initial air velocity, then pitched up by ALPHA from it
    for i, a in ((-2, 0.0), (-1, ALPHA)):
        p["euler"][i] = [0.0, p["gamma"][i] + a, p["Psi"][i]]
        p["wind"][i] = 0.0
    if kind == "flat":
        p["lat"][:] = 0.0
        p["lon"][:] = 0.0
    return p


def v_air_NED(Psi, gamma, s):
    """Equation (21) written out: s [cγ cΨ, cγ sΨ, −sγ]."""
    return s * jnp.stack([jnp.cos(gamma) * jnp.cos(Psi), jnp.cos(gamma) * jnp.sin(Psi), -jnp.sin(gamma)])


def v_air_np(Psi, gamma, s):
    """Equation (21), numpy, batched: (n,) -> (n, 3)."""
    return s[:, None] * np.stack([np.cos(gamma) * np.cos(Psi), np.cos(gamma) * np.sin(Psi), -np.sin(gamma)], 1)


def skew_np(w):
    """Cross-product matrices, numpy, batched: (n, 3) -> (n, 3, 3)."""
    o = np.zeros(len(w))
    return np.stack([np.stack([o, -w[:, 2], w[:, 1]], 1), np.stack([w[:, 2], o, -w[:, 0]], 1),
                     np.stack([-w[:, 1], w[:, 0], o], 1)], 1)


def eq13(Psi, gamma):
    """R_PV0 of equation (13), written out."""
    cP, sP, cg, sg = np.cos(Psi), np.sin(Psi), np.cos(gamma), np.sin(gamma)
    return np.array([[cP * cg, cg * sP, -sg], [-sP, cP, 0.0], [cP * sg, sP * sg, cg]])


def eq14(lat, lon):
    """R_VE of equation (14), written out."""
    sp, cp, sl, cl = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-sp * cl, -sp * sl, cp], [-sl, cl, 0.0], [-cp * cl, -cp * sl, -sp]])


FLIP_Y = np.diag([-1.0, 1.0, -1.0])  # 180° about y: R_OP = R_BF


def setup(planet, p):
    """Initial state from local terms, and its frame reference."""
    x0 = initial_state(
        planet, lat=p["lat"], lon=p["lon"], alt=p["alt"], v_NED=v_air_NED(p["Psi"], p["gamma"], p["s"]) + p["wind"],
        euler=p["euler"], omega_B=p["omega_rel"], rates="relative", t0=p["t0"], north=p["north"], east=p["east"],
    )
    ref = fr.make_reference(planet, x0, p["t0"], r_cg_F=p["r_cg_F"], r_cg0_O=p["r_cg0_O"], L_grid=p["L_grid"],
                            L_ref=p["L_ref"], a_ref=p["a_ref"], wind_NED=p["wind"])
    return x0, ref


def motion(planet, p, x0):
    """x_of(dv, acc, t): the state at time t along r_E = r_0,E + R_EV0 [(v_air,0 + w + dv) τ + ½ acc τ²],
    τ = t − t0, with q_IB = q_IB,0 ⊗ exp(ω_B τ / 2) (x0's constant inertial body rate ω_B) and
    v_I = d r_I/dt by automatic differentiation. Built by hand: no integrator, no frames code.
    x_of(0, 0, t0) is x0 again, to round-off."""
    R_EV0 = R_VE(planet, p["lat"], p["lon"]).T  # from the inputs, not from the reference
    r0_E = R_EI(planet, p["t0"]) @ x0.r_I
    v_E0 = v_air_NED(p["Psi"], p["gamma"], p["s"]) + p["wind"]

    def x_of(dv, acc, t):
        def r_I_of(t):
            tau = t - p["t0"]
            return R_EI(planet, t).T @ (r0_E + R_EV0 @ ((v_E0 + dv) * tau + 0.5 * acc * tau**2))

        q = quat_mul(x0.att, quat_exp(x0.omega_B * (t - p["t0"]) / 2))
        return State(r_I=r_I_of(t), v_B=quat_to_dcm(q).T @ jax.jacfwd(r_I_of)(t), att=q, omega_B=x0.omega_B)

    return x_of


def one_case(planet, p):
    x0, ref = setup(planet, p)
    t0, t1 = p["t0"], p["t0"] + p["dt"]
    x_of, zero = motion(planet, p, x0), jnp.zeros(3)
    # four rows: the start (t0); the straight motion at the initial velocity plus dv at t1 (dv = 0
    # in some cases); the same with dv = 0 exactly; and a curved motion (acceleration acc), whose
    # time derivative is taken. One vmapped, differentiated pose for all four.
    dvs = jnp.stack([zero, p["dv"], zero, p["dv"]])
    accs = jnp.stack([zero, zero, zero, p["acc"]])
    ts = jnp.stack([t0, t1, t1, t1])
    xs_poses = lambda ts: jax.vmap(lambda dv, acc, t: (lambda x: (x, fr.cfd_pose(planet, x, t, ref)))(x_of(dv, acc, t)))(dvs, accs, ts)
    (xs, poses), (_, dposes) = jax.jvp(xs_poses, (ts,), (jnp.array([0.0, 0.0, 0.0, 1.0]),))
    row = lambda tree, i: jax.tree.map(lambda v: v[i], tree)
    x1 = row(xs, 1)
    out = {"ref": ref, "x0": x0, "x1": x1, "xt0": row(xs, 0)}
    out["pose0"], out["pose1"], out["pose_still"], out["pose_acc"] = (row(poses, i) for i in range(4))
    out["dpose_acc"] = row(dposes, 3)
    out["R_PV0"], out["R_V0E"], out["R_FI0"] = fr.R_PV0(ref.Psi, ref.gamma), fr.R_V0E(planet, ref), fr.R_FI(x0)
    out["v_rel_E0"] = v_rel_E(planet, x0.r_I, R_IB(x0) @ x0.v_B, t0)
    out["T_nd0"] = fr.grid_transform_nd(out["pose0"])
    out["r_E1"], out["R_IB1"], out["R_EI1"] = R_EI(planet, t1) @ x1.r_I, R_IB(x1), R_EI(planet, t1)
    # the paper's route through V: R_VB from the relative Euler angles (eq 5 form), V from geodesy
    out["R_VB1"] = euler321_to_dcm(*euler_rel(planet, x1, t1))
    return out


# These bundles run once per session: XLA's backend optimizations would only add compile time.
FAST_COMPILE = {"xla_backend_optimization_level": 0}


_bundle = jax.jit(lambda planet, p: jax.vmap(lambda q: one_case(planet, q))(p), compiler_options=FAST_COMPILE)
SEEDS = {"flat": 11, "sphere": 12, "wgs84": 13}
N = 24
CASES = {}


def case(kind):
    if kind not in CASES:
        p = make_params(kind, N, seed=SEEDS[kind])
        CASES[kind] = (p, jax.tree.map(np.asarray, _bundle(PLANETS[kind], p)))
    return CASES[kind]


KINDS = ["flat", "sphere", "wgs84"]


def ortho_det(R):
    return (np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max(), np.abs(np.linalg.det(R) - 1.0).max())


def rows(p):
    return [{k: v[i] for k, v in p.items()} for i in range(N)]


# -- rotations -----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_every_rotation_is_orthonormal_with_det_plus_one(kind):
    _, o = case(kind)
    for R in (o["pose0"].R_OF, o["pose1"].R_OF, o["R_PV0"], o["R_V0E"], o["R_FI0"], o["pose_acc"].R_OF):
        ortho, det = ortho_det(R)
        assert ortho < ROT and det < ROT
    ortho, det = ortho_det(np.asarray(fr.R_OP())[None])
    assert ortho == 0 and det == 0
    np.testing.assert_array_equal(fr.R_OP(), FLIP_Y)
    np.testing.assert_array_equal(fr.R_BF(), FLIP_Y)


@pytest.mark.parametrize("kind", KINDS)
def test_R_PV0_is_equation_13_and_points_P_along_the_initial_air_velocity(kind):
    p, o = case(kind)
    ref = o["ref"]
    for i in range(N):
        np.testing.assert_allclose(o["R_PV0"][i], eq13(ref.Psi[i], ref.gamma[i]), atol=ROT)
    v0 = v_air_np(p["Psi"], p["gamma"], p["s"])
    # x_P along v0 (to the vertical-flight fallback's 1e-9 rad), y_P horizontal
    Pv = np.einsum("nij,nj->ni", o["R_PV0"], v0)
    np.testing.assert_allclose(Pv[:, 0], p["s"], rtol=1e-13, atol=1e-12)
    assert np.abs(Pv[:, 1:]).max() < S_FAR * 10 * max(1.0, p["s"].max())
    np.testing.assert_allclose(o["R_PV0"][:, 1, 2], 0.0, atol=0)


@pytest.mark.parametrize("kind", KINDS)
def test_R_OF_equals_the_paper_route_through_V(kind):
    """Eq 11–12 with R_EV from pymap3d's geodetic latitude/longitude of the current CG and R_VB from
    the relative Euler angles; the module composes through I instead (R_EV R_VB = R_EI R_IB)."""
    p, o = case(kind)
    ref = o["ref"]
    if kind != "flat":
        a, f = PLANETS[kind].a_m, PLANETS[kind].f
        lat, lon, _ = pymap3d.ecef2geodetic(*o["r_E1"].T, ell=pymap3d.Ellipsoid(a, a * (1 - f), "t", "t"), deg=False)
    for i in range(N):
        R_V0E = eq14(ref.lat0[i], ref.lon0[i]) if kind != "flat" else np.eye(3)
        R_EV = eq14(lat[i], lon[i]).T if kind != "flat" else np.eye(3)
        R_PB = eq13(ref.Psi[i], ref.gamma[i]) @ R_V0E @ R_EV @ o["R_VB1"][i]
        np.testing.assert_allclose(o["pose1"].R_OF[i], FLIP_Y @ R_PB @ FLIP_Y, atol=100 * ROT)
        # eq 16 through V: R_FI = R_FB R_BV R_VE R_EI
        R_FI = FLIP_Y @ o["R_VB1"][i].T @ R_EV.T @ o["R_EI1"][i]
        np.testing.assert_allclose(R_FI @ o["R_IB1"][i], FLIP_Y, atol=100 * ROT)


@pytest.mark.parametrize("kind", KINDS)
def test_pose_at_t0_is_what_the_initial_conditions_imply(kind):
    p, o = case(kind)
    pose = o["pose0"]
    ref = o["ref"]
    for i, q in enumerate(rows(p)):
        # R_OF = R_OP R_PV0(Ψ, γ) R_V0B(φ, θ, ψ) R_BF: V = V0 at t0, R_V0B from the initial Euler
        # angles; Ψ, γ as given, or where they are undefined (vertical, zero airspeed) the fallback
        Psi, gamma = (q["Psi"], q["gamma"]) if abs(np.cos(q["gamma"])) > 1e-12 and q["s"] > 0 else (ref.Psi[i], ref.gamma[i])
        expected = FLIP_Y @ eq13(Psi, gamma) @ paper_eq5(*q["euler"]) @ FLIP_Y
        np.testing.assert_allclose(pose.R_OF[i], expected, atol=ROT)
        # ω_rel,F = R_FB ω_rel,B: the initial rates relative to E, in grid axes
        np.testing.assert_allclose(pose.omega_rel_F[i], FLIP_Y @ q["omega_rel"], atol=RATE)
    # r_O = r_cg,0,O; the grid's CG lands on it; the CG does not move relative to O
    np.testing.assert_allclose(pose.r_O, p["r_cg0_O"], atol=POS[kind])
    np.testing.assert_allclose(pose.r_g_O + np.einsum("nij,nj->ni", pose.R_OF, p["r_cg_F"]), pose.r_O, atol=1e-15)
    np.testing.assert_allclose(pose.v_g_O, 0.0, atol=VEL)
    np.testing.assert_allclose(pose.t_nd, 0.0, atol=0)
    # the homogeneous transform maps the grid CG (grid units) onto r_O in grid units
    cg_nd = p["r_cg_F"] * (p["L_grid"] / p["L_ref"])[:, None]
    hom = np.einsum("nij,nj->ni", o["T_nd0"], np.concatenate([cg_nd, np.ones((N, 1))], 1))
    np.testing.assert_allclose(hom[:, :3], pose.r_O_nd, atol=POS[kind] * 1e3)
    np.testing.assert_array_equal(hom[:, 3], 1.0)


@pytest.mark.parametrize("kind", KINDS)
def test_zero_incidence_grid_is_unrotated_and_pitch_is_R_y(kind):
    """Body x along the initial velocity (θ = γ, ψ = Ψ, φ = 0) gives R_OF = I; an angle of attack α
    (θ = γ + α) gives R_OF = R_y(α): the grid pitched nose-up by α in O (the last two rows)."""
    _, o = case(kind)
    R_OF = o["pose0"].R_OF
    np.testing.assert_allclose(R_OF[-2], np.eye(3), atol=ROT)
    c, s = np.cos(ALPHA), np.sin(ALPHA)
    np.testing.assert_allclose(R_OF[-1], [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=ROT)


# -- motion --------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_flying_the_initial_velocity_stays_still_in_O_and_extra_velocity_moves_it(kind):
    p, o = case(kind)
    still, moved = o["pose_still"], o["pose1"]
    scale = 1.0 + p["dt"][:, None]
    vertical_slack = S_FAR * 10 * (p["s"] + 1.0)[:, None] * scale  # the Ψ fallback's ≤ 1e-9 rad
    assert np.all(np.abs(still.r_O - p["r_cg0_O"]) < POS[kind] * scale + vertical_slack)
    assert np.all(np.abs(still.v_g_O) < VEL + vertical_slack)
    # with a known extra velocity dv (in V0 axes) it moves in O by R_OP R_PV0 dv τ exactly
    R_OV0 = np.stack([FLIP_Y @ eq13(P, g) for P, g in zip(o["ref"].Psi, o["ref"].gamma)])
    d_O = np.einsum("nij,nj->ni", R_OV0, p["dv"])
    assert np.all(np.abs(moved.r_O - (p["r_cg0_O"] + d_O * p["dt"][:, None])) < POS[kind] * scale + vertical_slack)
    assert np.all(np.abs(moved.v_g_O - d_O) < VEL + vertical_slack)
    tau = (p["t0"] + p["dt"]) - p["t0"]  # as the bundle formed it
    np.testing.assert_allclose(moved.t_nd, tau * p["a_ref"] * p["L_grid"] / p["L_ref"], rtol=1e-15)


def quat_of_dcm(R):
    """q_IB from R_IB, written out for a rotation with trace > -1 (w = ½ sqrt(1 + tr R))."""
    w = 0.5 * np.sqrt(1.0 + np.trace(R))
    return np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])


def test_flat_earth_one_second_by_hand():
    """A vehicle over a flat Earth flying the initial velocity for 1 s (the state written down
    directly, no integrator) stays still in O; with 2 m/s extra north it moves by R_OV0 [2, 0, 0]."""
    planet = PLANETS["flat"]
    Psi, gamma, s = np.radians(30.0), np.radians(10.0), 600.0
    v0 = np.asarray(v_air_NED(Psi, gamma, s))
    R_IB0 = paper_eq5(0.1, gamma + 0.05, Psi)
    q = jnp.asarray(quat_of_dcm(R_IB0))
    x0 = State(r_I=jnp.array([100.0, -50.0, -2000.0]), v_B=jnp.asarray(R_IB0.T @ v0), att=q, omega_B=jnp.zeros(3))
    dv = np.array([2.0, 0.0, 0.0])
    x_still = State(r_I=x0.r_I + v0, v_B=x0.v_B, att=q, omega_B=jnp.zeros(3))
    x_moved = State(r_I=x0.r_I + v0 + dv, v_B=jnp.asarray(R_IB0.T @ (v0 + dv)), att=q, omega_B=jnp.zeros(3))

    @partial(jax.jit, compiler_options=FAST_COMPILE)
    def run(x0, x_still, x_moved):
        ref = fr.make_reference(planet, x0, 0.0, r_cg_F=[0.3, 0, 0], r_cg0_O=[1.0, 2.0, 3.0], L_grid=1.0,
                                L_ref=0.03, a_ref=340.0)
        # default r_cg0_O: the grid starts undisplaced
        ref_default = fr.make_reference(planet, x0, 0.0, r_cg_F=[0.3, 0, 0], L_grid=1.0, L_ref=0.03, a_ref=340.0)
        return (ref, fr.cfd_pose(planet, x_still, 1.0, ref), fr.cfd_pose(planet, x_moved, 1.0, ref),
                ref_default, fr.cfd_pose(planet, x0, 0.0, ref_default))

    ref, still, moved, ref_default, pose_default = run(x0, x_still, x_moved)
    np.testing.assert_allclose(pose_default.r_g_O, 0.0, atol=1e-15)
    np.testing.assert_allclose(ref_default.r_cg0_O, np.asarray(pose_default.R_OF) @ [0.3, 0, 0], atol=1e-15)
    np.testing.assert_allclose([ref.Psi, ref.gamma, ref.s0], [Psi, gamma, s], rtol=1e-14)
    np.testing.assert_allclose(still.r_O, [1.0, 2.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(still.v_g_O, 0.0, atol=1e-12)
    R_OV0 = FLIP_Y @ eq13(Psi, gamma)
    np.testing.assert_allclose(moved.r_O, np.array([1.0, 2.0, 3.0]) + R_OV0 @ dv, atol=1e-12)
    np.testing.assert_allclose(moved.v_g_O, R_OV0 @ dv, atol=1e-12)
    np.testing.assert_allclose(moved.v_g_O_nd, R_OV0 @ dv / 340.0, atol=1e-14)
    np.testing.assert_allclose(moved.t_nd, 340.0 / 0.03, rtol=1e-15)


@pytest.mark.parametrize("kind", KINDS)
def test_pose_rates_are_the_time_derivatives_of_the_pose(kind):
    """Along a curved motion: d r_O/dt = v_g,O; R_OFᵀ dR_OF/dt = skew(ω_rel,F);
    d r_g,O/dt = v_g,O − R_OF (ω_rel,F × r_cg,F); and the same in nondimensional time."""
    p, o = case(kind)
    pose, d = o["pose_acc"], o["dpose_acc"]
    assert np.all(np.abs(d.r_O - pose.v_g_O) < VEL + 1e-13 * np.abs(pose.v_g_O))
    Om = np.einsum("nji,njk->nik", pose.R_OF, d.R_OF)
    skews = skew_np(pose.omega_rel_F)
    assert np.all(np.abs(Om - skews) < ROT * (1 + np.abs(pose.omega_rel_F).max()))
    rot_term = np.einsum("nij,nj->ni", pose.R_OF, np.cross(pose.omega_rel_F, p["r_cg_F"]))
    assert np.all(np.abs(d.r_g_O - (pose.v_g_O - rot_term)) < VEL + 1e-13 * np.abs(pose.v_g_O))
    # nondimensional: d r*/d t* = v*, and ω* is the rate per unit t*
    dtnd = d.t_nd[:, None]
    np.testing.assert_allclose(dtnd[:, 0], p["a_ref"] * p["L_grid"] / p["L_ref"], rtol=1e-15)
    assert np.all(np.abs(d.r_O_nd / dtnd - pose.v_g_O_nd) < (VEL + 1e-13 * np.abs(pose.v_g_O)) / p["a_ref"][:, None])
    Om_nd = np.einsum("nji,njk->nik", pose.R_OF, d.R_OF / dtnd[..., None])
    skews_nd = skew_np(pose.omega_rel_F_nd)
    assert np.all(np.abs(Om_nd - skews_nd) < ROT * (1 + np.abs(pose.omega_rel_F_nd).max()))


@pytest.mark.parametrize("kind", KINDS)
def test_the_chain_inverts_back_to_the_state(kind):
    """Invert eqs 11–24 by hand (written here) and recover r_I, v_I, R_IB, ω_B."""
    p, o = case(kind)
    ref, pose, x1 = o["ref"], o["pose1"], o["x1"]
    planet = PLANETS[kind]
    w = np.array([0.0, 0.0, planet.omega_rad_s])
    for i in range(N):
        t = p["t0"][i] + p["dt"][i]
        R_EI_ = eq18(planet, t)
        R_V0E = eq14(ref.lat0[i], ref.lon0[i]) if kind != "flat" else np.eye(3)
        R_OV0 = FLIP_Y @ eq13(ref.Psi[i], ref.gamma[i])
        v_OE = ref.s0[i] * eq13(ref.Psi[i], ref.gamma[i])[0] + ref.wind_V0[i]
        R_IB_ = R_EI_.T @ R_V0E.T @ R_OV0.T @ pose.R_OF[i] @ FLIP_Y
        r_E = ref.r0_E[i] + R_V0E.T @ (R_OV0.T @ (pose.r_O[i] - ref.r_cg0_O[i]) + v_OE * p["dt"][i])
        v_E = R_V0E.T @ (R_OV0.T @ pose.v_g_O[i] + v_OE)
        v_I = R_EI_.T @ (v_E + np.cross(w, r_E))
        omega_B = FLIP_Y @ pose.omega_rel_F[i] + R_IB_.T @ w
        R_IB_x = o["R_IB1"][i]
        np.testing.assert_allclose(R_IB_, R_IB_x, atol=ROT)
        np.testing.assert_allclose(R_EI_.T @ r_E, x1.r_I[i], atol=POS[kind], rtol=1e-14)
        np.testing.assert_allclose(v_I, R_IB_x @ x1.v_B[i], atol=VEL)
        np.testing.assert_allclose(omega_B, x1.omega_B[i], atol=RATE)
        # and the nondimensional outputs are the dimensional ones scaled
        k = ref.L_grid[i] / ref.L_ref[i]
        np.testing.assert_allclose(pose.r_g_O_nd[i], pose.r_g_O[i] * k, rtol=1e-15)
        np.testing.assert_allclose(pose.v_g_O_nd[i], pose.v_g_O[i] / ref.a_ref[i], rtol=1e-15)
        np.testing.assert_allclose(pose.omega_rel_F_nd[i], pose.omega_rel_F[i] / (k * ref.a_ref[i]), rtol=1e-15)


def eq18(planet, t):
    if planet.is_flat:
        return np.eye(3)
    c, s = np.cos(planet.omega_rad_s * t), np.sin(planet.omega_rad_s * t)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


# -- reference -----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_reference_recovers_psi_gamma_s0_and_the_singular_fallbacks(kind):
    p, o = case(kind)
    ref = o["ref"]
    for name in ("Psi", "gamma", "s0", "lat0", "lon0"):
        assert np.all(np.isfinite(getattr(ref, name)))
    np.testing.assert_allclose(ref.s0, p["s"], rtol=1e-13, atol=S_FAR)
    still = p["s"] == 0.0
    vertical = ~still & (np.abs(np.abs(p["gamma"]) - np.pi / 2) < 1e-12)
    pole = np.zeros(N, bool) if kind == "flat" else np.abs(p["lat"]) == np.pi / 2
    regular = ~still & ~vertical
    np.testing.assert_allclose(ref.gamma[regular], p["gamma"][regular], atol=ANGLE)
    dPsi = np.angle(np.exp(1j * (ref.Psi - p["Psi"])))
    # at the poles, "north" depends on the longitude, which the position defines only to
    # round-off / (distance from the axis)
    assert np.all(np.abs(dPsi[regular & ~pole]) < ANGLE)
    assert np.all(np.abs(dPsi[regular & pole]) < 1e-6)
    # fallbacks: vertical flight → Ψ = 0 and γ = ±90°; zero airspeed → Ψ = γ = 0
    np.testing.assert_array_equal(ref.Psi[vertical | still], 0.0)
    np.testing.assert_allclose(ref.gamma[vertical], p["gamma"][vertical], atol=1e-7)
    np.testing.assert_array_equal(ref.gamma[still], 0.0)


@pytest.mark.parametrize("kind", ["sphere", "wgs84"])
def test_geodetic_and_ned_pieces_agree_with_pymap3d(kind):
    p, o = case(kind)
    ref = o["ref"]
    a, f = PLANETS[kind].a_m, PLANETS[kind].f
    ell = pymap3d.Ellipsoid(a, a * (1 - f), "test", "test")
    r0 = np.stack(pymap3d.geodetic2ecef(p["lat"], p["lon"], p["alt"], ell=ell, deg=False), 1)
    np.testing.assert_allclose(ref.r0_E, r0, rtol=0, atol=POS[kind])
    lat0, lon0, _ = pymap3d.ecef2geodetic(*ref.r0_E.T, ell=ell, deg=False)
    np.testing.assert_allclose(ref.lat0, lat0, atol=PM_ANGLE)
    off_pole = np.abs(p["lat"]) < np.pi / 2
    np.testing.assert_allclose(ref.lon0[off_pole], lon0[off_pole], atol=PM_ANGLE)
    # displacement and velocity in V0 (NED) against pymap3d's ecef2ned / ecef2nedv
    R_V0E = o["R_V0E"]
    ned = np.stack(pymap3d.ecef2ned(*o["r_E1"].T, ref.lat0, ref.lon0, p["alt"], ell=ell, deg=False), 1)
    ours = np.einsum("nij,nj->ni", R_V0E, o["r_E1"] - ref.r0_E)
    np.testing.assert_allclose(ours, ned, atol=2 * POS[kind])
    v_air = np.stack(pymap3d.ecef2nedv(*o["v_rel_E0"].T, ref.lat0, ref.lon0, deg=False), 1) - p["wind"]
    v_in = v_air_np(p["Psi"], p["gamma"], p["s"])
    pole = np.abs(p["lat"]) == np.pi / 2  # NED "north" there depends on the recovered longitude
    np.testing.assert_allclose(v_air[~pole], v_in[~pole], atol=VEL)
    np.testing.assert_allclose(np.linalg.norm(v_air, axis=1), ref.s0, atol=VEL)
    # V0 is the NED frame at (Φ0, λ0): eq 14
    for i in range(N):
        np.testing.assert_allclose(R_V0E[i], eq14(ref.lat0[i], ref.lon0[i]), atol=ROT)


# -- gradients, jit, vmap ------------------------------------------------------------------
def _grad_loss(planet, x0, x1, t1, c):
    """A scalar of everything make_reference and cfd_pose produce (x0 → reference, x1 → pose).
    Dimensional outputs (the nondimensional ones are the same times constants): their round-off is
    ~1e-9 m, which a central difference with h = 1e-3 can resolve."""
    ref = fr.make_reference(planet, x0, c["t0"], r_cg_F=c["r_cg_F"], L_grid=c["L_grid"], L_ref=c["L_ref"],
                            a_ref=c["a_ref"], wind_NED=c["wind"])
    pose = fr.cfd_pose(planet, x1, t1, ref)
    w = jnp.arange(1.0, 10.0).reshape(3, 3) / 9
    return (jnp.sum(pose.R_OF * w) + pose.r_g_O @ jnp.array([0.3, -0.2, 0.1]) + pose.v_g_O @ jnp.ones(3) / 10
            + pose.omega_rel_F @ jnp.array([1.0, 2.0, -1.0]) + ref.Psi + ref.gamma + ref.s0 / 100)


def test_gradients_are_finite_and_match_central_differences():
    """jax.grad through make_reference and cfd_pose on WGS-84, over the batch with its singular
    rows (γ = ±90°, zero airspeed, the poles): finite everywhere, and equal to central
    differences (same compiled function, shifted inputs) on the regular rows."""
    planet = PLANETS["wgs84"]
    p, o = case("wgs84")
    rest = (p["t0"] + p["dt"], {k: p[k] for k in ("t0", "r_cg_F", "L_grid", "L_ref", "a_ref", "wind")})
    f = lambda x0, x1, t1, c: _grad_loss(planet, x0, x1, t1, c)
    vg = jax.jit(jax.vmap(jax.value_and_grad(f, argnums=(0, 1))), compiler_options=FAST_COMPILE)
    _, grads = vg(o["x0"], o["x1"], *rest)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in jax.tree.leaves(grads))
    # a fixed random direction, scaled per leaf: metres, m/s, quaternion units, rad/s
    rng = np.random.default_rng(5)
    scale = {"r_I": 1.0, "v_B": 1e-2, "att": 1e-3, "omega_B": 1e-3}
    d = tuple(State(**{k: rng.normal(size=np.shape(getattr(x, k))) * v for k, v in scale.items()})
              for x in (o["x0"], o["x1"]))
    ad = sum(np.sum(np.asarray(g) * v, axis=1) for g, v in zip(jax.tree.leaves(grads), jax.tree.leaves(d)))
    value = lambda step: np.asarray(vg(*jax.tree.map(lambda a, b: a + step * b, (o["x0"], o["x1"]), d), *rest)[0])
    central = lambda h: (value(h) - value(-h)) / (2 * h)
    h = 2e-3
    fd = (4 * central(h / 2) - central(h)) / 3  # Richardson: the h² error cancels
    regular = (p["s"] > 0) & (np.abs(np.abs(p["gamma"]) - np.pi / 2) > 1e-3) & (np.abs(p["lat"]) < np.pi / 2)
    np.testing.assert_allclose(ad[regular], fd[regular], rtol=FD_REL, atol=FD_REL)


def test_jit_and_vmap_agree_with_single_calls_and_euler_attitude():
    """The vmapped bundle equals one-at-a-time jitted calls; the same attitude given as inertial
    3-2-1 Euler angles (the paper's eq-4 state) gives the same pose."""
    planet = PLANETS["wgs84"]
    p, o = case("wgs84")
    t1 = p["t0"] + p["dt"]

    @partial(jax.jit, compiler_options=FAST_COMPILE)
    def single(x, t, ref):
        x_euler = State(r_I=x.r_I, v_B=x.v_B, att=dcm_to_euler321(R_IB(x)), omega_B=x.omega_B)
        return fr.cfd_pose(planet, x, t, ref), fr.cfd_pose(planet, x_euler, t, ref)

    row = lambda tree, i: jax.tree.map(lambda v: v[i], tree)
    for i in (0, 5, N - 1):
        one, one_euler = single(row(o["x1"], i), t1[i], row(o["ref"], i))
        for a, b, c in zip(one, row(o["pose1"], i), one_euler):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=POS["wgs84"])
            np.testing.assert_allclose(c, a, rtol=1e-13, atol=POS["wgs84"])


def test_make_reference_rejects_bad_input():
    planet = PLANETS["flat"]
    x0 = State(r_I=jnp.zeros(3), v_B=jnp.array([100.0, 0, 0]), att=jnp.array([1.0, 0, 0, 0]), omega_B=jnp.zeros(3))
    good = dict(r_cg_F=[0.1, 0, 0], L_grid=1.0, L_ref=0.1, a_ref=340.0)
    for bad, match in (
        (dict(r_cg_F=[0.1, 0]), "r_cg_F"),
        (dict(r_cg0_O=np.zeros(4)), "r_cg0_O"),
        (dict(wind_NED=[1.0]), "wind_NED"),
        (dict(L_grid=0.0), "L_grid"),
        (dict(L_ref=-1.0), "L_ref"),
        (dict(a_ref=np.ones(2)), "a_ref"),
    ):
        with pytest.raises(ValueError, match=match):
            fr.make_reference(planet, x0, 0.0, **{**good, **bad})
