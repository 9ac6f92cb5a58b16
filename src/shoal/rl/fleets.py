"""Many episodes of one task advanced together: draws per episode, the step function, observation and reward.

:class:`Fleets` holds ``B`` environments.  Those that started their episode together form a
*cohort*, one :class:`shoal.sim.BatchState` advanced by one :func:`shoal.sim.advance` call per
env step (on the compiled engine, problems of one structure are stacked: one kernel call for
the cohort).  Every environment's episode is drawn from its own seed, so the same seed gives the
same episode whichever other environments run beside it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal import sim
from shoal.rl import kernels
from shoal.rl.shared import between, range_draws, start_draw, wrap
from shoal.rl.task import Task
from shoal.sim.problem import FleetProblem
from shoal.sim.stepping import _reseeded

FloatArray = NDArray[np.float64]

__all__ = ["Episode", "Fleets", "draw_values", "held_messages", "neighbour_links"]


@dataclass
class Episode:
    """What one environment's episode drew and did (enough to replay it: :func:`shoal.rl.replay`)."""

    seed: int
    values: dict[str, Any]
    actions: list[FloatArray] = field(default_factory=list)
    task: dict[str, Any] = field(default_factory=dict)  # the options of the task over the scenario's [rl]

    def save(self, path: str | Path) -> None:
        """Write the episode as JSON (seed, drawn values, actions), to :meth:`load` and :func:`shoal.rl.replay` later."""
        data = {
            "seed": self.seed,
            "values": {k: np.asarray(v).tolist() if isinstance(v, np.ndarray) else v for k, v in self.values.items()},
            "actions": [np.asarray(a).tolist() for a in self.actions],
            "task": self.task,
        }
        Path(path).write_text(json.dumps(data))

    @classmethod
    def load(cls, path: str | Path) -> Episode:
        """An episode written by :meth:`save`."""
        data = json.loads(Path(path).read_text())
        values = {k: np.asarray(v, dtype=float) if isinstance(v, list) else v for k, v in data["values"].items()}
        return cls(int(data["seed"]), values, [np.asarray(a, dtype=float) for a in data["actions"]], dict(data.get("task", {})))


#: The ``[rl.randomize]`` ranges drawn as one number each, and the problem's value each sets.
_RANGES = {
    "loss": "network.default.loss",
    "current_speed": "onboard.current.field.speed",
    "current_direction": "onboard.current.field.direction",
}


@dataclass
class _Cohort:
    envs: NDArray[np.int64]
    problems: list[FleetProblem]
    state: Any
    live: NDArray[np.bool_]


def draw_values(task: Task, rng: np.random.Generator) -> dict[str, Any]:
    """The values of one episode (:func:`shoal.sim.init`'s ``values``), drawn from ``rng`` as ``[rl.randomize]`` says."""
    rnd, p = task.section.randomize, task.problem
    out: dict[str, Any] = {}
    eta0 = start_draw(rng, rnd, p.eta0, 2 if np.shape(p.eta0)[1] == 3 else None)
    if eta0 is not None:
        out["eta0"] = eta0
    faults = getattr(p.actuator, "faults", ())
    onset, severity = [float(f.onset) for f in faults], [float(f.severity) for f in faults]
    for j in range(len(faults)):
        if rnd.fault_onset:
            onset[j] = out[f"actuator.faults[{j}].onset"] = between(rng, rnd.fault_onset)
        if rnd.fault_severity:
            severity[j] = out[f"actuator.faults[{j}].severity"] = between(rng, rnd.fault_severity)
    if rnd.fault_onset or rnd.fault_severity:  # the FDI model reports the drawn faults (as the scenario builds it)
        for link in task.fdi:
            out.update(link.values(onset, severity))
    out.update(range_draws(rng, rnd, _RANGES))
    return out


def episode_seed(base: int, env: int, episode: int) -> int:
    """The seed of episode ``episode`` of environment ``env`` under the reset seed ``base``."""
    return int(np.random.SeedSequence([int(base), int(env), int(episode)]).generate_state(1, dtype=np.uint32)[0])


