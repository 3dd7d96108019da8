"""Serialized programs for the command line: a warm run skips tracing, not only XLA.

JAX's persistent compilation cache (``sixdof_jax/cli/_cache.py``) is keyed by the lowered
program, so a run must trace and lower its programs before it can look them up, which can
cost more than the cache then saves (docs/speed.md, "The command line's warm runs").
:func:`call` keeps each program the command line runs as a ``jax.export`` serialization in ``<cache>/exported``, under a key
of everything that determines the program, and a later run with the same key deserializes it
(milliseconds) and calls it; its compile then hits the persistent cache.

The key is a SHA-256 of: the program's name; its static arguments (``repr``); the input
tree's structure (``str`` of the treedef: node types and their static fields); every input
leaf's shape and dtype; the versions of jax and jaxlib; a digest of every ``.py`` file of
``sixdof_jax`` and ``oracles`` (so any change of the code makes new keys); ``XLA_FLAGS``; the
backend and its device count; and the x64 setting. A stale file can only be unused, never
read for another program.

It is used only where it can be: when :func:`enable` has been called (the command line does,
with the compilation cache; the library alone never does), with concrete inputs (a call under
``jit``, ``vmap`` or ``grad`` is an ordinary call), and for programs without host callbacks
(a progress bar or a callback oracle cannot be serialized: the export fails and the call
runs as usual). A file that cannot be read is replaced; nothing is lost either way.

:func:`prepare` does the same for a program whose inputs are not computed yet, from their
shapes, in a background thread: the command line compiles the outputs table while the
trajectory is still being computed (on two cores most of the table's compile then hides under
the propagator's). A later :func:`call` with inputs of those shapes waits for it and runs at
once; if the thread failed, or the inputs differ, the call compiles as it would have.

Files are read with ``jax.export.deserialize`` (StableHLO bytecode in a flatbuffer; hence
the ``flatbuffers`` dependency, which is jax's own for this), never with pickle, and live
in the user's own cache directory.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import threading
from concurrent.futures import Future
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax import _config
from sixdof_jax._checks import all_concrete

__all__ = ["enable", "call", "prepare", "settle", "directory", "SCALAR_PROGRAM_OPTIONS"]

#: Compiler options of the kept programs that work on one trajectory's scalars: XLA:CPU's
#: newer (MLIR) fusion emitters pay off in loops over a batch, where they vectorize; on scalar
#: kernels the older emitters give the same code in less compile time (docs/speed.md).
SCALAR_PROGRAM_OPTIONS = {"xla_cpu_use_fusion_emitters": False}

_STATE: dict[str, Path | None] = {"dir": None}


def enable(directory: Path | None) -> Path | None:
    """Keep serialized programs in ``directory`` (``None``: off, the default; also off when
    ``SIXDOF_JAX_EXPORTED=off`` or the ``flatbuffers`` module is missing)."""
    if not _config.exported_enabled():
        directory = None
    if directory is not None and importlib.util.find_spec("flatbuffers") is None:
        directory = None  # jax.export cannot serialize without it: trace as before
    if directory is not None:
        try:
            Path(directory).mkdir(parents=True, exist_ok=True)
        except OSError:
            directory = None
    _STATE["dir"] = None if directory is None else Path(directory)
    return _STATE["dir"]


def directory() -> Path | None:
    """Where serialized programs are kept, or ``None`` when off."""
    return _STATE["dir"]


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    h = hashlib.sha256()
    for pkg in ("sixdof_jax", "oracles"):
        root = Path(__import__(pkg).__file__).resolve().parent
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _faithful(text: str) -> bool:
    """False when the static part of a call prints an object by its address (``<... at
    0x...>``: a function, an oracle object) or elides (``...``: a long array): such a text
    does not determine the program, so it must not key a kept one."""
    return " at 0x" not in text and "..." not in text


def _key(name, static, in_tree, leaves) -> str:
    import jaxlib

    parts = [
        name, repr(sorted(static.items())), str(in_tree),
        repr([(tuple(np.shape(x)), str(jnp.result_type(x))) for x in leaves]),
        jax.__version__, jaxlib.__version__, _source_digest(), os.environ.get("XLA_FLAGS", ""),
        jax.default_backend(), str(jax.device_count()), str(jax.config.jax_enable_x64),
    ]
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()[:32]


def call(name: str, fn: Callable, args: tuple, static: dict[str, Any], out_like: Any,
         compiler_options: dict[str, Any] | None = None):
    """``fn(*args, **static)`` through a serialized program when :func:`enable` is on.

    Arguments:
        name: the program's name (a file-name prefix, part of the key, and the name of its
            persistent-cache entry).
        fn: the jitted function.
        args: its array arguments (any pytree).
        static: its static keyword arguments (hashable values with a faithful ``repr``).
        out_like: a pytree of the structure ``fn`` returns (leaf values ignored), to
            rebuild the result from the program's flat outputs.
        compiler_options: XLA options for compiling the deserialized program (``fn``'s own
            ``jax.jit`` options do not carry over); by default ``fn.compiler_options``
            where it has them (:class:`sixdof_jax._xla_flags.ScalarJit`).
    """
    keyed = _keyed(name, args, static, values_only=True)
    if keyed is None:  # off (the library's default), traced, or not to be keyed
        return fn(*args, **static)
    leaves, in_tree, key, path = keyed
    out_tree = jax.tree.structure(out_like)
    runner = _RUNNERS.get(key)  # called before in this process: no file, no lowering
    pending = _PENDING.pop(key, None)
    if runner is None and pending is not None:  # prepare()d: wait for its thread
        runner = pending.result()
        if runner is not None:
            _RUNNERS[key] = runner
    if runner is None:
        runner = _load_or_export(path, name, fn, in_tree, leaves, static, out_tree,
                                 compiler_options)
        if runner is None:  # host callbacks, an unwritable directory: run it as usual
            return fn(*args, **static)
        _RUNNERS[key] = runner
    try:
        out = runner(*leaves)
    except Exception:  # a kept program that does not take these inputs: never trusted
        _RUNNERS.pop(key, None)
        return fn(*args, **static)
    if len(out) != out_tree.num_leaves:  # a program of another structure: never used
        return fn(*args, **static)
    return jax.tree.unflatten(out_tree, out)


#: the jitted runners of the programs this process has read or exported, by key
_RUNNERS: dict[str, Callable] = {}

#: programs being prepared in a background thread (:func:`prepare`), by key: each future's
#: result is the compiled runner, or ``None`` when the thread failed
_PENDING: dict[str, Future] = {}


def prepare(name: str, fn: Callable, args: tuple, static: dict[str, Any], out_like: Any,
            compiler_options: dict[str, Any] | None = None) -> bool:
    """Read or export, and compile, the kept program of ``call(name, fn, args, static, ...)``
    in a background thread, before its inputs exist.

    ``args`` is as for :func:`call`, but any leaf may be a ``jax.ShapeDtypeStruct``: its
    shape and dtype make the key, and its sharding is compiled for (give the one the input
    will have: jit compiles again for an array committed to a device when it compiled for
    one placed nowhere). A later :func:`call` whose inputs match waits for the thread and
    then runs without compiling. An error in the thread is not raised (that call then
    compiles as usual). Call :func:`settle` before the process ends. Returns whether a
    thread was started: not when :func:`enable` is off, for arguments whose key would not
    be faithful, or for a program already prepared or read.
    """
    keyed = _keyed(name, args, static, values_only=False)
    if keyed is None or keyed[2] in _RUNNERS or keyed[2] in _PENDING:
        return False
    leaves, in_tree, key, path = keyed
    out_tree = jax.tree.structure(out_like)
    fut: Future = Future()

    def work():
        try:
            runner = _load_or_export(path, name, fn, in_tree, leaves, static, out_tree,
                                     compiler_options)
            if runner is not None:
                runner.lower(*leaves).compile()  # fills the jit's caches for these inputs
            fut.set_result(runner)
        except BaseException:  # noqa: BLE001 - never raised here: the call compiles instead
            fut.set_result(None)

    _PENDING[key] = fut
    # a daemon, so that a process that ends early is not held up by a compile; settle() lets
    # one that ends normally wait for it instead of stopping XLA midway
    threading.Thread(target=work, name=f"sixdof_jax-prepare-{name}", daemon=True).start()
    return True


def settle(timeout: float | None = None) -> None:
    """Wait for the threads that :func:`prepare` started (a process should not exit while
    XLA compiles in one); their programs stay ready for :func:`call`."""
    for fut in list(_PENDING.values()):
        try:
            fut.result(timeout=timeout)  # the thread never sets an exception
        except TimeoutError:
            return  # the daemon threads are left to the exit


def _keyed(name, args, static, *, values_only):
    """``(leaves, in_tree, key, path)`` of a call that may go through a kept program (``path``
    its file), for :func:`call` and :func:`prepare` alike; ``None`` when programs are not
    kept, for a progress bar, for traced arguments where ``values_only`` (a call under
    ``jit``, ``vmap`` or ``grad``), or when the call's static part would not make a
    faithful key."""
    if _STATE["dir"] is None or static.get("progress"):
        return None
    leaves, in_tree = jax.tree.flatten(args)
    if values_only and not all_concrete(leaves):
        return None
    if not _faithful(str(in_tree) + repr(sorted(static.items()))):
        return None
    key = _key(name, static, in_tree, leaves)
    return leaves, in_tree, key, _STATE["dir"] / f"{name}-{key}.jaxexport"


def _load_or_export(path, name, fn, in_tree, leaves, static, out_tree, compiler_options):
    """The runner of the kept program at ``path``, exported (and written) first when there is
    none or it cannot be read; ``None`` when the program cannot be exported."""
    if compiler_options is None:
        compiler_options = getattr(fn, "compiler_options", None)
    exp = None
    if path.is_file():
        try:
            exp = jax.export.deserialize(bytearray(path.read_bytes()))
        except Exception:  # a truncated or foreign file: export again below
            exp = None
    if exp is None or exp.out_tree.num_leaves != out_tree.num_leaves:
        inner = getattr(fn, "__wrapped__", fn)  # the traced function, not its jit wrapper

        def flat(*ls):
            return jax.tree.leaves(inner(*jax.tree.unflatten(in_tree, ls), **static))

        flat.__name__ = name  # names the persistent-cache entry
        try:
            exp = jax.export.export(jax.jit(flat))(
                *[jax.ShapeDtypeStruct(np.shape(x), jnp.result_type(x)) for x in leaves])
            tmp = path.with_suffix(f".tmp{os.getpid()}")
            tmp.write_bytes(exp.serialize())
            os.replace(tmp, path)
        except Exception:
            return None
    return _runner(exp, name, compiler_options)


def _runner(exp, name, compiler_options):
    def run(*ls):
        return exp.call(*ls)

    run.__name__ = f"kept_{name}"  # names the persistent-cache entry ("jit_kept_<name>-...")
    return jax.jit(run, compiler_options=compiler_options)
