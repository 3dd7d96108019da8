"""Plots of trajectory tables (PNG files through matplotlib's Agg canvas: no display needed).

matplotlib is a core dependency for these: a flight-dynamics user expects a picture of a run,
and it is the plotting library every reader already has.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_trajectory"]


def plot_trajectory(table: dict[str, np.ndarray], path: str | Path, *, title: str = "") -> Path:
    """Altitude, Earth-relative velocity, Euler angles and body rates against time, as a PNG.

    Uses matplotlib's Agg canvas directly (no pyplot state, no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = table["t_s"]
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots(2, 2, sharex=True)
    alt = table["alt_m"]
    km = np.ptp(alt) > 2000.0 if alt.size else False  # km for a drop, m for a range shot
    ax[0, 0].plot(t, alt / 1000.0 if km else alt, color="k")
    ax[0, 0].set_ylabel("altitude [km]" if km else "altitude [m]")
    for c, lab in (("v_N_m_s", "$v_N$"), ("v_E_m_s", "$v_E$"), ("v_D_m_s", "$v_D$")):
        ax[0, 1].plot(t, table[c], label=lab)
    ax[0, 1].plot(t, table["V_m_s"], "k--", lw=1, label="airspeed $V$")
    ax[0, 1].set_ylabel("Earth-relative velocity (NED) [m/s]")
    for c, lab in (("roll_deg", r"roll $\phi$"), ("pitch_deg", r"pitch $\theta$"),
                   ("yaw_deg", r"yaw $\psi$")):
        ax[1, 0].plot(t, table[c], label=lab)
    ax[1, 0].set_ylabel("Euler angles w.r.t. local NED [deg]")
    for c, lab in (("p_deg_s", "$p$"), ("q_deg_s", "$q$"), ("r_deg_s", "$r$")):
        ax[1, 1].plot(t, table[c], label=lab)
    ax[1, 1].set_ylabel("inertial body rates [deg/s]")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
        if a is not ax[0, 0]:
            a.legend(loc="best", fontsize="small")
    for a in ax[1]:
        a.set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path
