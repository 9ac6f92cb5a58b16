"""Many episodes of a thruster formation's task advanced together (the 6-DOF counterpart of :mod:`shoal.rl.fleets`).

:class:`ThrusterFleets` holds ``B`` environments, each one run of the scenario's formation
(:class:`shoal.study.thruster_formation.FormationStepper`: the cooperative 6-DOF law, the allocation, the
thruster bank with its faults, the computed diagnosis and the reallocation, the hull in the current by RK4,
the acoustic network where the scenario has one).  An env step gives every active environment's demand its
action (a body force), then advances it ``steps_per_action`` steps.  Every episode is drawn from its own
seed (:func:`shoal.rl.fleets.episode_seed`), so the same seed gives the same episode whatever runs beside it.
Observation and reward are numpy over ``(environments, agents)``; the runs step one environment at a time.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal import sim
from shoal.models import fossen6 as f6
from shoal.rl.fleets import held_messages
from shoal.rl.shared import between, range_draws, start_draw, wrapped6
from shoal.rl.stepper_fleets import StepperFleets
from shoal.rl.task6 import Task6
from shoal.study.thruster_formation import FormationStepper, ThrusterFormation

FloatArray = NDArray[np.float64]

__all__ = ["ThrusterFleets", "draw_values6", "episode_formation"]

#: The ``[rl.randomize]`` ranges drawn as one number each, and the episode value each sets (:func:`episode_formation`).
_RANGES = {"loss": "network.default.loss", "current_speed": "current.speed", "current_direction": "current.direction"}
#: The signals kept per environment after every step: (B, N, 6) each, the leader's pose (B, 6).
_SIGNALS = ("eta", "nu", "demand", "z1d", "z1d_dot")


def draw_values6(task: Task6, rng: np.random.Generator) -> dict[str, Any]:
    """The values of one episode (:func:`episode_formation` reads them), drawn from ``rng`` as ``[rl.randomize]`` says."""
    rnd, spec = task.section.randomize, task.spec
    out: dict[str, Any] = {}
    eta0 = start_draw(rng, rnd, spec.initial, 5)
    if eta0 is not None:
        out["eta0"] = eta0
    for j, (_, fault) in enumerate(spec.faults):
        if rnd.fault_onset:
            out[f"faults[{j}].onset"] = between(rng, rnd.fault_onset)
        if rnd.fault_severity and fault.kind == "loe":
            out[f"faults[{j}].severity"] = between(rng, rnd.fault_severity)
    out.update(range_draws(rng, rnd, _RANGES))
    return out


def episode_formation(task: Task6, values: dict[str, Any], seed: int) -> ThrusterFormation:
    """The formation of one episode: the task's with the drawn ``values``, the network's draws seeded by ``seed``."""
    spec = task.spec
    changes: dict[str, Any] = {}
    if "eta0" in values:
        changes["initial"] = np.array(values["eta0"], dtype=float).reshape(spec.initial.shape)
    faults = []
    for j, (agent, fault) in enumerate(spec.faults):
        onset = float(values.get(f"faults[{j}].onset", fault.onset))
        severity = float(values.get(f"faults[{j}].severity", fault.severity))
        faults.append((agent, dataclasses.replace(fault, onset=onset, severity=severity)))
    changes["faults"] = tuple(faults)
    speed, direction = spec.current
    changes["current"] = (float(values.get("current.speed", speed)), float(values.get("current.direction", direction)))
    net = spec.network
    if net is not None and not net.is_ideal:
        default = net.default
        if "network.default.loss" in values:
            default = dataclasses.replace(default, loss=float(values["network.default.loss"]))
        changes["network"] = dataclasses.replace(net, default=default, seed=int(seed))
    return dataclasses.replace(spec, **changes)


class ThrusterFleets(StepperFleets[FormationStepper]):
    """``num_envs`` episodes of a thruster formation's ``task``, advanced one env step at a time (module docstring)."""

    task: Task6

    def __init__(self, task: Task6, num_envs: int) -> None:
        super().__init__(task, num_envs, 6)
        B, n = self.B, self.n
        self.sig = {name: np.zeros((B, n, 6)) for name in _SIGNALS}
        self.sig["leader"] = np.zeros((B, 6))
        self.sigma = task.spec.sigma()

    def _draw(self, rng: np.random.Generator) -> dict[str, Any]:
        return draw_values6(self.task, rng)

    def _new_run(self, values: dict[str, Any], seed: int) -> FormationStepper:
        task = self.task
        return FormationStepper(episode_formation(task, values, seed), task.scheme, task.reallocate)

    def _started(self, b: int, run: FormationStepper) -> None:
        self._take(b, run)

    def _one_step(self, b: int, run: FormationStepper, action: FloatArray, replace: bool) -> bool:
        run.act(action, replace=replace)
        run.advance()
        self._take(b, run)
        return True

    def _positions(self) -> FloatArray:
        return self.sig["eta"][:, :, 0:3]

    def _take(self, b: int, run: FormationStepper) -> None:
        sig = self.sig
        sig["eta"][b], sig["nu"][b], sig["demand"][b] = run.eta, run.nu, run.demand
        sig["z1d"][b], sig["z1d_dot"][b], sig["leader"][b] = run.z1d, run.z1d_dot, run.leader

    # ------------------------------------------------------------------ observation and reward
    def _item(self, item: str) -> list[FloatArray]:
        sig = self.sig
        eta, nu = sig["eta"], sig["nu"]
        if item in ("state", "estimate"):  # no sensors: the estimate is the state
            return [wrapped6(eta), nu]
        if item == "error":
            return [wrapped6(eta - sig["z1d"]), earth_rate6(eta, nu) - sig["z1d_dot"]]
        return [self._formation_error()]  # formation_error

    def _formation_distance(self) -> FloatArray:
        """The 3-D distance to the formation point (m)."""
        return np.asarray(np.linalg.norm(self._formation_error()[:, :, 0:3], axis=2))

    def _effort(self) -> FloatArray:
        """The squared demanded body force."""
        tau = np.nan_to_num(self.sig["demand"], nan=0.0)
        return np.asarray(np.einsum("bnd,bnd->bn", tau, tau))

    def _formation_error(self) -> FloatArray:
        return wrapped6(self.sig["eta"] - self.sig["leader"][:, None, :] - self.sigma[None, :, :])

    def _neighbours(self) -> FloatArray:
        """Every in-neighbour's last message relative to the own pose, and its age (B, N, K 7): on the ideal network the
        neighbour's pose now (age 0), on the scenario's network what the receiver holds on the scheme's first channel."""
        nb = self.task.neighbours
        k = nb.shape[1]
        eta = self.sig["eta"]
        valid = nb >= 0
        idx = np.where(valid, nb, 0)
        rel = eta[:, idx, :] - eta[:, :, None, :]
        age = np.zeros((self.B, self.n, k, 1))
        for b, run in enumerate(self.runs):
            held = None if run is None else run.held()
            got = None if held is None or run is None else held_messages(sim.Received(*held), run.t, nb, 6)
            if got is not None:
                rel[b] = got[0] - eta[b][:, None, :]
                age[b, :, :, 0] = got[1]
        rel = wrapped6(rel)
        out = np.concatenate([np.where(valid[None, :, :, None], rel, 0.0), np.where(valid[None, :, :, None], age, 0.0)],
                             axis=3)  # fmt: skip
        return out.reshape(self.B, self.n, k * 7)


def earth_rate6(eta: FloatArray, nu: FloatArray) -> FloatArray:
    """``eta_dot = J(Theta) nu`` of 6-DOF poses and body velocities (..., 6) (:func:`shoal.models.fossen6.euler_kinematics`)."""
    rate = f6.euler_kinematics(tuple(np.moveaxis(eta, -1, 0)), tuple(np.moveaxis(nu, -1, 0)))
    return np.stack([np.broadcast_to(np.asarray(x, dtype=float), eta.shape[:-1]) for x in rate], axis=-1)
