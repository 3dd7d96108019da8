"""The Monte Carlo application: dispersed runs of a case, their outcomes and statistics.

::

    from sixdof_jax import montecarlo as mc
    res = mc.run(case, dispersions, n_samples=1000, seed=1, out_dir="mc_out")

Built on :mod:`sixdof_jax.batch` (:func:`~sixdof_jax.batch.propagate_batch` and the
dispersions, :mod:`sixdof_jax.batch.dispersions`), which knows nothing of it. The modules:
:mod:`~sixdof_jax.montecarlo.runner` (the run: chunks to disk, resume, the files),
:mod:`~sixdof_jax.montecarlo.manifest` (the manifest, its fingerprint, the chunk files),
:mod:`~sixdof_jax.montecarlo.chunks` (one chunk), :mod:`~sixdof_jax.montecarlo.outcomes`
(per-sample outcomes, the peaks carried in the step loop, statistics),
:mod:`~sixdof_jax.montecarlo.plots` and :mod:`~sixdof_jax.montecarlo.dask_runner` (chunks on
a Dask cluster). ``docs/montecarlo.md``
describes the whole.
"""

from sixdof_jax.config import use_compilation_cache
from sixdof_jax.montecarlo.chunks import (MAX_CHUNK, TRAJECTORY, balanced, chunk_size,
                                          dispersions_from_json, input_columns, run_chunk,
                                          spec_json)
from sixdof_jax.montecarlo.outcomes import OUTCOMES, PERCENTILES, PROBABILITIES, statistics
from sixdof_jax.montecarlo.runner import MANIFEST_VERSION, MCResult, load_chunk, run

__all__ = ["run", "MCResult", "run_chunk", "chunk_size", "balanced", "TRAJECTORY",
           "use_compilation_cache", "load_chunk", "input_columns",
           "spec_json", "dispersions_from_json", "statistics", "OUTCOMES", "PERCENTILES",
           "PROBABILITIES", "MANIFEST_VERSION", "MAX_CHUNK"]
