"""Kept executables for the command line: a warm run neither traces, lowers nor compiles.

A command-line run is one short process, where tracing, lowering and compiling the propagator
cost seconds for milliseconds of work. :func:`call` keeps each program the command runs as
its compiled XLA executable in ``<cache>/exported``, under a key of everything that determines
the program, and a later run with the same key reads the executable back (milliseconds) and
runs it on the call's arrays. Nothing is lowered on such a run: no StableHLO, no
``jax.export`` (whose lowering initializes scipy's LAPACK bindings, 0.3 s of imports), no
look-up in JAX's persistent compilation cache, which is keyed by the lowered program.

The key is a SHA-256 of: the program's name; its static arguments (``repr``); the input
tree's structure (``str`` of the treedef: node types and their static fields); every input
leaf's shape and dtype; the compiler options; the versions of jax and jaxlib; a digest of
every ``.py`` file of ``sixdof_jax`` and ``oracles`` (so any change of the code makes new
keys); ``XLA_FLAGS``; the backend, its platform version and device count; the CPU (machine
and its feature flags: an executable is machine code); and the x64 setting. A stale file can
only be unused, never read for another program.

A file is ``MAGIC``, the SHA-256 of the rest, a JSON header (the key, the numbers of inputs
and outputs) and the executable that XLA serialized. It is read only when the digest, the
header and the call all match, then deserialized by XLA (``Client.deserialize_executable``);
never with pickle (``jax.experimental.serialize_executable`` pickles). A truncated, corrupt
or foreign file is a miss: the program is compiled again and the file replaced.

It is used only where it can be: when :func:`enable` has been called (the command line does,
with the compilation cache; the library alone never does), with concrete inputs (a call under
``jit``, ``vmap`` or ``grad`` is an ordinary call), and for programs that hold no host
callback, effect or constant argument (a progress bar or a callback oracle points into this
process: such a call runs as usual).

:func:`prepare` does the same for a program whose inputs are not computed yet, from their
shapes, in a background thread: the command line compiles the outputs table while the
trajectory is still being computed (on two cores most of the table's compile then hides under
the propagator's). A later :func:`call` with inputs of those shapes waits for it and runs at
once; if the thread failed, the call runs as it would have.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import secrets
import threading
from concurrent.futures import Future
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from sixdof_jax import _config, _keptfile
from sixdof_jax._checks import all_concrete

__all__ = ["enable", "call", "prepare", "settle", "directory", "SCALAR_PROGRAM_OPTIONS",
           "MAGIC", "SUFFIX"]

#: Compiler options of the kept programs that work on one trajectory's scalars: XLA:CPU's
#: newer (MLIR) fusion emitters pay off in loops over a batch, where they vectorize; on scalar
#: kernels the older emitters give the same code in less compile time (docs/speed.md).
SCALAR_PROGRAM_OPTIONS = {"xla_cpu_use_fusion_emitters": False}

#: the first bytes of a kept executable's file (its format's version)
MAGIC = b"sixdof_jax kept executable 1\n"
#: the kept files' suffix
SUFFIX = ".xla"

_STATE: dict[str, Path | None] = {"dir": None}


def enable(directory: Path | None) -> Path | None:
    """Keep executables in ``directory`` (``None``: off, the default; also off when
    ``SIXDOF_JAX_EXPORTED=off`` or the directory cannot be made)."""
    if not _config.exported_enabled():
        directory = None
    _STATE["dir"] = _keptfile.usable_directory(directory)
    return _STATE["dir"]


def directory() -> Path | None:
    """Where executables are kept, or ``None`` when off."""
    return _STATE["dir"]


_source_digest = _keptfile.source_digest


@functools.lru_cache(maxsize=1)
def _machine() -> str:
    """The CPU an executable was compiled for: the architecture and, on Linux, the first
    processor's feature flags (XLA:CPU compiles for the host's instruction set)."""
    flags = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    flags = line
                    break
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()} {flags.strip()}"


def _faithful(text: str) -> bool:
    """False when the static part of a call prints an object by its address (``<... at
    0x...>``: a function, an oracle object) or elides (``...``: a long array): such a text
    does not determine the program, so it must not key a kept one."""
    return " at 0x" not in text and "..." not in text


def _key(name, static, in_tree, leaves, compiler_options=None) -> str:
    import jaxlib

    backend = jax.default_backend()
    parts = [
        name, repr(sorted(static.items())), str(in_tree),
        repr([(tuple(np.shape(x)), str(jnp.result_type(x))) for x in leaves]),
        repr(sorted((compiler_options or {}).items())),
        jax.__version__, jaxlib.__version__, _source_digest(), os.environ.get("XLA_FLAGS", ""),
        backend, jax.devices()[0].client.platform_version, str(jax.device_count()),
        _machine(), str(jax.config.jax_enable_x64),
    ]
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()[:32]


def call(name: str, fn: Callable, args: tuple, static: dict[str, Any], out_like: Any,
         compiler_options: dict[str, Any] | None = None,
         meanwhile: Callable[[], Any] | None = None):
    """``fn(*args, **static)`` through a kept executable when :func:`enable` is on.

    Arguments:
        name: the program's name (a file-name prefix, part of the key).
        fn: the jitted function.
        args: its array arguments (any pytree).
        static: its static keyword arguments (hashable values with a faithful ``repr``).
        out_like: a pytree of the structure ``fn`` returns (leaf values ignored), to
            rebuild the result from the program's flat outputs.
        compiler_options: XLA options for compiling the program (``fn``'s own ``jax.jit``
            options are not read); by default ``fn.compiler_options`` where it has them.
        meanwhile: called once, before anything runs: where the program is compiled, between
            its lowering and XLA's compile (which releases the GIL: work started here, such
            as another program's tracing in a thread, overlaps it instead of slowing the
            lowering down); where it is read, before reading it; otherwise before the run.
    """
    meanwhile = _once(meanwhile)
    out_tree = jax.tree.structure(out_like)
    keyed = _keyed(name, args, static, out_tree, compiler_options, values_only=True)
    if keyed is None:  # off (the library's default), traced, or not to be keyed
        meanwhile()
        return fn(*args, **static)
    leaves, in_tree, key, path, options = keyed
    runner = _RUNNERS.get(key)  # read or compiled before in this process
    pending = _PENDING.pop(key, None)
    if runner is None and pending is not None:  # prepare()d: wait for its thread
        runner = pending.result()
    if runner is None:
        runner = _load_or_compile(path, key, name, fn, in_tree, leaves, static, out_tree,
                                  options, meanwhile)
    meanwhile()
    if runner is None:  # host callbacks, an effect: run it as usual
        return fn(*args, **static)
    try:  # waited for here (the caller reads the results at once): a failure is a miss
        out = jax.block_until_ready(runner(*leaves))
        if len(out) != out_tree.num_leaves:  # a program of another structure: never used
            raise ValueError(name)
    except Exception:  # a kept program that does not run on these inputs: never trusted
        _RUNNERS.pop(key, None)
        _discard(path)
        return fn(*args, **static)
    _RUNNERS[key] = runner
    return jax.tree.unflatten(out_tree, out)


#: the runners of the executables this process has read or compiled, by key
_RUNNERS: dict[str, Callable] = {}

#: programs being prepared in a background thread (:func:`prepare`), by key: each future's
#: result is the runner, or ``None`` when the thread failed
_PENDING: dict[str, Future] = {}


def prepare(name: str, fn: Callable, args: tuple, static: dict[str, Any], out_like: Any,
            compiler_options: dict[str, Any] | None = None) -> bool:
    """Read or compile the kept executable of ``call(name, fn, args, static, ...)`` in a
    background thread, before its inputs exist.

    ``args`` is as for :func:`call`, but any leaf may be a ``jax.ShapeDtypeStruct``: its
    shape and dtype make the key. A later :func:`call` whose inputs match waits for the
    thread and then runs without compiling. An error in the thread is not raised (that call
    then runs as usual). Call :func:`settle` before the process ends. Returns whether a
    thread was started: not when :func:`enable` is off, for arguments whose key would not be
    faithful, or for a program already prepared or read.
    """
    out_tree = jax.tree.structure(out_like)
    keyed = _keyed(name, args, static, out_tree, compiler_options, values_only=False)
    if keyed is None or keyed[2] in _RUNNERS or keyed[2] in _PENDING:
        return False
    leaves, in_tree, key, path, options = keyed
    fut: Future = Future()

    def work():
        try:
            fut.set_result(_load_or_compile(path, key, name, fn, in_tree, leaves, static,
                                            out_tree, options))
        except BaseException:  # noqa: BLE001 - never raised here: the call runs instead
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


def _keyed(name, args, static, out_tree, compiler_options, *, values_only):
    """``(leaves, in_tree, key, path, options)`` of a call that may go through a kept
    executable (``path`` its file, ``options`` its compiler options), for :func:`call` and
    :func:`prepare` alike; ``None`` when programs are not kept, for a progress bar, for
    traced arguments where ``values_only`` (a call under ``jit``, ``vmap`` or ``grad``), or
    when the call's static part would not make a faithful key."""
    if _STATE["dir"] is None or static.get("progress"):
        return None
    leaves, in_tree = jax.tree.flatten(args)
    if values_only and not all_concrete(leaves):
        return None
    if not _faithful(str(in_tree) + repr(sorted(static.items()))):
        return None
    key = _key(name + str(out_tree.num_leaves), static, in_tree, leaves, compiler_options)
    return leaves, in_tree, key, _STATE["dir"] / f"{name}-{key}{SUFFIX}", compiler_options


