"""JAX's Threefry random bits in numpy (``sixdof_jax.batch.threefry``) and the draws made from
them (``Dispersion.from_bits``) are ``jax.random``'s, bit for bit.

The references are ``jax.random`` itself (``key``, ``fold_in``, ``bits``, ``normal``,
``uniform``, ``truncated_normal``), called here directly: a third-party implementation.
"""

from __future__ import annotations

import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sixdof_jax.batch import dispersions as D
from sixdof_jax.batch import threefry

SEEDS = [0, 1, 12345, 2**32 + 7, 2**63 - 1]


@pytest.mark.parametrize("seed", SEEDS)
def test_key_fold_in_and_bits_are_jax_randoms(seed):
    k = jax.random.key(seed)
    kd = np.asarray(jax.random.key_data(k))
    np.testing.assert_array_equal(threefry.key(seed), kd)
    # data past 2**32 wrap as JAX converts a traced int64 to uint32
    data = jnp.asarray([0, 1, 7, 2**31 + 5, 2**32 - 1, 2**33 + 3, 2**40], jnp.int64)
    ref = jax.jit(jax.vmap(lambda d: jax.random.key_data(jax.random.fold_in(k, d))))(data)
    np.testing.assert_array_equal(threefry.fold_in(kd, np.asarray(data)), np.asarray(ref))
    for shape in [(), (1,), (2,), (3,), (8,), (2, 3), (5, 7)]:
        ref = np.asarray(jax.random.bits(k, shape, jnp.uint64))
        got = threefry.random_bits64(kd, shape)
        assert got.shape == ref.shape and got.dtype == np.uint64
        np.testing.assert_array_equal(got, ref, err_msg=str(shape))


def test_a_batch_of_keys_hashes_each_key():
    keys = np.asarray(jax.random.key_data(jax.random.split(jax.random.key(3), 6)))
    got = threefry.random_bits64(keys, (4,))
    for i in range(6):
        ref = jax.random.bits(jax.random.wrap_key_data(jnp.asarray(keys[i])), (4,), jnp.uint64)
        np.testing.assert_array_equal(got[i], np.asarray(ref))


def test_bad_seeds_are_refused():
    for bad in (-1, 2**63):
        with pytest.raises(ValueError, match="seed must be in"):
            threefry.key(bad)


DISP = (
    D.Dispersion("n0", "normal", sigma=0.01),
    D.Dispersion("n1", "normal", mean=0.1, sigma=[0.3, 0.0, 2.0]),
    D.Dispersion("n2", "normal", mean=1.0, sigma=[[1.0, 2.0], [3.0, 4.0]]),
    D.Dispersion("u0", "uniform", lo=-0.1, hi=0.2),
    D.Dispersion("u1", "uniform", lo=[-1.0, 0.0, 0.0], hi=[1.0, 2.0, 3.5]),
    D.Dispersion("t0", "truncnormal", sigma=0.05, lo=-0.1, hi=0.15),
    D.Dispersion("t1", "truncnormal", mean=[0.1, 0.0], sigma=[1.0, 0.0], lo=[-0.5, -1.0],
                 hi=[2.0, 1.0]),
    D.Dispersion("f0", "fixed", value=[1.0, 2.0]),
)


def _reference(seed, i):
    """One sample's draws straight from jax.random with the documented keys."""
    key_i = jax.random.fold_in(jax.random.key(seed), i)
    out = {}
    for d in DISP:
        k = jax.random.fold_in(key_i, zlib.crc32(d.target.encode()) & 0x7FFFFFFF)
        f = lambda a: jnp.asarray(a, dtype=float)  # noqa: E731
        if d.dist == "fixed":
            out[d.target] = jnp.broadcast_to(f(d.value), d.shape)
        elif d.dist == "uniform":
            out[d.target] = jax.random.uniform(k, d.shape, minval=f(d.lo), maxval=f(d.hi))
        elif d.dist == "normal":
            out[d.target] = f(d.mean) + f(d.sigma) * jax.random.normal(k, d.shape)
        else:
            m, s = f(d.mean), f(d.sigma)
            safe = jnp.where(s > 0, s, 1.0)
            out[d.target] = m + s * jax.random.truncated_normal(
                k, (f(d.lo) - m) / safe, (f(d.hi) - m) / safe, d.shape)
    return out


@pytest.mark.parametrize("seed", [0, 2**40 + 1])
def test_draws_from_numpy_bits_are_the_jax_random_draws(seed):
    idx = np.r_[0:3000, 2**32 + 5, 2**33]
    ref = jax.jit(jax.vmap(lambda i: _reference(seed, i)))(jnp.asarray(idx))
    bits = D.random_bits(DISP, seed, idx)
    got = jax.jit(lambda b: D.from_bits(DISP, b))(bits)
    traced = jax.jit(jax.vmap(lambda i: D.draw(DISP, seed, i)))(jnp.asarray(idx))
    for d in DISP:
        r = np.asarray(ref[d.target])
        assert r.shape == (len(idx),) + d.shape
        np.testing.assert_array_equal(np.asarray(got[d.target]), r, err_msg=d.target)
        np.testing.assert_array_equal(np.asarray(traced[d.target]), r, err_msg=d.target)
    # the Monte Carlo chunk's programs: one per distribution and shape, the parameters their
    # arguments (a truncated normal's are constants: XLA folds the erf of its bounds)
    from sixdof_jax.montecarlo import chunks

    for d in DISP:
        got = (chunks._draw_constant(bits[d.target], disp=(d,)) if d.dist == "truncnormal"
               else chunks._draw(bits[d.target], d.params(), dist=d.dist, shape=d.shape))
        np.testing.assert_array_equal(np.asarray(got), np.asarray(ref[d.target]),
                                      err_msg=d.target)
    # one draw outside any program: jax.random's own pieces are jitted, so are ours
    one, ref1 = D.draw(DISP, seed, jnp.asarray(17)), _reference(seed, jnp.asarray(17))
    for d in DISP:
        np.testing.assert_array_equal(np.asarray(one[d.target]), np.asarray(ref1[d.target]),
                                      err_msg=d.target)


def test_another_prng_falls_back_to_jax_bits(monkeypatch):
    monkeypatch.setattr(threefry, "available", lambda: False)
    called = []
    real = threefry.random_bits64
    monkeypatch.setattr(threefry, "random_bits64", lambda *a: called.append(1) or real(*a))
    idx = np.arange(40)
    bits = D.random_bits(DISP, 5, idx)
    assert not called  # the numpy hash was not used
    ref = jax.jit(jax.vmap(lambda i: _reference(5, i)))(jnp.asarray(idx))
    got = jax.jit(lambda b: D.from_bits(DISP, b))(bits)
    for d in DISP:
        np.testing.assert_array_equal(np.asarray(got[d.target]), np.asarray(ref[d.target]))


def test_sample_indices_must_be_a_vector_and_seeds_in_range():
    with pytest.raises(ValueError, match="one-dimensional"):
        D.random_bits(DISP, 0, np.zeros((2, 2), np.int64))
    with pytest.raises(ValueError, match="seed must be in"):
        D.random_bits(DISP, 2**63, np.arange(3))
