"""A problem from a case file's ``[target]`` table (``sixdof target CASE.toml``).

:func:`load_target_case` loads the case (:func:`sixdof_jax.io.load_case`), reads
``[target]`` (:func:`sixdof_jax.io.target.parse_target`) and builds the
:class:`~sixdof_jax.optimize.problem.Problem`; a variable without a ``guess`` starts at the
case's own value (its ``[initial]`` term, model leaf or final time). A name or quantity the
optimizer does not know is a :class:`~sixdof_jax.io.reader.CaseError` naming the table.
"""

from __future__ import annotations

import numpy as np

from sixdof_jax.io.case import case_path, load_case, read_toml
from sixdof_jax.io.reader import CaseError
from sixdof_jax.io.target import parse_target
from sixdof_jax.optimize.evaluate import get_leaf
from sixdof_jax.optimize.launch import launch_from_state
from sixdof_jax.optimize.problem import (Constraint, Cost, Problem, ProblemError, Variable,
                                         check, parse_name)

__all__ = ["load_target_case"]


def load_target_case(path, *, initial_state=None):
    """``(case, problem, method, options)`` of a case file with a ``[target]`` table.

    Raises:
        CaseError: a bad case file, ``[target]`` table, or an ill-posed problem (one line,
            naming the table and what is accepted).
    """
    p = case_path(path)
    case = load_case(p, initial_state=initial_state)
    data = read_toml(p, p.name)
    tt = parse_target(data.get("target", {}), source=p.name)
    launch = None
    variables = []
    for v in tt.variables:
        guess = v["guess"]
        try:
            kind, sub, index = parse_name(v["name"])
            if guess is None:
                if kind == "initial":
                    launch = launch or launch_from_state(case.model.planet, case.x0, case.t0)
                    guess = getattr(launch, sub)
                elif kind == "model":
                    leaf = np.asarray(get_leaf(case.model, sub), float)
                    guess = leaf[index] if index is not None else leaf
                elif kind == "t_final":
                    guess = case.t_final if case.t_final is not None else (
                        case.t0 + case.n_steps * case.dt)
                else:
                    raise ProblemError(f"variable {v['name']!r} needs a guess")
        except ProblemError as e:
            raise CaseError(f"{v['where']}: {e}") from None
        variables.append(Variable(v["name"], guess, v["lo"], v["hi"], v["scale"]))
    constraints = tuple(Constraint(c["quantity"], at=c["at"], eq=c["eq"], lo=c["lo"],
                                   hi=c["hi"], scale=c["scale"], tol=c["tol"],
                                   aggregate=c["aggregate"], rho=c["rho"])
                        for c in tt.constraints)
    cost = None
    if tt.cost is not None:
        k = tt.cost
        cost = Cost(k["quantity"], at=k["at"], maximize=k["maximize"], scale=k["scale"],
                    rho=k["rho"])
    problem = Problem(case, variables=tuple(variables), constraints=constraints, cost=cost,
                      origin=tt.origin)
    try:
        check(problem, method=tt.method)
    except ProblemError as e:
        raise CaseError(f"{p.name}: [target]: {e}") from None
    options = {} if tt.max_iterations is None else {"max_iterations": tt.max_iterations}
    if tt.method == "auglag" and options:
        options = {"max_outer": options["max_iterations"]}
    return case, problem, tt.method, options