_discard = _keptfile.discard


def _device():
    d = jax.config.jax_default_device
    return d if isinstance(d, jax.Device) else jax.devices()[0]


def _once(fn):
    done = []

    def once():
        if fn is not None and not done:
            done.append(True)
            fn()
    return once


def _load_or_compile(path, key, name, fn, in_tree, leaves, static, out_tree, options,
                     meanwhile=None):
    """The runner of the kept executable at ``path``, compiled (and written) first when there
    is none or it cannot be read; ``None`` when the program cannot be kept."""
    device, dtypes = _device(), [jnp.result_type(x) for x in leaves]
    if meanwhile is not None and path.is_file():  # reading releases the GIL: overlap it too
        meanwhile()
    exe = read(path, key, len(leaves), out_tree.num_leaves, device)
    if exe is None:
        if options is None:
            options = getattr(fn, "compiler_options", None)
        try:
            exe = _compile(name, fn, in_tree, leaves, static, out_tree.num_leaves, options,
                           meanwhile)
        except Exception:  # noqa: BLE001 - the ordinary call raises it again, as it would
            exe = None
        if exe is None:
            return None
        write(path, key, len(leaves), out_tree.num_leaves, exe)
    return _Runner(exe, device, dtypes)


def _compile(name, fn, in_tree, leaves, static, n_out, options, meanwhile=None):
    """The program ``fn(*args, **static)`` on flat inputs, compiled; ``None`` when it holds
    what an executable of another process cannot have (a host callback, an effect, a
    constant passed as an argument) or inputs would not map one to one onto its parameters."""
    inner = getattr(fn, "__wrapped__", fn)  # the traced function, not its jit wrapper

    def flat(*ls):
        return jax.tree.leaves(inner(*jax.tree.unflatten(in_tree, ls), **static))

    # named for this compile alone: XLA's CPU executables that JAX's persistent cache read
    # back serialize without their code (they then fail to run), so a kept program must
    # never come from that cache; and it is not written there (it is kept here)
    flat.__name__ = f"{name}__{secrets.token_hex(8)}"
    sds = [jax.ShapeDtypeStruct(np.shape(x), jnp.result_type(x)) for x in leaves]
    lowered = jax.jit(flat, keep_unused=True, compiler_options=options).lower(*sds)
    try:  # JAX's own record of the lowering: anything unexpected and nothing is kept
        low = lowered._lowering
        ca = low.compile_args
        keepable = (not ca["host_callbacks"] and not ca["ordered_effects"]
                    and not ca["unordered_effects"] and not ca["tuple_args"]
                    and not getattr(low, "const_args", ())
                    and ca["kept_var_idx"] == set(range(len(leaves)))
                    and len(ca["global_in_avals"]) == len(leaves)
                    and len(ca["global_out_avals"]) == n_out
                    and (ca["mut"] is None or not getattr(ca["mut"], "in_mut", None)))
    except Exception:  # noqa: BLE001 - another JAX version: run as usual
        keepable = False
    if not keepable:
        return None
    try:  # this thread's compile is not written to JAX's persistent cache
        from jax._src.config import persistent_cache_min_compile_time_secs as min_secs

        not_written = min_secs(float("inf"))
    except Exception:  # noqa: BLE001 - another JAX version: run as usual
        return None
    if meanwhile is not None:
        meanwhile()
    with not_written:
        return lowered.compile().runtime_executable()


