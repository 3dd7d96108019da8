"""Cost of the oracle paths per step, each against a baseline timed in the same run.

``--mode`` (comma-separated; default: every mode that can run here):

* ``callback``: the ANF drop (``sixdof_jax/data/cases/anf_drop.toml``, frozen-aero RK4, ANF
  surrogate) through ``Callback`` around the numpy ``SurrogateOracle`` (one ``jax.pure_callback``
  per step, a host round trip), against the floor measured in the same run: a bare
  ``pure_callback`` with one argument (and with eight) in a ``lax.scan`` of as many steps,
  whose host function returns a fixed array. Beside them, taking turns: the surrogate traced
  into the step, the bridge with a fixed-reply oracle (its own cost), and the same drop through
  a ``RemoteOracle`` to an ``anf`` server on 127.0.0.1. Then a ``vmap``-ed batch (initial pitch
  rate dispersed; one oracle call per member and step; ``--batch 0`` skips it) and the
  oracle's own numpy cost per call.
* ``socket``: the same drop with the oracle behind ``python -m oracles.wire.server --oracle
  anf`` on 127.0.0.1 (another process), against the traced surrogate. A proxy records each
  call and the client's counters, so a step splits into encoding (the client's binary frame,
  or JSON for a server without them), socket (send to reply, the server's work included) and
  the bridge's round trip.
* ``fun3d-pose``: one wire round trip carrying the coupled driver's substep pose (k = 1, 4,
  16, 64 substeps, two jets; what a FUN3D server reads) against the same step without a pose,
  served by ``oracles.wire.server.OracleServer`` in a thread (numpy only).
* ``fun3d-mpi``: the served fake FUN3D of oracles/fake_fun3d on ``mpiexec -n 1`` (the baseline)
  against ``-n N`` (``--ranks``): what rank 0's broadcast, the ranks' agreement and the load
  ``Allreduce`` add per step. Needs ``mpiexec`` and mpi4py.

Compile time is excluded from the step times. Medians and 99th percentiles; tests never
assert a time, and these machines are shared and noisy: compare the ratios of one run.

    python benchmarks/bench_oracle.py [--mode callback,socket,fun3d-pose,fun3d-mpi]
        [--steps 200] [--batch 100] [--repeats 3] [--ranks 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _timing import machine, median_p, median_time, start_jax, table

REPO = Path(__file__).resolve().parents[1]
MODES = ("callback", "socket", "fun3d-pose", "fun3d-mpi")


def _flight_condition():
    from oracles.interface import FlightCondition

    return FlightCondition(2.0, 0.01, 0.002, 0.0102, 2.8e5, 1.225, 340.3, 680.6, 1.4e6,
                           0.0, 0.001, 0.0)


def _per_call(fn, n=2000) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


class _Drop:
    """The ANF drop's jitted propagation for a given aero model, compiled once per model."""

    def __init__(self, steps):
        import sixdof_jax as sj

        self.case = sj.load_case("anf_drop")
        self.n = min(steps, self.case.n_steps) if steps else self.case.n_steps

    def single(self, model):
        import jax
        import sixdof_jax as sj

        c, n = self.case, self.n
        f = jax.jit(lambda x: sj.propagate(model, x, dt=c.dt, n_steps=n, stop_alt_m=None))
        return lambda: f(c.x0)

    def batch(self, model, size):
        import jax
        import jax.numpy as jnp
        import sixdof_jax as sj

        c, n = self.case, self.n
        x0 = c.x0

        def one(q):  # the initial pitch rate dispersed [rad/s]
            x = sj.State(r_I=x0.r_I, v_B=x0.v_B, att=x0.att,
                         omega_B=x0.omega_B + jnp.stack([0.0, q, 0.0]))
            return sj.propagate(model, x, dt=c.dt, n_steps=n, stop_alt_m=None)

        f, dq = jax.jit(jax.vmap(one)), jnp.linspace(-1.0, 1.0, size)
        return lambda: f(dq)


def _timed_run(fn, repeats):
    """(first call s, median s after it, result) of ``fn``."""
    import jax

    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t
    return first, median_time(fn, repeats), out


