"""Traps users met (issue 25, item 7): the default ground stop of a shot that starts at 0 m,
the stateful oracle's extra advance, the run's last row before the ground crossing."""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sixdof_jax as sj
from oracles.interface import OracleReply
from sixdof_jax.core.events import COMPLETED, GROUND_IMPACT
from sixdof_jax.aero.models import NoAero
from sixdof_jax.env.atmosphere import Atmosphere
from sixdof_jax.env.planet import Planet
from sixdof_jax.env.wind import NoWind

G0 = 9.80665


def _flat_model(aero=None):
    veh = sj.Vehicle.create(m_kg=10.0, I_B_kg_m2=[0.1, 1.0, 1.0], S_m2=0.01, L_m=0.1)
    return sj.Model(vehicle=veh, planet=Planet.flat(), atmosphere=Atmosphere.us76(),
                    wind=NoWind(), aero=NoAero() if aero is None else aero)


def _shot(alt, v_D=0.5):
    return sj.initial_state(Planet.flat(), lat=0.0, lon=0.0, alt=alt, v_NED=[300.0, 0.0, v_D],
                            euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])


# -- (i) the default stop altitude -------------------------------------------------------------


def test_shot_starting_at_0m_sinking_flies_all_its_steps_by_default():
    model = _flat_model()
    tr = sj.propagate(model, _shot(0.0), dt=0.01, n_steps=50)
    assert int(tr.status) == COMPLETED and int(tr.n_steps) == 50
    # drag-free flat-planet arc: z(t) = v_D t + g t^2 / 2 (down), so alt = -that
    t = 0.5
    assert float(-tr.x_end.r_I[2]) == pytest.approx(-(0.5 * t + 0.5 * G0 * t * t), abs=1e-9)


def test_shot_starting_above_0m_still_stops_at_sea_level_by_default():
    model = _flat_model()
    tr = sj.propagate(model, _shot(1.0), dt=0.01, n_steps=100)
    assert int(tr.status) == GROUND_IMPACT
    # 1 = 0.5 t + g t^2 / 2
    t_hit = (-0.5 + math.sqrt(0.25 + 2 * G0)) / G0
    assert float(tr.t_event) == pytest.approx(t_hit, abs=1e-9)


def test_default_stop_is_per_member_under_vmap():
    model = _flat_model()
    x0s = jax.tree.map(lambda a, b: jnp.stack([a, b]), _shot(0.0), _shot(1.0))
    tr = jax.vmap(lambda x: sj.propagate(model, x, dt=0.01, n_steps=100))(x0s)
    assert [int(s) for s in tr.status] == [COMPLETED, GROUND_IMPACT]
    assert int(tr.n_steps[0]) == 100


def test_explicit_stop_altitude_and_bad_value():
    model = _flat_model()
    tr = sj.propagate(model, _shot(0.0), dt=0.01, n_steps=50, stop_alt_m=0.0)
    assert int(tr.status) == GROUND_IMPACT and int(tr.n_steps) == 0  # what the user asked
    with pytest.raises(ValueError, match="stop_alt_m"):
        sj.propagate(model, _shot(0.0), dt=0.01, n_steps=50, stop_alt_m="sea")


# -- (ii) a stateful oracle advanced once per step ------------------------------------------------


class Counting:
    """A numpy oracle counting its evaluations (a stateful one advances on each)."""

    jacobian_wrt = ()

    def __init__(self, stateless):
        self.stateless = stateless
        self.n = 0
        self.steps = []

    def evaluate(self, req):
        self.n += 1
        self.steps.append(int(req.step))
        return OracleReply(C=np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]))


def test_stateful_oracle_is_asked_once_per_step_and_no_more():
    oracle = Counting(stateless=False)
    model = _flat_model(sj.Callback(oracle, jacobian="none"))
    n = 20
    tr = sj.propagate(model, _shot(500.0), dt=0.01, n_steps=n, save_every=5)
    assert int(tr.n_steps) == n
    assert oracle.n == n and oracle.steps == list(range(n))
    assert np.isnan(np.asarray(tr.C[-1])).all()  # not asked: NaN, not a guess
    assert np.isfinite(np.asarray(tr.C[:-1])).all()


