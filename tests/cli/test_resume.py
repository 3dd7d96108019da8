"""``sixdof run CASE --oracle tcp://... --resume DIR`` refuses what would mix two runs.

The server is the ANF surrogate served by a thread on 127.0.0.1 (stateless: a resume replays
the whole log from step 0). One short uninterrupted run is the reference; each test copies its
log, damages or mismatches it the way the audit of issue 23 did, and resumes through the
command line. Expected: a one-line error and exit status 1 with the log untouched (another
case, an edited row, a damaged middle line, a row without ``step``), or a resume that
reproduces the reference byte for byte (an empty log, a torn last line, cut with a message).
"""

from __future__ import annotations

import json
import shutil

import pytest

from sixdof_jax.cfd.runlog import REPLAY_RTOL, RUN_FILE, STEPS_FILE
from sixdof_jax.cli import main as cli_main
from sixdof_jax.io.case import case_path
from tests.wire.helpers import serve

N, CHUNK = 12, 4


def _case_text(**repl):
    text = case_path("anf_drop").read_text().replace("n_steps = 200", f"n_steps = {N}")
    for old, new in repl.items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """``(server address, case file, the reference run's directory)``."""
    server, _ = serve("anf")
    d = tmp_path_factory.mktemp("ref")
    case = d / "case.toml"
    case.write_text(_case_text())
    addr = f"tcp://127.0.0.1:{server.address[1]}"
    rc = cli_main(["run", str(case), "--out", str(d / "out"), "--no-cache", "--oracle", addr,
                   "--chunk-steps", str(CHUNK), "--oracle-timeout", "20"])
    assert rc == 0
    yield addr, case, d / "out" / "coupled"
    server.stop()


def _resume(ref, tmp_path, case=None, damage=None):
    """Copy the reference log, damage it, resume it: ``(rc, stderr lines, log before, run)``."""
    addr, ref_case, ref_run = ref
    run = tmp_path / "run"
    shutil.copytree(ref_run, run)
    if damage is not None:
        damage(run / STEPS_FILE)
    before = (run / STEPS_FILE).read_bytes()
    rc = cli_main(["run", str(case or ref_case), "--out", str(tmp_path / "out"), "--no-cache",
                   "--oracle", addr, "--chunk-steps", str(CHUNK), "--oracle-timeout", "20",
                   "--resume", str(run)])
    return rc, before, run


def _err_lines(capsys):
    return [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def _edit_row(path, i, edit):
    lines = path.read_text().splitlines()
    row = json.loads(lines[i])
    edit(row)
    lines[i] = json.dumps(row, separators=(",", ":"))
    path.write_text("\n".join(lines) + "\n")


def test_run_json_holds_the_fingerprint_parts(ref):
    saved = json.loads((ref[2] / RUN_FILE).read_text())
    assert sorted(saved["fingerprint"]["parts"]) == ["coupling", "integration", "model",
                                                     "oracle", "x0"]
    assert len(saved["fingerprint"]["sha256"]) == 64


@pytest.mark.parametrize("repl, part", [
    ({'use = "anf"                 #': 'use = "anf"\nm_kg = 3.176  #'}, "model"),  # twice the mass
    ({"v_NED_m_s = [680.587976052178, 0.0, 0.0]": "v_NED_m_s = [680.6, 0.0, 0.0]"}, "x0"),
])
def test_resume_with_another_case_is_refused_naming_the_part(ref, tmp_path, capsys, repl, part):
    other = tmp_path / "other.toml"
    other.write_text(_case_text(**repl))
    capsys.readouterr()
    rc, before, run = _resume(ref, tmp_path, case=other)
    err = _err_lines(capsys)
    assert rc == 1
    assert len(err) == 1 and "it logs another run" in err[0] and f"differs in {part}" in err[0]
    assert (run / STEPS_FILE).read_bytes() == before


def test_a_replay_that_differs_from_the_log_is_an_error_and_the_log_is_kept(ref, tmp_path,
                                                                             capsys):
    def move_5_m(path):  # the audit's edit: a logged row moved by 5 m
        _edit_row(path, 5, lambda r: r["r_I"].__setitem__(0, r["r_I"][0] + 5.0))

    capsys.readouterr()
    rc, before, run = _resume(ref, tmp_path, damage=move_5_m)
    err = _err_lines(capsys)
    assert rc == 1
    assert len(err) == 1 and "replay of step 5 differs from the log by 5 in r_I" in err[0]
    assert f"tolerance {REPLAY_RTOL:g}" in err[0]
    assert (run / STEPS_FILE).read_bytes() == before
    assert not (tmp_path / "out" / "trajectory.csv").exists()


def test_a_replay_within_round_off_is_accepted(ref, tmp_path, capsys):
    # 1e-12 m on a 30 m position: a libm difference of another machine, far below tolerance
    rc, before, run = _resume(ref, tmp_path, damage=lambda p: _edit_row(
        p, 5, lambda r: r["r_I"].__setitem__(0, r["r_I"][0] * (1 + 1e-12))))
    assert rc == 0, capsys.readouterr().err


def test_a_resume_of_an_empty_log_starts_from_step_0(ref, tmp_path, capsys):
    rc, before, run = _resume(ref, tmp_path, damage=lambda p: p.write_bytes(b""))
    assert rc == 0, capsys.readouterr().err
    assert before == b""
    assert (run / STEPS_FILE).read_bytes() == (ref[2] / STEPS_FILE).read_bytes()


def test_a_torn_last_line_is_cut_with_a_message_and_the_run_reproduced(ref, tmp_path, capsys):
    full = (ref[2] / STEPS_FILE).read_bytes()
    cut = full.rstrip(b"\n").rfind(b"\n") + 1 + 40  # 40 bytes into the last line
    capsys.readouterr()
    rc, before, run = _resume(ref, tmp_path, damage=lambda p: p.write_bytes(full[:cut]))
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "dropped a torn last line (40 bytes after line 12" in err
    assert (run / STEPS_FILE).read_bytes() == full


def test_a_damaged_middle_line_is_an_error_naming_it_not_a_truncation(ref, tmp_path, capsys):
    def garble(path):
        lines = path.read_bytes().split(b"\n")
        lines[3] = lines[3][:30] + b"#" + lines[3][31:]
        path.write_bytes(b"\n".join(lines))

    capsys.readouterr()
    rc, before, run = _resume(ref, tmp_path, damage=garble)
    err = _err_lines(capsys)
    assert rc == 1
    assert len(err) == 1 and f"{STEPS_FILE}' line 4 of {N + 1} is not a JSON object" in err[0]
    assert (run / STEPS_FILE).read_bytes() == before  # nothing cut


def test_a_row_without_step_is_a_one_line_error(ref, tmp_path, capsys):
    capsys.readouterr()
    rc, before, run = _resume(ref, tmp_path,
                              damage=lambda p: _edit_row(p, 2, lambda r: r.pop("step")))
    err = _err_lines(capsys)
    assert rc == 1
    assert len(err) == 1 and "line 3 of 13 is a row without step" in err[0]
    assert (run / STEPS_FILE).read_bytes() == before
