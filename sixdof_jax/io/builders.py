"""Case-file builders: each table of a case file turned into the object it describes.

A builder takes one :class:`~sixdof_jax.io.reader.Table` and returns a model object. The
tables with a ``model`` key (``[planet]``, ``[atmosphere]``, ``[wind]``, ``[aero]``) dispatch
through a registry, so a new model is one registered function, in the manner of brax's
``register_environment``::

    @register("aero", "my_model", keys=["C_X"])
    def _my_model(t):
        return MyModel(C_X=f64(t.number("C_X", required=True)))

``keys`` are the table keys the model accepts besides ``model`` (anything else is an
"unknown key" error with a hint). Vehicle validation is :meth:`Vehicle.create`'s alone; this
module maps its errors onto the case file's keys. The schema, table by table: ``docs/cases.md``.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np

from sixdof_jax import aero as _aero
from sixdof_jax.core.integrate import FREEZES, MAX_STEPS, SCHEMES
from sixdof_jax.core.state import State
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.core.vehicle import Vehicle, VehicleError
from sixdof_jax.env import wind as _wind
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.planet import G0, Planet
from sixdof_jax.io.reader import DEG, FT_M, SLUG_FT2, SLUG_KG, Table, f64
from sixdof_jax.io.range_terms import RANGE_CASE_KEYS, range_terms

__all__ = ["register", "registered", "build", "vehicle", "aero", "integration", "initial",
           "RATES", "OMEGA_FRAMES", "ATTITUDES", "MAX_SPEED_M_S"]

RATES = ("air", "inertial")
OMEGA_FRAMES = ("inertial", "relative")
ATTITUDES = ("quaternion", "euler")

_WGS84 = Planet()  # the defaults of the WGS-84 planet (float fields)

#: the largest initial Earth-relative speed a case may give [m/s]: above the fastest meteoroid
#: entry (about 72 km/s) and far below where Newton's mechanics, which the EOM are, fails
#: (v^2/c^2 = 1e-7 here)
MAX_SPEED_M_S = 1.0e5


class _Builder(NamedTuple):
    fn: Callable[[Table], Any]
    keys: tuple[str, ...]


_REGISTRY: dict[str, dict[str, _Builder]] = {"planet": {}, "atmosphere": {}, "wind": {},
                                              "aero": {}}
_DEFAULT_MODEL = {"planet": "wgs84", "atmosphere": "us76", "wind": "none", "aero": "none"}


def register(table: str, name: str, *, keys=()):
    """Decorator: register ``fn(t: Table) -> object`` as ``model = name`` of ``[table]``."""
    if table not in _REGISTRY:
        raise ValueError(f"no registry for table {table!r}; registries: {', '.join(_REGISTRY)}")

    def deco(fn):
        _REGISTRY[table][name] = _Builder(fn, tuple(keys))
        return fn

    return deco


def registered(table: str) -> tuple[str, ...]:
    """The model names registered for ``table``, in registration order."""
    return tuple(_REGISTRY[table])


def build(table: str, t: Table, *, extra=(), required: bool = False):
    """Build ``[table]`` by its ``model`` key; ``extra`` keys are allowed beside the model's."""
    model = t.string("model", default=None if required else _DEFAULT_MODEL[table],
                     choices=registered(table))
    b = _REGISTRY[table][model]
    t.allow(["model", *b.keys, *extra], context=f" for {table} model {model!r}")
    return b.fn(t)


# ---------------------------------------------------------------------------------------------
# [vehicle]

_VEHICLE_KEYS = {  # Vehicle.create argument -> its case-file spellings {key: scale to SI}
    "m_kg": {"m_kg": 1.0, "m_slug": SLUG_KG},
    "I_B_kg_m2": {"I_B_kg_m2": 1.0, "I_B_slug_ft2": SLUG_FT2},
    "S_m2": {"S_m2": 1.0, "S_ft2": FT_M**2},
    "L_m": {"L_m": 1.0, "L_ft": FT_M},
    "b_m": {"b_m": 1.0, "b_ft": FT_M},
    "c_m": {"c_m": 1.0, "c_ft": FT_M},
    "m_dry_kg": {"m_dry_kg": 1.0, "m_dry_slug": SLUG_KG},
    "I_dry_B_kg_m2": {"I_dry_B_kg_m2": 1.0, "I_dry_B_slug_ft2": SLUG_FT2},
}
VEHICLE_KEYS = [k for spellings in _VEHICLE_KEYS.values() for k in spellings] + [
    "mdot_kg_s", "Idot_B_kg_m2_s", "t_ref_s"]


