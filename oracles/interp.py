"""Array-API generic, differentiable interpolation helpers (public: the surrogate models, the
US76 layers and wind profiles of :mod:`sixdof_jax.env`, and the jet schedules use them).

Every function takes the array namespace ``xp`` (``numpy`` or ``jax.numpy``) and uses only
``where``/arithmetic/indexing, so the same code runs in a numpy-only process and traces under
``jax.jit``, ``jax.vmap`` and ``jax.grad``. Slopes are computed from the node values inside
``xp``, so derivatives with respect to the node values flow too (the table is a parameter).

The monotone cubic is PCHIP as in Fritsch & Carlson (1980, SIAM J. Numer. Anal. 17(2)) with the
weighted-harmonic-mean interior slopes of Fritsch & Butland (1984, SIAM J. Sci. Stat. Comput.
5(2)) and the shape-preserving three-point end slopes of Moler, *Numerical Computing with
MATLAB* §3.6 (``pchiptx.m``): the same algorithm as ``scipy.interpolate.PchipInterpolator``,
so scipy is an independent reference for the tests.
"""

from __future__ import annotations

import bisect
import math

import numpy

__all__ = ["clamp", "count_at_or_below", "floats", "hermite", "pchip", "pchip_slopes",
           "smoothstep"]


class floats:  # noqa: N801 - used like a module, as ``xp``
    """An array namespace for one condition on the host: scalars as Python floats.

    The surrogates' ``evaluate`` and the helpers here run unchanged with ``xp=floats`` when the
    query is one flight condition: each ``where`` is a Python conditional, each scalar a float,
    so a call costs microseconds instead of numpy's per-operation overhead on 0-d arrays (the
    same IEEE double arithmetic). Arrays (tables, prepared with ``numpy``) pass through
    :meth:`asarray` unchanged; results with a length are numpy arrays (:meth:`stack`). Not for
    vectors of conditions: use ``numpy`` there.
    """

    int32 = int
    sin, cos, sqrt = staticmethod(math.sin), staticmethod(math.cos), staticmethod(math.sqrt)
    abs = staticmethod(abs)

    @staticmethod
    def asarray(x, dtype=None):
        if type(x) is float or isinstance(x, numpy.ndarray) and x.ndim:
            return x
        return float(x)

    @staticmethod
    def where(cond, a, b):
        return a if cond else b

    @staticmethod
    def logical_not(x):
        return not x

    @staticmethod
    def stack(xs, axis=0):
        return numpy.array(xs, dtype=float)

    @staticmethod
    def count_at_or_below(breaks, xq):
        # the count of a sorted table's entries <= xq; NaN counts 0, as in count_at_or_below
        return bisect.bisect_right(breaks, xq) if xq == xq else 0


def clamp(x, lo, hi, xp):
    """Clamp a scalar to ``[lo, hi]`` and say whether it was outside.

    Returns ``(x_clamped, outside)``. NaN counts as outside (and stays NaN). ``where`` rather
    than ``clip`` so the derivative is exactly 1 inside, boundaries included, and 0 outside.
    """
    x = xp.asarray(x)
    inside = (x >= lo) & (x <= hi)
    xc = xp.where(x < lo, lo, xp.where(x > hi, hi, x))
    return xc, xp.logical_not(inside)


def _safe_div(num, den, ok, xp):
    """``num / den`` where ``ok``, else 0, with no inf/NaN in either branch's gradient."""
    den_safe = xp.where(ok, den, 1.0)
    return xp.where(ok, num / den_safe, 0.0)


def _edge_slope(h0, h1, m0, m1, xp):
    """Shape-preserving non-centred three-point end slope (Moler, pchiptx.m)."""
    d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    wrong_sign = xp.sign(d) != xp.sign(m0)
    too_steep = (xp.sign(m0) != xp.sign(m1)) & (xp.abs(d) > 3.0 * xp.abs(m0))
    return xp.where(wrong_sign, 0.0, xp.where(too_steep, 3.0 * m0, d))


