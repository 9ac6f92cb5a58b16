"""Dynamic surface control of one vehicle, vectorised over agents (thesis 2.3.3).

With ``z1 = eta``, ``z2 = eta_dot`` (earth frame) the law is (eqs. 2.3.13-2.3.19,
3.4.3)::

    S1 = z1 - z1d,   z2bar = z1d_dot - lambda1 S1,   S2 = z2 - z2bar
    z2bar_dot = z1d_ddot - lambda1 (z2 - z1d_dot)
    u = z2bar_dot - lambda2 S2 - (S2 o P) / (2 epsilon),   P = rho o rho
    tau_eta = M_eta u + C_eta z2 + D_eta z2

and the body-frame thrust is ``tau = R^T tau_eta``.  Because
``R^T tau_eta = M (R^T u - R^T R_dot nu) + C(nu) nu + D(nu) nu`` the law is
evaluated without forming the earth-fixed matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.math.components import split, stack
from shoal.models import dsc, fossen3
from shoal.vehicles.model import FleetModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DSCGains:
    """DSC gains, each broadcastable to (N, 3).

    Parameters
    ----------
    lambda1, lambda2
        Positive diagonal gains of the first and second surfaces (eqs. 2.3.15, 2.3.19).
    epsilon
        The nonlinear-damping constant epsilon > 0 of eq. (2.3.19).
    """

    lambda1: FloatArray
    lambda2: FloatArray
    epsilon: float

    @staticmethod
    def uniform(lambda1: float, lambda2: float, epsilon: float, n_agents: int) -> DSCGains:
        """The same scalar gains for every agent and dof."""
        return DSCGains(np.full((n_agents, 3), float(lambda1)), np.full((n_agents, 3), float(lambda2)), float(epsilon))


@dataclass(frozen=True)
class DSCOutput:
    """What the DSC law computes for every agent (arrays (..., N, 3))."""

    tau: FloatArray  # body-frame thrust
    u: FloatArray  # auxiliary (acceleration-level) control of eq. (2.2.16)
    S1: FloatArray
    S2: FloatArray


def rotational_term(nu: FloatArray) -> FloatArray:
    """R^T R_dot nu = r [-v, u, 0] (body frame)."""
    n0, n1, n2 = split(nu)
    return stack(*fossen3.rotation_rate_term(n0, n1, n2, n0, n1))


def dsc_law(
    fleet: FleetModel,
    gains: DSCGains,
    eta: FloatArray,
    nu: FloatArray,
    z1d: FloatArray,
    z1d_dot: FloatArray,
    z1d_ddot: FloatArray,
    rho: FloatArray,
) -> DSCOutput:
    """Evaluate the healthy DSC control tau_H for every agent.

    Parameters
    ----------
    fleet
        Nominal vehicle models (exact model knowledge, as in the thesis).
    gains
        DSC gains.
    eta, nu
        Plant state, earth pose and body velocity, (..., N, 3).
    z1d, z1d_dot, z1d_ddot
        Desired trajectory and its first two derivatives, earth frame.
    rho
        Uncertainty bound rho_eta (..., N, 3).
    """
    psi = eta[..., 2]
    c, s = np.cos(psi), np.sin(psi)
    n = split(nu)
    z2 = fossen3.to_earth(c, s, *n)
    z1, zd, zdot, zddot = split(eta), split(z1d), split(z1d_dot), split(z1d_ddot)
    lam1, lam2 = np.broadcast_to(gains.lambda1, eta.shape), np.broadcast_to(gains.lambda2, eta.shape)
    r = split(np.broadcast_to(rho, eta.shape))
    inv_2eps = 1.0 / (2.0 * gains.epsilon)
    u_c = tuple(
        dsc.dsc_u(z1[k], z2[k], zd[k], zdot[k], zddot[k], lam1[..., k], lam2[..., k], r[k], inv_2eps) for k in range(fossen3.DOF)
    )
    acc_body = dsc.body_command(c, s, *n, *u_c)
    tau = stack(*fossen3.inverse_dynamics(fleet.params, n[0], n[1], n[2], *acc_body))
    S1 = eta - z1d
    S2 = stack(*(dsc.surface(z1[k], z2[k], zd[k], zdot[k], lam1[..., k]) for k in range(fossen3.DOF)))
    u = stack(*u_c)
    return DSCOutput(tau=tau, u=u, S1=S1, S2=S2)
