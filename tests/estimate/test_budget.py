"""A fit whose Jacobian cannot fit in memory is refused before compiling (issue 23, item 11:
the propagator's own check does not see the fit's traced propagation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.estimate import FitSettings, budget, fit, range_data
from sixdof_jax.estimate.fit import FitError
from tests.estimate import range_sim as rs

#: one saved sample, counted here: 12 state doubles (Euler attitude), t, six coefficients,
#: an int32 status and a bool valid flag
SAMPLE = 12 * 8 + 8 + 6 * 8 + 4 + 1


def test_the_need_is_the_jacobians_samples():
    assert budget.jacobian_memory_problem(1000, 10, 1e-4, available=10**12) is None
    need = 11 * 1001 * SAMPLE
    msg = budget.jacobian_memory_problem(1000, 10, 1e-4, available=need)  # 40 % < need
    assert msg is not None and msg.startswith("[fit] dt_s = 0.0001: 1000 steps per shot")
    assert f"{need / 1e9:.3g} GB" in msg and "raise [fit] dt_s" in msg
    assert budget.jacobian_memory_problem(1000, 10, 1e-4, available=int(need / 0.4) + 1) is None


def test_a_fit_too_big_for_memory_is_refused_before_compiling(monkeypatch):
    t = np.linspace(0.0, 0.05, 20)  # more stations than the 14 free parameters
    exact = rs.simulate(rs.shot_init(3.0), t)
    shot = range_data(t, exact, name="shot")
    model = sj.parse_case(rs.case_dict({k: 1.1 * v for k, v in rs.TRUE_AERO.items()})).model
    monkeypatch.setattr(budget, "available_bytes", lambda: 10_000)  # a 10 kB machine
    with pytest.raises(FitError, match=r"\[fit\] dt_s .* free parameters keep about"):
        fit(model, [shot], FitSettings(free=("C_X0", "C_Na"), sigma=[1e-3] * 3 +
                                       [math.radians(0.1)] * 3))
