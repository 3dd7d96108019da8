"""The output-error fit: weighted least squares on station residuals, exact Jacobians.

For parameters θ (aero + initial states, :mod:`sixdof_jax.estimate.parameters`) each shot is
propagated from its first station with ``propagate`` (classical RK4, ``scheme="standard"``:
the aeroballistic coefficients change with the yaw, which the frozen scheme would integrate
only to first order), ``n_steps`` equal steps per shot covering its stations (``dt`` ≤ the
``[fit] dt_s``), and the predicted position and Euler angles are read at the station times by
a cubic Hermite interpolant through the step nodes, with the exact derivatives ``ṙ = R_NB v_B``
and the Euler rates of eq. (4) at each node (error ``h⁴ max|y⁗|/384``: below 1e-7 rad and
1e-8 m for the ANF's yaw frequency at ``dt_s = 0.5 ms``, four orders below range noise;
``docs/reconstruct.md``). The whitened residual is ``(predicted − measured)/σ`` (angles
wrapped to (−π, π]); unmeasured cells have weight 0. Its Jacobian is ``jax.jacfwd`` through
the propagator, compiled once per layout and step count and reused across data sets.

Solver: Levenberg–Marquardt (Marquardt's diagonal scaling) on ``F(θ) = Σ ρ(rᵢ)``; ρ is
``½ r²`` (``loss = "linear"``) or an optax robust loss (``"huber"``: ``optax.losses.huber_loss``,
``"log_cosh"``: ``optax.losses.log_cosh``) with scale ``loss_scale`` (in σ), handled by
iteratively reweighted Gauss–Newton steps whose weights ``ψ(r)/r`` come from ``jax.grad``
of the optax loss. Converged when every accepted step is below ``xtol`` of its parameter's
standard deviation, or the relative cost decrease is below ``ftol``; not converged after
``max_iterations`` or when λ grows past 1e10 without a decrease.

Covariance: ``(JᵀWJ)⁻¹`` with the given σ (``covariance = "known"``, the default: the σ are
the range's measurement accuracy), or that times ``s² = Σ r²/(m − n)`` (``"scaled"``).
Computed from the SVD of the column-normalized whitened Jacobian, so a rank-deficient fit
does not fail: directions with singular value below ``1e-10`` of the largest are
unidentifiable and their parameters get an infinite σ.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax._pytree import replace
from sixdof_jax.core.integrate import propagate
from sixdof_jax.core.rotations import euler321_rates, euler321_to_dcm
from sixdof_jax.estimate.parameters import (
    INITIAL,
    Layout,
    ParameterError,
    aero_values,
    guess_initial,
    initial_state_from,
    make_layout,
)
from sixdof_jax.estimate.budget import jacobian_memory_problem
from sixdof_jax.estimate.losses import loss_functions as _loss_fns
from sixdof_jax.estimate.rangedata import CHANNELS, RangeData

__all__ = ["FitSettings", "FitResult", "fit", "FitError", "LOSSES", "DEFAULT_SIGMA"]

LOSSES = ("linear", "huber", "log_cosh")
COVARIANCES = ("known", "scaled")
#: default standard deviations (SI) of x, y, z [m] and phi, theta, psi [rad]
DEFAULT_SIGMA = (0.5e-3, 0.5e-3, 0.5e-3, math.radians(0.1), math.radians(0.1),
                 math.radians(0.1))


class FitError(ValueError):
    """A fit that cannot be set up (too few data, unknown parameters)."""


class FitSettings(NamedTuple):
    """What is fitted and how (the ``[fit]`` table, ``docs/reconstruct.md``).

    Attributes:
        free: free aero parameter names (None: every parameter of the model).
        fixed_initial: initial-state components held at their guesses.
        initial: ``{component: value}`` initial-state guesses in SI (all shots).
        sigma: default σ of x, y, z [m], phi, theta, psi [rad].
        dt_s: largest integration step [s].
        loss: ``"linear"``, ``"huber"`` or ``"log_cosh"``.
        loss_scale: the robust loss's scale in units of σ.
        covariance: ``"known"`` or ``"scaled"``.
        max_iterations: at most this many Jacobian evaluations.
        xtol: converged when each step is below ``xtol`` σ of its parameter.
        ftol: ... or the relative cost decrease is below ``ftol``.
        rel_sigma_max: an aero parameter with σ/|value| above this is "poorly determined".
    """

    free: tuple[str, ...] | None = None
    fixed_initial: tuple[str, ...] = ()
    initial: dict | None = None
    sigma: tuple[float, ...] = DEFAULT_SIGMA
    dt_s: float = 1e-3
    loss: str = "linear"
    loss_scale: float = 3.0
    covariance: str = "known"
    max_iterations: int = 50
    xtol: float = 1e-3
    ftol: float = 1e-12
    rel_sigma_max: float = 0.3


class FitResult(NamedTuple):
    """The estimates, their uncertainty and the residuals (SI; ``names`` order)."""

    names: list[str]
    value: np.ndarray
    sigma: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    layout: Layout
    initial: np.ndarray  #: (S, 12) fitted initial states (fixed components at their guess)
    initial_sigma: np.ndarray  #: (S, 12), 0 for fixed components
    residuals: list[np.ndarray]  #: per shot (K, 6) predicted − measured (NaN: unmeasured)
    residual_rms: dict[str, float]  #: per channel, SI
    predicted: list[np.ndarray]  #: per shot (K, 6) predicted at the stations
    iterations: int
    converged: bool
    message: str
    cost: float
    chi2: float
    dof: int
    s2: float
    singular_values: np.ndarray  #: of the column-normalized whitened Jacobian
    poorly_determined: list[str]
    warnings: list[str]
    n_fev: int
    n_jev: int
    model: object  #: the model with the fitted aero parameters
    shots: list[RangeData]

    def parameter(self, name: str) -> tuple[float, float]:
        """``(value, sigma)`` of a parameter by name."""
        i = self.names.index(name)
        return float(self.value[i]), float(self.sigma[i])


# ---------------------------------------------------------------------------------------------
# the residual function (jitted once per layout and step count)


def _hermite(ts, t0, dt, y, dy, n_steps):
    """Cubic Hermite interpolation of node values y (N+1, c), slopes dy at times ts (K,)."""
    u = (ts - t0) / dt
    i = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, n_steps - 1)
    s = (u - i)[:, None]
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    return h00 * y[i] + h10 * dt * dy[i] + h01 * y[i + 1] + h11 * dt * dy[i + 1]


def _shot_prediction(model, init, ts, t0, dt, n_steps):
    """Predicted (K, 6) position [m] and Euler angles [rad] of one shot at times ``ts``."""
    x0 = initial_state_from(init)
    traj = propagate(model, x0, dt=dt, n_steps=n_steps, t0=t0, scheme="standard",
                     stop_alt_m=None)
    xs = traj.x
    R = jax.vmap(lambda a: euler321_to_dcm(a[0], a[1], a[2]))(xs.att)
    r_dot = jnp.einsum("nij,nj->ni", R, xs.v_B)
    e_dot = jax.vmap(euler321_rates)(xs.att, xs.omega_B)
    pos = _hermite(ts, t0, dt, xs.r_I, r_dot, n_steps)
    ang = _hermite(ts, t0, dt, xs.att, e_dot, n_steps)
    return jnp.concatenate([pos, ang], axis=1)


def _unpack_shot(theta_s, model, base_init, paths, free_row):
    """(model with the aero parameters, the 12 initial components) of one shot."""
    n_a = len(paths)
    m = replace(model, {p: theta_s[i] for i, p in enumerate(paths)}) if n_a else model
    idx = np.flatnonzero(np.array(free_row, dtype=bool))
    return m, base_init.at[idx].set(theta_s[n_a:])


def _shot_whitened(theta_s, model, base_init, data, paths, free_row, n_steps):
    """(whitened residual (6K,), prediction (K, 6)) of one shot."""
    m, init = _unpack_shot(theta_s, model, base_init, paths, free_row)
    pred = _shot_prediction(m, init, data["t"], data["t0"], data["dt"], n_steps)
    d = pred - data["y"]
    # angles the shortest way round (a measured psi of 359 deg against 1 deg is 2 deg off)
    d = jnp.concatenate([d[:, :3], jnp.arctan2(jnp.sin(d[:, 3:]), jnp.cos(d[:, 3:]))], axis=1)
    return (d * data["w"]).reshape(-1), pred


@functools.partial(jax.jit, static_argnames=("paths", "free_row", "n_steps"))
def _shot_jacobian(theta_s, model, base_init, data, paths, free_row, n_steps):
    """``(r, J, prediction)`` of one shot: the one compiled function of every fit.

    A multiple fit calls it once per shot (same shapes, same compiled code) and assembles
    the block-sparse Jacobian on the host: every shot's rows depend on the shared aero
    columns and on its own initial-state columns only.
    """
    f = lambda th: _shot_whitened(th, model, base_init, data, paths, free_row, n_steps)  # noqa: E731
    J, (r, pred) = jax.jacfwd(lambda th: (lambda o: (o[0], o))(f(th)), has_aux=True)(theta_s)
    return r, J, pred


class _Problem:
    """The stacked residual of all shots: θ -> (r, J) on the host (numpy)."""

    def __init__(self, model, layout: Layout, base, shot_data, n_steps):
        self.model, self.layout, self.n_steps = model, layout, n_steps
        self.base = [jnp.asarray(b) for b in base]
        self.data = shot_data
        self.n_a = len(layout.aero)
        self.n_f = [sum(f) for f in layout.free_init]
        self.off = np.concatenate([[self.n_a], self.n_a + np.cumsum(self.n_f)]).astype(int)
        self.n_calls = 0

    def __call__(self, theta):
        """Whitened residual, its Jacobian and the per-shot predictions at ``theta``."""
        self.n_calls += 1
        rs, blocks, preds = [], [], []
        for i, d in enumerate(self.data):
            th = np.concatenate([theta[: self.n_a], theta[self.off[i]: self.off[i + 1]]])
            r, J, pred = _shot_jacobian(jnp.asarray(th), self.model, self.base[i], d,
                                        self.layout.paths, self.layout.free_init[i],
                                        self.n_steps)
            rs.append(np.asarray(r)), blocks.append(np.asarray(J)), preds.append(np.asarray(pred))
        m = sum(r.size for r in rs)
        J = np.zeros((m, theta.size))
        row = 0
        for i, Jb in enumerate(blocks):
            k = Jb.shape[0]
            J[row: row + k, : self.n_a] = Jb[:, : self.n_a]
            J[row: row + k, self.off[i]: self.off[i + 1]] = Jb[:, self.n_a:]
            row += k
        return np.concatenate(rs), J, preds

    def initial(self, theta):
        """(S, 12) initial states at ``theta``."""
        out = []
        for i, b in enumerate(self.base):
            idx = np.flatnonzero(np.array(self.layout.free_init[i], dtype=bool))
            v = np.asarray(b).copy()
            v[idx] = theta[self.off[i]: self.off[i + 1]]
            out.append(v)
        return np.stack(out)


# ---------------------------------------------------------------------------------------------
# set-up


def _stack(shots: list[RangeData], sigma_default, dt_max):
    """Per-shot device arrays, padded to a common station count, and the step count."""
    K = max(s.t_s.size for s in shots)
    spans = np.array([s.t_s[-1] - s.t_s[0] for s in shots])
    n_steps = max(1, int(math.ceil(spans.max() / dt_max - 1e-9)))
    out = []
    for s, span in zip(shots, spans):
        k = s.t_s.size
        t = np.full(K, s.t_s[-1])
        t[:k] = s.t_s
        y, w = np.zeros((K, 6)), np.zeros((K, 6))
        meas = np.isfinite(s.y)
        sig = np.where(np.isfinite(s.sigma), s.sigma, np.asarray(sigma_default)[None, :])
        y[:k] = np.where(meas, s.y, 0.0)
        w[:k] = np.where(meas, 1.0 / sig, 0.0)
        dt = span / n_steps if span > 0 else dt_max
        out.append({"t": jnp.asarray(t), "y": jnp.asarray(y), "w": jnp.asarray(w),
                    "t0": jnp.asarray(float(s.t_s[0])), "dt": jnp.asarray(float(dt))})
    return out, n_steps


def _check(settings: FitSettings, shots, layout):
    if settings.loss not in LOSSES:
        raise FitError(f"[fit] loss = {settings.loss!r} is not one of {LOSSES}")
    if settings.covariance not in COVARIANCES:
        raise FitError(f"[fit] covariance = {settings.covariance!r} is not one of "
                       f"{COVARIANCES}")
    names = [s.name for s in shots]
    if len(set(names)) != len(names):
        raise FitError(f"two shots have the same name: {names}")
    n_st = sum(s.t_s.size for s in shots)
    n_meas = sum(s.n_measured for s in shots)
    if n_st < layout.n or n_meas <= layout.n:
        raise FitError(f"{n_st} stations ({n_meas} measured values) in "
                       f"{', '.join(names)}: fewer than the {layout.n} free parameters "
                       f"({', '.join(layout.names())}); fix some (fixed_initial, free) or "
                       f"add stations")


# ---------------------------------------------------------------------------------------------
# the solver


def _covariance(J, kind, s2):
    """(n, n) covariance, σ and singular values from the whitened Jacobian (module doc)."""
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    U, sv, Vt = np.linalg.svd(J / norms, full_matrices=False)
    good = sv > 1e-10 * sv.max() if sv.size and sv.max() > 0 else np.zeros_like(sv, bool)
    Cs = (Vt[good].T / sv[good] ** 2) @ Vt[good]
    C = Cs / np.outer(norms, norms)
    if kind == "scaled":
        C = C * s2
    null = Vt[~good]
    # a parameter with a substantial share of a null direction is unidentifiable
    bad = np.any(np.abs(null) > 0.1, axis=0) if null.size else np.zeros(J.shape[1], bool)
    sig = np.sqrt(np.clip(np.diag(C), 0.0, None))
    sig = np.where(bad, np.inf, sig)
    return C, sig, sv, bad


def _lm(theta, problem, rho, weights, settings, sig_of):
    """Levenberg–Marquardt on Σρ(r) (module docstring).

    Every evaluation returns r and J together (one compiled function): an accepted trial's
    Jacobian is the next iteration's, so only rejected trials cost a Jacobian in vain.
    Returns ``(θ, r, J, predictions, iterations, converged, message, n_evaluations)``.
    """
    r, J, pred = problem(theta)
    nfev = 1
    cost = rho(r)
    lam = 1e-3
    converged, msg, it = False, "maximum iterations reached", 0
    while it < settings.max_iterations:
        it += 1
        w = weights(r)
        A = J.T @ (w[:, None] * J)
        g = J.T @ (w * r)
        D = np.maximum(np.diag(A), 1e-12 * max(np.diag(A).max(), 1e-300))
        while True:
            try:
                step = -np.linalg.solve(A + lam * np.diag(D), g)
            except np.linalg.LinAlgError:
                step = np.full_like(theta, np.nan)
            trial = theta + step
            ok = np.all(np.isfinite(trial))
            if ok:
                r_new, J_new, pred_new = problem(trial)
                nfev += 1
                ok = np.all(np.isfinite(r_new)) and np.all(np.isfinite(J_new))
            cost_new = rho(r_new) if ok else np.inf
            if cost_new <= cost:
                break
            lam *= 10.0
            if lam > 1e10:
                return (theta, r, J, pred, it, False, "no decrease of the cost in the step "
                        "direction (lambda > 1e10)", nfev)
        decrease = cost - cost_new
        theta, r, J, pred = trial, r_new, J_new, pred_new
        lam = max(lam / 10.0, 1e-12)
        if np.all(np.abs(step) <= settings.xtol * sig_of(J, w)):
            converged, msg = True, f"steps below {settings.xtol:g} sigma"
        elif decrease <= settings.ftol * max(cost, 1e-300):
            converged, msg = True, f"relative cost decrease below {settings.ftol:g}"
        cost = cost_new
        if converged:
            break
    return theta, r, J, pred, it, converged, msg, nfev


def fit(model, shots: list[RangeData], settings: FitSettings = FitSettings(), *,
        initial=None) -> FitResult:
    """Fit aero parameters and initial states to one or more shots' station data.

    A multiple fit converges fastest from single fits: fit each shot alone, then pass the
    single fits' initial states as ``initial`` and a model with their mean aero values.

    Arguments:
        model: a flat-planet :class:`~sixdof_jax.core.model.Model` whose aero values are the
            initial guesses (``Aeroballistic`` or ``ScaledSurrogate``).
        shots: one :class:`~sixdof_jax.estimate.rangedata.RangeData` per shot; all share the
            aero parameters, each has its own initial state.
        settings: :class:`FitSettings`.
        initial: optional (S, 12) initial-state guesses (SI, ``INITIAL`` order), one row per
            shot, replacing the guesses from the stations (``settings.initial`` still wins).

    Returns:
        A :class:`FitResult`.

    Raises:
        FitError: no shots, a round planet, fewer stations than free parameters, a bad loss
            or covariance setting.
        ParameterError: a free parameter the model does not have, or a fixed component
            the state does not have.
    """
    if not shots:
        raise FitError("no shots to fit")
    if not model.planet.is_flat:
        raise FitError("range data are in the flat planet's NED frame: the case needs "
                       "[planet] model = \"flat\"")
    from sixdof_jax.estimate.parameters import aero_parameters

    free = tuple(aero_parameters(model.aero)) if settings.free is None else tuple(settings.free)
    layout = make_layout(model.aero, free, tuple(settings.fixed_initial),
                         [s.name for s in shots])
    _check(settings, shots, layout)
    shot_data, n_steps = _stack(shots, settings.sigma, settings.dt_s)
    base = np.stack([guess_initial(s.t_s, s.y, settings.initial) for s in shots])
    if initial is not None:
        initial = np.asarray(initial, dtype=float)
        if initial.shape != base.shape or not np.all(np.isfinite(initial)):
            raise FitError(f"initial must be finite, of shape {base.shape}, got "
                           f"{initial.shape}")
        keep = [INITIAL.index(k) for k in (settings.initial or {})]
        initial = initial.copy()
        initial[:, keep] = base[:, keep]
        base = initial
    theta0 = np.concatenate([aero_values(model, layout), base.reshape(-1)[layout.init_index()]])
    too_big = jacobian_memory_problem(n_steps, theta0.size, settings.dt_s)
    if too_big:
        raise FitError(too_big)
    problem = _Problem(model, layout, base, shot_data, n_steps)
    rho, weights = _loss_fns(settings.loss, settings.loss_scale)

    def sig_of(J, w):
        return _covariance(J * np.sqrt(w)[:, None], "known", 1.0)[1]

    theta, r, J, pred, it, conv, msg, nfev = _lm(theta0, problem, rho, weights, settings,
                                                  sig_of)
    w = weights(r)
    m_used = int(sum(np.count_nonzero(np.asarray(d["w"])) for d in shot_data))
    dof = max(m_used - layout.n, 1)
    chi2 = float(np.dot(r, r))
    s2 = chi2 / dof
    C, sig, sv, bad = _covariance(J * np.sqrt(w)[:, None], settings.covariance, s2)
    d = np.where(np.isfinite(sig) & (sig > 0), sig, 1.0)
    corr = C / np.outer(d, d)
    corr[bad, :] = np.nan
    corr[:, bad] = np.nan
    names = layout.names()
    n_a = len(layout.aero)
    warnings, poor = [], []
    for i, nm in enumerate(names):
        if bad[i]:
            poor.append(nm)
            warnings.append(f"{nm} is not identifiable from these data (the Jacobian is "
                            f"rank-deficient along it)")
        elif i < n_a and sig[i] > settings.rel_sigma_max * max(abs(theta[i]), 1e-12):
            poor.append(nm)
            warnings.append(f"{nm} is poorly determined: sigma {sig[i]:.3g} is "
                            f"{sig[i] / max(abs(theta[i]), 1e-300):.0%} of its value "
                            f"{theta[i]:.4g} (more yaw or more shots would help)")
    for i in range(n_a):
        for j in range(i + 1, len(names)):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > 0.99:
                warnings.append(f"{names[i]} and {names[j]} are correlated at "
                                f"{corr[i, j]:+.3f}: the data determine mainly a combination")
    if not conv:
        warnings.append(f"the fit did not converge: {msg}")
    if settings.covariance == "known" and s2 > 4.0:
        warnings.append(f"the residuals are {math.sqrt(s2):.2g} times the given sigmas "
                        f"(s^2 = {s2:.3g}): the sigmas or the model are off; consider "
                        f"covariance = \"scaled\"")

    fitted_model = replace(model, {p: theta[i] for i, p in enumerate(layout.paths)})
    init = problem.initial(theta)
    init_sig = np.zeros(base.size)
    init_sig[layout.init_index()] = sig[n_a:]
    residuals, predicted = [], []
    for i, s in enumerate(shots):
        k = s.t_s.size
        dd = pred[i][:k] - s.y  # NaN where not measured
        dd[:, 3:] = np.arctan2(np.sin(dd[:, 3:]), np.cos(dd[:, 3:]))
        residuals.append(dd)
        predicted.append(pred[i][:k])
    allres = np.concatenate(residuals)
    rms = {c: float(np.sqrt(np.nanmean(allres[:, j] ** 2))) if np.isfinite(allres[:, j]).any()
           else float("nan") for j, c in enumerate(CHANNELS)}
    return FitResult(
        names=names, value=theta, sigma=sig, covariance=C, correlation=corr, layout=layout,
        initial=init, initial_sigma=init_sig.reshape(base.shape), residuals=residuals,
        residual_rms=rms, predicted=predicted, iterations=it, converged=conv, message=msg,
        cost=float(rho(r)), chi2=chi2, dof=dof, s2=s2, singular_values=sv,
        poorly_determined=poor, warnings=warnings, n_fev=nfev, n_jev=nfev,
        model=fitted_model, shots=list(shots))


def predict(model, init, t_s, settings: FitSettings = FitSettings()) -> np.ndarray:
    """Station values (K, 6) of one shot: ``x, y, z`` [m], ``phi, theta, psi`` [rad].

    What the fit compares with the data (same propagation, step and interpolation, and the
    same compiled function as a fit with ``settings.free``), e.g. to make synthetic data.

    Arguments:
        model: the model (its aero values are used).
        init: the 12 initial-state components (SI, ``INITIAL`` order) at ``t_s[0]``.
        t_s: (K,) strictly increasing station times [s].
        settings: ``free``, ``fixed_initial`` and ``dt_s`` select the compiled function.
    """
    from sixdof_jax.estimate.parameters import aero_parameters
    from sixdof_jax.estimate.rangedata import range_data

    t_s = np.asarray(t_s, dtype=float)
    free = tuple(aero_parameters(model.aero)) if settings.free is None else tuple(settings.free)
    layout = make_layout(model.aero, free, tuple(settings.fixed_initial), ["shot"])
    dummy = range_data(t_s, np.zeros((t_s.size, 6)))
    data, n_steps = _stack([dummy], settings.sigma, settings.dt_s)
    init = np.asarray(init, dtype=float)
    theta = np.concatenate([aero_values(model, layout), init[layout.init_index()]])
    _, _, pred = _shot_jacobian(jnp.asarray(theta), model, jnp.asarray(init), data[0],
                                layout.paths, layout.free_init[0], n_steps)
    return np.asarray(pred)


__all__ += ["ParameterError", "INITIAL", "predict"]
