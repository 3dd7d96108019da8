"""Per-sample outcomes of a batch of trajectories, and their statistics.

:func:`outcomes` reduces a batched :class:`~sixdof_jax.core.integrate.Trajectory` to one row
per sample (:data:`OUTCOMES`, every name ending in its unit), inside ``jit``: the final state
(at the event: the impact state for a ground impact), the impact point and time, the peak
total angle of attack and dynamic pressure over the saved samples (so ``save_every`` sets their
resolution; :class:`Peaks` carries the same maxima in the step loop, for a run that saves
nothing), the ending event and the count of steps whose aero was out of range.

Positions are reported as geodetic latitude, longitude and height and as north/east offsets
from the nominal start point in its local tangent plane (exact on a flat Earth; on a round
planet a tangent-plane projection, fine for footprints of tens of km).

:func:`statistics` gives mean, standard deviation and percentiles of every column and the
dispersion ellipses of the footprint at chosen probabilities.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax.core.events import GROUND_IMPACT, NONFINITE, ORACLE_FAILED
from sixdof_jax.core.rotations import safe_atan2, safe_norm
from sixdof_jax.core.state import R_IB
from sixdof_jax.env.kinematics import euler_rel, v_rel_E
from sixdof_jax.core.airdata import air_data
from sixdof_jax.env.planet import R_EI, R_VE, ecef_to_geodetic

__all__ = ["OUTCOMES", "outcomes", "Peaks", "PEAKS", "statistics", "ellipse", "PERCENTILES", "PROBABILITIES"]

_R2D = 180.0 / math.pi

#: (column, description) of every per-sample outcome
OUTCOMES = (
    ("status", "event code that ended the run (index into sixdof_jax.EVENTS)"),
    ("bad", "1 when the run ended non-finite or on a failed oracle, or an outcome is not finite"),
    ("t_event_s", "time of the ending event (impact time at ground impact)"),
    ("n_steps", "accepted steps"),
    ("n_out_of_range", "accepted steps whose aero was evaluated out of its range"),
    ("impact_t_s", "ground-impact time (NaN without an impact)"),
    ("impact_north_m", "impact point north of the nominal start (NaN without an impact)"),
    ("impact_east_m", "impact point east of the nominal start (NaN without an impact)"),
    ("final_lat_deg", "geodetic latitude of the final state"),
    ("final_lon_deg", "longitude of the final state"),
    ("final_alt_m", "height of the final state"),
    ("final_north_m", "final position north of the nominal start (tangent plane)"),
    ("final_east_m", "final position east of the nominal start (tangent plane)"),
    ("final_v_N_m_s", "Earth-relative velocity north at the final state"),
    ("final_v_E_m_s", "Earth-relative velocity east at the final state"),
    ("final_v_D_m_s", "Earth-relative velocity down at the final state"),
    ("final_speed_m_s", "Earth-relative speed at the final state"),
    ("final_roll_deg", "relative 3-2-1 roll at the final state"),
    ("final_pitch_deg", "relative 3-2-1 pitch at the final state"),
    ("final_yaw_deg", "relative 3-2-1 yaw at the final state"),
    ("final_p_deg_s", "inertial body rate p at the final state"),
    ("final_q_deg_s", "inertial body rate q at the final state"),
    ("final_r_deg_s", "inertial body rate r at the final state"),
    ("peak_alpha_t_deg", "peak total angle of attack over the saved samples"),
    ("peak_Q_Pa", "peak dynamic pressure over the saved samples"),
)

PERCENTILES = (1.0, 5.0, 25.0, 50.0, 75.0, 95.0, 99.0)
PROBABILITIES = (0.5, 0.9, 0.99)


class Peaks:
    """The peak total angle of attack and dynamic pressure, carried in the step loop
    (``Settings.reduce`` of :func:`~sixdof_jax.core.integrate.run`): the maxima of
    ``air_data``'s ``alpha_t`` and ``Q`` over the states a run with ``save_every`` equal to
    the reduction's interval saves (those still running, and the final one), which
    :func:`outcomes` otherwise takes from the saved samples. Use the one instance
    :data:`PEAKS` (a compiled program is keyed by it).

    The loop carries the pair ``(s, u) = (|v_air,B[1:]|, v_air,B[0])`` of the largest angle
    so far, not the angle: ``α_t = atan2(s, u)`` with ``s >= 0`` lies in [0, π], where
    ``α_t > α_t0`` exactly when ``s u0 − u s0 > 0`` (the sign of ``sin(α_t − α_t0)``). The one
    ``atan2``, of the winning pair (:meth:`value`), is the number ``air_data`` gives for that
    state; an ``atan2`` at every step was a fifth of a SIAD step's cost. The dynamic pressure
    is the first RK4 stage's own (XLA merges the two)."""

    def init(self, model, x0, t0):
        z = jnp.asarray(0.0)
        return (z, jnp.asarray(1.0), jnp.asarray(False), jnp.asarray(False),
                jnp.asarray(-jnp.inf))

    def update(self, acc, model, x, t, valid):
        ad = air_data(model, x, t, model.rates)
        s, u = safe_norm(ad.v_air_B[1:]), ad.v_air_B[0]
        ok = (s != 0.0) | (u != 0.0)  # still air: α_t = 0, as safe_atan2 has it, i.e. (0, 1)
        s, u = jnp.where(ok, s, 0.0), jnp.where(ok, u, 1.0)
        s0, u0, seen, nan, Q = acc
        more = valid & (~seen | (s * u0 - u * s0 > 0.0))
        return (jnp.where(more, s, s0), jnp.where(more, u, u0), seen | valid,
                nan | (valid & jnp.isnan(s + u)),  # jnp.maximum would propagate a NaN
                jnp.maximum(Q, jnp.where(valid, ad.fc.Q, -jnp.inf)))

    @staticmethod
    def value(acc):
        """``(alpha_t, Q)``, the peaks, from the carried ``acc`` (-inf where nothing was
        valid, NaN after a NaN angle)."""
        s, u, seen, nan, Q = acc
        a = jnp.where(seen, safe_atan2(s, u), -jnp.inf)
        return jnp.where(nan, jnp.nan, a), Q


