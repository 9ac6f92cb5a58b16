"""Path-following scenarios: a ``[path_following]`` section (a fleet of REMUS 100 on a waypoint path).

A path-following scenario is a TOML file with ``[scenario]``, ``[path_following]`` and, optionally,
the ``[graph]`` and ``[network]`` sections of the formation scenarios (docs/scenarios.md,
docs/network.md). It is run by ``shoal path-follow`` (docs/cooperative-path-following.md)::

    [path_following]
    vehicles = ["remus100", "remus100", "remus100"]  # vehicles6.toml names, one per vehicle
    offsets = [[0, -10, 0], [0, 0, 0], [0, 10, 0]]   # m: each vehicle's path = the path + its offset
    initial_progress = [0, -10, 10]   # m along the path at t = 0 (default 0)
    scheme = "semi_state"    # centralized | decentralized | semi_state | semi_desired
    speed = 1.5              # m/s: the virtual leader's nominal progress rate
    t_final = 600.0          # s
    dt = 0.05                # s: control and integration step (Fossen's Euler scheme)
    record_every = 20        # keep one sample in N
    current = [0.3, 90.0]    # m/s, direction (deg from north): constant, horizontal
    metrics_from = 250.0     # s: the errors' metrics are taken from here on (after the dive)
    engine = "auto"          # "numba" (the compiled fleet step; what "auto" takes) | "numpy" (the reference)

    [path_following.path]    # the guidance (shoal.models.guidance.LosGains)
    waypoints = [[0, 0, 15], [300, 0, 15], [300, 50, 15]]
    lookahead = 20.0
    adaptive = true
    adaptation_gain = 0.002
    vertical = "depth"       # | "los"

    [path_following.coordination]   # shoal.formation.path_coordination.CoordinationGains
    [path_following.autopilot.heading]   # HeadingGains; .depth: DepthGains; .speed: SpeedGains
    [path_following.fdi]     # shoal.faults.remus_faults.FdiSpec
    [path_following.ftc]
    on_fault = "drop_out"    # | "none"
    close_gap = true
    abort_speed = 0.5

    [[path_following.faults]]
    vehicle = 3              # 1-based
    actuator = "rudder"      # | "stern_plane" | "propeller"
    kind = "stuck"           # fins: stuck | hard_over; propeller: loe
    onset = 300.0
    angle_deg = 5.0          # optional: stuck at this angle (default: the angle at the onset)

    [path_following.sensing6]  # optional: every vehicle navigates on its own sensors (docs/navigation-6dof.md)
    depth = { sigma_m = 0.05 } # the groups of a sensors file's [sensing6]: depth, ahrs, dvl, position, range
    fdi = { warmup_s = 5.0 }   # optional: the sensor FDI (SensorFdiParams fields)
    # path_following.sensing_seed = 0          the sensors' draws (keyed by vehicle as well)
    # path_following.sensing_current = "known" the filters' model in the current (| "unknown": still water)

    [[path_following.sensor_faults]]   # optional, with sensing6: a sensors file's [[sensor_faults]]
    agent = 2                # 1-based vehicle
    sensor = "depth"
    kind = "bias"
    onset = 200.0
    magnitude = 0.5

Every bad value is a :class:`ScenarioError` naming the dotted key (``path_following.path.lookahead``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from shoal.errors import ModelError, ScenarioError
from shoal.faults.remus_faults import FdiSpec, RemusFault
from shoal.formation.path_coordination import PATH_SCHEMES, CoordinationGains
from shoal.graphs.graph import CommGraph
from shoal.models.guidance import LosGains, check_path
from shoal.network.params import NetworkParams
from shoal.scenarios.loader import parse_toml, read_file_text
from shoal.scenarios.network_section import NetworkSection, network_params
from shoal.scenarios.path_names import BUNDLED_PACKAGE, SECTION, path_scenario_names
from shoal.scenarios.rl_section import RlSection
from shoal.scenarios.schema import GraphSpec, ScenarioInfo
from shoal.scenarios.validation import did_you_mean, validation_to_error
from shoal.sensing.navigation6 import Navigation6, navigation6_from_tables
from shoal.vehicles.catalog import get_vehicle
from shoal.vehicles.model import VehicleModel
from shoal.vehicles.remus_autopilot import AutopilotGains, DepthGains, HeadingGains, SpeedGains
from shoal.vehicles.six_dof import SixDofVehicle, get_six_dof_vehicle

__all__ = [
    "PathFollowingScenario",
    "RelaySpec",
    "SurfaceLeader",
    "is_path_following",
    "load_path_scenario",
    "path_scenario_names",
]

T = TypeVar("T")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class PathKeys(_Strict):
    """``[path_following.path]``: the waypoints and the guidance's gains."""

    waypoints: list[list[float]]
    lookahead: float = 20.0
    lookahead_vertical: float = 20.0
    adaptive: bool = False
    adaptation_gain: float = 0.001
    adaptation_gain_vertical: float = 0.0005
    acceptance_radius: float = 10.0
    vertical: Literal["depth", "los"] = "depth"


