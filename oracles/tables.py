"""N-dimensional table interpolation on a rectilinear grid, written once for numpy and JAX.

Every function takes the array namespace ``xp`` (``numpy`` or ``jax.numpy``), like
:mod:`oracles.interp` (whose 1-D monotone cubic it reuses), so the same code serves a
numpy-only oracle process and ``jax.jit`` / ``vmap`` / ``grad``; derivatives flow with
respect to the query **and** to the table values (the values are gathered, never precomputed).

A table is ``breaks`` (d 1-D strictly increasing arrays, d >= 1) and ``values`` of shape
``(n_0, ..., n_{d-1}, *trailing)``: k coefficients on one grid are a trailing axis of k.
Two methods:

* ``"linear"``: multilinear, the tensor product of 1-D linear interpolation (the same
  interpolant as ``scipy.interpolate.RegularGridInterpolator(method="linear")``);
* ``"pchip"``: the tensor product of 1-D monotone cubics (Fritsch–Carlson / Fritsch–Butland
  slopes, :func:`oracles.interp.pchip`), reduced one axis at a time **from the last axis to
  the first**, the order of ``RegularGridInterpolator(method="pchip")`` (a PCHIP is not
  linear in its data, so the order matters). An axis of two nodes is linear there (as
  ``PchipInterpolator`` on two points), one of three uses the three.

Cost: only the nodes the query needs are read, a window of 2 (linear) or 4 (pchip) nodes per
axis: PCHIP's node slope uses its two neighbours only, and the end slopes the three end nodes,
so slopes on a 4-node window about the interval are those of the whole axis
(``tests/aero/test_table_interp.py`` checks it against scipy).

Outside the grid a query is clamped to the grid, axis by axis, and reported (the caller
decides: hold with a warning, or an error).
"""

from __future__ import annotations

import numpy

from oracles import interp

__all__ = ["METHODS", "check_grid", "interpolate", "window"]

METHODS = ("linear", "pchip")


def check_grid(breaks, values, method: str = "linear") -> None:
    """Raise ``ValueError`` (one line) unless ``breaks``/``values`` form a table for ``method``.

    Checks: 1 to 8 axes, each 1-D with >= 2 finite strictly increasing nodes; ``values`` of
    shape ``(n_0, ..., n_{d-1}, ...)`` and finite. numpy only (concrete arrays).
    """
    if method not in METHODS:
        raise ValueError(f"method {method!r} is not one of {', '.join(METHODS)}")
    breaks = [numpy.asarray(b, dtype=float) for b in breaks]
    if not 1 <= len(breaks) <= 8:
        raise ValueError(f"a table has 1 to 8 axes, got {len(breaks)}")
    for j, b in enumerate(breaks):
        if b.ndim != 1 or b.shape[0] < 2:
            raise ValueError(f"axis {j}: needs a 1-D array of at least 2 nodes, got shape "
                             f"{b.shape}")
        if not numpy.all(numpy.isfinite(b)) or not numpy.all(numpy.diff(b) > 0.0):
            raise ValueError(f"axis {j}: nodes must be finite and strictly increasing, got "
                             f"{b.tolist()}")
    v = numpy.asarray(values, dtype=float)
    n = tuple(b.shape[0] for b in breaks)
    if v.shape[:len(n)] != n:
        raise ValueError(f"values of shape {v.shape} do not match the grid {n}")
    if not numpy.all(numpy.isfinite(v)):
        raise ValueError("values must be finite")


def window(x, xq, width: int, xp):
    """Start index of the ``width``-node window of the 1-D nodes ``x`` used at ``xq``.

    ``width`` 2: the interval ``i`` with ``x[i] <= xq < x[i+1]`` (the last interval at and
    beyond the end); 4: ``clip(i - 1, 0, n - 4)``, so the window holds the interval's two
    nodes and the neighbours their slopes need. ``xq`` is clamped to the nodes already.
    """
    n = x.shape[0]
    i = interp.count_at_or_below(x[1:n - 1], xq, xp)  # 0 .. n-2, no search loop
    if width == 2 or n <= width:
        return i if width == 2 else xp.zeros_like(i)
    s = i - 1
    return xp.where(s < 0, 0, xp.where(s > n - width, n - width, s))


def _width(n: int, method: str) -> int:
    if method == "linear" or n == 2:
        return 2
    return min(4, n)


def _reduce_axis(xw, y, xq, width: int, xp):
    """Interpolate ``y`` (``width``, m) along its first axis at ``xq`` -> (m,)."""
    if width == 2:
        t = (xq - xw[0]) / (xw[1] - xw[0])
        return y[0] + t * (y[1] - y[0])
    return interp.pchip(xq, xw, y, xp)


def interpolate(breaks, values, q, method: str = "linear", xp=numpy):
    """The table's value at the query ``q`` (d scalars), clamped to the grid.

    Arguments:
        breaks: d 1-D strictly increasing node arrays (checked by :func:`check_grid` where
            the table is read, not here: this runs traced).
        values: ``(n_0, ..., n_{d-1}, *trailing)``.
        q: d scalar coordinates, in the units of ``breaks``.
        method: ``"linear"`` or ``"pchip"`` (module docstring).
        xp: ``numpy`` or ``jax.numpy``.

    Returns:
        ``(value, outside)``: the value of shape ``trailing``, and a boolean scalar, True
        when any coordinate was outside its axis (or NaN) and so was clamped.
    """
    if method not in METHODS:
        raise ValueError(f"method {method!r} is not one of {', '.join(METHODS)}")
    d = len(breaks)
    if len(q) != d:
        raise ValueError(f"a query of {len(q)} coordinates for a table of {d} axes")
    v = xp.asarray(values)
    trailing = v.shape[d:]
    outside = None
    xws, qcs, widths = [], [], []
    for j in range(d):
        x = xp.asarray(breaks[j])
        qc, out = interp.clamp(q[j], x[0], x[-1], xp)
        outside = out if outside is None else outside | out
        w = _width(x.shape[0], method)
        idx = window(x, qc, w, xp) + xp.arange(w)
        v = xp.take(v, idx, axis=j)  # the window only: (w_0, ..., w_{d-1}, *trailing)
        xws.append(xp.take(x, idx, axis=0))
        qcs.append(qc)
        widths.append(w)
    for j in range(d - 1, -1, -1):  # last axis first, as scipy's RegularGridInterpolator
        lead = v.shape[:j]
        y = xp.reshape(xp.moveaxis(v, j, 0), (widths[j], -1))
        v = xp.reshape(_reduce_axis(xws[j], y, qcs[j], widths[j], xp), lead + trailing)
    return v, outside
