"""Monte Carlo plots: the footprint with its dispersion ellipses, and outcome histograms.

PNG files through matplotlib's Agg canvas (no pyplot state, no display), as
:mod:`sixdof_jax.io.plots` does.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["footprint", "histograms", "HIST_COLUMNS"]

#: the outcomes :func:`histograms` draws by default (those present and not constant)
HIST_COLUMNS = ("impact_t_s", "impact_north_m", "impact_east_m", "final_north_m",
                "final_east_m", "final_speed_m_s", "peak_alpha_t_deg", "peak_Q_Pa",
                "final_alt_m")


def _figure(size):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def draw_footprint(ax, table, stats) -> None:
    """The footprint points and ellipses on a matplotlib Axes (east right, north up)."""
    fp = stats["footprint"]
    good = ~table["bad"].astype(bool)
    x, y = table[fp["y"]][good], table[fp["x"]][good]  # east, north
    ax.plot(x, y, ".", ms=3, alpha=0.5, color="k", label=f"{fp['of']} points ({fp['n']})")
    th = np.linspace(0.0, 2 * math.pi, 200)
    for e in fp["ellipses"]:
        a, b, ang = e["semi_major"], e["semi_minor"], math.radians(e["angle_deg"])
        # axis angle from north toward east; plot (east, north)
        n = e["center"][0] + a * np.cos(th) * math.cos(ang) - b * np.sin(th) * math.sin(ang)
        ea = e["center"][1] + a * np.cos(th) * math.sin(ang) + b * np.sin(th) * math.cos(ang)
        ax.plot(ea, n, lw=1.5, label=f"{100 * e['p']:g} % ellipse")
    ax.set_xlabel(f"{fp['y']}")
    ax.set_ylabel(f"{fp['x']}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def footprint(table, stats, path, *, title: str = "") -> Path:
    """Write the footprint plot (:func:`draw_footprint`) to ``path``; returns the path."""
    fig = _figure((6.5, 6))
    ax = fig.subplots()
    draw_footprint(ax, table, stats)
    ax.set_title(f"{title}: footprint" if title else "footprint")
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


def histograms(table, path, *, columns=HIST_COLUMNS, title: str = "") -> Path:
    """Histograms of the outcomes in ``columns`` that vary (good samples only)."""
    good = ~table["bad"].astype(bool)
    cols = []
    for c in columns:
        if c in table:
            v = np.asarray(table[c], dtype=float)[good]
            v = v[np.isfinite(v)]
            # a spread below round-off of the values (every sample ending at the stop
            # altitude, ~1e-13 m) is no spread: hist cannot bin it
            if v.size > 1 and np.ptp(v) > 1e-9 * max(1.0, float(np.abs(v).max())):
                cols.append((c, v))
    n = max(1, len(cols))
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig = _figure((4 * ncol, 3 * nrow))
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    for ax, (c, v) in zip(axes, cols):
        ax.hist(v, bins=min(50, max(10, int(math.sqrt(v.size)))), color="0.4")
        ax.set_xlabel(c)
        ax.grid(alpha=0.3)
    for ax in axes[len(cols):]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    path = Path(path)
    fig.savefig(path, dpi=100)
    return path
