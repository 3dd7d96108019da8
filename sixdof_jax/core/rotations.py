"""Rotations: unit quaternions, direction-cosine matrices, 3-2-1 Euler angles.

Conventions (docs/design.md section 3):

* ``R_AB`` maps components in frame B to frame A: ``v_A = R_AB @ v_B``.
* Quaternions are scalar-first Hamilton ``q = [w, x, y, z]``; ``q_AB`` has the same meaning
  as ``R_AB``: ``v_A = q_AB ⊗ [0, v_B] ⊗ q_AB*``.
* Euler angles are 3-2-1 (yaw ψ about z, then pitch θ about the new y, then roll φ about the
  new x); ``R_AB = R_z(ψ) R_y(θ) R_x(φ)`` is the paper's equation (5).
* ``quat_exp`` takes the vector part ``v`` of a pure quaternion ``[0, v]`` and returns
  ``[cos|v|, sin|v| v/|v|]``; a rotation by angle ``θ`` about unit axis ``n`` is
  ``quat_exp(θ n / 2)``.

Every function is a kernel on one rotation (shapes in the docstrings), jit/vmap/grad-safe:
the singular points (zero rotation, gimbal lock for the DCM→Euler map aside) have finite
derivatives.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = [
    "skew",
    "safe_norm",
    "safe_atan2",
    "quat_mul",
    "quat_conj",
    "quat_normalize",
    "quat_to_dcm",
    "dcm_to_quat",
    "quat_rotate",
    "quat_exp",
    "quat_log",
    "quat_derivative",
    "rot_x",
    "rot_y",
    "rot_z",
    "euler321_to_dcm",
    "dcm_to_euler321",
    "euler321_to_quat",
    "quat_to_euler321",
    "euler321_rates",
    "matvec",
    "matTvec",
    "quat_to_dcm_rows",
]


def matvec(A, x):
    """``A @ x`` for a (3, 3) matrix, written out as products and sums. (3, 3), (3,) -> (3,).

    Under ``vmap`` a ``@`` on a batch of 3x3 matrices becomes a batched ``dot`` that XLA:CPU
    neither vectorizes across the batch nor fuses with its neighbours; the written-out form
    is elementwise, so a whole RK4 stage fuses into a few loops (docs/speed.md). ``A`` may
    also be nested rows of scalars (:func:`quat_to_dcm_rows`), which XLA never materializes.
    """
    a, (x0, x1, x2) = _entries(A), _components(x)
    return jnp.stack([a[i][0] * x0 + a[i][1] * x1 + a[i][2] * x2 for i in range(3)])


def matTvec(A, x):
    """``A.T @ x`` for a (3, 3) matrix, written out (see :func:`matvec`). -> (3,)."""
    a, (x0, x1, x2) = _entries(A), _components(x)
    return jnp.stack([a[0][i] * x0 + a[1][i] * x1 + a[2][i] * x2 for i in range(3)])


def _components(x):
    """The three components of a 3-vector, each indexed once (an index is two traced
    operations; indexing inside the sums would trace them nine times per product, and the
    trace size is what JAX's tracing and XLA's compile times grow with: docs/speed.md)."""
    return x[0], x[1], x[2]


def _entries(A):
    """The nine entries of a (3, 3) matrix as rows of scalars, each indexed once; rows of
    scalars (:func:`quat_to_dcm_rows`) are returned as they are."""
    if isinstance(A, (tuple, list)):
        return A
    return tuple(tuple(A[i, j] for j in range(3)) for i in range(3))


def skew(v):
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``. (3,) -> (3, 3)."""
    x, y, z = v[0], v[1], v[2]
    o = jnp.zeros_like(x)
    return jnp.array([[o, -z, y], [z, o, -x], [-y, x, o]])


def safe_norm(v, axis=-1):
    """Euclidean norm with a zero (not NaN) gradient at ``v = 0``."""
    n = jnp.shape(v)[axis] if jnp.ndim(v) else 0
    if axis in (-1, jnp.ndim(v) - 1) and 0 < n <= 4:
        # written out for the 2-, 3- and 4-vectors of the hot path: under vmap a reduction
        # over a short minor axis is a loop of its own that nothing fuses into (docs/speed.md)
        c = v[..., 0]
        sq = c * c
        for i in range(1, n):
            c = v[..., i]
            sq = sq + c * c
    else:
        sq = jnp.sum(v * v, axis=axis)
    nonzero = sq > 0.0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0)


