"""Outputs of a range fit: ``fit.json``, ``residuals.csv`` and residual plots (docs/reconstruct.md)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from sixdof_jax.estimate.fit import FitResult
from sixdof_jax.estimate.parameters import INITIAL, INITIAL_UNITS
from sixdof_jax.estimate.rangedata import CHANNELS

__all__ = ["fit_summary", "write_fit_json", "write_residuals_csv", "plot_residuals",
           "write_outputs"]

_UNIT = {"x": ("m", 1.0), "y": ("m", 1.0), "z": ("m", 1.0), "phi": ("deg", 180 / math.pi),
         "theta": ("deg", 180 / math.pi), "psi": ("deg", 180 / math.pi)}


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None  # JSON has no inf/NaN: null = not determined


def fit_summary(res: FitResult) -> dict:
    """The ``fit.json`` content as a dict (units in the keys; null sigma: not identifiable)."""
    n_a = len(res.layout.aero)
    params = {nm: {"value": _num(res.value[i]), "sigma": _num(res.sigma[i])}
              for i, nm in enumerate(res.names[:n_a])}
    init = {}
    for s, (shot, free) in enumerate(zip(res.layout.shots, res.layout.free_init)):
        comp = {}
        for j, c in enumerate(INITIAL):
            unit, k = INITIAL_UNITS[c]
            comp[f"{c}_{unit}"] = {"value": _num(res.initial[s, j] * k),
                                   "sigma": _num(res.initial_sigma[s, j] * k) if free[j]
                                   else 0.0, "fixed": not free[j]}
        init[shot] = comp
    corr = [[_num(v) for v in row] for row in res.correlation]
    rms = {f"{c}_{_UNIT[c][0]}": _num(res.residual_rms[c] * _UNIT[c][1]) for c in CHANNELS}
    return {
        "parameters": params,
        "initial_state": init,
        "correlation": {"names": list(res.names), "matrix": corr},
        "residual_rms": rms,
        "iterations": res.iterations,
        "converged": bool(res.converged),
        "message": res.message,
        "poorly_determined": list(res.poorly_determined),
        "warnings": list(res.warnings),
        "chi2": _num(res.chi2), "dof": res.dof, "s2": _num(res.s2),
        "n_evaluations": res.n_fev,
        "singular_values": [_num(v) for v in res.singular_values],
        "shots": {s.name: {"source": s.source, "n_stations": int(s.t_s.size),
                           "n_measured": s.n_measured} for s in res.shots},
    }


def write_fit_json(path, res: FitResult) -> Path:
    """Write :func:`fit_summary` as JSON."""
    p = Path(path)
    p.write_text(json.dumps(fit_summary(res), indent=2) + "\n", encoding="utf-8")
    return p


def write_residuals_csv(path, res: FitResult) -> Path:
    """One row per station: shot, t_s, measured, predicted and residual (pred − meas) per channel."""
    p = Path(path)
    cols = ["shot", "t_s"]
    for c in CHANNELS:
        u = _UNIT[c][0]
        cols += [f"{c}_meas_{u}", f"{c}_pred_{u}", f"{c}_res_{u}"]
    fmt = lambda v: "" if not np.isfinite(v) else repr(float(v))  # noqa: E731
    with open(p, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for s, r, pr in zip(res.shots, res.residuals, res.predicted):
            for k in range(s.t_s.size):
                row = [s.name, repr(float(s.t_s[k]))]
                for j, c in enumerate(CHANNELS):
                    sc = _UNIT[c][1]
                    row += [fmt(s.y[k, j] * sc), fmt(pr[k, j] * sc), fmt(r[k, j] * sc)]
                w.writerow(row)
    return p


def plot_residuals(res: FitResult, path) -> Path:
    """Residuals against time, one panel per channel (mm, deg), all shots; saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for j, (c, ax) in enumerate(zip(CHANNELS, axes.ravel())):
        unit, sc = ("mm", 1e3) if j < 3 else ("deg", 180 / math.pi)
        for s, r in zip(res.shots, res.residuals):
            ok = np.isfinite(r[:, j])
            ax.plot(s.t_s[ok], r[ok, j] * sc, "o-", ms=3, lw=0.8, label=s.name)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title(f"{c}: rms {res.residual_rms[c] * sc:.3g} {unit}")
        ax.set_ylabel(f"{c} residual [{unit}]")
        if j >= 3:
            ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"range fit residuals ({'converged' if res.converged else 'NOT converged'}, "
                 f"{res.iterations} iterations)")
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return p


def write_outputs(out_dir, res: FitResult, plots: bool = True) -> list[Path]:
    """``fit.json``, ``residuals.csv`` and (``plots``) ``residuals.png`` in ``out_dir``."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    written = [write_fit_json(d / "fit.json", res), write_residuals_csv(d / "residuals.csv", res)]
    if plots:
        written.append(plot_residuals(res, d / "residuals.png"))
    return written
