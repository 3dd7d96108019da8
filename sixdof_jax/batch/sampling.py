"""The draws of many samples at once: :func:`~sixdof_jax.batch.dispersions.draw` vmapped over
the sample index, the same numbers bit for bit, in programs that compile in a fraction of the
time.

``jax.vmap(draw)`` compiled as one program holds one random chain per dispersion (two
``fold_in`` and one ``random_bits``, each a threefry hash of twenty rounds), and XLA:CPU's
optimizing backend spends seconds on those integer kernels for milliseconds of work. Here the
work is cut in two:

* :func:`draw_bits` (one program, compiled with ``xla_backend_optimization_level=0``): the
  keys of every sample and dispersion by the documented scheme ``fold_in(fold_in(key(seed),
  i), crc32(target))`` (two batched ``fold_in`` s) and the random bits of each draw
  (``jax.random.bits``, one call per kind of draw). It is integer arithmetic only, which has
  no rounding, so the optimization level cannot change a bit of it; unoptimized it compiles
  in a tenth of the time.
* :func:`from_bits` (traced into the caller's program): the floating-point steps of
  ``jax.random.uniform``, ``normal`` and ``truncated_normal`` (JAX 0.10's
  ``jax._src.random.core``: the 52 mantissa bits under an exponent of 1, shifted and scaled;
  ``sqrt(2) erfinv(u)``; the truncated normal's ``erf`` bounds and clip) applied to those
  bits, then ``mean + sigma z`` as :meth:`Dispersion.sample` does. These run in the caller's
  optimized program, where the floating-point code is compiled as in ``jax.random``'s own.

``tests/batch/test_sampling.py`` checks the draws of every distribution and shape, and the
dispersed models and states, bit for bit against ``jax.random`` called as ``draw`` calls it.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from sixdof_jax.batch.dispersions import _PARAMS, _salt

__all__ = ["draw_bits", "from_bits", "draw_batch", "BITS_OPTIONS"]

#: XLA options of :func:`draw_bits`: integer arithmetic is exact at any optimization level
BITS_OPTIONS = {"xla_backend_optimization_level": 0}

_SQRT2 = np.array(np.sqrt(2.0))
_ONE_BITS = np.array(1.0).view(np.uint64)


def _groups(dispersions) -> tuple[tuple[tuple, tuple[int, ...]], ...]:
    """``(((dist, shape), columns), ...)``: the dispersions that draw random bits, grouped by
    distribution and draw shape (a group is drawn and transformed together)."""
    out: dict[tuple, list[int]] = {}
    for j, d in enumerate(dispersions):
        if d.dist != "fixed":
            out.setdefault((d.dist, tuple(d.shape)), []).append(j)
    return tuple((k, tuple(c)) for k, c in out.items())


@functools.partial(jax.jit, static_argnames=("salts", "groups"), compiler_options=BITS_OPTIONS)
def _bits(idx, seed, *, salts, groups):
    key_i = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(seed), i))(idx)
    salt = jnp.asarray(salts, dtype=jnp.uint32)
    keys = jax.vmap(lambda k: jax.vmap(lambda s: jax.random.fold_in(k, s))(salt))(key_i)
    return tuple(
        jax.vmap(jax.vmap(lambda k, s=shape: jax.random.bits(k, s, jnp.uint64)))(
            keys[:, np.asarray(cols)])
        for (_, shape), cols in groups)


def draw_bits(dispersions, seed, idx) -> tuple[jax.Array, ...]:
    """The random bits of the draws of samples ``idx`` (a (B,) int array), one ``(B, g,
    *shape)`` uint64 array per group of :func:`_groups` (``fixed`` dispersions draw none).
    One compiled program (``BITS_OPTIONS``) per set of targets and shapes; ``seed`` and
    ``idx`` are its inputs."""
    dispersions = tuple(dispersions)
    salts = tuple(_salt(d.target) for d in dispersions)
    return _bits(jnp.asarray(idx), seed, salts=salts, groups=_groups(dispersions))


def _uniform(bits, minval, maxval):
    """``jax.random.uniform``'s arithmetic on its 64 random bits (float64)."""
    float_bits = lax.bitwise_or(lax.shift_right_logical(bits, jnp.array(12, jnp.uint64)),
                                jnp.asarray(_ONE_BITS, dtype=jnp.uint64))
    floats = lax.bitcast_convert_type(float_bits, jnp.float64) - jnp.array(1.0)
    minval = lax.broadcast_to_rank(lax.convert_element_type(minval, jnp.float64), bits.ndim)
    maxval = lax.broadcast_to_rank(lax.convert_element_type(maxval, jnp.float64), bits.ndim)
    return lax.max(minval, lax.reshape(floats * (maxval - minval) + minval, bits.shape))


