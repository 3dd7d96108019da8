"""Aero decks: coefficients interpolated in tables of the flight condition (``docs/decks.md``).

A :class:`TableAero` holds one or more :class:`CoefficientTable` (one per grid: a CSV file,
or one JSBSim function) and sums their contributions in body axes. A table has d = 1..4
breakpoint axes, each one of the flight-condition variables of :data:`VARIABLES` (SI:
angles in radians; ``Re`` on the vehicle's L; ``alt`` the geodetic altitude [m], which the
propagator passes in ``AeroContext.alt``: a context without it is an error), and k outputs
on that grid. Every array is a pytree leaf, so ``grad``
reaches both the query and the **table values** (a fit can move the nodes), and a Monte Carlo
can disperse them by path (``"aero.tables.0.values"``). Interpolation is
:func:`oracles.tables.interpolate` (multilinear or tensor-product monotone cubic), the same
code as in numpy.

An output is named ``SLOT`` or ``SLOT*FACTOR``: the table's value times ``FACTOR`` is added
to ``SLOT`` of the table's axes (:data:`AXES`). Slots and factors:

* ``axes = "body"``: ``C_A C_Y C_N C_LL C_M C_LN`` as the propagator's body convention
  (``docs/design.md`` section 3);
* ``axes = "wind"``: forces ``C_D`` (along −x_W, against the airspeed), ``C_Y`` (+y_W),
  ``C_L`` (−z_W) in wind axes, with ``x_W = (cα cβ, sβ, sα cβ)``,
  ``y_W = (−cα sβ, cβ, −sα sβ)``, ``z_W = (−sα, 0, cα)`` in B; moments ``C_LL C_M C_LN`` in
  body axes (JSBSim's and most decks' practice). So ``C_A = C_D cα cβ + C_Y cα sβ − C_L sα``,
  ``C_Y,B = −C_D sβ + C_Y cβ``, ``C_N = C_D sα cβ + C_Y sα sβ + C_L cα``;
* ``axes = "aeroballistic"``: the non-rolling frame of the plane of total yaw, ``x`` along
  x_B, ``z'`` along the crossflow ``(0, v, w)/|(v, w)|`` = ``(0, sin φ', cos φ')``,
  ``y' = (0, cos φ', −sin φ')``, φ' = atan2(v, w) the aerodynamic roll angle (φ' = 0: the
  crossflow is pure α). ``C_A`` axial, ``C_Y`` along +y', ``C_N`` along −z', moments
  ``C_LL C_M C_LN`` about x, y', z'. So ``C_Y,B = C_Y cφ' − C_N sφ'``,
  ``C_N,B = C_Y sφ' + C_N cφ'``, ``C_M,B = C_M cφ' + C_LN sφ'``,
  ``C_LN,B = −C_M sφ' + C_LN cφ'``.

Factors: ``p_hat q_hat r_hat`` (the nondimensional rates of the flight condition; in
aeroballistic axes the rates rotate with the frame, ``q̂' = q̂ cφ' − r̂ sφ'``,
``r̂' = q̂ sφ' + r̂ cφ'``, in body and wind axes they are the body rates), ``alpha`` and
``beta`` [rad] (JSBSim's linear derivative terms). A damping derivative is a table times a
rate: ``C_M*q_hat`` is C_mq.

Zero yaw: an aeroballistic table in α_t gives its crossflow-plane coefficients ``f(α_t)``
(``C_Y C_N C_M C_LN``) as ``f(α_t)/sin α_t`` times ``v/V``, ``w/V`` (the same numbers), and
below α_t = δ = 1e-7 rad with the ratio held at ``f(δ)/sin δ`` (the table's slope at zero,
to O(δ)): smooth through zero yaw, with the derivative C_Nα there (α_t itself has none at
zero), at the cost of one table evaluation. Such coefficients must vanish at α_t = 0 (a
crossflow force has no direction without crossflow); the table's other outputs are read at
α_t = δ there too (a change of O(δ²) for the even ones).

Outside a table's grid the query is clamped to it, axis by axis; ``extrapolate = "clamp"``
reports the step as out of range (``STATUS_OUT_OF_RANGE``: counted in the trajectory's
``n_out_of_range``, a warning of ``sixdof run``), ``"error"`` as failed (``STATUS_FAILED``:
the run ends with ``Event.ORACLE_FAILED`` at that step, cleanly, inside ``jit``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from oracles import tables as _tables
from oracles.interface import direction
from sixdof_jax._pytree import pytree_dataclass, static
from sixdof_jax.aero.base import STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE, Aero, AeroResult
from sixdof_jax.core.rotations import safe_atan2

__all__ = ["AXES", "EXTRAPOLATE", "FACTORS", "SLOTS", "VARIABLES", "CoefficientTable",
           "TableAero", "deck", "split_output"]

#: the flight-condition variables a breakpoint axis may be (SI; angles in radians)
#: (``alt``: geodetic altitude [m], from the context, ``AeroContext.alt``)
VARIABLES = ("mach", "alpha", "beta", "alpha_t", "phi", "Re", "alt")
#: the coefficient slots of each axes declaration
SLOTS = {"body": ("C_A", "C_Y", "C_N", "C_LL", "C_M", "C_LN"),
         "wind": ("C_D", "C_Y", "C_L", "C_LL", "C_M", "C_LN"),
         "aeroballistic": ("C_A", "C_Y", "C_N", "C_LL", "C_M", "C_LN")}
AXES = tuple(SLOTS)
FACTORS = ("p_hat", "q_hat", "r_hat", "alpha", "beta")
EXTRAPOLATE = ("clamp", "error")


def split_output(name: str) -> tuple[str, str | None]:
    """``"C_M*q_hat"`` -> ``("C_M", "q_hat")``; ``"C_A"`` -> ``("C_A", None)``."""
    slot, _, factor = name.partition("*")
    return slot, (factor or None)


@pytree_dataclass
class CoefficientTable:
    """k coefficient outputs on one grid of d = 1..4 flight-condition variables.

    Attributes:
        breaks: d node arrays, strictly increasing, in SI (radians for angles).
        values: ``(n_0, ..., n_{d-1}, k)``.
        variables: static; d names from :data:`VARIABLES`.
        outputs: static; k names ``SLOT`` or ``SLOT*FACTOR`` (module docstring).
        axes: static; one of :data:`AXES`.
        method: static; ``"linear"`` or ``"pchip"`` (:mod:`oracles.tables`).
        source: static; where it was read (for messages).

    Build through :meth:`create`, which checks; the constructor checks nothing (JAX rebuilds
    this object with tracers and ``in_axes`` markers as leaves).
    """

    breaks: tuple
    values: jax.Array
    variables: tuple = static()
    outputs: tuple = static()
    axes: str = static("body")
    method: str = static("linear")
    source: str = static("")

    @classmethod
    def create(cls, breaks, values, variables, outputs, axes="body", method="linear",
               source="") -> "CoefficientTable":
        import numpy as np

        variables, outputs = tuple(variables), tuple(outputs)
        where = f"{source}: " if source else ""
        if axes not in SLOTS:
            raise ValueError(f"{where}axes {axes!r} is not one of {', '.join(AXES)}")
        if len(breaks) != len(variables) or not 1 <= len(variables) <= 4:
            raise ValueError(f"{where}a table has 1 to 4 breakpoint variables, one per axis; "
                             f"got {len(variables)} names for {len(breaks)} axes")
        for v in variables:
            if v not in VARIABLES:
                raise ValueError(f"{where}breakpoint variable {v!r} is not one of "
                                 f"{', '.join(VARIABLES)}")
        if len(set(variables)) != len(variables):
            raise ValueError(f"{where}a breakpoint variable appears twice: {variables}")
        for o in outputs:
            slot, factor = split_output(o)
            if slot not in SLOTS[axes] or (factor is not None and factor not in FACTORS):
                raise ValueError(f"{where}output {o!r} is not SLOT or SLOT*FACTOR with SLOT "
                                 f"in {', '.join(SLOTS[axes])} ({axes} axes) and FACTOR in "
                                 f"{', '.join(FACTORS)}")
        v = np.asarray(values, dtype=float)
        if v.ndim == len(breaks):
            v = v[..., None]
        if v.ndim != len(breaks) + 1 or v.shape[-1] != len(outputs):
            raise ValueError(f"{where}values of shape {v.shape} for {len(breaks)} axes and "
                             f"{len(outputs)} outputs")
        try:
            _tables.check_grid(breaks, v, method)
        except ValueError as e:
            raise ValueError(f"{where}{e}") from None
        return cls(breaks=tuple(jnp.asarray(np.asarray(b, float)) for b in breaks),
                   values=jnp.asarray(v), variables=variables, outputs=outputs, axes=axes,
                   method=method, source=source)

    def evaluate(self, query: dict, xp=jnp):
        """``(values (k,), outside)`` at the flight-condition ``query`` (name -> scalar)."""
        return _tables.interpolate(self.breaks, self.values,
                                   [query[v] for v in self.variables], self.method, xp)


def _altitude(ctx, tables):
    """The context's geodetic altitude [m]; a clear error where the caller knows none."""
    alt = getattr(ctx, "alt", None)
    if alt is None:
        src = next(t.source for t in tables if "alt" in t.variables) or "a table"
        raise ValueError(f"{src}: the deck has an altitude breakpoint ('alt') but the aero "
                         "context carries no altitude (AeroContext.alt is None); call it "
                         "through the propagator, or pass AeroContext(..., alt=h_m)")
    return alt


