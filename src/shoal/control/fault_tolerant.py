"""Active fault-tolerant DSC (thesis 4.1-4.2): tau_F = tau_H + tau_C.

The compensation of eq. (4.1.14), per agent (decentralized 4.2.2 and
semi-decentralized 4.2.3 schemes)::

    tau_C = - S2 / (||S2|| + delta2) * (||tau_H|| + delta1 ||tau_H|| / varsigma),
    varsigma = 1 - max_j f_hat_j

and, for the centralized scheme (4.2.1), the same law on the stacked vectors
with ``varsigma_bar = min_i varsigma_i``.  tau_H and S2 are earth-frame
quantities (tau_eta, eq. 2.2.14); tau_C is converted to body thrust with R^T.
tau_C is zero until the FDI model reports a fault (t < t_c) and is applied
only to the agents the FDI reports (all agents, for the stacked centralized
law).  The controller sees only the :class:`~shoal.faults.fdi.FDIModel`,
never the true faults.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord, declared_record
from shoal.blocks.ports import BlockInfo, Port, Signals
from shoal.control.base import Controller, ControlOutput
from shoal.faults.fdi import FDIModel
from shoal.math.components import split
from shoal.math.rotation import earth_to_body
from shoal.models import faults as mf

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FaultTolerantDSC:
    """Wrap a DSC controller with the compensation tau_C.

    Parameters
    ----------
    base
        The healthy DSC controller (tau_H).
    fdi
        What the FDI module reports: the FDI model (:class:`~shoal.faults.fdi.FDIModel`) or,
        with ``[fdi] source = "estimator"``, the computed FDI's decisions as the run goes
        (:class:`~shoal.faults.fdi.LiveFDI`).
    delta1, delta2
        Positive gains of eq. (4.1.14).
    stacked
        Use the centralized (stacked) law of 4.2.1.
    """

    base: Controller
    fdi: FDIModel
    delta1: float = 4.0
    delta2: float = 1.5
    stacked: bool = False

    def block_info(self, signals: Signals) -> BlockInfo:
        """The compensation block: the base law's ``tau_h`` and ``S2`` and the FDI's report in, ``tau = tau_h + tau_C`` out.

        Inputs: ``tau_h`` (the healthy law's body thrust), ``S2`` (its second surface), ``eta``
        (the heading turns tau_C into body thrust), ``fdi_active`` and ``f_hat`` (what the FDI
        reports).  The stacked law (4.2.1) reads every agent's S2 (feature ``"centralized"``).
        """
        return BlockInfo(
            "FaultTolerantDSC",
            "ftc",
            parameters=("delta1", "delta2", "stacked"),
            inputs=(
                signals.force("tau_h", "healthy law's body thrust"),
                signals.pose_rate("S2", "healthy law's second error surface"),
                signals.pose("eta", "own pose"),
                Port("fdi_active", (1,), ("1",), None, False, "reported faulty"),
                signals.per_dof("f_hat", "1", "estimated loss of effectiveness"),
            ),
            outputs=(signals.force("tau", "fault-tolerant body thrust"),),
            features=frozenset({"centralized"} if self.stacked else ()),
            description="tau_F = tau_H + tau_C, eq. (4.1.14)",
        )

    @property
    def scheme(self) -> str:
        return self.base.scheme

    @property
    def n_states(self) -> int:
        return self.base.n_states

    @property
    def hops(self) -> int:
        """How far the wrapped law reads the graph (the compensation is the agent's own)."""
        return int(getattr(self.base, "hops", 2))

    def initial_state(self, eta0: FloatArray, nu0: FloatArray, leader_p: FloatArray, leader_v: FloatArray) -> FloatArray:
        return self.base.initial_state(eta0, nu0, leader_p, leader_v)

    def event_times(self) -> list[float]:
        """Times at which the FDI output (and so tau_C) switches."""
        return self.fdi.detection_times()

    def compensation(self, t: float, tau_h_body: FloatArray, S2: FloatArray, psi: FloatArray) -> FloatArray:
        """tau_C in the body frame (N, 3); zero where no fault is reported."""
        active, f_hat = self.fdi.status(t)
        out = np.zeros_like(tau_h_body)
        if not active.any():
            return out
        varsigma = 1.0 - f_hat.max(axis=1)
        if self.stacked:
            s_norm = float(np.sqrt(np.sum(S2 * S2)))
            t_norm = float(np.sqrt(np.sum(tau_h_body * tau_h_body)))
            gain = mf.compensation_gain(t_norm, s_norm, float(varsigma.min()), self.delta1, self.delta2)
            return earth_to_body(psi, -S2 * gain)
        s_norm_i = mf.norm3(*split(S2))
        t_norm_i = mf.norm3(*split(tau_h_body))
        gain_i = mf.compensation_gain(t_norm_i, s_norm_i, varsigma, self.delta1, self.delta2)
        tau_c = -S2 * gain_i[:, None]
        out[active] = earth_to_body(psi[active], tau_c[active])
        return out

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
        out = self.base.control(eta, nu, xc, leader_p, leader_v, leader_a, t=t)
        tau_c = self.compensation(t, out.tau, out.S2, eta[:, 2])
        return ControlOutput(out.tau + tau_c, out.xc_dot, out.z1d, out.z1d_dot, out.u, out.S2)

    def kernel_record(self) -> KernelRecord:
        """Feature ``"ftc.dsc"`` (eq. 4.1.14): values ``base`` and ``fdi`` (their records), ``delta1``,
        ``delta2``, ``stacked`` and ``events`` (the FDI's detection times, where tau_C switches)."""
        return KernelRecord(
            "FaultTolerantDSC",
            "ftc.dsc",
            {
                "base": declared_record(self.base),
                "fdi": declared_record(self.fdi),
                "delta1": self.delta1,
                "delta2": self.delta2,
                "stacked": self.stacked,
                "events": tuple(self.event_times()),
            },
        )
