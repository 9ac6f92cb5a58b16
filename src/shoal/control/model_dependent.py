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

from shoal.control.base import ControlOutput
from shoal.control.dsc import rotational_term
from shoal.graphs.graph import CommGraph
from shoal.math.rotation import body_to_earth, earth_to_body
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
        q_dot = body_to_earth(psi, nu)
        vhat_dot = -self.graph_b.disagreement(vhat, leader_v)
        tau1 = -self.graph_a.disagreement(eta - self.sigma, leader_p)
        tau2 = -self.graph_c.disagreement(q_dot - vhat, np.zeros(3))
        # tau_3 in the body frame: R^T (M_eta vdot + C_eta v + D_eta v)
        #   = M (R^T vdot - r S R^T v) + C(nu) R^T v + D R^T v
        w = earth_to_body(psi, vhat)
        wd = earth_to_body(psi, vhat_dot)
        rot = np.empty_like(w)
        rot[:, 0] = -nu[:, 2] * w[:, 1]
        rot[:, 1] = nu[:, 2] * w[:, 0]
        rot[:, 2] = 0.0
        tau3 = self.fleet.mass_times(wd - rot) + self.fleet.coriolis_times(nu, w)
        if self.damping_compensation:
            tau3 = tau3 + self.fleet.damping_times(nu, w)
        tau = earth_to_body(psi, tau1 + tau2) + tau3
        # auxiliary acceleration actually commanded, for reporting: u = M_eta^-1 (tau_eta - C z2 - D z2)
        acc_body = self.fleet.mass_inv_times(tau - self.fleet.coriolis_times_nu(nu) - self.fleet.damping_times(nu, nu))
        u = body_to_earth(psi, acc_body + rotational_term(nu))
        z1d = leader_p[None, :] + self.sigma
        z1d_dot = np.repeat(leader_v[None, :], eta.shape[0], axis=0)
        return ControlOutput(tau, vhat_dot, z1d, z1d_dot, u, q_dot - vhat)