class FtcKeys(_Strict):
    """``[path_following.ftc]``: what the fleet does once a vehicle's fault is isolated."""

    on_fault: Literal["drop_out", "none"] = "drop_out"
    close_gap: bool = True
    abort_speed: float = Field(0.5, ge=0)
    propeller: Literal["drop_out", "slow_down"] = "drop_out"
    speed_margin: float = Field(0.9, gt=0, le=1)


class FaultKeys(_Strict):
    """``[[path_following.faults]]``: one actuator fault."""

    vehicle: int = Field(ge=1)
    actuator: str
    kind: str
    onset: float = Field(ge=0)
    angle_deg: float | None = None
    severity: float = 0.5


class SurfaceKeys(_Strict):
    """``[path_following.surface]``: a 3-DOF surface vehicle, the fleet's leader (docs/cooperative-path-following.md)."""

    vehicle: str
    offset: list[float] = Field(default_factory=lambda: [0.0, 0.0], min_length=2, max_length=2)
    initial_progress: float = 0.0
    lookahead: float = 10.0
    heading_wn: float = 0.5
    heading_zeta: float = 1.0
    speed_gain: float = 0.5
    max_force: float = 100.0
    max_moment: float = 50.0


class RelayKeys(_Strict):
    """``[path_following.relay]``: the surface vehicle relays the REMUS' messages over two acoustic hops."""

    edges: list[list[int]] | None = None
    delay: float = Field(0.5, ge=0)
    loss: float | None = Field(None, ge=0, lt=1)


class PathFollowingKeys(_Strict):
    """``[path_following]``."""

    vehicles: list[str] = Field(min_length=1)
    offsets: list[list[float]] | None = None
    initial_progress: list[float] | None = None
    scheme: str = "semi_state"
    speed: float = Field(1.5, gt=0)
    t_final: float = Field(600.0, gt=0)
    dt: float = Field(0.05, gt=0, le=0.2)
    record_every: int = Field(20, ge=1)
    current: list[float] = Field(default_factory=lambda: [0.0, 0.0], min_length=2, max_length=2)
    metrics_from: float = Field(0.0, ge=0)
    path: PathKeys
    coordination: dict[str, float] = Field(default_factory=dict)
    autopilot: dict[str, dict[str, Any]] = Field(default_factory=dict)
    fdi: dict[str, Any] = Field(default_factory=dict)
    ftc: FtcKeys = Field(default_factory=FtcKeys)
    faults: list[FaultKeys] = Field(default_factory=list)
    surface: SurfaceKeys | None = None
    relay: RelayKeys | None = None
    sensing6: dict[str, Any] | None = None
    sensor_faults: list[dict[str, Any]] = Field(default_factory=list)
    sensing_seed: int = Field(0, ge=0)
    sensing_current: Literal["known", "unknown"] = "known"
    engine: Literal["auto", "numpy", "numba"] = "auto"


