"""A numpy oracle object over a surrogate coefficient model (the callback / socket side)."""

from __future__ import annotations

import numpy as np

from . import interp
from .interface import OracleReply, OracleRequest

__all__ = ["SurrogateOracle"]


class SurrogateOracle:
    """Serve a surrogate from :mod:`oracles.surrogates` through the :class:`Oracle` interface.

    Stateless: the answer depends only on the flight condition, so the callback bridge may
    differentiate it by finite differences and JAX may call it any number of times.

    The surrogate's ``prepare`` runs once, here (its PCHIP slopes), and one condition is
    evaluated on Python floats (:data:`oracles.interp.floats`): the same formulas as the JAX
    model, a few microseconds a call. Change ``params`` by making a new oracle.

    Arguments:
        name: ``"anf"`` or ``"siad"``.
        params: the surrogate's ``Params`` (default: its published/representative values).
    """

    stateless = True
    #: accepts array-valued requests (fields of shape (B,)) and answers C of shape (6, B), so the
    #: callback bridge may use vmap_method="expand_dims"/"broadcast_all" (one call per batch)
    batched = True

    def __init__(self, name: str, params=None):
        from .surrogates import SURROGATES

        if name not in SURROGATES:
            raise ValueError(f"surrogate {name!r} is not one of {tuple(SURROGATES)}")
        self.name = name
        self.module = SURROGATES[name]
        self.params = self.module.default_params() if params is None else params
        self.tables = self.module.prepare(self.params, np)
        self.n_calls = 0

    def evaluate(self, request: OracleRequest) -> OracleReply:
        self.n_calls += 1
        fc = request.fc
        if type(fc.mach) is float or np.ndim(fc.mach) == 0:
            C, out_of_range = self.module.evaluate(fc, self.tables, xp=interp.floats)
            return OracleReply(C=C, status=int(bool(out_of_range)))
        # a batch: the surrogates' table lookups take one condition at a time, so the rows are
        # evaluated in turn here (one bridge call for the whole batch)
        cols = [v.tolist() for v in np.broadcast_arrays(*[np.asarray(v, dtype=float)
                                                          for v in request.fc])]
        rows = [self.module.evaluate(type(request.fc)(*row), self.tables, xp=interp.floats)
                for row in zip(*cols)]
        C = np.stack([np.asarray(c, dtype=float) for c, _ in rows], axis=1)
        status = np.array([int(bool(o)) for _, o in rows])
        return OracleReply(C=C, status=status)

    def __repr__(self) -> str:
        return f"SurrogateOracle({self.name!r})"