def test_stateless_oracle_still_gives_the_final_coefficients():
    oracle = Counting(stateless=True)
    model = _flat_model(sj.Callback(oracle, jacobian="none"))
    tr = sj.propagate(model, _shot(500.0), dt=0.01, n_steps=20, save_every=5)
    assert oracle.n == 21 and oracle.steps[-1] == 20
    assert float(tr.C[-1, 0]) == 0.3


def test_final_aero_can_be_forced_for_a_stateful_oracle():
    oracle = Counting(stateless=False)
    model = _flat_model(sj.Callback(oracle, jacobian="none"))
    tr = sj.propagate(model, _shot(500.0), dt=0.01, n_steps=10, final_aero=True)
    assert oracle.n == 11 and float(tr.C[-1, 0]) == 0.3


# -- (iii) sixdof run ends at the impact point --------------------------------------------------


CASE = """
name = "drop_test"
description = "drag-free throw over a flat range"
[vehicle]
m_kg = 10.0
I_B_kg_m2 = [0.1, 1.0, 1.0]
S_m2 = 0.01
L_m = 0.1
[planet]
model = "flat"
[atmosphere]
model = "us76"
[aero]
model = "drag"
C_D = 0.0
[initial]
north_m = 5.0
east_m = -2.0
alt_m = 100.0
v_NED_m_s = [50.0, 10.0, 0.0]
euler_deg = [0.0, 0.0, 0.0]
omega_B_deg_s = [0.0, 0.0, 0.0]
[integration]
dt_s = 0.01
t_final_s = 10.0
save_every = 10
stop_alt_m = 0.0
"""


def test_run_writes_the_impact_point_as_last_row_and_event_state(tmp_path):
    from sixdof_jax.cli import main

    case = tmp_path / "drop.toml"
    case.write_text(CASE)
    out = tmp_path / "out"
    assert main(["run", str(case), "--out", str(out), "--no-cache"]) == 0
    t_hit = math.sqrt(2 * 100.0 / G0)  # drag-free: the impact refinement is exact here
    rows = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    last = rows[-1]
    assert last["t_s"] == pytest.approx(t_hit, abs=1e-9)
    assert last["alt_m"] == pytest.approx(0.0, abs=1e-9)
    assert last["x_E_m"] == pytest.approx(5.0 + 50.0 * t_hit, abs=1e-7)
    assert last["y_E_m"] == pytest.approx(-2.0 + 10.0 * t_hit, abs=1e-7)
    assert last["v_D_m_s"] == pytest.approx(G0 * t_hit, abs=1e-7)
    assert rows["t_s"][-2] < t_hit  # the samples before it are unchanged
    summ = json.loads((out / "summary.json").read_text())
    ev = summ["event_state"]
    assert summ["event"] == "ground_impact"
    assert ev["t_s"] == pytest.approx(t_hit, abs=1e-9)
    assert ev["north_m"] == pytest.approx(5.0 + 50.0 * t_hit, abs=1e-7)
    assert ev["east_m"] == pytest.approx(-2.0 + 10.0 * t_hit, abs=1e-7)
    assert summ["final"]["alt_m"] == pytest.approx(0.0, abs=1e-9)
    assert summ["n_samples"] == len(rows)
    # the ranges of the event row are from the start: drag-free, along the throw
    assert ev["downrange_m"] == pytest.approx(math.hypot(50.0, 10.0) * t_hit, abs=1e-7)
    assert ev["crossrange_m"] == pytest.approx(0.0, abs=1e-7)


def test_a_case_starting_at_its_stop_height_without_climbing_is_refused(tmp_path):
    from sixdof_jax.io import CaseError, load_case

    text = CASE.replace("alt_m = 100.0", "alt_m = 0.0").replace(
        "v_NED_m_s = [50.0, 10.0, 0.0]", "v_NED_m_s = [300.0, 0.0, 0.5]")
    p = tmp_path / "range.toml"
    p.write_text(text)
    with pytest.raises(CaseError, match=r"\[initial\] alt_m.*stop_alt_m = \"none\""):
        load_case(p)
    # a range shot says so, and flies; a launch that climbs from the stop height is fine
    p.write_text(text.replace("stop_alt_m = 0.0", 'stop_alt_m = "none"'))
    assert load_case(p).stop_alt_m is None
    p.write_text(text.replace("[300.0, 0.0, 0.5]", "[300.0, 0.0, -5.0]"))
    assert load_case(p).stop_alt_m == 0.0
