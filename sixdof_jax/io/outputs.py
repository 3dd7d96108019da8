"""Trajectory outputs: a table of named, unit-carrying columns, a CSV file and a JSON summary.

:func:`trajectory_table` turns a :class:`~sixdof_jax.core.integrate.Trajectory` and its
:class:`~sixdof_jax.core.model.Model` into columns (numpy arrays, one value per saved sample),
computed with one ``jax.vmap`` over the samples. Every column name ends in its unit; the list,
with frames and sign conventions, is :data:`COLUMNS` and ``docs/outputs.md``.

The aero coefficients and loads are those the oracle returned at each saved state (for the
frozen scheme, the ones the step starting there used); the loads are
``F_B = Q S [−C_A, C_Y, −C_N]`` and ``M_B = Q S L_axes ⊙ [C_LL, C_M, C_LN]`` with the dynamic
pressure at the sample.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax.aero.base import loads_B
from sixdof_jax.aero.models import NoAero
from sixdof_jax.core.airdata import air_data
from sixdof_jax.core.events import Event
from sixdof_jax.core.propulsion import PropelledVehicle
from sixdof_jax.env.planet import R_EI, R_VE
from sixdof_jax.env.kinematics import euler_rel, v_rel_E
from sixdof_jax.io.ranges import range_components, start_azimuth

__all__ = ["COLUMNS", "column_names", "trajectory_table", "table_program", "table_arguments",
           "table_from_columns", "event_trajectory", "ends_at_ground", "append_rows",
           "write_csv", "summary", "write_summary"]

_R2D = 180.0 / math.pi

#: (name, description) of every column, in CSV order. Frames: I = ECI, E = ECEF (= I at
#: t = 0), NED = local vertical below the vehicle, B = body (x forward, y right, z down).
COLUMNS: tuple[tuple[str, str], ...] = (
    ("t_s", "time since epoch"),
    ("x_I_m", "CG position in ECI, x"),
    ("y_I_m", "CG position in ECI, y"),
    ("z_I_m", "CG position in ECI, z (north)"),
    ("x_E_m", "CG position in ECEF, x (0 deg longitude)"),
    ("y_E_m", "CG position in ECEF, y"),
    ("z_E_m", "CG position in ECEF, z (north)"),
    ("lat_deg", "geodetic latitude (0 on a flat Earth)"),
    ("lon_deg", "longitude (0 on a flat Earth)"),
    ("alt_m", "height above the ellipsoid (above the ground plane on a flat Earth)"),
    ("v_N_m_s", "Earth-relative velocity, north component"),
    ("v_E_m_s", "Earth-relative velocity, east component"),
    ("v_D_m_s", "Earth-relative velocity, down component"),
    ("roll_deg", "3-2-1 Euler roll of B relative to local NED"),
    ("pitch_deg", "3-2-1 Euler pitch of B relative to local NED"),
    ("yaw_deg", "3-2-1 Euler yaw (heading) of B relative to local NED, (-180, 180]"),
    ("p_deg_s", "inertial body rate about x_B"),
    ("q_deg_s", "inertial body rate about y_B"),
    ("r_deg_s", "inertial body rate about z_B"),
    ("V_m_s", "air-relative speed"),
    ("mach", "Mach number V/a"),
    ("Q_Pa", "dynamic pressure rho V^2 / 2"),
    ("rho_kg_m3", "air density"),
    ("a_m_s", "speed of sound"),
    ("p_Pa", "static pressure"),
    ("T_K", "air temperature"),
    ("alpha_deg", "angle of attack atan2(w, u), air-relative velocity in B"),
    ("beta_deg", "sideslip asin(v / V)"),
    ("alpha_t_deg", "total angle of attack acos(u / V)"),
    ("C_A", "axial force coefficient (positive aft)"),
    ("C_Y", "side force coefficient (+y_B)"),
    ("C_N", "normal force coefficient (positive along -z_B)"),
    ("C_LL", "rolling moment coefficient about the CG"),
    ("C_M", "pitching moment coefficient about the CG"),
    ("C_LN", "yawing moment coefficient about the CG"),
    ("F_x_B_N", "aerodynamic force along x_B"),
    ("F_y_B_N", "aerodynamic force along y_B"),
    ("F_z_B_N", "aerodynamic force along z_B"),
    ("M_x_B_Nm", "aerodynamic moment about the CG, x_B"),
    ("M_y_B_Nm", "aerodynamic moment about the CG, y_B"),
    ("M_z_B_Nm", "aerodynamic moment about the CG, z_B"),
    ("flight_path_deg", "flight-path angle of the Earth-relative velocity above the horizontal"),
    ("azimuth_deg", "azimuth (heading) of the Earth-relative velocity from north, [0, 360)"),
    ("downrange_m", "ground distance from the first sample along its initial azimuth"),
    ("crossrange_m", "ground distance from the first sample, right of its initial azimuth"),
    ("n_x_B", "aerodynamic load factor along x_B, F_x_B / (m g_n)"),
    ("n_y_B", "aerodynamic load factor along y_B, F_y_B / (m g_n)"),
    ("n_z_B", "aerodynamic load factor along z_B, F_z_B / (m g_n)"),
    ("phi_a_deg", "aerodynamic roll angle atan2(v, w) of the air-relative velocity in B"),
    ("mu_Pa_s", "dynamic viscosity of the air (Sutherland's law)"),
    ("Re", "Reynolds number rho V L / mu on the reference length L"),
)

#: standard gravity g_n [m/s^2] (CGPM 1901): the load factors' unit
G_N = 9.80665


def column_names() -> list[str]:
    """The column names, in CSV order."""
    return [c for c, _ in COLUMNS]


def _ground(model, x, t):
    """``(ground point, v_NED, 3-2-1 Euler angles [rad], air data)`` of one state; the ground
    point is (north, east) [m] on a flat planet, else (lat, lon) [rad]."""
    planet = model.planet
    ad = air_data(model, x, t, model.rates)
    v_NED = R_VE(planet, ad.lat, ad.lon) @ v_rel_E(planet, x.r_I, ad.v_I, t)
    point = (x.r_I[0], x.r_I[1]) if planet.is_flat else (ad.lat, ad.lon)  # flat: I = E = NED
    return point, v_NED, euler_rel(planet, x, t), ad


def _origin(model, x, t):
    """The start of the ranges: the first sample's ground point and initial azimuth ψ0."""
    point, v_NED, eul, _ = _ground(model, x, t)
    return point, start_azimuth(v_NED, eul[2])


