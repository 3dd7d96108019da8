"""Which quantities a range fit estimates, and the parameter vector ↔ (model, initial states).

The parameter vector is ``[aero parameters..., free initial-state components of shot 0...,
of shot 1..., ...]``. The aero parameters are scalar leaves of the case's aero model, shared
by all shots; each shot has its own initial state (at its first station's time)::

    x, y, z        CG position in the range (flat-planet NED) frame [m]
    vx, vy, vz     CG velocity in the range frame [m/s]
    phi, theta, psi 3-2-1 Euler angles of the body relative to the range frame [rad]
    p, q, r        body rates [rad/s] (inertial = Earth-relative on the flat planet)

Internally SI and radians; reports use degrees (``INITIAL_UNITS``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from sixdof_jax.core.rotations import euler321_to_dcm
from sixdof_jax.core.state import State

__all__ = ["INITIAL", "INITIAL_UNITS", "Layout", "aero_parameters", "make_layout",
           "guess_initial", "initial_state_from", "ParameterError"]

INITIAL = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")
#: report unit and scale from SI for each initial-state component
INITIAL_UNITS = {**{c: ("m", 1.0) for c in ("x", "y", "z")},
                 **{c: ("m_s", 1.0) for c in ("vx", "vy", "vz")},
                 **{c: ("deg", 180 / math.pi) for c in ("phi", "theta", "psi")},
                 **{c: ("deg_s", 180 / math.pi) for c in ("p", "q", "r")}}


class ParameterError(ValueError):
    """A free or fixed parameter that the model or the state does not have."""


def aero_parameters(aero) -> dict[str, str]:
    """The fittable scalar parameters of an aero model: ``{name: leaf path in the Model}``.

    ``Aeroballistic``: its keys (``C_X0 ... C_npa``) and the range-reduction terms it has
    (``C_m0 C_n0 C_l_delta C_Ypa C_Nq C_Na3`` where given; the cant angle ``delta_f`` is
    geometry: only its product with ``C_l_delta`` is identifiable); ``ScaledSurrogate``:
    ``scale_<field>``.

    Raises:
        ParameterError: for an aero model without fittable parameters.
    """
    from sixdof_jax.aero.aeroballistic import AEROBALLISTIC_KEYS, RANGE_TERM_KEYS, Aeroballistic
    from sixdof_jax.aero.scaled import ScaledSurrogate

    if isinstance(aero, Aeroballistic):
        terms = [k for k in RANGE_TERM_KEYS if k != "delta_f" and getattr(aero, k) is not None]
        return {k: f"aero.{k}" for k in (*AEROBALLISTIC_KEYS, *terms)}
    if isinstance(aero, ScaledSurrogate):
        return {f"scale_{f}": f"aero.scales.{f}" for f in aero.surrogate.params._fields}
    raise ParameterError(f"aero model {type(aero).__name__} has no fittable parameters; "
                         f"range fits use [aero] model = \"aeroballistic\" or "
                         f"\"surrogate_scaled\"")


class Layout(NamedTuple):
    """The static structure of a fit (hashable: it keys the compiled residual function).

    Attributes:
        aero: names of the free aero parameters, in vector order.
        paths: their leaf paths in the Model.
        free_init: per shot, a 12-tuple of bools (``INITIAL`` order): free components.
        shots: the shots' names.
    """

    aero: tuple[str, ...]
    paths: tuple[str, ...]
    free_init: tuple[tuple[bool, ...], ...]
    shots: tuple[str, ...]

    @property
    def n(self) -> int:
        return len(self.aero) + sum(sum(f) for f in self.free_init)

    def names(self) -> list[str]:
        """Parameter names in vector order; initial components as ``psi`` or ``psi[shot]``."""
        out = list(self.aero)
        multi = len(self.shots) > 1
        for s, free in zip(self.shots, self.free_init):
            out += [f"{c}[{s}]" if multi else c for c, f in zip(INITIAL, free) if f]
        return out

    def init_index(self) -> np.ndarray:
        """Flat indices into the (S, 12) initial-state array of the free components."""
        mask = np.array(self.free_init, dtype=bool).reshape(-1)
        return np.flatnonzero(mask)


def make_layout(aero, free, fixed_initial, shots) -> Layout:
    """Check the free aero names and fixed initial components against the model.

    Arguments:
        aero: the aero model.
        free: names of free aero parameters.
        fixed_initial: initial-state components held at their guesses (``INITIAL`` names).
        shots: the shots' names.

    Raises:
        ParameterError: a name the model (or the state) does not have, a repeated name, or a
            free parameter that is a table rather than a scalar.
    """
    avail = aero_parameters(aero)
    from sixdof_jax.io.reader import hint

    for k in free:
        if k not in avail:
            raise ParameterError(f"free parameter {k!r} is not a parameter of the aero model "
                                 f"{type(aero).__name__}{hint(k, avail)}; its parameters: "
                                 f"{', '.join(avail)}")
        leaf = _get(aero, avail[k].split(".")[1:])
        if np.ndim(leaf) != 0:
            raise ParameterError(f"free parameter {k!r} is a table of {np.size(leaf)} values "
                                 f"(a Mach table); a range fit identifies a constant: give "
                                 f"{k} as a number in [aero], or fix it")
    if len(set(free)) != len(free):
        raise ParameterError(f"free lists a parameter twice: {list(free)}")
    for c in fixed_initial:
        if c not in INITIAL:
            raise ParameterError(f"fixed_initial {c!r} is not an initial-state component"
                                 f"{hint(c, INITIAL)}; components: {', '.join(INITIAL)}")
    row = tuple(c not in fixed_initial for c in INITIAL)
    return Layout(aero=tuple(free), paths=tuple(avail[k] for k in free),
                  free_init=tuple(row for _ in shots), shots=tuple(shots))


def _get(obj, parts):
    for p in parts:
        obj = obj[p] if isinstance(obj, dict) else getattr(obj, p)
    return obj


def aero_values(model, layout: Layout) -> np.ndarray:
    """The current values of the free aero parameters of ``model`` (the initial guesses)."""
    return np.array([float(_get(model, p.split("."))) for p in layout.paths])


def initial_state_from(init) -> State:
    """A :class:`State` (Euler-angle attitude) from the 12 ``INITIAL`` components in SI.

    On the flat planet the inertial frame is the range's NED frame, so ``r_I`` is the
    position, ``v_B = R_BN v_N`` and the inertial Euler angles are the range angles.
    """
    init = jnp.asarray(init)
    euler = init[6:9]
    R_NB = euler321_to_dcm(euler[0], euler[1], euler[2])
    return State(r_I=init[0:3], v_B=R_NB.T @ init[3:6], att=euler, omega_B=init[9:12])


def guess_initial(t_s, y, given: dict | None = None, n_fit: int = 4) -> np.ndarray:
    """Initial-state guesses (SI, ``INITIAL`` order) at ``t_s[0]`` from the first stations.

    Position and velocity: a quadratic least-squares fit in time through the first
    ``n_fit + 2`` measured stations (linear for two, constant for one), value and slope at
    ``t_s[0]``. Pitch and yaw: the quadratic through the first three measured values, roll:
    a line through the first ``n_fit`` (unwrapped); an angle never measured: 0. The body
    rates follow from the Euler-angle slopes by inverting eq. (4). ``given`` (SI) overrides
    any component.
    """
    t = np.asarray(t_s, float) - float(t_s[0])
    y = np.asarray(y, float)
    out = np.zeros(12)
    rates = np.zeros(3)  # Euler-angle rates

    def poly(j, n, deg_max):
        ok = np.flatnonzero(np.isfinite(y[:, j]))[:n]
        if not ok.size:
            return 0.0, 0.0
        vals = np.unwrap(y[ok, j]) if j >= 3 else y[ok, j]
        deg = min(deg_max, ok.size - 1)
        if deg == 0:
            return float(vals[0]), 0.0
        c = np.polyfit(t[ok], vals, deg)
        return float(np.polyval(c, 0.0)), float(np.polyval(np.polyder(c), 0.0))

    for j in range(3):
        out[j], out[3 + j] = poly(j, n_fit + 2, 2)
    out[6], rates[0] = poly(3, n_fit, 1)
    out[7], rates[1] = poly(4, 3, 2)
    out[8], rates[2] = poly(5, 3, 2)
    for k, v in (given or {}).items():
        out[INITIAL.index(k)] = v
    phi, th = out[6], out[7]
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
    guessed = np.array([rates[0] - st * rates[2],
                        cf * rates[1] + sf * ct * rates[2],
                        -sf * rates[1] + cf * ct * rates[2]])
    for j, c in enumerate(("p", "q", "r")):
        if c not in (given or {}):
            out[9 + j] = guessed[j]
    return out
