"""A fingerprint of what determines a run: SHA-256 of a canonical encoding of Python data.

:func:`canonical` turns a pytree (a model, a state, settings) into plain JSON data that does not
depend on the machine: every array leaf as its dtype name, shape and values (floats as exact
hex strings, ``float.hex``), every frozen dataclass or NamedTuple as its qualified type name and
its fields (static fields included: they are the program's structure), tuples, lists, dicts,
enums by name, functions and classes by qualified name. Any other object (an oracle, an error
log: mutable, or holding a server address) is encoded by its qualified type name only; what a
run needs to know of such an object goes into a part of its own. The values are those stored in
the arrays, never results of XLA arithmetic, so the same inputs give the same hash anywhere.

:func:`fingerprint` hashes a dict of named parts separately (``{"sha256": ..., "parts":
{name: sha256}}``), so that :func:`differing` can name the part that changed.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math

import numpy as np

__all__ = ["canonical", "digest", "fingerprint", "differing"]

_MAX_DEPTH = 64


def _qualname(obj) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', type(obj).__name__)}"


def _float(x: float) -> str:
    return float.hex(float(x)) if math.isfinite(x) else repr(float(x))


def _array(a: np.ndarray) -> list:
    a = np.asarray(a)
    flat = a.ravel()
    if a.dtype.kind == "f":
        data = [_float(v) for v in flat.tolist()]
    elif a.dtype.kind == "c":
        data = [[_float(v.real), _float(v.imag)] for v in flat.tolist()]
    elif a.dtype.kind in "biu":
        data = [int(v) for v in flat.tolist()]
    else:
        data = [str(v) for v in flat.tolist()]
    return ["a", a.dtype.name, list(a.shape), data]


def canonical(obj, _depth: int = 0):
    """``obj`` as plain, machine-independent JSON data (module docstring).

    Raises:
        TypeError: nesting deeper than 64 (an abstract value, a tracer, raises JAX's error).
    """
    if _depth > _MAX_DEPTH:
        raise TypeError("canonical: structure nested deeper than 64 levels (a cycle?)")
    d = _depth + 1
    if obj is None:
        return ["n"]
    if isinstance(obj, enum.Enum):
        return ["e", _qualname(type(obj)), obj.name]
    if isinstance(obj, bool):
        return ["b", obj]
    if isinstance(obj, int):
        return ["i", obj]
    if isinstance(obj, float):
        return ["f", _float(obj)]
    if isinstance(obj, complex):
        return ["c", _float(obj.real), _float(obj.imag)]
    if isinstance(obj, str):
        return ["s", obj]
    if isinstance(obj, (bytes, bytearray)):
        return ["y", bytes(obj).hex()]
    if isinstance(obj, (np.ndarray, np.generic)):
        return _array(obj)
    if hasattr(obj, "__array__") and hasattr(obj, "shape") and hasattr(obj, "dtype"):
        return _array(np.asarray(obj))  # a jax.Array: its stored values
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        params = getattr(type(obj), "__dataclass_params__", None)
        if params is None or not params.frozen:  # mutable: its state is no setting
            return ["o", _qualname(type(obj))]
        return ["d", _qualname(type(obj)),
                [[f.name, canonical(getattr(obj, f.name), d)] for f in dataclasses.fields(obj)]]
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        return ["t", _qualname(type(obj)),
                [[k, canonical(v, d)] for k, v in zip(obj._fields, obj)]]
    if isinstance(obj, tuple):
        return ["u", [canonical(v, d) for v in obj]]
    if isinstance(obj, list):
        return ["l", [canonical(v, d) for v in obj]]
    if isinstance(obj, dict):
        items = [[canonical(k, d), canonical(v, d)] for k, v in obj.items()]
        return ["m", sorted(items, key=lambda kv: json.dumps(kv[0], sort_keys=True))]
    if isinstance(obj, type) or callable(obj) and hasattr(obj, "__qualname__"):
        return ["k", _qualname(obj)]
    return ["o", _qualname(type(obj))]


def digest(obj) -> str:
    """SHA-256 (hex) of :func:`canonical` of ``obj``, encoded as compact sorted JSON."""
    text = json.dumps(canonical(obj), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def fingerprint(parts: dict) -> dict:
    """``{"sha256": hash of all, "parts": {name: hash}}`` of named parts (module docstring)."""
    hashes = {str(k): digest(v) for k, v in parts.items()}
    whole = hashlib.sha256(json.dumps(hashes, sort_keys=True).encode("ascii")).hexdigest()
    return {"sha256": whole, "parts": hashes}


def differing(saved, now: dict) -> list[str]:
    """The part names whose hashes differ between a saved :func:`fingerprint` and ``now``
    (a part present in one only counts); ``["fingerprint"]`` when ``saved`` is not one."""
    if not (isinstance(saved, dict) and isinstance(saved.get("parts"), dict)):
        return ["fingerprint"]
    a, b = saved["parts"], now["parts"]
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
