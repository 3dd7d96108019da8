"""Progress of a long run, passed to it as an object.

A progress reporter is any object with ``start(total)``, ``update(n)`` and ``close()``. The
propagator calls ``start`` before the run, ``update(1)`` from the compiled program after
each saved block of steps (a host callback), and ``close`` at the end. It is a static argument
of the compiled program, hashed by identity (two equal reporters are two programs, each
driving its own): reuse one reporter object across runs to reuse the program, or pass
``progress=True`` for a fresh :class:`TqdmProgress` (compiled for it). A reporter is for
display only: an exception from its ``update`` or ``close`` is a ``RuntimeWarning`` and the
run's result is kept (one from ``start``, before the run, is raised). Under ``jit`` the
three calls happen when the compiled program runs, once per call of it.
"""

from __future__ import annotations

import warnings

from sixdof_jax._pytree import Identity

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


class _Held(Identity):
    """A reporter as the compiled program holds it: keyed by the reporter's identity (a
    program traced for one reporter must not drive an equal other one), its ``update`` and
    ``close`` failures warned about instead of losing the run."""

    __slots__ = ()

    def start(self, total: int) -> None:
        self.obj.start(total)

    def update(self, n: int = 1) -> None:
        try:
            self.obj.update(n)
        except Exception as e:  # noqa: BLE001 (a display must not end the run)
            _warn(self.obj, "update", e)

    def close(self) -> None:
        try:
            self.obj.close()
        except Exception as e:  # noqa: BLE001
            _warn(self.obj, "close", e)


def _warn(obj, method: str, e: Exception) -> None:
    warnings.warn(f"progress reporter {type(obj).__name__}.{method}() raised "
                  f"{type(e).__name__}: {e}; the run goes on", RuntimeWarning, stacklevel=3)


def as_progress(progress):
    """``None`` for ``None``/``False``, else the reporter as the program holds it (hashed by
    identity, ``update``/``close`` failures warned): a new :class:`TqdmProgress` for
    ``True``, or the object once it is checked to have the three methods.

    Raises:
        TypeError: for an object without ``start``, ``update`` and ``close``.
    """
    if progress is None or progress is False:
        return None
    if isinstance(progress, _Held):
        return progress
    if progress is True:
        return _Held(TqdmProgress())
    missing = [m for m in ("start", "update", "close") if not callable(getattr(progress, m, None))]
    if missing:
        raise TypeError(f"progress must be True, False, None or an object with start(total), "
                        f"update(n) and close(); {type(progress).__name__} lacks "
                        f"{', '.join(missing)}")
    return _Held(progress)