def vehicle(t: Table) -> Vehicle:
    """``[vehicle]``: parse and convert units here; every physical check is Vehicle.create's."""
    t.allow(VEHICLE_KEYS)
    what = {"m_kg": "mass", "I_B_kg_m2": "inertia", "S_m2": "reference area",
            "L_m": "reference length"}
    args, used = {}, {}
    for arg, spellings in _VEHICLE_KEYS.items():
        required = arg in what
        if arg in ("I_B_kg_m2", "I_dry_B_kg_m2"):
            k, v = t.array_alternatives(spellings, [(3,), (3, 3)], required=arg in what,
                                        what="inertia")
        else:
            k, v = t.alternatives(spellings, required=required, what=what.get(arg, "value"),
                                  positive=True)
        args[arg], used[arg] = v, k
    args["mdot_kg_s"] = t.number("mdot_kg_s", default=0.0)
    args["Idot_B_kg_m2_s"] = (t.array("Idot_B_kg_m2_s", [(3,), (3, 3)])
                              if t.has("Idot_B_kg_m2_s") else None)
    args["t_ref_s"] = t.number("t_ref_s", default=0.0)
    used.update(mdot_kg_s="mdot_kg_s", Idot_B_kg_m2_s="Idot_B_kg_m2_s", t_ref_s="t_ref_s")
    try:
        return Vehicle.create(**args)
    except VehicleError as e:
        raise t.error(used.get(e.arg) or e.arg, e.msg) from None


# ---------------------------------------------------------------------------------------------
# [planet]

_RADIUS = {"radius_m": 1.0, "radius_ft": FT_M}


@register("planet", "wgs84", keys=[*_RADIUS, "flattening", "mu_m3_s2", "J2", "omega_rad_s",
                                   "gravity"])
def _planet_wgs84(t: Table) -> Planet:
    return _round_planet(t, ellipsoid=True)


@register("planet", "sphere", keys=[*_RADIUS, "mu_m3_s2", "J2", "omega_rad_s", "gravity"])
def _planet_sphere(t: Table) -> Planet:
    return _round_planet(t, ellipsoid=False)


@register("planet", "flat", keys=["g0_m_s2"])
def _planet_flat(t: Table) -> Planet:
    g0 = t.number("g0_m_s2", default=G0, positive=True)
    return Planet(a_m=f64(0.0), f=f64(0.0), mu_m3_s2=f64(0.0), J2=f64(0.0),
                  omega_rad_s=f64(0.0), g0_m_s2=f64(g0), shape="flat", gravity="uniform")


@register("planet", "pseudo_flat", keys=[*_RADIUS, "g0_m_s2"])
def _planet_pseudo_flat(t: Table) -> Planet:
    """The paper's non-rotating sphere of radius 1e9 m with μ = g0 R² (cross-code check)."""
    _, R = t.alternatives(_RADIUS, positive=True)
    R = 1.0e9 if R is None else R
    g0 = t.number("g0_m_s2", default=G0, positive=True)
    return Planet(a_m=f64(R), f=f64(0.0), mu_m3_s2=f64(g0 * R * R), J2=f64(0.0),
                  omega_rad_s=f64(0.0), g0_m_s2=f64(g0), shape="ellipsoid", gravity="point")


def _round_planet(t: Table, ellipsoid: bool) -> Planet:
    _, R = t.alternatives(_RADIUS, positive=True)
    R = float(_WGS84.a_m) if R is None else R
    f = t.number("flattening", default=float(_WGS84.f), nonneg=True) if ellipsoid else 0.0
    if f >= 1.0:
        raise t.error("flattening", f"must be in [0, 1), got {f!r}")
    mu = t.number("mu_m3_s2", default=float(_WGS84.mu_m3_s2), positive=True)
    J2 = t.number("J2", default=float(_WGS84.J2) if ellipsoid else 0.0)
    omega = t.number("omega_rad_s", default=float(_WGS84.omega_rad_s) if ellipsoid else 0.0)
    gravity = t.string("gravity", default="J2" if J2 != 0.0 else "point",
                       choices=("point", "J2"))
    if gravity == "point" and t.has("J2") and J2 != 0.0:
        raise t.error("J2", f"= {J2!r} is ignored by gravity = 'point'; drop it or set "
                            "gravity = 'J2'")
    return Planet(a_m=f64(R), f=f64(f), mu_m3_s2=f64(mu), J2=f64(J2), omega_rad_s=f64(omega),
                  g0_m_s2=f64(G0), shape="ellipsoid", gravity=gravity)


