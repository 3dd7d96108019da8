"""Planet models: shape, gravity, rotation, geodesy and the local vertical frame V.

A :class:`Planet` is parameters (radius, flattening, μ, J2, rotation rate) plus two static
choices: the ``shape`` (``"flat"`` or ``"ellipsoid"``; a sphere is an ellipsoid with f = 0)
and the ``gravity`` model (``"uniform"``, ``"point"`` = μ/r², ``"J2"``).

Frames (docs/design.md section 3): I is ECI, E is ECEF rotating at ω_e about z and coinciding with I
at t = 0; V is the local vertical NED frame below the vehicle.

On a flat Earth, I = E is a fixed NED frame whose origin is on the ground: x north, y east,
z down, so altitude is ``-r_z``; V has the axes of E, latitude and longitude are reported as
zero, and gravity is ``[0, 0, g0]``. The paper's flat-Earth stand-in, "a non-rotating planet of
radius 1e9 m with μ set for g0", is :meth:`Planet.pseudo_flat`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._checks import concrete_or_none, is_concrete
from sixdof_jax._pytree import pytree_dataclass, static

__all__ = [
    "Planet",
    "G0",
    "R_EI",
    "omega_IE_I",
    "check_flat_rotation",
    "gravity_I",
    "geodetic_to_ecef",
    "ecef_to_geodetic",
    "ecef_to_geodetic_sc",
    "GeodeticSC",
    "R_VE",
    "R_VE_sc",
]

G0 = 9.80665  #: standard gravity [m/s^2]
SHAPES = ("flat", "ellipsoid")
GRAVITY_MODELS = ("uniform", "point", "J2")


@pytree_dataclass
class Planet:
    """Planet parameters (array leaves) and model choices (static).

    Attributes:
        a_m: equatorial radius [m].
        f: flattening (a - b)/a; 0 for a sphere.
        mu_m3_s2: gravitational parameter GM [m^3/s^2].
        J2: second zonal harmonic (used by ``gravity="J2"``).
        omega_rad_s: rotation rate ω_e about +z [rad/s].
        g0_m_s2: uniform gravity (used by ``gravity="uniform"``) [m/s^2].
        shape: ``"flat"`` or ``"ellipsoid"``.
        gravity: ``"uniform"``, ``"point"`` or ``"J2"``.
    """

    a_m: float = 6378137.0
    f: float = 1.0 / 298.257223563
    mu_m3_s2: float = 3.986004418e14
    J2: float = 1.08262982e-3
    omega_rad_s: float = 7.292115e-5
    g0_m_s2: float = G0
    shape: str = static("ellipsoid")
    gravity: str = static("J2")

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise ValueError(f"planet shape={self.shape!r} is not one of {SHAPES}")
        if self.gravity not in GRAVITY_MODELS:
            raise ValueError(f"planet gravity={self.gravity!r} is not one of {GRAVITY_MODELS}")
        if self.shape == "flat" and self.gravity != "uniform":
            raise ValueError("a flat planet needs gravity='uniform'")
        if self.shape == "ellipsoid" and self.gravity == "uniform":
            raise ValueError("a round planet needs gravity='point' or 'J2'")

    # -- named planets -------------------------------------------------------------------
    @classmethod
    def wgs84(cls) -> "Planet":
        """WGS-84 ellipsoid, J2 gravity, rotating (the NESC check cases' constants)."""
        return cls()

    @classmethod
    def sphere(cls, R_m=6378137.0, mu_m3_s2=3.986004418e14, omega_rad_s=0.0, J2=0.0) -> "Planet":
        """Round planet of radius ``R_m``; point-mass gravity unless ``J2`` is nonzero."""
        return cls(a_m=R_m, f=0.0, mu_m3_s2=mu_m3_s2, J2=J2, omega_rad_s=omega_rad_s,
                   gravity="J2" if J2 != 0.0 else "point")

    @classmethod
    def flat(cls, g0_m_s2=G0) -> "Planet":
        """Flat Earth with uniform gravity; I = E = a fixed NED frame on the ground."""
        return cls(a_m=0.0, f=0.0, mu_m3_s2=0.0, J2=0.0, omega_rad_s=0.0, g0_m_s2=g0_m_s2,
                   shape="flat", gravity="uniform")

    @classmethod
    def pseudo_flat(cls, R_m=1.0e9, g0_m_s2=G0) -> "Planet":
        """The paper's flat-Earth stand-in: non-rotating sphere of radius R with μ = g0 R²."""
        return cls.sphere(R_m=R_m, mu_m3_s2=g0_m_s2 * R_m**2, omega_rad_s=0.0)

    @property
    def is_flat(self) -> bool:
        return self.shape == "flat"


def R_EI(planet: Planet, t):
    """Paper equation (18): ECI → ECEF rotation at time ``t`` since epoch. -> (3, 3)."""
    if planet.is_flat:
        return jnp.eye(3)
    wt = planet.omega_rad_s * t
    c, s = jnp.cos(wt), jnp.sin(wt)
    o, l = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.array([[c, s, o], [-s, c, o], [o, o, l]])


def check_flat_rotation(planet: Planet) -> None:
    """Raise if a flat planet holds a nonzero rotation rate (concrete values only).

    I = E on a flat planet (``R_EI`` is the identity, ``omega_IE_I`` zero), so the leaf is not
    used there; a nonzero value is a mistake, refused at the entry points rather than
    ignored. Not in ``Planet.__post_init__``: JAX rebuilds pytrees with tangents, basis
    vectors and axis specs as leaves (``jax.jacfwd`` over a model), and those must pass.
    """
    if not planet.is_flat:
        return
    w = planet.omega_rad_s
    w = None if w is None or not is_concrete(w) else concrete_or_none(w)
    if w is not None and np.any(w != 0.0):
        raise ValueError(f"a flat planet does not rotate: omega_rad_s must be 0, got {w}; "
                         f"use Planet.sphere(...) or Planet.wgs84() for a rotating planet")


def omega_IE_I(planet: Planet):
    """Angular velocity of E relative to I, in I (= E) axes: ``[0, 0, ω_e]``. -> (3,)."""
    if planet.is_flat:  # I = E (R_EI is the identity), whatever the leaf holds
        return jnp.zeros(3)
    w = jnp.asarray(planet.omega_rad_s, dtype=float)
    return jnp.stack([jnp.zeros_like(w), jnp.zeros_like(w), w])


def gravity_I(planet: Planet, r_I):
    """Gravitational acceleration in I at ``r_I`` [m/s^2]. (3,) -> (3,).

    * ``uniform``: ``[0, 0, g0]`` (flat Earth, z down).
    * ``point``: ``-μ r / |r|^3``.
    * ``J2``: point mass plus the J2 zonal term (e.g. Vallado, *Fundamentals of
      Astrodynamics*, eq. 8-30); axisymmetric about z, so the same in I and E.
    """
    if planet.gravity == "uniform":
        return jnp.array([0.0, 0.0, 1.0]) * planet.g0_m_s2
    # written out: under vmap a dot over a 3-vector is a reduction loop of its own; and one
    # division and one square root, multiplied in (this runs at every RK4 stage)
    r2 = r_I[0] * r_I[0] + r_I[1] * r_I[1] + r_I[2] * r_I[2]
    inv_r2 = 1.0 / r2
    inv_r3 = inv_r2 * jnp.sqrt(inv_r2)  # 1 / r^3
    g = (-planet.mu_m3_s2 * inv_r3) * r_I
    if planet.gravity == "J2":
        x, y, z = r_I[0], r_I[1], r_I[2]
        k = 1.5 * planet.J2 * planet.mu_m3_s2 * planet.a_m**2 * (inv_r2 * inv_r3)
        zr2 = 5.0 * z * z * inv_r2
        g = g - k * jnp.array([x * (1.0 - zr2), y * (1.0 - zr2), z * (3.0 - zr2)])
    return g


def geodetic_to_ecef(planet: Planet, lat, lon, h):
    """ECEF position from geodetic latitude Φ, longitude λ [rad] and height h [m]. -> (3,).

    ``N = a / sqrt(1 - e² sin²Φ)``; ``r_E = [(N+h) cosΦ cosλ, (N+h) cosΦ sinλ, (N(1-e²)+h) sinΦ]``.
    On a flat Earth, ``[0, 0, -h]`` (latitude and longitude carry no position there).
    """
    if planet.is_flat:
        return jnp.stack([jnp.zeros_like(h), jnp.zeros_like(h), -h])
    e2 = planet.f * (2.0 - planet.f)
    sl, cl = jnp.sin(lat), jnp.cos(lat)
    N = planet.a_m / jnp.sqrt(1.0 - e2 * sl * sl)
    return jnp.stack(
        [(N + h) * cl * jnp.cos(lon), (N + h) * cl * jnp.sin(lon), (N * (1.0 - e2) + h) * sl]
    )


class GeodeticSC(NamedTuple):
    """Geodetic position as sines and cosines (what the frames need, without inverse trig)."""

    sin_lat: jax.Array
    cos_lat: jax.Array
    sin_lon: jax.Array
    cos_lon: jax.Array
    h: jax.Array  #: height above the ellipsoid [m]


def _unit2(c, s):
    """``(c/ρ, s/ρ, ρ)`` with ``ρ = hypot(c, s)``: the cosine and sine of ``atan2(s, c)``, and
    the radius; ``(1, 0, 0)`` at the origin, with zero (not NaN) gradients there.

    One square root and one reciprocal, multiplied in: called seven times per geodetic
    position, at every RK4 stage, where each operation is traced, compiled and run."""
    rho2 = c * c + s * s
    ok = rho2 > 0.0
    inv = 1.0 / jnp.sqrt(jnp.where(ok, rho2, 1.0))
    return jnp.where(ok, c * inv, 1.0), jnp.where(ok, s * inv, 0.0), jnp.where(ok, rho2 * inv, 0.0)


def ecef_to_geodetic_sc(planet: Planet, r_E, n_iter: int = 2) -> GeodeticSC:
    """Geodetic position from ECEF, as ``(sin Φ, cos Φ, sin λ, cos λ, h)``. (3,) -> scalars.

    Bowring's (1976) parametric-latitude iteration, ``n_iter`` fixed passes (two reach
    round-off, 2e-16 rad, from -1 km to geostationary altitude; one leaves 1e-9 rad), carried
    out on (cos, sin) pairs so that no inverse trigonometric function is needed (the
    propagator calls this at every RK4 stage). Differentiable everywhere; on the polar axis
    the longitude is λ = 0 with a zero gradient. On a flat Earth: ``Φ = λ = 0``, ``h = -z``.
    """
    x, y, z = r_E[0], r_E[1], r_E[2]
    if planet.is_flat:
        zero, one = jnp.zeros_like(z), jnp.ones_like(z)
        return GeodeticSC(zero, one, zero, one, -z)
    a = planet.a_m
    f = planet.f
    b = a * (1.0 - f)
    e2 = f * (2.0 - f)
    ep2 = e2 / (1.0 - e2)
    c_lon, s_lon, p = _unit2(x, y)  # p: the distance from the polar axis
    cb, sb, _ = _unit2((1.0 - f) * p, z)  # parametric latitude β
    c_lat, s_lat = cb, sb
    for _ in range(n_iter):
        c_lat, s_lat, _ = _unit2(p - e2 * a * cb**3, z + ep2 * b * sb**3)
        cb, sb, _ = _unit2(c_lat, (1.0 - f) * s_lat)
    # exact for a given latitude, well conditioned at the poles and the equator
    h = p * c_lat + z * s_lat - a * jnp.sqrt(1.0 - e2 * s_lat * s_lat)
    return GeodeticSC(s_lat, c_lat, s_lon, c_lon, h)


def ecef_to_geodetic(planet: Planet, r_E, n_iter: int = 2):
    """Geodetic ``(Φ, λ, h)`` [rad, rad, m] from ECEF position (see :func:`ecef_to_geodetic_sc`).

    At the poles longitude is reported as 0 with a zero gradient. On a flat Earth:
    ``(0, 0, -z)``.
    """
    g = ecef_to_geodetic_sc(planet, r_E, n_iter)
    return jnp.arctan2(g.sin_lat, g.cos_lat), jnp.arctan2(g.sin_lon, g.cos_lon), g.h


def R_VE(planet: Planet, lat, lon):
    """ECEF → local vertical NED (x north, y east, z down along the geodetic normal).

    The paper's equation (14) at (Φ, λ). Identity on a flat Earth. -> (3, 3).
    """
    return R_VE_sc(planet, jnp.sin(lat), jnp.cos(lat), jnp.sin(lon), jnp.cos(lon))


def R_VE_sc(planet: Planet, sin_lat, cos_lat, sin_lon, cos_lon):
    """:func:`R_VE` from the sines and cosines of latitude and longitude. -> (3, 3)."""
    if planet.is_flat:
        return jnp.eye(3)
    sp, cp, sl, cl = sin_lat, cos_lat, sin_lon, cos_lon
    o = jnp.zeros_like(sp)
    return jnp.array(
        [
            [-sp * cl, -sp * sl, cp],
            [-sl, cl, o],
            [-cp * cl, -cp * sl, -sp],
        ]
    )
