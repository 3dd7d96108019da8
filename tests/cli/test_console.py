"""The ``sixdof`` console entry (``sixdof_jax.cli.console``): its quick exit loses nothing.

The outputs, the printed summary (through a pipe, where an unflushed buffer would be lost)
and the exit status must be those of the ordinary exit (``SIXDOF_JAX_FAST_EXIT=off``), and the
ordinary exit is kept where an exit hook or a thread needs it.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading

import pytest

from sixdof_jax import cli


def _sixdof(args, tmp_path, **env):
    e = dict(os.environ, SIXDOF_JAX_CACHE=str(tmp_path / "cache"), **env)
    return subprocess.run([sys.executable, "-m", "sixdof_jax.cli", *args], env=e,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_quick_exit_keeps_outputs_summary_and_status(tmp_path):
    quick = _sixdof(["run", "anf_drop", "--out", str(tmp_path / "a")], tmp_path)
    plain = _sixdof(["run", "anf_drop", "--out", str(tmp_path / "b")], tmp_path,
                    SIXDOF_JAX_FAST_EXIT="off")
    assert quick.returncode == plain.returncode == 0, quick.stderr + plain.stderr
    def text(out):  # the summary but its timings
        return re.sub(r"[0-9.]+ s wall", "_ s wall", out.replace("/a/", "/b/"))

    assert text(quick.stdout) == text(plain.stdout)  # the whole summary, flushed
    assert "wrote" in quick.stdout.splitlines()[-1]
    assert ((tmp_path / "a" / "trajectory.csv").read_bytes()
            == (tmp_path / "b" / "trajectory.csv").read_bytes())
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert a.pop("wall_time_s") > 0 and b.pop("wall_time_s") > 0
    assert a == b
    bad = _sixdof(["run", "no_such_case", "--out", str(tmp_path / "c")], tmp_path)
    assert bad.returncode == 2 and "no_such_case" in bad.stderr


def test_the_ordinary_exit_is_kept_where_it_matters(monkeypatch):
    for m in ("mpi4py", "coverage", "cProfile", "pytest"):
        monkeypatch.delitem(sys.modules, m, raising=False)
    assert not cli._teardown_needed()
    monkeypatch.setenv("SIXDOF_JAX_FAST_EXIT", "off")
    assert cli._teardown_needed()
    monkeypatch.delenv("SIXDOF_JAX_FAST_EXIT")
    monkeypatch.setitem(sys.modules, "mpi4py", object())  # MPI finalizes in an exit hook
    assert cli._teardown_needed()
    monkeypatch.delitem(sys.modules, "mpi4py")
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait, daemon=False)  # the exit would join it
    worker.start()
    try:
        assert cli._teardown_needed()
    finally:
        stop.set()
        worker.join(5)
    assert not cli._teardown_needed()


def test_a_reader_that_leaves_early_gets_no_traceback(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "sixdof_jax.cli", "cases", "--long"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=dict(os.environ, SIXDOF_JAX_CACHE=str(tmp_path)))
    p.stdout.close()  # gone before the command writes (`| head` once it has its lines)
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 1
    assert "Traceback" not in err and "BrokenPipe" not in err, err