class PathScenarioKeys(_Strict):
    """A whole path-following scenario file."""

    scenario: ScenarioInfo
    path_following: PathFollowingKeys
    graph: GraphSpec | None = None
    network: NetworkSection = Field(default_factory=NetworkSection)
    rl: RlSection | None = None  # the learning task (docs/rl.md), read by shoal.rl


@dataclass(frozen=True)
class SurfaceLeader:
    """The 3-DOF surface vehicle of a mixed fleet: it follows the path's horizontal track and leads the REMUS.

    Attributes
    ----------
    vehicle
        The 3-DOF catalog model (``vehicles.toml``), at depth 0.
    offset
        Its copy of the path's horizontal track: the waypoints' ``(x, y)`` plus this (m).
    initial_progress
        Its progress along the track at ``t = 0`` (m, in the REMUS path variable's units).
    guidance
        Its LOS (or ALOS, as the REMUS') gains: the path's, with its own look-ahead.
    heading_wn, heading_zeta
        The heading loop's natural frequency (rad/s) and damping ratio.
    speed_gain
        The surge loop's bandwidth (1/s).
    max_force, max_moment
        Surge force (N) and yaw moment (N m) limits; it has no sway force.
    """

    vehicle: VehicleModel
    offset: tuple[float, float]
    initial_progress: float
    guidance: LosGains
    heading_wn: float
    heading_zeta: float
    speed_gain: float
    max_force: float
    max_moment: float


@dataclass(frozen=True)
class RelaySpec:
    """The relay of a mixed fleet: ``edges`` (0-based pairs, both directions) heard only through the surface vehicle.

    Each relayed message takes two hops of the ``[network]``'s acoustic channel (REMUS to the
    relay, the relay to the REMUS), each with its own range-dependent delay and loss; ``delay``
    (s) is added at the relay (store and forward) and ``loss``, when given, replaces the
    network's loss probability on each hop.
    """

    edges: tuple[tuple[int, int], ...]
    delay: float
    loss: float | None


@dataclass(frozen=True)
class PathFollowingScenario:
    """A validated path-following scenario, ready to run (:func:`shoal.study.path_following.run_path_following`)."""

    name: str
    description: str
    source: str
    vehicles: tuple[SixDofVehicle, ...]
    waypoints: np.ndarray
    offsets: np.ndarray
    initial_progress: np.ndarray
    scheme: str
    speed: float
    t_final: float
    dt: float
    record_every: int
    current: tuple[float, float]
    metrics_from: float
    guidance: LosGains
    vertical: str
    coordination: CoordinationGains
    autopilot: AutopilotGains
    fdi: FdiSpec
    ftc: FtcKeys
    faults: tuple[RemusFault, ...]
    graph: CommGraph
    network: NetworkParams
    raw: dict[str, Any]
    surface: SurfaceLeader | None = None
    relay: RelaySpec | None = None
    navigation: Navigation6 | None = None
    sensing_current: str = "known"
    #: the step's engine: ``"numpy"`` (the reference loop), ``"numba"`` (the compiled fleet calls,
    #: :mod:`shoal.sim.engines.remus_control`, ``remus_network``, ``remus_plant``) or ``"auto"`` (numba)
    engine: str = "auto"

    @property
    def resolved_engine(self) -> str:
        """The plant's engine: ``engine`` with ``"auto"`` resolved (``"numba"``: the kernel runs every path scenario)."""
        return "numpy" if self.engine == "numpy" else "numba"

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return len(self.vehicles)

    def with_changes(self, **changes: Any) -> PathFollowingScenario:
        """A copy with some fields replaced (tests and studies)."""
        return dataclasses.replace(self, **changes)

    def navigators(self) -> tuple[Navigation6, ...] | None:
        """Each vehicle's own navigation (``None``: the controllers use the true state): the scenario's sensors,
        filter and sensor FDI, the draws keyed by the vehicle's 1-based id, the filter's model its vehicle's, in
        the scenario's current (``sensing_current = "known"``, the default) or in still water (``"unknown"``)."""
        if self.navigation is None:
            return None
        known = self.sensing_current == "known"
        models = [v.with_current(*self.current).params if known else v.params for v in self.vehicles]
        return tuple(dataclasses.replace(self.navigation, agent=i + 1, model=m) for i, m in enumerate(models))


