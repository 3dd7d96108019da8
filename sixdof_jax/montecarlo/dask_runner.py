"""Monte Carlo chunks on a Dask distributed cluster (the optional ``.[dask]`` extra).

The client (:func:`sixdof_jax.montecarlo.run` with ``scheduler=``) submits one task per
missing chunk; a task is :func:`chunk_task` with plain data only: the case file's path, the
dispersions as JSON-able dicts, the seed and the sample range. Each worker process loads the
case, compiles the chunk program once (cached per process) and returns the chunk's arrays; the
client writes each chunk file as its task completes. Sample ``i`` depends only on
``(seed, i)`` and the chunk size is the client's, so the results are those of a local run.

Workers need what a local run needs (``docs/montecarlo.md``): this package importable (the
task itself switches on ``jax_enable_x64``), the case file at the same path, and, to use several
cores per worker, ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` in the worker's
environment before it starts (or one single-threaded worker per core).

Dask moves task arguments and results with its own serialization (pickle between the
cluster's processes): run the scheduler on a private network or with TLS, never on an
address others can reach. Nothing here unpickles a file.
"""

from __future__ import annotations

import jax

from sixdof_jax.io import load_case
from sixdof_jax.montecarlo.chunks import dispersions_from_json, run_chunk, spec_json

__all__ = ["chunk_task", "run_chunks_dask"]

_CASES: dict = {}


def chunk_task(case_ref, spec: list[dict], seed: int, start: int, stop: int, size: int,
               save_every: int | None = None):
    """One chunk on a worker: ``case_ref`` is a case file path or a shipped case name.

    Returns:
        The chunk's ``{column: array}`` (:func:`sixdof_jax.montecarlo.chunks.run_chunk`).
    """
    jax.config.update("jax_enable_x64", True)  # a worker is a process of its own
    case = _CASES.get(case_ref)
    if case is None:
        _CASES.clear()
        case = _CASES[case_ref] = load_case(case_ref)
    return run_chunk(case, dispersions_from_json(spec), seed, start, stop, size=size,
                     save_every=save_every)


def run_chunks_dask(scheduler, case, dispersions, seed, bounds, todo, size, finished, *,
                    timeout_s=None, save_every=None) -> None:
    """Run chunks ``todo`` (indices into ``bounds``) on the cluster at ``scheduler``.

    Arguments:
        scheduler: a scheduler address (``"tcp://127.0.0.1:8786"``) or a
            ``distributed.Client``.
        finished: called as ``finished(k, row)`` for each chunk as it completes.
        timeout_s: seconds to wait for the connection and for each result (``None``: no
            limit).

    Raises:
        ImportError: without ``dask[distributed]`` (``pip install sixdof_jax[dask]``).
        ValueError: a case without a file (workers load the case from its path).
    """
    try:
        from distributed import Client, as_completed
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError("--scheduler needs Dask distributed: pip install "
                          "'sixdof_jax[dask]' (or 'dask[distributed]')") from e
    if case.path is None:
        raise ValueError("a Dask run needs a case loaded from a file (workers load it from "
                         "case.path); save the case as TOML first")
    spec = spec_json(dispersions)
    own = not isinstance(scheduler, Client)
    client = Client(scheduler, timeout=timeout_s or "30s") if own else scheduler
    try:
        futures = {client.submit(chunk_task, case.path, spec, int(seed), bounds[k][0],
                                 bounds[k][1], int(size), save_every,
                                 key=f"sixdof-mc-{seed}-{k}-"
                                 f"{bounds[k][0]}", pure=False): k for k in todo}
        for fut in as_completed(list(futures), timeout=timeout_s):
            finished(futures[fut], fut.result(timeout=timeout_s))
    finally:
        if own:
            client.close()
