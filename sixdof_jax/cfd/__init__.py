"""What a CFD solver needs from the propagator (paper section III.D): the frame chain
ECI / ECEF / V / V0 / P / O / F / B, the grid pose and its nondimensionalization, and the
coefficient ↔ load identities (:mod:`sixdof_jax.cfd.frames`)."""
