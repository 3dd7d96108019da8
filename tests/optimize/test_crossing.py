"""Constraints at an altitude or Mach crossing (``at="alt:3000:down"``, ``"mach:1.0:down"``:
sixdof_jax/optimize/crossing.py) against central finite differences, and path constraints
(dynamic pressure per saved sample and its KS aggregate) against an independent evaluation
of the trajectory (numpy: pymap3d's geodetic height, ambiance's US76 density). One compile
for all of it."""

import math
import re

import ambiance
import jax
import numpy as np
import pymap3d
import pytest

import sixdof_jax as sj
from sixdof_jax.core.state import R_IB
from sixdof_jax.env.planet import R_EI
from sixdof_jax.optimize import Constraint, Cost, Problem, ProblemError, Variable
from sixdof_jax.optimize.evaluate import Evaluator
from sixdof_jax.optimize.phases import Phase, Phases
from tests.helpers import richardson

#: (quantity, event, relative tolerance of the derivative): time and point to 1e-6; the
#: flight-path angle to 3e-6 (the differences' round-off, as in test_derivatives.py)
CROSSING = (("time_s", "alt:3000:down", 1e-6), ("north_m", "alt:3000:down", 1e-6),
            ("speed_m_s", "alt:3000:down", 1e-6), ("flight_path_deg", "alt:3000:down", 3e-6),
            ("alt_m", "alt:3000:down", None), ("time_s", "mach:1.0:down", 1e-6),
            ("alt_m", "mach:1.0:down", 1e-6), ("east_m", "mach:1.0:down", 1e-6),
            ("mach", "mach:1.0:down", None))
RHO_KS = 50.0


@pytest.fixture(scope="module")
def setup():
    # a drag coefficient constant in Mach (no table kinks for the differences to straddle)
    case = sj.load_case("shell_155")
    case = case._replace(model=case.model.replace({"aero.C_X0": 0.3, "aero.mach": None}))
    # crossing rows as (never active) lower bounds, so that the NLP method's cost may be the
    # KS aggregate of the dynamic pressure whose samples are the last rows
    cons = tuple(Constraint(q, at=a, lo=-1e12) for q, a, _ in CROSSING)
    cons += (Constraint("q_dyn_Pa", at="path", hi=1e5, aggregate="samples"),)
    prob = Problem(case, variables=(Variable("initial.elevation_deg", 40.0),
                                    Variable("initial.speed_m_s", 600.0, scale=10.0),
                                    Variable("model.aero.C_X0", 0.3, scale=0.01)),
                   constraints=cons, cost=Cost("q_dyn_Pa", at="path", scale=1e3, rho=RHO_KS))
    return case, Evaluator(prob, method="slsqp")


@pytest.mark.slow
def test_crossing_values_and_derivatives_equal_central_differences(setup):
    _, ev = setup
    z0 = ev.layout.guess / ev.layout.scale
    _, c, _, J, _ = ev.fj(z0)
    n = len(CROSSING)
    # the crossing is where it says (the root's residual), on the right branch
    assert abs(c[4] - 3000.0) < 1e-6 and abs(c[8] - 1.0) < 1e-10
    assert c[3] < 0.0 and c[0] > 30.0 and 0.0 < c[5] < c[0]
    for j in range(len(z0)):
        fd = richardson(ev, z0, j, 2e-3)[:n]
        for i, (q, at, rtol) in enumerate(CROSSING):
            if rtol is None:  # the level itself: its derivative is zero
                assert abs(J[i, j]) < 1e-6 * max(1.0, abs(c[i])), (q, at, J[i, j])
                continue
            assert abs(J[i, j] - fd[i]) <= rtol * abs(fd[i]), (q, at, ev.layout.names[j],
                                                               J[i, j], fd[i])


def _q_dyn_numpy(model, tr):
    """Dynamic pressure at every saved sample: 0.5 rho V^2 with rho from ambiance (US76)
    at pymap3d's geodetic height, V the Earth-relative speed (no wind)."""
    w = np.array([0.0, 0.0, 7.292115e-5])
    out = []
    for i in range(len(tr.t)):
        x = jax_index(tr.x, i)
        t = float(tr.t[i])
        r_I, v_I = np.asarray(x.r_I), np.asarray(R_IB(x)) @ np.asarray(x.v_B)
        r_E = np.asarray(R_EI(model.planet, t)) @ r_I
        h = pymap3d.ecef2geodetic(*r_E)[2]
        V = np.linalg.norm(v_I - np.cross(w, r_I))
        out.append(0.5 * ambiance.Atmosphere(h).density[0] * V ** 2)
    return np.array(out)


def jax_index(tree, i):
    return jax.tree.map(lambda a: a[i], tree)


@pytest.mark.slow
def test_path_samples_and_ks_against_numpy(setup):
    case, ev = setup
    z0 = ev.layout.guess / ev.layout.scale
    cost, c, _ = ev.f(z0)
    tr = ev.final_trajectory(z0)
    valid = np.asarray(tr.valid)
    q_np = _q_dyn_numpy(case.model, tr)
    a, b = ev.rows.slices[len(CROSSING)]
    rows = c[a:b]
    assert b - a == len(valid)
    np.testing.assert_allclose(rows[valid], q_np[valid], rtol=1e-9)
    # samples after the run ended repeat the last one
    last = np.flatnonzero(valid)[-1]
    assert np.all(rows[~valid] == rows[last])
    # the KS aggregate (the closed form over the numpy samples) bounds the maximum within
    # s ln(n) / rho
    s, g = 1e3, q_np[valid]
    ks = g.max() + s / RHO_KS * math.log(np.sum(np.exp(RHO_KS * (g - g.max()) / s)))
    assert g.max() <= ks <= g.max() + s * math.log(len(g)) / RHO_KS
    assert abs(cost - ks) <= 1e-9 * ks


def test_crossing_events_refused_clearly(setup):
    case, _ = setup
    v = (Variable("initial.elevation_deg", 40.0),)
    for at in ("alt:5000", "alt:x:down", "speed:300:down", "mach:1.0:sideways", "alt:inf:up"):
        with pytest.raises(ProblemError, match=re.escape("crossing 'alt:<m>:<down|up>'")):
            Evaluator(Problem(case, variables=v, constraints=(Constraint("time_s", at=at,
                                                                           eq=1.0),)))
    phases = Phases(case, [Phase()])
    with pytest.raises(ProblemError, match="single-phase run"):
        Evaluator(Problem(case, variables=v,
                          constraints=(Constraint("time_s", at="alt:100:down", eq=1.0),)),
                  runner=phases)
