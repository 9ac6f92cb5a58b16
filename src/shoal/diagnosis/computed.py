"""The computed FDI as one block: the observer of :mod:`shoal.diagnosis.observer` with its threshold designed.

:meth:`shoal.diagnosis.observer.FdiParams.observer` builds a :class:`ComputedFdi` for a fleet:
the noise part of the threshold, the current's bound and the Jacobian and Hessian bounds of
the discretisation term (:mod:`shoal.diagnosis.thresholds`) computed once; each
:meth:`ComputedFdi.step` adds the uncertainty's bound and the discretisation bound of that
step and advances the observer (:func:`~shoal.diagnosis.observer.fdi_step`).  The engines
call it through :class:`shoal.blocks.protocols.FdiObserverLike`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.diagnosis.observer import FdiOutput, FdiParams, FdiState, fdi_init, fdi_step
from shoal.diagnosis.thresholds import (
    current_bound_body,
    discretisation_bound,
    hessian_bound,
    jacobian_bound,
    noise_sigma,
    uncertainty_bound_body,
)
from shoal.faults.fdi import LiveFDI
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import UncertaintyModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["ComputedFdi"]


@dataclass(frozen=True)
class ComputedFdi:
    """The computed FDI of one fleet: its tuning, the fleet's model and uncertainty, the designed threshold terms.

    Attributes
    ----------
    params
        The tuning.
    fleet, uncertainty
        The nominal model the observer integrates and the uncertainty whose bound enters the threshold.
    noise_threshold
        ``n_sigma sigma_r`` (N, 3).
    current_bound
        The unknown current's bound (N, 3) (:func:`~shoal.diagnosis.thresholds.current_bound_body`).
    jacobian, hessian
        The bounds of the discretisation term (N, 3, 3) and (N, 3).
    """

    params: FdiParams
    fleet: FleetModel
    uncertainty: UncertaintyModel
    noise_threshold: FloatArray
    current_bound: FloatArray
    jacobian: FloatArray
    hessian: FloatArray

    @staticmethod
    def design(
        params: FdiParams,
        fleet: FleetModel,
        uncertainty: UncertaintyModel,
        sigma_nu: FloatArray,
        design_current: float,
        speed_max: float,
        yaw_rate_max: float,
    ) -> ComputedFdi:
        """The FDI of ``fleet``, its threshold designed for ``design_current``, the speed bounds and the noise ``sigma_nu``."""
        noise = params.n_sigma * noise_sigma(params, fleet, sigma_nu, speed_max, yaw_rate_max)
        return ComputedFdi(
            params=params,
            fleet=fleet,
            uncertainty=uncertainty,
            noise_threshold=noise,
            current_bound=current_bound_body(fleet, design_current, speed_max, yaw_rate_max),
            jacobian=jacobian_bound(fleet, speed_max, yaw_rate_max),
            hessian=hessian_bound(fleet),
        )

    def rho_bound(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        """The uncertainty's bound as a body force (N, 3) at ``(eta, nu)``."""
        return uncertainty_bound_body(self.fleet, self.uncertainty.bound(eta, nu), self.uncertainty.frame)

    def init(self, eta0: FloatArray, nu0: FloatArray, t0: float) -> FdiState:
        """The state at ``t0`` from the first measurement (:func:`~shoal.diagnosis.observer.fdi_init`)."""
        return fdi_init(self.fleet, nu0, self.rho_bound(eta0, nu0), t0)

    def step(
        self, state: FdiState, eta: FloatArray, nu: FloatArray, tau_cmd: FloatArray, valid: BoolArray | None
    ) -> tuple[FdiState, FdiOutput]:
        """One FDI period: the threshold's bound at ``(eta, nu)`` and ``tau_cmd``, then :func:`~.observer.fdi_step`."""
        f = self.params
        bound = (
            self.rho_bound(eta, nu)
            + self.current_bound
            + discretisation_bound(f, self.fleet, self.jacobian, self.hessian, nu, tau_cmd)
        )
        return fdi_step(f, self.fleet, state, nu, tau_cmd, bound, self.noise_threshold, valid)

    def knowledge(self) -> LiveFDI:
        """What the controllers know of the faults at the start of a run: nothing (:class:`~shoal.faults.fdi.LiveFDI`)."""
        return LiveFDI(self.fleet.n_agents)
