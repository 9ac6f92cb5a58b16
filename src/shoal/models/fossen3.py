"""3-DOF Fossen model of an AUV in the horizontal plane (thesis 2.2.3-2.2.4), componentwise.

Body-frame kinetics, eq. (2.2.7)::

    M nu_dot + C(nu) nu + D(nu) nu = tau,     eta_dot = R(psi) nu

with ``nu = (u, v, r)`` (m/s, m/s, rad/s, body frame {B}) and ``eta = (x, y, psi)``
(m, m, rad, earth frame {U}, NED).  With an xz-plane of symmetry (eq. 2.2.9-2.2.11)::

    M = [[m00, 0, 0], [0, m11, m12], [0, m21, m22]]            (m21 = m12)
    C(nu) = [[0, 0, -(m11 v + m12 r)], [0, 0, m00 u], [m11 v + m12 r, -m00 u, 0]]
    D(nu) = D_l - D_n(|nu|)                                    (Fossen 1994, ch. 2)

Every function takes a :class:`Fossen3` parameter record (fields floats, or arrays
broadcast against the components) and component tuples; see :mod:`shoal.models`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

#: Degrees of freedom of this vehicle model (surge, sway, yaw).
DOF = 3

Vec = tuple[Any, Any, Any]


class Fossen3(NamedTuple):
    """Parameters of the 3-DOF model: M, M^-1 (xz-symmetry pattern), linear D, quadratic damping.

    ``m*`` are the nonzero entries of M (kg, kg m, kg m^2), ``i*`` those of M^-1 (same
    pattern), ``d*`` the linear damping D_l (row-major), and ``xuu .. nrr`` the quadratic
    derivatives X_{|u|u}, Y_{|v|v}, Y_{|r|v}, Y_{|v|r}, Y_{|r|r}, N_{|v|v}, N_{|r|v},
    N_{|v|r}, N_{|r|r} (Fossen's sign, negative for dissipation).
    """

    m00: Any
    m11: Any
    m12: Any
    m21: Any
    m22: Any
    i00: Any
    i11: Any
    i12: Any
    i21: Any
    i22: Any
    d00: Any
    d01: Any
    d02: Any
    d10: Any
    d11: Any
    d12: Any
    d20: Any
    d21: Any
    d22: Any
    xuu: Any
    yvv: Any
    yrv: Any
    yvr: Any
    yrr: Any
    nvv: Any
    nrv: Any
    nvr: Any
    nrr: Any


def from_tables(M: Any, Mi: Any, D: Any, q: Any, i: Any) -> Fossen3:
    """The record of agent ``i`` from the fleet's stacked tables (the compiled engines' form).

    ``M``, ``Mi``, ``D``: (N, 3, 3) inertia, its inverse and the linear damping; ``q``:
    (N, 9) the quadratic derivatives in the order of :class:`Fossen3`.
    """
    return Fossen3(
        M[i, 0, 0], M[i, 1, 1], M[i, 1, 2], M[i, 2, 1], M[i, 2, 2],
        Mi[i, 0, 0], Mi[i, 1, 1], Mi[i, 1, 2], Mi[i, 2, 1], Mi[i, 2, 2],
        D[i, 0, 0], D[i, 0, 1], D[i, 0, 2], D[i, 1, 0], D[i, 1, 1], D[i, 1, 2], D[i, 2, 0], D[i, 2, 1], D[i, 2, 2],
        q[i, 0], q[i, 1], q[i, 2], q[i, 3], q[i, 4], q[i, 5], q[i, 6], q[i, 7], q[i, 8],
    )  # fmt: skip


def to_earth(c: Any, s: Any, x0: Any, x1: Any, x2: Any) -> Vec:
    """R(psi) x of eq. (2.2.8), body -> earth, with ``c = cos psi``, ``s = sin psi``."""
    return c * x0 - s * x1, s * x0 + c * x1, x2


def to_body(c: Any, s: Any, x0: Any, x1: Any, x2: Any) -> Vec:
    """R(psi)^T x, earth -> body."""
    return c * x0 + s * x1, -s * x0 + c * x1, x2


def mass_times(p: Fossen3, w0: Any, w1: Any, w2: Any) -> Vec:
    """M w."""
    return p.m00 * w0, p.m11 * w1 + p.m12 * w2, p.m21 * w1 + p.m22 * w2


def mass_inv_times(p: Fossen3, w0: Any, w1: Any, w2: Any) -> Vec:
    """M^-1 w."""
    return p.i00 * w0, p.i11 * w1 + p.i12 * w2, p.i21 * w1 + p.i22 * w2


def coriolis_times(p: Fossen3, n0: Any, n1: Any, n2: Any, w0: Any, w1: Any, w2: Any) -> Vec:
    """C(nu) w of eq. (2.2.10)."""
    a = p.m11 * n1 + p.m12 * n2
    b = p.m00 * n0
    return -a * w2, b * w2, a * w0 - b * w1


def damping_times(p: Fossen3, n0: Any, n1: Any, n2: Any, w0: Any, w1: Any, w2: Any) -> Vec:
    """D(nu) w = D_l w - D_n(|nu|) w (eq. 2.2.11 plus the quadratic terms)."""
    au, av, ar = abs(n0), abs(n1), abs(n2)
    o0 = (p.d00 * w0 + p.d01 * w1) + p.d02 * w2
    o1 = (p.d10 * w0 + p.d11 * w1) + p.d12 * w2
    o2 = (p.d20 * w0 + p.d21 * w1) + p.d22 * w2
    o0 = o0 - p.xuu * au * w0
    o1 = o1 - ((p.yvv * av + p.yrv * ar) * w1 + (p.yvr * av + p.yrr * ar) * w2)
    o2 = o2 - ((p.nvv * av + p.nrv * ar) * w1 + (p.nvr * av + p.nrr * ar) * w2)
    return o0, o1, o2


def rotation_rate_term(n0: Any, n1: Any, n2: Any, w0: Any, w1: Any) -> Vec:
    """R^T R_dot w = r (-w1, w0, 0) for yaw rate ``r = n2`` (body frame)."""
    return -n2 * w1, n2 * w0, 0.0 * n2


def inverse_dynamics(p: Fossen3, n0: Any, n1: Any, n2: Any, a0: Any, a1: Any, a2: Any) -> Vec:
    """Body thrust ``tau = M a + C(nu) nu + D(nu) nu`` that gives the body acceleration ``a``."""
    m0, m1, m2 = mass_times(p, a0, a1, a2)
    k0, k1, k2 = coriolis_times(p, n0, n1, n2, n0, n1, n2)
    e0, e1, e2 = damping_times(p, n0, n1, n2, n0, n1, n2)
    return (m0 + k0) + e0, (m1 + k1) + e1, (m2 + k2) + e2


def body_acceleration(p: Fossen3, n0: Any, n1: Any, n2: Any, t0: Any, t1: Any, t2: Any) -> Vec:
    """``nu_dot = M^-1 (tau - C(nu) nu - D(nu) nu)`` for body thrust ``tau`` (eq. 2.2.7, no uncertainty)."""
    k0, k1, k2 = coriolis_times(p, n0, n1, n2, n0, n1, n2)
    e0, e1, e2 = damping_times(p, n0, n1, n2, n0, n1, n2)
    return mass_inv_times(p, (t0 - k0) - e0, (t1 - k1) - e1, (t2 - k2) - e2)
