"""Which fleets step a task: :class:`~shoal.rl.fleets.Fleets` (the step function, 3-DOF fleets) or
:class:`~shoal.rl.fleets6.ThrusterFleets` (6-DOF thruster formations)."""

from __future__ import annotations

from typing import TypeAlias

from shoal.rl.fleets import Fleets
from shoal.rl.fleets6 import ThrusterFleets
from shoal.rl.task import Task
from shoal.rl.task6 import Task6

__all__ = ["EnvFleets", "make_fleets"]

#: What the environments step: both have ``start``, ``step``, ``observe``, ``reward``, ``collisions``, ``k``,
#: ``diverged``, ``episodes``, ``record`` and ``options``.
EnvFleets: TypeAlias = Fleets | ThrusterFleets


def make_fleets(task: Task | Task6, num_envs: int) -> EnvFleets:
    """``num_envs`` environments of ``task``, on the fleets that step its kind of scenario."""
    if isinstance(task, Task6):
        return ThrusterFleets(task, num_envs)
    return Fleets(task, num_envs)
