"""What the learning tasks share (fleets, thruster formations, path-following fleets): the in-neighbours of a graph,
the draws of a start and of a range, angles wrapped."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.math.rotation import wrap_angle as wrap
from shoal.scenarios.rl_section import RlSection

__all__ = [
    "StepperTask",
    "between",
    "collisions_3d",
    "episode_steps",
    "in_neighbours",
    "range_draws",
    "start_draw",
    "wrap",
    "wrapped6",
]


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
