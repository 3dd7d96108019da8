"""Maximum range of the shipped shell under a maximum-altitude constraint (a KS aggregate of
the saved samples), by SLSQP and trust-constr on exact derivatives, checked against a
brute-force grid of the same propagation; the multiplier checked against the grid's slope."""

import numpy as np
import pytest

import sixdof_jax as sj
from sixdof_jax.optimize import Constraint, Cost, Problem, Variable, solve

H_MAX = 3000.0


@pytest.fixture(scope="module")
def shell():
    return sj.load_case("shell_155")


def _problem(case, guess=30.0):
    return Problem(case, variables=(Variable("initial.elevation_deg", guess, 5.0, 70.0),),
                   constraints=(Constraint("alt_m", at="path", hi=H_MAX),),
                   cost=Cost("range_m", maximize=True, scale=1000.0))


@pytest.fixture(scope="module")
def grid(shell):
    """Range and peak height on a grid of elevations, by the compiled function alone."""
    ev = solve(_problem(shell), method="slsqp", max_iterations=1).evaluator
    coarse = np.arange(20.0, 45.01, 2.5)

    def at(e):
        cost, c, _ = ev.f(np.array([e]))
        return cost, c[0]

    vals = np.array([at(e) for e in coarse])
    k = int(np.nonzero(vals[:, 1] > H_MAX)[0][0])  # the first elevation over the cap
    fine = np.linspace(coarse[k - 1], coarse[k], 11)  # 0.25 deg
    fv = np.array([at(e) for e in fine])
    return fine, fv[:, 0], fv[:, 1]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["slsqp", "trust-constr"])
def test_max_range_under_a_ceiling_matches_the_grid(shell, grid, method):
    elev, rng, peak = grid
    feasible = peak <= H_MAX
    assert feasible.any() and not feasible.all()
    # the grid's optimum: range rises with elevation here, so the best feasible point is
    # where the peak height crosses the cap (linear interpolation between grid points)
    i = int(np.nonzero(~feasible)[0][0])
    w = (H_MAX - peak[i - 1]) / (peak[i] - peak[i - 1])
    e_star = elev[i - 1] + w * (elev[i] - elev[i - 1])
    r_star = rng[i - 1] + w * (rng[i] - rng[i - 1])
    assert np.all(np.diff(rng) > 0)  # the premise
    res = solve(_problem(shell), method=method)
    assert res.converged, res.message
    e = res.x["initial.elevation_deg"]
    assert abs(e - e_star) < 2e-3  # the grid's interpolation error is below 1e-3 deg
    assert res.cost >= rng[feasible].max() - 1e-6  # no feasible grid point does better
    assert abs(res.cost - r_star) < 0.5
    assert res.max_violation <= 1e-3
    # the multiplier: d(max range)/d(cap) = (dR/de)/(dH/de) along the grid
    slope = (rng[i] - rng[i - 1]) / (peak[i] - peak[i - 1])
    assert res.multipliers["alt_m@path"] == pytest.approx(slope, rel=2e-2)
    assert res.active_bounds == []
    assert res.n_fun == res.n_jac and res.n_iterations >= 1 and res.history
