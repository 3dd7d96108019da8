"""``sixdof cases``: list the shipped cases with their descriptions."""

from __future__ import annotations

import tomllib


def add_parser(sub) -> None:
    sub.add_parser("cases", help="list the shipped cases",
                   description="List the case files shipped with sixdof_jax.")


def main(args) -> int:
    from sixdof_jax.io import case_path, list_cases

    names = list_cases()
    width = max((len(n) for n in names), default=0)
    for n in names:
        try:
            with open(case_path(n), "rb") as fh:
                desc = tomllib.load(fh).get("description", "")
        except (OSError, tomllib.TOMLDecodeError) as e:  # a broken shipped file: say so
            desc = f"(unreadable: {e})"
        print(f"{n:<{width}}  {desc}")
    return 0
