"""Monte Carlo dispersions: distributions on a case's inputs, sampled as a pure function of (seed, i).

A :class:`Dispersion` perturbs one quantity about its nominal value:

* a **model leaf**, by its dotted path into the :class:`~sixdof_jax.core.model.Model`
  (``"vehicle.m_kg"``, ``"aero.params.C_ma"``, ``"atmosphere.rho_scale"``,
  ``"wind.v_NED_m_s"``; the same paths as :func:`sixdof_jax.replace`), or
* an **initial condition**, in local terms about the case's initial state:
  ``"initial.position_NED_m"`` (3,) offset in the local north-east-down frame [m],
  ``"initial.v_NED_m_s"`` (3,) Earth-relative velocity offset in NED [m/s],
  ``"initial.euler_deg"`` (3,) offsets of the relative 3-2-1 Euler angles (φ, θ, ψ) [deg],
  ``"initial.omega_B_deg_s"`` (3,) body-rate offsets [deg/s].

Each is ``nominal + δ`` (``relative=False``) or ``nominal × (1 + δ)`` (``relative=True``) with
δ drawn from ``normal`` (mean, sigma), ``uniform`` (lo, hi), ``truncnormal`` (mean, sigma,
lo, hi; lo < mean < hi) or ``fixed`` (value). The parameters' broadcast shape is the shape of
one draw: a scalar sigma gives one draw per sample applied to the whole leaf (a surrogate's
curve keeps its shape, an inertia tensor stays physical under ``relative``), a (3,) sigma
independent components. ``aero_defaults(model)`` gives the surrogate's own 1-sigma
(``uncertainty()`` in ``oracles/surrogates``) as one normal draw per parameter.

Reproducibility: the draws of sample ``i`` use the key ``fold_in(fold_in(key(seed), i),
crc32(target))``: a pure function of the seed, the sample index and the quantity's name, so
a sample is the same whatever the batch size, chunking, devices or workers, and adding a
dispersion does not change the draws of the others.

The ``[dispersions]`` case-file table (``docs/montecarlo.md``) is read by
:func:`parse_dispersions`.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._pytree import replace
from sixdof_jax.batch.samplers import offsets
from sixdof_jax.core.state import State
from sixdof_jax.env.kinematics import euler_rel, initial_state
from sixdof_jax.env.planet import R_EI, R_VE, ecef_to_geodetic
from sixdof_jax.io.reader import CaseError, Table, typename

__all__ = ["Dispersion", "DISTRIBUTIONS", "INITIAL", "draw", "random_bits", "from_bits",
           "offsets", "apply", "aero_defaults", "parse_dispersions", "load_dispersions",
           "check_targets", "leaf"]

DISTRIBUTIONS = ("normal", "uniform", "truncnormal", "fixed")

#: initial-condition targets: name -> (shape, scale of the case-file unit to SI)
INITIAL = {
    "initial.position_NED_m": ((3,), 1.0),
    "initial.v_NED_m_s": ((3,), 1.0),
    "initial.euler_deg": ((3,), math.pi / 180.0),
    "initial.omega_B_deg_s": ((3,), math.pi / 180.0),
}

_PARAMS = {"normal": ("mean", "sigma"), "uniform": ("lo", "hi"),
           "truncnormal": ("mean", "sigma", "lo", "hi"), "fixed": ("value",)}


def _arr(v):
    return None if v is None else np.asarray(v, dtype=float)


@dataclasses.dataclass(frozen=True, eq=False)
class Dispersion:
    """One dispersed quantity (module docstring).

    Attributes:
        target: a model-leaf path or an ``INITIAL`` name.
        dist: one of :data:`DISTRIBUTIONS`.
        mean, sigma: normal and truncnormal (mean defaults to 0: an unbiased offset).
        lo, hi: uniform bounds, truncnormal bounds (as offsets δ, not absolute values).
        value: fixed offset.
        relative: δ is a fraction of the nominal value (``nominal × (1 + δ)``).

    Raises:
        ValueError: an unknown distribution, a missing or extra parameter, a negative
            sigma, ``lo >= hi``, truncnormal bounds that exclude the mean, or parameters
            whose shapes do not broadcast (the message names the parameter).
    """

    target: str
    dist: str = "normal"
    mean: Any = None
    sigma: Any = None
    lo: Any = None
    hi: Any = None
    value: Any = None
    relative: bool = False

    def __post_init__(self):
        if self.dist not in DISTRIBUTIONS:
            raise ValueError(f"dist={self.dist!r} is not one of {', '.join(DISTRIBUTIONS)}")
        need = _PARAMS[self.dist]
        for k in ("mean", "sigma", "lo", "hi", "value"):
            v = getattr(self, k)
            if v is not None and k not in need:
                raise ValueError(f"{k}: not a parameter of {self.dist!r} (it takes "
                                 f"{', '.join(need)})")
            if v is not None:
                a = np.asarray(v, dtype=float)
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"{k}: must be finite, got {v!r}")
                object.__setattr__(self, k, a)
        for k in need:
            if k != "mean" and getattr(self, k) is None:
                raise ValueError(f"{k}: missing (a {self.dist!r} dispersion takes "
                                 f"{', '.join(need)})")
        if self.dist in ("normal", "truncnormal"):
            if self.mean is None:
                object.__setattr__(self, "mean", np.zeros(()))
            if np.any(self.sigma < 0):
                raise ValueError(f"sigma: must be >= 0, got {self.sigma.tolist()}")
        if self.dist in ("uniform", "truncnormal") and np.any(self.lo >= self.hi):
            raise ValueError(f"lo, hi: need lo < hi, got lo={self.lo.tolist()}, "
                             f"hi={self.hi.tolist()}")
        if self.dist == "truncnormal" and not (np.all(self.lo < self.mean)
                                               and np.all(self.mean < self.hi)):
            raise ValueError(f"lo, hi: the bounds exclude the mean (need lo < mean < hi, got "
                             f"lo={self.lo.tolist()}, mean={self.mean.tolist()}, "
                             f"hi={self.hi.tolist()})")
        try:
            self.shape
        except ValueError:
            raise ValueError(f"the parameters' shapes do not broadcast: "
                             f"{[np.shape(getattr(self, k)) for k in need]}") from None

    def _key(self):
        return (self.target, self.dist, self.relative) + tuple(
            None if getattr(self, k) is None else (np.shape(getattr(self, k)),
                                                   tuple(np.ravel(getattr(self, k)).tolist()))
            for k in ("mean", "sigma", "lo", "hi", "value"))

    def __eq__(self, other):
        return isinstance(other, Dispersion) and self._key() == other._key()

    def __hash__(self):  # hashable: a static argument of the jitted chunk programs
        return hash(self._key())

    @property
    def shape(self) -> tuple[int, ...]:
        """The shape of one draw (the broadcast shape of the parameters)."""
        return np.broadcast_shapes(*(np.shape(getattr(self, k)) for k in _PARAMS[self.dist]
                                     if getattr(self, k) is not None))

    def sample(self, key) -> jax.Array:
        """One draw δ of this dispersion's offset (shape :attr:`shape`): ``jax.random``'s
        ``normal``, ``uniform`` or ``truncated_normal`` draw under ``key``, as
        :meth:`from_bits` of the key's 64-bit random bits."""
        if self.dist == "fixed":
            return self.from_bits(jnp.zeros(self.shape, jnp.uint64))
        return self.from_bits(jax.random.bits(key, self.shape, jnp.uint64))

    def params(self) -> dict[str, np.ndarray]:
        """This distribution's parameters as float arrays (``mean`` 0 unless given): the
        arguments of :func:`offsets`."""
        return {k: np.asarray(getattr(self, k), dtype=float) for k in _PARAMS[self.dist]}

    def from_bits(self, bits) -> jax.Array:
        """The draws of this dispersion from their random bits (:func:`offsets`)."""
        return offsets(self.dist, self.shape, bits, self.params())


