"""oracles/tables.py: N-D multilinear and monotone-cubic interpolation, numpy and JAX.

References: scipy's RegularGridInterpolator (linear, and pchip: the tensor product reduced
from the last axis to the first), and PchipInterpolator applied axis by axis written here;
gradients against central finite differences.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator, RegularGridInterpolator

from oracles import tables

RNG = np.random.default_rng(20261223)


def _grid(ns, rng=RNG):
    """Uneven strictly increasing nodes and random values (2 trailing outputs)."""
    breaks = [np.cumsum(rng.uniform(0.2, 1.5, n)) - 1.0 for n in ns]
    return breaks, rng.normal(size=(*ns, 2))


def _queries(breaks, m, rng=RNG):
    return [[rng.uniform(b[0], b[-1]) for b in breaks] for _ in range(m)]


def _pchip_axis_by_axis(breaks, values, q):
    """Tensor-product PCHIP by scipy's 1-D PchipInterpolator, last axis first."""
    v = values
    for j in range(len(breaks) - 1, -1, -1):
        v = PchipInterpolator(breaks[j], v, axis=j)(q[j])
    return v


@pytest.mark.parametrize("ns", [(5,), (4, 3), (3, 4, 5), (2, 3, 4, 3)])
def test_multilinear_matches_scipy(ns):
    breaks, values = _grid(ns)
    ref = RegularGridInterpolator(breaks, values, method="linear")
    for q in _queries(breaks, 40) + [[b[0] for b in breaks], [b[-1] for b in breaks],
                                     [b[1] for b in breaks]]:
        v, out = tables.interpolate(breaks, values, q, "linear", np)
        np.testing.assert_allclose(v, ref(q)[0], rtol=0, atol=1e-14)
        assert not out


@pytest.mark.parametrize("ns", [(6,), (5, 4), (4, 6, 5), (4, 5, 4, 6)])
def test_pchip_matches_scipy(ns):
    breaks, values = _grid(ns)
    ref = RegularGridInterpolator(breaks, values, method="pchip")
    for q in _queries(breaks, 25) + [[b[-1] for b in breaks], [b[2] for b in breaks]]:
        v, _ = tables.interpolate(breaks, values, q, "pchip", np)
        np.testing.assert_allclose(v, ref(q)[0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(v, _pchip_axis_by_axis(breaks, values, q), rtol=0,
                                   atol=1e-13)


def test_pchip_short_axes_match_pchip_interpolator():
    """An axis of 3 nodes is PCHIP on three, one of 2 linear (PchipInterpolator on 2 points)."""
    breaks, values = _grid((3, 2, 5))
    for q in _queries(breaks, 30):
        v, _ = tables.interpolate(breaks, values, q, "pchip", np)
        np.testing.assert_allclose(v, _pchip_axis_by_axis(breaks, values, q), rtol=0,
                                   atol=1e-13)


def test_pchip_1d_is_monotone_and_shape_preserving():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    y = np.array([0.0, 0.0, 0.1, 3.0, 3.0, 3.2])  # monotone data with flat parts
    xs = np.linspace(0, 5, 501)
    f = np.array([tables.interpolate([x], y, [s], "pchip", np)[0] for s in xs])
    assert np.all(np.diff(f) >= -1e-15)
    np.testing.assert_allclose(f, PchipInterpolator(x, y)(xs), atol=1e-14)


def test_outside_is_clamped_and_reported():
    breaks, values = _grid((4, 5))
    for method in tables.METHODS:
        lo = [breaks[0][0] - 1.0, breaks[1][2]]
        v, out = tables.interpolate(breaks, values, lo, method, np)
        v_edge, out_edge = tables.interpolate(breaks, values, [breaks[0][0], breaks[1][2]],
                                              method, np)
        assert out and not out_edge
        np.testing.assert_array_equal(v, v_edge)
        _, out_nan = tables.interpolate(breaks, values, [np.nan, breaks[1][0]], method, np)
        assert out_nan


@pytest.mark.parametrize("method", tables.METHODS)
def test_numpy_and_jax_agree_to_roundoff(method):
    breaks, values = _grid((5, 4, 6))
    f = jax.jit(lambda q, v: tables.interpolate([jnp.asarray(b) for b in breaks], v,
                                                [q[0], q[1], q[2]], method, jnp))
    for q in _queries(breaks, 20):
        a, out_a = tables.interpolate(breaks, values, q, method, np)
        b, out_b = f(jnp.asarray(q), jnp.asarray(values))
        np.testing.assert_allclose(np.asarray(b), a, rtol=0, atol=4e-15)
        assert bool(out_b) == bool(out_a)


@pytest.mark.parametrize("method", tables.METHODS)
def test_gradients_in_query_and_values_match_finite_differences(method):
    breaks, values = _grid((5, 4, 6))
    jb = [jnp.asarray(b) for b in breaks]

    def f(q, v):  # a scalar of both the query and the table values
        out, _ = tables.interpolate(jb, v, [q[0], q[1], q[2]], method, jnp)
        return out[0] + 0.3 * out[1]

    g = jax.jit(jax.grad(f, argnums=(0, 1)))
    f = jax.jit(f)
    for q in _queries(breaks, 2):
        q = jnp.asarray(q)
        gq, gv = g(q, jnp.asarray(values))
        h = 1e-6
        for j in range(3):
            e = jnp.zeros(3).at[j].set(h)
            fd = (f(q + e, values) - f(q - e, values)) / (2 * h)
            np.testing.assert_allclose(gq[j], fd, rtol=1e-6, atol=1e-8)
        # the table values: the derivative at a few nodes (zero away from the query)
        idx = [tuple(RNG.integers(0, n) for n in values.shape) for _ in range(6)]
        idx += [tuple(int(np.argmin(np.abs(b - float(qj)))) for b, qj in zip(breaks, q))
                + (0,)]
        for i in idx:
            e = np.zeros_like(values)
            e[i] = 1e-6
            fd = (f(q, values + e) - f(q, values - e)) / 2e-6
            np.testing.assert_allclose(gv[i], fd, rtol=1e-6, atol=1e-9)
        # linear in the values for the multilinear table: the gradient is the weights
        if method == "linear":
            assert np.isclose(float(jnp.sum(gv[..., 0])), 1.0)


def test_check_grid_refuses_bad_tables():
    with pytest.raises(ValueError, match="strictly increasing"):
        tables.check_grid([np.array([0.0, 2.0, 1.0])], np.zeros(3))
    with pytest.raises(ValueError, match="do not match"):
        tables.check_grid([np.array([0.0, 1.0])], np.zeros(3))
    with pytest.raises(ValueError, match="at least 2"):
        tables.check_grid([np.array([0.0])], np.zeros(1))
    with pytest.raises(ValueError, match="finite"):
        tables.check_grid([np.array([0.0, 1.0])], np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="method"):
        tables.interpolate([np.array([0.0, 1.0])], np.zeros(2), [0.5], "cubic", np)
