"""Read typed, unit-converted values from TOML tables, with errors that name ``[table] key``.

The reading half of the case-file machinery: :class:`Table` wraps one parsed TOML table and
hands out numbers, strings and arrays, checked and converted to SI, raising
:class:`CaseError` with messages such as ``nesc.toml: [vehicle] m_kg: must be > 0, got -1.0``.
Unknown keys are errors too, with a "did you mean" hint. TOML is parsed with :mod:`tomllib`:
data only, no ``eval``, no pickle. What each table means is in :mod:`sixdof_jax.io.builders`;
the schema is ``docs/cases.md``.
"""

from __future__ import annotations

import difflib
import math

import numpy as np

from sixdof_jax._checks import f64  # noqa: F401  (re-exported: builders use reader.f64)

__all__ = ["CaseError", "Table", "FT_M", "SLUG_KG", "SLUG_FT2", "DEG", "typename", "hint", "f64"]

FT_M = 0.3048  #: metres per foot (exact)
SLUG_KG = 14.593902937  #: kilograms per slug
SLUG_FT2 = SLUG_KG * FT_M**2  #: kg m^2 per slug ft^2
DEG = math.pi / 180.0  #: radians per degree


#: TOML's integers are 64-bit (the spec: one that is not is an error); tomllib takes any
INT64 = (-(2**63), 2**63 - 1)


def _digits(v: int) -> int:
    # not len(repr(v)): Python refuses to print an int of more than 4300 digits
    return max(1, int(v.bit_length() * math.log10(2)))


class CaseError(ValueError):
    """A case file that cannot be turned into a run; the message names table and key."""


