"""Aerodynamics on the JAX side: the model interface, native models, surrogates, the callback bridge.

* :mod:`~sixdof_jax.aero.base` — :class:`AeroContext`, :class:`AeroResult`, status codes,
  coefficients → loads;
* :mod:`~sixdof_jax.aero.models` — constant, drag, damping and summed models;
* :mod:`~sixdof_jax.aero.aeroballistic` — the linear aeroballistic model of range analysis;
* :mod:`~sixdof_jax.aero.surrogate` — the ANF and SIAD surrogates run natively in JAX;
* :mod:`~sixdof_jax.aero.callback` — any numpy oracle through ``jax.pure_callback``.
"""

from sixdof_jax.aero.base import (
    STATUS_FAILED,
    STATUS_OK,
    STATUS_OUT_OF_RANGE,
    AeroContext,
    AeroResult,
    loads_B,
    ok,
)
from sixdof_jax.aero.aeroballistic import Aeroballistic
from sixdof_jax.aero.callback import Callback
from sixdof_jax.aero.models import BodyCoefficients, DampingDerivatives, DragCoefficient, NoAero, Sum
from sixdof_jax.aero.surrogate import Surrogate

__all__ = [
    "AeroContext", "AeroResult", "STATUS_OK", "STATUS_OUT_OF_RANGE", "STATUS_FAILED", "loads_B",
    "ok", "NoAero", "BodyCoefficients", "DragCoefficient", "DampingDerivatives", "Sum",
    "Surrogate", "Callback", "Aeroballistic",
]
