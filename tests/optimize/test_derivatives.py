"""Exact derivatives against central finite differences: the impact time and point (the
Hermite root's sensitivity) through a three-phase sequence, across a time boundary and an
altitude-crossing boundary, with respect to launch terms, a model leaf and a phase's end
time (one compile for all of it)."""

import pytest

import sixdof_jax as sj
from sixdof_jax.optimize import Constraint, Problem, Variable
from sixdof_jax.optimize.evaluate import Evaluator
from sixdof_jax.optimize.phases import Phase, Phases
from tests.helpers import richardson

#: (quantity, relative tolerance): the event time and point to 1e-6; the impact speed and
#: angle to 3e-5, where the finite differences' own noise is (round-off of the inertial
#: position, ~1e-7 m after 4500 steps, over the step 1e-3: tests/optimize, measured)
QUANTITIES = (("time_s", 1e-6), ("north_m", 1e-6), ("east_m", 1e-6), ("speed_m_s", 3e-5),
              ("flight_path_deg", 3e-5))


@pytest.fixture(scope="module")
def shell():
    # a drag coefficient constant in Mach: the shipped table is piecewise linear, so the
    # trajectory has kinks in the variables (a stage crossing a table Mach number) that
    # finite differences straddle; the derivatives of events and boundaries are the point
    case = sj.load_case("shell_155")
    return case._replace(model=case.model.replace({"aero.C_X0": 0.3, "aero.mach": None}))


@pytest.mark.slow
def test_event_and_phase_boundary_derivatives_equal_central_differences(shell):
    # a drag device opens at 20.01 s (C_X0 x 1.4; off the step grid, with steps to spare:
    # the phase's last step is cut short) and closes again at 1500 m on the way down
    drag = lambda f: (lambda m: m.aero.C_X0 * f)  # noqa: E731
    runner = Phases(shell, [Phase(until=("time", 20.01), n_steps=1100),
                            Phase({"aero.C_X0": drag(1.4)}, until=("altitude", 1500.0)),
                            Phase({"aero.C_X0": drag(1.0)})])
    prob = Problem(shell, variables=(Variable("initial.elevation_deg", 33.0),
                                     Variable("initial.speed_m_s", 600.0, scale=10.0),
                                     Variable("model.aero.C_X0", 0.3, scale=0.01),
                                     Variable("phases.0.t_s", 20.01)),
                   constraints=tuple(Constraint(q, eq=0.0) for q, _ in QUANTITIES))
    ev = Evaluator(prob, runner=runner)
    z0 = ev.layout.guess / ev.layout.scale
    _, c, _, J, (status, t_event) = ev.fj(z0)
    assert sj.Event.of(status) == sj.Event.GROUND_IMPACT and float(t_event) == c[0]
    for j in range(len(z0)):
        fd = richardson(ev, z0, j, 2e-3)
        for i, (q, rtol) in enumerate(QUANTITIES):
            assert abs(J[i, j] - fd[i]) <= rtol * abs(fd[i]), (q, ev.layout.names[j],
                                                               J[i, j], fd[i])
    # the boundaries' own sensitivities are there: a higher gun flies longer, opening the
    # brake later flies farther
    assert J[0, 0] > 0.5 and J[1, 3] > 1.0 and J[2, 3] > 1.0