# ---------------------------------------------------------------------------------------------
# [atmosphere]

_GAS = ["gamma", "R_J_kgK"]


def _gas(t: Table, model: str, need_pT: bool) -> Atmosphere:
    base = Atmosphere()  # float defaults of every field
    gamma = t.number("gamma", default=float(base.gamma), positive=True)
    R = t.number("R_J_kgK", default=float(base.R_J_kgK), positive=True)
    p = t.number("p_Pa", default=float(base.p0_Pa), required=need_pT, positive=True)
    T = t.number("T_K", default=float(base.T0_K), required=need_pT, positive=True)
    H = t.number("H_m", default=float(base.H_m), positive=True)
    return Atmosphere(model=model, p0_Pa=f64(p), T0_K=f64(T), H_m=f64(H), gamma=f64(gamma),
                      R_J_kgK=f64(R))


@register("atmosphere", "us76", keys=_GAS)
def _atmosphere_us76(t: Table) -> Atmosphere:
    return _gas(t, "us76", need_pT=False)


@register("atmosphere", "constant", keys=["p_Pa", "T_K", *_GAS])
def _atmosphere_constant(t: Table) -> Atmosphere:
    return _gas(t, "constant", need_pT=True)


@register("atmosphere", "exponential", keys=["p_Pa", "T_K", "H_m", *_GAS])
def _atmosphere_exponential(t: Table) -> Atmosphere:
    return _gas(t, "exponential", need_pT=False)


# ---------------------------------------------------------------------------------------------
# [wind]

_V_NED = {"v_NED_m_s": 1.0, "v_NED_ft_s": FT_M}


@register("wind", "none")
def _wind_none(t: Table):
    return _wind.NoWind()


@register("wind", "steady", keys=[*_V_NED])
def _wind_steady(t: Table):
    _, v0 = t.array_alternatives(_V_NED, [(3,)], required=True, what="wind velocity")
    return _wind.SteadyWind(v_NED_m_s=f64(v0))


@register("wind", "linear_shear", keys=[*_V_NED, "dv_dh_NED_1_s", "h_ref_m", "h_ref_ft"])
def _wind_linear_shear(t: Table):
    _, v0 = t.array_alternatives(_V_NED, [(3,)], required=True, what="wind velocity")
    if not t.has("dv_dh_NED_1_s"):
        raise t.error("dv_dh_NED_1_s", "missing required key (shear gradient, 1/s)")
    dvdh = t.array("dv_dh_NED_1_s", [(3,)])
    _, h_ref = t.alternatives({"h_ref_m": 1.0, "h_ref_ft": FT_M})
    return _wind.LinearShearWind(v0_NED_m_s=f64(v0), dv_dh_NED_1_s=f64(dvdh),
                                 h_ref_m=f64(0.0 if h_ref is None else h_ref))


@register("wind", "profile", keys=["h_m", "h_ft", *_V_NED])
def _wind_profile(t: Table):
    hk, h_tab = t.array_alternatives({"h_m": 1.0, "h_ft": FT_M}, [(-1,)], required=True,
                                     what="profile altitudes")
    n = h_tab.shape[0]
    if n < 2:
        raise t.error(hk, f"needs at least 2 altitudes, got {n}")
    if not np.all(np.diff(h_tab) > 0):
        raise t.error(hk, f"must be strictly increasing, got {t.data[hk]!r}")
    _, v_tab = t.array_alternatives(_V_NED, [(n, 3)], required=True,
                                    what="profile wind velocities")
    return _wind.ProfileWind(h_m=f64(h_tab), v_NED_m_s=f64(v_tab))


# ---------------------------------------------------------------------------------------------
# [aero]

