"""Open-loop scenarios: a 6-DOF vehicle driven by actuator commands given as expressions of time.

A scenario file with an ``[open_loop]`` table (and a ``[scenario]`` table with its name) is run by
``shoal run`` (``timeseries.nc`` with the full pose, velocity, commands and actuators, and a
figure), described by ``shoal show`` and checked by ``shoal check``; ``shoal open-loop`` runs the
same table (and the bundled checks of ``shoal.vehicles/open_loop.toml``).  Keys
(``docs/six-dof.md`` has the reference)::

    [open_loop]
    vehicle = "remus100"          # a 6-DOF catalog vehicle, "vectored8", or a name in vehicle_file
    vehicle_file = "mine.toml"    # optional: a vehicle file (kind remus or thrusters), relative to this file
    t_final = 200.0               # s, > 0
    dt = 0.02                     # s, > 0
    integrator = "fossen"         # | "rk4"
    attitude = "euler"            # | "quaternion"
    quaternion_gain = 0.0         # 1/s: the norm-keeping term of the quaternion kinematics (>= 0)
    initial_eta = [x, y, z, phi, theta, psi]   # m, rad (REMUS kind; default: rest at the origin)
    initial_nu = [u, v, w, p, q, r]
    [open_loop.commands]          # expressions of t: rudder_deg, stern_plane_deg, propeller_rpm | thrust_J (N)
    [open_loop.current]           # model = "fossen" (default) | "constant" | "shear" | "gauss_markov"

Every refusal is a :class:`~shoal.errors.ScenarioError` naming the dotted key.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from shoal.environment.currents3d import ConstantCurrent3D, Current3D, GaussMarkovCurrent3D, ShearCurrent3D
from shoal.errors import ModelError, ScenarioError, ShoalError
from shoal.scenarios.current_keys import GaussMarkovKeys, refuse_other_keys
from shoal.scenarios.validation import validation_to_error
from shoal.vehicles.open_loop import OpenLoopResult, command_function, open_loop, thruster_command_function, thruster_open_loop
from shoal.vehicles.six_dof import SixDofVehicle, get_six_dof_vehicle, six_dof_vehicles_from_file
from shoal.vehicles.thrusters import ThrusterVehicle, example_thruster_vehicle, is_thruster_file, thruster_vehicles_from_file

#: Package of the bundled open-loop scenarios (``GROUP/NAME.toml``).
OPEN_LOOP_PACKAGE = "shoal.scenarios.openloop"
#: The top-level table that makes a scenario an open-loop one.
OPEN_LOOP_KEY = "open_loop"

__all__ = [
    "OPEN_LOOP_KEY",
    "LoadedOpenLoop",
    "OpenLoopScenarioSpec",
    "OpenLoopSection",
    "is_open_loop",
    "load_open_loop_raw",
    "load_open_loop_scenario",
    "open_loop_names",
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class OpenLoopInfo(_Strict):
    """``[scenario]`` of an open-loop scenario."""

    name: str
    title: str = ""
    description: str = ""


class _OpenLoopCurrentModelKeys(_Strict):
    """The first keys of ``[open_loop.current]``: the model and the keys of the fossen, constant and shear models."""

    model: Literal["fossen", "constant", "shear", "gauss_markov"] = Field(
        "fossen", description="fossen: his horizontal current mapped by the yaw only (remus100.py); the others 3-D"
    )
    speed: float | None = Field(None, ge=0, description="fossen, constant: V_c (m/s)")
    direction_deg: float | None = Field(None, description="fossen: direction the water flows towards (deg from north)")
    direction: float | None = Field(None, description="constant, shear: beta_c (rad)")
    vertical_angle: float | None = Field(None, description="constant, shear: alpha_c (rad, positive down)")
    profile: Literal["linear", "power"] | None = None
    surface_speed: float | None = Field(None, ge=0)
    shear: float | None = None
    depth: float | None = Field(None, gt=0, description="shear (power): depth of the seabed (m)")
    exponent: float | None = Field(None, gt=0)


# The keys in order: _OpenLoopCurrentModelKeys', the gauss_markov speed and direction keys (GaussMarkovKeys), then
# these (shoal.scenarios.current_keys).
class OpenLoopCurrent(GaussMarkovKeys, _OpenLoopCurrentModelKeys):
    """``[open_loop.current]``: the current (angles in rad as in ``[current]``, but ``direction_deg`` of ``fossen``)."""

    mean_vertical_angle: float | None = None
    vertical_angle_sigma: float | None = None
    vertical_angle_mu: float | None = None
    vertical_angle_min: float | None = None
    vertical_angle_max: float | None = None
    seed: int = Field(0, ge=0, description="gauss_markov: seed of the keyed draws")


_CURRENT_KEYS: dict[str, tuple[str, ...]] = {
    "fossen": ("speed", "direction_deg"),
    "constant": ("speed", "direction", "vertical_angle"),
    "shear": ("profile", "surface_speed", "shear", "depth", "exponent", "direction", "vertical_angle"),
    "gauss_markov": (*GaussMarkovCurrent3D.__dataclass_fields__, "seed"),
}


class OpenLoopSection(_Strict):
    """``[open_loop]``: the vehicle, its commands, the time grid, the integrator, the attitude form, the current."""

    description: str = ""
    vehicle: str = Field("remus100", description="A 6-DOF catalog vehicle, 'vectored8', or a name in vehicle_file")
    vehicle_file: str | None = Field(None, description="A 6-DOF vehicle file (kind remus or thrusters)")
    t_final: float = Field(gt=0, description="Length of the run (s)")
    dt: float = Field(gt=0, description="Step (s)")
    integrator: Literal["fossen", "rk4"] = "fossen"
    attitude: Literal["euler", "quaternion"] = "euler"
    quaternion_gain: float = Field(0.0, ge=0, description="Norm-keeping gain of the quaternion kinematics (1/s)")
    initial_eta: list[float] | None = Field(None, description="[x, y, z, phi, theta, psi] (m, rad)")
    initial_nu: list[float] | None = Field(None, description="[u, v, w, p, q, r] (m/s, rad/s)")
    commands: dict[str, str | float] = Field(default_factory=dict, description="Expressions of t per actuator")
    current: OpenLoopCurrent = Field(default_factory=OpenLoopCurrent)

    @field_validator("initial_eta", "initial_nu")
    @classmethod
    def _six(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and len(v) != 6:
            raise ValueError(f"must be 6 numbers, got {len(v)}")
        return v


class OpenLoopScenarioSpec(_Strict):
    """An open-loop scenario file."""

    scenario: OpenLoopInfo
    open_loop: OpenLoopSection


@dataclass(frozen=True)
class LoadedOpenLoop:
    """A validated open-loop scenario: its source, raw mapping, spec, vehicle and current."""

    source: str
    raw: dict[str, Any]
    spec: OpenLoopScenarioSpec
    vehicle: SixDofVehicle | ThrusterVehicle
    current3d: Current3D | None

    @property
    def name(self) -> str:
        """Scenario name."""
        return self.spec.scenario.name

    @property
    def section(self) -> OpenLoopSection:
        """The ``[open_loop]`` table."""
        return self.spec.open_loop

    def run(self, t_final: float | None = None) -> OpenLoopResult:
        """The run (its own ``t_final`` unless given)."""
        s = self.section
        tf = s.t_final if t_final is None else t_final
        n_steps = round(tf / s.dt)
        field = None if self.current3d is None else self.current3d.field(s.dt, n_steps + 1, self.section.current.seed)
        opts: dict[str, Any] = {"attitude": s.attitude, "current3d": field, "quaternion_gain": s.quaternion_gain}
        fossen = (s.current.speed or 0.0, s.current.direction_deg or 0.0)
        if isinstance(self.vehicle, ThrusterVehicle):
            return thruster_open_loop(self.vehicle, s.commands, tf, s.dt, s.integrator, fossen, **opts)
        v = self.vehicle.with_current(*fossen) if fossen[0] else self.vehicle
        return open_loop(v, s.commands, tf, s.dt, s.integrator, s.initial_eta, s.initial_nu, **opts)


def open_loop_names() -> list[str]:
    """Names of the bundled open-loop scenarios, e.g. ``six-dof/remus-open-loop``."""
    root = resources.files(OPEN_LOOP_PACKAGE)
    out: list[str] = []
    for group in sorted(root.iterdir(), key=lambda p: p.name):
        if group.is_dir() and not group.name.startswith("_"):
            out.extend(f"{group.name}/{f.name[:-5]}" for f in sorted(group.iterdir(), key=lambda p: p.name)
                       if f.name.endswith(".toml"))  # fmt: skip
    return out


def is_open_loop(raw: dict[str, Any]) -> bool:
    """True for a parsed scenario with an ``[open_loop]`` table."""
    return isinstance(raw, dict) and OPEN_LOOP_KEY in raw


def _vehicle(section: OpenLoopSection, base: Path | None, source: str) -> SixDofVehicle | ThrusterVehicle:
    try:
        if section.vehicle_file is not None:
            path = Path(section.vehicle_file)
            path = path if path.is_absolute() or base is None else base / path
            vehicles: dict[str, SixDofVehicle | ThrusterVehicle]
            if not path.is_file():
                raise ScenarioError(f"no such vehicle file {str(path)!r}", source=source, key="open_loop.vehicle_file")
            vehicles = dict(thruster_vehicles_from_file(path) if is_thruster_file(path) else six_dof_vehicles_from_file(path))
            if section.vehicle not in vehicles:
                raise ScenarioError(f"{section.vehicle!r} is not in vehicle_file ({', '.join(vehicles)})", source=source,
                                    key="open_loop.vehicle")  # fmt: skip
            return vehicles[section.vehicle]
        example = example_thruster_vehicle()
        return example if section.vehicle == example.name else get_six_dof_vehicle(section.vehicle)
    except ModelError as exc:
        key = (
            "open_loop.vehicle_file"
            if section.vehicle_file is not None and "unknown 6-DOF" not in str(exc)
            else "open_loop.vehicle"
        )
        raise ScenarioError(str(exc), source=source, key=key) from None


def _current(section: OpenLoopCurrent, source: str) -> Current3D | None:
    given = {k: v for k, v in section.model_dump().items() if v is not None and k not in ("model", "seed")}
    refuse_other_keys(given, section.model, _CURRENT_KEYS[section.model], "open_loop.current", source)
    try:
        if section.model == "fossen":
            return None
        if section.model == "constant":
            return ConstantCurrent3D(**given)
        if section.model == "shear":
            return ShearCurrent3D(**given)
        return GaussMarkovCurrent3D(**given)
    except ScenarioError as exc:
        raise ScenarioError(exc.reason, source=source, key=f"open_loop.{exc.key or 'current'}") from None


def _check_commands(section: OpenLoopSection, vehicle: SixDofVehicle | ThrusterVehicle, source: str) -> None:
    try:
        if isinstance(vehicle, ThrusterVehicle):
            thruster_command_function(section.commands, vehicle.n_thrusters)
        else:
            command_function(section.commands)
    except ModelError as exc:
        text = str(exc)
        name = next((n for n in section.commands if repr(n) in text or f"command {n}:" in text), None)
        key = f"open_loop.commands.{name}" if name is not None else "open_loop.commands"
        raise ScenarioError(text, source=source, key=key) from None
    if isinstance(vehicle, ThrusterVehicle):
        for k in ("initial_eta", "initial_nu"):
            if getattr(section, k) is not None:
                raise ScenarioError("is for REMUS-kind vehicles; a thruster vehicle starts at rest at the origin",
                                    source=source, key=f"open_loop.{k}")  # fmt: skip


def load_open_loop_raw(raw: dict[str, Any], source: str, base: Path | None = None) -> LoadedOpenLoop:
    """Validate a parsed open-loop scenario (its vehicle, commands and current checked too)."""
    try:
        spec = OpenLoopScenarioSpec.model_validate(raw)
    except ValidationError as exc:
        raise validation_to_error(exc, source, "", OpenLoopScenarioSpec) from None
    vehicle = _vehicle(spec.open_loop, base, source)
    _check_commands(spec.open_loop, vehicle, source)
    current = _current(spec.open_loop.current, source)
    n = round(spec.open_loop.t_final / spec.open_loop.dt)
    if n < 1:
        raise ScenarioError(f"t_final = {spec.open_loop.t_final} s is shorter than one step of dt = {spec.open_loop.dt} s",
                            source=source, key="open_loop.t_final")  # fmt: skip
    return LoadedOpenLoop(source, copy.deepcopy(raw), spec, vehicle, current)


def _legacy_checks() -> dict[str, dict[str, Any]]:
    """The bundled checks of ``shoal.vehicles/open_loop.toml`` (``shoal open-loop NAME``), by name."""
    text = resources.files("shoal.vehicles").joinpath("open_loop.toml").read_text(encoding="utf-8")
    return dict(tomllib.loads(text)["open_loop"])


def read_open_loop_raw(name_or_path: str) -> tuple[dict[str, Any], str, Path | None] | None:
    """The parsed open-loop scenario ``(raw, source, base folder)`` of a bundled name or a file; None if it is none.

    A file with an ``[open_loop]`` table and no ``[scenario]`` table (the form of ``shoal open-loop``
    files) is named after its stem.
    """
    from shoal.scenarios.loader import parse_toml, read_file_text

    if name_or_path in open_loop_names():
        group, _, name = name_or_path.partition("/")
        text = resources.files(OPEN_LOOP_PACKAGE).joinpath(group, f"{name}.toml").read_text(encoding="utf-8-sig")
        return parse_toml(text, name_or_path), name_or_path, None
    legacy = _legacy_checks()
    if name_or_path in legacy:
        table = copy.deepcopy(legacy[name_or_path])
        info = {"name": name_or_path, "description": str(table.get("description", ""))}
        return {"scenario": info, OPEN_LOOP_KEY: table}, name_or_path, None
    path = Path(name_or_path)
    if not path.is_file():
        return None
    raw = parse_toml(read_file_text(path), str(path))
    if not is_open_loop(raw):
        return None
    if "scenario" not in raw and isinstance(raw[OPEN_LOOP_KEY], dict):
        raw = {"scenario": {"name": path.stem, "description": str(raw[OPEN_LOOP_KEY].get("description", ""))}, **raw}
    return raw, str(path), path.parent


def load_open_loop_scenario(name_or_path: str, values: dict[str, Any] | None = None) -> LoadedOpenLoop:
    """Load an open-loop scenario: a bundled name, a bundled ``shoal open-loop`` check, or a file.

    ``values`` are dotted overrides (``{"open_loop.dt": 0.01}``, as ``--set``).
    """
    from shoal.scenarios.loader import set_dotted

    found = read_open_loop_raw(name_or_path)
    if found is None:
        names = ", ".join([*open_loop_names(), *sorted(_legacy_checks())])
        raise ScenarioError(f"no open-loop scenario {name_or_path!r}: give a .toml file with an [open_loop] table or one "
                            f"of {names}", source=name_or_path)  # fmt: skip
    raw, source, base = found
    for key, value in (values or {}).items():
        set_dotted(raw, key, value, source=source, where=key)
    return load_open_loop_raw(raw, source, base)


def open_loop_check(loaded: LoadedOpenLoop) -> tuple[bool, str]:
    """A short run (2 s) of the scenario: ``(finite, message)`` for ``shoal check``."""
    import numpy as np

    try:
        res = loaded.run(t_final=min(2.0, loaded.section.t_final))
    except ShoalError as exc:
        return False, str(exc)
    ok = bool(np.all(np.isfinite(res.eta)) and np.all(np.isfinite(res.nu)))
    return ok, f"{res.t.size} samples, ends at z = {res.eta[-1, 2]:.3g} m"
