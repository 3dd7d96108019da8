"""``jax.random``'s samplers as arithmetic on given random bits.

``jax.random.uniform``, ``normal`` and ``truncated_normal`` each draw 64 random bits per
number (Threefry, :mod:`sixdof_jax.batch.threefry`) and turn them into floats; :func:`offsets`
is that second half, written from ``jax/_src/random/core.py`` (``_uniform``,
``_normal_real``, ``_truncated_normal``), on bits computed elsewhere. The pieces are jitted
where ``jax.random`` jits them: outside a program a jitted piece is fused and rounded as
``jax.random``'s is, where op-by-op arithmetic would not be. The numbers are ``jax.random``'s,
bit for bit (``tests/batch/test_threefry.py``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["offsets"]


def offsets(dist: str, shape: tuple[int, ...], bits, params: dict) -> jax.Array:
    """Draws δ of a distribution from their random bits: ``bits`` ``uint64`` of shape
    ``lead + shape`` (``jax.random.bits(key, shape, uint64)`` of each key) -> δ of the same
    shape; ``params`` as :meth:`~sixdof_jax.batch.dispersions.Dispersion.params` (arrays,
    or traced: one program serves every quantity of a distribution and shape). The
    arithmetic of ``jax.random`` on those bits (module docstring), so the numbers are its
    draws (``fixed`` takes only the bits' shape)."""
    f = lambda a: jnp.asarray(a, dtype=float)  # noqa: E731
    if dist == "fixed":
        return jnp.broadcast_to(f(params["value"]), jnp.shape(bits))
    if dist == "uniform":
        return _uniform(bits, f(params["lo"]), f(params["hi"]), shape)
    mean, sigma = f(params["mean"]), f(params["sigma"])
    if dist == "normal":
        return mean + sigma * _normal(bits, shape)
    # truncnormal: a standard normal truncated to the bounds in sigma units
    safe = jnp.where(sigma > 0, sigma, 1.0)
    z = _truncated_normal(bits, (f(params["lo"]) - mean) / safe,
                          (f(params["hi"]) - mean) / safe, shape)
    return mean + sigma * z


_SQRT2 = np.array(np.sqrt(2.0))
_ONE_BITS = np.array(1.0).view(np.uint64)  # 1.0's bit pattern: exponent 0, mantissa 0


@functools.partial(jax.jit, static_argnums=(3,))
def _uniform(bits, lo, hi, shape):
    """``jax.random.uniform``'s floats in [lo, hi) from 64 random bits each: 52 of them as
    the mantissa of a number in [1, 2), less 1, scaled."""
    lo = jnp.broadcast_to(jnp.asarray(lo, float), jnp.broadcast_shapes(jnp.shape(lo), shape))
    hi = jnp.broadcast_to(jnp.asarray(hi, float), jnp.broadcast_shapes(jnp.shape(hi), shape))
    fb = jax.lax.shift_right_logical(bits, jnp.asarray(np.uint64(12))) | jnp.asarray(_ONE_BITS)
    floats = jax.lax.bitcast_convert_type(fb, jnp.float64) - 1.0
    return jnp.maximum(lo, floats * (hi - lo) + lo)


@functools.partial(jax.jit, static_argnums=(1,))
def _normal(bits, shape):
    """``jax.random.normal``: ``√2 erf⁻¹(u)``, u uniform in (-1, 1)."""
    u = _uniform(bits, np.nextafter(-1.0, 0.0), 1.0, shape)
    return jax.lax.mul(_SQRT2, jax.lax.erf_inv(u))


@functools.partial(jax.jit, static_argnums=(3,))
def _truncated_normal(bits, lower, upper, shape):
    """``jax.random.truncated_normal``: the normal's inverse CDF of a uniform between the
    bounds' CDFs, clipped inside the open interval."""
    u = _uniform(bits, jax.lax.erf(lower / _SQRT2), jax.lax.erf(upper / _SQRT2), shape)
    return jnp.clip(_SQRT2 * jax.lax.erf_inv(u),
                    jax.lax.nextafter(jax.lax.stop_gradient(lower), jnp.asarray(np.inf)),
                    jax.lax.nextafter(jax.lax.stop_gradient(upper), jnp.asarray(-np.inf)))
