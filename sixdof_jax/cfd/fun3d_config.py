"""The FUN3D backend's reference quantities from the frame chain's reference (docs/fun3d.md).

A FUN3D server (``sixdof serve --oracle fun3d``) needs the CG in grid coordinates, the
reference area and length in grid units and the CFD freestream's dynamic pressure
(``oracles/fun3d/served.py``). The JAX side knows them from
:func:`sixdof_jax.env.frames.make_reference`; :func:`fun3d_config` writes them as the init
config of :class:`sixdof_jax.aero.remote.RemoteOracle`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fun3d_config"]


def fun3d_config(ref, *, S_m2, rho_ref, mach_ref, jets=None, body: int = 1) -> dict:
    """The served FUN3D backend's init config (JSON-able).

    Arguments:
        ref: the :class:`~sixdof_jax.env.frames.FrameReference` of the run (``r_cg_F`` [m],
            ``L_grid`` grid units per ``L_ref`` metres, ``a_ref`` [m/s]).
        S_m2: the vehicle's reference area [m²].
        rho_ref, mach_ref: density [kg/m³] and Mach number of the CFD's freestream (FUN3D's
            ``mach_number``): ``q_ref = ½ ρ_ref (M_ref a_ref)²``.
        jets: the run's :class:`~sixdof_jax.cfd.jets.Jets` (their BC 7011 boundaries) or None.
        body: FUN3D's moving-body index.

    Returns:
        ``{"r_cg_grid", "S_grid", "L_grid", "q_ref_Pa", "jet_bc", "body", "mach_ref"}``.

    Raises:
        ValueError: a non-finite or non-positive area, density or Mach number.
    """
    for name, v in (("S_m2", S_m2), ("rho_ref", rho_ref), ("mach_ref", mach_ref)):
        if not (math.isfinite(float(v)) and float(v) > 0):
            raise ValueError(f"fun3d_config: {name} must be finite and > 0, got {v!r}")
    scale = float(ref.L_grid) / float(ref.L_ref)  # grid units per metre
    a_ref = float(ref.a_ref)
    return {"r_cg_grid": [float(c) for c in np.asarray(ref.r_cg_F, float) * scale],
            "S_grid": float(S_m2) * scale**2, "L_grid": float(ref.L_grid),
            "q_ref_Pa": 0.5 * float(rho_ref) * (float(mach_ref) * a_ref) ** 2,
            "jet_bc": [] if jets is None else [int(b) for b in jets.bc], "body": int(body),
            "mach_ref": float(mach_ref)}
