"""A problem as one compiled function of the scaled variables, and its exact derivatives.

The solvers see ``z = value / scale`` (every variable's entries flattened in order, a whole
array leaf as its elements). :class:`Evaluator` maps ``z`` to the model and the initial
state (:mod:`sixdof_jax.optimize.launch`), propagates with the case's settings
(:func:`sixdof_jax.core.integrate.propagate`; a phase sequence where the problem has one,
:mod:`sixdof_jax.optimize.phases`) and returns ``(cost, constraint values)`` in physical
units, with the run's ending event as auxiliary data. ``jacobian`` is ``jax.jacfwd``
(forward mode: one pass carrying every variable's tangent, the cheap way for the few
variables of targeting), ``gradient`` is ``jax.vjp`` (reverse mode, for many variables:
the control problem). Each is compiled once per problem and reused at every iterate.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._pytree import replace
from sixdof_jax.core.integrate import propagate
from sixdof_jax.optimize.crossing import crossing_state, parse_event
from sixdof_jax.optimize.launch import launch_from_state, launch_state
from sixdof_jax.optimize.problem import Problem, ProblemError, check, default_scale, parse_name
from sixdof_jax.optimize.quantities import event_values, ks_max, origin_ecef, path_values

__all__ = ["Layout", "Rows", "Evaluator", "get_leaf"]


class Layout(NamedTuple):
    """The flat variable vector: one entry per scalar (``names[i]``), in the problem's order."""

    names: tuple
    guess: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    scale: np.ndarray
    slices: tuple  #: per variable: (start, stop, shape)


class Rows(NamedTuple):
    """The constraint vector: per row the label, the kind (``eq``/``lo``/``hi``), the
    value or bound, the scale and the tolerance (physical units)."""

    labels: tuple
    kinds: tuple
    bound: np.ndarray
    scale: np.ndarray
    tol: np.ndarray
    slices: tuple  #: per constraint: (start, stop)


def get_leaf(tree, path: str):
    obj = tree
    for part in path.split("."):
        if isinstance(obj, (tuple, list)) and not hasattr(obj, "_fields"):
            try:
                obj = obj[int(part)]
            except (ValueError, IndexError):
                raise ProblemError(f"model path {path!r}: {part!r} is not an index of a "
                                   f"sequence of {len(obj)}") from None
        elif isinstance(obj, dict):
            obj = obj[part]
        elif hasattr(obj, part):
            obj = getattr(obj, part)
        else:
            raise ProblemError(f"model path {path!r}: {type(obj).__name__} has no {part!r}")
    return obj


def _layout(problem: Problem, model) -> Layout:
    names, g, lo, hi, sc, slices = [], [], [], [], [], []
    for v in problem.variables:
        kind, path, index = parse_name(v.name)
        shape = ()
        if kind == "model":
            leaf = get_leaf(model, path)
            if leaf is None or isinstance(leaf, (str, bool)):
                raise ProblemError(f"variable {v.name!r}: model.{path} is not a number array "
                                   f"(it is {leaf!r})")
            arr = np.asarray(leaf, float)
            if index is not None:
                if len(index) != arr.ndim or any(not 0 <= i < n
                                                 for i, n in zip(index, arr.shape)):
                    raise ProblemError(f"variable {v.name!r}: index {list(index)} is not an "
                                       f"element of model.{path}, shape {arr.shape}")
            else:
                shape = arr.shape
        n = int(np.prod(shape)) if shape else 1
        guess = np.broadcast_to(np.asarray(v.guess, float), shape).ravel()
        if np.size(v.guess) not in (1, n):
            raise ProblemError(f"variable {v.name!r}: guess has {np.size(v.guess)} values for "
                               f"a leaf of shape {shape}")
        b = lambda x, d: np.broadcast_to(np.asarray(d if x is None else x, float),  # noqa
                                         shape).ravel()
        start = len(names)
        names += [v.name] if not shape else [f"{v.name}[{i}]" for i in range(n)]
        g.append(guess)
        lo.append(b(v.lo, -np.inf))
        hi.append(b(v.hi, np.inf))
        sc.append(b(v.scale, 1.0))
        slices.append((start, len(names), shape))
    cat = lambda xs: np.concatenate(xs).astype(float)  # noqa: E731
    return Layout(tuple(names), cat(g), cat(lo), cat(hi), cat(sc), tuple(slices))


