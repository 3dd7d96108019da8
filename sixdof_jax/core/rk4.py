"""RK4 with frozen or re-evaluated aero (paper eqs. 7–8): one stage function, two loop forms.

``rk4_step`` is the paper's scheme with the fourth stage corrected to
``k4 = f(X + Δt k3, t + Δt)`` (the paper prints k1; docs/design.md section 4). With
``scheme="frozen"`` the aero oracle is asked once per step, at ``X(t_n)``, and its answer is
held across the four stages while gravity, the atmosphere and the dynamic pressure are
re-evaluated at each stage (paper section II). With ``scheme="standard"`` the aero is
re-evaluated at every stage: classical 4th-order RK4. Holding the coefficients makes the aero
contribution first order in Δt (the stage values err by O(Δt)), so the frozen scheme is
globally first order whenever the coefficients vary along the trajectory, and keeps 4th order
when they are constant (``tests/core/test_integrate.py`` measures both).

What a frozen step holds (``freeze``): ``"coefficients"`` (default, the paper's POST2
coupling) holds the six coefficients and re-evaluates the dynamic pressure at each stage, so
the aero load follows Q(t); ``"loads"`` (what the FUN3D 6DOF library does) holds the body-axis
aero force and moment computed at ``X(t_n)``. Both are first order in the aero; they differ by
the stage-to-stage change of Q (``benchmarks/cross_code_anf.py --freeze``; docs/cfd.md).

Stage i of :func:`_stage` evaluates ``X_i = X_n + c_i Δt k_{i-1}`` (``k_0 = 0``) and adds
``b_i k_i`` to a sum that starts at zero, ``k1 + 2 k2 + 2 k3 + k4``. ``rolled`` chooses only
how the four stages are looped: a ``fori_loop`` over one traced stage (a smaller program to
trace and compile: one trajectory), or a Python loop that writes the same stage out four
times (lets XLA fuse across stages: a ``vmap`` batch). The arithmetic is the same.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sixdof_jax.aero.base import STATUS_OK, AeroResult, loads_B, stateful_oracles
from sixdof_jax.core.airdata import air_data
from sixdof_jax.core.eom import aero_coefficients, state_derivative
from sixdof_jax.core.rotations import quat_normalize
from sixdof_jax.core.state import State

__all__ = ["SCHEMES", "FREEZES", "rk4_step", "check_scheme", "flat", "unflat",
           "batched_like"]

SCHEMES = ("frozen", "standard")
FREEZES = ("coefficients", "loads")

#: RK4 nodes and weights (paper eqs. 7-8, k4 corrected): X_i = X_n + c_i Δt k_{i-1},
#: ΔX = Δt Σ b_i k_i / 6
_RK4_C = (0.0, 0.5, 0.5, 1.0)
_RK4_B = (1.0, 2.0, 2.0, 1.0)


def flat(x: State):
    """The state as one flat vector ``[r_I, v_B, att, omega_B]``: (13,) with a quaternion,
    (12,) with Euler angles. The stage arithmetic, the held-state selects and the finiteness
    test are then one elementwise loop each, instead of one per leaf."""
    return jnp.concatenate([x.r_I, x.v_B, x.att, x.omega_B], axis=-1)


def unflat(y) -> State:
    """Inverse of :func:`flat` (the attitude's length from the vector's: 13 -> quaternion)."""
    n_att = y.shape[-1] - 9
    return State(r_I=y[..., 0:3], v_B=y[..., 3:6], att=y[..., 6:6 + n_att],
                 omega_B=y[..., 6 + n_att:])


def _renormalize(y):
    """The quaternion of a flat state scaled to unit norm (``quat_normalize``)."""
    if y.shape[-1] != 13:
        return y
    return jnp.concatenate([y[..., 0:6], quat_normalize(y[..., 6:10]), y[..., 10:13]], axis=-1)


def batched_like(ref, tree):
    """``tree``, unchanged in value, made to depend on the scalar ``ref``: under ``vmap`` its
    leaves are then batched wherever ``ref`` is (outside ``vmap``, and once compiled, it is
    the identity: XLA folds ``select(p, a, a)`` to ``a``).

    Why: ``vmap`` of a loop whose carry starts partly unbatched batches the body once, finds
    that the carry becomes batched, and batches it again; nested loops multiply that.
    """
    keep = ref == ref  # True, also for a NaN ref: the value never depends on it
    return jax.tree.map(lambda v: jnp.where(keep, v, v), tree)


def check_scheme(scheme: str, freeze: str, aero=None) -> None:
    """Raise ``ValueError`` for an unknown scheme or freeze, or the standard scheme with a
    stateful oracle anywhere in the aero tree (it answers once per step: four stage requests
    would silently get the same answer, a frozen step under another name)."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme={scheme!r} is not one of {SCHEMES}")
    if freeze not in FREEZES:
        raise ValueError(f"freeze={freeze!r} is not one of {FREEZES}")
    if scheme == "standard" and aero is not None and stateful_oracles(aero):
        raise ValueError("scheme='standard' needs an oracle that can be asked at every RK4 "
                         "stage; this oracle is stateful (stateless = False): use 'frozen'")


