"""Case-file tables of the coupled driver: ``[coupling]`` (substeps, jets, schedule, frame
reference) and ``[startup]`` (the startup history of paper IV.B).

The schema is ``docs/cases.md`` (the single source). :func:`coupling` turns ``[coupling]`` into a
:class:`~sixdof_jax.cfd.coupled.Coupling` (and, with ``K_F``/``K_M``, the jet-interaction
wrapper of the case's aero model); :func:`startup` turns ``[startup]`` into a
:class:`StartupSpec`, whose history (:func:`case_history`) is computed when the case is run (it
needs a compile). A closed-loop ``control_fn`` is Python code and has no case-file form: case
files are data (no ``eval``).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from sixdof_jax.core.integrate import FREEZES
from sixdof_jax.io.reader import Table, f64, typename

__all__ = ["coupling", "startup", "StartupSpec", "case_history", "case_coupling",
           "check_integration", "COUPLING_KEYS", "JET_KEYS", "STARTUP_KEYS", "C0_WORDS"]

COUPLING_KEYS = ("k", "order", "freeze", "jets", "schedule", "p0_init_Pa", "jet_gamma", "K_F",
                 "K_M", "L_grid", "r_cg_F_m", "a_ref_m_s")
JET_KEYS = ("r_B_m", "d_B", "A_t_m2", "p0_ref_Pa", "T0_ref_K", "k_up_Pa_s", "k_down_Pa_s", "bc")
STARTUP_KEYS = ("n_hist", "T_hist_s", "tau_s", "C0", "n_sub")
C0_WORDS = ("zero", "surrogate")


class StartupSpec(NamedTuple):
    """``[startup]``: the history's length in steps and how its functions are built."""

    n_hist: int
    tau_s: float | None  #: levelling-off time τ [s], or None (linear functions)
    C0: Any  #: (6,) coefficients for ẋ0, ``"zero"``, or ``"surrogate"`` (the case's aero at X(t0))
    n_sub: int


def _jet(t: Table):
    t.allow(JET_KEYS)
    for key in JET_KEYS[:2]:
        if not t.has(key):
            raise t.error(key, "missing required key (3 numbers, body axes)")
    r_B, d_B = t.array("r_B_m", [(3,)]), t.array("d_B", [(3,)])
    if not np.linalg.norm(d_B) > 0:
        raise t.error("d_B", f"the exhaust direction must not be zero, got {t.data['d_B']!r}")
    vals = {k: t.number(k, required=True, positive=True) for k in JET_KEYS[2:7]}
    bc = t.number("bc", integer=True) if t.has("bc") else None
    return r_B, d_B, vals, bc


def _schedule(t: Table, n_jets: int):
    from sixdof_jax.cfd.jets import Schedule

    t.allow(["t_s", "levels"])
    for key in ("t_s", "levels"):
        if not t.has(key):
            raise t.error(key, "missing required key")
    t_s = t.array("t_s", [(-1,)])
    if t_s.shape[0] < 1 or not np.all(np.diff(t_s) > 0):
        raise t.error("t_s", f"must be a non-empty, strictly increasing list of times [s], got "
                             f"{t.data['t_s']!r}")
    n = t_s.shape[0]
    shapes = [(n, n_jets)] + ([(n,)] if n_jets == 1 else [])
    levels = t.array("levels", shapes).reshape(n, n_jets)
    if np.any(levels < 0):
        raise t.error("levels", f"must be >= 0 (fractions of p0_ref_Pa; 0 = off), got "
                                f"{t.data['levels']!r}")
    return Schedule(t_s=f64(t_s), levels=f64(levels))