PEAKS = Peaks()


def _one(model, traj, t0, r_E0, R_V0E, peaks=None):
    """Outcomes of one (unbatched) trajectory (``peaks``: the accumulator :class:`Peaks`
    carried in the step loop, else None: the peaks taken from the saved samples)."""
    planet = model.planet
    x = traj.x_event
    t = traj.t_event
    R = R_EI(planet, t)
    r_E = R @ x.r_I
    lat, lon, alt = ecef_to_geodetic(planet, r_E)
    v_NED = R_VE(planet, lat, lon) @ v_rel_E(planet, x.r_I, R_IB(x) @ x.v_B, t)
    ne = R_V0E @ (r_E - r_E0)
    eul = euler_rel(planet, x, t)
    if peaks is None:  # peaks over the saved samples: one air-data evaluation per sample
        ad = jax.vmap(lambda xs, ts: air_data(model, xs, ts, model.rates).fc)(traj.x, traj.t)
        valid = traj.valid
        peak_a = jnp.max(jnp.where(valid, ad.alpha_t, -jnp.inf))
        peak_Q = jnp.max(jnp.where(valid, ad.Q, -jnp.inf))
    else:
        peak_a, peak_Q = Peaks.value(peaks)
    hit = traj.status == GROUND_IMPACT
    nan = jnp.nan
    row = dict(
        status=traj.status.astype(float), t_event_s=t, n_steps=traj.n_steps.astype(float),
        n_out_of_range=traj.n_out_of_range.astype(float),
        impact_t_s=jnp.where(hit, t, nan), impact_north_m=jnp.where(hit, ne[0], nan),
        impact_east_m=jnp.where(hit, ne[1], nan),
        final_lat_deg=lat * _R2D, final_lon_deg=lon * _R2D, final_alt_m=alt,
        final_north_m=ne[0], final_east_m=ne[1],
        final_v_N_m_s=v_NED[0], final_v_E_m_s=v_NED[1], final_v_D_m_s=v_NED[2],
        final_speed_m_s=jnp.linalg.norm(v_NED),
        final_roll_deg=eul[0] * _R2D, final_pitch_deg=eul[1] * _R2D, final_yaw_deg=eul[2] * _R2D,
        final_p_deg_s=x.omega_B[0] * _R2D, final_q_deg_s=x.omega_B[1] * _R2D,
        final_r_deg_s=x.omega_B[2] * _R2D,
        peak_alpha_t_deg=peak_a * _R2D, peak_Q_Pa=peak_Q,
    )
    finite = jnp.all(jnp.stack([jnp.isfinite(v) for k, v in row.items()
                                if not k.startswith("impact_")]))
    failed = (traj.status == NONFINITE) | (traj.status == ORACLE_FAILED)
    row["bad"] = (failed | ~finite).astype(float)
    return {k: row[k] for k, _ in OUTCOMES}


