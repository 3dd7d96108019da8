"""A run whose saved trajectory cannot fit in memory is refused before compiling
(sixdof_jax/core/memory.py), on values only; the available memory is read as documented.

Sizes are closed forms: a sample is the state's 13 doubles, t, six coefficients (8 bytes
each), the int32 status and the bool flag: 13 * 8 + 8 + 48 + 4 + 1 = 165 bytes.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import pytest

import sixdof_jax  # noqa: F401
from sixdof_jax.aero import NoAero
from sixdof_jax.batch import propagate_batch
from sixdof_jax.core import memory
from sixdof_jax.core.integrate import MAX_STEPS, propagate
from sixdof_jax.env.kinematics import initial_state
from tests.helpers import flat_model

MODEL = flat_model(NoAero())


def _x0():
    return initial_state(MODEL.planet, lat=0.0, lon=0.0, alt=1000.0, v_NED=[300.0, 0.0, 0.0],
                         euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])


def test_sample_size_is_the_state_and_the_per_sample_fields():
    assert memory.sample_bytes(_x0()) == 165
    xb = jax.tree.map(lambda a: jnp.broadcast_to(a, (7,) + a.shape), _x0())
    assert memory.sample_bytes(xb, batch_ndim=1) == 165


def test_check_refuses_past_the_fraction_and_says_what_to_do():
    GB = 10**9
    # 1e8 steps: 100000001 samples x 165 B = 16.5 GB > 0.4 x 8 GB
    with pytest.raises(ValueError) as e:
        memory.check_saved_size(10**8, 1, 165, available=8 * GB)
    msg = str(e.value)
    for words in ("n_steps=100000000", "100000001 samples of 165 bytes = 16.5 GB", "8 GB",
                  "save_every", "--chunk-steps"):
        assert words in msg
    # about 0.4 x 8e9 / 165 = 19393939 samples fit: save_every >= ceil(1e8 / 19393938) = 6
    assert "save_every (keep every N-th state; here to >= 6)" in msg
    assert "\n" not in msg
    memory.check_saved_size(10**8, 6, 165, available=8 * GB)  # 16666668 samples: 2.75 GB
    # a batch: the members multiply, and the message names Monte Carlo's chunks
    memory.check_saved_size(1000, 1, 165, batch=4, available=int(2.5 * 1001 * 165 * 4))
    with pytest.raises(ValueError, match=r"4 trajectories of 1001 samples.*--chunk"):
        memory.check_saved_size(1000, 1, 165, batch=4, available=2 * 1001 * 165 * 4)


def test_unknown_memory_refuses_nothing(monkeypatch):
    monkeypatch.setattr(memory, "available_bytes", lambda: None)
    memory.check_saved_size(10**9, 1, 165)


def test_available_memory_readings(tmp_path):
    (tmp_path / "meminfo").write_text("MemTotal:  32000000 kB\nMemFree:   1000 kB\n"
                                      "MemAvailable:   12345678 kB\n")
    assert memory._meminfo_available(tmp_path / "meminfo") == 12345678 * 1024
    assert memory._meminfo_available(tmp_path / "missing") is None
    cg = tmp_path / "cg"
    cg.mkdir()
    (cg / "memory.max").write_text("4294967296\n")
    (cg / "memory.current").write_text("1073741824\n")
    assert memory._cgroup_room(cg) == 3 * 2**30
    (cg / "memory.max").write_text("max\n")
    assert memory._cgroup_room(cg) is None
    got = memory.available_bytes()  # this machine: a reading, not nothing (Linux CI)
    assert got is not None and got > 0


def test_propagate_refuses_before_compiling(monkeypatch):
    monkeypatch.setattr(memory, "available_bytes", lambda: 8 * 10**9)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"n_steps=1000000000 .* 165 GB, more than 40% of "
                                         r"the 8 GB"):
        propagate(MODEL, _x0(), dt=1e-3, n_steps=10**9, stop_alt_m=None)
    assert time.perf_counter() - t0 < 5.0  # nothing was compiled
    with pytest.raises(ValueError, match="32-bit"):
        propagate(MODEL, _x0(), dt=1e-3, n_steps=MAX_STEPS + 1, stop_alt_m=None)


def test_propagate_batch_counts_the_members(monkeypatch):
    n = 10_000  # 10001 samples x 165 B = 1.65 MB per member
    monkeypatch.setattr(memory, "available_bytes", lambda: 10 * 10**6)
    xb = jax.tree.map(lambda a: jnp.broadcast_to(a, (4,) + a.shape), _x0())
    # one member would fit (1.65 MB < 4 MB); four do not (6.6 MB)
    memory.check_saved_size(n, 1, memory.sample_bytes(_x0()))
    with pytest.raises(ValueError, match=r"4 trajectories of 10001 samples of 165 bytes"):
        propagate_batch(MODEL, xb, dt=1e-3, n_steps=n, stop_alt_m=None)


def test_not_checked_under_jit(monkeypatch):
    monkeypatch.setattr(memory, "available_bytes", lambda: 1)  # everything would be refused
    f = jax.jit(lambda x0: propagate(MODEL, x0, dt=1e-3, n_steps=4, stop_alt_m=None).t)
    assert f.lower(_x0()) is not None  # traced: the caller owns the program's size
    with pytest.raises(ValueError, match="memory available"):
        propagate(MODEL, _x0(), dt=1e-3, n_steps=4, stop_alt_m=None)