def safe_atan2(y, x):
    """``arctan2(y, x)``, and 0 with a zero (not NaN) gradient at ``x = y = 0``."""
    ok = (x != 0.0) | (y != 0.0)
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), 0.0)


def quat_mul(p, q):
    """Hamilton product ``p ⊗ q``. (4,), (4,) -> (4,)."""
    pw, px, py, pz = p[0], p[1], p[2], p[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_conj(q):
    """Conjugate (the inverse of a unit quaternion): ``q_BA = quat_conj(q_AB)``."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q):
    """Scale to unit norm. (4,) -> (4,)."""
    return q / safe_norm(q)


def quat_to_dcm(q):
    """``R_AB`` from ``q_AB`` (need not be exactly unit: normalized first). (4,) -> (3, 3)."""
    return jnp.array(quat_to_dcm_rows(q))


def quat_to_dcm_rows(q):
    """:func:`quat_to_dcm` as a tuple of three rows of three scalars (for :func:`matvec`).

    The rotation of the unit quaternion ``q/|q|``, written with ``s = 2/|q|²`` (the
    homogeneous form): the same matrix as normalizing first, without the square root and
    four divisions, at every RK4 stage (a stage's quaternion is not unit)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return (
        (1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        (s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)),
        (s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)),
    )


def dcm_to_quat(R):
    """``q_AB`` from ``R_AB`` (Shepperd's method), scalar part >= 0. (3, 3) -> (4,).

    All four candidate formulas are formed and the best-conditioned one (largest
    denominator) is selected, so the map is jit-friendly and accurate for any rotation.
    """
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2 up to round-off
    d = jnp.array(
        [
            1.0 + tr,
            1.0 + R[0, 0] - R[1, 1] - R[2, 2],
            1.0 - R[0, 0] + R[1, 1] - R[2, 2],
            1.0 - R[0, 0] - R[1, 1] + R[2, 2],
        ]
    )
    s = 2.0 * jnp.sqrt(jnp.maximum(d, 1e-300))  # unselected candidates stay finite
    cands = jnp.array(
        [
            [s[0] / 4, (R[2, 1] - R[1, 2]) / s[0], (R[0, 2] - R[2, 0]) / s[0], (R[1, 0] - R[0, 1]) / s[0]],
            [(R[2, 1] - R[1, 2]) / s[1], s[1] / 4, (R[0, 1] + R[1, 0]) / s[1], (R[0, 2] + R[2, 0]) / s[1]],
            [(R[0, 2] - R[2, 0]) / s[2], (R[0, 1] + R[1, 0]) / s[2], s[2] / 4, (R[1, 2] + R[2, 1]) / s[2]],
            [(R[1, 0] - R[0, 1]) / s[3], (R[0, 2] + R[2, 0]) / s[3], (R[1, 2] + R[2, 1]) / s[3], s[3] / 4],
        ]
    )
    q = cands[jnp.argmax(d)]
    q = jnp.where(q[0] < 0.0, -q, q)
    return quat_normalize(q)


def quat_rotate(q, v):
    """``v_A = R_AB v_B`` with ``q = q_AB``. (4,), (3,) -> (3,)."""
    return quat_to_dcm(q) @ v


def _sinc(x):
    """sin(x)/x, smooth at 0 (Taylor series below 1e-4)."""
    small = jnp.abs(x) < 1e-4
    xs = jnp.where(small, 1.0, x)
    return jnp.where(small, 1.0 - x * x / 6.0 + x**4 / 120.0, jnp.sin(xs) / xs)


def quat_exp(v):
    """Exponential of the pure quaternion ``[0, v]``: ``[cos|v|, sin|v| v/|v|]``. (3,) -> (4,)."""
    theta = safe_norm(v)
    return jnp.concatenate([jnp.cos(theta)[None], _sinc(theta) * v])


def quat_log(q):
    """Vector part of ``log(q)`` for a unit quaternion: inverse of :func:`quat_exp`. (4,) -> (3,).

    Returns ``v`` with ``|v| <= π/2`` for ``w >= 0`` (the short way round); gradient-safe at
    the identity.
    """
    q = quat_normalize(q)
    w, u = q[0], q[1:]
    s = safe_norm(u)
    theta = jnp.arctan2(s, w)
    # theta / s -> 1/w as s -> 0 near +1; near -1 (w < 0) theta -> pi and theta / s stays exact
    small = (s < 1e-8) & (w > 0.0)
    ratio = jnp.where(small, 1.0 / jnp.where(small, w, 1.0), theta / jnp.where(s > 0.0, s, 1.0))
    return ratio * u