class _Bare:
    """The callback floor: ``jax.pure_callback`` with a host function that returns a fixed
    array, in a ``lax.scan`` of the drop's steps, with ``nargs`` arguments (the bridge's
    packed row of 15 doubles as one vector, or split into ``nargs`` pieces)."""

    def __init__(self, n, nargs):
        import jax
        import jax.numpy as jnp

        reply = np.zeros(7)

        def host(*args):
            return reply

        def body(c, _):
            parts = [c] if nargs == 1 else jnp.split(c, [2 * k for k in range(1, nargs)])
            y = jax.pure_callback(host, jax.ShapeDtypeStruct((7,), jnp.float64), *parts)
            return c + 1e-300 * y.sum(), None  # the reply is used: the call is not removed

        self.f = jax.jit(lambda c: jax.lax.scan(body, c, None, length=n)[0])
        self.x = jnp.ones(15)

    def __call__(self):
        return self.f(self.x)


def _bare_aero():
    """An aero model that is a bare one-argument ``pure_callback`` (fc, t, step, dt as one
    vector) answering a fixed reply: the floor of a callback inside the drop's step."""
    import jax
    import jax.numpy as jnp
    from sixdof_jax.aero.base import Aero, AeroResult

    reply = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])

    def host(row):
        return reply

    @dataclasses.dataclass(frozen=True)
    class BareAero(Aero):
        def __call__(self, fc, ctx):
            row = jnp.stack([jnp.asarray(v, float) for v in fc]
                            + [jnp.asarray(ctx.t, float), jnp.asarray(ctx.step, float),
                               jnp.asarray(ctx.dt, float)])
            out = jax.pure_callback(host, jax.ShapeDtypeStruct((7,), jnp.float64), row)
            return AeroResult(C=out[:6], status=out[6].astype(jnp.int32))

    jax.tree_util.register_pytree_node(BareAero, lambda a: ((), None), lambda a, c: BareAero())
    return BareAero()


def _remote(address, binary):
    """A RemoteOracle with binary step frames on or off (a checkout before them: JSON)."""
    import sixdof_jax as sj

    try:
        return sj.RemoteOracle(address, binary=binary)
    except TypeError:
        return None if binary else sj.RemoteOracle(address)


class _Fixed:
    """An oracle that answers a fixed reply: the bridge's own cost, without an oracle's."""

    stateless = True

    def __init__(self):
        from oracles.interface import OracleReply
        self.reply = OracleReply(C=np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]))

    def evaluate(self, request):
        return self.reply


