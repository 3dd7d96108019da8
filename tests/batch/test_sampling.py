"""The runner's samples are the documented draws, bit for bit.

The reference is written here from ``jax.random`` with the key scheme of docs/montecarlo.md
(``fold_in(fold_in(key(seed), i), crc32(target) & 0x7FFFFFFF)``, then the distribution's own
``jax.random`` sampler), vmapped over the samples in one compiled program with ``apply``: the
chunk program's draws, dispersed models and initial states must be those numbers exactly.
"""

from __future__ import annotations

import functools
import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.batch import dispersions as D
from sixdof_jax.montecarlo import chunks


def reference_draw(disp, seed, i):
    """One sample's offsets from jax.random with the documented keys (independent code)."""
    key_i = jax.random.fold_in(jax.random.key(seed), i)
    out = {}
    for d in disp:
        k = jax.random.fold_in(key_i, zlib.crc32(d.target.encode()) & 0x7FFFFFFF)
        shape = np.broadcast_shapes(*(np.shape(getattr(d, p)) for p in
                                      ("mean", "sigma", "lo", "hi", "value")
                                      if getattr(d, p) is not None))
        f = lambda a: jnp.asarray(a, dtype=float)  # noqa: E731
        if d.dist == "fixed":
            out[d.target] = jnp.broadcast_to(f(d.value), shape)
        elif d.dist == "uniform":
            out[d.target] = jax.random.uniform(k, shape, minval=f(d.lo), maxval=f(d.hi))
        elif d.dist == "normal":
            out[d.target] = f(d.mean) + f(d.sigma) * jax.random.normal(k, shape)
        else:
            m, s = f(d.mean), f(d.sigma)
            safe = jnp.where(s > 0, s, 1.0)
            z = jax.random.truncated_normal(k, (f(d.lo) - m) / safe, (f(d.hi) - m) / safe,
                                            shape)
            out[d.target] = m + s * z
    return out


ALL = (
    D.Dispersion("aero.params.C_ma", "normal", sigma=0.01),
    D.Dispersion("aero.params.C_mq", "normal", mean=0.1, sigma=0.3),
    D.Dispersion("initial.omega_B_deg_s", "normal", sigma=[50.0, 200.0, 0.0]),
    D.Dispersion("initial.euler_deg", "normal", sigma=[0.0, 0.5, 0.5]),
    D.Dispersion("initial.position_NED_m", "uniform", lo=[-1.0, -1.0, 0.0],
                 hi=[1.0, 1.0, 0.001]),
    D.Dispersion("vehicle.m_kg", "truncnormal", sigma=0.05, lo=-0.1, hi=0.15, relative=True),
    D.Dispersion("atmosphere.rho_scale", "truncnormal", mean=0.01, sigma=0.05, lo=-0.1,
                 hi=0.15),
    D.Dispersion("atmosphere.T_scale", "uniform", lo=-0.02, hi=0.02),
    D.Dispersion("vehicle.S_m2", "fixed", value=1e-5),
    D.Dispersion("initial.v_NED_m_s", "normal", sigma=[2.0, 0.3, 0.3]),
)


@functools.partial(jax.jit, static_argnames=("disp", "targets"))
def _reference_prepare(idx, seed, model, x0, t0, *, disp, targets):
    """The dispersed inputs as one vmapped program of the reference draws."""
    def one(i):
        d = reference_draw(disp, seed, i)
        m, x = D.apply(disp, model, x0, t0, d)
        return d, {p: D.leaf(m, p) for p in targets}, x

    return jax.vmap(one)(idx)


@pytest.mark.parametrize("seed", [9, 12345])
def test_the_chunks_draws_models_and_states_are_the_documented_ones(seed):
    case = sj.load_case("siad_2643")
    disp = tuple(d for d in ALL if d.target != "atmosphere.T_scale") + tuple(
        D.aero_defaults(case.model)[:3])
    targets = tuple(d.target for d in disp if not d.target.startswith("initial."))
    idx = jnp.asarray(np.r_[40:72, 1000003, 65536])
    ref = _reference_prepare(idx, seed, case.model, case.x0, case.t0, disp=disp, targets=targets)
    got = chunks.dispersed(case, disp, seed, np.asarray(idx))
    assert jax.tree.structure(got) == jax.tree.structure(ref)
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(got), jax.tree.leaves(ref)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b),
                                      err_msg=jax.tree_util.keystr(path))
