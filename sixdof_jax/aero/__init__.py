"""Aerodynamics on the JAX side: the model interface, native models, surrogates, the callback
bridge.

* :mod:`~sixdof_jax.aero.base` — the base class :class:`Aero` and the tree walk
  (:func:`walk`, :func:`stateful_oracles`, :func:`frame_reference`), :class:`AeroContext`,
  :class:`AeroResult`, status codes, coefficients → loads;
* :mod:`~sixdof_jax.aero.models` — constant, drag, damping and summed models;
* :mod:`~sixdof_jax.aero.aeroballistic` — the linear aeroballistic model of range analysis;
* :mod:`~sixdof_jax.aero.surrogate` — the ANF and SIAD surrogates run natively in JAX;
* :mod:`~sixdof_jax.aero.callback` — any numpy oracle through ``jax.pure_callback``;
* :mod:`~sixdof_jax.aero.errors` — :class:`OracleError` and each Callback's error log.
"""

from sixdof_jax.aero.base import (
    STATUS_FAILED,
    STATUS_OK,
    STATUS_OUT_OF_RANGE,
    Aero,
    AeroContext,
    AeroResult,
    loads_B,
    frame_reference,
    ok,
    stateful_oracles,
    walk,
)
from sixdof_jax.aero.aeroballistic import Aeroballistic
from sixdof_jax.aero.callback import Callback
from sixdof_jax.aero.models import (BodyCoefficients, DampingDerivatives, DragCoefficient, NoAero,
                                    Sum)
from sixdof_jax.aero.surrogate import Surrogate

__all__ = [
    "Aero", "AeroContext", "AeroResult", "STATUS_OK", "STATUS_OUT_OF_RANGE", "STATUS_FAILED",
    "loads_B", "ok", "NoAero", "BodyCoefficients", "DragCoefficient", "DampingDerivatives", "Sum",
    "Surrogate", "Callback", "Aeroballistic", "walk", "stateful_oracles", "frame_reference",
]
