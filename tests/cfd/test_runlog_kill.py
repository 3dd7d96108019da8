"""Kill anywhere: a durable coupled run SIGKILLed at 20 seeded points, resumed each time,
gives the uninterrupted run's log.

The run (anf_drop with some motion, 16 steps in chunks of 2, the stateful lagging backend
served by a thread on 127.0.0.1, its checkpoints on disk) is driven by
tests/montecarlo/kill_anywhere.py: each try is a fresh process that SIGKILLs itself at a seeded
durable write (before it, half-way through it: a real torn write, or just after it); after every
other kill the file written last is cut at a random byte (a torn write of a file system that
reorders). Each try resumes from what the last one left. Expected: every logged row equal to
the uninterrupted run's byte for byte up to its ``diagnostics`` (the lagging backend counts its
own advances there, which a restore from a checkpoint restarts), and the same checkpoint steps.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.helpers import run_kill_plan

pytestmark = pytest.mark.slow


def _rows(run):
    text = (Path(run) / "steps.jsonl").read_bytes().splitlines()
    return [line[:line.index(b',"diagnostics"')] for line in text]


def test_sigkill_anywhere_then_resume_gives_the_uninterrupted_log(tmp_path):
    plan = {"job": "coupled", "seed": 23, "root": str(tmp_path), "kills": 20,
            "max_kill_at": 3, "truncate": True, "n_steps": 16, "chunk": 2}
    res, stderr = run_kill_plan(tmp_path, plan)
    assert "dropped a torn last line" in stderr  # the repairs said so
    ref = _rows(res["ref"])
    assert len(ref) == 17
    ref_ck = [json.loads(x)["step"] for x in
              (Path(res["ref"]) / "checkpoints.jsonl").read_text().splitlines()]
    for run in res["sessions"]:
        assert _rows(run) == ref
        ck = [json.loads(x)["step"] for x in
              (Path(run) / "checkpoints.jsonl").read_text().splitlines()]
        assert sorted(set(ck)) == ref_ck