def pchip_slopes(x, y, xp):
    """Node slopes ``d`` of the monotone piecewise cubic through (x, y).

    ``x`` has shape ``(n,)``, n >= 3, increasing; ``y`` shape ``(n,)`` or ``(n, k)`` (k curves
    on the same nodes); ``d`` has the shape of ``y``.

    Interior: zero at a local extremum or flat segment, else the weighted harmonic mean
    ``(w1 + w2) / (w1/m_{k-1} + w2/m_k)``, ``w1 = 2h_k + h_{k-1}``, ``w2 = h_k + 2h_{k-1}``,
    which satisfies the Fritsch–Carlson monotonicity region |d_k| <= 3 min|m|.
    """
    x = xp.asarray(x)
    y = xp.asarray(y)
    if x.shape[0] < 3:
        raise ValueError(f"pchip_slopes needs at least 3 nodes, got x of shape {x.shape}")
    h = xp.reshape(x[1:] - x[:-1], (x.shape[0] - 1,) + (1,) * (y.ndim - 1))
    m = (y[1:] - y[:-1]) / h
    h_prev, h_next = h[:-1], h[1:]
    m_prev, m_next = m[:-1], m[1:]
    w1 = 2.0 * h_next + h_prev
    w2 = h_next + 2.0 * h_prev
    same_sign = (m_prev * m_next) > 0.0
    # double-where: the masked branch divides by 1, so no NaN reaches the gradient
    inv_prev = _safe_div(w1, m_prev, same_sign, xp)
    inv_next = _safe_div(w2, m_next, same_sign, xp)
    interior = _safe_div(w1 + w2, inv_prev + inv_next, same_sign, xp)
    d_first = _edge_slope(h[0], h[1], m[0], m[1], xp)
    d_last = _edge_slope(h[-1], h[-2], m[-1], m[-2], xp)
    return xp.concatenate([d_first[None], interior, d_last[None]], axis=0)


#: tables up to this length are searched by unrolled comparisons, longer ones by one reduction
_UNROLL_MAX = 32


def count_at_or_below(breaks, xq, xp):
    """How many entries of the 1-D ``breaks`` are ``<= xq`` (scalar ``xq``): for a sorted
    table, ``searchsorted(breaks, xq, side="right")``, i.e. the interval index of a lookup.

    Why not ``searchsorted``: in ``jax.numpy`` it is a binary-search ``while`` loop, and inside
    the propagator's step loop that is a nested loop at every RK4 stage (several kernels per
    iteration on XLA:CPU). A sum of comparisons is elementwise and fuses with its neighbours;
    it is unrolled for short tables (a reduction over a short minor axis is a loop of its own
    under ``vmap``). A NaN ``xq`` counts 0 (the first interval).
    """
    own = getattr(xp, "count_at_or_below", None)  # the host namespace's bisection (floats)
    if own is not None:
        return own(breaks, xq)
    n = breaks.shape[0]
    if n > _UNROLL_MAX:
        return xp.sum(xq >= breaks)
    c = xp.zeros(xp.shape(xq), dtype=xp.int32)
    for k in range(n):
        c = c + (xq >= breaks[k]).astype(xp.int32)
    return c


def hermite(xq, x, y, d, xp):
    """The cubic Hermite interpolant with node values ``y`` and slopes ``d``, at scalar ``xq``.

    ``y`` and ``d`` have shape ``(n,)`` or ``(n, k)``; the result has shape ``()`` or ``(k,)``.

    ``xq`` must already lie in ``[x[0], x[-1]]`` (use :func:`clamp`); outside it the end
    cubic would be extrapolated.
    """
    x = xp.asarray(x)
    y = xp.asarray(y)
    d = xp.asarray(d)
    n = x.shape[0]
    # interval index 0..n-2: the count of interior nodes at or left of xq
    i = count_at_or_below(x[1 : n - 1], xq, xp)
    x0, x1 = x[i], x[i + 1]
    h = x1 - x0
    t = (xq - x0) / h
    u = 1.0 - t
    h00 = (1.0 + 2.0 * t) * u * u
    h10 = t * u * u
    h01 = t * t * (3.0 - 2.0 * t)
    h11 = -t * t * u
    return h00 * y[i] + h10 * h * d[i] + h01 * y[i + 1] + h11 * h * d[i + 1]


def pchip(xq, x, y, xp):
    """Monotone piecewise-cubic (PCHIP) value(s) at scalar ``xq`` in ``[x[0], x[-1]]``.

    C1 in ``xq``; ``y`` of shape ``(n,)`` or ``(n, k)`` as for :func:`pchip_slopes`.
    """
    return hermite(xq, x, y, pchip_slopes(x, y, xp), xp)


def smoothstep(xq, x0, x1, y0, y1, xp):
    """C1 monotone blend from ``y0`` (xq <= x0) to ``y1`` (xq >= x1), constant outside.

    The cubic Hermite with zero end slopes: used where only two nodes exist, so the curve
    neither extrapolates a two-point trend nor has a kink at the nodes.
    """
    t = (xq - x0) / (x1 - x0)
    t = xp.where(t < 0.0, 0.0, xp.where(t > 1.0, 1.0, t))
    s = t * t * (3.0 - 2.0 * t)
    return y0 + (y1 - y0) * s
