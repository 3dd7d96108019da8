"""What every aero model shares: its call signature, its result, and coefficients ↔ loads.

An aero model is a small pytree with ``__call__(fc, ctx) -> AeroResult``: given the
:class:`~oracles.interface.FlightCondition` and an :class:`AeroContext` (time, step index, Δt,
optionally the CFD pose) it returns the six body-axis coefficients
``(C_A, C_Y, C_N, C_LL, C_M, C_LN)`` about the CG and a status. The status codes are those of
:mod:`oracles.interface` (one definition, used by both sides of the oracle boundary). The
propagator asks once per step (frozen aero) or at every RK4 stage. Conventions:
``docs/design.md`` section 3.

**The base class.** Every aero model of the package derives from :class:`Aero`, which carries
what the propagator must know about a model tree without calling it:

* ``stateless`` (True by default): False for a model that answers once per step (a
  ``Callback`` reports its oracle's flag), so the standard RK4 scheme is refused for it;
* ``frame_reference`` (None by default): the CFD frame reference a ``Callback`` sends the
  grid pose with;
* ``children()``: the nested models (a ``Sum``'s terms, a wrapper's inner model).

The functions :func:`walk`, :func:`stateful_oracles` and :func:`frame_reference` read these
over a whole tree. A user's model need not derive from :class:`Aero`: any callable pytree
``(fc, ctx) -> AeroResult`` works and is taken as a leaf, stateless and without a frame
reference (derive from :class:`Aero` to say otherwise or to expose nested models).
"""

from __future__ import annotations

import abc
from typing import Any, Iterator, NamedTuple

import jax
import jax.numpy as jnp

from oracles.interface import STATUS_FAILED, STATUS_OK, STATUS_OUT_OF_RANGE

__all__ = ["Aero", "AeroContext", "AeroResult", "STATUS_OK", "STATUS_OUT_OF_RANGE",
           "STATUS_FAILED", "frame_reference", "loads_B", "ok", "stateful_oracles", "walk"]


class AeroContext(NamedTuple):
    """What an oracle may need beyond the flight condition."""

    t: jax.Array  #: time [s]
    step: jax.Array  #: integer step index n (the step from t_n to t_{n+1})
    dt: jax.Array  #: step size Δt [s]
    pose: Any = None  #: the CFD pose (``sixdof_jax.env.frames.CFDPose``) when the oracle wants it
    #: (3,) the air-relative velocity in B, (u, v, w) [m/s], that the flight condition was
    #: formed from, for models written in its components (``Aeroballistic``: v/V and w/V
    #: without the trigonometry of α and β); None where only the flight condition is known
    v_air_B: Any = None
    #: geodetic altitude [m] of the state the flight condition was formed at (for decks
    #: tabulated in altitude); None where it is not known
    alt: Any = None


class AeroResult(NamedTuple):
    C: jax.Array  #: (6,) ``(C_A, C_Y, C_N, C_LL, C_M, C_LN)``
    status: jax.Array  #: int32 scalar, one of the ``STATUS_*`` codes


def ok(C) -> "AeroResult":
    """An :class:`AeroResult` with status OK."""
    return AeroResult(C=jnp.asarray(C, dtype=float), status=jnp.asarray(STATUS_OK, jnp.int32))


def loads_B(C, Q, S, L_axes):
    """Coefficients to body loads about the CG (``docs/design.md`` section 3).

    ``F_B = Q S [−C_A, C_Y, −C_N]``, ``M_B = Q S L_axes ⊙ [C_LL, C_M, C_LN]``.
    (6,), scalar, scalar, (3,) -> (3,), (3,).
    """
    F_B = Q * S * jnp.stack([-C[0], C[1], -C[2]])
    M_B = Q * S * L_axes * C[3:]
    return F_B, M_B


class Aero(abc.ABC):
    """Base of the aero models: ``__call__(fc, ctx) -> AeroResult`` and what a tree walk reads.

    Subclasses are frozen pytree dataclasses; they override the class attributes below with a
    property or a field where their value is not the default.
    """

    #: False for a model that answers once per step (so the standard RK4 scheme is refused)
    stateless: bool = True
    #: the :class:`sixdof_jax.env.frames.FrameReference` the CFD pose is formed with, or None
    frame_reference: Any = None

    def children(self) -> tuple:
        """The aero models nested in this one, in order (``()`` for a leaf)."""
        return ()

    @abc.abstractmethod
    def __call__(self, fc, ctx: AeroContext) -> AeroResult:
        """The coefficients about the CG and a status at the flight condition ``fc``."""


def _children(model) -> tuple:
    return tuple(model.children()) if isinstance(model, Aero) else ()


def walk(aero) -> Iterator:
    """``aero`` and every model nested in it (through ``children()``), depth first, each once.

    A model not derived from :class:`Aero` is a leaf.
    """
    stack, seen = [aero], set()
    while stack:
        m = stack.pop()
        if id(m) in seen:  # one model object used twice (a Sum of the same term) counts once
            continue
        seen.add(id(m))
        yield m
        stack.extend(reversed(_children(m)))


def stateful_oracles(aero) -> list:
    """What declares ``stateless = False`` in the tree: a ``Callback``'s oracle, or the model
    itself where a model declares it of its own. Empty when every model may be asked at every
    RK4 stage."""
    return [getattr(m, "oracle", m) for m in walk(aero)
            if isinstance(m, Aero) and not m.stateless]


def frame_reference(aero):
    """The first non-``None`` ``frame_reference`` in the tree (depth first), or ``None``."""
    for m in walk(aero):
        if isinstance(m, Aero) and m.frame_reference is not None:
            return m.frame_reference
    return None
