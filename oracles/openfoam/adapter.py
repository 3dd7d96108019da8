"""Every interaction with OpenFOAM, in one class (docs/openfoam.md).

OpenFOAM is driven as programs on a case directory, one solver run per coupled interval
(restart-per-interval: see docs/openfoam.md, "Why a restart per interval"):

* the environment is OpenFOAM's ``etc/bashrc`` sourced once (Debian: ``/usr/share/openfoam``;
  ``SIXDOF_OPENFOAM_BASHRC`` names another), captured and reused for every program;
* ``system/controlDict``: ``startFrom``, ``endTime``, ``deltaT``, ``writeControl`` and
  ``writeInterval`` are rewritten before each run (the rest of the file is the case's);
* ``constant/motion.dat``: the table of ``tabulated6DoFMotion`` (``solidBody`` motion of the
  whole grid), one row ``(t ((r_g,O) (a b c)))`` per flow-solver substep, where the grid point
  ``x_F`` goes to ``R x_F + r_g,O`` with ``R = R_x(a) R_y(b) R_z(c)`` (degrees; OpenFOAM's
  ``quaternion::XYZ``, checked in tests/openfoam against the points the solver writes);
* the ``forces`` function object's ``postProcessing/<name>/<startTime>/force.dat`` and
  ``moment.dat``: the total force and the moment about ``CofR = (0 0 0)`` in O axes, one row
  per substep;
* a time directory (``<t>/``: the fields, ``polyMesh/points``, ``meshPhi``, ``uniform/``) is
  the restart state; written in ascii with 17 significant digits, every double is read back
  exactly.

numpy + standard library only.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess

import numpy as np

__all__ = ["OpenFoamAdapter", "OpenFoamMissingError", "OpenFoamSolverError", "find_bashrc",
           "foam_env", "euler_xyz_deg", "rotation_xyz_deg", "read_points", "time_dirs"]

#: Where the Debian/Ubuntu package puts OpenFOAM's environment file.
DEBIAN_BASHRC = "/usr/share/openfoam/etc/bashrc"
_ENV_CACHE: dict = {}


class OpenFoamMissingError(RuntimeError):
    """OpenFOAM (its environment file or a program) is not installed here."""


class OpenFoamSolverError(RuntimeError):
    """An OpenFOAM program failed (its exit status and the end of its log)."""


def find_bashrc() -> str:
    """OpenFOAM's environment file: ``$SIXDOF_OPENFOAM_BASHRC``, ``$WM_PROJECT_DIR/etc/bashrc``
    or Debian's. Raises OpenFoamMissingError naming what to install."""
    for cand in (os.environ.get("SIXDOF_OPENFOAM_BASHRC"),
                 os.environ.get("WM_PROJECT_DIR") and
                 os.path.join(os.environ["WM_PROJECT_DIR"], "etc", "bashrc"),
                 DEBIAN_BASHRC):
        if cand and os.path.isfile(cand):
            return cand
    raise OpenFoamMissingError(
        "OpenFOAM is not installed: no environment file (tried $SIXDOF_OPENFOAM_BASHRC, "
        f"$WM_PROJECT_DIR/etc/bashrc, {DEBIAN_BASHRC}); on Debian/Ubuntu: apt-get install "
        "openfoam (docs/openfoam.md, 'Installing OpenFOAM')")


def foam_env(bashrc: str | None = None) -> dict:
    """The environment with OpenFOAM's bashrc sourced (computed once per file)."""
    bashrc = bashrc or find_bashrc()
    if bashrc not in _ENV_CACHE:
        out = subprocess.run(["bash", "-c", 'source "$0" >/dev/null 2>&1; env -0', bashrc],
                             capture_output=True, timeout=60, check=False).stdout
        env = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
        if "WM_PROJECT_DIR" not in env:
            raise OpenFoamMissingError(f"sourcing {bashrc} set no WM_PROJECT_DIR: not an "
                                       "OpenFOAM environment file")
        _ENV_CACHE[bashrc] = env
    return dict(_ENV_CACHE[bashrc])


