"""The user controller of ``examples/user-block``: PD tracking of the leader plus the formation offset.

Written to the block contract (docs/blocks.md): ``step`` is the law of one agent, the numpy
engine runs it vectorised (``evaluate_block``) and the compiled engine runs it in a generated
kernel.  The scenario names it with ``block = "pd_tracking.py:PDTracking"``; ``fleet`` and
``sigma`` are filled from the scenario, ``kp`` and ``kd`` from ``params``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from shoal.blocks import ControlOutput, KernelSpec, evaluate_block
from shoal.models import dsc, fossen3
from shoal.models.fossen3 import Fossen3
from shoal.vehicles import FleetModel


class PDParams(NamedTuple):
    """The block's parameters: gains, this agent's offset sigma_i, its vehicle model."""

    kp: Any
    kd: Any
    s0: Any
    s1: Any
    s2: Any
    model: Fossen3


def pd_step(p: PDParams, t: Any, c: Any, s: Any, eta: Any, nu: Any, xc: Any, e: Any, lp: Any, lv: Any, la: Any) -> Any:
    """tau = M (R^T (a_ref - Kp e - Kd e_dot) - R^T R_dot nu) + C nu + D nu, tracking leader + sigma_i."""
    v0, v1, v2 = fossen3.to_earth(c, s, nu[0], nu[1], nu[2])
    zd = (lp[0] + p.s0, lp[1] + p.s1, lp[2] + p.s2)
    u0 = la[0] - p.kp * (eta[0] - zd[0]) - p.kd * (v0 - lv[0])
    u1 = la[1] - p.kp * (eta[1] - zd[1]) - p.kd * (v1 - lv[1])
    u2 = la[2] - p.kp * (eta[2] - zd[2]) - p.kd * (v2 - lv[2])
    a0, a1, a2 = dsc.body_command(c, s, nu[0], nu[1], nu[2], u0, u1, u2)
    tau = fossen3.inverse_dynamics(p.model, nu[0], nu[1], nu[2], a0, a1, a2)
    return tau, (), zd, (lv[0], lv[1], lv[2]), (u0, u1, u2)


@dataclass(frozen=True)
class PDTracking:
    """PD tracking of the virtual leader plus each agent's offset (no messages, no controller states)."""

    fleet: FleetModel
    sigma: NDArray[np.float64]
    kp: float = 1.0
    kd: float = 2.0
    scheme: str = "user_pd"
    n_states: int = 0

    def kernel_spec(self) -> KernelSpec:
        """The law and its frozen parameters (the compiled engine's view)."""
        sg = self.sigma
        params = PDParams(self.kp, self.kd, sg[:, 0], sg[:, 1], sg[:, 2], self.fleet.params)
        return KernelSpec(pd_step, params, 0)

    def initial_state(self, eta0: Any, nu0: Any, leader_p: Any, leader_v: Any) -> NDArray[np.float64]:
        """No controller states."""
        return np.zeros((eta0.shape[0], 0))

    def control(self, eta: Any, nu: Any, xc: Any, lp: Any, lv: Any, la: Any, t: float = 0.0) -> ControlOutput:
        """The numpy engine's evaluation of the same law."""
        return evaluate_block(self.kernel_spec(), eta, nu, xc, lp, lv, la, t)
