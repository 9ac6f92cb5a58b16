"""Learning environments on the step function: PettingZoo, Gymnasium (one fleet, many), docs/rl.md.

::

    import shoal.rl

    env = shoal.rl.parallel_env("thesis/3.7.2")               # PettingZoo ParallelEnv, one agent per vehicle
    venv = shoal.rl.vector_env("thesis/3.7.2", num_envs=1000)  # Gymnasium VectorEnv, (1000, 6, obs_dim)
    env = gymnasium.make("shoal/Formation-v0", scenario="comm/loss")   # registered on import of shoal.rl

The task (action, observation, reward, episode, randomisation) is the scenario's ``[rl]``
section, or the default task; any key of it may be given as an option.  Installs with the
``rl`` extra (``pip install 'shoal[rl]'``: Gymnasium and PettingZoo).
"""

from __future__ import annotations

from typing import Any

from shoal.api import Scenario
from shoal.errors import ShoalError

__all__ = [
    "ENV_ID",
    "Episode",
    "make_task",
    "parallel_env",
    "replay",
    "replay_formation",
    "replay_path",
    "replay_result",
    "task_diagram",
    "vector_env",
]

#: The id of the single-fleet Gymnasium environment.
ENV_ID = "shoal/Formation-v0"

try:
    import gymnasium as _gymnasium
    import pettingzoo as _pettingzoo  # noqa: F401 - the environments need both
except ImportError:  # pragma: no cover - the rl extra is not installed
    _HAVE = False
else:
    _HAVE = True
    if ENV_ID not in _gymnasium.registry:
        _gymnasium.register(id=ENV_ID, entry_point="shoal.rl.envs:FormationEnv")

from shoal.rl.blocks import task_diagram  # noqa: E402
from shoal.rl.fleets import Episode  # noqa: E402 - after the optional imports
from shoal.rl.replay import replay, replay_formation, replay_path, replay_result  # noqa: E402
from shoal.rl.task import make_task  # noqa: E402


def _need() -> None:
    if not _HAVE:
        raise ShoalError("shoal.rl needs Gymnasium and PettingZoo: pip install 'shoal[rl]' (or tools/install.py rl)")


def parallel_env(scenario: str | Scenario = "thesis/3.7.2", **options: Any) -> Any:
    """A PettingZoo ``ParallelEnv`` of one fleet of ``scenario`` (:class:`shoal.rl.envs.FormationParallelEnv`)."""
    _need()
    from shoal.rl.envs import FormationParallelEnv

    return FormationParallelEnv(scenario, **options)


def vector_env(scenario: str | Scenario = "thesis/3.7.2", num_envs: int = 1, **options: Any) -> Any:
    """A Gymnasium ``VectorEnv`` of ``num_envs`` fleets of ``scenario`` (:class:`shoal.rl.envs.FormationVectorEnv`)."""
    _need()
    from shoal.rl.envs import FormationVectorEnv

    return FormationVectorEnv(scenario, num_envs, **options)
