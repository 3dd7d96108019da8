"""Input and output: case files (reader, builders, cases), result tables, CSV/JSON and plots.

* :mod:`~sixdof_jax.io.case` — load a TOML case file into a :class:`Case` and run it;
* :mod:`~sixdof_jax.io.reader` — typed, unit-converting table reads with ``[table] key`` errors;
* :mod:`~sixdof_jax.io.builders` — each table to its model object, by a registry of models;
* :mod:`~sixdof_jax.io.outputs` — trajectory tables, CSV and JSON summaries;
* :mod:`~sixdof_jax.io.plots` — PNG plots.
"""

from sixdof_jax.io.case import (
    Case,
    case_path,
    list_cases,
    list_vehicles,
    load_case,
    parse_case,
    run_case,
)
from sixdof_jax.io.reader import FT_M, SLUG_KG, CaseError

__all__ = ["Case", "CaseError", "load_case", "parse_case", "run_case", "list_cases",
           "list_vehicles", "case_path", "FT_M", "SLUG_KG"]
