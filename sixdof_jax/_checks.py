"""Argument checks shared by the public entry points (raise at the edge, name the argument)."""

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(x) -> bool:
    """True unless ``x`` is a tracer (under ``jit``/``vmap``/``grad`` values cannot be checked)."""
    return not isinstance(x, jax.core.Tracer)


def all_concrete(tree) -> bool:
    """True when no leaf of ``tree`` is a tracer: a call on values, from Python."""
    return all(is_concrete(x) for x in jax.tree.leaves(tree))


def f64(x) -> jax.Array:
    """``x`` as a float64 array (the project's one conversion; x64 is on at import)."""
    return jnp.asarray(x, dtype=jnp.float64)


def vec3(name: str, x) -> jax.Array:
    """``x`` as a float64 (3,) array, or ``ValueError`` naming ``name``."""
    x = jnp.asarray(x, dtype=jnp.float64)
    if x.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got shape {x.shape}")
    return x


def concrete_or_none(x):
    """``x`` as a float numpy array, or None under tracing (values cannot be checked there)."""
    try:
        return np.asarray(x, dtype=float)
    except (jax.errors.JAXTypeError, TypeError):  # a tracer, or not a number at all
        return None
