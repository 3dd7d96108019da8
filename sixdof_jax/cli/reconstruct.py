"""``sixdof reconstruct CASE DATA.csv [DATA2.csv ...] --out DIR``: fit range data (docs/reconstruct.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sixdof_jax.cli._common import err as _err


def add_parser(sub) -> None:
    r = sub.add_parser(
        "reconstruct", help="fit initial states and aero coefficients to ballistic-range data",
        description="Fit a case's [fit] parameters to one or more shots' station CSV files "
                    "and write fit.json, residuals.csv and residuals.png.")
    r.add_argument("case", help="a reconstruction case file (.toml) with a [fit] table")
    r.add_argument("data", nargs="+", type=Path,
                   help="station CSV file(s), one per shot, or the names of shipped ones "
                        "(sixdof cases --long lists them)")
    r.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output directory (created if missing)")
    r.add_argument("--no-plot", action="store_true", help="skip residuals.png")


def main(args) -> int:
    from sixdof_jax.estimate import (
        FitError,
        ParameterError,
        RangeDataError,
        fit,
        load_fit_case,
        read_range_csv,
    )
    from sixdof_jax.estimate.report import write_outputs
    from sixdof_jax.io import CaseError

    try:
        case, settings = load_fit_case(args.case)
        if case.is_coupled:  # the fit runs the plain propagator: refuse rather than ignore
            raise CaseError(f"case {case.name!r} has [coupling]/[startup] (the coupled "
                            f"driver); sixdof reconstruct fits with the plain propagator only")
        from sixdof_jax.cli._shipped import range_path

        shots = [read_range_csv(range_path(p)) for p in args.data]  # or shipped names
    except (CaseError, RangeDataError, FitError, ParameterError) as e:
        _err(str(e))
        return 2
    try:
        with np.errstate(all="ignore"):  # data that overflow end in the message below
            res = fit(case.model, shots, settings)
    except (FitError, ParameterError) as e:
        _err(str(e))
        return 2
    except ValueError as e:  # the propagator's checks, or numpy's on data it cannot fit
        _err(f"cannot fit {', '.join(str(p) for p in args.data)}: {type(e).__name__}: {e}")
        return 2
    try:
        written = write_outputs(args.out, res, plots=not args.no_plot)
    except OSError as e:
        _err(f"cannot write outputs to {str(args.out)!r}: {e}")
        return 1
    print(f"fit of {len(shots)} shot(s), {sum(s.t_s.size for s in shots)} stations: "
          f"{'converged' if res.converged else 'NOT converged'} after {res.iterations} "
          f"iterations ({res.message}); s^2 = {res.s2:.3g}")
    for i, nm in enumerate(res.names[: len(res.layout.aero)]):
        print(f"  {nm:8s} = {res.value[i]: .6g} +- {res.sigma[i]:.3g}")
    for w in res.warnings:
        print(f"  warning: {w}")
    print("  wrote " + ", ".join(str(p) for p in written))
    return 0 if res.converged else 1
