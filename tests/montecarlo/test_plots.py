"""Monte Carlo histograms of outcomes whose spread is round-off (every sample at the stop
altitude) or genuine but small."""

from __future__ import annotations

import numpy as np

from sixdof_jax.montecarlo import plots


def test_histograms_leave_out_a_round_off_spread(tmp_path, monkeypatch):
    # final altitudes at the stop level, ~2e-13 m apart from 0 (what the interpolated impact
    # state gives): np.ptp > 0 but matplotlib cannot cut 10 finite bins out of it
    rng = np.random.default_rng(0)
    n = 8
    table = {"bad": np.zeros(n),
             "final_alt_m": 2.0e-13 + np.arange(n) * 2.0 ** -52 * 2.0e-13,
             "impact_t_s": 30.0 + rng.normal(size=n),
             # a genuine spread on a small value: still drawn
             "peak_alpha_t_deg": 1e-6 * (1.0 + 0.1 * rng.normal(size=n))}
    figs = []
    real = plots._figure
    monkeypatch.setattr(plots, "_figure", lambda size: figs.append(real(size)) or figs[-1])
    path = plots.histograms(table, tmp_path / "h.png")
    assert path.stat().st_size > 0
    labels = {ax.get_xlabel() for ax in figs[0].axes if ax.get_visible()}
    assert labels == {"impact_t_s", "peak_alpha_t_deg"}
