"""What a served object must implement, and the backends ``sixdof serve`` knows by name.

A **backend** is any object with the :class:`~oracles.interface.Oracle` interface
(``evaluate(request) -> OracleReply``) and a ``stateless`` attribute; optionally

* ``jacobian(request)`` -> (6, 12) ``dC/dfc`` at the step just answered;
* ``init(config: dict) -> dict`` once per session, with the client's configuration;
* ``checkpoint(path)`` writes its state into the empty directory ``path``; ``restore(path)``
  reads it back;
* ``close()`` at the end of the session.

For a stateful backend (``stateless = False``) the server calls ``evaluate`` exactly once per
step, in order (the step semantics of docs/wire.md); a stateless one is asked every time.
"""

from __future__ import annotations

__all__ = ["BACKENDS", "make_backend"]

BACKENDS = ("anf", "siad", "lagging")


def make_backend(name: str, **options):
    """A new backend object by name.

    Arguments:
        name: ``"anf"`` or ``"siad"`` (the stateless surrogates) or ``"lagging"`` (the stateful
            test backend, options as for :class:`oracles.lagging.LaggingOracle`).
        options: keyword options for the backend.

    Raises:
        ValueError: an unknown name or options the backend does not take.
    """
    if name in ("anf", "siad"):
        from ..surrogate_oracle import SurrogateOracle

        if options:
            raise ValueError(f"backend {name!r} takes no options, got {sorted(options)}")
        return SurrogateOracle(name)
    if name == "lagging":
        from ..lagging import LaggingOracle

        try:
            return LaggingOracle(**options)
        except TypeError as e:
            raise ValueError(f"backend 'lagging': {e}") from None
    raise ValueError(f"backend {name!r} is not one of {BACKENDS}")