def rotation_xyz_deg(a) -> np.ndarray:
    """``R_x(a0) R_y(a1) R_z(a2)`` for angles in degrees (OpenFOAM's ``quaternion::XYZ``)."""
    x, y, z = np.radians(np.asarray(a, float))
    cx, sx, cy, sy, cz, sz = math.cos(x), math.sin(x), math.cos(y), math.sin(y), \
        math.cos(z), math.sin(z)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rx @ Ry @ Rz


def euler_xyz_deg(R) -> np.ndarray:
    """The angles (degrees) with ``rotation_xyz_deg(a) = R`` (``|a1| < 90``)."""
    R = np.asarray(R, float)
    b = math.atan2(R[0, 2], math.hypot(R[0, 0], R[0, 1]))
    a = math.atan2(-R[1, 2], R[2, 2])
    c = math.atan2(-R[0, 1], R[0, 0])
    return np.degrees([a, b, c])


def time_dirs(case_dir) -> list:
    """``[(t, name)]`` of the case's time directories, in time order (``0`` included)."""
    out = []
    for name in os.listdir(case_dir):
        try:
            t = float(name)
        except ValueError:
            continue
        if os.path.isdir(os.path.join(case_dir, name)) and math.isfinite(t):
            out.append((t, name))
    return sorted(out)


_TRIPLE = re.compile(r"\(\s*([^()\s]+)\s+([^()\s]+)\s+([^()\s]+)\s*\)")