class Fleets:
    """``num_envs`` episodes of ``task``, advanced one env step at a time (see the module docstring)."""

    def __init__(self, task: Task, num_envs: int) -> None:
        self.task = task
        self.B, self.n, self.d = int(num_envs), task.n_agents, task.dof
        B, n, d = self.B, self.n, self.d
        self.cohorts: list[_Cohort] = []
        self.owner = np.full(B, -1, dtype=np.int64)
        self.k = np.zeros(B, dtype=np.int64)  # env steps done in the episode
        self.diverged = np.zeros(B, dtype=bool)
        self.episodes: list[Episode | None] = [None] * B
        self.sig = {name: np.zeros((B, n, d)) for name in ("eta", "nu", "tau", "z1d", "z1d_dot")}
        self.sig["leader"] = np.zeros((B, d))
        self.record = False
        self.options: dict[str, Any] = {}  # the task's options, kept with every episode
        #: observation and reward computed by the compiled kernel (:mod:`shoal.rl.kernels`); False: numpy
        self.compiled = _numba_available()
        self._cache: tuple[FloatArray, FloatArray] | None = None

    # ------------------------------------------------------------------ episodes
    def start(self, envs: NDArray[np.int64], seeds: list[int], values: list[dict[str, Any]] | None = None) -> None:
        """Start a new episode in every environment of ``envs`` (their seeds ``seeds``); one new cohort."""
        envs = np.asarray(envs, dtype=np.int64)
        if envs.size == 0:
            return
        task = self.task
        if values is None:
            values = [draw_values(task, np.random.default_rng(s)) for s in seeds]
        probs = [_reseeded(sim.with_values(task.problem, v), s) for v, s in zip(values, seeds, strict=True)]
        state = sim.init(probs, engine=task.engine)
        for c in self.cohorts:  # these environments leave their old cohorts
            c.live &= ~np.isin(c.envs, envs)
        self.cohorts = [c for c in self.cohorts if c.live.any()]
        self.cohorts.append(_Cohort(envs, probs, state, np.ones(envs.size, dtype=bool)))
        self.k[envs] = 0
        self.diverged[envs] = False
        for b, s, v in zip(envs, seeds, values, strict=True):
            self.episodes[int(b)] = Episode(int(s), v, task=dict(self.options))
        assert state.outputs is not None
        self._take(envs, state.outputs, np.ones(envs.size, dtype=bool))

    def step(self, action: FloatArray, active: NDArray[np.bool_]) -> None:
        """One env step of every ``active`` environment with ``action`` (B, N, DOF) in [-1, 1] (clipped here)."""
        task = self.task
        force = np.clip(action, -1.0, 1.0) * task.scale
        spa = task.section.steps_per_action
        for c in self.cohorts:
            use = c.live & active[c.envs]
            if not use.any():
                continue
            sim.advance(c.problems, c.state, steps=spa, inputs={task.port: force[c.envs]})
            assert c.state.outputs is not None
            self._take(c.envs, c.state.outputs, use)
            gone = c.state.diverged & use
            self.diverged[c.envs[gone]] = True
        self.k[active] += 1
        self._cache = None
        if self.record:
            for b in np.flatnonzero(active):
                ep = self.episodes[int(b)]
                if ep is not None:
                    ep.actions.append(np.array(action[b], dtype=np.float64))

    def _take(self, envs: NDArray[np.int64], out: Any, use: NDArray[np.bool_]) -> None:
        """Keep the signals of the cohort's environments ``envs[use]``."""
        self._cache = None
        if use.all():
            for name, arr in self.sig.items():
                arr[envs] = getattr(out, name)
            return
        rows = envs[use]
        for name, arr in self.sig.items():
            arr[rows] = np.asarray(getattr(out, name))[use]

    # ------------------------------------------------------------------ observation and reward
    def observe(self) -> FloatArray:
        """The observation of every agent of every environment (B, N, obs_dim), float64 (compiled where
        :attr:`compiled`, with the reward in the same call; :meth:`observe_numpy` is the reference)."""
        return self._compiled()[0].copy() if self.compiled else self.observe_numpy()

    def reward(self) -> FloatArray:
        """The reward of every agent (B, N) for the step just taken (compiled where :attr:`compiled`;
        :meth:`reward_numpy` is the reference)."""
        return self._compiled()[1].copy() if self.compiled else self.reward_numpy()

    def _compiled(self) -> tuple[FloatArray, FloatArray]:
        """(observation, reward) of the signals now, one compiled call (kept until the signals change)."""
        if self._cache is None:
            task, sig = self.task, self.sig
            items = task.section.observation
            est = self._estimate() if "estimate" in items else (sig["eta"], sig["nu"])
            w = task.section.reward
            weights = np.array([w.formation, w.effort, w.divergence, w.collision], dtype=float)
            sigma = np.ascontiguousarray(task.problem.sigma, dtype=float)
            self._cache = kernels.observe_reward(
                sig, est, sigma, self.k / task.steps, kernels.item_codes(items), self._received(), task.radius, weights,
                self.diverged, task.obs_dim,
            )  # fmt: skip
        return self._cache

    def _received(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray]:
        """The neighbours' messages for the kernel: (in-neighbours (N, K), each environment's row or -1 (B,),
        messages (M, N, K, DOF), ages (M, N, K)); rows only for environments whose receivers hold messages."""
        nb = self.task.neighbours
        k = nb.shape[1]
        held = np.full(self.B, -1, dtype=np.int64)
        msgs, ages = [np.zeros((self.n, k, self.d))], [np.zeros((self.n, k))]
        if "neighbours" in self.task.section.observation and self.task.problem.has_network:
            for b, heard, t in self._heard():
                got = held_messages(heard, t, nb, self.d)
                if got is not None:
                    held[b] = len(msgs)
                    msgs.append(got[0])
                    ages.append(got[1])
        return nb, held, np.ascontiguousarray(np.stack(msgs)), np.ascontiguousarray(np.stack(ages))

    def observe_numpy(self) -> FloatArray:
        """The observation of every agent of every environment (B, N, obs_dim), float64, in numpy (the reference)."""
        task, sig = self.task, self.sig
        eta, nu = sig["eta"], sig["nu"]
        parts: list[FloatArray] = []
        for item in task.section.observation:
            if item in ("state", "estimate"):
                e, v = (eta, nu) if item == "state" else self._estimate()
                parts += [self._wrapped(e), v]
            elif item == "error":
                parts += [self._wrapped(eta - sig["z1d"]), kernels.earth_rate(eta, nu) - sig["z1d_dot"]]
            elif item == "formation_error":
                parts.append(self._formation_error())
            elif item == "neighbours":
                parts.append(self._neighbours())
            else:  # time
                parts.append(np.broadcast_to((self.k / task.steps)[:, None, None], (self.B, self.n, 1)))
        return np.nan_to_num(np.concatenate(parts, axis=2), nan=0.0, posinf=0.0, neginf=0.0)

    def reward_numpy(self) -> FloatArray:
        """The reward of every agent (B, N) for the step just taken, in numpy (the reference)."""
        w = self.task.section.reward
        fe = self._formation_error()
        err = np.sqrt(fe[:, :, 0] ** 2 + fe[:, :, 1] ** 2)
        tau = np.nan_to_num(self.sig["tau"], nan=0.0)
        r = -w.formation * np.nan_to_num(err, nan=0.0) - w.effort * np.einsum("bnd,bnd->bn", tau, tau)
        r -= w.collision * self.collisions()
        r -= w.divergence * self.diverged[:, None]
        return np.asarray(r)

    def collisions(self) -> FloatArray:
        """1 for every vehicle closer to another than the sum of their radii (B, N)."""
        x, y = self.sig["eta"][:, :, 0], self.sig["eta"][:, :, 1]
        dx = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        reach = self.task.radius[:, None] + self.task.radius[None, :]
        near = dx * dx + dy * dy < reach * reach
        near[:, np.arange(self.n), np.arange(self.n)] = False
        return np.asarray(near.any(axis=2), dtype=float)

    def _wrapped(self, e: FloatArray) -> FloatArray:
        if self.d != 3:
            return e
        out = e.copy()
        out[..., 2] = wrap(e[..., 2])
        return out

    def _formation_error(self) -> FloatArray:
        err = self.sig["eta"] - self.sig["leader"][:, None, :] - self.task.problem.sigma[None, :, :]
        return self._wrapped(err)

    def _runs(self) -> list[tuple[int, Any]]:
        """(env, its RunState) of every live environment run alone (not stacked)."""
        out = []
        for c in self.cohorts:
            for j, st in c.state.singles.items():
                if c.live[j]:
                    out.append((int(c.envs[j]), st))
        return out

    def _heard(self) -> list[tuple[int, sim.Received, float]]:
        """(env, what its receivers hold, its time) of every live environment whose run has a network (run
        alone or in the SIMD lanes: :func:`shoal.sim.received_each` of its batch)."""
        out = []
        for c in self.cohorts:
            t = c.state.outputs.t
            heard = sim.received_each(c.state)
            for j in np.flatnonzero(c.live):
                if (got := heard[j]) is not None:
                    out.append((int(c.envs[j]), got, float(t[j])))
        return out

    def _estimate(self) -> tuple[FloatArray, FloatArray]:
        """The pose and velocity as every vehicle's navigation has them (the true ones without sensing)."""
        eta, nu = self.sig["eta"].copy(), self.sig["nu"].copy()
        if not self.task.has_sensing:
            return eta, nu
        for b, st in self._runs():
            held = sim.estimate(st)
            if held is not None:
                eta[b], nu[b] = held
        return eta, nu

    def _neighbours(self) -> FloatArray:
        """Every in-neighbour's last message relative to the own pose, and its age (B, N, K (DOF + 1))."""
        nb = self.task.neighbours
        k = nb.shape[1]
        eta = self.sig["eta"]
        valid = nb >= 0
        idx = np.where(valid, nb, 0)
        rel = eta[:, idx, :] - eta[:, :, None, :]  # (B, N, K, DOF) the neighbours' current poses
        age = np.zeros((self.B, self.n, k, 1))
        if self.task.problem.has_network:
            for b, heard, t in self._heard():
                held = held_messages(heard, t, nb, self.d)
                if held is not None:
                    msg, a, _ = held
                    rel[b] = msg - eta[b][:, None, :]
                    age[b, :, :, 0] = a
        rel = self._wrapped(rel)
        out = np.concatenate([np.where(valid[None, :, :, None], rel, 0.0), np.where(valid[None, :, :, None], age, 0.0)],
                             axis=3)  # fmt: skip
        return out.reshape(self.B, self.n, k * (self.d + 1))


