"""The cross-code verification's behaviour (benchmarks/verify_openfoam.py, docs/openfoam.md):
our propagator driving OpenFOAM through the socket (a) against OpenFOAM's own
``sixDoFRigidBodyMotion`` flying the same body on the same grid and flow (b). The two differ
by the coupling (loads frozen over Δt = k Δt_fs against a rigid-body update every flow step),
so the difference must shrink as Δt does: here k = 40 and k = 20 over 0.4 ms of flight."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from tests.openfoam.helpers import openfoam_or_skip

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


def _verify_module():
    spec = importlib.util.spec_from_file_location("verify_openfoam",
                                                  ROOT / "benchmarks" / "verify_openfoam.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_difference_to_openfoams_own_6dof_shrinks_with_the_time_step(tmp_path):
    openfoam_or_skip()
    v = _verify_module()
    from sixdof_jax.io import load_case

    base = ROOT / "sixdof_jax" / "data" / "cases" / "openfoam_diamond.toml"
    worst = {}
    for k in (40, 20):
        n = int(round(4e-4 / (k * 2e-6)))
        text = v.case_text(base, k=k, n_steps=n, freeze="coefficients", dt_fs=2e-6)
        log = v.run_a(tmp_path / f"k{k}", text)
        case = load_case(tmp_path / f"k{k}" / "case.toml")
        _, r_a, R_a = v.poses_a(case, log)
        r_b, R_b, _ = v.run_b(tmp_path / f"k{k}_b", case, k, n)
        assert len(r_a) == len(r_b) == n
        dr = np.linalg.norm(r_a - r_b, axis=1)
        dq = v.angle(R_a, R_b)
        # both moved (the comparison is of two motions, not of two bodies at rest)
        assert np.linalg.norm(r_b[-1] - r_b[0]) > 1e-4 and abs(dq[0]) < 1e-12
        worst[k] = (dr.max(), dq.max())
        print(f"\nk = {k}: max |dr| = {dr.max():.3e} m, max dtheta = {dq.max():.3e} rad")
    assert worst[20][0] < 0.8 * worst[40][0]
    assert worst[20][1] < 0.8 * worst[40][1]
