"""The small protocol every fleet controller implements.

A controller is immutable.  Its evolving internal state (consensus-generated
desired trajectories, filter states, velocity estimates) is an explicit
array ``xc`` of shape (N, n_states) that the simulator integrates together
with the plant, so a run is fully described by its state vector.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, get_args

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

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


@dataclass(frozen=True)
class ControlOutput:
    """What a controller returns at one instant (arrays (N, 3) unless noted).

    Attributes
    ----------
    tau
        Commanded body-frame thrust tau_H (surge force, sway force, yaw moment).
    xc_dot
        Time derivative of the controller state, (N, n_states).
    z1d, z1d_dot
        The desired trajectory the agent tracks and its rate (earth frame).
    u
        The auxiliary, acceleration-level control of eq. (2.2.16).
    S2
        The second error surface (used by the fault-tolerant compensation).
    """

    tau: FloatArray
    xc_dot: FloatArray
    z1d: FloatArray
    z1d_dot: FloatArray
    u: FloatArray
    S2: FloatArray


class Controller(Protocol):
    """Protocol of a fleet controller."""

    @property
    def scheme(self) -> str:
        """Scheme id (one of SCHEME_IDS)."""
        ...

    @property
    def n_states(self) -> int:
        """Controller states per agent."""
        ...

    def initial_state(self, eta0: FloatArray, nu0: FloatArray, leader_p: FloatArray, leader_v: FloatArray) -> FloatArray:
        """Controller state at the initial time, (N, n_states)."""
        ...

    def control(
        self,
        eta: FloatArray,
        nu: FloatArray,
        xc: FloatArray,
        leader_p: FloatArray,
        leader_v: FloatArray,
        leader_a: FloatArray,
        t: float = 0.0,
    ) -> ControlOutput:
        """Evaluate the control law at time ``t`` (used by fault-tolerant laws)."""
        ...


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
