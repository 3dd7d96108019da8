"""Many trajectories at once: :func:`propagate_batch` (``vmap``, split over devices) and the
dispersions of a case's inputs (:mod:`sixdof_jax.batch.dispersions`).

The Monte Carlo application built on them is :mod:`sixdof_jax.montecarlo`, a layer above:
nothing here imports it.
"""

from sixdof_jax.batch.sharded import propagate_batch

__all__ = ["propagate_batch"]
