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

The entry points raise a clear error when it is off. :mod:`sixdof_jax.config` holds the one
optional speed setting, XLA:CPU's small-loop threshold, to be chosen before JAX starts
(``sixdof_jax.config.small_loops()``; the ``sixdof`` command sets it itself).
"""

__version__ = "0.1.0"

from sixdof_jax import config  # sj.config.small_loops(), before JAX starts

from sixdof_jax._pytree import replace
from sixdof_jax.aero import (
    Aeroballistic,
    BodyCoefficients,
    Callback,
    DampingDerivatives,
    DragCoefficient,
    NoAero,
    Sum,
    Surrogate,
)
from sixdof_jax.batch import propagate_batch
from sixdof_jax.env.frames import CFDPose, FrameReference, cfd_pose, make_reference
from sixdof_jax.core.errors import PropagationError
from sixdof_jax.core.events import (
    COMPLETED,
    EVENTS,
    FINAL_TIME,
    GROUND_IMPACT,
    NONFINITE,
    ORACLE_FAILED,
    Event,
)
from sixdof_jax.core.integrate import Trajectory, propagate
from sixdof_jax.core.progress import TqdmProgress
from sixdof_jax.core.rk4 import rk4_step
from sixdof_jax.core.model import Model
from sixdof_jax.core.state import State
from sixdof_jax.env.kinematics import euler_rel, geodetic, initial_state
from sixdof_jax.core.vehicle import BurningVehicle, Vehicle
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.planet import Planet
from sixdof_jax.env.wind import LinearShearWind, NoWind, ProfileWind, SteadyWind
from sixdof_jax.io import (Case, CaseError, list_cases, load_case, parse_case,
                           run_case)

__all__ = [
    # propagate
    "propagate", "propagate_batch", "rk4_step", "Trajectory", "PropagationError",
    "TqdmProgress", "Event", "EVENTS", "COMPLETED", "GROUND_IMPACT", "FINAL_TIME", "NONFINITE",
    "ORACLE_FAILED",
    # model and state
    "Model", "State", "Vehicle", "BurningVehicle", "Planet", "Atmosphere",
    "NoWind", "SteadyWind", "LinearShearWind", "ProfileWind",
    "initial_state", "geodetic", "euler_rel", "replace",
    # aero
    "NoAero", "BodyCoefficients", "DragCoefficient", "DampingDerivatives", "Sum", "Surrogate",
    "Callback", "Aeroballistic",
    # CFD frame chain
    "make_reference", "cfd_pose", "FrameReference", "CFDPose",
    # case files
    "load_case", "run_case", "parse_case", "list_cases", "Case", "CaseError",
]

# the oracle over a socket (docs/wire.md)
from sixdof_jax.aero.callback import OracleError, oracle_errors
from sixdof_jax.aero.remote import RemoteOracle
from sixdof_jax.cfd.runlog import run_coupled

__all__ += ["oracle_errors", "OracleError", "RemoteOracle", "run_coupled"]

# CFD in the loop: coupled driver (substeps, jets, startup history), jets, jet interaction
from sixdof_jax.aero.jet_interaction import JetInteraction
from sixdof_jax.cfd.coupled import Coupling, propagate_coupled
from sixdof_jax.cfd.jets import Jets, Schedule
from sixdof_jax.cfd.startup import history as startup_history

__all__ += ["propagate_coupled", "Coupling", "Jets", "Schedule", "JetInteraction",
            "startup_history"]
