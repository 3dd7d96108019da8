"""The simulation model: vehicle, planet, atmosphere, wind and aero, in one pytree."""

from __future__ import annotations

from typing import Any

from sixdof_jax._pytree import pytree_dataclass, replace, static
from sixdof_jax.core.airdata import RATE_FRAMES
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.planet import Planet
from sixdof_jax.core.vehicle import Vehicle

__all__ = ["Model"]


@pytree_dataclass
class Model:
    """Everything the equations of motion need besides the state.

    Attributes:
        vehicle: mass properties and reference geometry.
        planet: shape, gravity and rotation.
        atmosphere: ambient air model.
        wind: a wind model (:mod:`sixdof_jax.env.wind`): ``NoWind()``, ``SteadyWind``, ...
        aero: an aero model (``sixdof_jax.aero.models``) or a callback oracle (``sixdof_jax.aero.callback``).
        rates: body rates the aero model sees: ``"air"`` (relative to the rotating air
            mass, the NESC model files' convention) or ``"inertial"``.
    """

    vehicle: Vehicle
    planet: Planet
    atmosphere: Atmosphere
    wind: Any
    aero: Any
    rates: str = static("air")

    def __post_init__(self):
        if self.rates not in RATE_FRAMES:
            raise ValueError(f"rates={self.rates!r} is not one of {RATE_FRAMES}")
        # None / ints appear when the Model is an in_axes-style spec (propagate_batch)
        if isinstance(self.wind, str) or not (self.wind is None or isinstance(self.wind, int)
                                              or callable(self.wind)):
            raise TypeError(f"Model.wind must be a wind model (NoWind(), SteadyWind, "
                            f"LinearShearWind, ProfileWind), got {self.wind!r}")

    def replace(self, where, *value) -> "Model":
        """This model with leaves changed at dotted paths: ``model.replace("aero.C_D", 0.2)``.

        See :func:`sixdof_jax.replace` (a dict ``{path: value}`` changes several at once; a
        path without a value raises ``TypeError``, it never sets ``None``).
        """
        return replace(self, where, *value)
