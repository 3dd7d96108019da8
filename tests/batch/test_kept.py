"""Kept batch programs (sixdof_jax/batch/kept.py): a warm run reads its programs back instead
of tracing them, with results bit for bit those of the traced programs; a corrupt, truncated
or foreign file is a clean miss (exported again, replaced)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sixdof_jax.batch import kept
from tests.helpers import FLAT_DROP
from tests.helpers import case_toml as _toml

ROOT = Path(__file__).resolve().parents[2]

_CHILD = textwrap.dedent("""
    import sys
    from pathlib import Path
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import sixdof_jax as sj
    from sixdof_jax.batch import dispersions as D, kept
    from sixdof_jax.montecarlo import chunks
    from sixdof_jax.config import use_compilation_cache

    tmp, case = Path(sys.argv[1]), sj.load_case(sys.argv[2])
    assert len(jax.devices()) == 2
    disp = [D.Dispersion("vehicle.m_kg", "normal", sigma=0.05, relative=True),
            D.Dispersion("atmosphere.rho_scale", "normal", sigma=0.05)]
    run = lambda: chunks.run_chunk(case, disp, 3, 0, 6, size=6)
    exports = []
    real = kept._export
    kept._export = lambda *a: exports.append(1) or real(*a)

    ref = run()                          # traced, nothing kept
    use_compilation_cache(tmp / "jax")
    kept.enable(tmp / "kept")
    first = run()                        # exported and written
    files = {p.name.split("-")[0]: p for p in (tmp / "kept").iterdir()}
    assert set(files) == {"draw", "prepare", "batch", "refine", "reduce"}, sorted(files)
    assert (ref["status"] == 1).all(), ref["status"]  # ground impacts: the refinement ran
    n = len(exports)
    kept._CALLS.clear()                  # as a new process: read back, nothing traced
    warm = run()
    assert len(exports) == n, "a warm run traced a program"
    # damage every file: a flipped byte, a truncation, another program's file, a foreign
    # format; each is a miss, exported again and replaced
    b = bytearray(files["batch"].read_bytes()); b[len(b) // 2] ^= 1
    files["batch"].write_bytes(bytes(b))
    files["prepare"].write_bytes(files["prepare"].read_bytes()[:1000])
    files["refine"].write_bytes(files["reduce"].read_bytes())
    files["reduce"].write_bytes(b"not a kept program")
    kept._CALLS.clear()
    fixed = run()
    assert len(exports) == n + 4, len(exports) - n
    kept._CALLS.clear()
    again = run()
    assert len(exports) == n + 4     # the replaced files read back
    for other in (first, warm, fixed, again):
        assert set(other) == set(ref)
        for k in ref:
            assert np.array_equal(other[k], ref[k], equal_nan=True), k
    print("ok")
""")


@pytest.mark.slow
def test_kept_programs_on_two_devices_are_bit_identical_and_misses_are_clean(tmp_path):
    drop = dict(FLAT_DROP, integration={"dt_s": 1.0, "n_steps": 30})
    case = tmp_path / "drop.toml"
    case.write_text(_toml(drop))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "")
                        + " --xla_force_host_platform_device_count=2").strip()
    out = subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path), str(case)], env=env,
                         capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")


def test_a_program_with_a_callback_runs_as_usual_and_off_is_off(tmp_path, monkeypatch):
    monkeypatch.setitem(kept._STATE, "dir", None)
    f = jax.jit(lambda x: jnp.sin(x) * 2.0)
    x = jnp.linspace(0.0, 1.0, 5)
    assert kept.call("f", f, (x,), "") is not None and not tmp_path.joinpath("k").exists()
    kept.enable(tmp_path / "k")
    np.testing.assert_array_equal(np.asarray(kept.call("f", f, (x,), "")), 2.0 * np.sin(x))
    (path,) = (tmp_path / "k").iterdir()
    key = path.stem.split("-")[1]
    assert kept.read(path, key) is not None and kept.read(path, "0" * 32) is None
    g = jax.jit(lambda x: jax.pure_callback(np.cos, jax.ShapeDtypeStruct(x.shape, x.dtype), x))
    np.testing.assert_array_equal(np.asarray(kept.call("g", g, (x,), "")), np.cos(x))
    assert len(list((tmp_path / "k").iterdir())) == 1  # a callback's program is not kept
    assert kept.static_text((1, "a", None)) == "tuple(1, 'a', None)"
    assert " at 0x" not in kept.static_text(lambda: 0)
