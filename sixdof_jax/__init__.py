"""sixdof_jax: a differentiable six-degree-of-freedom trajectory propagator in JAX.

``import sixdof_jax as sj`` gives what a user needs; everything else is reached through its
subpackage (:mod:`sixdof_jax.core`, :mod:`~sixdof_jax.env`, :mod:`~sixdof_jax.aero`,
:mod:`~sixdof_jax.cfd`, :mod:`~sixdof_jax.io`, :mod:`~sixdof_jax.batch`)::

    import jax
    import sixdof_jax as sj

    jax.config.update("jax_enable_x64", True)   # the program's choice, before any array
    case = sj.load_case("nesc_06")
    traj = sj.propagate(case.model, case.x0, dt=case.dt, n_steps=case.n_steps)
    model = sj.replace(case.model, "aero.C_D", 0.2)      # change one leaf

Importing it changes nothing outside the package: no environment variable and no JAX
setting. Double precision is required (positions in ECI need it) and is the program's to
switch on, before creating arrays::

    jax.config.update("jax_enable_x64", True)

The entry points raise a clear error when it is off. The names below are imported on first use
(``sj.propagate`` imports the propagator, not the CFD driver), so a program pays only for what
it uses. :mod:`sixdof_jax.config` holds the one
optional speed setting, XLA:CPU's small-loop threshold, to be chosen before JAX starts
(``sixdof_jax.config.small_loops()``; the ``sixdof`` command sets it itself).
"""

__version__ = "0.1.0"

import importlib
import importlib.util

from sixdof_jax import config  # sj.config.small_loops(), before JAX starts

#: the facade's names -> (module, attribute), imported on first use (PEP 562): a command that
#: needs only part of the package (``sixdof run``) does not pay for importing all of it
_LAZY: dict[str, tuple[str, str]] = {}


def _names(module: str, *names: str, **aliases: str) -> list[str]:
    """Register ``names`` (and ``alias=attribute``) of ``module`` as the facade's."""
    _LAZY.update({n: (module, n) for n in names})
    _LAZY.update({a: (module, n) for a, n in aliases.items()})
    return [*names, *aliases]


__all__ = [
    # propagate
    *_names("sixdof_jax.core.integrate", "propagate", "Trajectory"),
    *_names("sixdof_jax.batch", "propagate_batch"),
    *_names("sixdof_jax.core.rk4", "rk4_step"),
    *_names("sixdof_jax.core.errors", "PropagationError"),
    *_names("sixdof_jax.core.progress", "TqdmProgress"),
    *_names("sixdof_jax.core.events", "Event", "EVENTS", "COMPLETED", "GROUND_IMPACT",
            "FINAL_TIME", "NONFINITE", "ORACLE_FAILED"),
    # model and state
    *_names("sixdof_jax.core.model", "Model"),
    *_names("sixdof_jax.core.state", "State"),
    *_names("sixdof_jax.core.vehicle", "Vehicle", "BurningVehicle"),
    *_names("sixdof_jax.env.planet", "Planet"),
    *_names("sixdof_jax.env.atmosphere", "Atmosphere"),
    *_names("sixdof_jax.env.wind", "NoWind", "SteadyWind", "LinearShearWind", "ProfileWind"),
    *_names("sixdof_jax.env.kinematics", "initial_state", "geodetic", "euler_rel"),
    *_names("sixdof_jax._pytree", "replace"),
    # aero
    *_names("sixdof_jax.aero", "NoAero", "BodyCoefficients", "DragCoefficient",
            "DampingDerivatives", "Sum", "Surrogate", "Callback", "Aeroballistic"),
    # CFD frame chain
    *_names("sixdof_jax.env.frames", "make_reference", "cfd_pose", "FrameReference", "CFDPose"),
    # case files
    *_names("sixdof_jax.io", "load_case", "run_case", "parse_case", "list_cases", "Case",
            "CaseError"),
]

# the oracle over a socket (docs/wire.md)
__all__ += [*_names("sixdof_jax.aero.callback", "oracle_errors", "OracleError"),
            *_names("sixdof_jax.aero.remote", "RemoteOracle"),
            *_names("sixdof_jax.cfd.runlog", "run_coupled")]

# CFD in the loop: coupled driver (substeps, jets, startup history), jets, jet interaction
__all__ += [*_names("sixdof_jax.cfd.coupled", "propagate_coupled", "Coupling"),
            *_names("sixdof_jax.cfd.jets", "Jets", "Schedule"),
            *_names("sixdof_jax.aero.jet_interaction", "JetInteraction"),
            *_names("sixdof_jax.cfd.startup", startup_history="history")]


def __getattr__(name: str):
    """A facade name or a subpackage (``sj.io``), imported on first use."""
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
    elif not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}"):
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