def coupling(t: Table, *, freeze_default: str, model, x0, t0: float):
    """``[coupling]`` -> ``(Coupling, aero)``: ``aero`` is ``model.aero`` wrapped in a
    :class:`~sixdof_jax.aero.jet_interaction.JetInteraction` when ``K_F``/``K_M`` are given."""
    from sixdof_jax.cfd.coupled import Coupling
    from sixdof_jax.env.frames import make_reference
    from sixdof_jax.cfd.interpolate import ORDERS
    from sixdof_jax.cfd.jets import Jets

    t.allow(COUPLING_KEYS)
    k = t.number("k", default=1, integer=True)
    if k < 1:
        raise t.error("k", f"must be a positive integer (flow-solver substeps per step), got {k!r}")
    order = t.string("order", default="cubic", choices=ORDERS)
    freeze = t.string("freeze", default=freeze_default, choices=FREEZES)
    jets = sched = None
    if t.has("jets"):
        rows = t.data["jets"]
        if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
            raise t.error("jets", f"must be a non-empty array of tables ([[coupling.jets]]), "
                                  f"got {typename(rows)}")
        parsed = [_jet(Table(t.source, f"{t.name}.jets.{i}", r)) for i, r in enumerate(rows)]
        bcs = [p[3] for p in parsed]
        if any(b is None for b in bcs) and not all(b is None for b in bcs):
            raise t.error("jets", "give bc (the FUN3D 7011 boundary index) for every jet or none")
        gamma = t.number("jet_gamma", default=1.4, positive=True)
        jets = Jets.create(r_B=[p[0] for p in parsed], d_B=[p[1] for p in parsed],
                           **{key: [p[2][key] for p in parsed] for key in JET_KEYS[2:7]},
                           gamma=gamma, bc=() if bcs[0] is None else bcs)
        if not t.has("schedule"):
            raise t.error("schedule", "missing required table [coupling.schedule] (t_s, levels): "
                                      "the jets' open-loop command")
        sched = _schedule(t.table("schedule"), jets.n)
    else:
        for key in ("schedule", "p0_init_Pa", "jet_gamma", "K_F", "K_M"):
            if t.has(key):
                raise t.error(key, "needs jets ([[coupling.jets]])")
    p0_init = None
    if t.has("p0_init_Pa"):
        p0_init = t.array("p0_init_Pa", [(jets.n,)])
        if not np.all(p0_init > 0):
            raise t.error("p0_init_Pa", f"must be > 0 Pa for every jet, got {p0_init.tolist()}")
        p0_init = f64(p0_init)
    aero = model.aero
    if t.has("K_F") or t.has("K_M"):
        from sixdof_jax.aero.jet_interaction import JetInteraction

        K_F = t.number("K_F", default=1.0, positive=True)
        K_M = t.number("K_M", default=1.0, positive=True)
        veh = model.vehicle
        aero = JetInteraction(inner=aero, jets=jets, K_F=f64(K_F), K_M=f64(K_M), S_m2=veh.S_m2,
                              L_axes_m=veh.L_axes_m)
    ref = None
    if any(t.has(key) for key in ("L_grid", "r_cg_F_m", "a_ref_m_s")):
        from sixdof_jax.core.airdata import air_data

        L_grid = t.number("L_grid", default=1.0, positive=True)
        r_cg = t.array("r_cg_F_m", [(3,)]) if t.has("r_cg_F_m") else np.zeros(3)
        a_ref = t.number("a_ref_m_s", positive=True)
        if a_ref is None:
            a_ref = air_data(model, x0, t0, model.rates).fc.a
        ref = make_reference(model.planet, x0, t0, r_cg_F=f64(r_cg), L_grid=L_grid,
                             L_ref=model.vehicle.L_m, a_ref=a_ref)
    cp = Coupling(ref=ref, k=int(k), order=order, freeze=freeze, jets=jets, controller=sched,
                  p0_init_Pa=p0_init)
    return cp, aero


