"""The learning task of a scenario: its ``[rl]`` section (or the default task) made concrete for one problem.

A :class:`Task` holds the problem of the scheme that runs, the action's port and scale, the
observation's items, the reward's weights and what is drawn per episode.  Its observation and
reward are vectorised in numpy over ``(envs, agents)``: no loop per agent.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import NDArray

import shoal
from shoal.api import Scenario
from shoal.errors import ScenarioError
from shoal.rl.shared import action_scale, check_draws, choose, in_neighbours, known_observation
from shoal.rl.task6 import Task6, make_task6, thruster_scenario
from shoal.rl.task_path import TaskPath, make_task_path, path_scenario
from shoal.scenarios.path_section import PathFollowingScenario
from shoal.scenarios.rl_section import OBSERVABLE, RlSection, validated_section
from shoal.sim.problem import FleetProblem
from shoal.study.thruster_formation_scenario import ThrusterFormationScenario
from shoal.vehicles.catalog import vehicle_length

FloatArray = NDArray[np.float64]

__all__ = ["AnyTask", "Task", "make_task"]

#: Options of the environments that are not keys of ``[rl]``.
ENV_OPTIONS = ("engine",)
#: A vehicle of no catalog length (an inline one) gets this collision radius (m).
DEFAULT_RADIUS = 0.5


@dataclass(frozen=True)
class FdiLink:
    """One report of the scenario's FDI model (``[fdi] mode = "perfect"``) and the faults it reports.

    ``report`` its index in the controller's FDI model; ``faults`` the indices of the agent's
    loss-of-effectiveness faults with the actuators each reports (0-2); the report is issued
    ``delay`` s after the first onset, with ``scale`` times each fault's severity."""

    report: int
    faults: tuple[tuple[int, tuple[int, ...]], ...]
    delay: float
    scale: float

    def values(self, onset: list[float], severity: list[float]) -> dict[str, Any]:
        """The report's detection time and severity (``values`` paths) for the faults' drawn ``onset`` and ``severity``."""
        sev = [0.0, 0.0, 0.0]
        for j, acts in self.faults:
            for a in acts:
                sev[a] = self.scale * severity[j]
        first = min(onset[j] for j, _ in self.faults)
        path = f"controller.fdi.reports[{self.report}]"
        return {f"{path}.detected_at": first + self.delay, f"{path}.severity": sev}


