"""``python -m oracles.openfoam.newcase DIR [--case NAME]``: copy a shipped OpenFOAM case.

The copy is the directory to serve: ``sixdof serve --oracle openfoam --project DIR``.
"""

from __future__ import annotations

import argparse
import os
import sys

from .project import SHIPPED_CASES, copy_case


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m oracles.openfoam.newcase",
                                description="Copy a shipped OpenFOAM case (docs/openfoam.md).")
    p.add_argument("dir", help="the new case directory (must not exist)")
    p.add_argument("--case", default=SHIPPED_CASES[0], choices=SHIPPED_CASES)
    args = p.parse_args(argv)
    if os.path.exists(args.dir):
        print(f"error: {args.dir} exists; give a new directory", file=sys.stderr)
        return 2
    print(copy_case(args.dir, args.case))
    return 0


if __name__ == "__main__":
    sys.exit(main())