def startup(t: Table, *, dt: float) -> StartupSpec:
    """``[startup]`` -> :class:`StartupSpec` (``T_hist_s`` must be a whole number of steps)."""
    t.allow(STARTUP_KEYS)
    if t.has("n_hist") == t.has("T_hist_s"):
        raise t.error("n_hist | T_hist_s", "give exactly one of n_hist (history steps) and "
                                          "T_hist_s (history length, s)")
    if t.has("n_hist"):
        n_hist = t.number("n_hist", integer=True)
        if n_hist < 1:
            raise t.error("n_hist", f"must be a positive integer, got {n_hist!r}")
    else:
        T = t.number("T_hist_s", positive=True)
        n_hist = round(T / dt)
        if n_hist < 1 or not math.isclose(n_hist * dt, T, rel_tol=1e-9):
            raise t.error("T_hist_s", f"= {T!r} s is not a whole number (>= 1) of steps of "
                                      f"[integration] dt_s = {dt!r} s")
    tau = t.number("tau_s", positive=True)
    n_sub = t.number("n_sub", default=4, integer=True)
    if n_sub < 1:
        raise t.error("n_sub", f"must be a positive integer, got {n_sub!r}")
    C0: Any = "zero"
    if t.has("C0"):
        v = t.data["C0"]
        if isinstance(v, str):
            C0 = t.string("C0", choices=C0_WORDS)
        elif isinstance(v, list):
            C0 = f64(t.array("C0", [(6,)]))
        else:
            raise t.error("C0", f"must be one of {', '.join(map(repr, C0_WORDS))} or 6 numbers "
                                f"[C_A, C_Y, C_N, C_LL, C_M, C_LN], got {typename(v)} {v!r}")
    return StartupSpec(n_hist=int(n_hist), tau_s=tau, C0=C0, n_sub=int(n_sub))


def check_integration(t: Table, integ: dict, which: str) -> None:
    """What the coupled driver needs of ``[integration]`` (a fixed number of frozen steps)."""
    if integ["t_final"] is not None:
        raise t.error("t_final_s", f"the coupled driver ({which}) runs a fixed number of steps; "
                                   "give n_steps instead")
    if integ["save_every"] != 1:
        raise t.error("save_every", f"the coupled driver ({which}) saves every request; "
                                    "use 1")
    if integ["scheme"] != "frozen":
        raise t.error("scheme", f"the coupled driver ({which}) holds the oracle's answer over "
                                "each step; use \"frozen\"")
    if integ["attitude"] != "quaternion":
        raise t.error("attitude", f"the coupled driver ({which}) needs \"quaternion\"")
    if integ["stop_alt_m"] is not None:
        raise t.error("stop_alt_m", f"the coupled driver ({which}) has no ground stop; set "
                                    "stop_alt_m = \"none\"")


def case_coupling(case):
    """The case's :class:`~sixdof_jax.cfd.coupled.Coupling` (``[startup]`` alone: k = 1)."""
    from sixdof_jax.cfd.coupled import Coupling

    return case.coupling if case.coupling is not None else Coupling(freeze=case.freeze)


def case_history(case, model=None):
    """The startup history's states for ``case`` (``None`` without ``[startup]``).

    ``model`` (default ``case.model``) gives the equations of motion; ``C0 = "surrogate"``
    always evaluates the case's own aero model at X(t0) (its inner model under a
    jet-interaction wrapper: the jets are not part of the estimate).
    """
    from sixdof_jax.aero.base import AeroContext
    from sixdof_jax.aero.jet_interaction import JetInteraction
    from sixdof_jax.cfd.startup import history
    from sixdof_jax.core.airdata import air_data

    spec = case.startup
    if spec is None:
        return None
    model = case.model if model is None else model
    C0 = spec.C0
    if isinstance(C0, str):
        if C0 == "zero":
            C0 = jnp.zeros(6)
        else:
            own = case.model
            aero = own.aero.inner if isinstance(own.aero, JetInteraction) else own.aero
            ad = air_data(own, case.x0, case.t0, own.rates)
            C0 = aero(ad.fc, AeroContext(t=case.t0, step=0, dt=case.dt, alt=ad.alt)).C
    return history(model, case.x0, case.t0, dt=case.dt, n_hist=spec.n_hist, C0=C0,
                   tau_s=spec.tau_s, n_sub=spec.n_sub)
