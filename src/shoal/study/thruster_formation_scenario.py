"""The ``[thruster_formation]`` scenario form: a 3-D formation of thruster vehicles, read, checked, run and written.

A file (or the bundled ``bluerov-formation-thruster-fault``) with one ``[thruster_formation]`` table::

    [thruster_formation]
    name = "bluerov-formation-thruster-fault"
    vehicle = "bluerov2_heavy"            # a bundled thruster vehicle, or vehicle_file = "mine.toml" (+ vehicle)
    offsets = [[2, 0, 0], [0, 2, 1], ...] # m from the leader (x north, y east, z down): one per agent
    initial_error = [[0.5, -0.5, 0.3], ...] # m, the start away from the formation (default 0)
    edges = [[1, 2], [2, 3], ...]          # undirected, agents numbered from 1
    pinned = [1]                           # the agents that hear the virtual leader
    t_final = 60.0
    dt = 0.05
    record_every = 2
    schemes = ["centralized", "decentralized", "semi_states", "semi_desired", "model_dependent"]
    controller_knows_current = true
    engine = "numpy"                       # "numpy" (the reference loop), "numba" (the compiled kernel, refused
                                           # where it cannot run the scenario) or "auto" (numba where it can)
    [thruster_formation.leader]            # p(t) = start + velocity t + amplitude sin(2 pi t / period)
    [thruster_formation.current]           # speed (m/s), direction_deg (the way it flows, from north)
    [thruster_formation.fault]             # agent (from 1), thruster (from 0), kind, onset, severity, hard_over
    [thruster_formation.diagnosis]         # isolation = "fdi" | "delay", delay, threshold, hold
    [thruster_formation.gains]             # lambda1, lambda2, rho (a number or 6), epsilon, xi1, xi2, smoothing,
                                           # alpha1, alpha2, k_a, k_b, k_c

    [network]                              # optional, beside [thruster_formation]: the keys of every scenario's
                                           # [network] (docs/network.md); default ideal

Every case is run with and without reallocation (``cases = ["reallocation", "no_reallocation"]``).
A bad key or value is refused with a :class:`~shoal.errors.ScenarioError` naming it (``shoal run`` exits 2).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from shoal.control.dsc6 import SCHEMES6
from shoal.errors import ModelError, ScenarioError, SimulationError
from shoal.faults.thrusters import ThrusterFault
from shoal.graphs.graph import from_edges
from shoal.network.params import NetworkParams
from shoal.scenarios.network_section import NetworkSection, network_params
from shoal.scenarios.rl_section import validated_section
from shoal.scenarios.thruster_names import BUNDLED_THRUSTER_FORMATIONS
from shoal.scenarios.validation import validation_to_error
from shoal.study.thruster_formation import (
    FormationRun,
    Leader3D,
    ThrusterFormation,
    default_gains,
    simulate_formation,
)
from shoal.study.thruster_formation_compiled import ENGINES, compiled_unsupported, simulate_formation_compiled
from shoal.vehicles.thrusters import get_thruster_vehicle, thruster_vehicles_from_file

__all__ = [
    "CASES",
    "ThrusterFormationScenario",
    "bundled_thruster_formation",
    "load_thruster_formation",
    "thruster_formation_source",
]

TABLE = "thruster_formation"
#: The two cases of every scheme: with the fault-tolerant reallocation and without it.
CASES = ("reallocation", "no_reallocation")
_BUNDLED = BUNDLED_THRUSTER_FORMATIONS
_KEYS = {
    "name", "vehicle", "vehicle_file", "offsets", "initial_error", "edges", "pinned", "t_final", "dt", "record_every",
    "schemes", "cases", "controller_knows_current", "leader", "current", "fault", "diagnosis", "gains", "window",
    "allocation_weights", "engine",
}  # fmt: skip
_SUB = {
    "leader": {"start", "velocity", "amplitude", "period", "heading_deg"},
    "current": {"speed", "direction_deg"},
    "fault": {"agent", "thruster", "kind", "onset", "severity", "hard_over"},
    "diagnosis": {"isolation", "delay", "threshold", "hold"},
    "gains": {"lambda1", "lambda2", "rho", "epsilon", "xi1", "xi2", "smoothing", "alpha1", "alpha2", "k_a", "k_b", "k_c"},
}


@dataclass(frozen=True)
class ThrusterFormationScenario:
    """A loaded ``[thruster_formation]`` scenario: its name, source, the formation and what to run."""

    name: str
    source: str
    spec: ThrusterFormation
    schemes: tuple[str, ...]
    cases: tuple[str, ...]
    record_every: int
    window: float
    raw: Mapping[str, Any]
    engine: str = "numpy"

    @property
    def resolved_engine(self) -> str:
        """The engine the runs take: ``engine``, with ``"auto"`` resolved (numba where the kernel runs the scenario)."""
        if self.engine != "auto":
            return self.engine
        return "numpy" if compiled_unsupported(self.spec) is not None else "numba"

    def run(self, progress: Callable[[str], None] | None = None) -> list[tuple[str, FormationRun]]:
        """Every scheme in every case: ``(case, run)`` pairs in order."""
        out = []
        engine = self.resolved_engine
        simulate = simulate_formation if engine == "numpy" else simulate_formation_compiled
        for scheme in self.schemes:
            for case in self.cases:
                if progress is not None:
                    progress(f"{scheme} · {case}")
                try:
                    run = simulate(self.spec, scheme, case == "reallocation", self.record_every)
                except SimulationError as exc:
                    raise SimulationError(f"{self.source}: {scheme} · {case}: {exc}") from None
                out.append((case, run))
        return out


def _fail(key: str, why: str, source: str) -> ScenarioError:
    return ScenarioError(f"{source}: {TABLE}.{key}: {why}")


class _R:
    """Reads keys of one table, each failure one line naming the key."""

    def __init__(self, table: Mapping[str, Any], prefix: str, source: str) -> None:
        self.t, self.p, self.src = table, prefix, source

    def fail(self, key: str, why: str) -> ScenarioError:
        return _fail(self.p + key, why, self.src)

    def number(self, key: str, default: float | None = None, *, positive: bool = False, nonneg: bool = False) -> float:
        if key not in self.t:
            if default is None:
                raise self.fail(key, "is missing")
            return default
        v = self.t[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(key, f"must be a number, got {v!r}")
        if positive and not v > 0:
            raise self.fail(key, f"must be positive, got {v!r}")
        if nonneg and v < 0:
            raise self.fail(key, f"must be zero or positive, got {v!r}")
        return float(v)

    def array(self, key: str, shape: tuple[int, ...], default: Any = None) -> np.ndarray:
        v = self.t.get(key, default)
        if v is None:
            raise self.fail(key, "is missing")
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(key, f"must be numbers of shape {shape}, got {v!r}") from None
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise self.fail(key, f"must be finite numbers of shape {shape}, got shape {a.shape}")
        return a

    def check_keys(self, allowed: set[str]) -> None:
        unknown = sorted(set(self.t) - allowed)
        if unknown:
            raise self.fail(unknown[0], f"unknown key; the keys are {', '.join(sorted(allowed))}")


def _sub(rd: _R, key: str) -> _R:
    t = rd.t.get(key, {})
    if not isinstance(t, Mapping):
        raise rd.fail(key, "must be a table")
    sub = _R(t, f"{key}.", rd.src)
    sub.check_keys(_SUB[key])
    return sub


def _vehicle(rd: _R, base: Path | None) -> Any:
    try:
        if "vehicle_file" in rd.t:
            path = Path(str(rd.t["vehicle_file"]))
            path = path if path.is_absolute() or base is None else base / path
            vehicles = thruster_vehicles_from_file(path)
            want = str(rd.t.get("vehicle", next(iter(vehicles))))
            if want not in vehicles:
                raise rd.fail("vehicle", f"{want!r} is not in vehicle_file ({', '.join(vehicles)})")
            return vehicles[want]
        return get_thruster_vehicle(str(rd.t.get("vehicle", "bluerov2_heavy")))
    except ModelError as exc:
        raise rd.fail("vehicle", str(exc)) from None


def _graph(rd: _R, n: int) -> Any:
    edges, pinned = rd.t.get("edges", [[i, i + 1] for i in range(1, n)]), rd.t.get("pinned", [1])
    ok = isinstance(edges, list) and all(isinstance(e, list) and len(e) == 2 and all(isinstance(x, int) and 1 <= x <= n
                                         for x in e) for e in edges)  # fmt: skip
    if not ok:
        raise rd.fail("edges", f"must be a list of [i, j] pairs of agents 1..{n}, got {edges!r}")
    if not isinstance(pinned, list) or not pinned or not all(isinstance(x, int) and 1 <= x <= n for x in pinned):
        raise rd.fail("pinned", f"must be a non-empty list of agents 1..{n} that hear the leader, got {pinned!r}")
    try:
        return from_edges(n, [(int(a), int(b)) for a, b in edges], [int(x) for x in pinned], name="scenario")
    except ValueError as exc:
        raise rd.fail("edges", str(exc)) from None


def _fault(rd: _R, n: int, m: int) -> tuple[tuple[int, ThrusterFault], ...]:
    if "fault" not in rd.t:
        return ()
    f = _sub(rd, "fault")
    agent, thr = int(f.number("agent")), int(f.number("thruster"))
    if not (1 <= agent <= n and float(f.t["agent"]) == agent):
        raise f.fail("agent", f"must be an agent 1..{n}, got {f.t['agent']!r}")
    if not (0 <= thr < m and float(f.t["thruster"]) == thr):
        raise f.fail("thruster", f"must be a thruster 0..{m - 1}, got {f.t['thruster']!r}")
    kind = f.t.get("kind", "float")
    if kind not in ("loe", "float", "lock", "hard_over"):
        raise f.fail("kind", f"must be loe, float, lock or hard_over, got {kind!r}")
    hard = f.t.get("hard_over", "max")
    if hard not in ("max", "min"):
        raise f.fail("hard_over", f"must be 'max' or 'min', got {hard!r}")
    sev = f.number("severity", 0.0)
    if kind == "loe" and not 0.0 <= sev < 1.0:
        raise f.fail("severity", f"must be in [0, 1) for a loss of effectiveness, got {sev!r} (1 is kind = 'float')")
    return ((agent - 1, ThrusterFault(thr, kind, f.number("onset", nonneg=True), sev, hard)),)


def _gains(rd: _R) -> tuple[Any, dict[str, float]]:
    g = _sub(rd, "gains")

    def six(key: str, default: float) -> np.ndarray:
        v = g.t.get(key, default)
        a = np.full(6, float(v)) if isinstance(v, int | float) and not isinstance(v, bool) else g.array(key, (6,))
        if np.any(a < 0) or (key != "rho" and np.any(a <= 0)):
            raise g.fail(key, f"must be positive (a number or one per DOF), got {v!r}")
        return a

    gains = default_gains(six("lambda1", 1.0), six("lambda2", 2.0), g.number("epsilon", 1.0, positive=True), six("rho", 0.0))
    defaults = (("xi1", 1.0), ("xi2", 0.5), ("smoothing", 0.1), ("alpha1", 1.0), ("alpha2", 1.0), ("k_b", 1.0))
    cons: dict[str, Any] = {k: g.number(k, d, positive=True) for k, d in defaults}
    cons["k_a"], cons["k_c"] = six("k_a", 20.0), six("k_c", 20.0)
    return gains, cons


def _names(rd: _R, key: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    v = rd.t.get(key, list(allowed))
    if not isinstance(v, list) or not v or any(x not in allowed for x in v) or len(set(v)) != len(v):
        raise rd.fail(key, f"must be a list of distinct names among {', '.join(allowed)}, got {v!r}")
    return tuple(v)


def _spec(rd: _R, base: Path | None) -> ThrusterFormation:
    vehicle = _vehicle(rd, base)
    offsets = np.asarray(rd.t.get("offsets", None) if "offsets" in rd.t else [], dtype=object)
    if "offsets" not in rd.t or not isinstance(rd.t["offsets"], list) or not rd.t["offsets"]:
        raise rd.fail("offsets", "is missing: give one [x, y, z] offset (m) from the leader per agent")
    n = len(rd.t["offsets"])
    offsets = rd.array("offsets", (n, 3))
    err = rd.array("initial_error", (n, 3), np.zeros((n, 3)).tolist())
    lead = _sub(rd, "leader")
    leader = Leader3D(lead.array("start", (3,), [0.0, 0.0, 5.0]), lead.array("velocity", (3,), [0.3, 0.0, 0.0]),
                      lead.array("amplitude", (3,), [0.0, 0.0, 0.0]), lead.array("period", (3,), [0.0, 0.0, 0.0]),
                      math.radians(lead.number("heading_deg", 0.0)))  # fmt: skip
    if np.any(leader.period < 0):
        raise lead.fail("period", f"must be zero (no oscillation) or positive per axis, got {leader.period.tolist()}")
    init = np.zeros((n, 6))
    p0, _, _ = leader.sample(0.0)
    init[:, 0:3] = p0[0:3] + offsets + err
    init[:, 5] = leader.heading
    cur = _sub(rd, "current")
    diag = _sub(rd, "diagnosis")
    iso = diag.t.get("isolation", "fdi")
    if iso not in ("fdi", "delay"):
        raise diag.fail("isolation", f"must be 'fdi' (the computed diagnosis) or 'delay', got {iso!r}")
    gains, cons = _gains(rd)
    knows = rd.t.get("controller_knows_current", True)
    if not isinstance(knows, bool):
        raise rd.fail("controller_knows_current", f"must be true or false, got {knows!r}")
    weights = rd.array("allocation_weights", (6,), [1.0, 1.0, 1.0, 100.0, 100.0, 100.0])
    if np.any(weights <= 0):
        raise rd.fail("allocation_weights", f"must be six positive weights (surge .. yaw), got {weights.tolist()}")
    return ThrusterFormation(
        vehicle, _graph(rd, n), offsets, init, leader, gains, rd.number("t_final", 60.0, positive=True),
        rd.number("dt", 0.05, positive=True), (cur.number("speed", 0.0, nonneg=True),
        math.radians(cur.number("direction_deg", 0.0))), _fault(rd, n, vehicle.n_thrusters), str(iso),
        diag.number("delay", 0.5, nonneg=True), cons, diag.number("threshold", 0.3, positive=True),
        diag.number("hold", 0.2, nonneg=True), knows, tuple(float(w) for w in weights),
    )  # fmt: skip


def _network(table: Any, n_agents: int, source: str) -> NetworkParams:
    """The ``[network]`` section (the keys of every scenario's, :mod:`shoal.scenarios.network_section`), checked against
    the fleet; a bad key or value is refused naming it."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: network: must be a table")
    try:
        section = NetworkSection.model_validate(dict(table))
    except ValidationError as exc:
        raise validation_to_error(exc, source, "network", NetworkSection) from None
    return network_params(section, n_agents, source=source)