def _salt(target: str) -> int:
    return zlib.crc32(target.encode()) & 0x7FFFFFFF


def draw(dispersions, seed: int, i) -> dict[str, jax.Array]:
    """The offsets δ of sample ``i`` (a pure function of ``(seed, i)``; vmap over ``i``).

    Returns:
        ``{target: δ}`` with each δ of its dispersion's :attr:`~Dispersion.shape`.
    """
    key_i = jax.random.fold_in(jax.random.key(seed), i)
    return {d.target: d.sample(jax.random.fold_in(key_i, _salt(d.target)))
            for d in dispersions}


def random_bits(dispersions, seed: int, idx) -> dict[str, np.ndarray]:
    """The random bits behind the draws of the samples ``idx`` (B,): ``{target: uint64 (B,
    *shape)}`` (zeros for ``fixed``), those :func:`draw` hashes for each, computed in numpy
    (:mod:`sixdof_jax.batch.threefry`: no compile); :func:`from_bits` makes them the draws.

    Raises:
        ValueError: ``idx`` not one-dimensional, or a seed outside [0, 2^63).
    """
    from sixdof_jax.batch import threefry

    idx = np.asarray(idx, dtype=np.int64)
    if idx.ndim != 1:
        raise ValueError(f"idx must be one-dimensional (the sample indices), got shape "
                         f"{idx.shape}")
    if not threefry.available():  # another PRNG set up in JAX: its own bits, traced
        return _jax_bits(tuple(dispersions), int(seed), idx)
    key_i = threefry.fold_in(threefry.key(seed), idx)
    drawn = [d for d in dispersions if d.dist != "fixed"]
    # every quantity's key in one hash, and the bits of all quantities of one shape in one
    keys = threefry.fold_in(key_i[:, None, :], np.array([_salt(d.target) for d in drawn]))
    out = {d.target: np.zeros(idx.shape + d.shape, np.uint64) for d in dispersions
           if d.dist == "fixed"}
    for shape in dict.fromkeys(d.shape for d in drawn):
        cols = [j for j, d in enumerate(drawn) if d.shape == shape]
        bits = threefry.random_bits64(keys[:, cols], shape)  # (B, len(cols), *shape)
        out.update({drawn[j].target: bits[:, c] for c, j in enumerate(cols)})
    return {d.target: out[d.target] for d in dispersions}


