"""The run summary never raises on what a run can hold (sixdof_jax/io/outputs.py): huge or
non-finite final values and an empty table are summarized, and written as JSON (null for a
non-finite float), so that a run's outputs are never lost to its summary."""

from __future__ import annotations

import json
import math

import numpy as np

import sixdof_jax  # noqa: F401
from sixdof_jax.core.events import Event
from sixdof_jax.io.outputs import column_names, summary, write_summary


class _Traj:  # what summary() reads of a Trajectory when it is given the table
    status = np.int32(Event.NONFINITE)
    t_event = np.float64(0.0)
    t_end = np.float64(0.0)
    n_steps = np.int32(0)
    n_out_of_range = np.int32(0)


def _table(n, **final):
    t = {c: np.zeros(n) for c in column_names()}
    for k, v in final.items():
        t[k][-1] = v
    return t


def test_huge_and_non_finite_final_values(tmp_path):
    tab = _table(2, v_N_m_s=1e308, v_E_m_s=1e308, Q_Pa=math.inf, mach=math.nan)
    s = summary(_Traj(), None, name="x", table=tab)
    assert s["final"]["v_N_m_s"] == 1e308 and s["event"] == "nonfinite_state"
    out = json.loads(write_summary(tmp_path / "s.json", s).read_text())
    assert out["final"]["Q_Pa"] is None and out["final"]["mach"] is None
    assert out["final"]["v_E_m_s"] == 1e308


def test_empty_table():
    s = summary(_Traj(), None, table=_table(0))
    assert s["n_samples"] == 0
    assert all(math.isnan(v) for v in s["final"].values())