def load_thruster_formation(raw: Mapping[str, Any], source: str, base: Path | None = None) -> ThrusterFormationScenario:
    """Check and build a scenario from its parsed TOML (``raw[TABLE]``); ``base``: the folder of relative files."""
    table = raw.get(TABLE)
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: no [{TABLE}] table")
    extra = sorted(set(raw) - {TABLE, "network", "rl"})
    if extra:
        raise ScenarioError(
            f"{source}: {extra[0]}: unknown table beside [{TABLE}]; a thruster-formation file has only it, [network] and [rl]"
        )
    _check_rl(raw.get("rl"), source)
    rd = _R(table, "", source)
    rd.check_keys(_KEYS)
    spec = _spec(rd, base)
    if "network" in raw:
        spec = dataclasses.replace(spec, network=_network(raw["network"], spec.n_agents, source))
    if not spec.dt <= spec.t_final:
        raise rd.fail("dt", f"must not exceed t_final ({spec.t_final:g} s), got {spec.dt:g}")
    every = rd.number("record_every", 1.0, positive=True)
    if every != int(every):
        raise rd.fail("record_every", f"must be a whole number of steps, got {every!r}")
    name = str(table.get("name", Path(source).stem))
    window = rd.number("window", min(10.0, spec.t_final), positive=True)
    engine = _engine(rd, spec)
    return ThrusterFormationScenario(name, source, spec, _names(rd, "schemes", SCHEMES6), _names(rd, "cases", CASES),
                                     int(every), window, raw, engine)  # fmt: skip