def _jax_bits(dispersions, seed, idx):
    def one(i):
        key_i = jax.random.fold_in(jax.random.key(seed), i)
        return {d.target: jax.random.bits(jax.random.fold_in(key_i, _salt(d.target)), d.shape,
                                          jnp.uint64) for d in dispersions}

    return {k: np.asarray(v) for k, v in jax.jit(jax.vmap(one))(jnp.asarray(idx)).items()}


def from_bits(dispersions, bits: dict) -> dict[str, jax.Array]:
    """The offsets δ from :func:`random_bits` (batched: ``{target: (B, *shape)}``), the numbers
    ``vmap(draw)`` gives (``tests/batch/test_threefry.py``)."""
    return {d.target: d.from_bits(bits[d.target]) for d in dispersions}


def leaf(model, path: str):
    """The value at a dotted model path.

    Raises:
        KeyError: naming the missing part and what exists there.
    """
    obj = model
    for part in path.split("."):
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            names = [f.name for f in dataclasses.fields(obj)]
        elif isinstance(obj, tuple) and hasattr(obj, "_fields"):
            names = list(obj._fields)
        elif isinstance(obj, dict):
            names = list(obj)
        else:
            names = None
        if names is not None:
            if part not in names:
                raise KeyError(f"{path!r}: {type(obj).__name__} has no field {part!r}; "
                               f"fields: {', '.join(map(str, names))}")
            obj = obj[part] if isinstance(obj, dict) else getattr(obj, part)
        elif isinstance(obj, (tuple, list)) and part.isdigit() and int(part) < len(obj):
            obj = obj[int(part)]
        else:
            raise KeyError(f"{path!r}: cannot go into {part!r} of a {type(obj).__name__}")
    return obj


