"""``sixdof run CASE`` as a whole process against the ``import jax`` floor, in one run.

Times, taking turns round by round (so that the load of a shared machine falls on each alike;
the warm rounds first, then the cold ones, each with its floor):

* the floor: ``python -c "import jax, jax.numpy as jnp; jnp.zeros(3)"`` (importing JAX and
  starting its CPU backend, which any run pays);
* ``sixdof run CASE`` warm: a cache that a first run filled (kept executables,
  ``sixdof_jax/cli/_exported.py``);
* ``sixdof run CASE`` cold: a fresh, empty cache directory each time;
* with ``--baseline DIR``, the same two for another checkout (e.g. ``git worktree add``).

Each run is a new process (``python -m sixdof_jax.cli``, the tree on ``PYTHONPATH``, one CPU
device as a user runs it; the trees' byte code compiled first, as an installed package's
is). Prints medians, the ratio of warm to the floor and cold minus the floor (the aims of
issue 22: warm <= 1.2x, cold <= floor + 2.5 s), the CPU seconds of each child (user +
system, less sensitive to the others' load than wall time), the commit and the load average.
A warm run that wrote or removed a kept file was not warm (the code changed under it, e.g.
another engineer's edits of the checkout): it is counted and said.

    python benchmarks/bench_cli.py [--case nesc_06] [--repeats 5] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FLOOR = "import jax, jax.numpy as jnp; jnp.zeros(3)"


def commit(root: Path) -> str:
    """The checkout's commit, with ``+dirty`` when its tracked files differ from it."""
    def git(*a):
        return subprocess.run(["git", "-C", str(root), *a], capture_output=True, text=True)

    head = git("rev-parse", "--short", "HEAD").stdout.strip() or "?"
    dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    return head + ("+dirty" if dirty else "")


def timed(cmd: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s of the child) of one process, which must succeed. ``cwd`` is outside
    every checkout: ``python -m`` puts the working directory before ``PYTHONPATH``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        sys.exit(f"bench_cli: {' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


class Version:
    """One checkout's ``sixdof run``: its environment, its warm cache, its runs."""

    def __init__(self, label: str, root: Path, case: str, tmp: Path):
        self.label, self.root, self.case, self.tmp = label, root, case, tmp / label
        self.warm_cache = self.tmp / "warm"
        self.env = {**os.environ,
                    "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
        self.env.pop("XLA_FLAGS", None)  # one device, as a user runs it
        self.n_cold = 0
        self.not_warm = 0

    def _run(self, cache: Path) -> tuple[float, float]:
        env = {**self.env, "SIXDOF_JAX_CACHE": str(cache)}
        return timed([sys.executable, "-m", "sixdof_jax.cli", "run", self.case, "--out",
                      str(self.tmp / "out")], env, self.tmp.parent)

    def _kept(self) -> dict[str, int]:
        return {p.name: p.stat().st_mtime_ns for p in self.warm_cache.rglob("*")
                if p.is_file()}

    def fill(self) -> None:
        self._run(self.warm_cache)

    def warm(self) -> tuple[float, float]:
        before = self._kept()
        out = self._run(self.warm_cache)
        if self._kept() != before:  # it compiled: the code changed since fill()
            self.not_warm += 1
        return out

    def cold(self) -> tuple[float, float]:
        self.n_cold += 1
        return self._run(self.tmp / f"cold{self.n_cold}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="nesc_06", help="a shipped case or a case file")
    ap.add_argument("--repeats", type=int, default=5, help="rounds (each times every row)")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout, timed taking turns with this one")
    args = ap.parse_args(argv)
    if args.baseline is not None and not (args.baseline / "sixdof_jax").is_dir():
        ap.error(f"--baseline {args.baseline}: no sixdof_jax package there")
    roots = [("this", REPO)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    load0 = os.getloadavg()
    times: dict[str, list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        case = str(Path(args.case).resolve()) if Path(args.case).is_file() else args.case
        versions = [Version(label, root, case, Path(tmp)) for label, root in roots]
        floor_env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        for v in versions:
            # byte code, as an installed package has it (JAX's is in site-packages; with
            # PYTHONDONTWRITEBYTECODE set, a checkout would compile its sources every run)
            subprocess.run([sys.executable, "-m", "compileall", "-q", str(v.root / "sixdof_jax"),
                            str(v.root / "oracles")], check=True, capture_output=True)
            v.fill()
        for kind in ("warm", "cold"):  # warm rounds first: a cold run loads the machine
            for i in range(max(1, args.repeats)):
                times.setdefault("floor", []).append(
                    timed([sys.executable, "-c", FLOOR], floor_env, Path(tmp)))
                for v in versions[::1 if i % 2 == 0 else -1]:  # each goes first in turn
                    times.setdefault(f"{v.label} {kind}", []).append(getattr(v, kind)())
    load1 = os.getloadavg()

    def med(row, i):
        return statistics.median(t[i] for t in times[row])

    floor, floor_cpu = med("floor", 0), med("floor", 1)
    print(f"# sixdof run {args.case}: whole processes, medians of {args.repeats} rounds taking "
          f"turns (floor: {2 * args.repeats}); python {sys.version.split()[0]}")
    for label, root in roots:
        print(f"# {label}: {root} at {commit(root)}")
    print(f"# load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} at the start, "
          f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} at the end "
          f"({os.cpu_count()} CPUs)")
    hdr = (f"{'run':16s} {'wall s':>7s} {'min':>6s} {'max':>6s} {'x floor':>8s} "
           f"{'- floor s':>10s} {'CPU s':>6s} {'CPU x floor':>12s}")
    print(hdr)
    print("-" * len(hdr))
    for row, ts in times.items():
        w, c = med(row, 0), med(row, 1)
        walls = [t[0] for t in ts]
        print(f"{row:16s} {w:7.2f} {min(walls):6.2f} {max(walls):6.2f} {w / floor:8.2f} "
              f"{w - floor:10.2f} {c:6.2f} {c / floor_cpu:12.2f}")
    for v in versions:
        if v.not_warm:
            print(f"# {v.label}: {v.not_warm} of {args.repeats} warm runs compiled (the code "
                  f"changed during the run): not warm")
    print("# aims (issue 22): warm <= 1.2x the floor; cold <= the floor + 2.5 s")


if __name__ == "__main__":
    main()
