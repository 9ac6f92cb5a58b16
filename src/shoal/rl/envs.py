"""The environments: a Gymnasium ``Env`` (one fleet), a Gymnasium ``VectorEnv`` (many) and a PettingZoo ``ParallelEnv``.

All three step :class:`shoal.rl.fleets.Fleets`, so they advance the scenario's own diagram
(network, current, sensors, faults) through :func:`shoal.sim.advance`; a thruster formation
(``[thruster_formation]``, 6-DOF vehicles) steps :class:`shoal.rl.fleets6.ThrusterFleets`.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from shoal.api import Scenario
from shoal.errors import ShoalError
from shoal.rl.backend import EnvFleets, make_fleets
from shoal.rl.fleets import Episode, episode_seed
from shoal.rl.task import AnyTask, describe, make_task

FloatArray = NDArray[np.float64]

__all__ = ["FormationEnv", "FormationParallelEnv", "FormationVectorEnv"]

#: The scenario an environment made without one runs.
DEFAULT_SCENARIO = "thesis/3.7.2"


def _fresh_seed() -> int:
    """A base seed from the operating system's entropy (an environment reset without a seed)."""
    return int(np.random.SeedSequence().generate_state(1, dtype=np.uint32)[0])


def _spaces(task: AnyTask) -> tuple[spaces.Box, spaces.Box]:
    """One fleet's observation (N, obs_dim) and action (N, DOF) spaces (the action clipped to [-1, 1])."""
    n, d = task.n_agents, task.dof
    obs = spaces.Box(-np.inf, np.inf, (n, task.obs_dim), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, (n, d), dtype=np.float32)
    return obs, act


def _actions(a: Any, shape: tuple[int, ...]) -> FloatArray:
    """``a`` as float64 of ``shape``, or a one-line error naming the shape."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShoalError(f"action must be numbers of shape {shape}, got {type(a).__name__}") from None
    if arr.shape != shape:
        raise ShoalError(f"action must have shape {shape} (envs x agents x DOF or agents x DOF), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ShoalError("action has a value that is not a finite number (NaN or inf): refused, not clipped")
    return arr


class _Base:
    """What the three environments share: the task, the fleets, their seeds."""

    task: AnyTask
    fleets: EnvFleets

    def _setup(self, scenario: str | Scenario, num_envs: int, options: dict[str, Any]) -> None:
        self.record = bool(options.pop("record", False))
        self.task = make_task(scenario, **options)
        self.fleets = make_fleets(self.task, num_envs)
        self.fleets.record = self.record
        self.fleets.options = {k: v for k, v in options.items() if k != "engine"}
        self._base = _fresh_seed()
        self._episode = np.zeros(num_envs, dtype=np.int64)
        self._common = False

    def _start(self, envs: NDArray[np.int64]) -> None:
        seeds = [episode_seed(self._base, 0 if self._common else int(b), int(self._episode[b])) for b in envs]
        self.fleets.start(envs, seeds)

    @property
    def episodes(self) -> list[Episode | None]:
        """What every environment's current episode drew and (with ``record=True``) its actions."""
        return self.fleets.episodes


