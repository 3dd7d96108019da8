"""A control schedule in time, and the body moment it commands, as an aero term.

:class:`Schedule` is a function of time through knots ``(t_k, u_k)``: piecewise linear
(``kind="linear"``) or a C1 cubic (``"cubic"``: Catmull-Rom tangents, the Hermite form of
``sixdof_jax.core.impact``), held at the end values outside the knots. It is differentiable
in its knot values (and times), so the knots are independent variables of a targeting or
optimization problem (``model.aero.terms.1.schedule.u`` in ``sixdof_jax.optimize``).

:class:`ScheduledMoment` is an aero model (a term of :class:`~sixdof_jax.aero.models.Sum`)
whose schedule commands body moments [N m] about the CG: a reaction-control jet's moment, an
attitude-control torque. The propagator takes coefficients, so the moment is returned as
``C_l = M / (Q S L)`` (zero at zero dynamic pressure, where no aero term acts either);
``Q S L`` multiplies it back exactly (``sixdof_jax.aero.base.loads_B``). ``impulse()`` is its
total angular impulse ``∫ Σ |M_i| dt`` (smoothed: ``sqrt(M² + ε²)``, trapezoid on the knots).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sixdof_jax._pytree import pytree_dataclass, static
from sixdof_jax.aero.base import Aero, ok

__all__ = ["Schedule", "ScheduledMoment", "KINDS"]

KINDS = ("linear", "cubic")


@pytree_dataclass
class Schedule:
    """Knots ``t_s`` (n,) strictly increasing [s] and values ``u`` (n,) or (n, k)."""

    t_s: jax.Array
    u: jax.Array
    kind: str = static("linear")

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"Schedule kind={self.kind!r} is not one of {KINDS}")

    def __call__(self, t):
        """The schedule's value at ``t``: () or (k,)."""
        ts = jnp.asarray(self.t_s, float)
        u = jnp.asarray(self.u, float)
        vec = u.ndim == 2
        U = u if vec else u[:, None]
        n = ts.shape[0]
        tc = jnp.clip(t, ts[0], ts[-1])
        i = jnp.clip(jnp.searchsorted(ts, tc, side="right") - 1, 0, n - 2)
        h = ts[i + 1] - ts[i]
        s = (tc - ts[i]) / h
        if self.kind == "linear" or n < 3:
            out = (1 - s) * U[i] + s * U[i + 1]
        else:
            m = _tangents(ts, U)
            s2, s3 = s * s, s * s * s
            out = ((2 * s3 - 3 * s2 + 1) * U[i] + (s3 - 2 * s2 + s) * h * m[i]
                   + (-2 * s3 + 3 * s2) * U[i + 1] + (s3 - s2) * h * m[i + 1])
        return out if vec else out[0]


def _tangents(ts, U):
    """Catmull-Rom slopes at the knots (one-sided at the ends)."""
    d = (U[1:] - U[:-1]) / (ts[1:] - ts[:-1])[:, None]
    inner = 0.5 * (d[1:] + d[:-1])
    return jnp.concatenate([d[:1], inner, d[-1:]])


@pytree_dataclass
class ScheduledMoment(Aero):
    """Body moments from a schedule, as moment coefficients (module docstring).

    Attributes:
        schedule: a :class:`Schedule` whose value has one column per axis in ``axes``.
        S_m2: reference area [m²] (the vehicle's).
        L_axes_m: (3,) reference lengths of the roll, pitch, yaw moments [m] (the
            vehicle's ``L_axes_m``).
        axes: the body axes (0 roll, 1 pitch, 2 yaw) the schedule's columns drive (static).
        eps: the smoothing of ``|M|`` in :meth:`impulse` [N m].
    """

    schedule: Schedule
    S_m2: jax.Array
    L_axes_m: jax.Array
    axes: tuple = static((1, 2))
    eps: float = static(1e-3)

    def moment(self, t):
        """(3,) the commanded body moment [N m] at ``t``."""
        u = jnp.atleast_1d(self.schedule(t))
        M = jnp.zeros(3)
        for j, ax in enumerate(self.axes):
            M = M.at[ax].set(u[j])
        return M

    def __call__(self, fc, ctx):
        M = self.moment(ctx.t)
        QSL = fc.Q * self.S_m2 * jnp.asarray(self.L_axes_m, float)
        Cl = jnp.where(QSL > 0, M / jnp.where(QSL > 0, QSL, 1.0), 0.0)
        z = jnp.zeros(3)
        return ok(jnp.concatenate([z, Cl]))

    def impulse(self):
        """``∫ Σ sqrt(M_i² + ε²) dt`` over the knots (trapezoid) [N m s]."""
        ts = jnp.asarray(self.schedule.t_s, float)
        u = jnp.asarray(self.schedule.u, float)
        a = jnp.sqrt(u * u + self.eps ** 2)
        a = a if a.ndim == 2 else a[:, None]
        w = jnp.diff(ts)
        return jnp.sum(0.5 * w[:, None] * (a[1:] + a[:-1]))
