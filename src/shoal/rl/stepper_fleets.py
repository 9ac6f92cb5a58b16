"""Environments each stepped by its own numpy run: what the thruster-formation and path-following fleets share.

:class:`StepperFleets` holds ``B`` environments of a task whose scenario is a numpy loop with a step
primitive (:class:`shoal.study.thruster_formation.FormationStepper`, :class:`shoal.study.path_following.PathStepper`):
the episodes' draws and seeds, the env step (the action clipped and scaled, ``steps_per_action`` steps,
a diverging run terminated), the recorded actions and the 3-D collisions.  A subclass says how an episode
is drawn and started, how one step takes the action, and what it keeps of the run.
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ShoalError
from shoal.rl.fleets import Episode
from shoal.rl.shared import collisions_3d

FloatArray = NDArray[np.float64]
R = TypeVar("R")

__all__ = ["StepperFleets"]


class StepperFleets(Generic[R]):
    """``num_envs`` episodes of ``task``, each its own run ``R``, advanced one env step at a time (module docstring)."""

    def __init__(self, task: Any, num_envs: int, dof: int) -> None:
        self.task = task
        self.B, self.n, self.d = int(num_envs), int(task.n_agents), int(dof)
        self.runs: list[R | None] = [None] * self.B
        self.k = np.zeros(self.B, dtype=np.int64)  # env steps done in the episode
        self.diverged = np.zeros(self.B, dtype=bool)
        self.episodes: list[Episode | None] = [None] * self.B
        self.record = False
        self.options: dict[str, Any] = {}  # the task's options, kept with every episode
        self.compiled = False  # observation and reward in numpy

    # ------------------------------------------------------------------ what a subclass says
    def _draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """One episode's drawn values."""
        raise NotImplementedError

    def _new_run(self, values: dict[str, Any], seed: int) -> R:
        """The run of an episode of these values and seed."""
        raise NotImplementedError

    def _started(self, b: int, run: R) -> None:
        """Keep what environment ``b`` observes of its new run."""
        raise NotImplementedError

    def _one_step(self, b: int, run: R, action: FloatArray, replace: bool) -> bool:
        """One step of environment ``b``'s run under ``action`` (N, DOF), scaled (added to the controllers', or in
        their place with ``replace``), and what it observes kept; False where its run has ended."""
        raise NotImplementedError

    def _positions(self) -> FloatArray:
        """Every vehicle's true position (B, N, 3)."""
        raise NotImplementedError

    def _item(self, item: str) -> list[FloatArray]:
        """The observation item ``item`` (not ``time`` or ``neighbours``) of every agent, as (B, N, ...) parts."""
        raise NotImplementedError

    def _neighbours(self) -> FloatArray:
        """The ``neighbours`` item (B, N, K x numbers)."""
        raise NotImplementedError

    def _formation_distance(self) -> FloatArray:
        """Every agent's distance to its point of the formation (B, N) (m): the reward's formation term."""
        raise NotImplementedError

    def _effort(self) -> FloatArray:
        """Every agent's effort (B, N): the reward's effort term."""
        raise NotImplementedError

    # ------------------------------------------------------------------ episodes
    def start(self, envs: NDArray[np.int64], seeds: list[int], values: list[dict[str, Any]] | None = None) -> None:
        """Start a new episode in every environment of ``envs`` (their seeds ``seeds``; ``values``: drawn here)."""
        if values is None:
            values = [self._draw(np.random.default_rng(s)) for s in seeds]
        for b, s, v in zip(np.asarray(envs, dtype=np.int64), seeds, values, strict=True):
            run = self._new_run(v, int(s))
            self.runs[int(b)] = run
            self.k[b], self.diverged[b] = 0, False
            self.episodes[int(b)] = Episode(int(s), v, task=dict(self.options))
            self._started(int(b), run)

    def step(self, action: FloatArray, active: NDArray[np.bool_]) -> None:
        """One env step of every ``active`` environment with ``action`` (B, N, DOF) in [-1, 1] (clipped here); a run
        that diverges (a :class:`~shoal.errors.ShoalError`) is marked, and its episode terminates."""
        task = self.task
        scaled = np.clip(action, -1.0, 1.0) * task.scale
        replace = task.section.action == "force"
        for b in np.flatnonzero(active):
            run = self.runs[int(b)]
            if run is None or self.diverged[b]:
                continue
            try:
                for _ in range(task.section.steps_per_action):
                    if not self._one_step(int(b), run, scaled[b], replace):
                        break
            except ShoalError:  # the run diverged (a vehicle, the law's pitch limit, a navigation filter)
                self.diverged[b] = True
        self.k[active] += 1
        if self.record:
            for b in np.flatnonzero(active):
                ep = self.episodes[int(b)]
                if ep is not None:
                    ep.actions.append(np.array(action[b], dtype=np.float64))

    # ------------------------------------------------------------------ observation and reward
    def observe(self) -> FloatArray:
        """The observation of every agent of every environment (B, N, obs_dim), float64; non-finite numbers 0."""
        parts: list[FloatArray] = []
        for item in self.task.section.observation:
            if item == "time":
                parts.append(np.broadcast_to((self.k / self.task.steps)[:, None, None], (self.B, self.n, 1)))
            elif item == "neighbours":
                parts.append(self._neighbours())
            else:
                parts += self._item(item)
        return np.nan_to_num(np.concatenate(parts, axis=2), nan=0.0, posinf=0.0, neginf=0.0)

    def reward(self) -> FloatArray:
        """The reward of every agent (B, N) for the step just taken: minus the weighted formation distance, effort,
        collisions and divergence (``[rl.reward]``)."""
        w = self.task.section.reward
        r = -w.formation * np.nan_to_num(self._formation_distance(), nan=0.0)
        r = r - w.effort * np.nan_to_num(self._effort(), nan=0.0)
        r -= w.collision * self.collisions()
        r -= w.divergence * self.diverged[:, None]
        return np.asarray(r)

    def collisions(self) -> FloatArray:
        """1 for every vehicle closer (in 3-D) to another than the sum of their radii (B, N)."""
        return collisions_3d(self._positions(), self.task.radius)
