"""The plant in a current: relative velocity and its derivative (Fossen 2011, sec. 10.3).

With the body-frame current ``nu_c = R(psi)^T [V_x, V_y, 0]^T`` and the relative velocity
``nu_r = nu - nu_c``, Fossen's Property 10.1 gives, for an *irrotational, constant* current
and a rigid-body Coriolis matrix parametrised independently of the linear velocity, the
3-DOF equations of motion in the relative velocity::

    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau
    eta_dot = R(psi) nu = R(psi) nu_r + [V_x, V_y, 0]^T

with ``M``, ``C`` and ``D`` the matrices of the still-water model
(:class:`shoal.vehicles.model.FleetModel`, thesis eq. 2.2.7).  The state is
``(eta, nu_r)``; the ground velocity is ``nu = nu_r + nu_c``.

A current that varies slowly in time or with depth is used quasi-statically: the field's
value at the vehicle enters as if it were uniform and constant.  The term dropped is
``M_RB d(nu_c)/dt`` of the body-frame current's own rate of change (Fossen 2011,
eq. 10.16), of order ``m V_c / T`` for a current that changes over a time ``T``.

Every function takes and returns arrays of shape ``(..., N, 3)`` (agents on the
second-to-last axis) and uses only the public methods of ``FleetModel``
(``mass_inv_times``, ``coriolis_times_nu``, ``damping_times``), so a compiled engine can
wire it the same way as the still-water plant.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shoal.math.rotation import body_to_earth, earth_to_body
from shoal.vehicles.model import FleetModel

FloatArray = NDArray[np.float64]


def body_current(psi: FloatArray, current_earth: FloatArray) -> FloatArray:
    """``nu_c = R(psi)^T [V_x, V_y, 0]`` of shape ``(..., 3)``.

    Parameters
    ----------
    psi
        Heading (rad), shape ``(...)``.
    current_earth
        ``(..., 2)`` earth-frame current ``(V_x, V_y)`` (m/s).
    """
    vc = np.asarray(current_earth, dtype=float)
    c3 = np.zeros((*vc.shape[:-1], 3))
    c3[..., :2] = vc
    return earth_to_body(np.asarray(psi, dtype=float), c3)


def relative_velocity(psi: FloatArray, nu: FloatArray, current_earth: FloatArray) -> FloatArray:
    """``nu_r = nu - nu_c``."""
    return np.asarray(nu, dtype=float) - body_current(psi, current_earth)


def ground_velocity(psi: FloatArray, nu_r: FloatArray, current_earth: FloatArray) -> FloatArray:
    """``nu = nu_r + nu_c`` (what a bottom-locked DVL measures)."""
    return np.asarray(nu_r, dtype=float) + body_current(psi, current_earth)


def relative_plant_derivative(
    fleet: FleetModel,
    eta: FloatArray,
    nu_r: FloatArray,
    tau: FloatArray,
    current_earth: FloatArray,
    disturbance: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Derivative of the state ``(eta, nu_r)`` in a current (Fossen 2011, eq. 10.21).

    Parameters
    ----------
    fleet
        The vehicles (read through its public methods only).
    eta, nu_r
        ``(..., N, 3)`` pose and relative body velocity.
    tau
        ``(..., N, 3)`` delivered body-frame thrust (after any actuator fault).
    current_earth
        ``(..., N, 2)`` earth-frame current at each vehicle.
    disturbance
        Optional body-frame force ``Delta_f`` (``(..., N, 3)``) subtracted from ``tau``,
        as in thesis eq. (2.2.6).

    Returns
    -------
    ``(eta_dot, nu_r_dot)``, each ``(..., N, 3)``.
    """
    eta = np.asarray(eta, dtype=float)
    nu_r = np.asarray(nu_r, dtype=float)
    force = np.asarray(tau, dtype=float) - fleet.coriolis_times_nu(nu_r) - fleet.damping_times(nu_r, nu_r)
    if disturbance is not None:
        force = force - disturbance
    nu_r_dot = fleet.mass_inv_times(force)
    vc = np.asarray(current_earth, dtype=float)
    eta_dot = body_to_earth(eta[..., 2], nu_r)
    eta_dot[..., 0] += vc[..., 0]
    eta_dot[..., 1] += vc[..., 1]
    return eta_dot, nu_r_dot