class FormationEnv(_Base, gymnasium.Env[NDArray[Any], NDArray[Any]]):
    """One fleet as one Gymnasium environment (``gymnasium.make("shoal/Formation-v0", scenario=...)``).

    Observation (N, obs_dim) float32, action (N, DOF) in [-1, 1] (clipped; a force of
    ``action_scale``), reward the mean of the agents' (``info["agent_rewards"]`` has each).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - Gymnasium's class attribute

    def __init__(self, scenario: str | Scenario = DEFAULT_SCENARIO, render_mode: str | None = None, **options: Any) -> None:
        self._setup(scenario, 1, dict(options))
        self.observation_space, self.action_space = _spaces(self.task)
        self.render_mode = render_mode
        self.metadata = {"render_modes": [], "task": describe(self.task)}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._base, self._episode[:] = int(seed), 0
        else:
            self._episode += 1
        self._start(np.array([0]))
        return self.fleets.observe()[0].astype(np.float32), {"t": 0.0}

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        f = self.fleets
        a = _actions(action, (self.task.n_agents, self.task.dof))
        f.step(a[None], np.ones(1, dtype=bool))
        r = f.reward()[0]
        terminated = bool(f.diverged[0])
        truncated = bool(f.k[0] >= self.task.steps) and not terminated
        info = {"agent_rewards": r, "collisions": f.collisions()[0]}
        return f.observe()[0].astype(np.float32), float(r.mean()), terminated, truncated, info


class FormationVectorEnv(_Base, VectorEnv[NDArray[Any], NDArray[Any], NDArray[Any]]):
    """``num_envs`` fleets stepped at once, array-native: observations (num_envs, N, obs_dim), actions (num_envs, N, DOF).

    ``reset(seed, options={"common": True})``: every environment draws the same episodes
    (common random numbers: candidates of an optimiser scored on one episode) until the next reset.

    Autoreset: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default): the step after an
    episode ends resets that environment (its action is ignored, its reward 0).  Rewards
    are the fleet's mean (num_envs,), or every agent's (num_envs, N) with ``agent_rewards=True``.
    """

    def __init__(self, scenario: str | Scenario = DEFAULT_SCENARIO, num_envs: int = 1, **options: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ShoalError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        opts = dict(options)
        self.agent_rewards = bool(opts.pop("agent_rewards", False))
        self._setup(scenario, int(num_envs), opts)
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = _spaces(self.task)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "task": describe(self.task)}
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        if isinstance(seed, list):
            raise ShoalError("vector_env.reset takes one seed (every environment's episodes are drawn from it), not a list")
        unknown = sorted(set(options or {}) - {"common"})
        if unknown:
            raise ShoalError(f"reset options: unknown {unknown[0]!r}; the option is 'common' (every environment the same draws)")
        self._common = bool((options or {}).get("common", False))
        if seed is not None:
            self._base, self._episode[:] = int(seed), 0
        else:
            self._episode += 1
        self._start(np.arange(self.num_envs))
        self._autoreset[:] = False
        return self.fleets.observe().astype(np.float32), {}

    def step(
        self, actions: Any
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        f, B = self.fleets, self.num_envs
        a = _actions(actions, (B, self.task.n_agents, self.task.dof))
        again = np.flatnonzero(self._autoreset)
        active = ~self._autoreset
        f.step(a, active)
        if again.size:
            self._episode[again] += 1
            self._start(again)
        r = f.reward()
        r[~active] = 0.0
        terminated = f.diverged & active
        truncated = (f.k >= self.task.steps) & active & ~terminated
        self._autoreset = terminated | truncated
        rewards = r if self.agent_rewards else r.mean(axis=1)
        return f.observe().astype(np.float32), rewards, terminated, truncated, {}


class FormationParallelEnv(_Base, ParallelEnv[str, NDArray[np.float32], NDArray[np.float32]]):
    """One fleet as a PettingZoo ``ParallelEnv``: one agent per vehicle (``auv_0`` ... ``auv_{N-1}``).

    Every agent's observation is (obs_dim,) float32 and its action (DOF,) in [-1, 1]; all
    agents leave together at the end of the episode (or when the run diverges).
    """

    metadata: dict[str, Any] = {"name": "shoal_formation_v0", "render_modes": []}  # noqa: RUF012

    def __init__(self, scenario: str | Scenario = DEFAULT_SCENARIO, **options: Any) -> None:
        self._setup(scenario, 1, dict(options))
        n = self.task.n_agents
        self.possible_agents = [f"auv_{i}" for i in range(n)]
        self.agents: list[str] = []
        self.render_mode = None
        self.metadata = {"name": "shoal_formation_v0", "render_modes": [], "task": describe(self.task)}
        box = spaces.Box(-np.inf, np.inf, (self.task.obs_dim,), dtype=np.float32)
        self._obs_spaces = {a: box for a in self.possible_agents}
        self._act_spaces = {a: spaces.Box(-1.0, 1.0, (self.task.dof,), dtype=np.float32) for a in self.possible_agents}
        for k, a in enumerate(self.possible_agents):  # distinct spaces: each agent's sampling is its own
            self._obs_spaces[a] = spaces.Box(-np.inf, np.inf, (self.task.obs_dim,), dtype=np.float32)
            self._act_spaces[a].seed(k)

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self._act_spaces[agent]

    def _obs(self) -> dict[str, NDArray[np.float32]]:
        obs = self.fleets.observe()[0].astype(np.float32)
        return {a: obs[i] for i, a in enumerate(self.possible_agents) if a in self.agents}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._base, self._episode[:] = int(seed), 0
        else:
            self._episode += 1
        self._start(np.array([0]))
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {} for a in self.agents}

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool], dict[str, Any]]:
        if not self.agents:
            raise ShoalError("step after the episode ended: call reset() first")
        f, d = self.fleets, self.task.dof
        unknown = sorted(set(actions) - set(self.possible_agents))
        if unknown:
            raise ShoalError(f"actions: unknown agent {unknown[0]!r}; the agents are {', '.join(self.possible_agents)}")
        a = np.zeros((1, self.task.n_agents, d))
        for i, name in enumerate(self.possible_agents):
            if name in actions:
                a[0, i] = _actions(actions[name], (d,))
        f.step(a, np.ones(1, dtype=bool))
        r = f.reward()[0]
        done_term = bool(f.diverged[0])
        done_trunc = bool(f.k[0] >= self.task.steps) and not done_term
        obs = self._obs()
        names = list(self.agents)
        rewards = {a: float(r[i]) for i, a in enumerate(self.possible_agents) if a in names}
        terms = dict.fromkeys(names, done_term)
        truncs = dict.fromkeys(names, done_trunc)
        infos: dict[str, Any] = {a: {} for a in names}
        if done_term or done_trunc:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def state(self) -> NDArray[np.float32]:
        """The whole fleet's observation, flattened (a centralised critic's input)."""
        return self.fleets.observe()[0].astype(np.float32).ravel()
