"""What a CFD solver needs from the propagator (paper section III.D): the frame chain
ECI / ECEF / V / V0 / P / O / F / B, the grid pose and its nondimensionalization, and the
coefficient ↔ load identities (:mod:`sixdof_jax.env.frames`); the substep interpolation
(:mod:`~sixdof_jax.cfd.interpolate`), RCS jets (:mod:`~sixdof_jax.cfd.jets`), the coupled driver
(:mod:`~sixdof_jax.cfd.coupled`) and the startup procedure (:mod:`~sixdof_jax.cfd.startup`)."""
