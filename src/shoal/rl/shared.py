"""What the learning tasks share (fleets, thruster formations, path-following fleets): the ``[rl]`` section read and
checked, the in-neighbours of a graph, the draws of a start and of a range, angles wrapped."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.math.rotation import wrap_angle as wrap
from shoal.scenarios.rl_section import RlSection, validated_section

__all__ = [
    "StepperTask",
    "action_scale",
    "between",
    "check_draws",
    "choose",
    "collisions_3d",
    "episode_steps",
    "in_neighbours",
    "known_observation",
    "numpy_loop_engine",
    "range_draws",
    "section_from_table",
    "start_draw",
    "wrap",
    "wrapped6",
]


def section_from_table(table: Any, options: Mapping[str, Any], source: str, default_scale: Sequence[float]) -> RlSection:
    """A scenario file's ``[rl]`` ``table`` (None: none) with ``options`` over it, validated; ``default_scale`` where
    neither gives ``action_scale`` (the vehicles' own unit action)."""
    data = dict(table) if isinstance(table, Mapping) else {}
    data.update(options)
    data.setdefault("action_scale", list(default_scale))
    return validated_section(data, source)


def known_observation(section: RlSection, sensing: bool, source: str) -> RlSection:
    """The section's observation as a vehicle can know it: where it navigates on its sensors (``sensing``) the
    default observation observes the estimate instead of the state, and ``state`` asked for is refused."""
    if not sensing:
        return section
    if "observation" not in section.model_fields_set:
        return section.model_copy(update={"observation": ["estimate" if o == "state" else o for o in section.observation]})
    if "state" in section.observation:
        raise ScenarioError("'state' is the true state, which a vehicle navigating on its sensors cannot know; observe "
                            "'estimate'", source=source, key="rl.observation")  # fmt: skip
    return section


def action_scale(section: RlSection, d: int, source: str, what: str = "the action", names: str = "one per DOF") -> Any:
    """The section's ``action_scale`` as ``d`` numbers (one given: for all); another count is refused, naming the
    key and the ``d`` components (``names``) of ``what``."""
    given = len(section.action_scale)
    if given not in (1, d):
        raise ScenarioError(f"{what} has {d} components ({names}); give {d} scales (or one for all), got {given}",
                            source=source, key="rl.action_scale")  # fmt: skip
    return np.broadcast_to(np.asarray(section.action_scale, dtype=float), (d,)).copy()


def numpy_loop_engine(options: dict[str, Any], source: str, what: str) -> None:
    """Take ``engine`` out of ``options``: a scenario stepped by its numpy loop (``what``) takes ``auto`` or ``numpy``."""
    engine = options.pop("engine", None)
    if engine not in (None, "auto", "numpy"):
        raise ScenarioError(f"{what}'s environment steps the numpy loop: engine must be 'auto' or 'numpy', got "
                            f"{engine!r}", source=source, key="engine")  # fmt: skip


def check_draws(
    randomize: Any,
    source: str,
    *,
    faults: bool,
    no_fault: str,
    network: bool,
    severity_of: str | None = None,
    not_lossy: str | None = None,
) -> None:
    """What ``[rl.randomize]`` draws exists: a fault for ``fault_onset`` and ``fault_severity`` (``no_fault``: the
    message where the scenario has none), a network for ``loss``; with ``severity_of`` (what a severity is a fraction
    of) a drawn severity range must lie in [0, 1), and ``not_lossy`` names a fault that has no severity to draw."""
    for key in ("fault_onset", "fault_severity"):
        if getattr(randomize, key) and not faults:
            raise ScenarioError(no_fault, source=source, key=f"rl.randomize.{key}")
    bounds = randomize.fault_severity
    if bounds and not_lossy is not None:
        raise ScenarioError(not_lossy, source=source, key="rl.randomize.fault_severity")
    if bounds and severity_of is not None and not (0.0 <= bounds[0] and bounds[1] < 1.0):
        raise ScenarioError(f"a severity is a fraction of {severity_of} in [0, 1), got {bounds}", source=source,
                            key="rl.randomize.fault_severity")  # fmt: skip
    if randomize.loss and not network:
        raise ScenarioError("the scenario has no [network] whose loss to draw", source=source, key="rl.randomize.loss")


def choose(given: str | None, among: Sequence[str], source: str, key: str) -> str:
    """The scheme or case ``given`` (None: the first of ``among``); one not among them is refused, naming ``key``."""
    name = given if given is not None else among[0]
    if name not in among:
        what = key.rsplit(".", 1)[-1]
        listed = ", ".join(among) if what == "scheme" else ", ".join(map(repr, among))
        raise ScenarioError(f"no {what} {name!r}; the {what}s are {listed}", source=source, key=key)
    return name


def in_neighbours(adjacency: Any) -> NDArray[np.int64]:
    """Every agent's in-neighbours of a graph's adjacency (N, N) as rows (N, K), -1 padded (K >= 1)."""
    adj = np.asarray(adjacency, dtype=float)
    n = adj.shape[0]
    rows = [np.flatnonzero(adj[i]) for i in range(n)]
    k = max(1, max((r.size for r in rows), default=1))
    out = np.full((n, k), -1, dtype=np.int64)
    for i, r in enumerate(rows):
        out[i, : r.size] = r
    return out


def between(rng: np.random.Generator, bounds: list[float]) -> float:
    """One uniform draw in ``[bounds[0], bounds[1]]``."""
    return float(rng.uniform(float(bounds[0]), float(bounds[1])))


def range_draws(rng: np.random.Generator, randomize: Any, paths: Mapping[str, str]) -> dict[str, float]:
    """A draw for every ``[rl.randomize]`` range of ``paths`` that is set (its key -> the value's path), in order."""
    return {path: between(rng, getattr(randomize, key)) for key, path in paths.items() if getattr(randomize, key)}


def start_draw(rng: np.random.Generator, randomize: Any, eta0: Any, heading: int | None) -> NDArray[np.float64] | None:
    """The initial poses (N, DOF) moved by ``[rl.randomize]``'s ``position`` (+- on x and y) and ``heading`` (+- on the
    pose's column ``heading``; None: no heading), drawn in that order; None where neither is drawn."""
    if not (randomize.position > 0 or randomize.heading > 0):
        return None
    eta = np.array(eta0, dtype=float)
    n = eta.shape[0]
    if randomize.position > 0:
        eta[:, 0:2] += rng.uniform(-randomize.position, randomize.position, (n, 2))
    if randomize.heading > 0 and heading is not None:
        eta[:, heading] += rng.uniform(-randomize.heading, randomize.heading, n)
    return eta


def wrapped6(e: Any) -> NDArray[np.float64]:
    """6-DOF poses (..., 6) with roll, pitch and yaw wrapped to [-pi, pi)."""
    out = np.array(e, dtype=float)
    out[..., 3:6] = wrap(out[..., 3:6])
    return out


def collisions_3d(positions: Any, radius: Any) -> NDArray[np.float64]:
    """1 for every vehicle closer (in 3-D) to another than the sum of their radii: ``positions`` (B, N, 3),
    ``radius`` (N,); (B, N)."""
    p = np.asarray(positions, dtype=float)
    gap = p[:, :, None, :] - p[:, None, :, :]
    reach = radius[:, None] + radius[None, :]
    near = np.einsum("bijk,bijk->bij", gap, gap) < reach * reach
    n = p.shape[1]
    near[:, np.arange(n), np.arange(n)] = False
    return np.asarray(near.any(axis=2), dtype=float)


def episode_steps(t_final: float, dt: float, steps_per_action: int) -> int:
    """Env steps of an episode of ``t_final`` s at ``steps_per_action`` steps ``dt`` per env step (at least 1)."""
    return max(1, round(t_final / dt) // steps_per_action)


@dataclass(frozen=True)
class StepperTask:
    """What the tasks of the numpy loops share (:class:`shoal.rl.task6.Task6`, :class:`shoal.rl.task_path.TaskPath`).

    Attributes
    ----------
    section
        The validated ``[rl]`` section (the default task where the file has none).
    scale
        The action of 1, per component (the force or command it adds).
    radius
        Every vehicle's collision radius (N,) (m).
    neighbours
        Every agent's in-neighbours of the scheme's graph (N, K), -1 where it has fewer than K.
    source
        Where the scenario came from (for messages).
    """

    section: RlSection
    scale: NDArray[np.float64]
    radius: NDArray[np.float64]
    neighbours: NDArray[np.int64]
    source: str

    @property
    def engine(self) -> str:
        """The engine that steps the task: its scenario's numpy loop."""
        return "numpy"

    @property
    def t_final(self) -> float:
        """An episode's length (s)."""
        raise NotImplementedError

    @property
    def dt(self) -> float:
        """The scenario's step (s)."""
        raise NotImplementedError

    @property
    def steps(self) -> int:
        """Env steps of an episode."""
        return episode_steps(self.t_final, self.dt, self.section.steps_per_action)

    @property
    def has_sensing(self) -> bool:
        """True when the vehicles navigate on sensors (their true state is then not observable)."""
        return False
