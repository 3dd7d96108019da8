"""Downrange and crossrange from a trajectory's start, for the outputs table (JAX).

On an ellipsoid (a sphere is one with f = 0) the ground point of each sample is reached from
the start's along the geodesic of length ``s`` that leaves the start at azimuth ``α1``
(Vincenty's inverse formula, T. Vincenty, "Direct and inverse solutions of geodesics on the
ellipsoid with application of nested equations", Survey Review 23 (176), 1975, eqs. 13-18,
iterated a fixed number of times); with ``ψ0`` the azimuth of the start's Earth-relative
velocity,

    downrange = s cos(α1 − ψ0),    crossrange = s sin(α1 − ψ0)

(crossrange positive to the right of the initial heading). On a flat planet the same
decomposition of the plane displacement (north, east) from the start. ``ψ0`` is the body's
yaw at the start where the start's horizontal velocity is zero (a drop from rest).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["vincenty_inverse", "range_components", "VINCENTY_ITERS"]

#: fixed iteration count of Vincenty's λ iteration: converges to round-off in well under this
#: for points that are not nearly antipodal (a trajectory's ground track from its start)
VINCENTY_ITERS = 30


def vincenty_inverse(a, f, lat1, lon1, lat2, lon2):
    """Geodesic distance [m] and forward azimuth at point 1 [rad] on the ellipsoid (a, f),
    from (lat1, lon1) to (lat2, lon2) [rad]. Coincident points give (0, 0)."""
    b = a * (1.0 - f)
    L = lon2 - lon1
    U1 = jnp.arctan((1.0 - f) * jnp.tan(lat1))
    U2 = jnp.arctan((1.0 - f) * jnp.tan(lat2))
    sU1, cU1, sU2, cU2 = jnp.sin(U1), jnp.cos(U1), jnp.sin(U2), jnp.cos(U2)

    def terms(lam):
        sl, cl = jnp.sin(lam), jnp.cos(lam)
        sin_sig = jnp.hypot(cU2 * sl, cU1 * sU2 - sU1 * cU2 * cl)
        cos_sig = sU1 * sU2 + cU1 * cU2 * cl
        sig = jnp.arctan2(sin_sig, cos_sig)
        ss = jnp.where(sin_sig > 0, sin_sig, 1.0)
        sin_al = jnp.where(sin_sig > 0, cU1 * cU2 * sl / ss, 0.0)
        cos2_al = 1.0 - sin_al * sin_al
        c2 = jnp.where(cos2_al > 0, cos2_al, 1.0)
        cos_2sm = jnp.where(cos2_al > 0, cos_sig - 2.0 * sU1 * sU2 / c2, 0.0)
        return sl, cl, sin_sig, cos_sig, sig, sin_al, cos2_al, cos_2sm

    def body(_, lam):
        _, _, sin_sig, cos_sig, sig, sin_al, cos2_al, cos_2sm = terms(lam)
        C = f / 16.0 * cos2_al * (4.0 + f * (4.0 - 3.0 * cos2_al))
        return L + (1.0 - C) * f * sin_al * (
            sig + C * sin_sig * (cos_2sm + C * cos_sig * (-1.0 + 2.0 * cos_2sm * cos_2sm)))

    lam = jax.lax.fori_loop(0, VINCENTY_ITERS, body, L)
    sl, cl, sin_sig, cos_sig, sig, _, cos2_al, cos_2sm = terms(lam)
    u2 = cos2_al * (a * a - b * b) / (b * b)
    A = 1.0 + u2 / 16384.0 * (4096.0 + u2 * (-768.0 + u2 * (320.0 - 175.0 * u2)))
    B = u2 / 1024.0 * (256.0 + u2 * (-128.0 + u2 * (74.0 - 47.0 * u2)))
    d_sig = B * sin_sig * (cos_2sm + B / 4.0 * (
        cos_sig * (-1.0 + 2.0 * cos_2sm * cos_2sm)
        - B / 6.0 * cos_2sm * (-3.0 + 4.0 * sin_sig * sin_sig) * (-3.0 + 4.0 * cos_2sm * cos_2sm)))
    s = b * A * (sig - d_sig)
    alpha1 = jnp.arctan2(cU2 * sl, cU1 * sU2 - sU1 * cU2 * cl)
    return s, alpha1


def start_azimuth(v_NED, yaw):
    """``ψ0`` [rad]: the azimuth of the horizontal velocity, or ``yaw`` where it is zero."""
    vh = jnp.hypot(v_NED[0], v_NED[1])
    return jnp.where(vh > 0, jnp.arctan2(v_NED[1], jnp.where(vh > 0, v_NED[0], 1.0)), yaw)


def range_components(planet, psi0, start, point):
    """(downrange, crossrange) [m] of ``point`` from ``start`` for the initial azimuth
    ``psi0`` [rad]. ``start``/``point``: ``(north, east)`` [m] on a flat planet, else
    ``(lat, lon)`` [rad] (module docstring)."""
    if planet.is_flat:
        dn, de = point[0] - start[0], point[1] - start[1]
        c, s = jnp.cos(psi0), jnp.sin(psi0)
        return dn * c + de * s, -dn * s + de * c
    s12, alpha1 = vincenty_inverse(planet.a_m, planet.f, start[0], start[1], point[0], point[1])
    return s12 * jnp.cos(alpha1 - psi0), s12 * jnp.sin(alpha1 - psi0)