def _foam_list_body(path):
    """The text of an OpenFOAM ascii list file after its header: ``(count, body)``."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r"//[^\n]*", "", text)
    head = text.index("FoamFile")
    end = text.index("}", head) + 1
    m = re.match(r"\s*(\d+)\s*\(", text[end:])
    if m is None:
        raise ValueError(f"{path}: not an ascii OpenFOAM list (writeFormat ascii)")
    return int(m.group(1)), text[end + m.end():]


def read_points(path) -> np.ndarray:
    """A ``polyMesh/points`` file (ascii) as an (N, 3) array."""
    n, body = _foam_list_body(path)
    pts = np.array(_TRIPLE.findall(body)[:n], dtype=float)
    if pts.shape != (n, 3):
        raise ValueError(f"{path}: expected {n} points, read {pts.shape[0]}")
    return pts


def read_fo_file(path) -> tuple:
    """A ``force.dat``/``moment.dat`` of the forces function object: ``(t (n,), total (n, 3))``
    (the first triple of each row: total = pressure + viscous)."""
    times, tot = [], []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("#") or not line.strip():
                continue
            t, rest = line.split(None, 1)
            m = _TRIPLE.search(rest)
            if m is None:
                raise ValueError(f"{path}: cannot read the row {line.strip()!r}")
            times.append(float(t))
            tot.append([float(v) for v in m.groups()])
    return np.array(times), np.array(tot).reshape(-1, 3)


class OpenFoamAdapter:
    """The only place that runs OpenFOAM programs or reads and writes its files.

    Arguments:
        case_dir: the OpenFOAM case directory (``0/``, ``constant/``, ``system/``).
        solver: the solver program (e.g. ``rhoCentralDyMFoam``).
        function_object: the name of the ``forces`` function object in ``controlDict``.
        timeout_s: the longest one program may run.

    Raises:
        OpenFoamMissingError: no OpenFOAM environment, or the solver is not on its PATH.
    """

    def __init__(self, case_dir, solver, *, function_object="forces", timeout_s=600.0):
        self.case_dir = os.path.abspath(case_dir)
        self.solver = str(solver)
        self.fo = str(function_object)
        self.timeout_s = float(timeout_s)
        self.env = foam_env()
        for prog in (self.solver, "blockMesh"):
            if shutil.which(prog, path=self.env.get("PATH")) is None:
                raise OpenFoamMissingError(f"the OpenFOAM program {prog!r} is not on the PATH "
                                           "of OpenFOAM's environment (docs/openfoam.md)")

    # -- programs -----------------------------------------------------------------------
    def run(self, program, *args, log=None):
        """Run an OpenFOAM program in the case; its output goes to ``log.<program>``.

        Raises:
            OpenFoamSolverError: a non-zero exit status or a timeout, with the log's end.
        """
        log = os.path.join(self.case_dir, log or f"log.{program}")
        with open(log, "w", encoding="utf-8") as fh:
            try:
                rc = subprocess.run([program, "-case", self.case_dir, *args], stdout=fh,
                                    stderr=subprocess.STDOUT, env=self.env, cwd=self.case_dir,
                                    timeout=self.timeout_s, check=False).returncode
            except subprocess.TimeoutExpired:
                rc = "timeout"
        if rc != 0:
            with open(log, encoding="utf-8", errors="replace") as fh:
                tail = " | ".join(ln.strip() for ln in fh.readlines()[-8:] if ln.strip())
            why = (f"ran past {self.timeout_s:g} s" if rc == "timeout"
                   else f"exit status {rc}")
            raise OpenFoamSolverError(f"{program} failed ({why}); end of "
                                      f"{os.path.basename(log)}: {tail}")

    def ensure_mesh(self):
        """``blockMesh`` when the case has no ``constant/polyMesh`` yet."""
        if not os.path.isfile(os.path.join(self.case_dir, "constant", "polyMesh", "points")):
            self.run("blockMesh")

    # -- files ---------------------------------------------------------------------------
    def set_control(self, *, end_time, delta_t, write_steps):
        """Rewrite the run-control entries of ``system/controlDict``: start from the latest
        time, stop at ``end_time``, write once ``write_steps`` steps after the start."""
        path = os.path.join(self.case_dir, "system", "controlDict")
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        values = {"startFrom": "latestTime", "stopAt": "endTime", "endTime": repr(end_time),
                  "deltaT": repr(delta_t), "writeControl": "runTime",
                  "writeInterval": repr(write_steps * delta_t), "adjustTimeStep": "no"}
        for key, val in values.items():
            pat = re.compile(rf"^{key}\s+[^;]*;", re.M)
            if pat.search(text):
                text = pat.sub(f"{key} {val};", text, count=1)
            else:
                text = text.rstrip() + f"\n{key} {val};\n"
        tmp = path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)

    def write_motion(self, times, T):
        """The ``tabulated6DoFMotion`` table: grid → O transforms ``T`` (n, 4, 4) at
        ``times``."""
        rows = []
        for t, Tj in zip(times, np.asarray(T, float)):
            r = [float(v) for v in Tj[:3, 3]]
            a = [float(v) for v in euler_xyz_deg(Tj[:3, :3])]
            rows.append(f"    ({float(t)!r} (({r[0]!r} {r[1]!r} {r[2]!r}) "
                        f"({a[0]!r} {a[1]!r} {a[2]!r})))")
        path = os.path.join(self.case_dir, "constant", "motion.dat")
        with open(path + ".tmp", "w", encoding="utf-8") as fh:
            fh.write(f"{len(rows)}\n(\n" + "\n".join(rows) + "\n)\n")
        os.replace(path + ".tmp", path)

    def latest_time(self):
        """``(t, name)`` of the latest time directory."""
        dirs = time_dirs(self.case_dir)
        if not dirs:
            raise FileNotFoundError(f"{self.case_dir} has no time directory (0/)")
        return dirs[-1]

    def advance(self):
        """Run the solver from the latest time to ``endTime``; the forces function object's
        rows of this run: ``(t (n,), F_O (n, 3) [N], M_O (n, 3) [N m] about O's origin)``."""
        _, start = self.latest_time()
        out = os.path.join(self.case_dir, "postProcessing", self.fo, start)
        shutil.rmtree(out, ignore_errors=True)
        self.run(self.solver)
        t, F = read_fo_file(os.path.join(out, "force.dat"))
        t_m, M = read_fo_file(os.path.join(out, "moment.dat"))
        if t.shape != t_m.shape or not np.array_equal(t, t_m) or t.size == 0:
            raise OpenFoamSolverError(f"the forces function object wrote {t.size} force and "
                                      f"{t_m.size} moment rows in {out}")
        return t, F, M

    def points(self, name=None) -> np.ndarray:
        """The grid points the solver wrote at time ``name`` (default: the latest)."""
        name = name or self.latest_time()[1]
        return read_points(os.path.join(self.case_dir, name, "polyMesh", "points"))

    def points0(self) -> np.ndarray:
        """The undisplaced grid (``constant/polyMesh/points``)."""
        return read_points(os.path.join(self.case_dir, "constant", "polyMesh", "points"))

    def prune(self, keep):
        """Remove every time directory but ``0`` and the names in ``keep``."""
        for _, name in time_dirs(self.case_dir):
            if name != "0" and name not in keep:
                shutil.rmtree(os.path.join(self.case_dir, name), ignore_errors=True)

    def save_time(self, name, dst):
        """Copy the time directory ``name`` into the folder ``dst``."""
        shutil.copytree(os.path.join(self.case_dir, name), os.path.join(dst, name))

    def restore_time(self, src, name):
        """Make ``src/name`` the case's latest time directory (later ones removed)."""
        self.prune(keep=())
        shutil.copytree(os.path.join(src, name), os.path.join(self.case_dir, name))


# -- OpenFOAM's own rigid-body solver (the cross-code verification, docs/openfoam.md) --------
def _vec(v):
    return "(" + " ".join(repr(float(c)) for c in np.ravel(v)) + ")"


def write_sixdof_dict(case_dir, *, patch, mass, inertia, centre_of_mass, orientation, g,
                      initial_centre_of_mass, solver="Newmark"):
    """``constant/dynamicMeshDict`` for ``sixDoFRigidBodyMotion`` moving the whole grid with
    the body (``innerDistance`` beyond the domain), in the plane y = const, turning about y
    (the 2-D case's constraints), starting at rest relative to O from the pose
    (``centre_of_mass``, ``orientation`` = R_OF) whose undisplaced grid is constant/polyMesh
    (``initialOrientation`` I, ``initialCentreOfMass`` the CG in the grid)."""
    text = f"""FoamFile
{{
    version     2.0;
    format      ascii;
    class       dictionary;
    location    "constant";
    object      dynamicMeshDict;
}}
// written by oracles/openfoam/adapter.py: OpenFOAM's own 6-DoF solver on the body
dynamicFvMesh       dynamicMotionSolverFvMesh;
motionSolverLibs    (sixDoFRigidBodyMotion);
motionSolver        sixDoFRigidBodyMotion;
patches             ({patch});
innerDistance       1e3;
outerDistance       2e3;
mass                {float(mass)!r};
centreOfMass        {_vec(centre_of_mass)};
initialCentreOfMass {_vec(initial_centre_of_mass)};
momentOfInertia     {_vec(inertia)};
orientation         {_vec(orientation)};
initialOrientation  (1 0 0 0 1 0 0 0 1);
velocity            (0 0 0);
angularMomentum     (0 0 0);
g                   {_vec(g)};
rho                 rho;
report              on;
accelerationRelaxation 1;
solver
{{
    type {solver};
}}
constraints
{{
    inPlane {{ sixDoFRigidBodyMotionConstraint plane; normal (0 1 0); }}
    aboutY  {{ sixDoFRigidBodyMotionConstraint axis; axis (0 1 0); }}
}}
"""
    path = os.path.join(case_dir, "constant", "dynamicMeshDict")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    # the motion solver's point field, in the start time: every boundary 'calculated', so the
    # whole grid (far field included) takes the body's displacement
    start = time_dirs(case_dir)[-1][1]
    with open(os.path.join(case_dir, start, "pointDisplacement"), "w", encoding="utf-8") as fh:
        fh.write(f"""FoamFile
{{
    version     2.0;
    format      ascii;
    class       pointVectorField;
    location    "{start}";
    object      pointDisplacement;
}}
dimensions      [0 1 0 0 0 0 0];
internalField   uniform (0 0 0);
boundaryField
{{
    frontAndBack {{ type empty; }}
    ".*"         {{ type calculated; value uniform (0 0 0); }}
}}
""")


def read_sixdof_state(path) -> dict:
    """``uniform/sixDoFRigidBodyMotionState`` of a time directory: its vectors and tensors as
    arrays (``centreOfRotation``, ``orientation`` (3, 3), ``velocity``, ``piv``...)."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    out = {}
    for key, body in re.findall(r"^\s*(\w+)\s+\(([^()]*)\)\s*;", text, flags=re.M):
        v = np.array(body.split(), dtype=float)
        out[key] = v.reshape(3, 3) if v.size == 9 else v
    return out