def _proc_cpu(pid) -> float:
    """CPU seconds (user + system) of process ``pid`` so far, from /proc (0 where there is
    none: then only this process's CPU is counted)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def _interleaved(fns: dict, repeats: int, server_pid=None) -> dict:
    """{name: (first call s, median wall s, mean CPU s)} of each run, the runs taking turns so
    that load hits all alike. CPU: this process's threads, plus the server process's for the
    paths named "socket..." (what a run costs whatever else runs on the machine)."""
    import jax

    first, times, cpu = {}, {k: [] for k in fns}, {k: 0.0 for k in fns}
    for k, fn in fns.items():
        t = time.perf_counter()
        jax.block_until_ready(fn())
        first[k] = time.perf_counter() - t
    for _ in range(repeats):
        for k, fn in fns.items():
            pid = server_pid if k.startswith("socket") else None
            c0, s0, t = time.process_time(), _proc_cpu(pid), time.perf_counter()
            jax.block_until_ready(fn())
            times[k].append(time.perf_counter() - t)
            cpu[k] += time.process_time() - c0 + (_proc_cpu(pid) - s0 if pid else 0.0)
    return {k: (first[k], float(np.median(times[k])), cpu[k] / repeats) for k in fns}


def mode_callback(args):
    import sixdof_jax as sj
    from oracles.coordinator import ServerProcess
    from oracles.interface import OracleRequest
    from oracles.surrogate_oracle import SurrogateOracle

    drop = _Drop(args.steps)
    oracle = SurrogateOracle("anf")
    model = drop.case.model

    def on(aero):
        return dataclasses.replace(model, aero=aero)

    with ServerProcess(oracle="anf", log=lambda line: None) as srv:
        remotes = {b: _remote(srv.address, b) for b in (True, False)}
        paths = {
            "bare pure_callback, 1 argument (floor)": _Bare(drop.n, 1),
            "bare pure_callback, 8 arguments": _Bare(drop.n, 8),
            "native JAX surrogate": drop.single(model),
            "bare pure_callback as the drop's aero": drop.single(on(_bare_aero())),
            "bridge, fixed-reply oracle": drop.single(on(sj.Callback(_Fixed()))),
            "bridge, numpy ANF SurrogateOracle": drop.single(on(sj.Callback(oracle))),
            "socket, loopback ANF server, binary frames": remotes[True],
            "socket, loopback ANF server, JSON frames": remotes[False],
        }
        for k, r in list(paths.items()):
            if k.startswith("socket"):
                if r is None:
                    del paths[k]
                else:
                    paths[k] = drop.single(on(sj.Callback(r)))
        res = _interleaved(paths, args.repeats, server_pid=srv.proc.pid)
        finals = {k: np.asarray(paths[k]().x_end.omega_B) for k in paths
                  if not k.startswith("bare")}
        for r in remotes.values():
            if r is not None:
                r.close()
    floor, bridge = (res[k] for k in ("bare pure_callback, 1 argument (floor)",
                                      "bridge, numpy ANF SurrogateOracle"))
    rows = [(k, first, run / drop.n * 1e6, run / floor[1], run / bridge[1], cpu / drop.n * 1e6,
             cpu / floor[2], cpu / bridge[2]) for k, (first, run, cpu) in res.items()]
    table(f"callback: ANF drop, {drop.n} steps, {args.repeats} interleaved runs (wall: median; "
          f"CPU: mean, the server's included for the socket); {machine()}",
          ("path", "first call s", "wall µs/step", "× floor", "× bridge", "CPU µs/step",
           "CPU × floor", "CPU × bridge"), rows)
    ref = finals.pop("native JAX surrogate")
    finals.pop("bridge, fixed-reply oracle")
    same = {k: bool(np.allclose(ref, v, rtol=1e-12, atol=1e-15)) for k, v in finals.items()}
    req = OracleRequest(t=0.0, step=0, dt=drop.case.dt, fc=_flight_condition())
    t_eval = _per_call(lambda: oracle.evaluate(req))
    print(f"\nnumpy SurrogateOracle.evaluate alone: {t_eval * 1e6:.1f} µs per call. Final "
          f"rates equal the native ones to 1e-12: {all(same.values())} ({same})")
    if args.batch > 1:
        rows, base = [], None
        for name, m in (("native (baseline)", model), ("bridge", on(sj.Callback(oracle)))):
            first, run, _ = _timed_run(drop.batch(m, args.batch), args.repeats)
            base = base or run
            rows.append((name, args.batch, first, run * 1e3, run / drop.n / args.batch * 1e6,
                         run / base))
        table(f"callback under vmap (sequential: one oracle call per member and step); "
              f"{machine()}", ("path", "batch", "first call s", "run ms", "µs/member-step",
                               "× baseline"), rows)


class _Recorded:
    """Wraps a RemoteOracle; records each call's start and end and the client's counters."""

    def __init__(self, inner):
        self.inner, self.stateless = inner, inner.stateless
        self.rows = []

    def evaluate(self, req):
        c = self.inner.client
        e0, s0, t0 = c.t_encode, c.t_socket, time.perf_counter()
        out = self.inner.evaluate(req)
        self.rows.append((t0, time.perf_counter(), c.t_encode - e0, c.t_socket - s0))
        return out


def mode_socket(args):
    import jax
    import sixdof_jax as sj
    from oracles.coordinator import ServerProcess

    drop = _Drop(args.steps)
    native = drop.single(drop.case.model)
    _, t_native, _ = _timed_run(native, args.repeats)
    t_native /= drop.n
    with ServerProcess(oracle="anf", log=lambda line: None) as srv:
        rec = _Recorded(sj.RemoteOracle(srv.address))
        sock = drop.single(dataclasses.replace(drop.case.model, aero=sj.Callback(rec)))
        _, t_sock, _ = _timed_run(sock, args.repeats)
        rec.rows.clear()
        for _ in range(args.repeats):
            jax.block_until_ready(sock())
        rec.inner.close()
    total, enc, wire, bridge = [], [], [], []
    for r0, r1 in zip(rec.rows[:-1], rec.rows[1:]):
        if r1[0] - r0[0] > 0.05:  # the boundary between two runs
            continue
        tot = r1[0] - r0[0]  # from one oracle call's start to the next: one step
        total.append(tot)
        enc.append(r0[2])
        wire.append(r0[3])
        bridge.append(tot - r0[2] - r0[3] - t_native)
    us = 1e6
    rows = [("native surrogate (baseline)", t_native * us, "", 1.0),
            ("socket, whole run / steps", t_sock / drop.n * us, "", t_sock / drop.n / t_native)]
    for name, xs in (("socket, per step: total", total), ("  bridge round trip", bridge),
                     ("  encoding (client)", enc), ("  socket (server work included)", wire),
                     ("  coupling overhead (total - native)", [t - t_native for t in total])):
        med, p99 = median_p(xs)
        rows.append((name, med * us, p99 * us, med / t_native if name[0] != " " else ""))
    table(f"socket: ANF drop, {drop.n} steps × {args.repeats}; {machine()}",
          ("path", "median µs/step", "p99 µs/step", "× baseline"), rows)


def _pose(k, n_jets=2, seed=0):
    """A CoupledPose-shaped dict of random doubles (17 significant digits on the wire)."""
    r = np.random.default_rng(seed)
    shapes = {"R_OF": (3, 3), "omega_rel_F": 3, "r_O": 3, "r_g_O": 3, "v_g_O": 3, "r_O_nd": 3,
              "r_g_O_nd": 3, "v_g_O_nd": 3, "omega_rel_F_nd": 3, "t_nd": (), "sub_t_nd": k,
              "sub_T_nd": (k, 4, 4), "sub_R_OF": (k, 3, 3), "sub_r_g_O_nd": (k, 3),
              "sub_v_g_O_nd": (k, 3), "sub_omega_rel_F_nd": (k, 3), "jet_p0": (k, n_jets),
              "jet_PR": (k, n_jets), "jet_TR": (k, n_jets)}
    return {name: r.normal(size=s) for name, s in shapes.items()}


def _round_trips(client, req, steps):
    out = []
    for n in range(steps):
        t = time.perf_counter()
        client.step(req, n)
        out.append(time.perf_counter() - t)
    return out


def mode_fun3d_pose(args):
    from oracles.interface import OracleRequest
    from oracles.wire import protocol as P
    from oracles.wire.backends import make_backend
    from oracles.wire.client import WireClient
    from oracles.wire.server import OracleServer

    fc = _flight_condition()
    msg = {"type": "step", "step": 0, "t": 0.0, "dt": 1e-3, "fc": list(fc)}
    server = OracleServer(lambda: make_backend("anf"), name="anf", log=lambda *a: None).start()
    try:
        client = WireClient(server.address)
        client.init()
        base_req = OracleRequest(t=0.0, step=0, dt=1e-3, fc=fc)
        _round_trips(client, base_req, 50)  # warm-up
        b_med, b_p99 = median_p(_round_trips(client, base_req, args.steps))
        rows = [("no pose (baseline)", len(P.encode(msg)), b_med * 1e6, b_p99 * 1e6, 1.0)]
        for k in (1, 4, 16, 64):
            req = base_req._replace(pose=_pose(k))
            size = len(P.encode({**msg, "pose": {a: v.tolist() for a, v in req.pose.items()}}))
            med, p99 = median_p(_round_trips(client, req, args.steps))
            rows.append((f"k = {k}", size, med * 1e6, p99 * 1e6, med / b_med))
        client.close()
    finally:
        server.stop()
    table(f"fun3d-pose: {args.steps} round trips each, loopback; {machine()}",
          ("step", "frame bytes", "median µs", "p99 µs", "× baseline"), rows)


# the fake FUN3D's project: an ANF grid in calibres at Mach 2 (as tests/oracles/test_fun3d.py)
_A, _RHO = 340.29399, 1.2249991558877122
_Q_REF = 0.5 * _RHO * (2.0 * _A) ** 2
_NML = ("&project\n  project_rootname = 'anf'\n/\n&reference_physical_properties\n"
        "  mach_number = 2.0\n/\n&nonlinear_solver_parameters\n  time_step_nondim = 1.0\n/\n"
        f"&force_moment_integ_properties\n  area_reference = {math.pi / 4!r}\n"
        "  x_moment_length = 1.0\n  x_moment_center = 5.5\n/\n&fake\n  fake_lag_tau = 2.0\n/\n")
_MOVING = ("&body_definitions\n  n_moving_bodies = 1\n  body_name(1) = 'anf'\n"
           "  motion_driver(1) = 'funtofem'\n  mesh_movement(1) = 'rigid'\n/\n")


def _mpiexec():
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else shutil.which("mpiexec")


def _moving_requests(n, k=2):
    """n steps of k substeps each: a slow pitch oscillation and a climb, two jets on."""
    from oracles.interface import FlightCondition, OracleRequest

    fc = FlightCondition(mach=2.0, alpha=0.0, beta=0.0, alpha_t=0.0, Q=_Q_REF, rho=_RHO, a=_A,
                         V=2 * _A, Re=1e6, p_hat=0.0, q_hat=0.0, r_hat=0.0)
    out = []
    for s in range(n):
        Ts = []
        for j in range(1, k + 1):
            a = 0.02 * math.sin(0.3 * (s * k + j))
            T = np.eye(4)
            T[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
            T[2, 3] = 0.01 * (s * k + j)
            Ts.append(T)
        t = [float((s - 1) * k + j) for j in range(1, k + 1)] if s else [0.0] * k
        pose = {"sub_T_nd": np.asarray(Ts), "sub_t_nd": np.asarray(t),
                "jet_PR": np.full((k, 2), [5.0, 1.0]), "jet_TR": np.full((k, 2), [1.1, 1.0])}
        out.append(OracleRequest(t=0.0, step=s, dt=1e-3, fc=fc, pose=pose))
    return out


def _served_fun3d(ranks, steps, base: Path):
    """Per-step send-to-reply times [s] of the fake FUN3D served on ``ranks`` MPI ranks."""
    from oracles.coordinator import ServerProcess
    from oracles.wire.client import WireClient

    project = base / f"n{ranks}"
    project.mkdir()
    (project / "fun3d.nml").write_text(_NML)
    (project / "moving_body.input").write_text(_MOVING)
    cmd = [_mpiexec(), "-n", str(ranks), sys.executable, "-u", "-m", "oracles.wire.server",
           "--oracle", "fun3d", "--project", str(project), "--set", "r_cg_grid=[5.5, 0, 0]",
           "--set", f"S_grid={math.pi / 4!r}", "--set", "L_grid=1.0",
           "--set", f"q_ref_Pa={_Q_REF!r}", "--set", "jet_bc=[3, 4]"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "oracles" /
                                                                      "fake_fun3d")]))
    env.pop("FAKE_FUN3D_LOG", None)
    env.pop("FAKE_FUN3D_FAULTS", None)
    with ServerProcess(cmd, env=env, log=lambda line: None, ready_timeout=60) as srv:
        c = WireClient(srv.address, timeout=60)
        c.init({})
        out = []
        for r in _moving_requests(steps):
            t = time.perf_counter()
            c.step(r, int(r.step))
            out.append(time.perf_counter() - t)
        c.close()
    return out[1:]  # step 0 starts the solver


def mode_fun3d_mpi(args):
    with tempfile.TemporaryDirectory() as tmp:
        runs = [(n, _served_fun3d(n, args.steps, Path(tmp))) for n in (1, args.ranks)]
    b_med = median_p(runs[0][1])[0]
    rows = [(f"{n} rank{'s' * (n > 1)}" + (" (baseline)" if i == 0 else ""),
             *(v * 1e3 for v in median_p(t, 90)), median_p(t)[0] / b_med)
            for i, (n, t) in enumerate(runs)]
    table(f"fun3d-mpi: fake FUN3D, {args.steps - 1} steps of k = 2, two jets; {machine()}",
          ("ranks", "median ms", "p90 ms", "× baseline"), rows)


def _can_run(mode) -> str | None:
    """Why ``mode`` cannot run here, or None."""
    if mode == "fun3d-mpi":
        if _mpiexec() is None:
            return "no mpiexec"
        if importlib.util.find_spec("mpi4py") is None:
            return "no mpi4py"
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", default="", help=f"comma-separated of {', '.join(MODES)} "
                    "(default: every mode that can run here)")
    ap.add_argument("--steps", type=int, default=200,
                    help="steps per run (the drop: at most its case's 200), round trips per row")
    ap.add_argument("--batch", type=int, default=100, help="members of the callback batch")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ranks", type=int, default=2, help="MPI ranks for fun3d-mpi")
    args = ap.parse_args(argv)
    modes = [m for m in args.mode.split(",") if m] or list(MODES)
    for m in modes:
        if m not in MODES:
            ap.error(f"unknown mode {m!r}; one of {', '.join(MODES)}")
    if {"callback", "socket"} & set(modes):
        start_jax()
    for m in modes:
        why = _can_run(m)
        if why and args.mode:
            ap.error(f"{m} cannot run here: {why}")
        if why:
            print(f"\n{m}: skipped ({why})")
            continue
        globals()[f"mode_{m.replace('-', '_')}"](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