def check_targets(dispersions, model) -> None:
    """Raise ``ValueError`` for a target the model does not have or whose shape cannot take
    the draw (names the target and what exists)."""
    seen = set()
    for d in dispersions:
        if d.target in seen:
            raise ValueError(f"{d.target}: dispersed twice")
        seen.add(d.target)
        if d.target.startswith("initial."):
            if d.target not in INITIAL:
                raise ValueError(f"{d.target}: not an initial-condition quantity; accepted: "
                                 f"{', '.join(INITIAL)}")
            shape = INITIAL[d.target][0]
        else:
            try:
                v = leaf(model, d.target)
            except KeyError as e:
                raise ValueError(f"{d.target}: the case has no such quantity ({e.args[0]})"
                                 ) from None
            if v is None or isinstance(v, str) or not np.issubdtype(np.asarray(v).dtype,
                                                                   np.number):
                raise ValueError(f"{d.target}: not a numeric leaf of this case's model (got "
                                 f"{typename(v)})")
            shape = np.shape(v)
        try:
            if np.broadcast_shapes(d.shape, shape) != tuple(shape):
                raise ValueError
        except ValueError:
            raise ValueError(f"{d.target}: a draw of shape {d.shape} does not fit the "
                             f"quantity's shape {tuple(shape)}") from None


def _apply_initial(model, x0: State, t0, deltas) -> State:
    """The initial state rebuilt from the nominal one's local terms plus the offsets."""
    planet = model.planet
    z3 = jnp.zeros(3)
    d = {k: jnp.broadcast_to(deltas.get(k, z3) * INITIAL[k][1], (3,)) for k in INITIAL}
    R = R_EI(planet, t0)
    r_E = R @ x0.r_I
    lat, lon, alt = ecef_to_geodetic(planet, r_E)
    R_VE_ = R_VE(planet, lat, lon)
    from sixdof_jax.core.state import R_IB
    from sixdof_jax.env.kinematics import v_rel_E

    v_NED = R_VE_ @ v_rel_E(planet, x0.r_I, R_IB(x0) @ x0.v_B, t0)
    euler = euler_rel(planet, x0, t0)
    r_E = r_E + R_VE_.T @ d["initial.position_NED_m"]
    lat, lon, alt = ecef_to_geodetic(planet, r_E)
    if planet.is_flat:
        alt = -r_E[2]
    return initial_state(planet, lat=lat, lon=lon, alt=alt,
                         v_NED=v_NED + d["initial.v_NED_m_s"],
                         euler=euler + d["initial.euler_deg"],
                         omega_B=x0.omega_B + d["initial.omega_B_deg_s"], rates="inertial",
                         attitude="quaternion" if x0.uses_quaternion else "euler", t0=t0,
                         north=r_E[0], east=r_E[1])


def apply(dispersions, model, x0: State, t0, deltas):
    """``(model_i, x0_i)``: the nominal model and initial state with the offsets applied.

    Only the dispersed leaves change (through :func:`sixdof_jax.replace`); the initial state is
    rebuilt only when an ``initial.*`` quantity is dispersed.
    """
    changes = {}
    for d in dispersions:
        if d.target.startswith("initial."):
            continue
        nominal = jnp.asarray(leaf(model, d.target), dtype=float)
        delta = deltas[d.target]
        changes[d.target] = nominal * (1.0 + delta) if d.relative else nominal + delta
    model_i = replace(model, changes) if changes else model
    ini = {k: v for k, v in deltas.items() if k.startswith("initial.")}
    rel = {d.target for d in dispersions if d.relative and d.target.startswith("initial.")}
    if rel:
        raise ValueError(f"{', '.join(sorted(rel))}: initial-condition offsets are absolute "
                         f"(relative = false)")
    x0_i = _apply_initial(model, x0, t0, ini) if ini else x0
    return model_i, x0_i


def aero_defaults(model) -> list[Dispersion]:
    """One normal dispersion per parameter of the model's surrogate aero, with the
    surrogate's own absolute 1-sigma (``uncertainty()``): one draw per parameter, the nodes
    of a curve moving together.

    Raises:
        ValueError: when the model's aero is not a surrogate.
    """
    from oracles.surrogates import SURROGATES

    name = getattr(model.aero, "name", None)
    if name not in SURROGATES or not hasattr(model.aero, "params"):
        raise ValueError(f"aero = 'surrogate' dispersions need a surrogate aero model, got "
                         f"{type(model.aero).__name__}")
    sig, base = SURROGATES[name].uncertainty(), SURROGATES[name].default_params()
    out = []
    for k in sig._fields:
        s = np.asarray(getattr(sig, k), dtype=float)
        b = np.abs(np.asarray(getattr(base, k), dtype=float))
        path = f"aero.params.{k}"
        if s.ndim == 0:
            out.append(Dispersion(path, "normal", sigma=float(s)))
            continue
        rel = s[b > 0] / b[b > 0]
        if rel.size == s.size and np.allclose(rel, rel[0], rtol=1e-12):
            # a curve with one relative sigma (anf): one draw scales every node
            out.append(Dispersion(path, "normal", sigma=float(rel[0]), relative=True))
        else:
            out.append(Dispersion(path, "normal", sigma=s))  # independent nodes
    return out


