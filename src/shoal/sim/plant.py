"""Plant-side dynamics of the fleet: the truth a controller never reads directly.

``eta_dot = R(psi) nu`` and ``M nu_dot + C(nu) nu + D(nu) nu = tau_applied``
plus the uncertainty in its declared frame:

* ``earth_acceleration`` (thesis 3.7 / eq. 2.2.15): ``eta_ddot`` gains
  ``+Delta f_eta``, i.e. ``nu_dot`` gains ``R^T Delta f_eta``;
* ``body_force`` (eq. 2.2.6): ``nu_dot`` gains ``-M^-1 Delta f``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.math.rotation import body_to_earth, earth_to_body
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import UncertaintyModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FleetPlant:
    """The true vehicles: nominal models plus the true uncertainty."""

    fleet: FleetModel
    uncertainty: UncertaintyModel

    def derivatives(self, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return ``(eta_dot, nu_dot)`` for body-frame thrust ``tau`` (N, 3)."""
        psi = eta[..., 2]
        eta_dot = body_to_earth(psi, nu)
        f = self.fleet
        rhs = tau - f.coriolis_times_nu(nu) - f.damping_times(nu, nu)
        nu_dot = f.mass_inv_times(rhs)
        df = self.uncertainty.value(eta, nu)
        if self.uncertainty.frame == "earth_acceleration":
            nu_dot = nu_dot + earth_to_body(psi, df)
        else:
            nu_dot = nu_dot - f.mass_inv_times(df)
        return eta_dot, nu_dot

    def kinetic_energy(self, nu: FloatArray) -> FloatArray:
        """0.5 nu^T M nu per agent (J)."""
        return 0.5 * np.einsum("...ni,...ni->...n", nu, self.fleet.mass_times(nu))
