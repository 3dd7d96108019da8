"""``sixdof cases [--long]``: list the shipped cases with their descriptions.

``--long`` also says which commands each case serves (from the tables it has: every case runs
with ``sixdof run``; ``[dispersions]``: ``sixdof montecarlo``; ``[fit]``: ``sixdof
reconstruct``, with the shipped range data; ``[coupling]``/``[startup]``: the coupled driver)
and lists the shipped range data.
"""

from __future__ import annotations

import textwrap
import tomllib

#: case-file table -> (command, what it is for); a command only where it exists (cli.COMMANDS)
SERVES = (
    ("dispersions", "montecarlo", "sixdof montecarlo {name} --samples 100 --seed 1 --out DIR"),
    ("fit", "reconstruct", "sixdof reconstruct {name} {data} --out DIR"),
    ("target", "target", "sixdof target {name} --out DIR"),
)


def add_parser(sub) -> None:
    p = sub.add_parser("cases", help="list the shipped cases",
                       description="List the case files shipped with sixdof_jax.")
    p.add_argument("--long", action="store_true",
                   help="also say which commands each case serves, with an example command "
                        "line, and list the shipped range data")


def _commands(name: str, data: dict, range_files: list[str]) -> list[str]:
    """Example command lines of the commands that case ``name`` serves."""
    from sixdof_jax.cli import COMMANDS

    coupled = "coupling" in data or "startup" in data
    lines = [f"sixdof run {name} --out DIR" + ("   (the coupled driver: substeps, jets, "
                                              "startup history)" if coupled else "")]
    shots = " ".join(f for f in range_files if f.startswith(name.split("_")[0] + "_")) \
        or "SHOT.csv ..."
    for table, command, example in SERVES:
        if table in data and command in COMMANDS:
            lines.append(example.format(name=name, data=shots))
    return lines


def main(args) -> int:
    from sixdof_jax.cli._shipped import range_dir, range_files
    from sixdof_jax.io import case_path, list_cases

    names = list_cases()
    width = max((len(n) for n in names), default=0)
    files = range_files()
    for n in names:
        data = {}
        try:
            with open(case_path(n), "rb") as fh:
                data = tomllib.load(fh)
            desc = data.get("description", "")
        except (OSError, tomllib.TOMLDecodeError) as e:  # a broken shipped file: say so
            desc = f"(unreadable: {e})"
        if not getattr(args, "long", False):
            print(f"{n:<{width}}  {desc}")
            continue
        print(n)
        for line in textwrap.wrap(desc, 92):
            print(f"    {line}")
        for line in _commands(n, data, files):
            print(f"    $ {line}")
    if getattr(args, "long", False):
        print(f"\nshipped range data ({range_dir()}; give them to sixdof reconstruct by name):")
        print("    " + (" ".join(files) if files else "(none)") + "  truth.json")
    return 0
