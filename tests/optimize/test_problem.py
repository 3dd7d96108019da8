"""Ill-posed problems are refused before anything is computed, with one clear line."""

import pytest

import sixdof_jax as sj
from sixdof_jax.optimize import Constraint, Cost, Problem, ProblemError, Variable, check, solve


@pytest.fixture(scope="module")
def case():
    return sj.load_case("shell_155")


def _p(case, variables=None, constraints=None, cost=None):
    v = variables or (Variable("initial.elevation_deg", 30.0, 5.0, 70.0),)
    c = constraints if constraints is not None else (Constraint("range_m", eq=12000.0),)
    return Problem(case, variables=v, constraints=c, cost=cost)


@pytest.mark.parametrize("kw, method, words", [
    (dict(variables=(Variable("initial.elevation_deg", 75.0, 5.0, 70.0),)), "lm",
     "guess 75 is outside its bounds [5, 70]"),
    (dict(variables=(Variable("initial.elev", 30.0),)), "lm", "no initial term 'elev'"),
    (dict(variables=(Variable("speed", 30.0),)), "lm", "accepted are initial.<term>"),
    (dict(variables=(Variable("initial.speed_m_s", 600.0, 700.0, 500.0),)), "lm",
     "is not below the upper bound"),
    (dict(variables=(Variable("initial.speed_m_s", 600.0, scale=0.0),)), "lm",
     "scale 0.0 must be finite and > 0"),
    (dict(constraints=(Constraint("range_km", eq=1.0),)), "lm", "no event quantity 'range_km'"),
    (dict(constraints=(Constraint("range_m"),)), "lm", "give either eq"),
    (dict(constraints=(Constraint("range_m", eq=1.0, hi=2.0),)), "lm", "not both"),
    (dict(constraints=(Constraint("alt_m", at="path", lo=1.0),)), "slsqp", "upper bound (hi)"),
    (dict(constraints=(Constraint("q_dyn_Pa", at="apogee", hi=1.0),)), "lm", "at = 'apogee'"),
    (dict(constraints=(Constraint("north_m", eq=1.0), Constraint("east_m", eq=2.0))), "slsqp",
     "2 equality constraints for 1 variables: over-determined"),
    (dict(constraints=(), cost=None), "lm", "nothing to solve"),
    (dict(cost=Cost("range_m", maximize=True)), "lm", "method 'lm' is targeting"),
    (dict(constraints=(Constraint("range_m", eq=1.0), Constraint("range_m", lo=0.0))), "lm",
     "given twice"),
])
def test_ill_posed_problems_get_one_clear_line(case, kw, method, words):
    with pytest.raises(ProblemError) as e:
        check(_p(case, **kw), method=method)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_solve_refuses_before_computing(case):
    with pytest.raises(ProblemError, match="outside its bounds"):
        solve(_p(case, variables=(Variable("initial.elevation_deg", 80.0, 5.0, 70.0),)))
    with pytest.raises(ProblemError, match="not one of"):
        solve(_p(case), method="newton")
    with pytest.raises(ProblemError, match="needs an upper bound hi"):
        solve(_p(case, variables=(Variable("t_final_s", 30.0, 1.0),)))
    with pytest.raises(ProblemError, match=r"index \[99\] is not an element"):
        solve(_p(case, variables=(Variable("model.aero.C_X0[99]", 0.3),)))
    with pytest.raises(ProblemError, match="has no 'C_Q'"):
        solve(_p(case, variables=(Variable("model.aero.C_Q", 0.3),)))
