"""The learning task of a REMUS 100 path-following fleet (``[path_following]`` scenarios): its ``[rl]`` made concrete.

The same ``[rl]`` keys as the other tasks, read for underactuated vehicles flown through guidance and
autopilots (:mod:`shoal.study.path_following`): the action is a correction of each vehicle's three
actuator commands, ``(rudder, stern plane, propeller)`` in rad, rad and rpm, added to what its autopilots
command (``"residual"``) or in their place (``"force"``), before the actuators' faults, rates and limits.
The observation's items are those of a vehicle on a path (module :data:`PATH_SIZES`); the reward's
formation error is the distance to the vehicle's point of the formation: across its path (cross-track),
below it (depth) and along it (its progress against the leader's).  One env step is one step ``dt`` of
the scenario unless ``steps_per_action`` says more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.formation import path_coordination as pc
from shoal.rl.shared import (
    StepperTask,
    action_scale,
    check_draws,
    in_neighbours,
    known_observation,
    numpy_loop_engine,
    section_from_table,
)
from shoal.scenarios.path_names import is_path_scenario_source
from shoal.scenarios.path_section import PathFollowingScenario, load_path_scenario
from shoal.scenarios.rl_section import RlSection
from shoal.study.path_sweep import with_values

FloatArray = NDArray[np.float64]

__all__ = ["DEFAULT_ACTION_SCALE_PATH", "PATH_SIZES", "TaskPath", "make_task_path", "path_scenario"]

#: The correction of an action of 1 where ``[rl] action_scale`` is not given: 0.1 rad (5.7 deg) of rudder and of
#: stern plane, 100 rpm of propeller (a third of the autopilots' 15 deg fin limit, and of the order of the speed
#: autopilot's correction for 0.1 m/s of surge error).
DEFAULT_ACTION_SCALE_PATH = (0.1, 0.1, 100.0)
#: A vehicle without a length gets this collision radius (m).
DEFAULT_RADIUS_PATH = 0.8
#: Numbers per agent of each observation item (``neighbours``: per in-neighbour).
PATH_SIZES = {"state": 12, "estimate": 12, "error": 4, "formation_error": 1, "neighbours": 2, "time": 1}


@dataclass(frozen=True)
class TaskPath(StepperTask):
    """A path-following fleet's learning task (and the attributes of :class:`~shoal.rl.shared.StepperTask`; its
    ``scale`` the correction of an action of 1 per command, rad, rad, rpm).

    Attributes
    ----------
    scenario
        The scenario an episode runs (``t_final`` the end of an episode; its scheme the one that runs).
    limits
        The autopilots' command limits (3,): rad, rad, rpm (the effort is the commands over them, squared).
    """

    scenario: PathFollowingScenario
    limits: FloatArray

    @property
    def n_agents(self) -> int:
        """Vehicles of the fleet (a surface leader is not an agent)."""
        return self.scenario.n

    @property
    def dof(self) -> int:
        """Components of one vehicle's action: rudder, stern plane, propeller."""
        return 3

    @property
    def t_final(self) -> float:
        """An episode's length (s)."""
        return float(self.scenario.t_final)

    @property
    def dt(self) -> float:
        """The step of the scenario (s)."""
        return float(self.scenario.dt)

    @property
    def obs_dim(self) -> int:
        """Numbers of one agent's observation."""
        k = self.neighbours.shape[1]
        return sum(PATH_SIZES[item] * (k if item == "neighbours" else 1) for item in self.section.observation)

    @property
    def has_sensing(self) -> bool:
        """True when the vehicles navigate on their sensors (``[path_following.sensing6]``)."""
        return self.scenario.navigation is not None


def path_scenario(scenario: Any) -> PathFollowingScenario | None:
    """``scenario`` loaded as a path-following fleet when it is one (a bundled name, a file with a
    ``[path_following]`` table, or a loaded :class:`PathFollowingScenario`); None otherwise."""
    if isinstance(scenario, PathFollowingScenario):
        return scenario
    if isinstance(scenario, str) and is_path_scenario_source(scenario):
        return load_path_scenario(scenario)
    return None


def _check(section: RlSection, sc: PathFollowingScenario) -> None:
    """What the section asks of the scenario: its one scheme, no case, what it draws exists."""

    def fail(key: str, why: str) -> ScenarioError:
        return ScenarioError(why, source=sc.source, key=f"rl.{key}")

    if section.scheme is not None and section.scheme != sc.scheme:
        raise fail("scheme", f"a path-following scenario runs one scheme, {sc.scheme!r}; set path_following.scheme "
                             f"(or leave rl.scheme out), got {section.scheme!r}")  # fmt: skip
    if section.case is not None:
        raise fail("case", "a path-following scenario has no cases; leave rl.case out")
    fins = sorted({f.actuator for f in sc.faults if f.actuator != "propeller"})
    not_lossy = None if not fins else (f"only a propeller's loss of effectiveness has a severity to draw; the {fins[0]} "
                                       "fault has none")  # fmt: skip
    check_draws(section.randomize, sc.source, faults=bool(sc.faults),
                no_fault="the scenario has no fault to draw; add a [[path_following.faults]] entry",
                network=not sc.network.is_ideal, severity_of="thrust lost", not_lossy=not_lossy)  # fmt: skip


def make_task_path(sc: PathFollowingScenario, **options: Any) -> TaskPath:
    """The task of the path-following scenario ``sc``, ``options`` (keys of ``[rl]``) over its ``[rl]`` table.

    Raises
    ------
    ScenarioError
        A bad key or value of ``[rl]`` (or of the options), naming it.
    """
    numpy_loop_engine(options, sc.source, "a path-following fleet")
    section = section_from_table(sc.raw.get("rl"), options, sc.source, DEFAULT_ACTION_SCALE_PATH)
    section = known_observation(section, sc.navigation is not None, sc.source)
    scale = action_scale(section, 3, sc.source, "a REMUS 100's action", "rudder rad, stern plane rad, propeller rpm")
    _check(section, sc)
    if section.episode_length is not None:  # in the file's values too: every episode's draws rebuild from them
        sc = with_values(sc, {"path_following.t_final": float(section.episode_length)})
    ap = sc.autopilot
    limits = np.array([math.radians(ap.heading.rudder_limit_deg), math.radians(ap.depth.stern_limit_deg), ap.speed.rpm_limit])
    if section.collision_radius > 0:
        radius = np.full(sc.n, section.collision_radius)
    else:
        radius = np.array([DEFAULT_RADIUS_PATH if v.length_m is None else 0.5 * v.length_m for v in sc.vehicles])
    a_sch, _ = pc.coordination_graph(sc.scheme, sc.graph.adjacency, sc.graph.pinning)
    return TaskPath(section=section, scale=scale, radius=radius, neighbours=in_neighbours(a_sch), source=sc.source,
                    scenario=sc, limits=limits)  # fmt: skip
