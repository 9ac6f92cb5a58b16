"""A recorded episode stepped again: its rewards (:func:`replay`) or its run as a :class:`~shoal.sim.result.Result`
(:func:`replay_result`, what ``shoal run SCENARIO --actions EPISODE.json`` writes)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal import sim
from shoal.api import Scenario
from shoal.errors import ShoalError
from shoal.rl.backend import make_fleets
from shoal.rl.fleets import Episode
from shoal.rl.task import AnyTask, Task, make_task
from shoal.rl.task6 import Task6
from shoal.rl.task_path import TaskPath
from shoal.sim import numpy_stepper
from shoal.sim.integrators import ExplicitRK
from shoal.sim.result import Result
from shoal.sim.stepping import _reseeded

FloatArray = NDArray[np.float64]

__all__ = ["episode_file", "replay", "replay_formation", "replay_path", "replay_result"]


def _task(scenario: Any, episode: Episode, options: dict[str, Any]) -> AnyTask:
    return make_task(scenario, **{**episode.task, **options})


def _fleet_task(scenario: str | Scenario, episode: Episode, options: dict[str, Any]) -> Task:
    """The task of a fleet scenario (run by the step function); a thruster formation's episode is refused."""
    task = _task(scenario, episode, options)
    if isinstance(task, Task6):
        raise ShoalError("a thruster formation's episode: its run is shoal.rl.replay_formation's (or shoal run SCENARIO "
                         "--actions EPISODE.json)")  # fmt: skip
    if not isinstance(task, Task):
        raise ShoalError("a path-following fleet's episode: its run is shoal.rl.replay_path's (or shoal run SCENARIO "
                         "--actions EPISODE.json)")  # fmt: skip
    return task


def replay(scenario: str | Scenario, episode: Episode, **options: Any) -> tuple[FloatArray, FloatArray]:
    """Step ``episode`` again (its draws, its actions): the last observation (1, N, obs_dim) and the rewards (T, N).

    The task is the episode's own options with ``options`` over them (``engine=...``).
    """
    fleets = make_fleets(_task(scenario, episode, options), 1)
    fleets.start(np.array([0]), [episode.seed], [episode.values])
    rewards = []
    for a in episode.actions:
        fleets.step(np.asarray(a)[None], np.ones(1, dtype=bool))
        rewards.append(fleets.reward()[0])
    return fleets.observe(), np.array(rewards)