def _safe_unit2(a, b):
    """``(a, b)/|(a, b)|``, and ``(0, 1)`` at the origin, with finite derivatives there."""
    r2 = a * a + b * b
    ok = r2 > 0.0
    inv = jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, r2, 1.0)), 0.0)
    return jnp.where(ok, a * inv, 0.0), jnp.where(ok, b * inv, 1.0)


#: the aeroballistic slots that point in the crossflow plane
_CROSS = ("C_Y", "C_N", "C_M", "C_LN")
#: below this total angle of attack [rad] an aeroballistic table in α_t is read here, so that
#: its crossflow ratio f(α_t)/sin α_t is f(δ)/sin δ: the slope at zero yaw to O(δ)
_ALPHA_T_MIN = 1e-7


def _cross_outputs(tab) -> tuple:
    """Indices of an aeroballistic table's unfactored crossflow-plane outputs, when the table
    is in α_t (these vanish with α_t; written as ``f(α_t)/sin α_t`` times v/V, w/V)."""
    if tab.axes != "aeroballistic" or "alpha_t" not in tab.variables:
        return ()
    return tuple(i for i, name in enumerate(tab.outputs)
                 if split_output(name)[1] is None and name in _CROSS)


def _to_body(axes: str, c: list, fc, s_phi, c_phi):
    """The six slots of ``axes`` (module docstring) as body coefficients."""
    if axes == "body":
        return jnp.stack(c)
    if axes == "wind":
        C_D, C_Yw, C_L, C_LL, C_M, C_LN = c
        ca, sa = jnp.cos(fc.alpha), jnp.sin(fc.alpha)
        cb, sb = jnp.cos(fc.beta), jnp.sin(fc.beta)
        return jnp.stack([C_D * ca * cb + C_Yw * ca * sb - C_L * sa,
                          -C_D * sb + C_Yw * cb,
                          C_D * sa * cb + C_Yw * sa * sb + C_L * ca, C_LL, C_M, C_LN])
    C_A, C_Y, C_N, C_LL, C_M, C_LN = c
    return jnp.stack([C_A, C_Y * c_phi - C_N * s_phi, C_Y * s_phi + C_N * c_phi, C_LL,
                      C_M * c_phi + C_LN * s_phi, -C_M * s_phi + C_LN * c_phi])


