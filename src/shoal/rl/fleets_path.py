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

from shoal import sim
from shoal.rl.fleets import held_messages, neighbour_links
from shoal.rl.shared import between, range_draws, start_draw, wrap, wrapped6
from shoal.rl.stepper_fleets import StepperFleets
from shoal.rl.task_path import TaskPath
from shoal.scenarios.path_section import PathFollowingScenario
from shoal.study.path_following import PathStep, PathStepper, corrected, initial_poses
from shoal.study.path_sweep import seed_keys, with_values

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
    dotted = {k: v for k, v in values.items() if k != "eta0"} | dict.fromkeys(seed_keys(sc), int(seed))
    return with_values(sc, dotted)


#: Columns of a guidance output row (:class:`shoal.models.guidance.GuidanceOutput`'s fields).
_PSI_D, _Z_D, _CROSS = 0, 2, 4


def _rows(outs: list[Any]) -> FloatArray:
    """Guidance outputs as rows of their fields (the numpy engine's, as the compiled one's rows)."""
    return np.array([tuple(o) for o in outs], dtype=float)


class PathFleets(StepperFleets[PathStepper]):
    """``num_envs`` episodes of a path-following fleet's ``task``, advanced one env step at a time (module docstring)."""

    task: TaskPath

    def __init__(self, task: TaskPath, num_envs: int) -> None:
        super().__init__(task, num_envs, 3)
        B, n = self.B, self.n
        self.now: list[PathStep | None] = [None] * B
        self.sig: dict[str, FloatArray] = {name: np.zeros((B, n, 6)) for name in ("eta", "nu", "eta_seen", "nu_seen")}
        self.sig |= {name: np.zeros((B, n)) for name in ("cross", "depth", "heading", "surge", "progress", "true_cross",
                                                           "true_depth", "true_progress")}  # fmt: skip
        self.sig["leader"] = np.zeros(B)
        self.sig["command"] = np.zeros((B, n, 3))
        #: per environment, its run and the links of its in-neighbours' messages (a run's network keeps its links)
        self._links: list[tuple[PathStepper, NDArray[np.int64]] | None] = [None] * B

    def _draw(self, rng: np.random.Generator) -> dict[str, Any]:
        return draw_values_path(self.task, rng)

    def _new_run(self, values: dict[str, Any], seed: int) -> PathStepper:
        eta0 = None if "eta0" not in values else np.asarray(values["eta0"], dtype=float)
        return PathStepper(episode_scenario(self.task, values, seed), eta0)

    def _started(self, b: int, run: PathStepper) -> None:
        self._begin(b, run)

    def _one_step(self, b: int, run: PathStepper, action: FloatArray, replace: bool) -> bool:
        now = self.now[b]
        if now is None or run.k >= run.n_steps:
            return False
        cmds = corrected(now.cmds, action, replace)
        self.sig["command"][b] = cmds
        run.finish(cmds)
        self._begin(b, run)
        return True

    def _positions(self) -> FloatArray:
        return self.sig["eta"][:, :, 0:3]

    def _begin(self, b: int, run: PathStepper) -> PathStep:
        """The guidance of the run's step now (at the true positions too), kept as environment ``b``'s signals."""
        st = run.begin(record=True)
        self.now[b] = st
        fl, sig, smp = run.fl, self.sig, st.smp
        sig["eta"][b], sig["nu"][b] = fl.eta, fl.nu
        if smp.rows.shape[0]:  # the compiled guidance's rows (psi_d, theta_d, z_d, along, cross, ...) and what it read
            sig["eta_seen"][b], sig["nu_seen"][b] = smp.seen_eta, smp.seen_nu
            out = smp.rows
        else:
            sig["eta_seen"][b], sig["nu_seen"][b] = fl.seen_eta, fl.seen_nu
            out = _rows(smp.out)
        true = out if smp.true_out is smp.out else _rows(smp.true_out)
        seen = sig["eta_seen"][b]
        sig["cross"][b] = out[:, _CROSS]
        sig["depth"][b] = seen[:, 2] - out[:, _Z_D]
        sig["heading"][b] = wrap(seen[:, 5] - out[:, _PSI_D])
        sig["surge"][b] = sig["nu_seen"][b][:, 0] - st.u_d
        sig["progress"][b] = smp.s - st.s0
        sig["true_cross"][b] = true[:, _CROSS]
        sig["true_depth"][b] = sig["eta"][b][:, 2] - true[:, _Z_D]
        sig["true_progress"][b] = smp.true_s - st.s0
        sig["leader"][b] = st.s0
        return st

    # ------------------------------------------------------------------ observation and reward
    def _item(self, item: str) -> list[FloatArray]:
        sig = self.sig
        if item == "state":
            return [wrapped6(sig["eta"]), sig["nu"]]
        if item == "estimate":
            return [wrapped6(sig["eta_seen"]), sig["nu_seen"]]
        if item == "error":
            return [np.stack([sig["cross"], sig["depth"], sig["heading"], sig["surge"]], axis=2)]
        return [sig["progress"][:, :, None]]  # formation_error

    def _formation_distance(self) -> FloatArray:
        """The distance to the vehicle's point of the formation: the true cross-track, depth and progress errors."""
        sig = self.sig
        return np.asarray(np.sqrt(sig["true_cross"] ** 2 + sig["true_depth"] ** 2 + sig["true_progress"] ** 2))

    def _effort(self) -> FloatArray:
        """The commands over the autopilots' limits, squared."""
        return np.asarray(np.sum((self.sig["command"] / self.task.limits) ** 2, axis=2))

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
            got = None
            if held is not None:
                cached = self._links[b]
                if cached is None or cached[0] is not run:
                    cached = self._links[b] = (run, neighbour_links(held[0], held[1], nb))
                got = held_messages(sim.Received(*held), run.t, nb, 1, cached[1])
            if got is None:  # no network: the neighbours' progress now
                out[b, :, :, 0] = np.where(valid, own[np.where(valid, nb, 0)] - own[:, None], 0.0)
                continue
            msg, age, ok = got
            out[b, :, :, 0] = np.where(ok, msg[:, :, 0] - own[:, None], 0.0)
            out[b, :, :, 1] = age
        return out.reshape(self.B, self.n, 2 * k)
