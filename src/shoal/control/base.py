"""The small protocol every fleet controller implements, and the block contract.

A controller is immutable.  Its evolving internal state (consensus-generated
desired trajectories, filter states, velocity estimates) is an explicit
array ``xc`` of shape (N, n_states) that the simulator integrates together
with the plant, so a run is fully described by its state vector.

A controller that also implements :class:`CompiledBlock` (a ``kernel_spec()``
returning a :class:`KernelSpec`: a per-agent ``step`` function, its frozen
parameters, its number of states and its neighbour message :class:`Channel` s)
runs in the compiled scalar engine without the engine knowing its type
(:mod:`shoal.sim.engines.blocks`); :func:`evaluate_block` is the same law on numpy arrays.
See docs/blocks.md.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import (
    Channel,
    ChannelLeader,
    CompiledBlock,
    Controller,
    ControlOutput,
    KernelSpec,
    channel_name,
    evaluate_block,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "SCHEME_IDS",
    "Channel",
    "ChannelLeader",
    "CompiledBlock",
    "ControlOutput",
    "Controller",
    "InitialDesired",
    "KernelSpec",
    "SchemeId",
    "channel_name",
    "evaluate_block",
    "initial_desired",
]

SchemeId = Literal[
    "centralized",
    "decentralized",
    "semi_states",
    "semi_desired",
    "md_centralized",
    "md_decentralized",
    "md_semi",
]

SCHEME_IDS: tuple[str, ...] = get_args(SchemeId)

InitialDesired = Literal["formation", "state", "zero"]


def initial_desired(mode: InitialDesired, eta0: FloatArray, sigma: FloatArray, leader_p: FloatArray) -> FloatArray:
    """Initial desired trajectory z1d(0) (a choice the thesis leaves open).

    ``"formation"``: the formation point ``z0(0) + sigma_i``; ``"state"``: the
    agent's own initial pose; ``"zero"``: the origin.
    """
    if mode == "formation":
        return leader_p[None, :] + sigma
    if mode == "state":
        return np.array(eta0, dtype=float)
    return np.zeros_like(eta0)