class Evaluator:
    """``values(z) -> ((cost, c), (status, t_event))`` of a problem, compiled once.

    ``problem.case`` needs ``model``, ``x0``, ``dt``, ``n_steps``, ``save_every``, ``scheme``,
    ``t_final``, ``stop_alt_m``, ``t0`` and ``freeze`` (a :class:`~sixdof_jax.io.case.Case`);
    ``runner``: an optional ``runner(model, x0, t_final) -> Trajectory`` used instead of one
    ``propagate`` (a phase sequence).
    """

    def __init__(self, problem: Problem, *, method: str = "lm", runner=None):
        check(problem, method=method)
        if runner is None and any(parse_name(v.name)[0] == "phase_time"
                                  for v in problem.variables):
            raise ProblemError("a phases.<k>.t_s variable needs a phase sequence: "
                               "solve(problem, runner=Phases(case, [...]))")
        for v in problem.variables:
            kind, k, _ = parse_name(v.name)
            if kind == "phase_time" and k not in getattr(runner, "times", {}):
                raise ProblemError(f"variable {v.name!r}: phase {k} does not end at a time "
                                   f"(phases ending at ('time', t_s): "
                                   f"{sorted(getattr(runner, 'times', {}))})")
        crossings = [c.at for c in (*problem.constraints, problem.cost)
                     if c is not None and c.fn is None and parse_event(c.at) is not None]
        if runner is not None and crossings:
            raise ProblemError(f"at = {crossings[0]!r}: a crossing event is for a single-phase "
                               f"run (it steps the problem's model); end a phase there "
                               f"instead: Phase(until=('altitude', h_m))")
        self.problem = problem
        case = problem.case
        self.model = case.model
        self.layout = _layout(problem, case.model)
        self.launch = launch_from_state(case.model.planet, case.x0, case.t0)
        self.attitude = "quaternion" if case.x0.uses_quaternion else "euler"
        o = problem.origin or (self.launch.lat_deg, self.launch.lon_deg, self.launch.alt_m)
        self.origin_point = tuple(float(v) for v in o)
        self.n_steps = self._n_steps()
        self.n_samples = self.n_steps // case.save_every + 1
        self.rows = self._rows()
        self.runner = runner
        self.values, self.jacobian, self.gradient, self.trajectory = _programs(self)
        self.n_fun = self.n_jac = 0

    def args(self):
        """The run-time arguments of the compiled programs (everything but ``z``)."""
        case = self.problem.case
        return (self.model, case.x0, self.launch, case.dt, case.t0, case.t_final,
                case.stop_alt_m, self.origin_point)

    def key(self):
        """What the compiled programs depend on besides their arguments: problems that agree
        on it (other targets, bounds, guesses) share one compile."""
        p, case = self.problem, self.problem.case
        cons = tuple((c.quantity, c.at, c.aggregate if c.at == "path" else None, c.rho,
                      c.scale, c.fn, c.eq is not None, c.lo is not None, c.hi is not None)
                     for c in p.constraints)
        cost = None if p.cost is None else tuple(p.cost)
        return (tuple(v.name for v in p.variables), tuple(s[2] for s in self.layout.slices),
                tuple(self.layout.scale), cons, cost, self.n_steps, case.save_every,
                case.scheme, case.freeze, case.t_final is None, case.stop_alt_m is None,
                self.attitude, self.runner, jax.tree.structure(self.model))

    # ---- set-up
    def _n_steps(self) -> int:
        case = self.problem.case
        tf = [v for v in self.problem.variables if v.name == "t_final_s"]
        if not tf:
            return int(case.n_steps)
        hi = tf[0].hi
        if hi is None or not math.isfinite(float(np.max(hi))):
            raise ProblemError("variable 't_final_s' needs an upper bound hi: it sets how many "
                               "steps the propagation may take")
        n = max(1, math.ceil((float(np.max(hi)) - case.t0) / case.dt - 1e-9))
        return -(-n // case.save_every) * case.save_every

    def _rows(self) -> Rows:
        labels, kinds, bound, scale, tol, slices = [], [], [], [], [], []
        for c in self.problem.constraints:
            s = c.scale or default_scale(c.quantity)
            t = c.tol or 1e-3 * s
            start = len(labels)
            items = ([("eq", c.eq)] if c.eq is not None else
                     [(k, getattr(c, k)) for k in ("lo", "hi") if getattr(c, k) is not None])
            n = self.n_samples if (c.at == "path" and c.aggregate == "samples") else 1
            for k, b in items:
                lab = c.label if len(items) == 1 else f"{c.label}.{k}"
                for i in range(n):
                    labels.append(lab if n == 1 else f"{lab}[{i}]")
                    kinds.append(k)
                    bound.append(b)
                    scale.append(s)
                    tol.append(t)
            slices.append((start, len(labels)))
        a = lambda x: np.asarray(x, float)  # noqa: E731
        return Rows(tuple(labels), tuple(kinds), a(bound), a(scale), a(tol), tuple(slices))

    # ---- the function
    def unpack(self, z, args):
        """``(model, x0, t_final, phase end times)`` at scaled variables ``z``."""
        L = self.layout
        model, x0, launch, dt, t0, t_final, stop, _ = args
        theta = jnp.asarray(z, float) * L.scale
        changes, new_launch, times = {}, {}, {}
        for v, (a, b, shape) in zip(self.problem.variables, L.slices):
            kind, path, index = parse_name(v.name)
            val = theta[a:b].reshape(shape) if shape else theta[a]
            if kind == "initial":
                new_launch[path] = val
            elif kind == "t_final":
                t_final = val
            elif kind == "phase_time":
                times[path] = val
            elif index is None:
                changes[path] = val
            else:
                base = changes.get(path, jnp.asarray(get_leaf(model, path), float))
                changes[path] = base.at[index].set(val)
        if changes:
            model = replace(model, changes)
        if new_launch:
            x0 = launch_state(model.planet, launch._replace(**new_launch),
                              attitude=self.attitude, t0=t0)
        return model, x0, t_final, times

    def _run(self, z, args):
        case = self.problem.case
        model, x0, t_final, times = self.unpack(z, args)
        dt, t0, stop = args[3], args[4], args[6]
        if self.runner is not None:
            tr = self.runner(model, x0, t_final, times) if times else self.runner(model, x0,
                                                                                  t_final)
        else:
            tr = propagate(model, x0, dt=dt, n_steps=self.n_steps,
                           save_every=case.save_every, t0=t0, scheme=case.scheme,
                           t_final=t_final, stop_alt_m=stop, freeze=case.freeze)
        return model, x0, tr

    def _quantity(self, model, tr, spec, origin, events):
        if spec.fn is not None:
            return jnp.atleast_1d(jnp.asarray(spec.fn(model, tr), float))
        if spec.at == "path":
            g = path_values(model, tr.x, tr.t, tr.C, spec.quantity)
            s = spec.scale or default_scale(spec.quantity)
            if getattr(spec, "aggregate", "ks") == "samples":
                # samples after the run ended repeat the last one (met when it is)
                return jnp.where(tr.valid, g, g[jnp.sum(tr.valid) - 1])
            return jnp.atleast_1d(ks_max(g, tr.valid, spec.rho, s))
        if spec.at not in events:
            if spec.at in ("impact", "final"):
                x, t = tr.x_event, tr.t_event
            else:
                case = self.problem.case
                x, t = crossing_state(model, tr, spec.at, scheme=case.scheme,
                                      freeze=case.freeze)
            events[spec.at] = event_values(model, x, t, origin)
        return jnp.atleast_1d(events[spec.at][spec.quantity])

    def _values(self, z, args):
        model, x0, tr = self._run(z, args)
        origin = origin_ecef(model.planet, *args[7])
        events = {}
        cs = []
        for c in self.problem.constraints:
            q = self._quantity(model, tr, c, origin, events)
            n_items = 1 if c.eq is not None else (c.lo is not None) + (c.hi is not None)
            cs.append(jnp.tile(q, n_items))
        c = jnp.concatenate(cs) if cs else jnp.zeros(0)
        cost = jnp.asarray(0.0)
        if self.problem.cost is not None:
            cost = self._quantity(model, tr, self.problem.cost, origin, events)[0]
        return (cost, c), (tr.status, tr.t_event)

    def _with_values(self, z, args):
        v, aux = self._values(z, args)
        return v, (v, aux)

    def _vjp(self, z, weights, args):
        """``(cost, c, d(cost + weights . c)/dz, aux)`` by reverse mode (one backward pass
        for any number of variables: the augmented-Lagrangian solver's gradient)."""
        def scalar(z):
            (cost, c), aux = self._values(z, args)
            return cost + jnp.dot(weights, c), (cost, c, aux)

        g, (cost, c, aux) = jax.grad(scalar, has_aux=True)(z)
        return cost, c, g, aux

    # ---- counted calls (the report's evaluations)
    def f(self, z):
        self.n_fun += 1
        (cost, c), aux = self.values(jnp.asarray(z, float), self.args())
        return float(cost), np.asarray(c, float), aux

    def grad(self, z, weights):
        """``(cost, c, d(cost + weights . c)/dz, aux)`` by reverse mode (counted)."""
        self.n_jac += 1
        cost, c, g, aux = self.gradient(jnp.asarray(z, float), jnp.asarray(weights, float),
                                        self.args())
        return float(cost), np.asarray(c, float), np.asarray(g, float), aux

    def final_trajectory(self, z):
        """The trajectory at ``z`` (values)."""
        return self.trajectory(jnp.asarray(z, float), self.args())

    def fj(self, z):
        """``(cost, c, d cost/dz, dc/dz, aux)`` in one forward-mode pass."""
        self.n_jac += 1
        z = jnp.asarray(z, float)
        (dcost, dc), ((cost, c), aux) = self.jacobian(z, self.args())
        return (float(cost), np.asarray(c, float), np.asarray(dcost, float),
                np.asarray(dc, float).reshape(len(self.rows.labels), -1), aux)


_CACHE: dict = {}


def _programs(ev):
    """The four compiled programs of an evaluator, shared by evaluators with one key."""
    key = ev.key()
    try:
        hash(key)
    except TypeError:
        key = None
    if key is not None and key in _CACHE:
        return _CACHE[key]
    progs = (jax.jit(ev._values), jax.jit(jax.jacfwd(ev._with_values, has_aux=True)),
             jax.jit(ev._vjp), jax.jit(lambda z, args: ev._run(z, args)[2]))
    if key is not None:
        if len(_CACHE) > 16:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = progs
    return progs
