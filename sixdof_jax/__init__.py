"""sixdof_jax: a differentiable six-degree-of-freedom trajectory propagator in JAX.

``import sixdof_jax as sj`` gives what a user needs; everything else is reached through its
subpackage (:mod:`sixdof_jax.core`, :mod:`~sixdof_jax.env`, :mod:`~sixdof_jax.aero`,
:mod:`~sixdof_jax.cfd`, :mod:`~sixdof_jax.io`, :mod:`~sixdof_jax.batch`)::

    import sixdof_jax as sj

    case = sj.load_case("nesc_06")
    traj = sj.propagate(case.model, case.x0, dt=case.dt, n_steps=case.n_steps)
    model = sj.replace(case.model, "aero.C_D", 0.2)      # change one leaf

Double precision is enabled on import (``jax_enable_x64``): positions in ECI need it
(float32 resolves about 0.5 m at Earth radius). Importing ``sixdof_jax`` before any JAX
array is created is enough; if x64 was switched off again afterwards, public entry points
raise a clear error.

Importing ``sixdof_jax`` before JAX starts its backend also lets it set one XLA:CPU option
(``xla_cpu_small_while_loop_byte_threshold``, :mod:`sixdof_jax._xla_flags`) that makes single
trajectories several times faster; ``SIXDOF_JAX_SMALL_LOOP_BYTES=off`` leaves XLA's default.
"""

from sixdof_jax import _xla_flags

# before JAX starts its backend: XLA:CPU then runs a trajectory's step loop as one function
# instead of a hundred-odd kernels per step (sixdof_jax._xla_flags: why, and how to opt out)
_xla_flags.configure()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

from sixdof_jax._pytree import replace  # noqa: E402
from sixdof_jax.aero import (  # noqa: E402
    Aeroballistic,
    BodyCoefficients,
    Callback,
    DampingDerivatives,
    DragCoefficient,
    NoAero,
    Sum,
    Surrogate,
)
from sixdof_jax.batch import propagate_batch  # noqa: E402
from sixdof_jax.cfd.frames import CFDPose, FrameReference, cfd_pose, make_reference  # noqa: E402
from sixdof_jax.core.events import (  # noqa: E402
    COMPLETED,
    EVENTS,
    FINAL_TIME,
    GROUND_IMPACT,
    NONFINITE,
    ORACLE_FAILED,
)
from sixdof_jax.core.integrate import Trajectory, propagate, rk4_step  # noqa: E402
from sixdof_jax.core.model import Model  # noqa: E402
from sixdof_jax.core.state import State, euler_rel, geodetic, initial_state  # noqa: E402
from sixdof_jax.core.vehicle import Vehicle  # noqa: E402
from sixdof_jax.env.atmosphere import Atmosphere  # noqa: E402
from sixdof_jax.env.planet import Planet  # noqa: E402
from sixdof_jax.env.wind import LinearShearWind, NoWind, ProfileWind, SteadyWind  # noqa: E402
from sixdof_jax.io import Case, CaseError, list_cases, load_case, parse_case, run_case  # noqa: E402

__all__ = [
    # propagate
    "propagate", "propagate_batch", "rk4_step", "Trajectory",
    "EVENTS", "COMPLETED", "GROUND_IMPACT", "FINAL_TIME", "NONFINITE", "ORACLE_FAILED",
    # model and state
    "Model", "State", "Vehicle", "Planet", "Atmosphere",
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
from sixdof_jax.aero.callback import OracleError, oracle_errors  # noqa: E402
from sixdof_jax.aero.remote import RemoteOracle  # noqa: E402
from sixdof_jax.cfd.runlog import run_coupled  # noqa: E402

__all__ += ["oracle_errors", "OracleError", "RemoteOracle", "run_coupled"]

# CFD in the loop: coupled driver (substeps, jets, startup history), jets, jet interaction
from sixdof_jax.aero.jet_interaction import JetInteraction  # noqa: E402
from sixdof_jax.cfd.coupled import Coupling, propagate_coupled  # noqa: E402
from sixdof_jax.cfd.jets import Jets, Schedule  # noqa: E402
from sixdof_jax.cfd.startup import history as startup_history  # noqa: E402

__all__ += ["propagate_coupled", "Coupling", "Jets", "Schedule", "JetInteraction",
            "startup_history"]
