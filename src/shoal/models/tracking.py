"""Desired trajectories from the leader, and the model-dependent tracking law, componentwise.

* :func:`polar_offset`: the decentralized scheme's z1d of eq. (3.2.3) and its two exact
  derivatives, an agent at distance ``beta`` and angle ``alpha`` from the leader
  (``c, s = cos, sin(psi_0 + alpha)``).
* :func:`ren_cao_thrust`: Ren & Cao's coordinated tracking (thesis 2.6, eq. 2.6.2) in the
  body frame: ``tau = R^T (tau_1 + tau_2) + tau_3`` with
  ``tau_3 = R^T (M_eta v_dot + C_eta v + D_eta v) = M (R^T v_dot - r S R^T v) + C(nu) R^T v + D(nu) R^T v``.
"""

from __future__ import annotations

from typing import Any

from shoal.models import fossen3
from shoal.models.fossen3 import Fossen3, Vec


def polar_offset(
    p0: Any, p1: Any, p2: Any, v0: Any, v1: Any, v2: Any, a0: Any, a1: Any, a2: Any, beta: Any, c: Any, s: Any
) -> tuple[Any, ...]:
    """(z1d, z1d_dot, z1d_ddot) of eq. (3.2.3) as 9 components, from the leader's p, v, a."""
    w, wd = v2, a2
    b = beta
    return (
        p0 + b * c, p1 + b * s, p2,
        v0 - b * s * w, v1 + b * c * w, w,
        a0 - b * c * w * w - b * s * wd, a1 - b * s * w * w + b * c * wd, wd,
    )  # fmt: skip


def ren_cao_thrust(p: Fossen3, damping_compensation: Any, c: Any, s: Any, nu: Vec, vhat: Vec, vhat_dot: Vec, tau12: Vec) -> Vec:
    """Body thrust of eq. (2.6.2): ``tau12 = tau_1 + tau_2`` (earth frame), ``vhat`` and its rate (earth frame).

    ``damping_compensation`` is 1.0 to add ``D_eta v`` to tau_3, 0.0 not to.
    """
    n0, n1, n2 = nu
    w0, w1, w2 = fossen3.to_body(c, s, vhat[0], vhat[1], vhat[2])
    d0, d1, d2 = fossen3.to_body(c, s, vhat_dot[0], vhat_dot[1], vhat_dot[2])
    r0, r1, r2 = fossen3.rotation_rate_term(n0, n1, n2, w0, w1)
    m0, m1, m2 = fossen3.mass_times(p, d0 - r0, d1 - r1, d2 - r2)
    k0, k1, k2 = fossen3.coriolis_times(p, n0, n1, n2, w0, w1, w2)
    e0, e1, e2 = fossen3.damping_times(p, n0, n1, n2, w0, w1, w2)
    t0, t1, t2 = fossen3.to_body(c, s, tau12[0], tau12[1], tau12[2])
    f = damping_compensation
    return t0 + ((m0 + k0) + f * e0), t1 + ((m1 + k1) + f * e1), t2 + ((m2 + k2) + f * e2)


def commanded_acceleration(p: Fossen3, c: Any, s: Any, nu: Vec, tau: Vec) -> Vec:
    """The earth-frame acceleration ``u`` a body thrust commands on the model (for reporting)."""
    a0, a1, a2 = fossen3.body_acceleration(p, nu[0], nu[1], nu[2], tau[0], tau[1], tau[2])
    r0, r1, r2 = fossen3.rotation_rate_term(nu[0], nu[1], nu[2], nu[0], nu[1])
    return fossen3.to_earth(c, s, a0 + r0, a1 + r1, a2 + r2)
