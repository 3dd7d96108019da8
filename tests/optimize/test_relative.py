"""Control schedules in event-relative time (``Phase(relative=...)``): a schedule in the time
since a phase's start equals the same schedule with its knots shifted by the start time
(closed form), and the start time's sensitivity reaches the trajectory (central
differences)."""

import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.optimize import Constraint, Problem, Variable
from sixdof_jax.optimize.controls import with_moment_schedule
from sixdof_jax.optimize.evaluate import Evaluator
from sixdof_jax.optimize.phases import Phase, Phases

T0 = 2.01  # the first phase's end (off the step grid)
TAU = np.array([0.0, 0.5, 1.0])
U = np.array([[0.0, 0.0], [4.0, -2.0], [0.0, 0.0]])  # N m, pitch and yaw


@pytest.fixture(scope="module")
def case():
    c = sj.load_case("shell_155")
    c = c._replace(model=c.model.replace({"aero.C_X0": 0.3, "aero.mach": None}))
    return with_moment_schedule(c, TAU, u=U)


def _phases(case, second):
    return Phases(case[0], [Phase(until=("time", T0), n_steps=110), second])


@pytest.mark.slow
def test_relative_schedule_is_the_shifted_schedule(case):
    c, path = case
    t_path = path.replace(".u", ".t_s")
    rel = _phases(case, Phase(relative=(t_path,), n_steps=100)).run(c.model, c.x0)
    shifted = _phases(case, Phase({t_path: TAU + T0}, n_steps=100)).run(c.model, c.x0)
    unshifted = _phases(case, Phase(n_steps=100)).run(c.model, c.x0)
    for a, b in ((rel.x_event.att, shifted.x_event.att), (rel.x_event.omega_B,
                                                      shifted.x_event.omega_B)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-13)
    # and the shift matters: the unshifted schedule is over before the phase starts
    dq = np.abs(np.asarray(rel.x_event.omega_B) - np.asarray(unshifted.x_event.omega_B))
    assert dq.max() > 1e-4  # rad/s; the two agree to 1e-13 above


def test_relative_refuses_a_bad_path(case):
    with pytest.raises(Exception, match="no 'nope'"):
        _phases(case, Phase(relative=("aero.terms.1.schedule.nope",)))
    with pytest.raises(ValueError, match="tuple of dotted paths"):
        _phases(case, Phase(relative="aero.terms.1.schedule.t_s"))


@pytest.mark.slow
def test_start_time_sensitivity_through_a_relative_schedule(case):
    c, path = case
    t_path = path.replace(".u", ".t_s")
    runner = _phases(case, Phase(relative=(t_path,), n_steps=100))
    qs = ("q_deg_s", "r_deg_s", "alpha_t_deg")
    prob = Problem(c, variables=(Variable("phases.0.t_s", T0),),
                   constraints=tuple(Constraint(q, at="final", eq=0.0) for q in qs))
    ev = Evaluator(prob, runner=runner)
    z0 = ev.layout.guess / ev.layout.scale
    J = ev.fj(z0)[3]

    def d(h):
        return (ev.f(z0 + h)[1] - ev.f(z0 - h)[1]) / (2 * h)
    fd = (4 * d(1e-3) - d(2e-3)) / 3
    np.testing.assert_allclose(J[:, 0], fd, rtol=1e-6)
    assert np.all(np.abs(fd) > 1e-3)
