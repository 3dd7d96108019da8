"""The shipped example inputs beyond the case files: range data (``sixdof_jax/data/range``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["range_dir", "range_files", "range_path"]


def range_dir() -> Path:
    """The directory of the shipped range data (station CSVs and ``truth.json``)."""
    return Path(str(resources.files("sixdof_jax") / "data" / "range"))


def range_files() -> list[str]:
    """Names of the shipped station CSV files, sorted."""
    d = range_dir()
    return sorted(p.name for p in d.iterdir() if p.suffix == ".csv") if d.is_dir() else []


def range_path(name: str | Path) -> Path:
    """A data argument of ``sixdof reconstruct``: an existing file wins; otherwise a bare name
    (``anf_shot1`` or ``anf_shot1.csv``) of a shipped station file; otherwise the argument
    unchanged (the reader then reports it missing)."""
    p = Path(name)
    if p.is_file() or p.parent != Path("."):
        return p
    shipped = range_dir() / (p.name if p.suffix == ".csv" else p.name + ".csv")
    return shipped if shipped.is_file() else p