_CONSTANT = ["C_A", "C_Y", "C_N", "C_LL", "C_M", "C_LN"]
_DAMPING = ["C_lp", "C_mq", "C_nr"]


@register("aero", "none")
def _aero_none(t: Table):
    return _aero.NoAero()


@register("aero", "constant", keys=_CONSTANT)
def _aero_constant(t: Table):
    return _aero.BodyCoefficients(C=f64([t.number(k, default=0.0) for k in _CONSTANT]))


@register("aero", "drag", keys=["C_D"])
def _aero_drag(t: Table):
    return _aero.DragCoefficient(C_D=f64(t.number("C_D", required=True)))


@register("aero", "damping", keys=_DAMPING)
def _aero_damping(t: Table):
    return _aero.DampingDerivatives(**{k: f64(t.number(k, required=True)) for k in _DAMPING})


@register("aero", "surrogate", keys=["name", "params"])
def _aero_surrogate(t: Table):
    from oracles.surrogates import SURROGATES

    name = t.string("name", choices=tuple(SURROGATES))
    sur = _aero.Surrogate.default(name)
    pt = (t.table("params", "an inline table of parameter overrides")
          or Table(t.source, f"{t.name}.params", {}))
    over = pt.data
    fields = type(sur.params)._fields
    pt.allow(fields, context=f" for surrogate {name!r}")
    changes = {}
    for k in over:
        default = np.asarray(getattr(sur.params, k), dtype=float)
        if default.shape == ():
            changes[k] = f64(pt.number(k, required=True))
        else:
            changes[k] = f64(pt.array(k, [default.shape]))
    return _aero.Surrogate(params=sur.params._replace(**changes), name=name)


@register("aero", "aeroballistic", keys=["C_X0", "C_X2", "C_Na", "C_ma", "C_mq", "C_lp",
                                         "C_ma3", "C_npa", "mach", *RANGE_CASE_KEYS])
def _aero_aeroballistic(t: Table):
    kw = {k: f64(t.number(k, default=0.0)) for k in ("C_X2", "C_Na", "C_ma", "C_mq", "C_lp",
                                                       "C_ma3", "C_npa")}
    kw.update(range_terms(t))  # sixdof_jax/io/range_terms.py: each off unless given
    if t.has("mach"):
        mach = t.array("mach", [(-1,)])
        if mach.shape[0] < 2 or not np.all(np.diff(mach) > 0):
            raise t.error("mach", f"must be at least 2 strictly increasing Mach numbers, got "
                                  f"{t.data['mach']!r}")
        if not t.has("C_X0"):
            raise t.error("C_X0", "missing required key (one value per Mach number)")
        C_X0 = t.array("C_X0", [(mach.shape[0],)])
        return _aero.Aeroballistic(C_X0=f64(C_X0), mach=f64(mach), **kw)
    return _aero.Aeroballistic(C_X0=f64(t.number("C_X0", required=True)), **kw)


def aero(t: Table):
    """``[aero]``: one model, or ``[[aero.terms]]`` summed; returns ``(model, rates)``."""
    rates = t.string("rates", default="air", choices=RATES)
    if t.has("terms"):
        t.allow(["terms", "rates"], context=" (with [[aero.terms]], put each model's keys "
                                            "in its term)")
        terms = t.data["terms"]
        if not isinstance(terms, list) or not terms or not all(isinstance(x, dict)
                                                               for x in terms):
            raise t.error("terms", "must be a non-empty array of tables ([[aero.terms]])")
        models = [build("aero", Table(t.source, f"aero.terms.{i}", d), required=True)
                  for i, d in enumerate(terms)]
        return _aero.Sum(terms=tuple(models)), rates
    return build("aero", t, extra=["rates"]), rates


# ---------------------------------------------------------------------------------------------
# [integration], [initial]