def outcomes(model, traj, *, t0, x0_nominal, model_axes=None, peaks=None):
    """Per-sample outcomes of a batched trajectory (call inside ``jit``).

    Arguments:
        model: the model, batched on the leaves ``model_axes`` marks 0.
        traj: a batched :class:`~sixdof_jax.core.integrate.Trajectory`.
        t0: the start time [s].
        x0_nominal: the nominal initial state (unbatched): the origin of north/east.
        model_axes: ``vmap`` ``in_axes`` of ``model`` (``None``: shared).
        peaks: the accumulator of :data:`PEAKS` carried in the step loop (:class:`Peaks`,
            each leaf (B,)); ``None``: the peaks taken from the saved samples.

    Returns:
        ``{column: (B,) array}`` in :data:`OUTCOMES` order.
    """
    planet = model.planet
    r_E0 = R_EI(planet, t0) @ x0_nominal.r_I
    lat0, lon0, _ = ecef_to_geodetic(planet, r_E0)
    R_V0E = R_VE(planet, lat0, lon0)
    return jax.vmap(lambda m, tr, pk: _one(m, tr, t0, r_E0, R_V0E, pk),
                    in_axes=(model_axes, 0, 0))(model, traj, peaks)


def ellipse(xy: np.ndarray, p: float) -> dict:
    """The dispersion ellipse holding probability ``p`` of a bivariate normal fitted to ``xy``.

    For a normal with covariance Σ the region ``dᵀ Σ⁻¹ d <= k²`` holds probability
    ``1 − exp(−k²/2)`` (χ² with 2 degrees of freedom), so ``k = sqrt(−2 ln(1 − p))``; the
    semi-axes are ``k sqrt(λ)`` along the eigenvectors of Σ.

    Returns:
        ``{"p", "k", "center", "semi_major", "semi_minor", "angle_deg", "covariance"}``,
        the angle of the major axis from the first coordinate toward the second.
    """
    xy = np.asarray(xy, dtype=float)
    c = xy.mean(axis=0)
    cov = np.cov(xy.T) if len(xy) > 1 else np.zeros((2, 2))
    lam, vec = np.linalg.eigh(cov)
    k = math.sqrt(-2.0 * math.log(1.0 - p))
    major = vec[:, 1]
    return dict(p=p, k=k, center=c.tolist(), semi_major=k * math.sqrt(max(lam[1], 0.0)),
                semi_minor=k * math.sqrt(max(lam[0], 0.0)),
                angle_deg=math.degrees(math.atan2(major[1], major[0])), covariance=cov.tolist())


def statistics(table: dict[str, np.ndarray], *, percentiles=PERCENTILES,
               probabilities=PROBABILITIES) -> dict:
    """Statistics of a per-sample table over its good samples (``bad == 0``).

    Returns:
        ``{"n_samples", "n_bad", "bad_samples", "events", "columns": {col: {"n", "mean",
        "std", "min", "max", "percentiles": {p: value}}}, "footprint": {"of", "x", "y",
        "ellipses": [...]}}``. The footprint is of the impact points when at least three
        runs hit the ground, else of the final positions; std is the sample standard
        deviation (ddof = 1).
    """
    from sixdof_jax.core.events import EVENTS

    bad = table["bad"].astype(bool)
    good = ~bad
    status = table["status"].astype(int)
    out = dict(n_samples=int(bad.size), n_bad=int(bad.sum()),
               bad_samples=table["sample"][bad].astype(int).tolist() if "sample" in table
               else np.flatnonzero(bad).tolist(),
               events={EVENTS[c]: int((status == c).sum()) for c in np.unique(status)})
    cols = {}
    for k, v in table.items():
        if k in ("sample", "bad", "status"):
            continue
        v = np.asarray(v, dtype=float)[good]
        v = v[np.isfinite(v)]
        if v.size == 0:
            cols[k] = dict(n=0)
            continue
        q = np.percentile(v, percentiles)  # one partition for all of them
        cols[k] = dict(n=int(v.size), mean=float(v.mean()),
                       std=float(v.std(ddof=1)) if v.size > 1 else 0.0,
                       min=float(v.min()), max=float(v.max()),
                       percentiles={f"{p:g}": float(x) for p, x in zip(percentiles, q)})
    out["columns"] = cols
    hit = good & np.isfinite(table["impact_north_m"])
    which, sel = ("impact", hit) if hit.sum() >= 3 else ("final", good)
    xy = np.stack([table[f"{which}_north_m"][sel], table[f"{which}_east_m"][sel]], axis=1)
    out["footprint"] = dict(of=which, x=f"{which}_north_m", y=f"{which}_east_m",
                            n=int(sel.sum()),
                            ellipses=[ellipse(xy, p) for p in probabilities]
                            if sel.sum() >= 2 else [])
    return out