def _check_rl(table: Any, source: str) -> None:
    """The ``[rl]`` table (the learning task, docs/rl.md) validated as every scenario's is; a bad key is named."""
    if table is None:
        return
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: rl: must be a table")
    validated_section(table, source)


def _engine(rd: _R, spec: ThrusterFormation) -> str:
    """The ``engine`` key: one of :data:`ENGINES`; ``"numba"`` refused (naming why) where the kernel cannot run it."""
    engine = rd.t.get("engine", "numpy")
    if engine not in ENGINES:
        raise rd.fail("engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")
    why = compiled_unsupported(spec) if engine == "numba" else None
    if why is not None:
        raise rd.fail("engine", f"{why} (or 'auto')")
    return str(engine)


def bundled_thruster_formation() -> list[str]:
    """The names of the bundled thruster-formation scenarios."""
    return sorted(_BUNDLED)


def thruster_formation_source(source: str) -> tuple[dict[str, Any], str, Path | None] | None:
    """``(raw, origin, base folder)`` when ``source`` is a bundled thruster-formation name or a file whose top-level
    table is ``[thruster_formation]``; None otherwise (another kind of scenario, or not readable: its loader says)."""
    if source in _BUNDLED:
        text = resources.files("shoal.study").joinpath("data", _BUNDLED[source]).read_text(encoding="utf-8")
        return tomllib.loads(text), source, None
    path = Path(source)
    try:
        text = path.read_text(encoding="utf-8")
        raw = tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    return (raw, str(path), path.parent) if TABLE in raw else None


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Rows (the same keys each) as CSV with a header (numbers in ``repr`` form, 17 significant digits)."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def with_settings(raw: Mapping[str, Any], settings: list[str], source: str) -> dict[str, Any]:
    """``raw`` with ``KEY=VALUE`` settings applied inside ``[thruster_formation]`` (``leader.velocity=[0.2, 0, 0]``;
    the value in TOML syntax, a bare word taken as a string)."""
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in raw.items()}
    table = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in dict(out.get(TABLE, {})).items()}
    for item in settings:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(f"{source}: --set {item!r}: give KEY=VALUE")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        parts = [p.strip() for p in key.removeprefix(f"{TABLE}.").split(".")]
        node = table
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ScenarioError(f"{source}: --set {key}: {p} is not a table")
            node = nxt
        node[parts[-1]] = value
    out[TABLE] = table
    return out