@dataclass(frozen=True)
class Task:
    """One scenario's learning task.

    Attributes
    ----------
    section
        The validated ``[rl]`` section (the default task where the scenario has none).
    problem
        The problem that runs (its ``t_final`` the end of an episode).
    engine
        The engine the environments ask :func:`shoal.sim.init` for.
    scale
        The force of an action of 1, per DOF (DOF,).
    radius
        Every vehicle's collision radius (N,) (m).
    neighbours
        Every agent's in-neighbours of the scheme's graph (N, K), -1 where it has fewer than K.
    fdi
        The FDI model's reports that follow the faults (``[fdi] mode = "perfect"``): a drawn fault
        onset or severity moves them too (:meth:`FdiLink.values`).
    """

    section: RlSection
    problem: FleetProblem
    engine: str
    scale: FloatArray
    radius: FloatArray
    neighbours: NDArray[np.int64]
    source: str
    fdi: tuple[FdiLink, ...] = ()

    @property
    def n_agents(self) -> int:
        """Agents (vehicles) of the fleet."""
        return int(self.problem.plant.fleet.n_agents)

    @property
    def dof(self) -> int:
        """Degrees of freedom of every vehicle."""
        return int(self.problem.plant.fleet.dof)

    @property
    def dt(self) -> float:
        """The integration step (s)."""
        integ = self.problem.integrator
        return float(integ.dt) if integ is not None else 0.01

    @property
    def steps(self) -> int:
        """Env steps of an episode."""
        n = round((self.problem.t_final - self.problem.t0) / self.dt)
        return max(1, n // self.section.steps_per_action)

    @property
    def port(self) -> str:
        """The input of :func:`shoal.sim.advance` the action drives."""
        return "tau_residual" if self.section.action == "residual" else "tau"

    @property
    def obs_dim(self) -> int:
        """Numbers of one agent's observation."""
        d, k = self.dof, self.neighbours.shape[1]
        sizes = {"state": 2 * d, "estimate": 2 * d, "error": 2 * d, "formation_error": d, "neighbours": k * (d + 1), "time": 1}
        return sum(sizes[item] for item in self.section.observation)

    @property
    def has_sensing(self) -> bool:
        """True when the vehicles navigate on sensors (then the true state is not observable)."""
        ob = self.problem.onboard
        return ob is not None and ob.sensing is not None


#: Any learning task: a fleet's (the step function), a thruster formation's, a path-following fleet's.
AnyTask: TypeAlias = "Task | Task6 | TaskPath"


def _section(scenario: Scenario, options: Mapping[str, Any]) -> RlSection:
    """The ``[rl]`` section of ``scenario`` with ``options`` (its keys) over it, validated."""
    base = scenario.loaded.spec.rl
    data = {} if base is None else base.model_dump(exclude_unset=True)
    data.update(options)
    return validated_section(data, scenario.source)


def _neighbours(problem: FleetProblem) -> NDArray[np.int64]:
    """The in-neighbours of every agent in the controller's graph (N, K), -1 padded (K >= 1)."""
    n = problem.plant.fleet.n_agents
    graph = getattr(problem.controller, "graph", None)
    return in_neighbours(np.zeros((n, n)) if graph is None else graph.adjacency)


def _radius(scenario: Scenario, section: RlSection, n: int) -> FloatArray:
    """Every vehicle's collision radius: ``collision_radius``, else half its catalog length."""
    if section.collision_radius > 0:
        return np.full(n, section.collision_radius)
    names = list(scenario.loaded.spec.fleet.vehicles)
    out = np.empty(n)
    for i in range(n):
        length = vehicle_length(names[i]) if i < len(names) else None
        out[i] = DEFAULT_RADIUS if length is None else 0.5 * length
    return out


def _check(task_section: RlSection, problem: FleetProblem, source: str) -> None:
    """What the section asks of the problem: what it draws exists."""
    rnd = task_section.randomize
    check_draws(rnd, source, faults=bool(getattr(problem.actuator, "faults", ())),
                no_fault="the scenario has no actuator fault to draw; add a [[faults]] entry",
                network=problem.network is not None)  # fmt: skip
    current = None if problem.onboard is None or problem.onboard.current is None else problem.onboard.current.field
    for key in ("current_speed", "current_direction"):
        if getattr(rnd, key) and not hasattr(current, key.split("_")[1]):
            raise ScenarioError("the scenario has no constant [current] to draw", source=source, key=f"rl.randomize.{key}")


def _fdi_links(scenario: Scenario, problem: FleetProblem) -> tuple[FdiLink, ...]:
    """The reports of the FDI model that follow the scenario's faults, as the scenario builds them
    (``[fdi] mode = "perfect"``: one report per agent with loss-of-effectiveness faults, in agent order);
    none where the reports are scripted (``mode = "reports"``) or computed (``source = "estimator"``)."""
    spec = scenario.loaded.spec
    fdi = spec.fdi
    model = getattr(problem.controller, "fdi", None)
    faults = getattr(problem.actuator, "faults", ())
    if fdi.source != "model" or fdi.mode != "perfect" or not hasattr(model, "reports") or len(faults) != len(spec.faults):
        return ()
    by_agent: dict[int, list[tuple[int, tuple[int, ...]]]] = {}
    for j, f in enumerate(spec.faults):
        if f.kind != "loe":
            continue
        acts = tuple(faults[j].actuators) if f.effectiveness is None else ()
        by_agent.setdefault(int(f.agent), []).append((j, acts))
    agents = sorted(by_agent)
    if [r.agent for r in getattr(model, "reports", ())] != agents:  # pragma: no cover - the model is built this way
        return ()
    return tuple(FdiLink(r, tuple(by_agent[a]), float(fdi.delay), float(fdi.severity_scale)) for r, a in enumerate(agents))


def make_task(scenario: str | Scenario | ThrusterFormationScenario | PathFollowingScenario, **options: Any) -> AnyTask:
    """The task of ``scenario`` (a bundled name, a file, or a :class:`shoal.Scenario`), ``options`` over its ``[rl]``.

    A thruster formation (``[thruster_formation]``: 6-DOF vehicles driven by thrusters) gets its own task
    (:class:`shoal.rl.task6.Task6`), stepped by :class:`shoal.rl.fleets6.ThrusterFleets`; a path-following fleet
    (``[path_following]``: REMUS 100) its own (:class:`shoal.rl.task_path.TaskPath`, :class:`shoal.rl.fleets_path.PathFleets`).

    ``options``: any key of ``[rl]`` (``action="force"``, ``episode_length=10.0``,
    ``observation=[...]``, ``reward={...}``, ``randomize={...}``) and ``engine`` (``"auto"``,
    ``"numpy"``, ``"numba"``; default: the scenario's).

    Raises
    ------
    ScenarioError
        A bad key or value of ``[rl]`` (or of the options), naming it.
    """
    thrusters = thruster_scenario(scenario)
    if thrusters is not None:
        return make_task6(thrusters, **options)
    path = path_scenario(scenario)
    if path is not None:
        return make_task_path(path, **options)
    assert not isinstance(scenario, (ThrusterFormationScenario, PathFollowingScenario))
    scen = shoal.load(scenario) if isinstance(scenario, str) else scenario
    engine = options.pop("engine", None)
    section = _section(scen, options)
    scheme = choose(section.scheme, scen.schemes, scen.source, "rl.scheme")
    case = choose(section.case, scen.cases, scen.source, "rl.case")  # the default task: the first case
    problem = scen.problem(case, scheme)
    sensing = problem.onboard is not None and problem.onboard.sensing is not None
    section = known_observation(section, sensing, scen.source)
    scale = action_scale(section, problem.plant.fleet.dof, scen.source)
    _check(section, problem, scen.source)
    if section.episode_length is not None:
        problem = shoal.sim.with_values(problem, {"t_final": problem.t0 + section.episode_length})
    if engine is None:
        engine = problem.engine
    if engine not in ("auto", "numpy", "numba", "simd"):
        raise ScenarioError(f"engine must be 'auto', 'simd', 'numba' or 'numpy', got {engine!r}", source=scen.source,
                            key="engine")  # fmt: skip
    n = problem.plant.fleet.n_agents
    links = _fdi_links(scen, problem)
    _check_fdi(section, links, scen.source)
    return Task(section, problem, str(engine), scale, _radius(scen, section, n), _neighbours(problem), scen.source, links)


def _check_fdi(section: RlSection, links: tuple[FdiLink, ...], source: str) -> None:
    """A drawn severity the FDI model would estimate at or above 1 (a total loss the compensation divides by) is refused."""
    bounds = section.randomize.fault_severity
    for link in links if bounds else ():
        if link.scale * max(bounds) >= 1.0:
            raise ScenarioError(
                f"[fdi] severity_scale = {link.scale:g} estimates a drawn severity of {max(bounds):g} at or above 1 "
                "(a total loss: the compensation divides by 1 - f_hat); draw severities below "
                f"{1.0 / link.scale:.4g}",
                source=source, key="rl.randomize.fault_severity",
            )  # fmt: skip


def describe(task: AnyTask) -> dict[str, Any]:
    """What an environment's ``metadata`` says of its task."""
    return {
        "action": task.section.action,
        "observation": list(task.section.observation),
        "observation_items": {k: OBSERVABLE[k] for k in task.section.observation},
        "dt": task.dt * task.section.steps_per_action,
        "episode_steps": task.steps,
        "engine": task.engine,
    }
