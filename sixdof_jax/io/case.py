"""Case files: TOML in, ``(Model, State x0, integration settings)`` out.

A case file describes one run::

    case = sj.load_case("nesc_06")         # a shipped case by name, or a path to a .toml
    traj = sj.run_case(case)

The schema, table by table, is ``docs/cases.md`` (the single source); reading and error
messages are :mod:`sixdof_jax.io.reader`, the tables' meaning :mod:`sixdof_jax.io.builders`.
Every error is a :class:`~sixdof_jax.io.reader.CaseError` naming the file and ``[table] key``.

Reusable vehicles: ``[vehicle] use = "nesc_cannonball"`` takes the vehicle keys of
``sixdof_jax/data/vehicles/nesc_cannonball.toml`` (or of a ``.toml`` path, relative to the
case file); keys given beside ``use`` override the same keys of the vehicle file.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

from sixdof_jax.core.integrate import Trajectory, propagate
from sixdof_jax.core.memory import check_saved_size, sample_bytes
from sixdof_jax.core.model import Model
from sixdof_jax.core.state import State
from sixdof_jax.io import builders
from sixdof_jax.io import coupling as _coupling
from sixdof_jax.io import datafiles as _datafiles
from sixdof_jax.io import decks as _decks, profiles as _profiles  # noqa: F401 (model = "table")
from sixdof_jax.io import thrust as _thrust
from sixdof_jax.io.reader import CaseError, Table, hint, typename

__all__ = ["Case", "load_case", "parse_case", "run_case", "list_cases", "case_path",
           "list_vehicles", "read_toml", "TABLES"]

TABLES = ("vehicle", "planet", "atmosphere", "wind", "aero", "initial", "integration",
          "dispersions",  # [dispersions]: read by sixdof_jax.batch.dispersions (Monte Carlo)
          "fit",  # [fit]: sixdof_jax/estimate/config.py (ignored by runs)
          "target",  # [target]: sixdof_jax/io/target.py, sixdof target (ignored by runs)
          "coupling", "startup",  # the coupled driver: sixdof_jax/io/coupling.py
          "thrust")  # a motor: sixdof_jax/io/thrust.py


class Case(NamedTuple):
    """A loaded case: the model, the initial state and the integration settings."""

    name: str
    description: str
    model: Model
    x0: State
    dt: float  #: step [s]
    n_steps: int
    save_every: int
    scheme: str
    t_final: float | None  #: stop time [s] since epoch, or None to run ``n_steps``
    stop_alt_m: float | None  #: ground-impact height [m], None: no altitude stop
    t0: float = 0.0  #: epoch offset of the start [s]
    path: str | None = None  #: the file it came from
    freeze: str = "coefficients"  #: what a frozen step holds: "coefficients" | "loads"
    #: ``[coupling]``: a :class:`~sixdof_jax.cfd.coupled.Coupling`, or None
    coupling: Any = None
    #: ``[startup]``: a :class:`~sixdof_jax.io.coupling.StartupSpec`, or None
    startup: Any = None

    @property
    def is_coupled(self) -> bool:
        """Run by the coupled driver (the case has ``[coupling]`` or ``[startup]``)."""
        return self.coupling is not None or self.startup is not None


# ---------------------------------------------------------------------------------------------
# shipped cases and vehicles


def _cases_dir():
    return resources.files("sixdof_jax") / "data" / "cases"


def list_cases() -> list[str]:
    """Names of the case files shipped in ``sixdof_jax/data/cases`` (without ``.toml``), sorted."""
    return sorted(p.name[: -len(".toml")] for p in _cases_dir().iterdir()
                  if p.name.endswith(".toml"))


def case_path(name_or_path: str | Path) -> Path:
    """Resolve a shipped case name (``"nesc_06"``) or a path to a ``.toml`` file.

    An existing file wins; otherwise a bare name (no directory, optional ``.toml``) is looked
    up among the shipped cases. Raises :class:`CaseError` for neither, with close names.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.is_dir():
        raise CaseError(f"case {str(name_or_path)!r} is a directory; give a case file (.toml) "
                        f"or the name of a shipped case (sixdof cases lists them)")
    stem = p.name[: -len(".toml")] if p.name.endswith(".toml") else p.name
    if p.parent == Path(".") and stem:
        shipped = _cases_dir() / f"{stem}.toml"
        if shipped.is_file():
            return Path(str(shipped))
    names = list_cases()
    close = hint(stem, names)
    raise CaseError(
        f"case {str(name_or_path)!r}: no such file, and not a shipped case{close} "
        f"(shipped: {', '.join(names) or 'none'})"
    )