@pytree_dataclass
class TableAero(Aero):
    """An aero deck: the sum of its tables' contributions in body axes (module docstring).

    Attributes:
        tables: a tuple of :class:`CoefficientTable`.
        extrapolate: static; ``"clamp"`` (hold the table's edge, status out of range) or
            ``"error"`` (status failed: the run ends with ``ORACLE_FAILED``).
    """

    tables: tuple
    extrapolate: str = static("clamp")

    def __post_init__(self):
        if self.extrapolate not in EXTRAPOLATE:
            raise ValueError(f"extrapolate={self.extrapolate!r} is not one of "
                             f"{', '.join(EXTRAPOLATE)}")

    def __call__(self, fc, ctx) -> AeroResult:
        vV, wV = direction(fc, getattr(ctx, "v_air_B", None), jnp)
        s_phi, c_phi = _safe_unit2(vV, wV)  # the crossflow direction: (sin φ', cos φ')
        query = {"mach": fc.mach, "alpha": fc.alpha, "beta": fc.beta, "alpha_t": fc.alpha_t,
                 "Re": fc.Re}
        if any("phi" in t.variables for t in self.tables):
            query["phi"] = safe_atan2(vV, wV)
        if any("alt" in t.variables for t in self.tables):
            query["alt"] = _altitude(ctx, self.tables)
        body_rates = {"p_hat": fc.p_hat, "q_hat": fc.q_hat, "r_hat": fc.r_hat,
                      "alpha": fc.alpha, "beta": fc.beta}
        ab_rates = dict(body_rates, q_hat=fc.q_hat * c_phi - fc.r_hat * s_phi,
                        r_hat=fc.q_hat * s_phi + fc.r_hat * c_phi)
        slots: dict[str, list] = {}
        outside = jnp.asarray(False)
        # aeroballistic crossflow-plane coefficients of tables in α_t, divided by sin α_t
        # (then multiplied by v/V, w/V: smooth, with the right derivative at zero yaw)
        ratios = {k: jnp.zeros(()) for k in _CROSS}
        near = fc.alpha_t < _ALPHA_T_MIN  # below it, the ratio at _ALPHA_T_MIN
        s2 = vV * vV + wV * wV
        sin_t = jnp.where(near, jnp.sin(_ALPHA_T_MIN),
                          jnp.sqrt(jnp.where(s2 > 0.0, s2, 1.0)))  # no NaN in either branch
        query_ab = dict(query, alpha_t=jnp.where(near, _ALPHA_T_MIN, fc.alpha_t))
        for tab in self.tables:
            cross = _cross_outputs(tab)
            vals, out = tab.evaluate(query_ab if cross else query)
            outside = outside | out
            acc = slots.setdefault(tab.axes, [jnp.zeros(()) for _ in range(6)])
            factors = ab_rates if tab.axes == "aeroballistic" else body_rates
            for i, name in enumerate(tab.outputs):
                slot, factor = split_output(name)
                if i in cross:
                    ratios[slot] = ratios[slot] + vals[i] / sin_t
                    continue
                term = vals[i] if factor is None else vals[i] * factors[factor]
                k = SLOTS[tab.axes].index(slot)
                acc[k] = acc[k] + term
        C = jnp.zeros(6)
        for axes, c in slots.items():
            C = C + _to_body(axes, c, fc, s_phi, c_phi)
        if any(_cross_outputs(t) for t in self.tables):
            rY, rN, rM, rLN = (ratios[k] for k in _CROSS)
            C = C + jnp.stack([0.0 * vV, rY * wV - rN * vV, rY * vV + rN * wV, 0.0 * vV,
                               rM * wV + rLN * vV, -rM * vV + rLN * wV])
        bad = STATUS_FAILED if self.extrapolate == "error" else STATUS_OUT_OF_RANGE
        status = jnp.where(outside, bad, STATUS_OK).astype(jnp.int32)
        return AeroResult(C=C, status=status)


def deck(tables, extrapolate: str = "clamp") -> TableAero:
    """A :class:`TableAero` of ``tables`` (one or several :class:`CoefficientTable`)."""
    if isinstance(tables, CoefficientTable):
        tables = (tables,)
    tables = tuple(tables)
    if not tables or not all(isinstance(t, CoefficientTable) for t in tables):
        raise ValueError("a deck needs at least one CoefficientTable")
    return TableAero(tables=tables, extrapolate=extrapolate)

