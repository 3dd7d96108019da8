"""JAX's default random bits (Threefry-2x32) computed in numpy, exactly.

A Monte Carlo chunk's draws are ``jax.random`` draws (:mod:`sixdof_jax.batch.dispersions`:
sample ``i`` of target ``T`` uses ``fold_in(fold_in(key(seed), i), crc32(T))``). Under XLA:CPU
the Threefry hash lowers to a loop of twenty rounds per call, and a program with one chain per
dispersed quantity took seconds to compile for milliseconds of work. The hash is integer
arithmetic on ``uint32`` (additions modulo 2^32, rotations, exclusive or), so numpy gives the
same bits with no compile at all; only the conversion of the bits to floats stays in a JAX
program (:func:`sixdof_jax.batch.samplers.offsets`), so the draws are the same numbers.

What is reproduced (``jax/_src/random/threefry2x32.py``, jax's default implementation with
``jax_threefry_partitionable`` on, the default since jax 0.5):

* the hash ``threefry2x32_p`` (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3",
  SC 2011: 20 rounds, key injections every four),
* ``key(seed)`` of a 64-bit seed: the pair ``(seed >> 32, seed & 0xFFFFFFFF)``,
* ``fold_in(key, d)``: the hash of the counts ``(0, uint32(d))`` under ``key``,
* ``random_bits(key, 64, shape)``: the hash of the 64-bit element index split into its high
  and low words; the high word of the result is the high word of each 64-bit value.

:func:`available` says whether JAX is set up so (the implementation and the partitionable
flag); the callers fall back to ``jax.random`` otherwise. ``tests/batch/test_threefry.py``
compares every function with ``jax.random`` bit for bit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["available", "hash2x32", "key", "fold_in", "random_bits64"]

_ROT = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)


def available() -> bool:
    """Whether ``jax.random`` uses the Threefry layout reproduced here: the default
    implementation ``threefry2x32`` and ``jax_threefry_partitionable`` on."""
    import jax

    return (jax.config.jax_default_prng_impl == "threefry2x32"
            and bool(jax.config.jax_threefry_partitionable))


def _rotl(x, d: int):
    return (x << np.uint32(d)) | (x >> np.uint32(32 - d))


def hash2x32(k1, k2, x1, x2):
    """The Threefry-2x32 hash of the counts ``(x1, x2)`` under the key ``(k1, k2)`` (all
    ``uint32``, broadcast together) -> ``(y1, y2)``."""
    k1, k2, x1, x2 = np.broadcast_arrays(*(np.asarray(a, np.uint32) for a in (k1, k2, x1, x2)))
    ks = (k1, k2, k1 ^ k2 ^ _PARITY)
    with np.errstate(over="ignore"):  # additions modulo 2^32 are the algorithm
        x1, x2 = x1 + ks[0], x2 + ks[1]
        for r in range(5):  # five groups of four rounds, a key injection after each
            for d in _ROT[r % 2]:
                x1 = x1 + x2
                x2 = _rotl(x2, d) ^ x1
            x1 = x1 + ks[(r + 1) % 3]
            x2 = x2 + ks[(r + 2) % 3] + np.uint32(r + 1)
    return x1, x2


def key(seed: int) -> np.ndarray:
    """The key data of ``jax.random.key(seed)`` for a seed in [0, 2^63): (2,) ``uint32``."""
    s = int(seed)
    if not 0 <= s < 2**63:
        raise ValueError(f"seed must be in [0, 2**63), got {seed!r}")
    return np.array([s >> 32, s & 0xFFFFFFFF], dtype=np.uint32)


def fold_in(keys, data) -> np.ndarray:
    """``jax.random.fold_in`` of key data ``keys`` (..., 2) and integers ``data`` (broadcast
    against ``keys[..., 0]``; taken modulo 2^32 as JAX does) -> key data (..., 2)."""
    keys = np.asarray(keys, np.uint32)
    d = np.asarray(np.asarray(data).astype(np.int64) & 0xFFFFFFFF, np.uint32)
    y1, y2 = hash2x32(keys[..., 0], keys[..., 1], np.uint32(0), d)
    return np.stack([y1, y2], axis=-1)


def random_bits64(keys, shape: tuple[int, ...]) -> np.ndarray:
    """``jax.random.bits(key, shape, uint64)`` of every key in ``keys`` (..., 2) -> ``uint64``
    of shape ``keys.shape[:-1] + shape``."""
    keys = np.asarray(keys, np.uint32)
    shape = tuple(int(n) for n in shape)
    idx = np.arange(int(np.prod(shape, dtype=np.int64)), dtype=np.uint64).reshape(shape)
    hi, lo = (idx >> np.uint64(32)).astype(np.uint32), (idx & np.uint64(0xFFFFFFFF)).astype(
        np.uint32)
    lead = keys.shape[:-1]
    k1 = keys[..., 0].reshape(lead + (1,) * len(shape))
    k2 = keys[..., 1].reshape(lead + (1,) * len(shape))
    y1, y2 = hash2x32(k1, k2, hi, lo)
    return (y1.astype(np.uint64) << np.uint64(32)) | y2.astype(np.uint64)