def _sample(model, x, t, C, origin):
    """All columns at one saved sample (scalars), as a dict."""
    planet, veh = model.planet, model.vehicle
    point, v_NED, eul, ad = _ground(model, x, t)
    r_E = R_EI(planet, t) @ x.r_I
    eul = eul * _R2D
    w = x.omega_B * _R2D
    F, M = loads_B(C, ad.fc.Q, veh.S_m2, veh.L_axes_m)
    fc, air = ad.fc, ad.air
    vals = [
        t, x.r_I[0], x.r_I[1], x.r_I[2], r_E[0], r_E[1], r_E[2],
        ad.lat * _R2D, ad.lon * _R2D, ad.alt, v_NED[0], v_NED[1], v_NED[2],
        eul[0], eul[1], eul[2], w[0], w[1], w[2],
        fc.V, fc.mach, fc.Q, air.rho, air.a, air.p, air.T,
        fc.alpha * _R2D, fc.beta * _R2D, fc.alpha_t * _R2D,
        C[0], C[1], C[2], C[3], C[4], C[5],
        F[0], F[1], F[2], M[0], M[1], M[2],
    ]
    # flight-path angle and azimuth of the Earth-relative velocity; the ranges from the start
    v_h = jnp.hypot(v_NED[0], v_NED[1])
    down, cross = range_components(planet, origin[1], origin[0], point)
    # the specific force an accelerometer at the CG reads: aerodynamic plus thrust (a motor)
    F_T = veh.thrust_loads(t, ad)[0] if isinstance(veh, PropelledVehicle) else 0.0
    n_B = (F + F_T) / (veh.mass(t) * G_N)
    v, w = ad.v_air_B[1], ad.v_air_B[2]
    azi = jnp.mod(jnp.arctan2(v_NED[1], v_NED[0]) * _R2D, 360.0)
    vals += [
        jnp.arctan2(-v_NED[2], v_h) * _R2D, jnp.where(azi >= 360.0, azi - 360.0, azi),
        down, cross, n_B[0], n_B[1], n_B[2], jnp.arctan2(v, w) * _R2D, air.mu, fc.Re,
    ]
    return {name: jnp.asarray(v, dtype=float) for (name, _), v in zip(COLUMNS, vals)}


