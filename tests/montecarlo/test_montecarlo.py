"""The Monte Carlo runner: batch equals loop, a bad sample flagged alone, reproducibility
across chunk sizes, devices and Dask, statistics at the 1/sqrt(N) rate on a closed form,
streaming to disk and resume, the CLI."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax import montecarlo as mc
from sixdof_jax._pytree import pytree_dataclass
from sixdof_jax.aero.base import ok as _ok
from sixdof_jax.batch import dispersions as D
from sixdof_jax.core.integrate import propagate
from sixdof_jax.montecarlo import runner
from tests.helpers import FLAT_DROP
from tests.helpers import case_toml as _toml

G0 = 9.80665
ROOT = Path(__file__).resolve().parents[2]
H0, U0 = 1000.0, 50.0
T_FALL = math.sqrt(2 * H0 / G0)

# drag-free drop, one 100 s step: the Hermite impact is exact (tests/core/test_impact.py)
DROP = {**FLAT_DROP, "aero": {"model": "none"}}
SIG_N, SIG_E = 2.0, 0.5
DROP_DISP = [D.Dispersion("initial.v_NED_m_s", "normal", sigma=[SIG_N, SIG_E, 0.0])]


@pytest.fixture(scope="module")
def drop_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("case") / "drop.toml"
    p.write_text(_toml(DROP) + '\n[dispersions]\n"initial.v_NED_m_s" = {dist = "normal", '
                 f'sigma = [{SIG_N}, {SIG_E}, 0.0]}}\n')
    return p


@pytest.fixture(scope="module")
def drop_case(drop_file):
    return sj.load_case(drop_file)


@pytree_dataclass
class SqrtDrag:
    """Test-local aero: C_D = sqrt(k), NaN for k < 0 (a dispersed input that breaks a run)."""

    k: jax.Array

    def __call__(self, fc, ctx):
        cb = jnp.cos(fc.beta)
        u, v, w = jnp.cos(fc.alpha) * cb, jnp.sin(fc.beta), jnp.sin(fc.alpha) * cb
        z = 0.0 * u
        return _ok(jnp.sqrt(self.k) * jnp.stack([u, -v, w, z, z, z]))


def test_batch_equals_loop_and_a_bad_sample_is_flagged_alone():
    base = sj.parse_case({**DROP, "integration": {"dt_s": 0.5, "n_steps": 40}})
    case = base._replace(model=base.model.replace("aero", SqrtDrag(k=jnp.asarray(0.09))))
    disp = [D.Dispersion("aero.k", "normal", sigma=0.1),  # k < 0 in about 18 % of samples
            D.Dispersion("vehicle.m_kg", "uniform", lo=-0.2, hi=0.2, relative=True),
            D.Dispersion("initial.v_NED_m_s", "normal", sigma=[3.0, 1.0, 2.0])]
    n = 12
    row = mc.run_chunk(case, disp, 5, 0, n)
    k = float(case.model.aero.k) + row["d:aero.k"]
    bad = k < 0
    assert 0 < bad.sum() < n, "the seed must give both kinds of sample"
    np.testing.assert_array_equal(row["bad"].astype(bool), bad)
    assert np.all(row["status"][bad] == sj.NONFINITE)
    for i in range(n):  # each sample alone, unbatched
        m, x = D.apply(disp, case.model, case.x0, 0.0, D.draw(disp, 5, i))
        tr = propagate(m, x, dt=case.dt, n_steps=case.n_steps)
        assert int(tr.status) == int(row["status"][i])
        if bad[i]:
            continue
        assert tr.event == sj.GROUND_IMPACT
        np.testing.assert_allclose(row["impact_t_s"][i], float(tr.t_event), rtol=1e-13)
        np.testing.assert_allclose([row["impact_north_m"][i], row["impact_east_m"][i]],
                                   np.asarray(tr.x_event.r_I[:2]), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(row["final_speed_m_s"][i],
                                   float(jnp.linalg.norm(tr.x_event.v_B)), rtol=1e-12)


def test_statistics_converge_at_the_inverse_sqrt_rate(drop_case):
    # Impact point of a drag-free fall: north = (U0 + dv_N) T, east = dv_E T with
    # T = sqrt(2 h0/g): mean (U0 T, 0), standard deviations (sig_N T, sig_E T).
    groups, n_max = 8, 4096
    res = mc.run(drop_case, DROP_DISP, n_samples=groups * n_max, seed=11, chunk=2048,
                 progress=False)
    north = res.table["impact_north_m"].reshape(groups, n_max)  # disjoint sample sets
    np.testing.assert_allclose(north, (U0 + res.table["d:initial.v_NED_m_s[0]"].reshape(
        groups, n_max)) * T_FALL, rtol=1e-12)
    Ns = np.array([64, 256, 1024, 4096])
    err_m = [np.mean(np.abs(north[:, :n].mean(axis=1) - U0 * T_FALL)) for n in Ns]
    err_s = [np.mean(np.abs(north[:, :n].std(axis=1, ddof=1) - SIG_N * T_FALL)) for n in Ns]
    rate_m = np.polyfit(np.log(Ns), np.log(err_m), 1)[0]
    rate_s = np.polyfit(np.log(Ns), np.log(err_s), 1)[0]
    print(f"\nmean error {err_m} -> rate N^{rate_m:.3f}; std error {err_s} -> "
          f"rate N^{rate_s:.3f} (expected -0.5)")
    assert -0.75 < rate_m < -0.25 and -0.75 < rate_s < -0.25
    # and the level: E|mean error| = sqrt(2/pi) sigma/sqrt(N) for a normal mean
    level = np.array(err_m) / (math.sqrt(2 / math.pi) * SIG_N * T_FALL / np.sqrt(Ns))
    assert np.all((level > 0.3) & (level < 2.5)), level
    st = res.stats
    c = st["columns"]["impact_east_m"]
    N = groups * n_max
    assert abs(c["mean"]) < 4 * SIG_E * T_FALL / math.sqrt(N)
    assert abs(c["std"] / (SIG_E * T_FALL) - 1) < 4 / math.sqrt(2 * N)
    from scipy.stats import norm  # the percentiles: the normal's quantiles, within 4 sigma of
    for p, v in c["percentiles"].items():  # a sample quantile (sqrt(q(1-q)/N) / pdf)
        q = float(p) / 100
        spread = math.sqrt(q * (1 - q) / N) / norm.pdf(norm.ppf(q))
        assert abs(v / (SIG_E * T_FALL) - norm.ppf(q)) < 4 * spread, (p, v)
    # the p ellipse holds a fraction p of the points (binomial spread ~0.002 at N = 32768)
    xy = np.stack([res.table["impact_north_m"], res.table["impact_east_m"]], axis=1)
    for e in st["footprint"]["ellipses"]:
        d = xy - np.array(e["center"])
        inside = np.einsum("ni,ij,nj->n", d, np.linalg.inv(e["covariance"]), d) <= e["k"] ** 2
        assert abs(inside.mean() - e["p"]) < 0.01
        assert e["semi_major"] == pytest.approx(e["k"] * SIG_N * T_FALL, rel=0.03)
        assert e["semi_minor"] == pytest.approx(e["k"] * SIG_E * T_FALL, rel=0.03)


def test_chunk_sizes_give_the_same_samples(drop_case):
    a = mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=12, progress=False).table
    b = mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=5, progress=False).table
    same = all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    print(f"\nchunk 12 vs 5: bit-identical = {same}")
    for k in a:  # round-off at most (a different batch may vectorize differently)
        np.testing.assert_allclose(a[k], b[k], rtol=1e-13, atol=1e-12, err_msg=k)


def test_stream_to_disk_interrupt_and_resume(drop_case, tmp_path, monkeypatch):
    full = mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=5, progress=False).table
    out = tmp_path / "mc"
    real = runner.start_chunk  # the name the runner calls

    def dies_on_the_third(case, disp, seed, start, stop, **kw):
        if start >= 10:
            raise KeyboardInterrupt
        return real(case, disp, seed, start, stop, **kw)

    monkeypatch.setattr(runner, "start_chunk", dies_on_the_third)
    with pytest.raises(KeyboardInterrupt):
        mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=5, out_dir=out,
               progress=False)
    man = json.loads((out / "manifest.json").read_text())
    assert man["chunks_done"] == [0, 1]
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["chunk_00000.npz",
                                                                  "chunk_00001.npz"]
    with pytest.raises(ValueError, match="resume"):
        mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=5, out_dir=out,
               progress=False)
    with pytest.raises(ValueError, match="seed"):
        mc.run(drop_case, DROP_DISP, n_samples=12, seed=4, chunk=5, out_dir=out,
               resume=True, progress=False)
    monkeypatch.setattr(runner, "start_chunk", real)
    res = mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=5, out_dir=out,
                 resume=True, progress=False, plots=True)
    for k in full:
        np.testing.assert_array_equal(res.table[k], full[k])
    assert json.loads((out / "manifest.json").read_text())["chunks_done"] == [0, 1, 2]
    lines = (out / "samples.csv").read_text().splitlines()
    assert len(lines) == 13 and lines[0].startswith("sample,d:initial.v_NED_m_s[0]")
    st = json.loads((out / "statistics.json").read_text())
    assert st["n_samples"] == 12 and st["footprint"]["of"] == "impact"
    assert (out / "footprint.png").stat().st_size > 0
    assert (out / "histograms.png").stat().st_size > 0


def test_cli_runs_a_case_file(drop_file, tmp_path, capsys):
    from sixdof_jax.cli import main

    rc = main(["montecarlo", str(drop_file), "--samples", "12", "--seed", "3", "--out",
               str(tmp_path / "o"), "--chunk", "5", "--no-progress", "--no-plots"])
    assert rc == 0, capsys.readouterr().err
    assert "12 samples" in capsys.readouterr().out
    assert (tmp_path / "o" / "samples.csv").exists()
    rc = main(["montecarlo", "nesc_01", "--samples", "4", "--seed", "1", "--out",
               str(tmp_path / "p")])
    assert rc == 2 and "no [dispersions] table" in capsys.readouterr().err
    rc = main(["montecarlo", str(drop_file), "--samples", "0", "--seed", "1", "--out",
               str(tmp_path / "p")])
    assert rc == 2 and "--samples" in capsys.readouterr().err


@pytest.mark.slow
def test_dask_local_cluster_gives_the_local_results(drop_case):
    distributed = pytest.importorskip("distributed")
    local = mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=5, progress=False).table
    # a real scheduler and worker on loopback TCP (in this process: threads, not forks)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1", scheduler_port=0,
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=5, progress=False,
                     scheduler=cluster.scheduler_address, timeout_s=300)
    for k in local:  # the same program on the same inputs: bit for bit
        np.testing.assert_array_equal(res.table[k], local[k], err_msg=k)


@pytest.mark.slow
def test_two_host_devices_give_the_one_device_results(drop_case, tmp_path):
    local = mc.run(drop_case, DROP_DISP, n_samples=12, seed=3, chunk=6, progress=False).table
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        import jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        import sixdof_jax as sj
        from sixdof_jax import montecarlo as mc
        from sixdof_jax.batch.dispersions import load_dispersions
        assert len(jax.devices()) == 2
        case = sj.load_case({str(drop_case.path)!r})
        res = mc.run(case, load_dispersions(case), n_samples=12, seed=3, chunk=6,
                     progress=False)
        np.savez({str(tmp_path / "two.npz")!r}, **{{k.replace(":", "_"): v
                                                   for k, v in res.table.items()}})
        print("ok")
    """)
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                        " --xla_force_host_platform_device_count=2").strip()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    with np.load(tmp_path / "two.npz", allow_pickle=False) as z:
        two = {k: z[k] for k in z.files}
    same = all(np.array_equal(two[k.replace(":", "_")], v, equal_nan=True)
               for k, v in local.items())
    print(f"\n2 devices vs 1: bit-identical = {same}")
    for k, v in local.items():
        np.testing.assert_allclose(two[k.replace(":", "_")], v, rtol=1e-13, atol=1e-12,
                                   err_msg=k)
