"""Many trajectories at once: :func:`propagate_batch` (``vmap``, split over devices)."""

from sixdof_jax.batch.sharded import propagate_batch

__all__ = ["propagate_batch"]