def _serialize(exe) -> bytes:
    return exe.serialize() if hasattr(exe, "serialize") else exe.client.serialize_executable(exe)


def write(path: Path, key: str, n_in: int, n_out: int, exe) -> bool:
    """Write ``exe`` to ``path`` (atomically: a reader sees the old file or the new one).
    Returns whether it was written (an unwritable directory is not an error)."""
    try:
        payload = _serialize(exe)
    except Exception:  # noqa: BLE001 - an executable that does not serialize is not kept
        return False
    return _keptfile.write(path, MAGIC, {"key": key, "n_in": n_in, "n_out": n_out}, payload)


def read(path: Path, key: str, n_in: int, n_out: int, device):
    """The executable kept at ``path`` loaded onto ``device``, or ``None`` (a miss) when there
    is no file or it is not one this call may run: another format, a digest that does not
    match (a truncated or corrupt file), another key or numbers of inputs and outputs."""
    got = _keptfile.read(path, MAGIC)
    if got is None or got[0] != {"key": key, "n_in": n_in, "n_out": n_out}:
        return None
    try:
        from jax._src.lib import xla_client

        return device.client.deserialize_executable(
            bytes(got[1]), xla_client.DeviceList((device,)), None)
    except Exception:  # noqa: BLE001 - anything else that does not load is a miss
        return None


class _Runner:
    """A loaded executable called on flat inputs (each put on its device with its dtype)."""

    def __init__(self, exe, device, dtypes):
        self.exe, self.device, self.dtypes = exe, device, dtypes

    def _put(self, x, dtype):
        if isinstance(x, jax.Array) and x.dtype == dtype and x.devices() == {self.device}:
            return x
        return jax.device_put(np.asarray(x, dtype=dtype), self.device)

    def __call__(self, *leaves):
        bufs = [self._put(x, d) for x, d in zip(leaves, self.dtypes, strict=True)]
        out = self.exe.execute_sharded(bufs).disassemble_into_single_device_arrays()
        return [a[0] for a in out]
