"""The coupled driver's own outputs (``sixdof run`` of a case with ``[coupling]``/``[startup]``).

Beside ``trajectory.csv`` (one row per flow-solver request), a coupled run writes:

* ``jets.csv`` (a case with jets): one row per request and flow-solver substep j = 1..k:
  ``step``, ``substep``, ``t_s`` (the substep's time: t_n − Δt + j Δt/k; the start request's
  substeps all sit at t_0), ``forced`` (1 for the startup history), then per jet i
  ``p0_<i>_Pa`` (plenum total pressure after the substep's ramp, eq. 25), ``PR_<i>``,
  ``TR_<i>`` (eqs. 26–27: ratios to the freestream static pressure and temperature there),
  ``thrust_<i>_N`` (the isentropic sonic-throat nozzle of :mod:`oracles.jets` at that plenum
  pressure and the freestream static pressure ``p0/PR``), and the jets' load the propagator
  held over the step from t_n (``F_jet_{x,y,z}_B_N``, ``M_jet_{x,y,z}_B_Nm``, the same on
  every substep row of a request).
* ``cfd_pose.csv`` (``--cfd-pose``): the pose sent to the flow solver, one row per request
  and substep: ``step``, ``substep``, ``t_s``, ``forced`` and the nondimensional grid
  transform ``T_nd`` (4×4, docs/frames.md) as ``T_<row><col>`` for its top three rows.

Only the samples of requests that were made (``valid``) are written.
"""

from __future__ import annotations

import numpy as np

from oracles import jets as _nozzle

__all__ = ["run_coupled_case", "jets_table", "pose_table", "substep_times"]


def run_coupled_case(case):
    """The coupled driver on a loaded case (as ``sixdof_jax.io.run_case``), returning the
    whole :class:`~sixdof_jax.cfd.coupled.CoupledTrajectory` (jets, poses) rather than its
    ``as_trajectory`` view."""
    from sixdof_jax.cfd.coupled import propagate_coupled
    from sixdof_jax.io import coupling as _coupling

    return propagate_coupled(case.model, case.x0, dt=case.dt, n_steps=case.n_steps,
                             t0=case.t0, coupling=_coupling.case_coupling(case),
                             history=_coupling.case_history(case))


def substep_times(t, dt: float, k: int) -> np.ndarray:
    """(N, k) substep times of requests at ``t`` (N,): t_n − Δt + j Δt/k, j = 1..k; the first
    request's (the flow solver's start) all at t_0."""
    t = np.asarray(t, float)
    ts = t[:, None] - dt + dt * np.arange(1, k + 1)[None, :] / k
    ts[0, :] = t[0]
    return ts


def _frame(tr, dt):
    valid = np.asarray(tr.valid, bool)
    N, k = np.shape(tr.T_nd)[:2]
    ts = substep_times(tr.t, dt, k)
    step = np.repeat(np.arange(N), k)
    out = {"step": step.astype(float), "substep": np.tile(np.arange(1, k + 1), N).astype(float),
           "t_s": ts.reshape(-1),
           "forced": np.repeat(np.asarray(tr.forced, float), k)}
    return out, np.repeat(valid, k), k


def jets_table(tr, jets, dt: float) -> dict[str, np.ndarray]:
    """``jets.csv``'s columns (module docstring) from a coupled trajectory ``tr``."""
    out, keep, k = _frame(tr, dt)
    p0, PR, TR = (np.asarray(a, float) for a in (tr.p0, tr.PR, tr.TR))  # (N, k, n)
    n = p0.shape[-1]
    A_t, gamma = np.asarray(jets.A_t_m2, float), np.asarray(jets.gamma, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        p_inf = p0 / PR
        F = _nozzle.nozzle_thrust(p0, p_inf, A_t, gamma)
    for i in range(n):
        out[f"p0_{i}_Pa"] = p0[..., i].reshape(-1)
        out[f"PR_{i}"] = PR[..., i].reshape(-1)
        out[f"TR_{i}"] = TR[..., i].reshape(-1)
        out[f"thrust_{i}_N"] = np.asarray(F[..., i], float).reshape(-1)
    for name, a in (("F_jet", tr.F_jet_B), ("M_jet", tr.M_jet_B)):
        unit = "N" if name == "F_jet" else "Nm"
        for c, axis in enumerate("xyz"):
            out[f"{name}_{axis}_B_{unit}"] = np.repeat(np.asarray(a, float)[:, c], k)
    return {key: v[keep] for key, v in out.items()}


def pose_table(tr, dt: float) -> dict[str, np.ndarray]:
    """``cfd_pose.csv``'s columns (module docstring) from a coupled trajectory ``tr``."""
    out, keep, _ = _frame(tr, dt)
    T = np.asarray(tr.T_nd, float)
    T = T.reshape(-1, 4, 4)
    for r in range(3):
        for c in range(4):
            out[f"T_{r}{c}"] = T[:, r, c]
    return {key: v[keep] for key, v in out.items()}
