"""Plant-side dynamics of the fleet: the truth a controller never reads directly.

``eta_dot = R(psi) nu`` and ``M nu_dot + C(nu) nu + D(nu) nu = tau_applied``
plus the uncertainty in its declared frame:

* ``earth_acceleration`` (thesis 3.7 / eq. 2.2.15): ``eta_ddot`` gains
  ``+Delta f_eta``, i.e. ``nu_dot`` gains ``R^T Delta f_eta``;
* ``body_force`` (eq. 2.2.6): ``nu_dot`` gains ``-M^-1 Delta f``.

In a current (:meth:`FleetPlant.derivatives_in_current`) the kinetics act on the relative
velocity ``nu_r = nu - nu_c`` (Fossen 2011, eq. 10.21; :mod:`shoal.environment.relative`)
while the state stays the ground velocity ``nu``, so controllers, recordings and metrics
see what they see in still water.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.protocols import UncertaintyLike, VehicleLike

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FleetPlant:
    """The true vehicles: nominal models plus the true uncertainty.

    ``fleet``: the vehicle model (:class:`shoal.vehicles.model.FleetModel`, or any
    :class:`~shoal.blocks.protocols.VehicleLike`: it computes the dynamics); ``uncertainty``: any
    :class:`~shoal.blocks.protocols.UncertaintyLike` (:mod:`shoal.vehicles.uncertainty`).
    """

    fleet: VehicleLike
    uncertainty: UncertaintyLike

    def derivatives(self, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return ``(eta_dot, nu_dot)`` for body-frame thrust ``tau`` (N, dof): the vehicle model's, with the uncertainty."""
        return self.fleet.derivatives(eta, nu, tau, self.uncertainty.value(eta, nu), self.uncertainty.frame)

    def derivatives_in_current(
        self, eta: FloatArray, nu: FloatArray, tau: FloatArray, current: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """``(eta_dot, nu_dot)`` in an earth-frame current ``(V_x, V_y)`` (N, 2) at each vehicle.

        ``M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau`` with ``nu_r = nu - nu_c``,
        ``nu_c = R(psi)^T [V_x, V_y, 0]``; the ground velocity's rate adds the body-frame
        current turning with the vehicle, ``d(nu_c)/dt = -S(r) nu_c = [r nu_c,v, -r nu_c,u, 0]``
        (the current's own rate of change is dropped: quasi-static, see
        :mod:`shoal.environment.relative`); the arithmetic is
        :func:`shoal.models.current.acceleration_in_current`, shared with the
        scalar kernel, through the vehicle model's ``derivatives``.  The uncertainty is
        evaluated on the ground state, as in still water.
        """
        return self.fleet.derivatives(eta, nu, tau, self.uncertainty.value(eta, nu), self.uncertainty.frame, current)

    def kinetic_energy(self, nu: FloatArray) -> FloatArray:
        """0.5 nu^T M nu per agent (J)."""
        return 0.5 * np.einsum("...ni,...ni->...n", nu, self.fleet.mass_times(nu))