def _rekeyed(prefix: str, source: str, make: Callable[[], T]) -> T:
    """``make()``; a ScenarioError's key becomes ``prefix.<its last part>``, and the file is named."""
    try:
        return make()
    except ScenarioError as exc:
        key = exc.key or ""
        tail = key.rsplit(".", 1)[-1]
        raise ScenarioError(exc.reason, source=source, key=f"{prefix}.{tail}" if tail else prefix) from None


def _dataclass_of(cls: type[T], values: dict[str, Any], key: str, source: str) -> T:
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    for k in values:
        if k not in names:
            raise ScenarioError(
                f"unknown key{did_you_mean(k, names)}; the keys are {', '.join(names)}", source=source, key=f"{key}.{k}"
            )
    try:
        return _rekeyed(key, source, lambda: cls(**values))
    except TypeError as exc:
        raise ScenarioError(f"a value has the wrong type ({exc})", source=source, key=key) from None


def _autopilot(keys: dict[str, dict[str, Any]], source: str) -> AutopilotGains:
    parts: dict[str, Any] = {}
    for name, cls in (("heading", HeadingGains), ("depth", DepthGains), ("speed", SpeedGains)):
        parts[name] = _dataclass_of(cls, dict(keys.get(name, {})), f"{SECTION}.autopilot.{name}", source)
    unknown = sorted(set(keys) - set(parts))
    if unknown:
        raise ScenarioError(
            f"unknown table{did_you_mean(unknown[0], parts)}; the tables are heading, depth, speed",
            source=source,
            key=f"{SECTION}.autopilot.{unknown[0]}",
        )
    return AutopilotGains(**parts)


def _vehicles(names: list[str], source: str) -> tuple[SixDofVehicle, ...]:
    out = []
    for k, name in enumerate(names):
        try:
            v = get_six_dof_vehicle(name)
        except ModelError as exc:
            raise ScenarioError(str(exc), source=source, key=f"{SECTION}.vehicles[{k}]") from None
        if not hasattr(v.params, "act"):
            raise ScenarioError(f"{name!r} is not a fin-and-propeller vehicle", source=source, key=f"{SECTION}.vehicles[{k}]")
        out.append(v)
    return tuple(out)


def _per_vehicle(values: list[Any] | None, n: int, width: int, key: str, source: str) -> np.ndarray:
    if values is None:
        return np.zeros((n, width)) if width else np.zeros(n)
    arr = np.asarray(values, dtype=float)
    want = (n, width) if width else (n,)
    if arr.shape != want:
        what = f"{n} lists of {width} numbers" if width else f"{n} numbers"
        raise ScenarioError(f"must be {what} (one per vehicle), got shape {arr.shape}", source=source, key=key)
    return arr


def _graph(spec: GraphSpec | None, scheme: str, n: int, source: str) -> CommGraph:
    if spec is None:
        if scheme in ("semi_state", "semi_desired"):
            raise ScenarioError(
                f"scheme {scheme!r} exchanges over a graph: add a [graph] section (edges and pinned, or a generator)",
                source=source,
                key="graph",
            )
        return CommGraph(np.zeros((n, n)), np.ones(n), "none")
    from shoal.scenarios.build import build_graph

    return build_graph(spec, n, source)


def _faults(keys: list[FaultKeys], n: int, source: str) -> tuple[RemusFault, ...]:
    out = []
    for k, f in enumerate(keys):
        where = f"{SECTION}.faults[{k}]"
        if f.vehicle > n:
            raise ScenarioError(
                f"vehicle {f.vehicle} does not exist (vehicles are 1..{n})", source=source, key=f"{where}.vehicle"
            )
        out.append(
            _rekeyed(where, source, partial(RemusFault, f.vehicle - 1, f.actuator, f.kind, f.onset, f.angle_deg, f.severity))
        )
    return tuple(out)