def _held_load(vehicle, C, Q, extra_B):
    """What a frozen step holding loads applies at every stage: the aero load of the
    coefficients ``C`` at dynamic pressure ``Q`` (at X_n), plus the extra load."""
    F1, M1 = loads_B(C, Q, vehicle.S_m2, vehicle.L_axes_m)
    return F1 + extra_B[0], M1 + extra_B[1]


def _where(first, a, b):
    """``a`` at the first stage, else ``b``: chosen in Python for an unrolled (int) stage."""
    if isinstance(first, bool):
        return a if first else b
    return jax.tree.map(lambda u, v: jnp.where(first, u, v), a, b)


def _stage(model, y, t, dt, i, carry, *, scheme, step, hold_loads, extra_B):
    """Stage ``i`` (a Python int when unrolled, traced in a ``fori_loop``) of one RK4 step."""
    k, acc, res, held = carry
    first = i == 0
    c_i = _RK4_C[i] if isinstance(i, int) else jnp.asarray(_RK4_C)[i]
    b_i = _RK4_B[i] if isinstance(i, int) else jnp.asarray(_RK4_B)[i]
    # t itself at the first stage (t + 0·dt is the same number, but not the same expression:
    # so XLA merges this stage's air data with a reduction's at the step's start)
    ts = t if first is True else t + c_i * dt
    xs = unflat(y if first is True else y + c_i * dt * k)
    ad = air_data(model, xs, ts, model.rates)

    def ask():
        return aero_coefficients(model, xs, ts, step, dt, ad=ad)[0]

    E = extra_B
    if scheme == "standard":
        now = ask()
        res, C = _where(first, now, res), now.C
    else:  # frozen: the oracle once, at X_n (a branch, not a select, even under vmap)
        if isinstance(first, bool):
            res = ask() if first else res
        else:
            res = jax.lax.cond(first, ask, lambda: res)
        C = res.C
        if hold_loads:  # stage 1 forms the load at X_n; stages 2-4 hold it
            zero3 = jnp.zeros(3)
            extra = (zero3, zero3) if extra_B is None else extra_B
            held = _where(first, _held_load(model.vehicle, res.C, ad.fc.Q, extra), held)
            C = _where(first, res.C, jnp.zeros_like(res.C))
            E = _where(first, extra, held)
    k = flat(state_derivative(model, xs, ts, C, ad, extra_B=E)[0])
    return k, acc + b_i * k, res, held


def step_flat(model, y, t, dt, *, scheme, step, freeze, extra_B=None, rolled=False):
    """One RK4 step on a flat state vector (:func:`flat`) -> ``(y_next, aero at X_n)``.

    ``rolled`` (static): the four stages as a ``fori_loop`` (module docstring)."""
    hold_loads = scheme == "frozen" and freeze == "loads"
    zero3 = jnp.zeros(3)
    res0 = AeroResult(jnp.zeros(6), jnp.asarray(STATUS_OK, jnp.int32))
    zero = jnp.zeros_like(y)
    carry = (zero, zero, res0, (zero3, zero3))
    kw = dict(scheme=scheme, step=step, hold_loads=hold_loads, extra_B=extra_B)
    if rolled:
        carry = batched_like(y[0], carry)
        carry = jax.lax.fori_loop(
            0, 4, lambda i, c: _stage(model, y, t, dt, i, c, **kw), carry)
    else:
        for i in range(4):
            carry = _stage(model, y, t, dt, i, carry, **kw)
    _, acc, res1, _ = carry
    return _renormalize(y + dt * (acc / 6.0)), res1


def rk4_step(model, x: State, t, dt, *, scheme: str = "frozen", step=0,
             freeze: str = "coefficients", extra_B=None) -> tuple[State, AeroResult]:
    """One RK4 step from ``(x, t)`` to ``t + dt`` (paper eqs. 7–8, k4 corrected).

    Arguments:
        model: a :class:`~sixdof_jax.core.model.Model`.
        x: the state at ``t``.
        t: time [s]; dt: step [s].
        scheme: ``"frozen"`` (aero asked once, at ``X(t_n)``, held across the stages) or
            ``"standard"`` (aero at every stage).
        step: the step index n, passed to the oracle.
        freeze: for the frozen scheme, what is held across the stages: ``"coefficients"``
            (Q re-evaluated per stage) or ``"loads"`` (the aero force and moment at X(t_n)).
        extra_B: optional extra body load ``(F_B, M_B)`` held over the step (jet thrust).

    Returns:
        ``(x_next, aero)``: the new state (quaternion renormalized) and the aero result at
        ``X(t_n)`` (the one a frozen step used; for the standard scheme, its first stage).

    Raises:
        ValueError: an unknown ``scheme`` or ``freeze``, or ``"standard"`` with a stateful
            oracle.
    """
    check_scheme(scheme, freeze, model.aero)
    y1, res1 = step_flat(model, flat(x), t, dt, scheme=scheme, step=step, freeze=freeze,
                         extra_B=extra_B)
    return unflat(y1), res1
