"""The CLI's persistent compilation cache: where it lives, how it is turned off, and that a
second run loads what the first compiled and writes the same outputs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sixdof_jax._config import CACHE as ENV_VAR
from sixdof_jax._config import cache_dir
from sixdof_jax.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_cache_dir_settings(monkeypatch, tmp_path):
    monkeypatch.delenv(ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "sixdof_jax" / "jax"
    assert cache_dir(enabled=False) is None
    for off in ("off", "OFF", "0", "none", "false"):
        monkeypatch.setenv(ENV_VAR, off)
        assert cache_dir() is None
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"


def test_no_cache_flag_leaves_the_directory_alone(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "cache"))
    # a missing case stops the run after the cache decision, before any compile
    assert main(["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o"),
                 "--no-cache"]) == 2
    assert not (tmp_path / "cache").exists()
    assert "no such file" in capsys.readouterr().err


def _run(case, out, cache):
    env = {**os.environ, ENV_VAR: str(cache),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", "sixdof_jax.cli", "run", case, "--out", str(out)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    return (out / "trajectory.csv").read_text()


@pytest.mark.slow
def test_second_run_loads_the_cache_and_writes_the_same_outputs(tmp_path):
    cache = tmp_path / "cache"
    first = _run("nesc_01", tmp_path / "a", cache)
    # the compiled programs, which the second run reads instead of compiling (cli/_exported.py);
    # the initial state is computed without one
    kept = sorted((cache / "exported").iterdir())
    assert {p.name.split("-")[0] for p in kept} == {"propagate", "table"}
    before = {p: p.stat().st_mtime_ns for p in cache.rglob("*")}
    second = _run("nesc_01", tmp_path / "b", cache)
    assert second == first
    # nothing new to compile for the same case: no file written or rewritten
    assert {p: p.stat().st_mtime_ns for p in cache.rglob("*")} == before
    # the kept programs are not in JAX's own cache (an executable that it read back would be
    # kept without its code): with their files gone, a run compiles them afresh and keeps
    # them, and the next run reads those
    assert not [p for p in cache.iterdir() if "propagate" in p.name or "table" in p.name]
    for p in kept:
        p.unlink()
    assert _run("nesc_01", tmp_path / "c", cache) == first
    again = sorted((cache / "exported").iterdir())
    assert {p.name for p in again} == {p.name for p in kept}
    before = {p: p.stat().st_mtime_ns for p in again}
    assert _run("nesc_01", tmp_path / "d", cache) == first
    assert {p: p.stat().st_mtime_ns for p in again} == before