def _surface(
    keys: SurfaceKeys | None, pf: PathFollowingKeys, wp: np.ndarray, guidance: LosGains, source: str
) -> SurfaceLeader | None:
    if keys is None:
        return None
    where = f"{SECTION}.surface"
    if pf.scheme == "decentralized":
        raise ScenarioError(
            "a surface leader broadcasts its progress over the network: use centralized, semi_state or semi_desired",
            source=source,
            key=f"{SECTION}.scheme",
        )
    try:
        model = get_vehicle(keys.vehicle)
    except ModelError as exc:
        raise ScenarioError(str(exc), source=source, key=f"{where}.vehicle") from None
    for name in ("lookahead", "heading_wn", "heading_zeta", "speed_gain", "max_force", "max_moment"):
        v = getattr(keys, name)
        if not v > 0:
            raise ScenarioError(f"must be positive, got {v!r}", source=source, key=f"{where}.{name}")
    horizontal = np.linalg.norm(np.diff(wp[:, :2], axis=0), axis=1)
    if np.any(horizontal < 1e-6):
        k = int(np.argmax(horizontal < 1e-6))
        raise ScenarioError(
            f"leg {k + 1} of the path is vertical: a surface vehicle cannot follow it", source=source, key=f"{where}.vehicle"
        )
    return SurfaceLeader(
        vehicle=model,
        offset=(float(keys.offset[0]), float(keys.offset[1])),
        initial_progress=float(keys.initial_progress),
        guidance=dataclasses.replace(guidance, lookahead=keys.lookahead),
        heading_wn=keys.heading_wn,
        heading_zeta=keys.heading_zeta,
        speed_gain=keys.speed_gain,
        max_force=keys.max_force,
        max_moment=keys.max_moment,
    )


def _relay(keys: RelayKeys | None, pf: PathFollowingKeys, graph: CommGraph, n: int, source: str) -> RelaySpec | None:
    if keys is None:
        return None
    where = f"{SECTION}.relay"
    if pf.surface is None:
        raise ScenarioError("the relay is the surface vehicle: add a [path_following.surface] table", source=source, key=where)
    if keys.edges is None:
        full = np.ones((n, n)) - np.eye(n)
        a = np.triu(full if pf.scheme == "centralized" else graph.adjacency + graph.adjacency.T)
        pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(a), strict=True)]
    else:
        pairs = []
        for k, e in enumerate(keys.edges):
            if len(e) != 2 or e[0] == e[1] or not all(1 <= x <= n for x in e):
                raise ScenarioError(
                    f"must be a pair of two different vehicles in 1..{n}, got {e!r}", source=source, key=f"{where}.edges[{k}]"
                )
            pairs.append((e[0] - 1, e[1] - 1))
    return RelaySpec(edges=tuple(pairs), delay=keys.delay, loss=keys.loss)


def _navigation(pf: PathFollowingKeys, n: int, source: str) -> Navigation6 | None:
    """The fleet's sensors, filter and sensor FDI (``[path_following.sensing6]``), or ``None`` without that table."""
    if pf.sensing6 is None:
        if pf.sensor_faults:
            raise ScenarioError(
                "sensor faults need the vehicles' sensors: add a [path_following.sensing6] table (docs/navigation-6dof.md)",
                source=source,
                key=f"{SECTION}.sensor_faults",
            )
        return None
    try:
        return navigation6_from_tables(pf.sensing6, pf.sensor_faults, pf.sensing_seed, model=None, n_agents=n)
    except ScenarioError as exc:
        key = exc.key or "sensing6"
        raise ScenarioError(exc.reason, source=source, key=f"{SECTION}.{'sensing_seed' if key == 'seed' else key}") from None