def _stack(dispersions, cols, k, shape):
    return np.stack([np.broadcast_to(np.asarray(getattr(dispersions[j], k), dtype=float),
                                     shape) for j in cols])


def _offsets(dist, p, bits):
    """One sample's δ of a group of dispersions of ``dist`` (parameters ``p``, each stacked
    to ``(g, *shape)``) from their bits, as :meth:`Dispersion.sample` draws them."""
    if dist == "uniform":
        return _uniform(bits, p["lo"], p["hi"])
    mean, sigma = jnp.asarray(p["mean"]), jnp.asarray(p["sigma"])
    if dist == "normal":
        lo = np.nextafter(np.array(-1.0), np.array(0.0))
        z = lax.mul(_SQRT2, lax.erf_inv(_uniform(bits, lo, np.array(1.0))))
        return mean + sigma * z
    # truncnormal: a standard normal truncated to the bounds in sigma units
    safe = jnp.where(sigma > 0, sigma, 1.0)
    lower = (jnp.asarray(p["lo"]) - mean) / safe
    upper = (jnp.asarray(p["hi"]) - mean) / safe
    a, b = lax.erf(lower / _SQRT2), lax.erf(upper / _SQRT2)
    out = _SQRT2 * lax.erf_inv(_uniform(bits, a, b))
    z = jnp.clip(out, lax.nextafter(lax.stop_gradient(lower), np.array(np.inf)),
                 lax.nextafter(lax.stop_gradient(upper), np.array(-np.inf)))
    return mean + sigma * z


def from_bits(dispersions, bits) -> dict[str, jax.Array]:
    """One sample's offsets δ from its bits (:func:`draw_bits` of one sample: vmap over the
    batch): ``{target: δ}`` as :func:`~sixdof_jax.batch.dispersions.draw` gives them."""
    dispersions = tuple(dispersions)
    out = {d.target: jnp.broadcast_to(jnp.asarray(d.value, dtype=float), d.shape)
           for d in dispersions if d.dist == "fixed"}
    for ((dist, shape), cols), b in zip(_groups(dispersions), bits):
        p = {k: _stack(dispersions, cols, k, shape) for k in _PARAMS[dist]}
        vals = _offsets(dist, p, b)
        out.update({dispersions[j].target: vals[n] for n, j in enumerate(cols)})
    return {d.target: out[d.target] for d in dispersions}


def draw_batch(dispersions, seed, idx) -> dict[str, jax.Array]:
    """:func:`~sixdof_jax.batch.dispersions.draw` of every sample of ``idx``: ``{target: (B,
    *shape)}`` (on values; the two programs above, the second jitted here)."""
    dispersions = tuple(dispersions)
    bits = draw_bits(dispersions, seed, idx)
    return _from_bits_batch(bits, disp=dispersions, n=int(np.shape(idx)[0]))


@functools.partial(jax.jit, static_argnames=("disp", "n"))
def _from_bits_batch(bits, *, disp, n):
    return jax.vmap(lambda b: from_bits(disp, b), axis_size=n)(bits)