def replay_result(scenario: str | Scenario, episode: Episode, record_every: int = 1, **options: Any) -> Result:
    """The run of ``episode`` (numpy engine) recorded every ``record_every`` steps, as :func:`shoal.sim.simulate` records.

    Raises
    ------
    ShoalError
        An action of the wrong shape.
    """
    task = _fleet_task(scenario, episode, options)
    problem = _reseeded(sim.with_values(task.problem, episode.values), episode.seed)
    integ = problem.integrator
    assert isinstance(integ, ExplicitRK)
    run = numpy_stepper.start(problem, integ)
    rec = numpy_stepper.Recorder(problem, run.n_steps // record_every + 2, record_every)
    ctrl = numpy_stepper.controller_of(problem, run)
    shape = (task.n_agents, task.dof)
    spa = task.section.steps_per_action
    residual = task.section.action == "residual"

    def command(a: Any) -> numpy_stepper.Command:
        arr = np.asarray(a, dtype=float)
        if arr.shape != shape or not np.all(np.isfinite(arr)):
            raise ShoalError(f"episode action must be finite numbers of shape {shape}, got {arr.shape}")
        force = np.clip(arr, -1.0, 1.0) * task.scale
        return numpy_stepper.Residual(force) if residual else force

    cmds = [command(a) for a in episode.actions]
    rec.keep(numpy_stepper.signals(problem, run, ctrl, 0, cmds[0] if cmds else None))
    for cmd in cmds:
        numpy_stepper.steps(problem, integ, run, spa, float(problem.divergence_threshold), recorder=rec, command=cmd, ctrl=ctrl)
        if run.status != "ok":
            break
    meta = {**numpy_stepper.metadata(run, integ), "engine": "numpy", "engine_reason": "replay of a shoal.rl episode",
            "rl_episode": {"seed": episode.seed, "actions": len(episode.actions)}}  # fmt: skip
    return rec.result(run.status, run.t_diverged, run.message, meta)


def replay_formation(scenario: Any, episode: Episode, record_every: int = 1, **options: Any) -> tuple[Task6, Any]:
    """The run of a thruster formation's ``episode`` (its draws, its actions), recorded every ``record_every`` steps:
    ``(task, FormationRun)`` (:func:`shoal.study.thruster_formation.simulate_formation` with the actions' forces; what
    ``shoal run SCENARIO --actions EPISODE.json`` writes).

    Raises
    ------
    ShoalError
        A scenario that is not a thruster formation, or an action of the wrong shape.
    """
    from shoal.rl.fleets6 import episode_formation
    from shoal.study.thruster_formation import simulate_formation

    task = _task(scenario, episode, options)
    if not isinstance(task, Task6):
        raise ShoalError("replay_formation replays a thruster formation's episode; a fleet's is replay_result's")
    spec = episode_formation(task, episode.values, episode.seed)
    run = simulate_formation(spec, task.scheme, task.reallocate, record_every, _forces(task, episode),
                             replace=task.section.action == "force")  # fmt: skip
    return task, run


def _forces(task: Any, episode: Episode) -> list[FloatArray]:
    """The episode's actions as what they add per step: clipped, scaled, held ``steps_per_action`` steps each."""
    shape = (task.n_agents, task.dof)
    out: list[FloatArray] = []
    for a in episode.actions:
        arr = np.asarray(a, dtype=float)
        if arr.shape != shape or not np.all(np.isfinite(arr)):
            raise ShoalError(f"episode action must be finite numbers of shape {shape}, got {arr.shape}")
        out += [np.clip(arr, -1.0, 1.0) * task.scale] * task.section.steps_per_action
    return out


def replay_path(
    scenario: Any, episode: Episode, progress: Callable[[int, int], None] | None = None, **options: Any
) -> tuple[TaskPath, Any]:
    """The run of a path-following fleet's ``episode`` (its draws, its actions): ``(task, PathFollowingResult)``
    (:func:`shoal.study.path_following.run_path_following` with the actions' corrections; what ``shoal run SCENARIO
    --actions EPISODE.json`` writes), recorded every ``record_every`` steps of the scenario; ``progress(step, steps)``
    as :func:`~shoal.study.path_following.run_path_following` calls it.

    Raises
    ------
    ShoalError
        A scenario that is not a path-following one, or an action of the wrong shape.
    """
    from shoal.rl.fleets_path import episode_scenario
    from shoal.study.path_following import run_path_following

    task = _task(scenario, episode, options)
    if not isinstance(task, TaskPath):
        raise ShoalError("replay_path replays a path-following fleet's episode")
    values = episode.values
    eta0 = None if "eta0" not in values else np.asarray(values["eta0"], dtype=float)
    sc = episode_scenario(task, values, episode.seed)
    result = run_path_following(sc, progress, eta0=eta0, corrections=_forces(task, episode),
                                replace=task.section.action == "force")  # fmt: skip
    return task, result


def episode_file(path: str) -> Episode:
    """The episode recorded at ``path`` (``shoal run --actions PATH``); a file that is not one is a :class:`ShoalError`
    naming it."""
    import json

    try:
        return Episode.load(path)
    except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ShoalError(f"--actions {path}: not a shoal.rl episode file ({exc})") from None


def replay_runs(loaded: Any, runs: list[Any], path: str) -> tuple[list[Any], Any]:
    """For ``shoal run SCENARIO --actions PATH``: the run of the episode's (case, scheme) and the runner that replays it.

    Raises
    ------
    ShoalError
        An episode file that cannot be read, or a task whose run the scenario does not have.
    """
    import dataclasses
    import time

    from shoal.metrics.definitions import compute_metrics
    from shoal.study.runner import RunOutcome

    episode = episode_file(path)
    scen = Scenario(loaded)
    task = _fleet_task(scen, episode, {"engine": "numpy"})
    case = task.section.case if task.section.case is not None else scen.cases[0]
    scheme = task.section.scheme if task.section.scheme is not None else scen.schemes[0]
    chosen = [dataclasses.replace(r, problem=task.problem) for r in runs if r.case == case and r.scheme == scheme]
    if not chosen:
        raise ShoalError(f"--actions {path}: the scenario has no run of case {case!r} and scheme {scheme!r}")

    def runner(run: Any, progress: Any) -> Any:
        t0 = time.perf_counter()
        result = replay_result(scen, episode, run.record_every, engine="numpy")
        try:
            metrics = compute_metrics(result, run.metrics) if result.status == "ok" else {}
        except (ValueError, ShoalError):  # a steady-state window longer than the episode
            metrics = {}
        return RunOutcome(run.case, run.scheme, run.label, result, metrics, time.perf_counter() - t0, None, run.metrics)

    return chosen, runner