def _fault_of(spec: ThrusterFormation) -> tuple[int, int, float] | None:
    if not spec.faults:
        return None
    agent, f = spec.faults[0]
    return agent, f.thruster, f.onset


def timeseries_rows(case: str, run: FormationRun) -> list[dict[str, Any]]:
    """One row per sample and agent: pose, velocity, desired position, leader position, thrust commands and thrusts."""
    rows = []
    names = ("x", "y", "z", "phi", "theta", "psi")
    vel = ("u", "v", "w", "p", "q", "r")
    m = run.command.shape[2]
    for k, t in enumerate(run.t):
        for i in range(run.eta.shape[1]):
            row: dict[str, Any] = {"case": case, "scheme": run.scheme, "t": float(t), "agent": i + 1}
            row.update({n: float(run.eta[k, i, j]) for j, n in enumerate(names)})
            row.update({n: float(run.nu[k, i, j]) for j, n in enumerate(vel)})
            row.update({f"{n}_d": float(run.z1d[k, i, j]) for j, n in enumerate(names[:3])})
            row.update({f"{n}_leader": float(run.leader[k, j]) for j, n in enumerate(names[:3])})
            row.update({f"thrust_{j}_cmd": float(run.command[k, i, j]) for j in range(m)})
            row.update({f"thrust_{j}": float(run.thrust[k, i, j]) for j in range(m)})
            rows.append(row)
    return rows


