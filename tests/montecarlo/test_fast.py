"""The Monte Carlo runner at the batch rate: outcomes reduced in the step loop equal the
reduction of saved samples, the trajectory saved only when asked, balanced chunks, the
command's devices and cache, and a case committed to one device run on two (issue 22)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax import montecarlo as mc
from sixdof_jax.batch import dispersions as D
from sixdof_jax.batch import propagate_batch
from sixdof_jax.cli import main as cli_main
from sixdof_jax.core.integrate import propagate
from sixdof_jax.montecarlo import chunks
from sixdof_jax.montecarlo.outcomes import OUTCOMES, outcomes

ROOT = Path(__file__).resolve().parents[2]


def _short(save_every):
    """siad_2643_mc with 1,330 steps (19.9 ms) and peaks every ``save_every`` steps: the total
    angle of attack oscillates at about 60 Hz, so its peak is inside the run, not at either
    end."""
    case = sj.load_case("siad_2643_mc")
    case = case._replace(n_steps=1330, save_every=save_every)
    return case, D.load_dispersions(case)


@pytest.fixture(scope="module")
def short_mc():
    return _short(7)


def _saved_reduction(case, disp, idx, seed):
    """The outcomes as the runner computed them before: the trajectory saved every
    save_every steps, the peaks searched over those saved samples (outcomes' own code)."""
    targets = tuple(d.target for d in disp if not d.target.startswith("initial."))
    deltas, changes, xb = chunks.dispersed(case, disp, seed, np.asarray(idx))
    axes = chunks._axes(case.model, targets)
    traj = propagate_batch(sj.replace(case.model, changes), xb, model_axes=axes, x0_axes=0,
                           dt=case.dt, n_steps=case.n_steps, save_every=case.save_every,
                           scheme=case.scheme, t0=case.t0, t_final=case.t_final,
                           stop_alt_m=case.stop_alt_m)
    m = sj.replace(case.model, changes)
    out = jax.jit(lambda m, tr: outcomes(m, tr, t0=case.t0, x0_nominal=case.x0,
                                         model_axes=axes))(m, traj)
    return traj, {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.slow
@pytest.mark.parametrize("every", [1, 7])  # 1: the reduction inside the step's own loop
def test_peaks_in_the_loop_equal_the_saved_samples_reduction(every):
    case, disp = _short(every)
    n = 6
    row = mc.run_chunk(case, disp, 4, 0, n)
    traj, ref = _saved_reduction(case, disp, np.arange(n), 4)
    # some peaks are inside the runs: the reduction saw more than the two ends
    assert traj.t.shape == (n, case.n_steps // case.save_every + 1)
    from sixdof_jax.core.airdata import air_data

    alpha_end = np.degrees([float(air_data(case.model, jax.tree.map(lambda v: v[i, -1],
                                                                   traj.x),
                                           traj.t[i, -1], case.model.rates).fc.alpha_t)
                            for i in range(n)])
    assert np.sum(ref["peak_alpha_t_deg"] > alpha_end + 1.0) >= 2  # peaks inside the runs
    same = all(np.array_equal(row[k], ref[k], equal_nan=True) for k, _ in OUTCOMES)
    print(f"\nin-loop vs saved-sample reduction: bit-identical = {same}")
    for k, _ in OUTCOMES:
        np.testing.assert_allclose(row[k], ref[k], rtol=1e-12, atol=1e-12, err_msg=k)
    for k in ("peak_alpha_t_deg", "peak_Q_Pa"):  # a max of the same numbers
        np.testing.assert_array_equal(row[k], ref[k], err_msg=k)


@pytest.mark.slow
def test_save_every_keeps_the_trajectory_and_the_same_outcomes(short_mc):
    case, disp = short_mc
    plain = mc.run(case, disp, n_samples=3, seed=2, progress=False)
    assert plain.trajectories is None
    res = mc.run(case, disp, n_samples=3, seed=2, progress=False, save_every=14)
    for k, _ in OUTCOMES:  # the peaks stay at the case's save_every
        np.testing.assert_array_equal(res.table[k], plain.table[k], err_msg=k)
    tr = res.trajectories
    assert tr["r_I"].shape == (3, case.n_steps // 14 + 1, 3)
    # sample 1 alone, through propagate, saved every 14 steps (one trajectory's program)
    d = D.draw(disp, 2, 1)
    m, x = D.apply(disp, case.model, case.x0, case.t0, d)
    one = propagate(m, x, dt=case.dt, n_steps=case.n_steps, save_every=14, t0=case.t0,
                    scheme=case.scheme, stop_alt_m=case.stop_alt_m)
    np.testing.assert_allclose(tr["t"][1], one.t, rtol=1e-14)
    for k in ("r_I", "v_B", "att", "omega_B"):
        np.testing.assert_allclose(tr[k][1], getattr(one.x, k), rtol=1e-11, atol=1e-12,
                                   err_msg=k)
    np.testing.assert_array_equal(tr["valid"][1], one.valid)
    with pytest.raises(ValueError, match="save_every must be a multiple"):
        mc.run(case, disp, n_samples=3, seed=2, progress=False, save_every=3)


def test_balanced_chunks():
    for n, cap, nd in [(10000, 2048, 2), (10001, 2048, 1), (7, 2048, 1), (4097, 2048, 2),
                       (100, 7, 1), (5, 1, 1)]:
        size = chunks.balanced(n, cap, nd)
        k = math.ceil(n / size)
        assert k == math.ceil(n / cap), (n, cap, nd)  # no more chunks than the cap needs
        assert size <= max(cap, nd) and k * size - n < max(k, nd) + nd, (n, cap, nd, size)
    assert chunks.balanced(10000, 2048, 2) == 2000  # 5 x 2000, not 5 x 2048 padded


def test_cli_options_are_checked(tmp_path, capsys):
    args = ["montecarlo", "siad_2643_mc", "--samples", "2", "--seed", "0", "--no-plots",
            "--no-progress", "--out", str(tmp_path / "o")]
    assert cli_main(args + ["--devices", "0"]) == 2
    assert "--devices must be a positive integer" in capsys.readouterr().err
    assert cli_main(args + ["--devices", str(len(jax.devices()) + 1)]) == 2
    assert "device(s) in this process" in capsys.readouterr().err
    assert cli_main(args + ["--save-every", "2"]) == 2  # does not divide its 1,337 steps
    assert "save_every must be a multiple" in capsys.readouterr().err


def test_host_devices_sets_the_flag_before_jax_starts():
    code = textwrap.dedent("""
        import os, sys
        from sixdof_jax.cli.montecarlo import cores, host_devices
        env = {"XLA_FLAGS": "--xla_cpu_foo=1"}
        assert host_devices(None, env) and env["XLA_FLAGS"].split() == [
            "--xla_cpu_foo=1", f"--xla_force_host_platform_device_count={cores()}"]
        env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=5"}
        assert not host_devices(None, env)  # the user's own count is kept
        assert host_devices(3, env)  # an explicit --devices replaces it
        assert env["XLA_FLAGS"] == "--xla_force_host_platform_device_count=3"
        assert host_devices(2)
        import jax
        assert len(jax.devices()) == 2 and not host_devices(4)  # started: too late
        print("ok")
    """)
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, env=env, cwd=ROOT)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


@pytest.mark.slow
def test_a_case_committed_to_one_device_runs_on_two_with_the_cache_on(tmp_path):
    """The bug of issue 22: with the compilation cache on, a case whose arrays a kept program
    committed to device 0 was refused by the two-device batch ("incompatible devices")."""
    cases = tmp_path / "drop.toml"
    from tests.helpers import FLAT_DROP
    from tests.helpers import case_toml

    cases.write_text(case_toml({**FLAT_DROP, "aero": {"model": "none"}})
                     + '\n[dispersions]\n"initial.v_NED_m_s" = {dist = "normal", '
                       'sigma = [2.0, 0.5, 0.0]}\n')
    local = mc.run(sj.load_case(cases), D.load_dispersions(sj.load_case(cases)),
                   n_samples=6, seed=3, progress=False).table
    code = textwrap.dedent(f"""
        import jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        import sixdof_jax as sj
        from sixdof_jax import montecarlo as mc
        from sixdof_jax.batch.dispersions import load_dispersions
        assert len(jax.devices()) == 2
        case = sj.load_case({str(cases)!r})
        on0 = lambda t: jax.device_put(t, jax.devices()[0])  # as a kept program leaves them
        case = case._replace(model=on0(case.model), x0=on0(case.x0))
        assert case.x0.r_I.committed
        res = mc.run(case, load_dispersions(case), n_samples=6, seed=3, progress=False,
                     compilation_cache={str(tmp_path / "cache")!r})
        assert jax.config.jax_compilation_cache_dir == {str(tmp_path / "cache")!r}
        np.savez({str(tmp_path / "two.npz")!r}, **{{k.replace(":", "_"): v
                                                   for k, v in res.table.items()}})
        print("ok")
    """)
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                        " --xla_force_host_platform_device_count=2").strip()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    assert any((tmp_path / "cache").iterdir())  # the cache was written
    with np.load(tmp_path / "two.npz", allow_pickle=False) as z:
        for k, v in local.items():
            np.testing.assert_allclose(z[k.replace(":", "_")], v, rtol=1e-13, atol=1e-12,
                                       err_msg=k)
