"""Robust losses for the range fit, from optax, with their IRLS weights (docs/reconstruct.md)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["loss_functions"]


def loss_functions(loss: str, scale: float):
    """``(rho, w)``: the loss Σρ(r) and the IRLS weights ψ(r)/r, both of whitened r."""
    import optax

    if loss == "linear":
        return (lambda r: 0.5 * np.dot(r, r)), (lambda r: np.ones_like(r))
    if loss == "huber":
        one = lambda r: optax.losses.huber_loss(r, delta=scale)  # noqa: E731
    else:  # log_cosh: ≈ ½ r² for small r, |r| for large; scaled so that ρ ≈ ½ r² near 0
        one = lambda r: scale**2 * optax.losses.log_cosh(r / scale)  # noqa: E731
    rho = jax.jit(lambda r: jnp.sum(one(r)))
    psi = jax.jit(jax.vmap(jax.grad(one)))

    def w(r):
        r = np.asarray(r)
        safe = np.where(np.abs(r) > 1e-12, r, 1.0)
        return np.where(np.abs(r) > 1e-12, np.asarray(psi(jnp.asarray(r))) / safe, 1.0)

    return (lambda r: float(rho(jnp.asarray(r)))), w
