"""A coupled run's own outputs (issue 25, item 5): jets.csv (plenum pressure, PR, TR, thrust
per substep) against the closed forms of the plenum ramp (eq. 25), the ratios (26)-(27) and
the choked nozzle, and the optional cfd_pose.csv."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # a coupled run (the driver's compile): ~20-50 s

P_INF, T_INF = 101325.0, 288.15          # anf_rcs_pulse's constant air
GAMMA, A_T, P0_REF, T0_REF = 1.4, 2.0e-6, 2.0e6, 300.0
K_UP, K_DOWN, DT, K = 1.0e9, 2.0e9, 4.4079e-4, 4
D_B = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def rcs_run(tmp_path_factory):
    from sixdof_jax.cli import main

    out = tmp_path_factory.mktemp("rcs")
    assert main(["run", "anf_rcs_pulse", "--out", str(out), "--cfd-pose", "--no-cache"]) == 0
    read = lambda f: np.genfromtxt(out / f, delimiter=",", names=True)  # noqa: E731
    return read("jets.csv"), read("cfd_pose.csv"), read("trajectory.csv")


def _choked_thrust(p0, p_inf):
    """Sonic throat, exit pressure p0 (2/(g+1))^(g/(g-1)): A_t (p0 pi_c (1 + g) - p_inf)."""
    pi_c = (2.0 / (GAMMA + 1.0)) ** (GAMMA / (GAMMA - 1.0))
    return np.where(p0 * pi_c >= p_inf, A_T * (p0 * pi_c * (1 + GAMMA) - p_inf), np.nan)


def test_jets_csv_ratios_ramp_and_thrust(rcs_run):
    jets, _, traj = rcs_run
    n_req = len(traj)
    assert len(jets) == n_req * K
    np.testing.assert_array_equal(jets["substep"], np.tile(np.arange(1, K + 1), n_req))
    p0 = jets["p0_0_Pa"]
    np.testing.assert_allclose(jets["PR_0"], p0 / P_INF, rtol=1e-13)
    np.testing.assert_allclose(jets["TR_0"], np.where(p0 > P_INF * (1 + 1e-12),
                                                      T0_REF / T_INF, jets["TR_0"]), rtol=1e-13)
    # eq. 25: the plenum slews at most k_up (k_down) per substep of dt/k, and it does reach
    # the rated pressure: the ramp up at exactly the rate limit until it is there
    dp = np.diff(p0)
    dt_fs = DT / K
    assert dp.max() <= K_UP * dt_fs * (1 + 1e-12) and dp.min() >= -K_DOWN * dt_fs * (1 + 1e-12)
    assert p0.max() == pytest.approx(P0_REF, rel=1e-12)
    rising = (dp > 0) & (p0[1:] < P0_REF)
    assert rising.sum() >= 10
    np.testing.assert_allclose(dp[rising], K_UP * dt_fs, rtol=1e-9)
    # the thrust: the choked nozzle while choked, zero at ambient
    F = jets["thrust_0_N"]
    choked = p0 * (2 / (GAMMA + 1)) ** (GAMMA / (GAMMA - 1)) >= P_INF
    np.testing.assert_allclose(F[choked], _choked_thrust(p0[choked], P_INF), rtol=1e-12)
    assert F[choked].max() == pytest.approx(
        A_T * (P0_REF * (2 / 2.4) ** 3.5 * 2.4 - P_INF), rel=1e-12)  # ~4.9 N
    np.testing.assert_array_equal(F[p0 <= P_INF], 0.0)
    # the load held over the step: the last substep's thrust, along -d_B
    last = jets["substep"] == K
    np.testing.assert_allclose(jets["F_jet_z_B_N"][last], -F[last] * D_B[2], rtol=1e-12,
                               atol=1e-15)
    # times: substep j of request n at t_n - dt + j dt/k (the start request all at t_0)
    t_req = np.repeat(traj["t_s"], K)
    want = t_req - DT + DT * jets["substep"] / K
    want[:K] = traj["t_s"][0]
    np.testing.assert_allclose(jets["t_s"], want, atol=1e-15)
    assert jets["forced"][: 8 * K].all() and not jets["forced"][8 * K:].any()


def test_cfd_pose_csv_is_a_rigid_transform_per_substep(rcs_run):
    _, pose, traj = rcs_run
    assert len(pose) == len(traj) * K
    R = np.stack([[pose[f"T_{r}{c}"] for c in range(3)] for r in range(3)]).transpose(2, 0, 1)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R),
                               np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # the grid pitches with the body: the rotation angle about y changes over the run
    ang = np.degrees(np.arctan2(pose["T_02"], pose["T_00"]))
    assert np.ptp(ang) > 0.1


def test_cfd_pose_on_a_plain_case_is_refused_politely(tmp_path, capsys):
    from sixdof_jax.cli import main

    assert main(["run", "anf_drop", "--out", str(tmp_path), "--cfd-pose", "--no-cache"]) == 0
    assert "--cfd-pose" in capsys.readouterr().err
    assert not (tmp_path / "cfd_pose.csv").exists()
