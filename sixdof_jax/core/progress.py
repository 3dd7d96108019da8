"""Progress of a long run, passed to it as an object.

A progress reporter is any object with ``start(total)``, ``update(n)`` and ``close()``. The
propagator calls ``start`` before the run, ``update(1)`` from the compiled program after
each saved block of steps (a host callback), and ``close`` at the end. It is a static argument
of the compiled program, hashed by identity: reuse one reporter object across runs to reuse
the program, or pass ``progress=True`` for a fresh :class:`TqdmProgress` (compiled for it).
"""

from __future__ import annotations

__all__ = ["TqdmProgress", "as_progress"]


class TqdmProgress:
    """A tqdm bar (``tqdm.auto``: a widget in notebooks, text in a terminal), one per run."""

    def __init__(self, desc: str = "propagate", unit: str = "block", **tqdm_kwargs):
        self.desc, self.unit, self.kwargs = desc, unit, tqdm_kwargs
        self._bar = None

    def start(self, total: int) -> None:
        from tqdm.auto import tqdm  # imported when a bar is first shown

        self.close()
        self._bar = tqdm(total=total, desc=self.desc, unit=self.unit, **self.kwargs)

    def update(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def as_progress(progress):
    """``None`` for ``None``/``False``, a new :class:`TqdmProgress` for ``True``, else the
    object itself once it is checked to have the three methods.

    Raises:
        TypeError: for an object without ``start``, ``update`` and ``close``.
    """
    if progress is None or progress is False:
        return None
    if progress is True:
        return TqdmProgress()
    missing = [m for m in ("start", "update", "close") if not callable(getattr(progress, m, None))]
    if missing:
        raise TypeError(f"progress must be True, False, None or an object with start(total), "
                        f"update(n) and close(); {type(progress).__name__} lacks "
                        f"{', '.join(missing)}")
    return progress
