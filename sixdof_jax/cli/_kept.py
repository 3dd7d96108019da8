"""What ``sixdof run`` computes, through kept executables (:mod:`sixdof_jax.cli._exported`).

The library's functions are plain: every call traces. A command-line run is one short process,
where tracing and compiling the propagator and the outputs table costs more than the run, so
here the CLI calls the library's compiled pieces (:func:`sixdof_jax.core.integrate.run`, the
impact refinement, :func:`sixdof_jax.io.outputs.table_program`) through kept executables,
with the same arguments the library would pass (its ``*_arguments`` and ``prepare``
functions), and computes the initial state in numpy (no program at all). With programs not
kept (``SIXDOF_JAX_EXPORTED=off``, ``--no-cache``, a progress bar, a callback oracle) the
same programs are compiled as usual, with the same compiler options.
"""

from __future__ import annotations

import dataclasses
import functools
import types

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax.aero.base import stateful_oracles
from sixdof_jax.aero.callback import clear_oracle_errors
from sixdof_jax.cli import _exported
from sixdof_jax.core import integrate
from sixdof_jax.core.events import any_ground_impact
from sixdof_jax.core.impact import refine_impact
from sixdof_jax.core.state import State
from sixdof_jax.env import kinematics
from sixdof_jax.io import outputs

__all__ = ["initial_state", "propagate_case", "trajectory_table", "prepare_table"]

def _scalar_options():
    """The kept one-trajectory programs' XLA options (XLA:CPU's; none on other backends)."""
    return dict(_exported.SCALAR_PROGRAM_OPTIONS) if jax.default_backend() == "cpu" else None


@functools.cache
def _programs():
    """The library's one-trajectory programs jitted with :func:`_scalar_options`: what runs
    when a program is not kept (``--no-cache``, a progress bar, a callback oracle), so that
    every path of the command compiles them alike. Built on first use (after JAX starts)."""
    opts = _scalar_options()

    def jit(fn, **kw):
        return jax.jit(fn, compiler_options=opts, **kw)

    return types.SimpleNamespace(
        run=jit(integrate.run.__wrapped__, static_argnames=("settings",)),
        refine=jit(refine_impact))


def _trajectory_like(x0) -> integrate.Trajectory:
    z = 0.0
    return integrate.Trajectory(t=z, x=x0, C=z, aero_status=z, valid=z, status=z, t_event=z,
                                t_end=z, x_end=x0, n_steps=z, n_out_of_range=z, x_event=x0)


def initial_state(planet, **kw) -> State:
    """:func:`sixdof_jax.env.kinematics.initial_state` computed in numpy
    (:func:`~sixdof_jax.env.kinematics.initial_state_numpy`, equal to round-off), without a
    program: what ``load_case(..., initial_state=...)`` calls for the case's ``[initial]``
    table. Its leaves are put on the default device, uncommitted, as the library's are."""
    x = kinematics.initial_state_numpy(planet, **kw)
    return jax.tree.map(jax.device_put, x)


def propagate_case(case, *, progress: bool = False, meanwhile=None):
    """``sixdof_jax.io.run_case(case)`` for a case that is not coupled: the same arguments
    (:func:`~sixdof_jax.core.integrate.prepare`), the run and the ground crossing as kept
    programs (:func:`_programs` where one cannot be kept), the crossing refined only after a
    run that hit the ground. ``meanwhile()`` is called once, before the run: where the run is
    compiled, after its lowering (:func:`sixdof_jax.cli._exported.call`)."""
    # prepare()'s own default for final_aero, as a numpy array: a Python bool would be converted
    # by a small program of its own (the first lowering of a process costs tens of ms)
    args, settings = integrate.prepare(
        case.model, case.x0, dt=case.dt, n_steps=case.n_steps, save_every=case.save_every,
        t0=case.t0, scheme=case.scheme, t_final=case.t_final, stop_alt_m=case.stop_alt_m,
        freeze=case.freeze, progress=progress,
        final_aero=np.asarray(not stateful_oracles(case.model.aero)))
    model, x0, bar = case.model, case.x0, settings.progress
    settings = settings._replace(refine=False)
    like = _trajectory_like(x0)
    clear_oracle_errors(model.aero)
    if bar is not None:
        bar.start(case.n_steps // case.save_every)
    try:
        out = _exported.call("propagate", _programs().run, args, {"settings": settings},
                             out_like=(like, x0) if settings.ground_stop else like,
                             compiler_options=_scalar_options(), meanwhile=meanwhile)
        traj = out
        if settings.ground_stop:
            traj, x_hit = out
            if any_ground_impact(traj.status):
                t_event, x_event = _exported.call(
                    "refine_impact", _programs().refine,
                    (model.planet, traj.x_end, traj.t_end, x_hit, traj.t_event, traj.status,
                     jnp.asarray(case.stop_alt_m, float)), {},
                    out_like=(0.0, x0), compiler_options=_scalar_options())
                traj = dataclasses.replace(traj, t_event=t_event, x_event=x_event)
        if bar is not None:
            jax.block_until_ready(traj)
    finally:
        if bar is not None:
            bar.close()
    return integrate.finish(traj, model)


def trajectory_table(traj, model) -> dict[str, np.ndarray]:
    """:func:`sixdof_jax.io.outputs.trajectory_table` through a kept program."""
    cols = _exported.call("table", outputs.table_program,
                          outputs.table_arguments(model, traj.x, traj.t, traj.C), {},
                          out_like=outputs.TABLE_LIKE, compiler_options=outputs.TABLE_OPTIONS)
    return outputs.table_from_columns(cols, traj)


def prepare_table(model, x0, n_samples: int) -> bool:
    """Start compiling :func:`trajectory_table`'s program for ``n_samples`` samples of states
    like ``x0``, in a background thread, while the trajectory is computed: on a cold cache its
    compile then overlaps the propagator's instead of following it. Returns whether a thread
    was started (only where programs are kept)."""
    n, f8 = int(n_samples), jnp.result_type(float)
    like = jax.ShapeDtypeStruct
    xs = jax.tree.map(lambda a: like((n, *np.shape(a)), jnp.result_type(a)), x0)
    ts, Cs = like((n,), f8), like((n, 6), f8)
    return _exported.prepare("table", outputs.table_program,
                             outputs.table_arguments(model, xs, ts, Cs), {},
                             out_like=outputs.TABLE_LIKE, compiler_options=outputs.TABLE_OPTIONS)
