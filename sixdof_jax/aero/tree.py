"""Walk an aero model tree (``Sum`` of terms, nested) to find what the propagator must know.

The stateful-oracle guard of :func:`sixdof_jax.core.integrate.rk4_step` and the frame reference
that :func:`sixdof_jax.core.eom.aero_coefficients` sends the CFD pose for are properties of any
``Callback`` in the tree, not only of the top-level model.
"""

from __future__ import annotations

import dataclasses

__all__ = ["iter_models", "callbacks", "frame_reference", "stateful_oracles"]


def iter_models(aero):
    """Yield ``aero`` and every model nested in it (``terms`` of a ``Sum``, dataclass fields
    that are models themselves), depth first."""
    stack = [aero]
    seen = set()
    while stack:
        m = stack.pop()
        if id(m) in seen:
            continue
        seen.add(id(m))
        yield m
        terms = getattr(m, "terms", None)
        if isinstance(terms, (tuple, list)):
            stack.extend(reversed(terms))
        elif dataclasses.is_dataclass(m) and not isinstance(m, type):
            for f in dataclasses.fields(m):
                v = getattr(m, f.name, None)
                if callable(v) and dataclasses.is_dataclass(v) and not isinstance(v, type):
                    stack.append(v)


def callbacks(aero) -> list:
    """Every :class:`~sixdof_jax.aero.callback.Callback` in the tree."""
    from sixdof_jax.aero.callback import Callback

    return [m for m in iter_models(aero) if isinstance(m, Callback)]


def frame_reference(aero):
    """The first non-``None`` ``frame_reference`` in the tree, or ``None``."""
    for m in iter_models(aero):
        ref = getattr(m, "frame_reference", None)
        if ref is not None:
            return ref
    return None


def stateful_oracles(aero) -> list:
    """The oracles in the tree that declare ``stateless = False``."""
    return [cb.oracle for cb in callbacks(aero)
            if getattr(cb.oracle, "stateless", True) is False]
