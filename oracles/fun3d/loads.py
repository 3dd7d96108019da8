"""Nodal loads → POST2 coefficients on the oracle side (numpy; paper eq 28 and III.D.4).

The same arithmetic as ``sixdof_jax/env/frames.py`` (``integrate_nodal_loads``,
``grid_coefficients``, ``coefficients_F_to_B``, ``rescale_coefficients``), written again in
numpy because ``oracles`` never imports ``sixdof_jax``; ``tests/oracles/test_fun3d.py`` checks
the two agree.
"""

from __future__ import annotations

import numpy as np

__all__ = ["R_BF", "to_grid_frame", "integrate", "coefficients_B"]

#: F is B turned 180° about y (its own inverse).
R_BF = np.diag([-1.0, 1.0, -1.0])


def to_grid_frame(T, x_O, f_O):
    """Moved-grid coordinates and forces (O axes) back to the grid frame F.

    ``x_O = R x_F + t`` with ``T = [[R, t], [0, 1]]``, so ``x_F = Rᵀ (x_O − t)``,
    ``f_F = Rᵀ f_O``. (N, 3) each.
    """
    R, t = T[:3, :3], T[:3, 3]
    return (x_O - t) @ R, f_O @ R


def integrate(x_F, f_F, r_cg_F):
    """``F = Σ f_i``, ``M = Σ (x_i − r_cg) × f_i`` (grid axes). -> ((3,), (3,))."""
    return f_F.sum(axis=0), np.cross(x_F - r_cg_F, f_F).sum(axis=0)


def coefficients_B(F_F, M_F, q_nd, S, L):
    """Grid-axis loads → POST2 ``[C_A, C_Y, C_N, C_LL, C_M, C_LN]`` on the CFD's reference.

    ``C_F = [F/(q S), M/(q S L)]``; forces keep their components (``F_x,F = Q S C_A`` …),
    moments rotate by ``R_BF`` (eq 28).
    """
    C_F = np.concatenate([F_F / (q_nd * S), M_F / (q_nd * S * L)])
    return np.concatenate([C_F[:3], R_BF @ C_F[3:]])