# ---------------------------------------------------------------------------------------------
# [dispersions] case-file table


def parse_dispersions(data: dict, model, *, source: str = "<case>") -> list[Dispersion]:
    """Read a ``[dispersions]`` table (already-parsed TOML) against a case's model.

    Each key is a target (quoted dotted path or ``initial.*`` name, module docstring) whose
    value is an inline table ``{dist = "normal", sigma = ...}``, or the key ``aero`` with
    the value ``"surrogate"`` for the surrogate's default uncertainties. Values are in the
    target's units (``initial.*`` in the units of their names).

    Raises:
        CaseError: naming ``[dispersions] key``: an unknown distribution, a negative sigma,
            bounds that exclude the mean, a quantity the case does not have.
    """
    if not isinstance(data, dict):
        raise CaseError(f"{source}: [dispersions] must be a table, got {typename(data)}")
    data = _flatten(data)
    t = Table(source, "dispersions", data)
    out: list[Dispersion] = []
    for key, spec in data.items():
        if key == "aero" and isinstance(spec, str):
            if spec != "surrogate":
                raise t.error(key, f"{spec!r}: the only aero default is 'surrogate' (the "
                                   f"surrogate's uncertainty())")
            try:
                out.extend(aero_defaults(model))
            except ValueError as e:
                raise t.error(key, str(e)) from None
            continue
        if not isinstance(spec, dict):
            raise t.error(key, f"must be an inline table such as {{dist = \"normal\", "
                               f"sigma = 0.1}}, got {typename(spec)}")
        st = Table(source, f"dispersions.{key}", spec)
        st.allow(["dist", "mean", "sigma", "lo", "hi", "value", "relative"])
        dist = st.string("dist", choices=DISTRIBUTIONS)
        params = {}
        for k in ("mean", "sigma", "lo", "hi", "value"):
            if st.has(k):
                params[k] = (st.array(k, [(-1,), (-1, -1)]) if isinstance(spec[k], list)
                             else st.number(k))
        relative = spec.get("relative", False)
        if not isinstance(relative, bool):
            raise st.error("relative", f"must be true or false, got {typename(relative)}")
        try:
            d = Dispersion(key, dist, relative=relative, **params)
        except ValueError as e:
            raise t.error(key, str(e)) from None
        out.append(d)
    try:
        check_targets(out, model)
    except ValueError as e:
        target = str(e).split(":", 1)[0]
        raise t.error(target, str(e).split(":", 1)[1].strip()) from None
    return out


def _flatten(data: dict, prefix: str = "") -> dict:
    """TOML dotted keys (``vehicle.m_kg = {...}``) and sub-tables (``[dispersions.initial]``)
    arrive nested: back to dotted targets. A table with a ``dist`` key is a dispersion."""
    out = {}
    for k, v in data.items():
        if isinstance(v, dict) and "dist" not in v and v:
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def load_dispersions(case, data: dict | None = None) -> list[Dispersion]:
    """The dispersions of a case: its file's ``[dispersions]`` table (or ``data``, a parsed
    ``[dispersions]`` table) read against ``case.model``; ``[]`` when there is none.

    Raises:
        CaseError: as :func:`parse_dispersions`.
    """
    source = "<case>"
    if data is None:
        if case.path is None:
            return []
        import tomllib
        from pathlib import Path

        with open(case.path, "rb") as fh:
            data = tomllib.load(fh).get("dispersions", {})
        source = Path(case.path).name
    return parse_dispersions(data, case.model, source=source)