def _vehicles_dir():
    return resources.files("sixdof_jax") / "data" / "vehicles"


def list_vehicles() -> list[str]:
    """Names of the vehicle files shipped in ``sixdof_jax/data/vehicles``, sorted."""
    return sorted(p.name[: -len(".toml")] for p in _vehicles_dir().iterdir()
                  if p.name.endswith(".toml"))


def read_toml(p, source: str) -> dict:
    """The parsed TOML file ``p`` (``source``: its name in messages), or a one-line
    :class:`CaseError`: unreadable, not UTF-8, not valid TOML."""
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise CaseError(f"{source}: not valid TOML: {e}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise CaseError(f"{source}: arrays or inline tables nested too deeply to read (a "
                        f"case file nests a few levels)") from None
    except UnicodeDecodeError as e:  # TOML is UTF-8 text; a binary or Latin-1 file is not
        raise CaseError(f"{source}: not UTF-8 text (byte offset {e.start}: "
                        f"{e.object[e.start:e.start + 1]!r}); a case file is TOML, which is "
                        f"UTF-8") from None
    except OSError as e:
        raise CaseError(f"{source}: cannot read: {e}") from None


def _resolve_vehicle(t: Table, case_file: str | None) -> Table:
    """``[vehicle] use = NAME | PATH``: the vehicle file's keys, overridden by the case's."""
    if not t.has("use"):
        return t
    use = t.string("use")
    p = Path(use)
    if p.suffix == ".toml":
        base = Path(case_file).parent if case_file else Path(".")
        p = p if p.is_absolute() else base / p
        if not p.is_file():
            raise t.error("use", f"no vehicle file {str(p)!r}")
        label = str(p)
    else:
        shipped = _vehicles_dir() / f"{use}.toml"
        if not shipped.is_file():
            names = list_vehicles()
            raise t.error("use", f"{use!r} is not a shipped vehicle{hint(use, names)}; "
                                 f"shipped: {', '.join(names)}, or give a path to a .toml")
        p, label = Path(str(shipped)), f"vehicles/{use}.toml"
    data = read_toml(p, label)
    data.pop("description", None)
    merged = {**data, **{k: v for k, v in t.data.items() if k != "use"}}
    return Table(f"{t.source} (vehicle from {label})", "vehicle", merged)


# ---------------------------------------------------------------------------------------------
# loading


def load_case(path: str | Path, *, initial_state=None) -> Case:
    """Load and validate a case file (a path, or the name of a shipped case).

    ``initial_state``: the function that makes the state of the ``[initial]`` table (default
    :func:`sixdof_jax.env.kinematics.initial_state`; the command line passes the same
    function run through a kept program).

    Returns:
        A :class:`Case`.

    Raises:
        CaseError: the file is missing, is not valid TOML, or breaks the schema (module
            docstring); the message names the ``[table] key``.
    """
    p = case_path(path)
    data = read_toml(p, p.name)
    return parse_case(data, name=p.stem, source=p.name, path=str(p),
                      initial_state=initial_state)


def parse_case(data: dict, *, name: str = "case", source: str = "<case>",
               path: str | None = None, initial_state=None) -> Case:
    """Build a :class:`Case` from already-parsed TOML data (a dict of tables).

    ``name`` is the default case name (a file's stem) and ``source`` the label that error
    messages start with; ``initial_state`` as for :func:`load_case`.
    """
    if not isinstance(data, dict):
        raise CaseError(f"{source}: a case is a table of tables, got {type(data).__name__}")
    top = Table(source, "", data)
    top.allow(["name", "description", *TABLES])
    case_name = top.string("name", default=name)
    description = top.string("description", default="")
    for t in ("vehicle", "initial", "integration"):
        if t not in data:
            raise CaseError(f"{source}: missing required table [{t}]")
    tables = {}
    for t in TABLES:
        v = data.get(t, {})
        if not isinstance(v, dict):
            raise CaseError(f"{source}: [{t}] must be a table, got {typename(v)}")
        tables[t] = Table(source, t, v)
    _datafiles.CASE_DIR.set(None if path is None else str(Path(path).parent))  # data files

    vt = _resolve_vehicle(tables["vehicle"], path)
    vehicle = builders.vehicle(vt) if "thrust" not in data else None  # else after [integration]
    planet = builders.build("planet", tables["planet"])
    atmosphere = builders.build("atmosphere", tables["atmosphere"])
    wind = builders.build("wind", tables["wind"])
    aero, rates = builders.aero(tables["aero"])
    integ = builders.integration(tables["integration"])
    if "thrust" in data:  # the vehicle with its motor (ignition defaults to t0_s)
        vehicle = _thrust.propelled_vehicle(tables["thrust"], vt, t0=integ["t0"], case_file=path)
    model = Model(vehicle=vehicle, planet=planet, atmosphere=atmosphere, wind=wind, aero=aero,
                  rates=rates)
    x0 = builders.initial(tables["initial"], planet, integ, make_state=initial_state)
    _check_saved_size(tables["integration"], integ, x0)
    cp = spec = None
    given = [f"[{t}]" for t in ("coupling", "startup") if t in data]
    if given:
        _coupling.check_integration(tables["integration"], integ, " and ".join(given))
    if "coupling" in data:
        cp, aero = _coupling.coupling(tables["coupling"], freeze_default=integ["freeze"],
                                      model=model, x0=x0, t0=integ["t0"])
        model = Model(vehicle=vehicle, planet=planet, atmosphere=atmosphere, wind=wind,
                      aero=aero, rates=rates)
    if "startup" in data:
        spec = _coupling.startup(tables["startup"], dt=integ["dt"])
    return Case(name=case_name, description=description, model=model, x0=x0, dt=integ["dt"],
                n_steps=integ["n_steps"], save_every=integ["save_every"],
                scheme=integ["scheme"], t_final=integ["t_final"],
                stop_alt_m=integ["stop_alt_m"], t0=integ["t0"], path=path,
                freeze=integ["freeze"], coupling=cp, startup=spec)


def _check_saved_size(t: Table, integ: dict, x0) -> None:
    """Refuse, naming the keys, a run whose saved samples would not fit in memory
    (:mod:`sixdof_jax.core.memory`: what propagate would refuse, said before compiling)."""
    try:
        check_saved_size(integ["n_steps"], integ["save_every"], sample_bytes(x0))
    except ValueError as e:
        key = "n_steps" if t.has("n_steps") else "t_final_s"
        raise t.error(f"{key} | save_every", str(e)) from None


def run_case(case: Case, progress: bool = False) -> Trajectory:
    """Propagate a loaded case (:func:`sixdof_jax.core.integrate.propagate` with its settings).

    A case with ``[coupling]`` or ``[startup]`` runs the coupled driver
    (:func:`sixdof_jax.cfd.coupled.propagate_coupled`, its own aero model as the oracle, the
    startup history computed here); the result is its
    :func:`~sixdof_jax.cfd.coupled.as_trajectory` view (one sample per request, the history's
    first; ``progress`` is not shown).
    """
    if case.is_coupled:
        from sixdof_jax.cfd.coupled import as_trajectory, propagate_coupled

        tr = propagate_coupled(case.model, case.x0, dt=case.dt, n_steps=case.n_steps,
                               t0=case.t0, coupling=_coupling.case_coupling(case),
                               history=_coupling.case_history(case))
        return as_trajectory(tr)
    return propagate(
        case.model, case.x0, dt=case.dt, n_steps=case.n_steps, save_every=case.save_every,
        t0=case.t0, scheme=case.scheme, t_final=case.t_final, stop_alt_m=case.stop_alt_m,
        progress=progress, freeze=case.freeze,
    )