def summary_rows(scenario: ThrusterFormationScenario, runs: list[tuple[str, FormationRun]]) -> list[dict[str, Any]]:
    """Per scheme and case: the fleet's final and end-window RMS formation error, the faulty agent's, the
    isolation time and the largest saturation fraction."""
    fault = _fault_of(scenario.spec)
    out = []
    for case, run in runs:
        err = run.formation_error()
        last = run.t >= run.t[-1] - scenario.window
        faulty = fault[0] if fault is not None else 0
        iso = [at for a, at, _ in run.isolations if a == faulty]
        out.append({
            "scheme": run.scheme, "case": case, "formation_error_final": float(err[-1].mean()),
            "formation_error_rms_end": float(np.sqrt(np.mean(err[last] ** 2))),
            "faulty_agent_error_final": float(err[-1, faulty]),
            "isolated_at": float(iso[0]) if iso else float("nan"),
            "max_saturation_fraction": float(run.saturation_fraction().max()),
        })  # fmt: skip
    return out


def write_results(
    scenario: ThrusterFormationScenario, runs: list[tuple[str, FormationRun]], out_dir: Path, figures: bool = True
) -> list[str]:
    """Write ``scenario.toml``, ``timeseries.csv``, ``metrics.csv``, ``summary.csv`` and (``figures``) the figures
    of :mod:`shoal.plots.formation3d` per scheme into ``out_dir``; returns the names written."""
    import tomli_w

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scenario.toml").write_text(tomli_w.dumps(dict(scenario.raw)), encoding="utf-8")
    write_csv(out_dir / "timeseries.csv", [r for case, run in runs for r in timeseries_rows(case, run)])
    write_csv(out_dir / "metrics.csv", [r for case, run in runs for r in run.metric_rows(case, scenario.window)])
    write_csv(out_dir / "summary.csv", summary_rows(scenario, runs))
    names = ["scenario.toml", "timeseries.csv", "metrics.csv", "summary.csv"]
    if figures:
        from shoal.plots.formation3d import FormationTrace, formation3d_figures

        fault = _fault_of(scenario.spec)
        groups: dict[str, list[FormationTrace]] = {}
        for case, run in runs:
            iso = [at for a, at, _ in run.isolations if fault is not None and a == fault[0]]
            groups.setdefault(run.scheme, []).append(FormationTrace(
                f"{run.scheme}, {case.replace('_', ' ')}", run.t, run.eta, run.leader, run.command, run.lower,
                run.upper, run.saturation_fraction(), fault, iso[0] if iso and case == "reallocation" else None))  # fmt: skip
        paths = formation3d_figures(out_dir / "figures", groups)
        names += [f"figures/{p.name}" for p in paths]
    return names
