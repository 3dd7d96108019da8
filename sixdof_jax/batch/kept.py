"""Kept batch programs: a warm ``sixdof montecarlo`` neither traces nor lowers its programs.

JAX's persistent compilation cache is looked up by the lowered program, so a process that
runs a kept-in-cache program still traces and lowers it first (for a Monte Carlo chunk of the
SIAD case, seconds: the batch, sampling and outcome programs). :func:`call` instead keeps each
program as a ``jax.export`` serialization (StableHLO, with its shardings over several devices,
which a compiled XLA executable of :mod:`sixdof_jax.cli._exported` cannot carry) in
``<directory>``, under a key of everything that determines it, and a later process reads it
back (milliseconds), lowers the small call of it and gets its compile from the persistent
cache. The same StableHLO compiles to the same executable: the results are bit for bit those
of the traced program (``tests/batch/test_kept.py``).

The key is a SHA-256 of the program's name, its static part (``repr``, callables and other
objects by their type's qualified name), the input tree's structure, every input leaf's shape,
dtype and sharding, the versions of jax and jaxlib, a digest of every ``.py`` file of
``sixdof_jax`` and ``oracles`` (any change of the code makes new keys), ``XLA_FLAGS``, the
backend, its device count and the x64 setting. A file is :data:`MAGIC`, the SHA-256 of the
rest, a JSON header (the key) and the serialization; it is read only when the digest and the
header match, and deserialized by ``jax.export`` (a flatbuffer; never pickle). A truncated,
corrupt or foreign file is a miss: the program is exported again and the file replaced.

Off unless :func:`enable` is called (the command line does, with the compilation cache); used
only with concrete inputs (a traced call is an ordinary call) and for programs that export (one
holding a host callback does not: it runs as usual).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax import _keptfile
from sixdof_jax._checks import all_concrete

__all__ = ["enable", "directory", "call", "MAGIC", "SUFFIX"]

#: the first bytes of a kept program's file (its format's version)
MAGIC = b"sixdof_jax kept export 1\n"
#: the kept files' suffix
SUFFIX = ".jaxexport"

_STATE: dict[str, Path | None] = {"dir": None}
#: the jitted calls of the programs this process has read or exported, by key
_CALLS: dict[str, Callable] = {}
#: the keys of programs that do not export (a host callback), not tried again
_NOT_KEPT: set[str] = set()


def enable(directory: Path | None) -> Path | None:
    """Keep programs in ``directory`` (``None``: off, the default); off too when the directory
    cannot be made. Returns the directory in use."""
    _STATE["dir"] = _keptfile.usable_directory(directory)
    return _STATE["dir"]


def directory() -> Path | None:
    """Where programs are kept, or ``None`` when off."""
    return _STATE["dir"]


_source_digest = _keptfile.source_digest


def static_text(v: Any) -> str:
    """A text of a static value that determines it: numbers, strings, tuples and named tuples
    by ``repr``, other objects (a reduction, a function) by their type's qualified name (the
    code's digest is part of the key)."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return repr(v)
    if isinstance(v, tuple):
        inner = ", ".join(static_text(e) for e in v)
        fields = getattr(v, "_fields", None)
        if fields:
            inner = ", ".join(f"{f}={static_text(e)}" for f, e in zip(fields, v))
        return f"{type(v).__qualname__}({inner})"
    if callable(v) and hasattr(v, "__qualname__"):
        return f"<{v.__module__}.{v.__qualname__}>"
    return f"<{type(v).__module__}.{type(v).__qualname__}>"


def _key(name, static, in_tree, leaves) -> str:
    import jaxlib

    parts = [
        name, static, str(in_tree),
        repr([(tuple(np.shape(x)), str(jnp.result_type(x)), _weak(x), _sharding_text(x))
              for x in leaves]),
        jax.__version__, jaxlib.__version__, _source_digest(), os.environ.get("XLA_FLAGS", ""),
        jax.default_backend(), str(jax.device_count()), str(jax.config.jax_enable_x64),
    ]
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()[:32]


def _weak(x) -> bool:
    """Whether ``x`` enters a trace weakly typed (a Python scalar, or a weak array)."""
    return isinstance(x, (bool, int, float, complex)) or bool(
        getattr(getattr(x, "aval", None), "weak_type", False))


def _sharding_text(x) -> str:
    s = getattr(x, "sharding", None)
    if s is None or not getattr(x, "committed", True):
        return "-"
    return f"{type(s).__name__}:{getattr(s, 'spec', '')}:{sorted(d.id for d in s.device_set)}"


