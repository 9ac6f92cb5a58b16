"""The state layout the compiled kernels share: where eta, nu and the controller states sit in a row.

An agent's state row is ``[eta (DOF), nu (DOF), controller states (n_xc)]``, as the numpy
engine concatenates it (:func:`shoal.sim.engines.scalar_prepare._initial_state`).  ``DOF`` is the
vehicle model's (:data:`shoal.models.fossen3.DOF`); numba reads these module globals as
compile-time constants.
"""

from __future__ import annotations

from shoal.models.fossen3 import DOF

__all__ = ["COL_ETA", "COL_NU", "COL_PSI", "COL_XC", "DOF"]

#: First column of the pose eta = (x, y, psi).
COL_ETA = 0
#: First column of the body velocity nu = (u, v, r).
COL_NU = DOF
#: First column of the controller's own states.
COL_XC = 2 * DOF
#: The heading psi: the rotation R(psi) in yaw is the 3-DOF model's (surge, sway, yaw).
COL_PSI = COL_ETA + 2