def build_path_scenario(raw: dict[str, Any], source: str) -> PathFollowingScenario:
    """Validate a parsed path-following scenario (a :class:`ScenarioError` naming the key for any bad value)."""
    try:
        keys = PathScenarioKeys.model_validate(raw)
    except ValidationError as exc:
        raise validation_to_error(exc, source, "", PathScenarioKeys) from None
    pf = keys.path_following
    if pf.scheme not in PATH_SCHEMES:
        raise ScenarioError(
            f"unknown scheme {pf.scheme!r}{did_you_mean(pf.scheme, PATH_SCHEMES)}; schemes are {', '.join(PATH_SCHEMES)}",
            source=source,
            key=f"{SECTION}.scheme",
        )
    n = len(pf.vehicles)
    wp = _rekeyed(f"{SECTION}.path", source, lambda: check_path(pf.path.waypoints, key="path.waypoints"))
    g = pf.path
    guidance = _rekeyed(
        f"{SECTION}.path",
        source,
        lambda: LosGains(
            g.lookahead, g.lookahead_vertical, g.adaptive, g.adaptation_gain, g.adaptation_gain_vertical, g.acceptance_radius
        ),
    )
    if not (math.isfinite(pf.current[0]) and pf.current[0] >= 0):
        raise ScenarioError(
            f"the current's speed must be >= 0 m/s, got {pf.current[0]!r}", source=source, key=f"{SECTION}.current"
        )
    n_net = network_params(keys.network, n, source=source)
    graph = _graph(keys.graph, pf.scheme, n, source)
    return PathFollowingScenario(
        name=keys.scenario.name,
        description=keys.scenario.description,
        source=source,
        vehicles=_vehicles(pf.vehicles, source),
        waypoints=wp,
        offsets=_per_vehicle(pf.offsets, n, 3, f"{SECTION}.offsets", source),
        initial_progress=_per_vehicle(pf.initial_progress, n, 0, f"{SECTION}.initial_progress", source),
        scheme=pf.scheme,
        speed=pf.speed,
        t_final=pf.t_final,
        dt=pf.dt,
        record_every=pf.record_every,
        current=(float(pf.current[0]), float(pf.current[1])),
        metrics_from=pf.metrics_from,
        guidance=guidance,
        vertical=g.vertical,
        coordination=_dataclass_of(CoordinationGains, dict(pf.coordination), f"{SECTION}.coordination", source),
        autopilot=_autopilot(pf.autopilot, source),
        fdi=_dataclass_of(FdiSpec, dict(pf.fdi), f"{SECTION}.fdi", source),
        ftc=pf.ftc,
        faults=_faults(pf.faults, n, source),
        graph=graph,
        network=n_net,
        raw=raw,
        surface=_surface(pf.surface, pf, wp, guidance, source),
        relay=_relay(pf.relay, pf, graph, n, source),
        navigation=_navigation(pf, n, source),
        sensing_current=pf.sensing_current,
        engine=pf.engine,
    )


def is_path_following(raw: dict[str, Any]) -> bool:
    """Whether a parsed scenario is a path-following one (it has a ``[path_following]`` section)."""
    return SECTION in raw


def load_path_scenario(source: str | Path) -> PathFollowingScenario:
    """Load a path-following scenario: a ``.toml`` file, or a bundled name (:func:`path_scenario_names`)."""
    text_source = str(source)
    if text_source in path_scenario_names():
        group, name = text_source.split("/")
        text = resources.files(BUNDLED_PACKAGE).joinpath(group, f"{name}.toml").read_text(encoding="utf-8")
        origin = text_source
    else:
        path = Path(text_source)
        from shoal.scenarios.loader import bundled_names

        if not path.is_file() and text_source in bundled_names():
            raise ScenarioError("a formation scenario, not a path-following one; run it with `shoal run`", source=text_source)
        if not path.is_file():
            raise ScenarioError(
                f"no such file; give a .toml path or a bundled path-following scenario ({', '.join(path_scenario_names())})",
                source=text_source,
            )
        text, origin = read_file_text(path, text_source), text_source
    raw = parse_toml(text, origin)
    if not is_path_following(raw):
        raise ScenarioError("not a path-following scenario: it has no [path_following] section", source=origin)
    return build_path_scenario(raw, origin)
