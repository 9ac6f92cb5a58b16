"""Which fleets step a task: :class:`~shoal.rl.fleets.Fleets` (the step function, 3-DOF fleets),
:class:`~shoal.rl.fleets6.ThrusterFleets` (6-DOF thruster formations) or :class:`~shoal.rl.fleets_path.PathFleets`
(REMUS 100 path-following fleets)."""

from __future__ import annotations

from typing import TypeAlias

from shoal.rl.fleets import Fleets
from shoal.rl.fleets6 import ThrusterFleets
from shoal.rl.fleets_path import PathFleets
from shoal.rl.task import AnyTask
from shoal.rl.task6 import Task6
from shoal.rl.task_path import TaskPath

__all__ = ["EnvFleets", "make_fleets"]

#: What the environments step: both have ``start``, ``step``, ``observe``, ``reward``, ``collisions``, ``k``,
#: ``diverged``, ``episodes``, ``record`` and ``options``.
EnvFleets: TypeAlias = Fleets | ThrusterFleets | PathFleets


def make_fleets(task: AnyTask, num_envs: int) -> EnvFleets:
    """``num_envs`` environments of ``task``, on the fleets that step its kind of scenario."""
    if isinstance(task, Task6):
        return ThrusterFleets(task, num_envs)
    if isinstance(task, TaskPath):
        return PathFleets(task, num_envs)
    return Fleets(task, num_envs)