# LLVM -O0: the table runs once over a few hundred samples, so machine-code quality is
# irrelevant and the compile (a second one after propagate's, on a cold cache) takes about
# half as long; results are the same (HLO optimizations and float semantics are unchanged);
# and the older fusion emitters (SCALAR_PROGRAM_OPTIONS: why)
#: the table runs once per call on one trajectory's samples: compiled quickly rather than well
#: (LLVM level 0, XLA:CPU's older scalar emitters), it is still milliseconds to run
TABLE_OPTIONS = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}


@functools.partial(jax.jit, compiler_options=TABLE_OPTIONS)
def table_program(model, xs, ts, Cs):
    """The compiled table: :data:`COLUMNS` for samples ``xs`` at ``ts`` with coefficients
    ``Cs``, under the model of :func:`table_arguments`."""
    origin = _origin(model, jax.tree.map(lambda a: a[0], xs), ts[0])
    return jax.vmap(lambda x, t, C: _sample(model, x, t, C, origin))(xs, ts, Cs)


def _table_model(model):
    """The model with the static choices the table does not read fixed to one value.

    The table takes the coefficients from the trajectory and uses neither the aero model, nor
    the gravity model, nor the rate convention (only the nondimensional rates depend on it,
    and they are not columns). Fixing them lets one compiled table serve every model with the
    same planet shape, atmosphere and wind (a compile costs seconds on a small CPU), and keeps
    an oracle callback out of the trace.
    """
    planet = model.planet
    gravity = "uniform" if planet.is_flat else "J2"
    return dataclasses.replace(model, aero=NoAero(), rates="air",
                               planet=dataclasses.replace(planet, gravity=gravity))


#: the table program's output structure
TABLE_LIKE = {name: 0.0 for name, _ in COLUMNS}


def table_arguments(model, xs, ts, Cs) -> tuple:
    """The arguments of :func:`table_program` for samples of a run of ``model``."""
    return (_table_model(model), xs, ts, Cs)


def table_from_columns(cols, traj, *, valid_only: bool = True) -> dict[str, np.ndarray]:
    """The program's columns as numpy arrays, the samples after the event dropped unless
    ``valid_only`` is False."""
    out = {name: np.asarray(cols[name]) for name, _ in COLUMNS}
    if valid_only:
        keep = np.asarray(traj.valid, dtype=bool)
        out = {k: v[keep] for k, v in out.items()}
    return out


def trajectory_table(traj, model, *, valid_only: bool = True,
                     event_row: bool = False) -> dict[str, np.ndarray]:
    """Columns of :data:`COLUMNS` for every saved sample of an (unbatched) trajectory.

    Arguments:
        traj: a :class:`~sixdof_jax.core.integrate.Trajectory` from ``propagate``.
        model: the :class:`~sixdof_jax.core.model.Model` it was run with.
        valid_only: drop the samples after the event that ended the run (``traj.valid``).
        event_row: for a run that hit the ground, end the table with the impact point
            (``traj.x_event`` at ``traj.t_event``, :func:`event_trajectory`), as ``sixdof run``
            does.

    Returns:
        ``{name: (n,) float array}`` in :data:`COLUMNS` order.
    """
    if np.ndim(traj.t) != 1:
        raise ValueError(f"trajectory_table takes one trajectory; traj.t has shape "
                         f"{np.shape(traj.t)} (index a batched one first)")
    cols = table_program(*table_arguments(model, traj.x, traj.t, traj.C))
    table = table_from_columns(cols, traj, valid_only=valid_only)
    if event_row and ends_at_ground(traj):
        table = append_rows(table, trajectory_table(event_trajectory(traj), model))
    return table


def ends_at_ground(traj) -> bool:
    """Whether an (unbatched, concrete) run ended at ground impact."""
    return Event.of(traj.status) == Event.GROUND_IMPACT