def neighbour_links(sender: NDArray[np.int64], receiver: NDArray[np.int64], nb: NDArray[np.int64]) -> NDArray[np.int64]:
    """The link carrying each receiver's messages from each of its in-neighbours ``nb`` (N, K; -1 for none), given
    the network's links by ``sender`` and ``receiver``: the same for every step of a run (what
    :func:`held_messages` takes as ``links`` to skip building it each step)."""
    n = nb.shape[0]
    table = np.full((n + 1, n), -1, dtype=np.int64)  # (sender, receiver) -> link
    table[sender, receiver] = np.arange(sender.size)
    out: NDArray[np.int64] = np.where(nb >= 0, table[np.where(nb >= 0, nb, 0), np.arange(n)[:, None]], -1)
    return out


def held_messages(
    held: sim.Received, t: float, nb: NDArray[np.int64], d: int, links: NDArray[np.int64] | None = None
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]] | None:
    """What each receiver holds from each in-neighbour on the network's first channel (``held`` at time
    ``t``): the first ``d`` numbers of the message (N, K, d), its age (N, K) and whether anything was
    received (N, K) (message and age 0 where not); None where the channel carries fewer than ``d``.
    ``links``: :func:`neighbour_links` of ``held``'s links, if the caller keeps it."""
    if held.value.shape[1] < d:
        return None
    if links is None:
        links = neighbour_links(held.sender, held.receiver, nb)
    ok = links >= 0
    ok[ok] = held.has[links[ok]]
    safe = np.where(ok, links, 0)
    msg = np.where(ok[:, :, None], held.value[safe, :d], 0.0)
    age = np.where(ok, t - held.sent_at[safe], 0.0)
    return msg, age, ok


def _numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    return True
