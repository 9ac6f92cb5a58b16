"""Model-dependent coordinated tracking of Ren & Cao (thesis 2.6, eqs. 2.6.2-2.6.3).

With generalized coordinates ``q = eta`` (earth frame) and the earth-fixed
model ``M_eta q_ddot + C_eta q_dot + D_eta q_dot = tau_eta``::

    tau_1 = -sum_j a_ij ((q_i - sigma_i) - (q_j - sigma_j))            (j = 0: leader, sigma_0 = 0)
    tau_2 = -sum_j c_ij ((q_i_dot - v_i) - (q_j_dot - v_j)) - c_i0 (q_i_dot - v_i)
    tau_3 = M_eta v_dot + C_eta v + D_eta v                            (2.6.2d; g = 0)
    v_dot = -sum_j b_ij (v_i - v_j) - b_i0 (v_i - q0_dot)               (2.6.3)

The Euler-Lagrange form (2.6.1) has no damping; for the AUV the
computed-torque term also compensates ``D_eta v`` (``damping_compensation``,
default on).  The law is model-dependent: it uses the nominal model and has
no term for the uncertainty (Remark 2.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord, declared_record
from shoal.blocks.ports import BlockInfo, Signals, controller_info
from shoal.control.base import ControlOutput
from shoal.graphs.graph import CommGraph
from shoal.math.components import split, stack
from shoal.models import fossen3, tracking
from shoal.vehicles.model import FleetModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ModelDependentTracking:
    """Ren & Cao coordinated tracking over graphs A, B, C.

    Parameters
    ----------
    fleet
        Nominal models.
    graph_a, graph_b, graph_c
        Weighted graphs of eqs. (2.6.2b), (2.6.3), (2.6.2c).
    sigma
        Formation offsets (N, 3).
    damping_compensation
        Add ``D_eta v`` to tau_3 (see module docstring).
    initial_estimate
        ``"leader"``: v_i(0) = q0_dot(0); ``"zero"``: v_i(0) = 0.
    scheme
        ``md_centralized``, ``md_decentralized`` or ``md_semi``.
    """

    fleet: FleetModel
    graph_a: CommGraph
    graph_b: CommGraph
    graph_c: CommGraph
    sigma: FloatArray
    damping_compensation: bool = True
    initial_estimate: str = "zero"
    scheme: str = "md_semi"

    def block_info(self, signals: Signals) -> BlockInfo:
        """Channels ``vhat`` (leader velocity), ``eta`` (leader position) and ``q_dot_error`` (leader 0); state ``vhat``."""
        rate = signals.pose_rate("w")
        channels = (("vhat", "v", rate), ("eta", "p", signals.pose("w")), ("q_dot_error", "zero", rate))
        return controller_info(
            "ModelDependentTracking",
            signals,
            n_states=self.n_states,
            parameters=("fleet", "graph_a", "graph_b", "graph_c", "sigma", "damping_compensation", "initial_estimate"),
            channels=channels,
            description=f"Ren & Cao coordinated tracking ({self.scheme})",
        )

    @property
    def n_states(self) -> int:
        return 3

    def initial_state(self, eta0: FloatArray, nu0: FloatArray, leader_p: FloatArray, leader_v: FloatArray) -> FloatArray:
        if self.initial_estimate == "leader":
            return np.repeat(leader_v[None, :], eta0.shape[0], axis=0)
        return np.zeros_like(eta0)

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
        vhat = xc
        psi = eta[:, 2]
        c, s = np.cos(psi), np.sin(psi)
        n = split(nu)
        q_dot = stack(*fossen3.to_earth(c, s, *n))
        vhat_dot = -self.graph_b.disagreement(vhat, leader_v, channel="vhat")
        tau1 = -self.graph_a.disagreement(eta - self.sigma, leader_p, channel="eta")
        tau2 = -self.graph_c.disagreement(q_dot - vhat, np.zeros(3), channel="q_dot_error")
        p = self.fleet.params
        dcomp = 1.0 if self.damping_compensation else 0.0
        tau_c = tracking.ren_cao_thrust(p, dcomp, c, s, n, split(vhat), split(vhat_dot), split(tau1 + tau2))
        tau = stack(*tau_c)
        u = stack(*tracking.commanded_acceleration(p, c, s, n, tau_c))
        z1d = leader_p[None, :] + self.sigma
        z1d_dot = np.repeat(leader_v[None, :], eta.shape[0], axis=0)
        return ControlOutput(tau, vhat_dot, z1d, z1d_dot, u, q_dot - vhat)

    def kernel_record(self) -> KernelRecord:
        """Feature ``"law.model_dependent"``: values ``vehicle`` (its record), ``graph_a``, ``graph_b``,
        ``graph_c``, ``sigma``, ``damping_compensation`` and ``events`` (no switching times)."""
        return KernelRecord(
            "ModelDependentTracking",
            "law.model_dependent",
            {
                "vehicle": declared_record(self.fleet),
                "graph_a": self.graph_a,
                "graph_b": self.graph_b,
                "graph_c": self.graph_c,
                "sigma": self.sigma,
                "damping_compensation": self.damping_compensation,
                "events": (),
            },
        )
