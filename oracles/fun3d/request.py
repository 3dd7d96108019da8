"""Read the substep poses and jet ratios out of an :class:`~oracles.interface.OracleRequest`.

The JAX side sends them either in ``request.substeps`` / ``request.jets`` or, through the
callback bridge, as ``sub_*`` / ``jet_*`` keys of ``request.pose`` (``oracles/interface.py``).
A request with only a single pose (``R_OF``, ``r_g_O_nd``) is one substep.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Substeps", "substeps"]


class Substeps:
    """The k flow-solver substeps of one request.

    Attributes:
        T_nd: (k, 4, 4) grid → O transforms in grid units.
        PR, TR: (k, n_jets) plenum total-pressure and total-temperature ratios (eqs 26–27).
        t_nd: (k,) nondimensional substep times, or None when the request has none.
    """

    def __init__(self, T_nd, PR, TR, t_nd=None):
        self.T_nd, self.PR, self.TR, self.t_nd = T_nd, PR, TR, t_nd

    @property
    def k(self) -> int:
        return self.T_nd.shape[0]


def _transform(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def substeps(request) -> Substeps:
    """The :class:`Substeps` of ``request``.

    Raises:
        ValueError: a request with no pose, or arrays of the wrong shape, naming what was
            found and what is accepted.
    """
    pose = request.pose or {}
    sub = getattr(request, "substeps", None) or {}
    if "T_nd" in sub:
        T = np.asarray(sub["T_nd"], dtype=float)
    elif "sub_T_nd" in pose:
        T = np.asarray(pose["sub_T_nd"], dtype=float)
    elif "R_OF" in pose and "r_g_O_nd" in pose:
        T = _transform(np.asarray(pose["R_OF"], float), np.asarray(pose["r_g_O_nd"], float))[None]
    else:
        raise ValueError("the request carries no grid pose: the FUN3D backend needs "
                         "substeps['T_nd'] (k, 4, 4), pose['sub_T_nd'], or pose['R_OF'] and "
                         f"pose['r_g_O_nd']; got pose keys {sorted(pose)}")
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"substep transforms must have shape (k, 4, 4), got {T.shape}")
    k = T.shape[0]
    jets = getattr(request, "jets", None) or {}
    if "PR" in jets:
        PR, TR = np.asarray(jets["PR"], float), np.asarray(jets["TR"], float)
    elif "jet_PR" in pose:
        PR, TR = np.asarray(pose["jet_PR"], float), np.asarray(pose["jet_TR"], float)
    else:
        PR = TR = np.zeros((k, 0))
    if PR.ndim == 1:  # one value per jet, held over the substeps
        PR, TR = np.broadcast_to(PR, (k,) + PR.shape), np.broadcast_to(TR, (k,) + TR.shape)
    if PR.shape != TR.shape or PR.shape[0] != k:
        raise ValueError(f"jet ratios PR {PR.shape} and TR {TR.shape} must be (k, n_jets) "
                         f"with k = {k}")
    t_nd = sub.get("t_nd", pose.get("sub_t_nd"))
    t_nd = None if t_nd is None else np.asarray(t_nd, dtype=float).reshape(-1)
    return Substeps(T, PR, TR, t_nd)