def call(name: str, fn: Callable, args: tuple, static: str):
    """``fn(*args)`` through a kept exported program when :func:`enable` is on.

    Arguments:
        name: the program's name (a file-name prefix, part of the key).
        fn: the jitted function, its static arguments bound.
        args: its array arguments (any pytree).
        static: a text of everything else that determines the program (:func:`static_text`).
    """
    d = _STATE["dir"]
    if d is None:
        return fn(*args)
    leaves, in_tree = jax.tree.flatten(args)
    if not all_concrete(leaves):
        return fn(*args)
    if " at 0x" in str(in_tree) + static:  # an object by its address: not a faithful key
        return fn(*args)
    args = _on_one_set(args, leaves)
    leaves = jax.tree.leaves(args)
    key = _key(name, static, in_tree, leaves)
    if key in _NOT_KEPT:
        return fn(*args)
    run = _CALLS.get(key)
    if run is None:
        path = d / f"{name}-{key}{SUFFIX}"
        exp = read(path, key)
        if exp is None:
            exp = _export(fn, args)
            if exp is None:  # a host callback, an effect, another JAX: as usual
                _NOT_KEPT.add(key)  # and not tried again in this process
                return fn(*args)
            write(path, key, exp)
        run = jax.jit(exp.call)
    try:
        out = run(*args)
    except Exception:  # noqa: BLE001 - a kept program that does not take these inputs
        _CALLS.pop(key, None)
        _discard(d / f"{name}-{key}{SUFFIX}")
        return fn(*args)
    _CALLS[key] = run
    return out


def _on_one_set(args, leaves):
    """``args`` with every array leaf on the devices of the one spread over the most: a
    leaf elsewhere (uncommitted, or committed to one device) replicated over them, as ``jit``
    places such a leaf (an exported program's call refuses the mix)."""
    sets = [x.sharding.device_set for x in leaves if isinstance(x, jax.Array) and x.committed]
    devs = max(sets, key=len, default=None)
    if devs is None or len(devs) < 2:
        return args
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devs = sorted(devs, key=lambda d: d.id)
    rep = NamedSharding(Mesh(np.array(devs), ("batch",)), PartitionSpec())

    def put(x):
        if not isinstance(x, jax.Array) or (x.committed and x.sharding.device_set == set(devs)):
            return x
        return jax.device_put(x, rep)

    return jax.tree.map(put, args)


def _export(fn, args):
    def spec(x):
        s = x.sharding if isinstance(x, jax.Array) and x.committed else None
        return jax.ShapeDtypeStruct(np.shape(x), jnp.result_type(x), sharding=s,
                                    weak_type=_weak(x))

    try:
        return jax.export.export(fn)(*jax.tree.map(spec, args))
    except Exception:  # noqa: BLE001 - not exportable (a callback): the ordinary call
        return None


#: where a kept program's tree node types may come from (a file names them; only these are
#: imported)
_PACKAGES = ("sixdof_jax.", "oracles.")
_BUILTIN = (tuple, list, dict, type(None))
_REGISTERED: set = set()


def _tuples(v):
    return tuple(_tuples(e) for e in v) if isinstance(v, list) else v


def _register(typ) -> str:
    """Register ``typ`` (a dataclass pytree of this project, static fields JSON-able, or a
    named tuple) for ``jax.export``'s serialization; returns its name."""
    name = f"{typ.__module__}:{typ.__qualname__}"
    if typ not in _REGISTERED:
        try:
            if issubclass(typ, tuple) and hasattr(typ, "_fields"):
                jax.export.register_namedtuple_serialization(typ, serialized_name=name)
            else:
                jax.export.register_pytree_node_serialization(
                    typ, serialized_name=name,
                    serialize_auxdata=lambda a: json.dumps(a).encode(),
                    deserialize_auxdata=lambda b: _tuples(json.loads(bytes(b).decode())))
        except ValueError:  # registered already (by another name space's call)
            pass
        _REGISTERED.add(typ)
    return name


def _node_types(treedef, out: dict) -> dict:
    nd = treedef.node_data()
    if nd is not None and nd[0] not in _BUILTIN:
        out.setdefault(nd[0], None)
    for c in treedef.children():
        _node_types(c, out)
    return out


def _import_type(name: str):
    """The class ``module:qualname`` of one of :data:`_PACKAGES`, or ``None``."""
    import importlib

    mod, _, qual = name.partition(":")
    if not mod.startswith(_PACKAGES) or not qual:
        return None
    obj = importlib.import_module(mod)
    for part in qual.split("."):
        obj = getattr(obj, part, None)
    return obj if isinstance(obj, type) else None


def write(path: Path, key: str, exp) -> bool:
    """Write ``exp`` to ``path`` atomically (a reader sees the old file or the new one).
    Returns whether it was written (an unwritable directory is not an error)."""
    try:
        types = _node_types(exp.out_tree, _node_types(exp.in_tree, {}))
        if any(not f"{t.__module__}.".startswith(_PACKAGES) for t in types):
            return False  # a type a reader would not import: not kept
        header = {"key": key, "types": [_register(t) for t in types]}
        payload = bytes(exp.serialize())
    except Exception:  # noqa: BLE001 - a program that does not serialize is not kept
        return False
    return _keptfile.write(path, MAGIC, header, payload)


def read(path: Path, key: str):
    """The program kept at ``path``, or ``None`` (a miss): no file, another format, a digest
    that does not match (a truncated or corrupt file) or another key."""
    got = _keptfile.read(path, MAGIC)
    if got is None:
        return None
    header, payload = got
    try:
        if set(header) != {"key", "types"} or header["key"] != key:
            return None
        for name in header["types"]:
            typ = _import_type(name)
            if typ is None:
                return None
            _register(typ)
        return jax.export.deserialize(bytearray(payload))
    except Exception:  # noqa: BLE001 - anything else that does not load is a miss
        return None


_discard = _keptfile.discard
