"""Monte Carlo resume trusts only what belongs to the run: an edited case under the same name is
refused naming the part that differs; a truncated chunk or one of another run is recomputed
with a message, not a ``BadZipFile``; every replaced file is fsync'd before its rename and its
directory after it.

The case is a drag-free drop on a flat Earth (one 100 s step, the Hermite impact exact), its
initial velocity dispersed; three chunks of 4 samples.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax import montecarlo as mc
from sixdof_jax.batch.dispersions import load_dispersions
from sixdof_jax.montecarlo import runner
from tests.helpers import FLAT_DROP, case_toml

DISP = ('\n[dispersions]\n"initial.v_NED_m_s" = {dist = "normal", sigma = [2.0, 0.5, 0.0]}\n')
N, CHUNK, SEED = 12, 4, 3


def _case(tmp_path, m_kg=None, name="drop"):
    data = {**FLAT_DROP, "aero": {"model": "none"}}
    if m_kg is not None:
        data["vehicle"] = {**data["vehicle"], "m_kg": m_kg}
    d = tmp_path / f"case_{m_kg}"
    d.mkdir(exist_ok=True)
    p = d / f"{name}.toml"
    p.write_text(case_toml(data) + DISP)
    case = sj.load_case(p)
    return case, load_dispersions(case)


def _run(case, disp, out, **kw):
    return mc.run(case, disp, n_samples=N, seed=SEED, chunk=CHUNK, out_dir=out, progress=False,
                  **kw)


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    d = tmp_path_factory.mktemp("full")
    case, disp = _case(d)
    _run(case, disp, d / "mc")
    return d / "mc"


def _interrupted(tmp_path, case, disp, monkeypatch, n_chunks=2):
    """A run stopped after ``n_chunks`` chunks (as a crash would)."""
    real = runner.start_chunk

    def stop(case, disp, seed, start, stop, **kw):
        if start >= n_chunks * CHUNK:
            raise KeyboardInterrupt
        return real(case, disp, seed, start, stop, **kw)

    monkeypatch.setattr(runner, "start_chunk", stop)
    with pytest.raises(KeyboardInterrupt):
        _run(case, disp, tmp_path / "mc")
    monkeypatch.setattr(runner, "start_chunk", real)
    return tmp_path / "mc"


def test_resume_with_an_edited_case_of_the_same_name_is_refused(tmp_path, monkeypatch):
    case, disp = _case(tmp_path)
    out = _interrupted(tmp_path, case, disp, monkeypatch)
    edited, _ = _case(tmp_path, m_kg=2 * float(case.model.vehicle.m_kg))
    assert edited.name == case.name
    with pytest.raises(ValueError, match=r"case 'drop' is not the one of .*manifest.json: it "
                                         r"differs in model \(.*m_kg"):
        _run(edited, disp, out, resume=True)
    assert json.loads((out / "manifest.json").read_text())["chunks_done"] == [0, 1]
    assert not (out / "samples.csv").exists()


def test_cli_resume_with_an_edited_case_is_a_one_line_error(tmp_path, capsys):
    from sixdof_jax.cli import main

    case, _ = _case(tmp_path)
    out = tmp_path / "o"
    args = ["--samples", "4", "--seed", "1", "--out", str(out), "--chunk", "2",
            "--no-progress", "--no-plots"]
    assert main(["montecarlo", case.path] + args) == 0
    edited, _ = _case(tmp_path, m_kg=3.0)
    capsys.readouterr()
    assert main(["montecarlo", edited.path, "--resume"] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "differs in model" in err[0]


def _same_outputs(out, full):
    for name in ("samples.csv", "statistics.json", "manifest.json"):
        a, b = (out / name).read_bytes(), (full / name).read_bytes()
        if name == "manifest.json":  # the case file's path differs
            a, b = (json.loads(x) for x in (a, b))
            a.pop("case_file"), b.pop("case_file")
        assert a == b, name


def test_a_truncated_chunk_is_recomputed_with_a_message(tmp_path, monkeypatch, capsys, full):
    case, disp = _case(tmp_path)
    out = _interrupted(tmp_path, case, disp, monkeypatch)
    f = out / "chunks" / "chunk_00001.npz"
    f.write_bytes(f.read_bytes()[:300])  # a torn write
    capsys.readouterr()
    _run(case, disp, out, resume=True)
    err = capsys.readouterr().err
    assert "chunk_00001.npz: not a whole chunk file (BadZipFile" in err and "recomputing" in err
    _same_outputs(out, full)


def test_a_chunk_of_another_run_is_recomputed(tmp_path, monkeypatch, capsys, full):
    case, disp = _case(tmp_path)
    out = _interrupted(tmp_path, case, disp, monkeypatch)
    other, _ = _case(tmp_path, m_kg=3.0)  # a chunk file copied from another run's directory
    mc.run(other, disp, n_samples=N, seed=SEED, chunk=CHUNK, out_dir=tmp_path / "other",
           progress=False)
    (out / "chunks" / "chunk_00000.npz").write_bytes(
        (tmp_path / "other" / "chunks" / "chunk_00000.npz").read_bytes())
    capsys.readouterr()
    _run(case, disp, out, resume=True)
    assert "written by another run" in capsys.readouterr().err
    _same_outputs(out, full)


def test_replaced_files_are_fsynced_before_the_rename_and_the_directory_after(tmp_path,
                                                                              monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.path.realpath(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def replace(a, b):
        events.append(("replace", os.path.realpath(str(b))))
        return real_replace(a, b)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    case, disp = _case(tmp_path)
    out = tmp_path / "mc"
    _run(case, disp, out)
    for name in ("manifest.json", "chunks/chunk_00002.npz", "samples.csv", "statistics.json"):
        p = os.path.realpath(out / name)
        i = max(j for j, e in enumerate(events) if e == ("replace", p))
        assert events[i - 1] == ("fsync", p + ".tmp"), name  # the data, before the rename
        assert events[i + 1] == ("fsync", os.path.dirname(p)), name  # the rename, after it
    np.testing.assert_array_equal(mc.load_chunk(out / "chunks" / "chunk_00002.npz")["sample"],
                                  np.arange(8, 12))
