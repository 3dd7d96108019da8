"""Targeting and trajectory optimization with exact derivatives (``docs/targeting.md``).

POST2's job: find the independent variables that meet terminal constraints (targeting) or
minimize a cost under constraints (optimization), with the derivatives of the whole
trajectory, the event time included, from JAX instead of finite differences::

    from sixdof_jax.optimize import Problem, Variable, Constraint, solve
    prob = Problem(case, variables=[Variable("initial.elevation_deg", 38.0, 5.0, 70.0),
                                    Variable("initial.azimuth_deg", 43.0)],
                   constraints=[Constraint("north_m", eq=11000.0),
                                Constraint("east_m", eq=10000.0)])
    res = solve(prob)                       # Levenberg-Marquardt (jax.jacfwd)

Solvers: ``"lm"`` (:mod:`~sixdof_jax.optimize.lm`), ``"slsqp"`` and ``"trust-constr"``
(:mod:`~sixdof_jax.optimize.nlp`, scipy with exact gradients and constraint Jacobians),
``"auglag"`` (:mod:`~sixdof_jax.optimize.auglag`, optax, reverse mode, for many variables).
"""

from __future__ import annotations

from sixdof_jax.optimize.launch import LAUNCH_TERMS, Launch, launch_from_state, launch_state
from sixdof_jax.optimize.problem import (Constraint, Cost, Problem, ProblemError, Variable,
                                         check)
from sixdof_jax.optimize.report import Result

__all__ = ["Problem", "Variable", "Constraint", "Cost", "ProblemError", "Result", "solve",
           "check", "Launch", "LAUNCH_TERMS", "launch_state", "launch_from_state", "METHODS"]

METHODS = ("lm", "slsqp", "trust-constr", "auglag")


def solve(problem: Problem, *, method: str = "lm", runner=None, **options) -> Result:
    """Solve ``problem`` with ``method`` (one of :data:`METHODS`); ``options`` go to the
    solver (``max_iterations``, ...). ``runner``: a phase sequence
    (:class:`~sixdof_jax.optimize.phases.Phases`) instead of one propagation.

    Raises:
        ProblemError: an ill-posed problem, before anything is computed.
    """
    if method not in METHODS:
        raise ProblemError(f"method {method!r} is not one of {METHODS}")
    from sixdof_jax.optimize.evaluate import Evaluator

    ev = Evaluator(problem, method=method, runner=runner)
    if method == "lm":
        from sixdof_jax.optimize.lm import solve_lm

        return solve_lm(ev, **options)
    if method == "auglag":
        from sixdof_jax.optimize.auglag import solve_auglag

        return solve_auglag(ev, **options)
    from sixdof_jax.optimize.nlp import solve_nlp

    return solve_nlp(ev, method=method, **options)
