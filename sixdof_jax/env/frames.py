"""The CFD frame chain: vehicle state → grid pose in the CFD's observer frame, and loads back.

Paper section III.D, equations (11)–(24) and (28), with the corrections of docs/design.md section 4.
Everything here is a jit/vmap/grad-safe kernel on one vehicle; ``planet`` is a
:class:`~sixdof_jax.env.planet.Planet` (its shape is static), ``x`` a :class:`~sixdof_jax.core.state.State`.

Frames (``R_AB`` maps components in B to A, ``v_A = R_AB v_B``):

====  ==========================================  ==============================================
frame origin                                      axes
====  ==========================================  ==============================================
I     planet centre (flat Earth: a ground point)  ECI: x through 0° lon at epoch, z north
                                                  (flat Earth: fixed NED, I = E)
E     planet centre                               ECEF, rotating at ω_e about z; E = I at t = 0
V     surface point below the vehicle             NED: x north, y east, z down (geodetic normal)
V0    V at the initial position, fixed in E       NED at (Φ0, λ0)
P     origin of V0                                x along the initial air-relative velocity
                                                  (azimuth Ψ, flight-path angle γ), y horizontal
O     moves with the initial air-relative         P rotated 180° about y: x back along v0, z up
      velocity (CFD observer frame)
F     grid origin, commonly the nose (CFD grid)   x aft, y right, z up: B rotated 180° about y
B     vehicle CG                                  x forward, y right, z down
====  ==========================================  ==============================================

Signs: Ψ from north towards east, γ positive up; the freestream blows along +x_O. POST2
coefficients: C_A positive aft, C_Y along +y_B, C_N along −z_B, moments C_LL, C_M, C_LN about
the CG in B: ``F_B = Q S [−C_A, C_Y, −C_N]``, ``M_B = Q S L [C_LL, C_M, C_LN]``.

Chain (equation numbers are the paper's):

* (11) ``R_OF = R_OP R_PB R_BF`` with ``R_OP = R_BF = diag(−1, 1, −1)``.
* (12) ``R_PB = R_PV0 R_V0E R_EV R_VB``. ``R_EV R_VB`` is ``R_EB = R_EI R_IB``: we form it
  through I, which needs no geodetic latitude of the current position (no iteration, no pole
  singularity); a test checks it against the route through V.
* (13) ``R_PV0(Ψ, γ) = R_y(γ)ᵀ R_z(Ψ)ᵀ``; (14) ``R_V0E = R_VE(Φ0, λ0)``.
* (15) ``ω_rel,F = R_FI (ω_I − [0, 0, ω_e]ᵀ)``, ω_I the inertial body rate in I axes (docs/design.md
  §4); (16) ``R_FI = R_FB R_BV R_VE R_EI = R_FB R_BI``.
* (17)–(19) ``r_E = R_EI r_I``, ``Δr_E = r_E − r_0,E``.
* (20) ``Δr_V0 = R_V0E Δr_E − v_OE,V0 (t − t0)``; (21) ``v_0,V0 = s0 [cγ cΨ, cγ sΨ, −sγ]``.
* (22) ``r_O = R_OP R_PV0 Δr_V0 + r_cg,0,O``.
* (23) ``r_g,O = r_O − R_OF r_cg,F`` (docs/design.md §4): a grid point ``x_F`` sits at
  ``r_g,O + R_OF x_F`` in O, so the grid's CG lands on ``r_O``.
* (24) ``v_g,O = R_OP R_PV0 (R_V0E v_rel,E − v_OE,V0)`` with ``v_rel,E = R_EI v_I − ω_e × r_E``
  (docs/design.md §4 sign fix): the CG velocity relative to O, ``d r_O/dt``; zero for a vehicle
  still flying its initial velocity.
* (28) moment coefficients ``C_B = R_BF C_F``; force coefficients need no change (see
  :func:`coefficients_F_to_B`).

Where we differ from the paper, and why:

* (15) is applied to the inertial rate in I axes, giving the rate relative to E (= relative to
  O, which does not turn in E). The paper's text calls it the rate relative to V, which would add
  V's transport rate (speed / radius) as the vehicle moves over a round planet.
* (20) uses ``t − t0`` (the paper's ``t`` is time since epoch; O and V0 coincide at the start
  of the run, which is the epoch only when t0 = 0).
* O moves "at a constant velocity relative to the atmosphere": with a uniform wind w (constant
  in V0 axes), its velocity relative to E is ``v_OE,V0 = v_0,V0 + w_V0``, and Ψ, γ, s0 describe
  the initial *air-relative* velocity. With no wind this is the paper's ``v_0,V0``.
* (23) is ``r_O − R_OF r_cg,F``, not ``Δr_O − …``; (24) has the sign of ``ω_e × r_E`` fixed and
  subtracts O's own velocity (the paper's ``R_OE`` via ``R_PB R_BE`` is just ``R_OP R_PV0
  R_V0E``).
* The Q/Q_ref sentence of section III.D.4 is inverted; :func:`rescale_coefficients`
  implements the dimensional identity ``C = C_cfd Q_ref / Q``.

Units: every dimensional input and output is SI (metres, m/s, rad/s), including the CG in the
grid ``r_cg_F`` (metres from the grid origin, along F). The ``*_nd`` outputs are what the CFD
takes: lengths in grid units (``× L_grid/L_ref``), velocities in units of a_ref (``/ a_ref``),
rates in radians per unit of nondimensional time (``× (L_ref/L_grid)/a_ref``), and time
``t* = (t − t0) a_ref L_grid/L_ref`` (the paper's "t a_ref/L_grid" with L_grid read as metres
per grid unit), so that ``d r*/d t* = v*`` exactly.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._config import require_x64
from sixdof_jax._checks import is_concrete, vec3
from sixdof_jax._pytree import pytree_dataclass, replace
from sixdof_jax.env.planet import Planet, R_EI, R_VE, ecef_to_geodetic, omega_IE_I
from sixdof_jax.core.rotations import safe_norm
from sixdof_jax.core.state import R_IB, State
from sixdof_jax.env.kinematics import v_rel_E

__all__ = [
    "FrameReference",
    "CFDPose",
    "make_reference",
    "cfd_pose",
    "grid_transform_nd",
    "R_OP",
    "R_BF",
    "R_PV0",
    "R_V0E",
    "R_FI",
    "v0_V0",
    "coefficients_F_to_B",
    "coefficients_B_to_F",
    "rescale_coefficients",
    "loads_from_coefficients",
    "coefficients_from_loads",
    "integrate_nodal_loads",
    "grid_coefficients",
]

#: Air-relative speeds at or below this count as zero in :func:`make_reference` [m/s].
SPEED_TOL_M_S = 1e-9
#: Horizontal airspeed at or below ``VERTICAL_TOL * s0 + SPEED_TOL_M_S`` counts as vertical
#: flight (|γ| within about 1e-9 rad of 90°), where Ψ is undefined.
VERTICAL_TOL = 1e-9


@pytree_dataclass
class FrameReference:
    """What the frame chain keeps fixed from the start of the run (all array leaves, SI).

    Attributes:
        t0: start time of the run, since epoch [s].
        lat0, lon0: geodetic latitude Φ0 and longitude λ0 of the initial CG [rad] (0 on a
            flat Earth).
        r0_E: (3,) initial CG position in E [m].
        Psi: azimuth Ψ of the initial air-relative velocity, from north towards east [rad].
        gamma: flight-path angle γ of that velocity, positive up [rad].
        s0: initial freestream speed (air-relative) [m/s].
        wind_V0: (3,) uniform wind in V0 (NED) axes [m/s]; O moves at ``v_0,V0 + wind_V0``
            relative to E.
        r_cg_F: (3,) CG in grid coordinates (from the grid origin along F axes) [m]. A CG read
            off the grid in grid units ``c`` is ``c * L_ref / L_grid``.
        r_cg0_O: (3,) initial CG position in O [m].
        L_grid: reference length in grid units.
        L_ref: the same reference length in metres.
        a_ref: reference speed of sound [m/s].
    """

    t0: jax.Array
    lat0: jax.Array
    lon0: jax.Array
    r0_E: jax.Array
    Psi: jax.Array
    gamma: jax.Array
    s0: jax.Array
    wind_V0: jax.Array
    r_cg_F: jax.Array
    r_cg0_O: jax.Array
    L_grid: jax.Array
    L_ref: jax.Array
    a_ref: jax.Array


class CFDPose(NamedTuple):
    """The pose and rates the CFD needs at one instant (output of :func:`cfd_pose`)."""

    R_OF: jax.Array  #: (3, 3) grid orientation, F → O (eq 11)
    omega_rel_F: jax.Array  #: (3,) body rate relative to E (= relative to O), F axes [rad/s] (eq 15)
    r_O: jax.Array  #: (3,) CG position in O [m] (eq 22)
    r_g_O: jax.Array  #: (3,) grid translation [m] (eq 23, corrected)
    v_g_O: jax.Array  #: (3,) CG velocity relative to O, O axes [m/s] (eq 24, corrected)
    r_O_nd: jax.Array  #: r_O in grid units
    r_g_O_nd: jax.Array  #: r_g_O in grid units
    v_g_O_nd: jax.Array  #: v_g_O / a_ref
    omega_rel_F_nd: jax.Array  #: omega_rel_F (L_ref/L_grid) / a_ref
    t_nd: jax.Array  #: (t − t0) a_ref L_grid / L_ref


# -- fixed rotations ----------------------------------------------------------------------
def R_OP():
    """Equation (11): O is P rotated 180° about y. -> (3, 3) ``diag(−1, 1, −1)``."""
    return jnp.diag(jnp.array([-1.0, 1.0, -1.0]))


def R_BF():
    """Equation (11): F is B rotated 180° about y (its own inverse, ``R_FB = R_BF``). -> (3, 3)."""
    return jnp.diag(jnp.array([-1.0, 1.0, -1.0]))


def R_PV0(Psi, gamma):
    """Equation (13): V0 → P for azimuth Ψ and flight-path angle γ. -> (3, 3).

    Row 0 is the unit initial velocity ``[cγ cΨ, cγ sΨ, −sγ]`` in V0, so
    ``R_PV0 v_0,V0 = [s0, 0, 0]``; row 1 is horizontal.
    """
    cP, sP = jnp.cos(Psi), jnp.sin(Psi)
    cg, sg = jnp.cos(gamma), jnp.sin(gamma)
    o = jnp.zeros_like(cP)
    return jnp.array(
        [
            [cP * cg, cg * sP, -sg],
            [-sP, cP, o],
            [cP * sg, sP * sg, cg],
        ]
    )


def R_V0E(planet: Planet, ref: FrameReference):
    """Equation (14): E → V0, the NED frame at the initial (Φ0, λ0). -> (3, 3)."""
    return R_VE(planet, ref.lat0, ref.lon0)


def R_FI(x: State):
    """Equation (16): I → F, ``R_FB R_BV R_VE R_EI = R_FB R_BI``. -> (3, 3)."""
    return R_BF().T @ R_IB(x).T


def v0_V0(ref: FrameReference):
    """Equation (21): initial air-relative velocity in V0 axes [m/s]. -> (3,)."""
    cg = jnp.cos(ref.gamma)
    return ref.s0 * jnp.stack([cg * jnp.cos(ref.Psi), cg * jnp.sin(ref.Psi), -jnp.sin(ref.gamma)])


# -- reference ----------------------------------------------------------------------------
def _positive(name, v):
    v = jnp.asarray(v, dtype=float)
    if v.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {v.shape}")
    if is_concrete(v) and not float(v) > 0.0:
        raise ValueError(f"{name} must be positive, got {float(v)!r}")
    return v


def make_reference(
    planet: Planet,
    x0: State,
    t0,
    *,
    r_cg_F,
    r_cg0_O=None,
    L_grid,
    L_ref,
    a_ref,
    wind_NED=(0.0, 0.0, 0.0),
) -> FrameReference:
    """The fixed part of the frame chain, from the initial state.

    Ψ, γ and s0 describe the initial air-relative velocity in V0, ``R_V0E v_rel,E − w``.

    Arguments:
        planet: the planet.
        x0: the state at ``t0``.
        t0: start time of the run, since epoch [s].
        r_cg_F: (3,) CG in grid coordinates [m] (see :class:`FrameReference`).
        r_cg0_O: (3,) initial CG position in O [m]. Default ``None``: the grid starts
            undisplaced, ``r_cg0_O = R_OF(t0) r_cg_F`` so that ``r_g,O(t0) = 0``.
        L_grid, L_ref: reference length in grid units and in metres.
        a_ref: reference speed of sound [m/s].
        wind_NED: (3,) uniform wind in V0 axes [m/s].

    Returns:
        A :class:`FrameReference`.

    Raises:
        ValueError: a vector of the wrong shape, or a non-positive length or speed.

    Singular cases (finite values and finite gradients, no NaN):

    * Vertical flight (horizontal airspeed ≤ ``VERTICAL_TOL s0 + SPEED_TOL_M_S``): Ψ is
      undefined and set to 0, so P's x-axis lies in V0's north–down plane, within about 1e-9
      rad of the velocity. The O frame's orientation is arbitrary in the CFD; to choose another
      azimuth, ``dataclasses.replace(ref, Psi=...)``.
    * Zero speed (s0 ≤ ``SPEED_TOL_M_S``): γ = Ψ = 0, so P = V0.
    """
    require_x64()
    r_cg_F = vec3("r_cg_F", r_cg_F)
    r_cg0_O_given = None if r_cg0_O is None else vec3("r_cg0_O", r_cg0_O)
    wind_V0 = vec3("wind_NED", wind_NED)
    L_grid, L_ref, a_ref = (_positive(n, v) for n, v in
                            (("L_grid", L_grid), ("L_ref", L_ref), ("a_ref", a_ref)))
    t0 = jnp.asarray(t0, dtype=float)

    r0_E = R_EI(planet, t0) @ x0.r_I  # eq 17
    lat0, lon0, _ = ecef_to_geodetic(planet, r0_E)
    R_V0E_ = R_VE(planet, lat0, lon0)
    v_air_V0 = R_V0E_ @ v_rel_E(planet, x0.r_I, R_IB(x0) @ x0.v_B, t0) - wind_V0
    vN, vE, vD = v_air_V0[0], v_air_V0[1], v_air_V0[2]
    s0 = safe_norm(v_air_V0)
    v_h = safe_norm(jnp.stack([vN, vE]))
    # arctan2 has a NaN gradient at (0, 0): feed the unused branch a safe point
    still = s0 <= SPEED_TOL_M_S
    vertical = v_h <= VERTICAL_TOL * s0 + SPEED_TOL_M_S
    gamma = jnp.where(still, 0.0, jnp.arctan2(jnp.where(still, 0.0, -vD), jnp.where(still, 1.0, v_h)))
    Psi = jnp.where(vertical, 0.0, jnp.arctan2(jnp.where(vertical, 0.0, vE), jnp.where(vertical, 1.0, vN)))

    zero3 = jnp.zeros(3)
    ref = FrameReference(
        t0=t0, lat0=lat0, lon0=lon0, r0_E=r0_E, Psi=Psi, gamma=gamma, s0=s0, wind_V0=wind_V0,
        r_cg_F=r_cg_F, r_cg0_O=zero3 if r_cg0_O_given is None else r_cg0_O_given,
        L_grid=L_grid, L_ref=L_ref, a_ref=a_ref,
    )
    if r_cg0_O is None:
        R_OF0 = cfd_pose(planet, x0, t0, ref).R_OF
        ref = replace(ref, "r_cg0_O", R_OF0 @ r_cg_F)
    return ref


# -- forward chain: state -> CFD pose -------------------------------------------------------
def cfd_pose(planet: Planet, x: State, t, ref: FrameReference) -> CFDPose:
    """Grid pose and rates in the CFD's frames at time ``t`` (equations 11–24).

    Arguments:
        planet: the planet.
        x: the vehicle state at ``t``.
        t: time since epoch [s].
        ref: from :func:`make_reference`.

    Returns:
        A :class:`CFDPose`, dimensional (SI) and nondimensional.
    """
    R_IB_ = R_IB(x)
    R_EI_ = R_EI(planet, t)
    R_V0E_ = R_V0E(planet, ref)
    R_OV0 = R_OP() @ R_PV0(ref.Psi, ref.gamma)

    R_PB = R_PV0(ref.Psi, ref.gamma) @ R_V0E_ @ R_EI_ @ R_IB_  # eq 12, R_EV R_VB = R_EI R_IB
    R_OF = R_OP() @ R_PB @ R_BF()  # eq 11

    omega_I = R_IB_ @ x.omega_B
    omega_rel_F = R_FI(x) @ (omega_I - omega_IE_I(planet))  # eq 15

    v_OE_V0 = v0_V0(ref) + ref.wind_V0  # O's velocity relative to E
    r_E = R_EI_ @ x.r_I  # eq 17
    dr_V0 = R_V0E_ @ (r_E - ref.r0_E) - v_OE_V0 * (t - ref.t0)  # eqs 19-20
    r_O = R_OV0 @ dr_V0 + ref.r_cg0_O  # eq 22
    r_g_O = r_O - R_OF @ ref.r_cg_F  # eq 23 (docs/design.md §4)
    v_rel = v_rel_E(planet, x.r_I, R_IB_ @ x.v_B, t)
    v_g_O = R_OV0 @ (R_V0E_ @ v_rel - v_OE_V0)  # eq 24 (docs/design.md §4)

    grid_per_m = ref.L_grid / ref.L_ref
    return CFDPose(
        R_OF=R_OF,
        omega_rel_F=omega_rel_F,
        r_O=r_O,
        r_g_O=r_g_O,
        v_g_O=v_g_O,
        r_O_nd=r_O * grid_per_m,
        r_g_O_nd=r_g_O * grid_per_m,
        v_g_O_nd=v_g_O / ref.a_ref,
        omega_rel_F_nd=omega_rel_F / (ref.a_ref * grid_per_m),
        t_nd=(t - ref.t0) * ref.a_ref * grid_per_m,
    )


def grid_transform_nd(pose: CFDPose):
    """4×4 homogeneous transform of the grid, grid coordinates → O, both in grid units.

    ``[[R_OF, r_g,O*], [0, 0, 0, 1]]``: the form of FUN3D's ``input_rigid_transform``.
    """
    top = jnp.concatenate([pose.R_OF, pose.r_g_O_nd[:, None]], axis=1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]])], axis=0)


# -- inverse direction: CFD loads -> POST2 coefficients -------------------------------------
def coefficients_F_to_B(C_F):
    """Equation (28): grid-axis coefficients about the CG → POST2 body coefficients. (6,) -> (6,).

    ``C_F = [C_x, C_y, C_z, C_l, C_m, C_n]``: force and moment components along F divided by
    ``Q S`` and ``Q S L``. Returns ``[C_A, C_Y, C_N, C_LL, C_M, C_LN]``.

    Forces need no change: F is B turned 180° about y, so ``F_x,F = −F_x,B = Q S C_A``,
    ``F_y,F = F_y,B = Q S C_Y`` and ``F_z,F = −F_z,B = Q S C_N`` — the POST2 signs
    ``F_B = Q S [−C_A, C_Y, −C_N]`` are exactly the F-axis components. Moments carry no such
    sign convention and rotate: ``[C_LL, C_M, C_LN] = R_BF [C_l, C_m, C_n]_F``.
    The map is its own inverse (:func:`coefficients_B_to_F`).
    """
    return jnp.concatenate([C_F[:3], R_BF() @ C_F[3:]])


def coefficients_B_to_F(C_B):
    """Inverse of :func:`coefficients_F_to_B` (the same map: ``R_BF`` is an involution)."""
    return coefficients_F_to_B(C_B)


def rescale_coefficients(C_cfd, Q_ref, Q):
    """Coefficients on the CFD's fixed reference ``Q_ref`` → on the current ``Q``: ``C Q_ref / Q``.

    The CFD's dimensional load is ``Q_ref S C_cfd``; the same load on the current dynamic
    pressure is ``Q S C``, so ``C = C_cfd Q_ref / Q`` (docs/design.md §4; the paper's sentence says
    Q/Q_ref). Undefined at Q = 0.
    """
    return C_cfd * (Q_ref / Q)


def loads_from_coefficients(C_B, Q, S, L):
    """Body force and moment about the CG from POST2 coefficients. (6,) -> ((3,), (3,)).

    ``F_B = Q S [−C_A, C_Y, −C_N]``, ``M_B = Q S L [C_LL, C_M, C_LN]``.
    """
    F_B = Q * S * jnp.stack([-C_B[0], C_B[1], -C_B[2]])
    M_B = Q * S * L * C_B[3:]
    return F_B, M_B


def coefficients_from_loads(F_B, M_B, Q, S, L):
    """Inverse of :func:`loads_from_coefficients`. (3,), (3,) -> (6,) ``[C_A, C_Y, C_N, C_LL, C_M, C_LN]``."""
    QS = Q * S
    return jnp.concatenate([jnp.stack([-F_B[0], F_B[1], -F_B[2]]) / QS, M_B / (QS * L)])


def _xp(*arrays):
    """jax.numpy if any argument is a JAX array (or tracer), else numpy."""
    return jnp if any(isinstance(a, jax.Array) for a in arrays) else np


def integrate_nodal_loads(x_F, f_F, r_cg_F):
    """Total force and moment about the CG from nodal forces, all in grid (F) axes.

    ``F_F = Σ f_i``, ``M_F = Σ (x_i − r_cg) × f_i``. Any consistent units: with FUN3D's
    ``extract_surface``/``extract_forces`` output, coordinates (and ``r_cg_F``) are in grid units
    and forces are nondimensional. Pure array arithmetic: numpy in, numpy out (for the oracle
    side, which never imports JAX); JAX arrays in, JAX out (jit/vmap/grad-safe).

    Arguments:
        x_F: (N, 3) nodal coordinates.
        f_F: (N, 3) nodal forces.
        r_cg_F: (3,) moment reference point (the CG).

    Returns:
        ``(F_F, M_F)``, two (3,) arrays. Turn them into coefficients with
        :func:`grid_coefficients`, then into POST2's with :func:`coefficients_F_to_B`.
    """
    xp = _xp(x_F, f_F, r_cg_F)
    x_F, f_F, r_cg_F = xp.asarray(x_F, dtype=float), xp.asarray(f_F, dtype=float), xp.asarray(r_cg_F, dtype=float)
    if x_F.ndim != 2 or x_F.shape[-1] != 3 or f_F.shape != x_F.shape or r_cg_F.shape != (3,):
        raise ValueError(
            f"need x_F (N, 3), f_F (N, 3), r_cg_F (3,); got {x_F.shape}, {f_F.shape}, {r_cg_F.shape}"
        )
    d = x_F - r_cg_F
    return f_F.sum(axis=0), xp.cross(d, f_F).sum(axis=0)


def grid_coefficients(F_F, M_F, Q, S, L):
    """Grid-axis coefficients ``C_F = [F_F / (Q S), M_F / (Q S L)]``. -> (6,).

    For FUN3D's nondimensional loads (compressible scaling, pressure in units of
    ``ρ_ref a_ref²``, lengths in grid units), ``Q = ½ M_ref²`` and ``S``, ``L`` are the reference
    area and length in grid units. numpy in, numpy out; JAX in, JAX out.
    """
    xp = _xp(F_F, M_F, Q, S, L)
    QS = Q * S
    return xp.concatenate([xp.asarray(F_F, dtype=float) / QS, xp.asarray(M_F, dtype=float) / (QS * L)])
