"""Trajectory reconstruction from ballistic-range data (``docs/reconstruct.md``).

* :mod:`~sixdof_jax.estimate.rangedata` — the station CSV format, read and validated;
* :mod:`~sixdof_jax.estimate.parameters` — free parameters, initial states, packing;
* :mod:`~sixdof_jax.estimate.config` — the case file's ``[fit]`` table;
* :mod:`~sixdof_jax.estimate.fit` — the output-error fit (Levenberg–Marquardt, exact Jacobians);
* :mod:`~sixdof_jax.estimate.report` — ``fit.json``, ``residuals.csv``, residual plots.
"""

from sixdof_jax.estimate.config import load_fit_case, parse_fit_case
from sixdof_jax.estimate.fit import FitError, FitResult, FitSettings, fit, predict
from sixdof_jax.estimate.parameters import INITIAL, ParameterError
from sixdof_jax.estimate.rangedata import RangeData, RangeDataError, range_data, read_range_csv
from sixdof_jax.estimate.report import fit_summary, write_outputs

__all__ = ["fit", "predict", "FitSettings", "FitResult", "FitError", "ParameterError", "INITIAL",
           "RangeData", "RangeDataError", "read_range_csv", "range_data", "load_fit_case",
           "parse_fit_case", "fit_summary", "write_outputs"]
