"""The import graph of ``sixdof_jax`` and ``oracles``: no cycle, and every edge points down.

A small check of our own (``ast``, no import-linter). Every ``.py`` of both packages is parsed
and every import in it is an edge, at module level and inside functions alike (a
function-level import only postpones a cycle to call time; an optional heavy dependency such
as dask or matplotlib imported in a function is no edge, since it is not our module).
Relative imports are resolved; ``from pkg import name`` counts as importing the submodule
``pkg.name`` when there is one, else ``pkg``; ``importlib.import_module("literal")`` counts
too. A module computed at run time (the ``sixdof`` command table) is not seen.

It asserts

(a) no import cycle among our modules (each reported as a chain, every edge with its line),
    and no import of a module of ours that does not exist;
(b) ``oracles`` imports neither ``sixdof_jax`` nor ``jax``: the oracle side is numpy-only, so
    it installs into a flow solver's Python;
(c) no upward import across the layers of ``sixdof_jax`` below (a lower layer never imports a
    higher one; the same layer is fine; a package's ``__init__`` importing its own submodules
    is fine; the facade ``sixdof_jax/__init__.py`` may import anything and nothing imports it);
    every module of ``sixdof_jax`` is in a layer, so a new one is placed on purpose.

The layers, bottom first, are those of docs/design.md, with one change found in the graph:
**io sits below batch**, not above estimate. ``io`` is the case-file layer: it builds models,
vehicles and coupled runs from TOML and imports only ``cfd`` and below, while the application
packages read case files through it: ``batch/dispersions.py`` parses a case's
``[dispersions]`` table with ``io.reader`` (``Table``, ``CaseError``), the Monte Carlo Dask
workers load the case by path (``io.load_case``), and ``estimate`` reads its configuration
and range data with ``io.case`` and ``io.reader``. The other application layers keep their
order: ``montecarlo`` is built on ``batch``; ``estimate`` imports neither.

The last tests plant a cycle and an upward import in a tiny package under ``tmp_path``, so
the check cannot pass by finding no edges.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sixdof_jax", "oracles")
FACADE = "sixdof_jax"

#: (layer, module prefixes), bottom first: a module's layer is that of its longest prefix
LAYERS = (
    ("L0 bottom", ("sixdof_jax._pytree", "sixdof_jax._checks", "sixdof_jax._config",
                   "sixdof_jax._fingerprint", "sixdof_jax._durable", "sixdof_jax._keptfile",
                   "sixdof_jax.config", "sixdof_jax.core.rotations", "sixdof_jax.core.state")),
    ("L1 env", ("sixdof_jax.env",)),
    ("L2 aero", ("sixdof_jax.aero",)),
    ("L3 dynamics", ("sixdof_jax.core",)),
    ("L4 cfd", ("sixdof_jax.cfd",)),
    ("L5 io", ("sixdof_jax.io",)),
    ("L6 batch", ("sixdof_jax.batch",)),
    ("L7 montecarlo", ("sixdof_jax.montecarlo",)),
    ("L8 estimate", ("sixdof_jax.estimate",)),
    ("L9 optimize", ("sixdof_jax.optimize",)),
    ("L10 cli", ("sixdof_jax.cli",)),
)


# ---------------------------------------------------------------------------------------------
# the graph


def module_files(root: Path, packages) -> dict[str, Path]:
    """``{dotted module name: file}`` for every ``.py`` under ``root/<package>``."""
    out = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def imports_of(module: str, path: Path, modules) -> dict[str, int]:
    """``{imported module of ours: first line}`` for one file (every import, at any depth).

    A name in one of our packages that is no module stays in as it is written, so that
    :func:`test_every_import_names_a_module` reports it.
    """
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    tops = {m.partition(".")[0] for m in modules}
    found: dict[str, int] = {}

    def add(name, line):
        if name.partition(".")[0] in tops and name != module:
            found.setdefault(name, line)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                add(sub if sub in modules else source, node.lineno)
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            add(node.args[0].value, node.lineno)
    return found


def import_graph(root: Path, packages) -> tuple[dict[str, dict[str, int]], dict[str, Path]]:
    modules = module_files(root, packages)
    return {m: imports_of(m, p, modules) for m, p in modules.items()}, modules


# ---------------------------------------------------------------------------------------------
# the checks


def cycles(graph) -> list[list[str]]:
    """One cycle ``[a, b, ..., a]`` per strongly connected component of more than one module
    (Tarjan's algorithm, iterative), a shortest one through the component's first module."""
    index, low, on_stack, stack, comps = {}, {}, set(), [], []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    comps.append(set(comp))
    return sorted(_shortest_cycle(graph, comp, min(comp)) for comp in comps)


def _shortest_cycle(graph, comp, first) -> list[str]:
    """A shortest cycle ``[first, ..., first]`` inside the component (breadth-first)."""
    parent, frontier = {first: None}, [first]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w == first:
                    chain = [v]
                    while parent[chain[-1]] is not None:
                        chain.append(parent[chain[-1]])
                    return chain[::-1] + [first]
                if w in comp and w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {first} in its component")


def layer_of(module: str, layers) -> int | None:
    """The index into ``layers`` of the longest prefix ``module`` lies in, or ``None``."""
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(layers):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = i, len(p)
    return best


def upward_imports(graph, layers, facade) -> list[tuple[str, str, int]]:
    """``(importer, imported, line)`` for every edge from a lower layer to a higher one, and
    every import of the facade from inside the package."""
    bad = []
    for src, targets in sorted(graph.items()):
        if src == facade or layer_of(src, layers) is None:
            continue
        for dst, line in sorted(targets.items()):
            if dst == facade:
                bad.append((src, dst, line))
                continue
            if dst.startswith(src + "."):  # a package's __init__ and its own submodules
                continue
            lo, hi = layer_of(src, layers), layer_of(dst, layers)
            if hi is not None and hi > lo:
                bad.append((src, dst, line))
    return bad


def _where(files, module, line) -> str:
    return f"{files[module].relative_to(ROOT)}:{line}"


# ---------------------------------------------------------------------------------------------
# the repository


@pytest.fixture(scope="module")
def ours():
    return import_graph(ROOT, PACKAGES)


def test_the_graph_is_found(ours):
    graph, files = ours
    assert len(files) > 80 and sum(map(len, graph.values())) > 200
    assert "sixdof_jax.batch.sharded" in graph["sixdof_jax.batch"]  # a package's own import
    assert "oracles.interface" in graph["oracles.wire.server.fields"]  # a relative one


def test_no_import_cycle(ours):
    graph, files = ours
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join(
        "  " + " -> ".join(c) + "\n      " + "; ".join(
            f"{_where(files, a, graph[a][b])} imports {b}" for a, b in zip(c, c[1:]))
        for c in found)


def test_every_import_names_a_module(ours):
    graph, files = ours
    bad = [f"  {_where(files, a, line)} imports {b}" for a, targets in sorted(graph.items())
           for b, line in sorted(targets.items()) if b not in files]
    assert not bad, "imports of modules that do not exist:\n" + "\n".join(bad)


def test_oracles_never_import_sixdof_jax_or_jax(ours):
    _, files = ours
    bad = []
    for module, path in files.items():
        if not module.startswith("oracles"):
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            bad += [f"{_where(files, module, node.lineno)} imports {n}" for n in names
                    if n.split(".")[0] in ("sixdof_jax", "jax", "jaxlib")]
    assert not bad, "the oracle side imports JAX code:\n" + "\n".join(bad)


def test_every_module_is_in_a_layer(ours):
    _, files = ours
    loose = sorted(m for m in files if m.startswith("sixdof_jax") and m != FACADE
                   and layer_of(m, LAYERS) is None)
    assert not loose, "modules in no layer (add them to LAYERS): " + ", ".join(loose)


def test_no_upward_import(ours):
    graph, files = ours
    bad = upward_imports(graph, LAYERS, FACADE)
    assert not bad, "upward imports:\n" + "\n".join(
        f"  {_where(files, a, line)}: {a} ({LAYERS[layer_of(a, LAYERS)][0]}) imports {b} ("
        + ("the facade" if b == FACADE else LAYERS[layer_of(b, LAYERS)][0]) + ")"
        for a, b, line in bad)


# ---------------------------------------------------------------------------------------------
# the check itself, on a planted package


def _plant(tmp_path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path


TOY_LAYERS = (("low", ("toy.low",)), ("high", ("toy.high",)))


def test_the_check_finds_a_planted_cycle_and_upward_import(tmp_path):
    root = _plant(tmp_path, {
        "toy/__init__.py": "from toy.low import a\n",
        "toy/low/__init__.py": "",
        "toy/low/a.py": "import numpy\n\ndef f():\n    from ..high import b  # hidden upward\n",
        "toy/high/__init__.py": "from . import b\n",
        "toy/high/b.py": "from toy.low import a\n",
    })
    graph, _ = import_graph(root, ["toy"])
    assert graph["toy.low.a"] == {"toy.high.b": 4}  # numpy is not ours; the relative resolved
    assert graph["toy.high"] == {"toy.high.b": 1}   # `from . import b`: the submodule
    assert cycles(graph) == [["toy.high.b", "toy.low.a", "toy.high.b"]]
    assert upward_imports(graph, TOY_LAYERS, "toy") == [("toy.low.a", "toy.high.b", 4)]


def test_the_check_passes_a_clean_package_and_sees_the_facade(tmp_path):
    root = _plant(tmp_path, {
        "toy/__init__.py": "from toy.high import b\n",
        "toy/low/__init__.py": "from toy.low.a import f\n",
        "toy/low/a.py": "import importlib\n\ndef f():\n    return 1\n",
        "toy/high/__init__.py": "",
        "toy/high/b.py": "import toy.low.a\nfrom toy.low import f\n",
        "toy/high/c.py": "def g():\n    import importlib\n    importlib.import_module('toy')\n",
    })
    graph, _ = import_graph(root, ["toy"])
    assert graph["toy.high.b"] == {"toy.low.a": 1, "toy.low": 2}
    assert cycles(graph) == []
    assert upward_imports(graph, TOY_LAYERS, "toy") == [("toy.high.c", "toy", 3)]


def test_no_module_is_over_500_lines():
    # small modules with one job (issue 20): a module that outgrows this is split
    root = Path(__file__).resolve().parents[1]
    long = [f"{p.relative_to(root)}: {n}" for pkg in ("sixdof_jax", "oracles")
            for p in sorted((root / pkg).rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > 500]
    assert not long, long
