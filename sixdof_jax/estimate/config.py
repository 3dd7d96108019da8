"""The ``[fit]`` table of a case file: what a range reconstruction fits and how.

A reconstruction case is an ordinary case file (``docs/cases.md``) with a flat planet, an
``[aero]`` model with fittable parameters (``"aeroballistic"`` or ``"surrogate_scaled"``)
whose values are the initial guesses, and a ``[fit]`` table (``docs/reconstruct.md``)::

    [fit]
    free = ["C_X0", "C_Na", "C_ma", "C_mq"]   # default: the fittable keys given in [aero]
    fixed_initial = ["phi", "p"]              # held at their guesses
    initial = { p_deg_s = 0.0 }               # guesses; default: from the first stations
    sigma_x_m = 0.5e-3                        # defaults for data columns without sigmas
    loss = "linear"                           # or "huber", "log_cosh" (optax)

``[initial]`` and ``[integration]`` are not used by a reconstruction (each shot starts at its
first station; the step is ``[fit] dt_s``) and may be left out.
"""

from __future__ import annotations

import math

from sixdof_jax.estimate.fit import COVARIANCES, DEFAULT_SIGMA, LOSSES, FitSettings
from sixdof_jax.estimate.parameters import INITIAL, INITIAL_UNITS, aero_parameters
from sixdof_jax.estimate.rangedata import SIGMA_COLUMNS
from sixdof_jax.io.case import Case, case_path, parse_case, read_toml
from sixdof_jax.io.reader import CaseError, Table, hint, typename

__all__ = ["load_fit_case", "parse_fit_case", "FIT_KEYS", "INITIAL_KEYS"]

#: [fit] initial = {...} keys: component + unit
INITIAL_KEYS = {f"{c}_{INITIAL_UNITS[c][0]}": c for c in INITIAL}
FIT_KEYS = ["free", "fixed_initial", "initial", *SIGMA_COLUMNS, "dt_s", "loss", "loss_scale",
            "covariance", "max_iterations", "xtol", "ftol", "rel_sigma_max"]


def load_fit_case(path) -> tuple[Case, FitSettings]:
    """Load a reconstruction case file: the model (guesses) and its ``[fit]`` settings.

    Raises:
        CaseError: a bad case file or ``[fit]`` table, naming the ``[table] key``.
    """
    p = case_path(path)
    data = read_toml(p, p.name)
    return parse_fit_case(data, name=p.stem, source=p.name, path=str(p))


def parse_fit_case(data: dict, *, name="case", source="<case>", path=None):
    """As :func:`load_fit_case`, from parsed TOML."""
    data = dict(data)
    # a reconstruction starts each shot at its first station: placeholders for parse_case
    data.setdefault("initial", {"alt_m": 0.0, "v_NED_m_s": [1.0, 0.0, 0.0]})
    data.setdefault("integration", {"dt_s": 1e-3, "n_steps": 1})
    case = parse_case(data, name=name, source=source, path=path)
    if not case.model.planet.is_flat:
        raise CaseError(f"{source}: [planet] model: range data are in the flat planet's NED "
                        f"frame; a reconstruction needs model = \"flat\"")
    fit_data = data.get("fit", {})
    t = Table(source, "fit", fit_data)
    t.allow(FIT_KEYS)
    try:
        avail = aero_parameters(case.model.aero)
    except ValueError as e:
        raise CaseError(f"{source}: [aero] model: {e}") from None
    given = [k for k in data.get("aero", {}) if k in avail]
    free = _strings(t, "free", given or list(avail))
    for k in free:
        if k not in avail:
            raise t.error("free", f"{k!r} is not a parameter of the [aero] model"
                                  f"{hint(k, avail)}; its parameters: {', '.join(avail)}")
    if "C_X0" in free and getattr(case.model.aero, "mach", None) is not None:
        raise t.error("free", "'C_X0' is a Mach table in [aero]; a range fit identifies a "
                              "constant: give C_X0 as a number, or leave it out of free")
    fixed = _strings(t, "fixed_initial", [])
    for c in fixed:
        if c not in INITIAL:
            raise t.error("fixed_initial", f"{c!r} is not an initial-state component"
                                           f"{hint(c, INITIAL)}; components: "
                                           f"{', '.join(INITIAL)}")
    initial = {}
    if t.has("initial"):
        it = Table(source, "fit.initial", t.data["initial"] if isinstance(
            t.data["initial"], dict) else {})
        if not isinstance(t.data["initial"], dict):
            raise t.error("initial", f"must be an inline table such as {{ p_deg_s = 0.0 }}, "
                                     f"got {typename(t.data['initial'])}")
        it.allow(list(INITIAL_KEYS))
        for k, c in INITIAL_KEYS.items():
            if it.has(k):
                initial[c] = it.number(k) / INITIAL_UNITS[c][1]
    sigma = tuple(t.number(k, default=d * (180 / math.pi if k.endswith("_deg") else 1.0),
                           positive=True) * (math.pi / 180 if k.endswith("_deg") else 1.0)
                  for k, d in zip(SIGMA_COLUMNS, DEFAULT_SIGMA))
    d = FitSettings()
    settings = FitSettings(
        free=tuple(free), fixed_initial=tuple(fixed), initial=initial, sigma=sigma,
        dt_s=t.number("dt_s", default=d.dt_s, positive=True),
        loss=t.string("loss", default=d.loss, choices=LOSSES),
        loss_scale=t.number("loss_scale", default=d.loss_scale, positive=True),
        covariance=t.string("covariance", default=d.covariance, choices=COVARIANCES),
        max_iterations=t.number("max_iterations", default=d.max_iterations, integer=True,
                                lo=1, hi=10_000),
        xtol=t.number("xtol", default=d.xtol, positive=True),
        ftol=t.number("ftol", default=d.ftol, positive=True),
        rel_sigma_max=t.number("rel_sigma_max", default=d.rel_sigma_max, positive=True))
    return case, settings


def _strings(t: Table, key: str, default):
    if not t.has(key):
        return list(default)
    v = t.data[key]
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise t.error(key, f"must be an array of strings, got {typename(v)} {v!r}")
    if len(set(v)) != len(v):
        raise t.error(key, f"lists a name twice: {v!r}")
    return list(v)