def integration(t: Table) -> dict[str, Any]:
    """``[integration]``: step, stop, scheme, attitude, epoch and ground-stop settings."""
    t.allow(["dt_s", "t_final_s", "n_steps", "save_every", "scheme", "attitude", "t0_s",
             "stop_alt_m", "stop_alt_ft", "freeze"])
    dt = t.number("dt_s", required=True, positive=True)
    t0 = t.number("t0_s", default=0.0)
    save_every = t.number("save_every", default=1, integer=True)
    if save_every < 1:
        raise t.error("save_every", f"must be a positive integer, got {save_every!r}")
    if t.has("t_final_s") == t.has("n_steps"):
        raise t.error("t_final_s | n_steps", "give exactly one of t_final_s (stop time, s) "
                                            "and n_steps")
    if t.has("n_steps"):
        n_steps = t.number("n_steps", integer=True)
        if not 1 <= n_steps <= MAX_STEPS:
            raise t.error("n_steps", f"must be an integer in [1, {MAX_STEPS}] (the step "
                                     f"counter is 32-bit), got {n_steps!r}")
        if n_steps % save_every:
            raise t.error("n_steps", f"= {n_steps} is not a multiple of save_every = "
                                     f"{save_every}")
        t_final = None
    else:
        t_final = t.number("t_final_s")
        if not t_final > t0:
            raise t.error("t_final_s", f"must be > t0_s = {t0!r}, got {t_final!r}")
        n = (t_final - t0) / dt
        if not n <= MAX_STEPS:
            raise t.error("t_final_s", f"(t_final_s - t0_s) / dt_s = {n:.6g} steps; at most "
                                       f"{MAX_STEPS} (the step counter is 32-bit): raise "
                                       f"dt_s or lower t_final_s")
        n = max(1, math.ceil(n - 1e-9))
        n_steps = -(-n // save_every) * save_every
    scheme = t.string("scheme", default="frozen", choices=SCHEMES)
    attitude = t.string("attitude", default="quaternion", choices=ATTITUDES)
    # what a frozen step holds (docs/cfd.md): the paper's coefficients, or FUN3D 6DOF's loads
    freeze = t.string("freeze", default="coefficients", choices=FREEZES)
    present = [k for k in ("stop_alt_m", "stop_alt_ft") if t.has(k)]
    if len(present) > 1:
        raise t.error(None, "give one of stop_alt_m, stop_alt_ft, not both")
    stop = 0.0
    if present:
        k = present[0]
        v = t.data[k]
        if isinstance(v, str):
            if v != "none":
                raise t.error(k, f"must be a height or \"none\", got {v!r}")
            stop = None
        else:
            stop = t.number(k, scale=1.0 if k == "stop_alt_m" else FT_M)
    return dict(dt=dt, t0=t0, save_every=save_every, n_steps=int(n_steps), t_final=t_final,
                scheme=scheme, attitude=attitude, stop_alt_m=stop, freeze=freeze)



def initial(t: Table, planet: Planet, integ: dict, make_state=None) -> State:
    """``[initial]``: position, Earth-relative velocity, attitude and rates -> a State."""
    flat = planet.is_flat
    pos = ["north_m", "north_ft", "east_m", "east_ft"] if flat else ["lat_deg", "lon_deg"]
    t.allow([*pos, "alt_m", "alt_ft", "v_NED_m_s", "v_NED_ft_s", "speed_m_s", "speed_ft_s",
             "flight_path_deg", "azimuth_deg", "euler_deg", "roll_deg", "pitch_deg",
             "yaw_deg", "omega_B_deg_s", "omega_B_rad_s", "omega_frame"],
            context=" on a flat planet (position is north/east)" if flat else "")
    if flat:
        _, north = t.alternatives({"north_m": 1.0, "north_ft": FT_M})
        _, east = t.alternatives({"east_m": 1.0, "east_ft": FT_M})
        north, east, lat, lon = north or 0.0, east or 0.0, 0.0, 0.0
    else:
        lat = t.number("lat_deg", required=True, lo=-90.0, hi=90.0)
        lon = t.number("lon_deg", required=True)
        north = east = 0.0
    ak, alt = t.alternatives({"alt_m": 1.0, "alt_ft": FT_M}, required=True, what="altitude")
    stop = integ["stop_alt_m"]
    if stop is not None and alt < stop:
        raise t.error(ak, f"initial height {alt!r} m is below [integration] stop_alt = "
                             f"{stop!r} m: the run would end at once")

    vk, v_NED = t.array_alternatives({"v_NED_m_s": 1.0, "v_NED_ft_s": FT_M}, [(3,)])
    sk, speed = t.alternatives({"speed_m_s": 1.0, "speed_ft_s": FT_M}, nonneg=True)
    angles_given = t.has("flight_path_deg") or t.has("azimuth_deg")
    if vk is not None and (sk is not None or angles_given):
        raise t.error(vk, "give the velocity either as v_NED or as speed + flight_path_deg + "
                          "azimuth_deg, not both")
    if vk is None:
        if sk is None:
            raise t.error("v_NED_m_s | v_NED_ft_s | speed_m_s | speed_ft_s",
                          "missing required velocity (Earth-relative)")
        gam = t.number("flight_path_deg", default=0.0, lo=-90.0, hi=90.0) * DEG
        azi = t.number("azimuth_deg", default=0.0) * DEG
        v_NED = speed * np.array([math.cos(gam) * math.cos(azi),
                                  math.cos(gam) * math.sin(azi), -math.sin(gam)])
    v = math.hypot(*(float(c) for c in v_NED))  # no overflow: 1e308 components give inf
    if not v <= MAX_SPEED_M_S:
        key = vk or sk
        raise t.error(key, f"speed {v:.6g} m/s is more than {MAX_SPEED_M_S:g} m/s, the most "
                           f"a case accepts (above the fastest meteoroid entry, about 72 km/s)")
    if stop is not None and alt == stop and float(v_NED[2]) > 0.0:  # sinking at the stop
        raise t.error(ak, f"initial height {alt!r} m is [integration] stop_alt = {stop!r} m and "
                          f"the start is sinking (v_D = {float(v_NED[2])!r} m/s): the run "
                          f"would end as a ground impact at its first step; set [integration] "
                          f"stop_alt_m = \"none\" (a range shot) or a lower stop height")

    single = [k for k in ("roll_deg", "pitch_deg", "yaw_deg") if t.has(k)]
    if t.has("euler_deg"):
        if single:
            raise t.error("euler_deg", f"give euler_deg = [roll, pitch, yaw] or "
                                       f"{', '.join(single)}, not both")
        euler = t.array("euler_deg", [(3,)], scale=DEG)
    else:
        euler = np.array([t.number(k, default=0.0) for k in ("roll_deg", "pitch_deg",
                                                            "yaw_deg")]) * DEG
    if abs(euler[1]) > math.pi / 2:
        key = "euler_deg" if t.has("euler_deg") else "pitch_deg"
        raise t.error(key, f"pitch must be within [-90, 90] deg, got "
                           f"{math.degrees(euler[1])!r}")
    _, omega = t.array_alternatives({"omega_B_deg_s": DEG, "omega_B_rad_s": 1.0}, [(3,)])
    omega = np.zeros(3) if omega is None else omega
    frame = t.string("omega_frame", default="inertial", choices=OMEGA_FRAMES)
    return (initial_state if make_state is None else make_state)(
        planet, lat=lat * DEG, lon=lon * DEG, alt=alt, v_NED=v_NED, euler=euler,
        omega_B=omega, rates=frame, attitude=integ["attitude"], t0=integ["t0"], north=north,
        east=east,
    )


# ---------------------------------------------------------------------------------------------
# [aero] model = "surrogate_scaled" (range-fit parameter model, sixdof_jax/aero/scaled.py)


def _scaled_keys():
    from oracles.surrogates import SURROGATES

    fields = {f for s in SURROGATES.values() for f in s.Params._fields}
    return ["name", "params", *sorted(f"scale_{f}" for f in fields)]


@register("aero", "surrogate_scaled", keys=_scaled_keys())
def _aero_surrogate_scaled(t: Table):
    from sixdof_jax.aero.scaled import ScaledSurrogate

    scale_keys = [k for k in t.data if k.startswith("scale_")]
    base = _aero_surrogate(Table(t.source, t.name, {k: v for k, v in t.data.items()
                                                     if k not in scale_keys}))
    fields = type(base.params)._fields
    for k in scale_keys:
        if k[len("scale_"):] not in fields:
            raise t.error(k, f"surrogate {base.name!r} has no parameter "
                             f"{k[len('scale_'):]!r}; accepted: "
                             f"{', '.join('scale_' + f for f in fields)}")
    scales = {f: f64(t.number(f"scale_{f}", default=1.0)) for f in fields}
    return ScaledSurrogate(surrogate=base, scales=scales)
