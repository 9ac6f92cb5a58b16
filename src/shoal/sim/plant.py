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

from shoal.math.components import split, stack
from shoal.models import fossen3
from shoal.models import uncertainty as unc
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
        c, s = np.cos(psi), np.sin(psi)
        p = self.fleet.params
        n = split(nu)
        eta_dot = stack(*fossen3.to_earth(c, s, *n))
        a = fossen3.body_acceleration(p, *n, *split(tau))
        df = split(self.uncertainty.value(eta, nu))
        earth = 1.0 if self.uncertainty.frame == "earth_acceleration" else 0.0
        return eta_dot, stack(*unc.with_uncertainty(p, earth, c, s, *a, *df))

    def kinetic_energy(self, nu: FloatArray) -> FloatArray:
        """0.5 nu^T M nu per agent (J)."""
        return 0.5 * np.einsum("...ni,...ni->...n", nu, self.fleet.mass_times(nu))
