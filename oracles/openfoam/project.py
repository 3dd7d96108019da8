"""Is a directory an OpenFOAM case set up for the coupled backend? (docs/openfoam.md)

:func:`check_project` reads (never evaluates) the few entries the backend relies on and names
the first thing missing in one line: the case files, the rigid ``solidBody`` motion with the
``tabulated6DoFMotion`` table about ``CofG (0 0 0)``, the ``forces`` function object on the
body's patch with moments about the origin, and ``sixdof.json`` with the reference quantities.
:func:`copy_case` copies the shipped case (``oracles/openfoam/case/<name>/``).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil

__all__ = ["OpenFoamConfigError", "check_project", "copy_case", "SHIPPED_CASES",
           "REFERENCE_KEYS", "shipped_case_dir", "foam_entry"]

_HERE = os.path.dirname(os.path.abspath(__file__))
#: the case directories shipped under oracles/openfoam/case/
SHIPPED_CASES = ("diamond2d",)
#: what sixdof.json must hold
REFERENCE_KEYS = ("solver", "patch", "r_cg_grid_m", "S_m2", "L_m", "q_ref_Pa", "a_ref_m_s")
STATIC_DEFAULTS = {"chunk_steps": 250, "min_chunks": 2, "max_chunks": 8, "tol": 2e-3}


class OpenFoamConfigError(ValueError):
    """The directory is not an OpenFOAM case set up for the coupled backend."""


def shipped_case_dir(name="diamond2d") -> str:
    if name not in SHIPPED_CASES:
        raise OpenFoamConfigError(f"no shipped OpenFOAM case {name!r}; shipped: "
                                  f"{', '.join(SHIPPED_CASES)}")
    return os.path.join(_HERE, "case", name)


def copy_case(dst, name="diamond2d") -> str:
    """Copy the shipped case ``name`` to the new directory ``dst``; returns ``dst``."""
    shutil.copytree(shipped_case_dir(name), dst)
    return os.path.abspath(dst)


def _text(path):
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def foam_entry(text, key):
    """The value of a top-level-looking ``key value;`` entry of an OpenFOAM dictionary text
    (the first one), or None."""
    m = re.search(rf"(?:^|[\s{{;]){re.escape(key)}\s+([^;{{}}]+);", text)
    return None if m is None else " ".join(m.group(1).split())


def _block(text, name):
    """The text inside ``name { ... }`` (first one, braces balanced), or None."""
    m = re.search(rf"(?:^|\s){re.escape(name)}\s*\{{", text)
    if m is None:
        return None
    depth, i = 1, m.end()
    while depth and i < len(text):
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        i += 1
    return text[m.end():i - 1]


def _vector_is_zero(val):
    try:
        return val is not None and all(float(v) == 0.0 for v in val.strip("() ").split()) \
            and len(val.strip("() ").split()) == 3
    except ValueError:
        return False


def _positive(where, key, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or not v > 0:
        raise OpenFoamConfigError(f"{where}: {key} must be a finite number > 0, got {v!r}")
    return float(v)


def read_reference(project_dir) -> dict:
    """``sixdof.json`` of the case, checked (numbers finite, > 0 where they must be)."""
    path = os.path.join(project_dir, "sixdof.json")
    if not os.path.isfile(path):
        raise OpenFoamConfigError(f"no sixdof.json in {project_dir} (the reference quantities: "
                                  f"{', '.join(REFERENCE_KEYS)}; docs/openfoam.md)")
    try:
        with open(path, encoding="utf-8") as fh:
            ref = json.load(fh)
    except (OSError, ValueError) as e:
        raise OpenFoamConfigError(f"{path}: not readable JSON: {e}") from None
    if not isinstance(ref, dict):
        raise OpenFoamConfigError(f"{path}: must hold a JSON object")
    missing = [k for k in REFERENCE_KEYS if k not in ref]
    if missing:
        raise OpenFoamConfigError(f"{path} lacks {', '.join(missing)}")
    for key in ("S_m2", "L_m", "q_ref_Pa", "a_ref_m_s"):
        ref[key] = _positive(path, key, ref[key])
    cg = ref["r_cg_grid_m"]
    if not isinstance(cg, list) or len(cg) != 3 or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
            for c in cg):
        raise OpenFoamConfigError(f"{path}: r_cg_grid_m must be a list of 3 finite numbers "
                                  f"(the CG in grid coordinates, m), got {cg!r}")
    for key in ("solver", "patch"):
        if not isinstance(ref[key], str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", ref[key]):
            raise OpenFoamConfigError(f"{path}: {key} must be a plain name, got {ref[key]!r}")
    ref.setdefault("function_object", "forces")
    static = dict(STATIC_DEFAULTS, **(ref.get("static") or {}))
    for key in ("chunk_steps", "min_chunks", "max_chunks"):
        v = static[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise OpenFoamConfigError(f"{path}: static.{key} must be an integer >= 1, got {v!r}")
    static["tol"] = _positive(path, "static.tol", static["tol"])
    ref["static"] = static
    return ref


def check_project(project_dir) -> dict:
    """Check an OpenFOAM case for the coupled backend; its ``sixdof.json`` (checked).

    Raises:
        OpenFoamConfigError: one line naming the first thing missing or wrong.
    """
    d = os.path.abspath(str(project_dir))
    if not os.path.isdir(d):
        raise OpenFoamConfigError(f"OpenFOAM case directory {d} does not exist (it holds 0/, "
                                  "constant/, system/ and sixdof.json)")
    for rel in ("0", "system/controlDict", "constant/dynamicMeshDict"):
        if not os.path.exists(os.path.join(d, rel)):
            raise OpenFoamConfigError(f"{d} has no {rel} (an OpenFOAM case with a moving "
                                      "mesh: 0/, system/controlDict, constant/dynamicMeshDict)")
    if not (os.path.isfile(os.path.join(d, "constant", "polyMesh", "points"))
            or os.path.isfile(os.path.join(d, "system", "blockMeshDict"))):
        raise OpenFoamConfigError(f"{d} has no mesh: neither constant/polyMesh nor "
                                  "system/blockMeshDict")
    dyn_path = os.path.join(d, "constant", "dynamicMeshDict")
    dyn = _text(dyn_path)
    need = {"dynamicFvMesh": "dynamicMotionSolverFvMesh", "motionSolver": "solidBody",
            "solidBodyMotionFunction": "tabulated6DoFMotion"}
    for key, val in need.items():
        got = foam_entry(dyn, key)
        if got != val:
            raise OpenFoamConfigError(
                f"{dyn_path}: {key} is {got!r}, but rigid motion prescribed by the "
                f"propagator needs {key} {val}; (with " + ", ".join(
                    f"{k} {v}" for k, v in need.items()) + ", CofG (0 0 0))")
    if not _vector_is_zero(foam_entry(dyn, "CofG")):
        raise OpenFoamConfigError(f"{dyn_path}: CofG must be (0 0 0) (the table holds the "
                                  f"grid's transform about its origin), got "
                                  f"{foam_entry(dyn, 'CofG')!r}")
    if foam_entry(dyn, "timeDataFileName") != '"<constant>/motion.dat"':
        raise OpenFoamConfigError(f'{dyn_path}: timeDataFileName must be "<constant>/motion.dat"'
                                  " (the backend writes that table)")
    ref = read_reference(d)
    cd_path = os.path.join(d, "system", "controlDict")
    cd = _text(cd_path)
    fo = _block(cd, ref["function_object"])
    if fo is None or foam_entry(fo, "type") != "forces":
        raise OpenFoamConfigError(f"{cd_path} has no forces function object named "
                                  f"{ref['function_object']!r} (type forces; patches "
                                  f"({ref['patch']}); CofR (0 0 0); writeInterval 1)")
    patches = foam_entry(fo, "patches") or ""
    if ref["patch"] not in patches.strip("() ").split():
        raise OpenFoamConfigError(f"{cd_path}: the forces function object's patches "
                                  f"{patches!r} do not include the body's patch {ref['patch']!r}")
    if not _vector_is_zero(foam_entry(fo, "CofR")):
        raise OpenFoamConfigError(f"{cd_path}: the forces function object must take moments "
                                  "about the origin, CofR (0 0 0) (the backend moves them to "
                                  "the CG)")
    if foam_entry(fo, "writeControl") != "timeStep" or foam_entry(fo, "writeInterval") != "1":
        raise OpenFoamConfigError(f"{cd_path}: the forces function object must write every "
                                  "step (writeControl timeStep; writeInterval 1)")
    fmt, prec = foam_entry(cd, "writeFormat"), foam_entry(cd, "writePrecision")
    if fmt != "ascii" or prec is None or not prec.isdigit() or int(prec) < 17:
        raise OpenFoamConfigError(f"{cd_path}: writeFormat ascii and writePrecision 17 are "
                                  f"needed (a restart reads back every double exactly), got "
                                  f"{fmt} / {prec}")
    dt = foam_entry(cd, "deltaT")
    try:
        ref["deltaT"] = _positive(cd_path, "deltaT", float(dt))
    except (TypeError, ValueError):
        raise OpenFoamConfigError(f"{cd_path}: deltaT must be a number, got {dt!r}") from None
    return ref
