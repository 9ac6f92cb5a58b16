"""Dynamic surface control (thesis 2.3.3, eqs. 2.3.13-2.3.19 and 3.4.3), per degree of freedom.

With ``z1 = eta``, ``z2 = eta_dot`` (earth frame)::

    S1 = z1 - z1d,   z2bar = z1d_dot - lambda1 S1,   S2 = z2 - z2bar
    z2bar_dot = z1d_ddot - lambda1 (z2 - z1d_dot)
    u = z2bar_dot - lambda2 S2 - S2 rho^2 / (2 epsilon)

and the body thrust realises ``nu_dot = R^T u - R^T R_dot nu`` through the model
(:func:`shoal.models.fossen3.inverse_dynamics`).  ``inv_2eps`` is ``1 / (2 epsilon)``.
"""

from __future__ import annotations

from typing import Any

from shoal.models.fossen3 import Vec, rotation_rate_term, to_body


def surface(z1: Any, z2: Any, z1d: Any, z1d_dot: Any, lam1: Any) -> Any:
    """The second error surface ``S2 = z2 - (z1d_dot - lambda1 (z1 - z1d))``."""
    return z2 - (z1d_dot - lam1 * (z1 - z1d))


def dsc_u(z1: Any, z2: Any, z1d: Any, z1d_dot: Any, z1d_ddot: Any, lam1: Any, lam2: Any, rho: Any, inv_2eps: Any) -> Any:
    """The auxiliary (acceleration-level) control u of one degree of freedom, eq. (2.3.19)."""
    s2 = surface(z1, z2, z1d, z1d_dot, lam1)
    return (z1d_ddot - lam1 * (z2 - z1d_dot)) - lam2 * s2 - s2 * (rho * rho) * inv_2eps


def body_command(c: Any, s: Any, n0: Any, n1: Any, n2: Any, u0: Any, u1: Any, u2: Any) -> Vec:
    """Body acceleration ``R^T u - R^T R_dot nu`` that makes ``eta_ddot = u``."""
    b0, b1, b2 = to_body(c, s, u0, u1, u2)
    r0, r1, r2 = rotation_rate_term(n0, n1, n2, n0, n1)
    return b0 - r0, b1 - r1, b2 - r2