def event_trajectory(traj):
    """A trajectory of the same shapes as ``traj`` whose one valid sample is the event state
    (``x_event`` at ``t_event``), its first sample kept as the start of the ranges
    (``downrange_m``, ``crossrange_m``): its table is the event's row. Same shapes, so the
    compiled table program that served ``traj`` serves it. The coefficients are the last
    sample's (those the impact step held, in the frozen scheme)."""
    n = np.shape(traj.t)[0]
    first = np.arange(n) == 0

    def rows(a, e):  # jnp on the run's own arrays: placed as they are (no new compile)
        keep = first.reshape((n,) + (1,) * (jnp.ndim(a) - 1))
        return jnp.where(keep, a, jnp.broadcast_to(e, jnp.shape(a)))

    x = jax.tree.map(rows, traj.x, traj.x_event)
    return dataclasses.replace(traj, t=rows(traj.t, traj.t_event), x=x,
                               C=rows(traj.C, traj.C[-1]), valid=np.arange(n) == 1)


def append_rows(table: dict[str, np.ndarray], more: dict[str, np.ndarray]):
    """``table`` with the rows of ``more`` (same columns) after its own."""
    return {k: np.concatenate([np.asarray(v), np.asarray(more[k])]) for k, v in table.items()}


def write_csv(path: str | Path, table: dict[str, np.ndarray]) -> Path:
    """Write a table (``{name: array}``) as CSV with a header row, full double precision."""
    path = Path(path)
    names = list(table)
    data = np.column_stack([np.asarray(table[k], dtype=float) for k in names])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow([repr(float(v)) for v in row])
    return path


def summary(traj, model, *, name: str = "", description: str = "", wall_time_s=None,
            table: dict[str, np.ndarray] | None = None,
            event_table: dict[str, np.ndarray] | None = None, **extra: Any) -> dict[str, Any]:
    """A JSON-ready summary of a run.

    Keys: ``case``, ``description``, ``event`` (one of
    :data:`~sixdof_jax.core.events.EVENTS`), ``t_event_s``, ``t_end_s``, ``n_steps`` (accepted
    steps), ``n_samples`` (valid rows), ``n_out_of_range`` (steps whose aero was evaluated
    outside its range), ``wall_time_s`` (if given), ``final`` (the last valid row: the final
    state in the CSV's columns and units; NaN where the table has no row), ``event_state``
    (the state at the event in the same columns, with ``north_m``/``east_m`` on a flat planet:
    for a ground impact the impact point, the one row of ``event_table`` or of the table of
    :func:`event_trajectory`; for any other event the last row), ``columns`` (column names)
    and any ``extra``. Any finite or non-finite value is summarized without
    raising (the caller writes the run's outputs beside it; :func:`write_summary` writes
    non-finite floats as null).
    """
    table = trajectory_table(traj, model) if table is None else table
    final = {k: _last(v) for k, v in table.items()}
    event = final
    if ends_at_ground(traj):
        if event_table is None:
            event_table = trajectory_table(event_trajectory(traj), model)
        event = {k: _last(v) for k, v in event_table.items()}
    event = dict(event)
    if model is not None and model.planet.is_flat:  # I = E = NED: north, east are x, y
        event.update(north_m=event.get("x_E_m", math.nan), east_m=event.get("y_E_m", math.nan))
    out = {
        "case": name,
        "description": description,
        "event": Event.of(traj.status).label,
        "t_event_s": float(traj.t_event),
        "t_end_s": float(traj.t_end),
        "n_steps": int(traj.n_steps),
        "n_samples": int(len(table.get("t_s", ()))),
        "n_out_of_range": int(traj.n_out_of_range),
        "wall_time_s": None if wall_time_s is None else float(wall_time_s),
        "final": final,
        "event_state": event,
        "columns": list(table),
    }
    out.update(extra)
    return out


def _last(column) -> float:
    """The last value of a column as a float (NaN for an empty column)."""
    a = np.asarray(column, dtype=float).reshape(-1)
    return float(a[-1]) if a.size else math.nan


def write_summary(path: str | Path, summ: dict[str, Any]) -> Path:
    """Write a summary dict as JSON (non-finite floats as null)."""
    path = Path(path)

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    path.write_text(json.dumps(clean(summ), indent=2) + "\n")
    return path
