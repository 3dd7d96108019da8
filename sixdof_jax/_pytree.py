"""Frozen dataclasses registered as JAX pytrees.

Fields are array leaves unless declared with ``static()``; static fields (model choices,
step counts) are part of the compiled program, so changing them recompiles.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax


def static(default: Any = dataclasses.MISSING, **kwargs):
    """A dataclass field that is static (metadata, not a leaf)."""
    md = dict(kwargs.pop("metadata", {}) or {}, static=True)
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=md, **kwargs)
    return dataclasses.field(default=default, metadata=md, **kwargs)


def pytree_dataclass(cls):
    """Decorator: ``@dataclass(frozen=True)`` + ``jax.tree_util.register_dataclass``."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


class Identity:
    """A static key for an object: hashed and compared by identity (also when the object is
    unhashable or defines its own equality), so a program compiled for one object is never
    reused for an equal other one."""

    __slots__ = ("obj",)

    def __init__(self, obj):
        self.obj = obj

    def __hash__(self):
        return id(self.obj)

    def __eq__(self, other):
        return isinstance(other, Identity) and other.obj is self.obj


_MISSING = object()


def replace(tree, where, value=_MISSING, /):
    """A copy of ``tree`` with the parts at dotted paths replaced (nested ``dataclasses.replace``).

    In the spirit of ``equinox.tree_at``, for the frozen dataclasses, NamedTuples, tuples,
    lists and dicts this package builds models from. A path names attributes, NamedTuple
    fields, sequence indices or dict keys, separated by dots::

        replace(model, "aero.C_D", 0.2)
        replace(model, {"vehicle.m_kg": 2.0, "aero.terms.0.C_D": 0.3,
                        "aero.params.C_mq": -250.0})

    Nothing is checked or converted, so ``value`` may be a tracer (``jax.grad`` through a
    replaced leaf works) and the result shares every untouched part with ``tree``.

    Raises:
        KeyError: a path that does not exist, naming the missing part and what exists there.
    """
    changes = where if isinstance(where, dict) else {where: value}
    if not isinstance(where, dict) and value is _MISSING:
        raise TypeError("replace(tree, path, value): give a value, or a dict {path: value}")
    for path, v in changes.items():
        if not isinstance(path, str) or not path:
            raise TypeError(f"a replace path is a dotted string such as 'aero.C_D', got {path!r}")
        tree = _replace_at(tree, path.split("."), v, path)
    return tree


def _replace_at(obj, parts, value, path):
    if not parts:
        return value
    head, rest = parts[0], parts[1:]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        names = [f.name for f in dataclasses.fields(obj)]
        if head not in names:
            raise KeyError(f"{path!r}: {type(obj).__name__} has no field {head!r}; fields: "
                           f"{', '.join(names)}")
        return dataclasses.replace(obj, **{head: _replace_at(getattr(obj, head), rest, value,
                                                              path)})
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):  # NamedTuple
        if head not in obj._fields:
            raise KeyError(f"{path!r}: {type(obj).__name__} has no field {head!r}; fields: "
                           f"{', '.join(obj._fields)}")
        return obj._replace(**{head: _replace_at(getattr(obj, head), rest, value, path)})
    if isinstance(obj, (tuple, list)):
        try:
            i = int(head)
            item = obj[i]
        except (ValueError, IndexError):
            raise KeyError(f"{path!r}: {head!r} is not an index of a sequence of "
                           f"{len(obj)}") from None
        new = list(obj)
        new[i] = _replace_at(item, rest, value, path)
        return type(obj)(new)
    if isinstance(obj, dict):
        if head not in obj:
            raise KeyError(f"{path!r}: no key {head!r}; keys: {', '.join(map(str, obj))}")
        return {**obj, head: _replace_at(obj[head], rest, value, path)}
    raise KeyError(f"{path!r}: cannot go into {head!r} of a {type(obj).__name__} (a leaf)")