def quat_derivative(q, omega_B):
    """Attitude kinematics ``q̇_IB = ½ q_IB ⊗ [0, ω_B]`` (paper eq. 34 form, body rates)."""
    return 0.5 * quat_mul(q, jnp.concatenate([jnp.zeros(1, dtype=omega_B.dtype), omega_B]))


def rot_x(a):
    """``R_AB`` for B rotated by angle ``a`` about the common x axis. scalar -> (3, 3)."""
    c, s, o, l = jnp.cos(a), jnp.sin(a), jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.array([[l, o, o], [o, c, -s], [o, s, c]])


def rot_y(a):
    """``R_AB`` for B rotated by angle ``a`` about the common y axis. scalar -> (3, 3)."""
    c, s, o, l = jnp.cos(a), jnp.sin(a), jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.array([[c, o, s], [o, l, o], [-s, o, c]])


def rot_z(a):
    """``R_AB`` for B rotated by angle ``a`` about the common z axis. scalar -> (3, 3)."""
    c, s, o, l = jnp.cos(a), jnp.sin(a), jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.array([[c, -s, o], [s, c, o], [o, o, l]])


def euler321_to_dcm(phi, theta, psi):
    """Paper equation (5): ``R_AB = R_z(ψ) R_y(θ) R_x(φ)`` for 3-2-1 angles of B relative to A."""
    return rot_z(psi) @ rot_y(theta) @ rot_x(phi)


def dcm_to_euler321(R):
    """3-2-1 Euler angles ``(φ, θ, ψ)`` of B relative to A from ``R_AB``. (3, 3) -> (3,).

    ψ, φ in (-π, π], θ in [-π/2, π/2]. At θ = ±90° (gimbal lock) φ and ψ are not separately
    defined: ψ is what the round-off in ``R[0, 0]``, ``R[1, 0]`` makes it (0 if both are exactly
    zero) and φ takes up the rest, so the angles still reproduce ``R``; the quaternion state is
    the one to integrate there.

    ψ first, then θ and φ from ``R_z(ψ)ᵀ R = R_y(θ) R_x(φ)``: the angles reproduce ``R`` to
    round-off at and near gimbal lock too (an arcsin for θ and independent arctan2s for φ and
    ψ lose up to all digits there).
    """
    psi = safe_atan2(R[1, 0], R[0, 0])  # 0 when locked exactly
    Rp = rot_z(psi).T @ R  # = R_y(θ) R_x(φ); Rp[1, 0] = 0, Rp[0, 0] = cos θ >= 0
    theta = jnp.arctan2(-Rp[2, 0], Rp[0, 0])
    phi = jnp.arctan2(-Rp[1, 2], Rp[1, 1])
    return jnp.array([phi, theta, psi])


def euler321_to_quat(phi, theta, psi):
    """``q_AB = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ)``, the quaternion of :func:`euler321_to_dcm`."""
    cf, sf = jnp.cos(phi / 2), jnp.sin(phi / 2)
    ct, st = jnp.cos(theta / 2), jnp.sin(theta / 2)
    cp, sp = jnp.cos(psi / 2), jnp.sin(psi / 2)
    return jnp.array(
        [
            cp * ct * cf + sp * st * sf,
            cp * ct * sf - sp * st * cf,
            cp * st * cf + sp * ct * sf,
            sp * ct * cf - cp * st * sf,
        ]
    )


def quat_to_euler321(q):
    """3-2-1 Euler angles ``(φ, θ, ψ)`` from ``q_AB``. (4,) -> (3,)."""
    return dcm_to_euler321(quat_to_dcm(q))


def euler321_rates(euler, omega_B):
    """Paper equation (4): ``[φ̇, θ̇, ψ̇] = T(φ, θ) ω_B``. (3,), (3,) -> (3,).

    Singular at θ = ±90° (sec θ); this is why the default attitude state is a quaternion.
    """
    phi, theta = euler[0], euler[1]
    sf, cf = jnp.sin(phi), jnp.cos(phi)
    tt, sec = jnp.tan(theta), 1.0 / jnp.cos(theta)
    T = jnp.array(
        [[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf * sec, cf * sec]]
    )
    return T @ omega_B
