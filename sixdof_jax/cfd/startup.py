"""The startup procedure (paper section IV.B): give the flow field the right history at t0.

A flow solver started at t0 from a static solution has loads that belong to a vehicle at rest
in its current attitude, not to one that has been flying its motion for a while (lagging
loads, damping). The procedure:

1. from the desired initial conditions X(t0), build a function per state component that
   matches its value and first derivative at t0 (:func:`history`);
2. run them backwards over a chosen history length T_h = n_hist Δt;
3. start the oracle from a static solution at t0 − T_h;
4. drive it in forced motion along the functions up to t0;
5. hand over to free flight at X(t0).

Steps 3–5 are :func:`sixdof_jax.cfd.coupled.propagate_coupled` with ``history=`` the states of
step 2: the first ``n_hist`` requests are forced (the state is prescribed, the oracle is asked
and its flow advances), then the vehicle flies free.

The functions (a decision; the paper does not give them): the velocity-level components
``v_B`` and ``ω_B`` follow ``c(s) = c0 + ċ0 g(s)``, s = t − t0 ≤ 0, with ``g(s) = s`` (linear,
``tau_s=None``) or ``g(s) = τ (e^{s/τ} − 1)`` (levels off to ``c0 − ċ0 τ`` in the far past, so
a long history stays near the initial condition); both have ``g(0) = 0``, ``g'(0) = 1``. The
position and attitude then follow from the kinematics ``ṙ_I = R_IB v_B``, ``q̇ = ½ q ⊗ [0, ω_B]``
integrated backwards from X(t0) (RK4, ``n_sub`` substeps per Δt), so every state along the
history is kinematically consistent and all components match value and first derivative at
t0. The derivatives ``ċ0 = (v̇_B, ω̇_B)`` come from the equations of motion with coefficients
``C0`` (an estimate at t0, e.g. a surrogate's; default 0: gravity only) or are given.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from sixdof_jax.core.rotations import quat_derivative, quat_normalize, quat_to_dcm
from sixdof_jax.core.state import State

__all__ = ["history", "history_functions"]


def history_functions(x0: State, xdot0, tau_s=None):
    """``(v_B(s), ω_B(s))`` with value and first derivative of X(t0) at s = 0 (module docstring)."""
    vdot, wdot = xdot0

    def g(s):
        return s if tau_s is None else tau_s * jnp.expm1(s / tau_s)

    return (lambda s: x0.v_B + vdot * g(s)), (lambda s: x0.omega_B + wdot * g(s))


@functools.partial(jax.jit, static_argnames=("n_hist", "n_sub", "linear"))
def _backwards(x0, vdot, wdot, dt, tau, *, n_hist, n_sub, linear):
    v_fn, w_fn = history_functions(x0, (vdot, wdot), None if linear else tau)

    def f(s, y):
        r, q = y
        return quat_to_dcm(q) @ v_fn(s), quat_derivative(q, w_fn(s))

    h = -dt / n_sub

    def rk4(y, s):
        def ax(y, k, c):
            return jax.tree.map(lambda a, b: a + c * b, y, k)
        k1 = f(s, y)
        k2 = f(s + h / 2, ax(y, k1, h / 2))
        k3 = f(s + h / 2, ax(y, k2, h / 2))
        k4 = f(s + h, ax(y, k3, h))
        y = jax.tree.map(lambda a, b, c, d, e: a + h / 6 * (b + 2 * c + 2 * d + e), y, k1, k2,
                         k3, k4)
        return (y[0], quat_normalize(y[1])), None

    def one_dt(y, m):
        s0 = -m * dt
        y, _ = jax.lax.scan(rk4, y, s0 + h * jnp.arange(n_sub))
        s1 = -(m + 1) * dt
        return y, State(r_I=y[0], v_B=v_fn(s1), att=y[1], omega_B=w_fn(s1))

    _, xs = jax.lax.scan(one_dt, (x0.r_I, x0.att), jnp.arange(n_hist, dtype=float))
    return jax.tree.map(lambda a: a[::-1], xs)  # forward in time: t0 - n_hist dt first


def history(model, x0: State, t0, *, dt, n_hist: int, C0=None, xdot0=None, tau_s=None,
            n_sub: int = 4) -> State:
    """The forced-motion history states at ``t0 − n_hist Δt, …, t0 − Δt``.

    Arguments:
        model: the :class:`~sixdof_jax.core.model.Model` (for the derivatives at t0).
        x0: the desired state at ``t0`` (quaternion attitude).
        t0: its time [s].
        dt: the propagator step Δt [s]; n_hist: history length in steps (static).
        C0: (6,) coefficient estimate at t0 for ``ẋ0`` (default zeros).
        xdot0: ``(v̇_B, ω̇_B)`` at t0, overriding ``C0``.
        tau_s: ``None`` (linear functions) or the levelling-off time τ [s].
        n_sub: RK4 substeps per Δt of the backward kinematics.

    Returns:
        A :class:`~sixdof_jax.core.state.State` with a leading (n_hist,) axis, forward in time.

    Raises:
        ValueError: a bad ``n_hist``, ``n_sub`` or ``tau_s``, or an Euler-angle state.
    """
    from sixdof_jax.core.eom import state_derivative

    if not (isinstance(n_hist, int) and n_hist >= 1):
        raise ValueError(f"n_hist must be a positive int (history steps), got {n_hist!r}")
    if not (isinstance(n_sub, int) and n_sub >= 1):
        raise ValueError(f"n_sub must be a positive int, got {n_sub!r}")
    if tau_s is not None and not float(tau_s) > 0:
        raise ValueError(f"tau_s must be > 0 s or None (linear), got {tau_s!r}")
    if not x0.uses_quaternion:
        raise ValueError("the startup history needs a quaternion state")
    if xdot0 is None:
        C0 = jnp.zeros(6) if C0 is None else jnp.asarray(C0, float)
        d = state_derivative(model, x0, t0, C0)[0]
        xdot0 = (d.v_B, d.omega_B)
    tau = jnp.asarray(1.0 if tau_s is None else tau_s, float)
    return _backwards(x0, jnp.asarray(xdot0[0], float), jnp.asarray(xdot0[1], float),
                      jnp.asarray(dt, float), tau, n_hist=n_hist, n_sub=n_sub,
                      linear=tau_s is None)
