"""Many episodes of a path-following fleet's task advanced together (the REMUS counterpart of :mod:`shoal.rl.fleets`).

:class:`PathFleets` holds ``B`` environments, each one run of the scenario
(:class:`shoal.study.path_following.PathStepper`: guidance, autopilots, coordination over the network,
faults, FDI and the fault-tolerant reconfiguration, navigation where the vehicles have sensors).  An env
step corrects every active environment's actuator commands by its action, steps it ``steps_per_action``
steps, then computes the next step's guidance (what the vehicles observe).  Every episode is drawn from
its own seed (:func:`shoal.rl.fleets.episode_seed`): its draws, the network's and the sensors' seeds.
Observation and reward are numpy over ``(environments, agents)``; the runs step one environment at a time.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ShoalError
from shoal.rl.fleets import Episode
from shoal.rl.shared import between, range_draws, start_draw, wrap, wrapped6
from shoal.rl.task_path import TaskPath
from shoal.scenarios.path_section import PathFollowingScenario
from shoal.study.path_following import PathStep, PathStepper, initial_poses
from shoal.study.path_sweep import with_values

FloatArray = NDArray[np.float64]

__all__ = ["PathFleets", "draw_values_path", "episode_scenario"]

#: The ``[rl.randomize]`` ranges drawn as one number each, and the scenario's dotted key each sets.
_RANGES = {"loss": "network.loss"}


def draw_values_path(task: TaskPath, rng: np.random.Generator) -> dict[str, Any]:
    """The values of one episode (:func:`episode_scenario` reads them), drawn from ``rng`` as ``[rl.randomize]`` says:
    dotted keys of the scenario file, and ``eta0`` (the start, N x 6) where it is drawn."""
    rnd, sc = task.section.randomize, task.scenario
    out: dict[str, Any] = {}
    eta0 = start_draw(rng, rnd, initial_poses(sc), 5)
    if eta0 is not None:
        out["eta0"] = eta0
    for j, fault in enumerate(sc.faults):
        if rnd.fault_onset:
            out[f"path_following.faults[{j}].onset"] = between(rng, rnd.fault_onset)
        if rnd.fault_severity and fault.actuator == "propeller":
            out[f"path_following.faults[{j}].severity"] = between(rng, rnd.fault_severity)
    out.update(range_draws(rng, rnd, _RANGES))
    if rnd.current_speed or rnd.current_direction:
        speed = between(rng, rnd.current_speed) if rnd.current_speed else sc.current[0]
        direction = math.degrees(between(rng, rnd.current_direction)) if rnd.current_direction else sc.current[1]
        out["path_following.current"] = [speed, direction]
    return out


def episode_scenario(task: TaskPath, values: dict[str, Any], seed: int) -> PathFollowingScenario:
    """The scenario of one episode: the task's with the drawn ``values``, the network's and the sensors' draws
    seeded by ``seed``."""
    sc = task.scenario
    dotted = {k: v for k, v in values.items() if k != "eta0"}
    if not sc.network.is_ideal:
        dotted["network.seed"] = int(seed)
    if sc.navigation is not None:
        dotted["path_following.sensing_seed"] = int(seed)
    return with_values(sc, dotted)


class PathFleets:
    """``num_envs`` episodes of a path-following fleet's ``task``, advanced one env step at a time (module docstring)."""

    def __init__(self, task: TaskPath, num_envs: int) -> None:
        self.task = task
        self.B, self.n, self.d = int(num_envs), task.n_agents, 3
        self.runs: list[PathStepper | None] = [None] * self.B
        self.now: list[PathStep | None] = [None] * self.B
        self.k = np.zeros(self.B, dtype=np.int64)
        self.diverged = np.zeros(self.B, dtype=bool)
        self.episodes: list[Episode | None] = [None] * self.B
        self.record = False
        self.options: dict[str, Any] = {}
        self.compiled = False  # observation and reward in numpy
        B, n = self.B, self.n
        self.sig: dict[str, FloatArray] = {name: np.zeros((B, n, 6)) for name in ("eta", "nu", "eta_seen", "nu_seen")}
        self.sig |= {name: np.zeros((B, n)) for name in ("cross", "depth", "heading", "surge", "progress", "true_cross",
                                                           "true_depth", "true_progress")}  # fmt: skip
        self.sig["leader"] = np.zeros(B)
        self.sig["command"] = np.zeros((B, n, 3))

    # ------------------------------------------------------------------ episodes
    def start(self, envs: NDArray[np.int64], seeds: list[int], values: list[dict[str, Any]] | None = None) -> None:
        """Start a new episode in every environment of ``envs`` (their seeds ``seeds``)."""
        task = self.task
        if values is None:
            values = [draw_values_path(task, np.random.default_rng(s)) for s in seeds]
        for b, s, v in zip(np.asarray(envs, dtype=np.int64), seeds, values, strict=True):
            sc = episode_scenario(task, v, int(s))
            run = PathStepper(sc, None if "eta0" not in v else np.asarray(v["eta0"], dtype=float))
            self.runs[int(b)] = run
            self.k[b], self.diverged[b] = 0, False
            self.episodes[int(b)] = Episode(int(s), v, task=dict(self.options))
            self._begin(int(b), run)

    def step(self, action: FloatArray, active: NDArray[np.bool_]) -> None:
        """One env step of every ``active`` environment with ``action`` (B, N, 3) in [-1, 1] (clipped here)."""
        task = self.task
        delta = np.clip(action, -1.0, 1.0) * task.scale
        replace = task.section.action == "force"
        for b in np.flatnonzero(active):
            run, now = self.runs[int(b)], self.now[int(b)]
            if run is None or now is None or self.diverged[b]:
                continue
            try:
                for _ in range(task.section.steps_per_action):
                    if run.k >= run.n_steps:
                        break
                    base = np.zeros((self.n, 3)) if replace else np.asarray(now.cmds, dtype=float)
                    cmds = base + delta[b]
                    self.sig["command"][b] = cmds
                    run.finish([(float(c[0]), float(c[1]), float(c[2])) for c in cmds])
                    now = self._begin(int(b), run)
            except ShoalError:  # a vehicle or a navigation filter diverged
                self.diverged[b] = True
        self.k[active] += 1
        if self.record:
            for b in np.flatnonzero(active):
                ep = self.episodes[int(b)]
                if ep is not None:
                    ep.actions.append(np.array(action[b], dtype=np.float64))

    def _begin(self, b: int, run: PathStepper) -> PathStep:
        """The guidance of the run's step now (at the true positions too), kept as environment ``b``'s signals."""
        st = run.begin(record=True)
        self.now[b] = st
        fl, sig, smp = run.fl, self.sig, st.smp
        sig["eta"][b], sig["nu"][b] = np.array(fl.eta), np.array(fl.nu)
        sig["eta_seen"][b], sig["nu_seen"][b] = np.array(fl.seen_eta), np.array(fl.seen_nu)
        seen = sig["eta_seen"][b]
        sig["cross"][b] = [o.cross for o in smp.out]
        sig["depth"][b] = seen[:, 2] - np.array([o.z_d for o in smp.out])
        sig["heading"][b] = wrap(seen[:, 5] - np.array([o.psi_d for o in smp.out]))
        sig["surge"][b] = sig["nu_seen"][b][:, 0] - st.u_d
        sig["progress"][b] = smp.s - st.s0
        sig["true_cross"][b] = [o.cross for o in smp.true_out]
        sig["true_depth"][b] = sig["eta"][b][:, 2] - np.array([o.z_d for o in smp.true_out])
        sig["true_progress"][b] = smp.true_s - st.s0
        sig["leader"][b] = st.s0
        return st

    # ------------------------------------------------------------------ observation and reward
    def observe(self) -> FloatArray:
        """The observation of every agent of every environment (B, N, obs_dim), float64."""
        sig = self.sig
        parts: list[FloatArray] = []
        for item in self.task.section.observation:
            if item == "state":
                parts += [wrapped6(sig["eta"]), sig["nu"]]
            elif item == "estimate":
                parts += [wrapped6(sig["eta_seen"]), sig["nu_seen"]]
            elif item == "error":
                parts.append(np.stack([sig["cross"], sig["depth"], sig["heading"], sig["surge"]], axis=2))
            elif item == "formation_error":
                parts.append(sig["progress"][:, :, None])
            elif item == "neighbours":
                parts.append(self._neighbours())
            else:  # time
                parts.append(np.broadcast_to((self.k / self.task.steps)[:, None, None], (self.B, self.n, 1)))
        return np.nan_to_num(np.concatenate(parts, axis=2), nan=0.0, posinf=0.0, neginf=0.0)

    def reward(self) -> FloatArray:
        """The reward of every agent (B, N) for the step just taken: minus the weighted distance to the vehicle's
        point of the formation (true cross-track, depth and progress errors), the commands over their limits squared,
        the collisions and the divergence."""
        w, sig = self.task.section.reward, self.sig
        err = np.sqrt(sig["true_cross"] ** 2 + sig["true_depth"] ** 2 + sig["true_progress"] ** 2)
        effort = np.sum((sig["command"] / self.task.limits) ** 2, axis=2)
        r = -w.formation * np.nan_to_num(err, nan=0.0) - w.effort * np.nan_to_num(effort, nan=0.0)
        r -= w.collision * self.collisions()
        r -= w.divergence * self.diverged[:, None]
        return np.asarray(r)

    def collisions(self) -> FloatArray:
        """1 for every vehicle closer (in 3-D) to another than the sum of their radii (B, N)."""
        p = self.sig["eta"][:, :, 0:3]
        gap = p[:, :, None, :] - p[:, None, :, :]
        reach = self.task.radius[:, None] + self.task.radius[None, :]
        near = np.einsum("bijk,bijk->bij", gap, gap) < reach * reach
        near[:, np.arange(self.n), np.arange(self.n)] = False
        return np.asarray(near.any(axis=2), dtype=float)

    def _neighbours(self) -> FloatArray:
        """Every in-neighbour's path variable as last received, relative to the own, and its age (B, N, K 2): on the
        ideal network the neighbour's progress now (age 0); on the scenario's network what the receiver holds
        (0 and 0 until its first message)."""
        nb = self.task.neighbours
        k = nb.shape[1]
        valid = nb >= 0
        out = np.zeros((self.B, self.n, k, 2))
        for b, run in enumerate(self.runs):
            now = self.now[b]
            if run is None or now is None:
                continue
            own = now.smp.s
            held = run.held()
            if held is None:
                out[b, :, :, 0] = np.where(valid, own[np.where(valid, nb, 0)] - own[:, None], 0.0)
                continue
            sender, receiver, value, sent_at, has = held
            table = np.full((self.n + 1, self.n), -1, dtype=np.int64)
            table[sender, receiver] = np.arange(sender.size)
            links = np.where(valid, table[np.where(valid, nb, 0), np.arange(self.n)[:, None]], -1)
            ok = links >= 0
            ok[ok] = has[links[ok]]
            safe = np.where(ok, links, 0)
            out[b, :, :, 0] = np.where(ok, value[safe, 0] - own[:, None], 0.0)
            out[b, :, :, 1] = np.where(ok, run.t - sent_at[safe], 0.0)
        return out.reshape(self.B, self.n, 2 * k)
