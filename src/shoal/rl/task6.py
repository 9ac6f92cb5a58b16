"""The learning task of a 6-DOF thruster formation (``[thruster_formation]`` scenarios): its ``[rl]`` made concrete.

The same ``[rl]`` keys as the 3-DOF fleets (:mod:`shoal.rl.task`), read for vehicles of six degrees of
freedom driven by thrusters (:mod:`shoal.study.thruster_formation`): the action is a body force
``(X, Y, Z, K, M, N)`` added to the cooperative law's demand (``"residual"``) or in its place
(``"force"``), before the allocation, the thrusters and their faults; the observation's items carry
six numbers per pose and velocity (roll, pitch and yaw wrapped to [-pi, pi)); the reward's formation
error is the 3-D distance to the formation point.  One env step is one step ``dt`` of the scenario
(the controller's sample time) unless ``steps_per_action`` says more.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.rl.shared import (
    StepperTask,
    action_scale,
    check_draws,
    choose,
    in_neighbours,
    numpy_loop_engine,
    section_from_table,
)
from shoal.scenarios.rl_section import RlSection
from shoal.study.thruster_formation import ThrusterFormation
from shoal.study.thruster_formation_scenario import (
    ThrusterFormationScenario,
    load_thruster_formation,
    thruster_formation_source,
)

FloatArray = NDArray[np.float64]

__all__ = ["DEFAULT_ACTION_SCALE6", "Task6", "make_task6", "thruster_scenario"]

#: The force of an action of 1 on a thruster vehicle where ``[rl] action_scale`` is not given: 10 N in surge, sway
#: and heave, 1 N m in roll, pitch and yaw (of the order of a fifth of a BlueROV2 Heavy's thrust in each
#: direction, and of its restoring moment at 45 deg of roll, 132 N x 0.01 m: a random residual does not tip it).
DEFAULT_ACTION_SCALE6 = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)
#: A thruster vehicle without a length (``length_m`` in its file) gets this collision radius (m).
DEFAULT_RADIUS6 = 0.3


@dataclass(frozen=True)
class Task6(StepperTask):
    """A thruster formation's learning task (and the attributes of :class:`~shoal.rl.shared.StepperTask`).

    Attributes
    ----------
    scenario
        The loaded scenario (its ``[thruster_formation]`` table).
    spec
        The formation an episode runs (``t_final`` the end of an episode).
    scheme, case
        The scheme that runs, and the case (``"reallocation"`` or ``"no_reallocation"``).
    """

    scenario: ThrusterFormationScenario
    spec: ThrusterFormation
    scheme: str
    case: str

    @property
    def n_agents(self) -> int:
        """Agents (vehicles) of the fleet."""
        return self.spec.n_agents

    @property
    def dof(self) -> int:
        """Degrees of freedom of every vehicle (6)."""
        return 6

    @property
    def t_final(self) -> float:
        """An episode's length (s)."""
        return float(self.spec.t_final)

    @property
    def dt(self) -> float:
        """The step of the formation (s)."""
        return float(self.spec.dt)

    @property
    def reallocate(self) -> bool:
        """Whether the allocation follows what the diagnosis isolates (the case ``"reallocation"``)."""
        return self.case == "reallocation"

    @property
    def obs_dim(self) -> int:
        """Numbers of one agent's observation."""
        k = self.neighbours.shape[1]
        sizes = {"state": 12, "estimate": 12, "error": 12, "formation_error": 6, "neighbours": k * 7, "time": 1}
        return sum(sizes[item] for item in self.section.observation)


def thruster_scenario(scenario: Any) -> ThrusterFormationScenario | None:
    """``scenario`` loaded as a thruster formation when it is one (a bundled name, a file with a
    ``[thruster_formation]`` table, or a loaded :class:`ThrusterFormationScenario`); None otherwise."""
    if isinstance(scenario, ThrusterFormationScenario):
        return scenario
    if not isinstance(scenario, str):
        return None
    found = thruster_formation_source(scenario)
    if found is None:
        return None
    raw, origin, base = found
    return load_thruster_formation(raw, origin, base)


def _neighbours(spec: ThrusterFormation, scheme: str) -> NDArray[np.int64]:
    """The in-neighbours of every agent in the scheme's graph (the complete graph where it is centralized), -1 padded."""
    return in_neighbours(spec.law(scheme)._graph.adjacency)


def _radius(spec: ThrusterFormation, section: RlSection) -> FloatArray:
    """Every vehicle's collision radius: ``collision_radius``, else half the vehicle's length."""
    if section.collision_radius > 0:
        return np.full(spec.n_agents, section.collision_radius)
    length = spec.vehicle.length_m
    return np.full(spec.n_agents, DEFAULT_RADIUS6 if length is None else 0.5 * length)


def _check(section: RlSection, spec: ThrusterFormation, source: str) -> None:
    """What the section asks of the formation: what it draws exists."""
    kinds = sorted({f.kind for _, f in spec.faults if f.kind != "loe"})
    not_lossy = None if not kinds else (f"only a loss of effectiveness (kind = 'loe') has a severity to draw; the fault "
                                        f"is {kinds[0]!r}")  # fmt: skip
    check_draws(section.randomize, source, faults=bool(spec.faults),
                no_fault="the scenario has no thruster fault to draw; add a [thruster_formation.fault]",
                network=spec.network is not None and not spec.network.is_ideal,
                severity_of="effectiveness lost (1 is a total loss: kind = 'float')", not_lossy=not_lossy)  # fmt: skip


def make_task6(scen: ThrusterFormationScenario, **options: Any) -> Task6:
    """The task of the thruster formation ``scen``, ``options`` (keys of ``[rl]``) over its ``[rl]`` table.

    Raises
    ------
    ScenarioError
        A bad key or value of ``[rl]`` (or of the options), naming it.
    """
    numpy_loop_engine(options, scen.source, "a thruster formation")
    section = section_from_table(scen.raw.get("rl"), options, scen.source, DEFAULT_ACTION_SCALE6)
    scheme = choose(section.scheme, scen.schemes, scen.source, "rl.scheme")
    case = choose(section.case, scen.cases, scen.source, "rl.case")
    spec = scen.spec
    scale = action_scale(section, 6, scen.source, "a thruster vehicle's action", "X, Y, Z, K, M, N")
    _check(section, spec, scen.source)
    if section.episode_length is not None:
        spec = dataclasses.replace(spec, t_final=float(section.episode_length))
    return Task6(section=section, scale=scale, radius=_radius(spec, section), neighbours=_neighbours(spec, scheme),
                 source=scen.source, scenario=scen, spec=spec, scheme=scheme, case=case)  # fmt: skip
