"""Execute notebooks and save them WITH their outputs (plots visible on GitHub without a run).

    python tools/execute_notebooks.py notebooks/quickstart.ipynb [...] [--cwd DIR]

Each runs with nbclient (as nbmake does in CI), in its own directory unless ``--cwd`` says
otherwise, 600 s per cell at most; the executed notebook replaces the file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("notebooks", nargs="+", type=Path)
    ap.add_argument("--cwd", type=Path, default=None)
    args = ap.parse_args(argv)
    for path in args.notebooks:
        nb = nbformat.read(path, as_version=4)
        t0 = time.perf_counter()
        NotebookClient(nb, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(args.cwd or path.parent)}}).execute()
        nbformat.write(nb, path)
        print(f"{path}: executed in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