def typename(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "a table"
    return type(v).__name__


def hint(key: str, candidates) -> str:
    close = difflib.get_close_matches(key, list(candidates), n=1, cutoff=0.6)
    if not close:
        low = {c.lower(): c for c in candidates}
        close = [low[key.lower()]] if key.lower() in low else []
    return f" (did you mean {close[0]!r}?)" if close else ""


class Table:
    """One TOML table that knows where it is (file and table name), for error messages."""

    def __init__(self, source: str, name: str, data: dict):
        self.source, self.name, self.data = source, name, data

    def where(self, key: str | None = None) -> str:
        tab = f"[{self.name}]" if self.name else "top level"
        return f"{self.source}: {tab}" + (f" {key}" if key else "")

    def error(self, key: str | None, msg: str) -> CaseError:
        return CaseError(f"{self.where(key)}: {msg}")

    def allow(self, keys, context: str = "") -> None:
        """Reject keys outside ``keys`` (with a suggestion and the accepted list)."""
        keys = list(keys)
        for k in self.data:
            if k not in keys:
                raise self.error(k, f"unknown key{context}{hint(k, keys)}; accepted: "
                                    f"{', '.join(keys)}")

    def has(self, key: str) -> bool:
        return key in self.data

    def table(self, key: str, form: str = "a table") -> "Table | None":
        """The sub-table ``key`` as a :class:`Table` named ``[name.key]``, or ``None`` when it
        is absent.

        Raises:
            CaseError: the value is not a table (``form`` says what is accepted).
        """
        if key not in self.data:
            return None
        v = self.data[key]
        if not isinstance(v, dict):
            raise self.error(key, f"must be {form}, got {typename(v)}")
        return Table(self.source, f"{self.name}.{key}", v)

    def string(self, key, *, default=None, choices=None):
        if key not in self.data:
            if default is None:
                raise self.error(key, "missing required key" + (
                    f"; accepted values: {', '.join(map(repr, choices))}" if choices else ""))
            return default
        v = self.data[key]
        if not isinstance(v, str):
            acc = f"one of {', '.join(map(repr, choices))}" if choices else "a string"
            raise self.error(key, f"must be {acc}, got {typename(v)} {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"{v!r} is not one of {', '.join(map(repr, choices))}"
                                  f"{hint(v, choices)}")
        return v

    def _num(self, key, v, *, integer=False):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (
                integer and not isinstance(v, int)):
            kind = "an integer" if integer else "a number"
            raise self.error(key, f"must be {kind}, got {typename(v)} {v!r}")
        if isinstance(v, int) and not INT64[0] <= v <= INT64[1]:
            raise self.error(key, f"must be a {'64-bit integer' if integer else 'number'}, "
                                  f"got an integer of about {_digits(v)} digits (TOML's "
                                  f"integers are 64-bit)")
        if not math.isfinite(v):
            raise self.error(key, f"must be finite, got {v!r}")
        return v if integer else float(v)

    def number(self, key, *, default=None, required=False, positive=False, nonneg=False,
               integer=False, scale=1.0, lo=None, hi=None):
        if key not in self.data:
            if required:
                raise self.error(key, "missing required key")
            return default
        v = self._num(key, self.data[key], integer=integer)
        if positive and not v > 0:
            raise self.error(key, f"must be > 0, got {v!r}")
        if nonneg and not v >= 0:
            raise self.error(key, f"must be >= 0, got {v!r}")
        if lo is not None and v < lo or hi is not None and v > hi:
            raise self.error(key, f"must be in [{lo}, {hi}], got {v!r}")
        return v * scale if not integer else v

    def array(self, key, shapes, *, scale=1.0):
        """A numeric array whose shape is one of ``shapes`` (e.g. ``[(3,), (3, 3)]``)."""
        v = self.data[key]
        want = " or ".join(_shape_words(s) for s in shapes)
        if not isinstance(v, list):
            raise self.error(key, f"must be {want}, got {typename(v)} {v!r}")
        try:
            a = _nested_numbers(v)
        except _NotNumeric as e:
            raise self.error(key, f"must be {want} of numbers, got {e}") from None
        if not any(len(a.shape) == len(s) and all(w in (-1, n) for w, n in zip(s, a.shape))
                   for s in shapes):
            raise self.error(key, f"must be {want}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise self.error(key, f"must be finite, got {v!r}")
        return a * scale

    def _one_of(self, options, required, what):
        """The one spelling of a quantity that is present (``None`` if absent, not required)."""
        present = [k for k in options if k in self.data]
        if len(present) > 1:
            raise self.error(None, f"give one of {', '.join(present)}, not several")
        if not present:
            if required:
                raise self.error(" | ".join(options), f"missing required {what}")
            return None
        return present[0]

    def alternatives(self, options, *, required=False, what="value", **num_kw):
        """Exactly one of several spellings of a quantity: ``options = {key: scale}``.

        Returns ``(key, value_in_SI)`` or ``(None, None)`` when absent and not required.
        """
        k = self._one_of(options, required, what)
        if k is None:
            return None, None
        return k, self.number(k, scale=options[k], required=True, **num_kw)

    def array_alternatives(self, options, shapes, *, required=False, what="value"):
        """As :meth:`alternatives`, for an array of one of ``shapes``."""
        k = self._one_of(options, required, what)
        if k is None:
            return None, None
        return k, self.array(k, shapes, scale=options[k])


class _NotNumeric(Exception):
    pass


def _nested_numbers(v):
    def check(x):
        if isinstance(x, list):
            return [check(y) for y in x]
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise _NotNumeric(f"{typename(x)} {x!r}")
        if isinstance(x, int) and not INT64[0] <= x <= INT64[1]:
            raise _NotNumeric(f"an integer of about {_digits(x)} digits (TOML's integers "
                              f"are 64-bit)")
        return float(x)

    out = check(v)
    try:
        return np.asarray(out, dtype=float)
    except ValueError:  # ragged
        raise _NotNumeric(f"a ragged array {v!r}") from None


def _shape_words(s) -> str:
    if len(s) == 1:
        return f"an array of {s[0]}" if s[0] > 0 else "a 1-D array"
    return f"a {s[0]}x{s[1]} array" if s[0] > 0 else f"an array of rows of {s[1]}"


