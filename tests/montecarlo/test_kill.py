"""Kill anywhere: a Monte Carlo run SIGKILLed at 20 seeded points, resumed each time, writes the
uninterrupted run's outputs byte for byte.

12 samples of a drag-free drop in chunks of 2, driven by tests/montecarlo/kill_anywhere.py:
each try is a fresh process that SIGKILLs itself at a seeded durable write (before it,
half-way through it, or just after it); after every other kill the file written last (a chunk,
the manifest, a temporary file, an output) is cut at a random byte. Each try resumes from what
the last one left. Expected: ``samples.csv``, ``statistics.json`` and ``manifest.json`` equal to
the uninterrupted run's, byte for byte.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import FLAT_DROP, case_toml, run_kill_plan

pytestmark = pytest.mark.slow


def test_sigkill_anywhere_then_resume_gives_the_uninterrupted_outputs(tmp_path):
    case = tmp_path / "drop.toml"
    case.write_text(case_toml({**FLAT_DROP, "aero": {"model": "none"}}) +
                    '\n[dispersions]\n"initial.v_NED_m_s" = {dist = "normal", '
                    'sigma = [2.0, 0.5, 0.0]}\n')
    plan = {"job": "mc", "seed": 29, "root": str(tmp_path), "kills": 20, "max_kill_at": 4,
            "truncate": True, "case": str(case), "n_samples": 12, "chunk": 2,
            "cache": str(tmp_path / "jax_cache")}
    res, stderr = run_kill_plan(tmp_path, plan)
    ref = Path(res["ref"])
    for run in map(Path, res["sessions"]):
        for name in ("samples.csv", "statistics.json", "manifest.json"):
            assert (run / name).read_bytes() == (ref / name).read_bytes(), (run, name)
