"""The bridge's one packed argument and the host surrogates (issue 22, item 2).

* Each ``pure_callback`` of :class:`~sixdof_jax.aero.callback.Callback` has one operand (the
  evaluation and, under a derivative, the Jacobian's), and the oracle receives exactly the
  doubles it was given: t, dt, the step index as an int, every fc field and pose leaf, one
  trajectory, under ``vmap`` (sequential and batched) alike.
* The host path of :class:`oracles.surrogate_oracle.SurrogateOracle` (``prepare`` once, then
  ``evaluate`` on Python floats with :data:`oracles.interp.floats`) equals the JAX surrogate to
  round-off on random conditions, clamped Mach and large angles included, and equals scipy's
  PCHIP at zero incidence (an independent reference).
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

import sixdof_jax  # noqa: F401  (x64)
from oracles import interp
from oracles.interface import FlightCondition, OracleReply, OracleRequest
from oracles.surrogate_oracle import SurrogateOracle
from oracles.surrogates import SURROGATES, anf
from sixdof_jax.aero import AeroContext
from sixdof_jax.aero.callback import Callback

# doubles that print and round badly: the request must carry them bit for bit
ODD = (2.0000000000000004, 1 / 3, -2.0 ** -1074, 0.1, 2.8e5 + 1e-10, 1.225, 340.29399,
       680.6, 1.4e6, -0.0, 6.02e-23, 1.7976931348623157e308)


class Pose(NamedTuple):
    R_OF: jax.Array
    t_nd: jax.Array


def _pose(s=0.0):  # numpy values: the doubles are the ones computed here
    return Pose(R_OF=np.arange(9.0).reshape(3, 3) / 7.0 + s, t_nd=np.asarray(1 / 3) + s)


class Recorder:
    """Keeps every request; answers C = (t, dt, step, alpha, R_OF[2, 1], t_nd)."""

    stateless = True

    def __init__(self):
        self.requests = []

    def evaluate(self, req):
        self.requests.append(req)
        p = req.pose or {"R_OF": np.zeros((3, 3)), "t_nd": 0.0}
        return OracleReply(C=np.array([req.t, req.dt, req.step, req.fc.alpha,
                                       p["R_OF"][2, 1], float(p["t_nd"])]))


class BatchRecorder(Recorder):
    batched = True

    def evaluate(self, req):
        self.requests.append(req)
        n = np.shape(req.t)[0]
        C = np.stack([req.t, req.dt, req.step, req.fc.alpha, req.pose["R_OF"][:, 2, 1],
                      req.pose["t_nd"]])
        return OracleReply(C=C.reshape(6, n), status=np.zeros(n, int))


def _ctx(t, step, dt, pose):
    return AeroContext(t=t, step=jnp.asarray(step, jnp.int32), dt=dt, pose=pose)


def _callback_operands(text):
    """The operand lists of every Python callback in a lowered StableHLO module."""
    return re.findall(r"custom_call @xla_ffi_python_cpu_callback\(([^)]*)\)", text)


def test_one_operand_per_callback_with_a_pose_and_under_jvp():
    cb = Callback(Recorder())

    def f(alpha, t):
        return cb(FlightCondition(*ODD[:1], alpha, *ODD[2:]), _ctx(t, 3, 1e-3, _pose())).C

    ops = _callback_operands(jax.jit(f).lower(0.01, 0.5).as_text())
    assert len(ops) == 1 and "," not in ops[0]
    jvp = jax.jit(lambda a, t: jax.jvp(lambda x: f(x, t), (a,), (1.0,)))
    ops = _callback_operands(jvp.lower(0.01, 0.5).as_text())
    assert len(ops) == 2 and all("," not in o for o in ops)  # evaluate and Jacobian


def test_the_oracle_receives_every_double_and_the_step_exactly():
    rec = Recorder()
    cb = Callback(rec)
    t, dt, step = 0.1 + 2.0 ** -50, 1 / 3000, 2 ** 31 - 1
    out = jax.jit(lambda fc, t, dt, p: cb(fc, _ctx(t, step, dt, p)).C)(
        FlightCondition(*ODD), t, dt, _pose())
    (req,) = rec.requests
    assert type(req.t) is float and type(req.dt) is float and type(req.step) is int
    assert (req.t, req.dt, req.step) == (t, dt, step)
    assert tuple(req.fc) == ODD and all(type(v) is float for v in req.fc)
    assert math.copysign(1.0, req.fc.p_hat) == -1.0
    assert set(req.pose) == {"R_OF", "t_nd"}
    np.testing.assert_array_equal(req.pose["R_OF"], np.arange(9.0).reshape(3, 3) / 7.0)
    assert req.pose["R_OF"].shape == (3, 3) and req.pose["t_nd"].shape == ()
    np.testing.assert_array_equal(out, [t, dt, step, ODD[1], 1.0, 1 / 3])
    # no pose: the request has none
    rec.requests.clear()
    jax.jit(lambda t: cb(FlightCondition(*ODD), _ctx(t, 0, dt, None)).C)(t)
    assert rec.requests[0].pose is None


@pytest.mark.parametrize("method", ["sequential", "expand_dims", "broadcast_all"])
def test_packed_rows_under_vmap_keep_each_member(method):
    rec = BatchRecorder() if method != "sequential" else Recorder()
    cb = Callback(rec, vmap_method=method)
    ts = jnp.linspace(0.0, 1.0, 5)
    alphas = jnp.linspace(-0.1, 0.1, 5)
    shifts = jnp.arange(5.0)

    def one(t, a, s):
        fc = FlightCondition(*ODD[:1], a, *ODD[2:])
        return cb(fc, _ctx(t, 7, 1e-3, _pose(s))).C

    C = jax.jit(jax.vmap(one, in_axes=(0, 0, 0)))(ts, alphas, shifts)
    want = np.stack([np.asarray(ts), np.full(5, 1e-3), np.full(5, 7.0), np.asarray(alphas),
                     1.0 + np.asarray(shifts), 1 / 3 + np.asarray(shifts)], axis=1)
    np.testing.assert_array_equal(C, want)
    assert len(rec.requests) == (5 if method == "sequential" else 1)
    # a member batched in t only: the rest broadcast to it
    C_t = jax.jit(jax.vmap(lambda t: cb(FlightCondition(*ODD), _ctx(t, 2, 1e-3, _pose())).C))(ts)
    np.testing.assert_array_equal(C_t[:, 0], ts)
    np.testing.assert_array_equal(C_t[:, 4], np.full(5, 1.0))


# ---------------------------------------------------------------------------------------------
# the host surrogates


def _random_conditions(name, n, seed):
    lo, hi = SURROGATES[name].MACH_RANGE
    r = np.random.default_rng(seed)
    mach = np.concatenate([r.uniform(lo - 0.6, hi + 1.0, n - 4), [lo, hi, lo - 1e-9, hi + 1e-9]])
    alpha, beta = r.uniform(-0.5, 0.5, n), r.uniform(-0.4, 0.4, n)
    alpha_t = np.arccos(np.cos(alpha) * np.cos(beta))
    a = 340.29
    V = mach * a
    rows = np.stack([mach, alpha, beta, alpha_t, 0.5 * 1.2 * V * V, np.full(n, 1.2),
                     np.full(n, a), V, 1e6 * mach, r.normal(0, 0.02, n), r.normal(0, 0.01, n),
                     r.normal(0, 0.01, n)], axis=1)
    return rows


@pytest.mark.parametrize("name", ["anf", "siad"])
def test_host_surrogate_equals_the_jax_surrogate_to_roundoff(name):
    module = SURROGATES[name]
    rows = _random_conditions(name, 400, seed=len(name))
    params = module.default_params()
    jax_C, jax_off = jax.jit(jax.vmap(lambda v: module.coefficients(
        FlightCondition(*v), params, xp=jnp)))(jnp.asarray(rows))
    oracle = SurrogateOracle(name)
    host = [oracle.evaluate(OracleRequest(t=0.0, step=0, dt=1e-3,
                                          fc=FlightCondition(*row.tolist()))) for row in rows]
    C = np.stack([np.asarray(h.C) for h in host])
    status = np.array([h.status for h in host])
    assert C.shape == (400, 6) and all(type(h.status) is int for h in host)
    scale = np.max(np.abs(jax_C), axis=0)
    np.testing.assert_allclose(C, jax_C, rtol=1e-13, atol=1e-14 * scale.max())
    np.testing.assert_array_equal(status, np.asarray(jax_off).astype(int))
    lo, hi = module.MACH_RANGE
    outside = (rows[:, 0] < lo) | (rows[:, 0] > hi)
    assert outside.sum() > 50 and np.all(status[outside] == 1)  # clamped and flagged
    # clamped: the coefficients at the nearest end of the range
    end = np.where(rows[:, 0] < lo, lo, hi)
    at_end = [oracle.evaluate(OracleRequest(0.0, 0, 1e-3, FlightCondition(
        m, *row[1:].tolist()))).C for m, row in zip(end[outside], rows[outside])]
    np.testing.assert_array_equal(C[outside], np.stack(at_end))
    # the numpy namespace (the path before) and a batched request give the same numbers
    np_C = np.stack([np.asarray(module.coefficients(FlightCondition(*row), params, xp=np)[0])
                     for row in rows[:50]])
    np.testing.assert_allclose(C[:50], np_C, rtol=1e-14, atol=1e-15 * scale.max())
    batch = oracle.evaluate(OracleRequest(t=np.zeros(50), step=np.zeros(50, int),
                                          dt=np.full(50, 1e-3),
                                          fc=FlightCondition(*rows[:50].T)))
    np.testing.assert_array_equal(batch.C, C[:50].T)
    np.testing.assert_array_equal(batch.status, status[:50])


@pytest.mark.parametrize("name", ["anf", "siad"])
def test_host_surrogate_nan_mach_is_non_finite_and_out_of_range(name):
    row = _random_conditions(name, 5, seed=1)[0]
    row[0] = math.nan
    rep = SurrogateOracle(name).evaluate(OracleRequest(0.0, 0, 1e-3, FlightCondition(*row)))
    C_jax, off = SURROGATES[name].coefficients(FlightCondition(*row), SURROGATES[name]
                                               .default_params(), xp=jnp)
    assert rep.status == 1 and bool(off)
    assert not np.all(np.isfinite(rep.C)) and not np.all(np.isfinite(C_jax))
    np.testing.assert_array_equal(np.isfinite(rep.C), np.isfinite(C_jax))


def test_host_anf_is_scipy_pchip_at_zero_incidence():
    oracle = SurrogateOracle("anf")
    lo, hi = anf.MACH_RANGE
    ref = PchipInterpolator(anf.MACH_NODES, anf.default_params().C_X0)
    for m in np.concatenate([np.linspace(lo, hi, 57), anf.MACH_NODES]):
        fc = FlightCondition(float(m), 0.0, 0.0, 0.0, 1e5, 1.2, 340.0, 340.0 * m, 1e6,
                             0.0, 0.0, 0.0)
        C = oracle.evaluate(OracleRequest(0.0, 0, 1e-3, fc)).C
        assert C[0] == pytest.approx(float(ref(m)), rel=1e-13, abs=1e-15)
        assert np.all(C[1:] == 0.0)


def test_floats_namespace_counts_like_searchsorted_right():
    r = np.random.default_rng(3)
    breaks = np.sort(r.uniform(-1, 1, 9))
    queries = np.concatenate([r.uniform(-1.5, 1.5, 200), breaks, [-np.inf, np.inf]])
    for q in queries:
        assert interp.count_at_or_below(breaks, float(q), interp.floats) == \
            np.searchsorted(breaks, q, side="right")
    assert interp.count_at_or_below(breaks, math.nan, interp.floats) == 0
    assert interp.count_at_or_below(breaks, math.nan, np) == 0  # the same rule as numpy's
    xc, out = interp.clamp(math.nan, 0.0, 1.0, interp.floats)
    assert math.isnan(xc) and out is True
    assert interp.clamp(2.0, 0.0, 1.0, interp.floats) == (1.0, True)
    assert interp.clamp(0.5, 0.0, 1.0, interp.floats) == (0.5, False)


def test_the_coupled_pose_reaches_the_oracle_leaf_by_leaf():
    """The coupled driver's pose (:class:`~sixdof_jax.cfd.coupled.CoupledPose`) has its fields
    out of alphabetical order (``t_nd`` before ``sub_T_nd``, ``sub_T_nd`` before ``sub_R_OF``),
    and the dict the bridge makes of it comes back from a JAX transformation with its keys
    sorted. The packed row must follow one order on both sides, or ``sub_T_nd`` reaches the
    server as a slice of ``sub_R_OF`` (a bug found by the OpenFOAM tests)."""
    from sixdof_jax.cfd.coupled import CoupledPose

    rec = Recorder()
    cb = Callback(rec)
    k, n_jets = 4, 2
    shapes = {"sub_t_nd": (k,), "sub_T_nd": (k, 4, 4), "sub_R_OF": (k, 3, 3),
              "jet_p0": (k, n_jets), "jet_PR": (k, n_jets), "jet_TR": (k, n_jets),
              "R_OF": (3, 3), "t_nd": ()}
    rng = np.random.default_rng(7)
    pose = CoupledPose(**{f: rng.normal(size=shapes.get(f, (3,))) for f in CoupledPose._fields})
    jax.jit(lambda fc, p: cb(fc, _ctx(0.5, 1, 1e-3, p)).C)(FlightCondition(*ODD), pose)
    (req,) = rec.requests
    assert set(req.pose) == set(CoupledPose._fields)
    for name, value in pose._asdict().items():
        np.testing.assert_array_equal(req.pose[name], value, err_msg=name)
