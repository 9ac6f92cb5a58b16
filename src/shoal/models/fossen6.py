"""6-DOF rigid-body and hydrodynamic model of a marine craft (Fossen 2021), componentwise.

Body-frame kinetics on the velocity relative to a current (Fossen 2021, ch. 6 and 8)::

    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau + tau_hull
    M = M_RB + M_A,   C(nu_r) = C_RB(nu_r) + C_A(nu_r),   nu_r = nu - nu_c

with ``nu = (u, v, w, p, q, r)`` (body frame, about the coordinate origin CO) and
``eta = (x, y, z, phi, theta, psi)`` (NED position and zyx Euler angles); the pose follows
``eta_dot = J(Theta) nu`` (eq. 2.53), or, with the quaternion option, ``q_dot = T(q) omega``
with a norm-keeping term (eq. 2.93).

Every function works on numbers (one agent: numba inlines it into a compiled kernel,
:mod:`shoal.models.compiled`) and on numpy arrays of agents (broadcast): vectors are tuples of
components, a 6x6 matrix is a :class:`Mat6` of :class:`Row6` (fields numbers or arrays (N,)).
The REMUS 100 actuator and hull terms (propeller, fins, cross-flow drag, hull lift and drag)
follow Fossen's PythonVehicleSimulator (``remus100.py`` and ``lib/gnc.py``); see
``docs/six-dof.md`` for the version and how the model was checked against his scheme.
"""

from __future__ import annotations

from math import copysign
from typing import Any, NamedTuple

from shoal.models.ops import arctan2, cos, exp, maximum, minimum, pi, sin, sqrt

#: Degrees of freedom of this vehicle model (surge, sway, heave, roll, pitch, yaw).
DOF = 6

#: Strips of the cross-flow drag integral (Fossen's ``crossFlowDrag``: 20 intervals, 21 points).
CROSSFLOW_STRIPS = 20

Vec3 = tuple[Any, Any, Any]
Vec6 = tuple[Any, Any, Any, Any, Any, Any]


class Row6(NamedTuple):
    """One row of a 6x6 matrix."""

    c0: Any
    c1: Any
    c2: Any
    c3: Any
    c4: Any
    c5: Any


class Mat6(NamedTuple):
    """A 6x6 matrix as six :class:`Row6`."""

    r0: Row6
    r1: Row6
    r2: Row6
    r3: Row6
    r4: Row6
    r5: Row6


class Hull6(NamedTuple):
    """Parameters of the 6-DOF hull: inertia, Coriolis, damping, restoring forces and current.

    Attributes
    ----------
    M, Minv
        ``M_RB + M_A`` and its inverse (kg, kg m, kg m^2).
    MRB, MA
        Rigid-body and added-mass inertia (symmetric), for ``C_RB(nu_r)`` and ``C_A(nu_r)``.
    ca_mask
        Entrywise factor of ``C_A`` (1 keeps, 0 drops a term; Fossen drops the Munk moments of
        the REMUS 100).
    d0 .. d5
        Linear damping (diagonal), N s/m and N m s/rad.
    fade
        Linear surge and sway damping fade as ``exp(-fade U_r)`` (Fossen's REMUS: 3; 0: none).
    q0 .. q5
        Quadratic damping (diagonal), ``-q_i |nu_r,i| nu_r,i`` (positive: dissipative).
    W, B
        Weight and buoyancy (N).
    xg, yg, zg, xb, yb, zb
        Centres of gravity and buoyancy relative to CO (m).
    rho
        Water density (kg/m^3).
    cf_len, cf_draft, cf_cd
        Cross-flow drag (strip theory over the length): length, draft (m) and the 2-D drag
        coefficient (Hoerner); ``cf_cd = 0`` turns it off.
    ld_span, ld_area, ld_cd0
        Hull lift and drag for the angle of attack (Beard and McLain's wing model): span (m),
        area (m^2), parasitic drag coefficient; ``ld_area = 0`` turns it off.
    vc, beta_c
        Current speed (m/s) and direction (rad), horizontal and constant in {n}.
    """

    M: Mat6
    Minv: Mat6
    MRB: Mat6
    MA: Mat6
    ca_mask: Mat6
    d0: Any
    d1: Any
    d2: Any
    d3: Any
    d4: Any
    d5: Any
    fade: Any
    q0: Any
    q1: Any
    q2: Any
    q3: Any
    q4: Any
    q5: Any
    W: Any
    B: Any
    xg: Any
    yg: Any
    zg: Any
    xb: Any
    yb: Any
    zb: Any
    rho: Any
    cf_len: Any
    cf_draft: Any
    cf_cd: Any
    ld_span: Any
    ld_area: Any
    ld_cd0: Any
    vc: Any
    beta_c: Any


class RemusActuators(NamedTuple):
    """The REMUS 100 propeller and fins (Fossen's ``remus100.py``).

    Attributes
    ----------
    delta_max, n_max
        Fin angle limit (rad) and propeller speed limit (rpm), magnitudes.
    t_delta, t_n
        First-order time constants of the fins and the propeller (s).
    d_prop, t_prop, wake
        Propeller diameter (m), thrust deduction, advance speed ``Va = wake * U``.
    kt0, kq0, kt_max, kq_max, ja_max
        Thrust and torque coefficients at ``J_a = 0`` and at ``J_a = ja_max`` (linear in J_a).
    k_scale
        Factor of the propeller roll moment (Fossen: 1/10, to match experiments).
    cl_r, a_r, x_r, cl_s, a_s, x_s
        Rudder and stern-plane lift coefficient, area (m^2) and x-position (m).
    """

    delta_max: Any
    n_max: Any
    t_delta: Any
    t_n: Any
    d_prop: Any
    t_prop: Any
    wake: Any
    kt0: Any
    kq0: Any
    kt_max: Any
    kq_max: Any
    ja_max: Any
    k_scale: Any
    cl_r: Any
    a_r: Any
    x_r: Any
    cl_s: Any
    a_s: Any
    x_s: Any


class Remus6(NamedTuple):
    """A REMUS-type vehicle: the hull and its actuators."""

    hull: Hull6
    act: RemusActuators


# ---------------------------------------------------------------- linear algebra on tuples
def dot6(r: Any, x: Any) -> Any:
    """``r . x`` of two 6-tuples, summed left to right."""
    return r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3] * x[3] + r[4] * x[4] + r[5] * x[5]


def mat6_times(m: Any, x: Any) -> Vec6:
    """``M x`` for a :class:`Mat6` and a 6-tuple."""
    return dot6(m[0], x), dot6(m[1], x), dot6(m[2], x), dot6(m[3], x), dot6(m[4], x), dot6(m[5], x)


def cross(a0: Any, a1: Any, a2: Any, b0: Any, b1: Any, b2: Any) -> Vec3:
    """``a x b`` (= S(a) b)."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def coriolis_matrix(m: Any, nu: Any) -> Mat6:
    """``C(nu)`` of a symmetric inertia ``m`` (Fossen 2021, eq. 3.63; his ``m2c``).

    ``C = [[0, -S(a1)], [-S(a1), -S(a2)]]`` with ``(a1, a2) = M nu``; skew-symmetric.
    """
    a0, a1, a2, a3, a4, a5 = mat6_times(m, nu)
    z = 0.0 * a0
    return Mat6(
        Row6(z, z, z, z, a2, -a1),
        Row6(z, z, z, -a2, z, a0),
        Row6(z, z, z, a1, -a0, z),
        Row6(z, a2, -a1, z, a5, -a4),
        Row6(-a2, z, a0, -a5, z, a3),
        Row6(a1, -a0, z, a4, -a3, z),
    )


def _masked_row(c: Any, k: Any) -> Row6:
    return Row6(c[0] * k[0], c[1] * k[1], c[2] * k[2], c[3] * k[3], c[4] * k[4], c[5] * k[5])


def masked(c: Any, k: Any) -> Mat6:
    """The entrywise product of two 6x6 matrices."""
    return Mat6(
        _masked_row(c[0], k[0]),
        _masked_row(c[1], k[1]),
        _masked_row(c[2], k[2]),
        _masked_row(c[3], k[3]),
        _masked_row(c[4], k[4]),
        _masked_row(c[5], k[5]),
    )


def _sum_row(a: Any, b: Any) -> Row6:
    return Row6(a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5])


def mat6_sum(a: Any, b: Any) -> Mat6:
    """``A + B``."""
    return Mat6(
        _sum_row(a[0], b[0]),
        _sum_row(a[1], b[1]),
        _sum_row(a[2], b[2]),
        _sum_row(a[3], b[3]),
        _sum_row(a[4], b[4]),
        _sum_row(a[5], b[5]),
    )


# ---------------------------------------------------------------- kinematics
def rotation(phi: Any, theta: Any, psi: Any) -> tuple[Any, ...]:
    """``R(Theta)`` (zyx Euler angles, body -> NED, eq. 2.18) row-major as 9 numbers."""
    cphi, sphi = cos(phi), sin(phi)
    cth, sth = cos(theta), sin(theta)
    cpsi, spsi = cos(psi), sin(psi)
    return (
        cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth,
        spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi,
        -sth, cth * sphi, cth * cphi,
    )  # fmt: skip


def euler_kinematics(eta: Any, nu: Any) -> Vec6:
    """``eta_dot = J(Theta) nu``: ``R(Theta) v`` and ``T(Theta) omega`` (eq. 2.29 and 2.41)."""
    phi, theta = eta[3], eta[4]
    r = rotation(phi, theta, eta[5])
    u, v, w = nu[0], nu[1], nu[2]
    cphi, sphi, cth, sth = cos(phi), sin(phi), cos(theta), sin(theta)
    p, q, rr = nu[3], nu[4], nu[5]
    return (
        r[0] * u + r[1] * v + r[2] * w,
        r[3] * u + r[4] * v + r[5] * w,
        r[6] * u + r[7] * v + r[8] * w,
        p + (sphi * sth / cth) * q + (cphi * sth / cth) * rr,
        cphi * q - sphi * rr,
        (sphi / cth) * q + (cphi / cth) * rr,
    )


def quaternion_rotation(qe: Any, q1: Any, q2: Any, q3: Any) -> tuple[Any, ...]:
    """``R(q)`` of a unit quaternion ``(eta, eps1, eps2, eps3)`` (eq. 2.72), row-major."""
    return (
        1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 - q3 * qe), 2.0 * (q1 * q3 + q2 * qe),
        2.0 * (q1 * q2 + q3 * qe), 1.0 - 2.0 * (q1 * q1 + q3 * q3), 2.0 * (q2 * q3 - q1 * qe),
        2.0 * (q1 * q3 - q2 * qe), 2.0 * (q2 * q3 + q1 * qe), 1.0 - 2.0 * (q1 * q1 + q2 * q2),
    )  # fmt: skip


def quaternion_kinematics(pose: Any, nu: Any, gain: Any) -> tuple[Any, ...]:
    """The rate of ``(x, y, z, eta, eps1, eps2, eps3)``: ``R(q) v`` and ``T(q) omega`` plus a norm-keeping term.

    ``q_dot = 1/2 T(q) omega + gain/2 (1 - q.q) q`` (Fossen 2021, eq. 2.93); ``gain >= 0``
    pulls the norm back to 1 (``gain = 0``: the plain kinematics, whose norm is kept only
    to the integrator's order).
    """
    qe, q1, q2, q3 = pose[3], pose[4], pose[5], pose[6]
    r = quaternion_rotation(qe, q1, q2, q3)
    u, v, w, p, q, rr = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    k = 0.5 * gain * (1.0 - (qe * qe + q1 * q1 + q2 * q2 + q3 * q3))
    return (
        r[0] * u + r[1] * v + r[2] * w,
        r[3] * u + r[4] * v + r[5] * w,
        r[6] * u + r[7] * v + r[8] * w,
        0.5 * (-q1 * p - q2 * q - q3 * rr) + k * qe,
        0.5 * (qe * p - q3 * q + q2 * rr) + k * q1,
        0.5 * (q3 * p + qe * q - q1 * rr) + k * q2,
        0.5 * (-q2 * p + q1 * q + qe * rr) + k * q3,
    )


# ---------------------------------------------------------------- hull forces
def restoring(h: Hull6, phi: Any, theta: Any) -> Vec6:
    """``g(eta)`` of a submerged body about CO (eq. 4.6; Fossen's ``gvect``)."""
    sth, cth, sphi, cphi = sin(theta), cos(theta), sin(phi), cos(phi)
    wb = h.W - h.B
    gx, gy, gz = h.xg * h.W - h.xb * h.B, h.yg * h.W - h.yb * h.B, h.zg * h.W - h.zb * h.B
    return (
        wb * sth,
        -wb * cth * sphi,
        -wb * cth * cphi,
        -gy * cth * cphi + gz * cth * sphi,
        gz * sth + gx * cth * cphi,
        -gx * cth * sphi - gy * sth,
    )


def current_body(h: Hull6, psi: Any) -> Vec3:
    """The current's velocity in {b}, ``(u_c, v_c, 0)``, at heading ``psi``.

    Fossen's horizontal current ``u_c = V_c cos(beta_c - psi)``, ``v_c = V_c sin(beta_c - psi)``
    (roll and pitch neglected, as in his ``remus100.py``).
    """
    return h.vc * cos(h.beta_c - psi), h.vc * sin(h.beta_c - psi), 0.0 * psi


def crossflow(h: Hull6, vr: Any, r: Any) -> tuple[Any, Any]:
    """Cross-flow drag in sway and yaw by strip theory (Fossen 2021, eq. 6.99; his ``crossFlowDrag``)."""
    dx = h.cf_len / CROSSFLOW_STRIPS
    k = 0.5 * h.rho * h.cf_draft * h.cf_cd
    yh = 0.0 * vr
    nh = 0.0 * vr
    xl = -h.cf_len / 2.0
    for _ in range(CROSSFLOW_STRIPS + 1):
        s = vr + xl * r
        ucf = abs(s) * s
        yh = yh - k * ucf * dx
        nh = nh - k * xl * ucf * dx
        xl = xl + dx
    return yh, nh


def lift_drag(h: Hull6, alpha: Any, ur: Any) -> tuple[Any, Any]:
    """Hull lift and drag for the angle of attack ``alpha`` (surge and heave; Fossen's ``forceLiftDrag``).

    Linear lift ``CL = CL_alpha alpha`` with ``CL_alpha = pi AR / (1 + sqrt(1 + (AR/2)^2))``,
    drag ``CD = CD_0 + CL^2 / (pi e AR)`` (Oswald number ``e = 0.7``), ``AR = span^2 / area``.
    """
    ar = h.ld_span * h.ld_span / maximum(h.ld_area, 1e-12)
    cl_alpha = pi * ar / (1.0 + sqrt(1.0 + (ar / 2.0) ** 2))
    cl = cl_alpha * alpha
    cd = h.ld_cd0 + cl * cl / (pi * 0.7 * ar)
    f_drag = 0.5 * h.rho * ur * ur * h.ld_area * cd
    f_lift = 0.5 * h.rho * ur * ur * h.ld_area * cl
    ca, sa = cos(alpha), sin(alpha)
    return ca * (-f_drag) - sa * (-f_lift), sa * (-f_drag) + ca * (-f_lift)


def damping_times(h: Hull6, nr: Any, ur: Any) -> Vec6:
    """``D(nu_r) nu_r``: linear (surge and sway faded by ``exp(-fade U_r)``) plus quadratic, diagonal."""
    f = exp(-h.fade * ur)
    return (
        h.d0 * f * nr[0] + h.q0 * abs(nr[0]) * nr[0],
        h.d1 * f * nr[1] + h.q1 * abs(nr[1]) * nr[1],
        h.d2 * nr[2] + h.q2 * abs(nr[2]) * nr[2],
        h.d3 * nr[3] + h.q3 * abs(nr[3]) * nr[3],
        h.d4 * nr[4] + h.q4 * abs(nr[4]) * nr[4],
        h.d5 * nr[5] + h.q5 * abs(nr[5]) * nr[5],
    )


def relative_velocity(h: Hull6, eta: Any, nu: Any) -> tuple[Vec6, Vec6]:
    """``(nu_r, d/dt nu_c)``: the velocity relative to the current and the current's rate in {b}."""
    uc, vc, zc = current_body(h, eta[5])
    nr = (nu[0] - uc, nu[1] - vc, nu[2] - zc, nu[3] + zc, nu[4] + zc, nu[5] + zc)
    dnc = (nu[5] * vc, -nu[5] * uc, zc, zc, zc, zc)
    return nr, dnc


def hull_forces(h: Hull6, eta: Any, nu: Any) -> tuple[Vec6, Vec6]:
    """``(tau_hull - C(nu_r) nu_r - D(nu_r) nu_r - g(eta), d/dt nu_c)``: every force but the control."""
    nr, dnc = relative_velocity(h, eta, nu)
    ur = sqrt(nr[0] * nr[0] + nr[1] * nr[1] + nr[2] * nr[2])
    alpha = arctan2(nr[2], nr[0])
    c = mat6_sum(coriolis_matrix(h.MRB, nr), masked(coriolis_matrix(h.MA, nr), h.ca_mask))
    cn = mat6_times(c, nr)
    dn = damping_times(h, nr, ur)
    lx, lz = lift_drag(h, alpha, ur)
    cy, cnn = crossflow(h, nr[1], nr[5])
    g = restoring(h, eta[3], eta[4])
    z = 0.0 * ur
    hull = (lx, cy, lz, z, z, cnn)
    return (
        hull[0] - (cn[0] + dn[0]) - g[0],
        hull[1] - (cn[1] + dn[1]) - g[1],
        hull[2] - (cn[2] + dn[2]) - g[2],
        hull[3] - (cn[3] + dn[3]) - g[3],
        hull[4] - (cn[4] + dn[4]) - g[4],
        hull[5] - (cn[5] + dn[5]) - g[5],
    ), dnc


def body_acceleration(h: Hull6, eta: Any, nu: Any, tau: Any) -> Vec6:
    """``nu_dot = d/dt nu_c + M^-1 (tau + tau_hull - C(nu_r) nu_r - D(nu_r) nu_r - g(eta))``."""
    f, dnc = hull_forces(h, eta, nu)
    a = mat6_times(h.Minv, (tau[0] + f[0], tau[1] + f[1], tau[2] + f[2], tau[3] + f[3], tau[4] + f[4], tau[5] + f[5]))
    return dnc[0] + a[0], dnc[1] + a[1], dnc[2] + a[2], dnc[3] + a[3], dnc[4] + a[4], dnc[5] + a[5]


def hull_derivatives(h: Hull6, eta: Any, nu: Any, tau: Any) -> tuple[Vec6, Vec6]:
    """``(eta_dot, nu_dot)`` of the hull under a generalized force ``tau`` (a :class:`PlantSpec` derivatives)."""
    return euler_kinematics(eta, nu), body_acceleration(h, eta, nu, tau)


def remus_derivatives(p: Remus6, eta: Any, nu: Any, tau: Any) -> tuple[Vec6, Vec6]:
    """:func:`hull_derivatives` of a REMUS-type vehicle (the control force computed by the actuator block)."""
    return hull_derivatives(p.hull, eta, nu, tau)


# ---------------------------------------------------------------- REMUS 100 actuators
def saturate(x: Any, limit: Any) -> Any:
    """``x`` clipped to ``[-limit, limit]``."""
    return minimum(maximum(x, -limit), limit)


def fin_forces(p: Remus6, nr: Any, dr: Any, ds: Any, x_prop: Any, k_prop: Any) -> Vec6:
    """The generalized force of the fins (rudder ``dr``, stern plane ``ds``) and the propeller's thrust and torque."""
    a, h = p.act, p.hull
    urh2 = nr[0] * nr[0] + nr[1] * nr[1]
    urv2 = nr[0] * nr[0] + nr[2] * nr[2]
    urh, urv = sqrt(urh2), sqrt(urv2)
    x_r = -0.5 * h.rho * urh**2 * a.a_r * a.cl_r * dr * dr
    x_s = -0.5 * h.rho * urv**2 * a.a_s * a.cl_s * ds * ds
    y_r = -0.5 * h.rho * urh**2 * a.a_r * a.cl_r * dr
    z_s = -0.5 * h.rho * urv**2 * a.a_s * a.cl_s * ds
    return (
        (1.0 - a.t_prop) * x_prop + x_r + x_s,
        y_r,
        z_s,
        k_prop * a.k_scale,
        -1.0 * a.x_s * z_s,
        a.x_r * y_r,
    )


def remus_control_force(p: Remus6, eta: Any, nu: Any, act: Any) -> Vec6:
    """The generalized force of the actuators at their actual values ``act = (delta_r, delta_s, n)``."""
    a, h = p.act, p.hull
    dr, ds, nn = saturate(act[0], a.delta_max), saturate(act[1], a.delta_max), saturate(act[2], a.n_max)
    nr, _ = relative_velocity(h, eta, nu)
    u_speed = sqrt(nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2])
    rps = nn / 60.0
    va = a.wake * u_speed
    fwd = (rps > 0.0) * 1.0
    x_prop = h.rho * a.d_prop**4 * (a.kt0 * abs(rps) * rps + fwd * ((a.kt_max - a.kt0) / a.ja_max * (va / a.d_prop) * abs(rps)))
    k_prop = h.rho * a.d_prop**5 * (a.kq0 * abs(rps) * rps + fwd * ((a.kq_max - a.kq0) / a.ja_max * (va / a.d_prop) * abs(rps)))
    return fin_forces(p, nr, dr, ds, x_prop, k_prop)


def remus_actuator_rates(p: Remus6, act: Any, cmd: Any) -> Vec3:
    """First-order actuator dynamics ``(cmd - sat(act)) / T`` of the rudder, stern plane and propeller."""
    a = p.act
    return (
        (cmd[0] - saturate(act[0], a.delta_max)) / a.t_delta,
        (cmd[1] - saturate(act[1], a.delta_max)) / a.t_delta,
        (cmd[2] - saturate(act[2], a.n_max)) / a.t_n,
    )


def remus_rates(p: Remus6, eta: Any, nu: Any, act: Any, cmd: Any) -> tuple[Vec6, Vec6, Vec3]:
    """``(eta_dot, nu_dot, act_dot)`` of a REMUS-type vehicle under actuator commands ``cmd``."""
    tau = remus_control_force(p, eta, nu, act)
    eta_dot, nu_dot = hull_derivatives(p.hull, eta, nu, tau)
    return eta_dot, nu_dot, remus_actuator_rates(p, act, cmd)


#: The step (rad) of the forward differences of :func:`restoring_slopes`.
RESTORING_SLOPE_STEP = 1e-6


def _slope6(a: Any, b: Any, eps: Any) -> Vec6:
    return (
        (a[0] - b[0]) / eps,
        (a[1] - b[1]) / eps,
        (a[2] - b[2]) / eps,
        (a[3] - b[3]) / eps,
        (a[4] - b[4]) / eps,
        (a[5] - b[5]) / eps,
    )


def restoring_slopes(h: Hull6, phi: Any, theta: Any, eps: Any = RESTORING_SLOPE_STEP) -> tuple[Vec6, Vec6]:
    """The restoring moments' part of the body acceleration's derivative by roll and by pitch,
    ``-M^-1 dg/dphi`` and ``-M^-1 dg/dtheta`` at ``(phi, theta)``, by forward differences of step ``eps`` (what a
    model-aided navigation filter puts in its transition matrix: :class:`shoal.sensing.navigation6.Navigation6`)."""
    g0 = restoring(h, phi, theta)
    m1 = mat6_times(h.Minv, _slope6(restoring(h, phi + eps, theta), g0, eps))
    m2 = mat6_times(h.Minv, _slope6(restoring(h, phi, theta + eps), g0, eps))
    return (-m1[0], -m1[1], -m1[2], -m1[3], -m1[4], -m1[5]), (-m2[0], -m2[1], -m2[2], -m2[3], -m2[4], -m2[5])


def remus_euler_step(p: Remus6, h: Any, eta: Any, nu: Any, act: Any, cmd: Any) -> tuple[Vec6, Vec6, Vec3]:
    """One step ``h`` of Fossen's own scheme for a REMUS-type vehicle: forward Euler on the velocity and the
    actuator states (from the held, saturated actuators), then the pose from the new velocity (his ``remus100.py``
    main loop).  Returns ``(eta, nu, act)`` after the step."""
    _, nd, ad = remus_rates(p, eta, nu, act, cmd)
    a = p.act
    nu1 = (nu[0] + h * nd[0], nu[1] + h * nd[1], nu[2] + h * nd[2], nu[3] + h * nd[3], nu[4] + h * nd[4], nu[5] + h * nd[5])
    act1 = (
        saturate(act[0], a.delta_max) + h * ad[0],
        saturate(act[1], a.delta_max) + h * ad[1],
        saturate(act[2], a.n_max) + h * ad[2],
    )
    ed = euler_kinematics(eta, nu1)
    eta1 = (
        eta[0] + h * ed[0],
        eta[1] + h * ed[1],
        eta[2] + h * ed[2],
        eta[3] + h * ed[3],
        eta[4] + h * ed[4],
        eta[5] + h * ed[5],
    )
    return eta1, nu1, act1


# ---------------------------------------------------------------- REMUS 100 actuator faults (shoal.faults.remus_faults)
#: A REMUS actuator fault's kind as a number (``shoal.faults.remus_faults.fault_numbers``): none, a fin stuck, a fin
#: hard over, the propeller's loss of effectiveness.
REMUS_NO_FAULT, REMUS_STUCK, REMUS_HARD_OVER, REMUS_LOE = -1, 0, 1, 2


def remus_fin_hold(kind: Any, onset: Any, held: Any, t: Any, act: Any, j: Any, stuck: Any, delta_max: Any) -> Any:
    """``(act, stuck)`` after a stuck or hard-over fin ``j`` at time ``t`` (numbers only: it branches).

    From the onset the fin stays at ``stuck``, set the first time: ``copysign(delta_max, held)`` for a hard-over,
    ``held`` (rad) for a fin stuck at a given angle, the fin's angle at that time where ``held`` is nan.  ``stuck`` is
    nan until then; other kinds leave ``act`` as it is."""
    if (kind != REMUS_STUCK and kind != REMUS_HARD_OVER) or t < onset:
        return act, stuck
    if stuck != stuck:  # nan: not set yet
        if kind == REMUS_HARD_OVER:
            stuck = copysign(delta_max, held)
        elif held != held:
            stuck = act[j]
        else:
            stuck = held
    return (stuck if j == 0 else act[0], stuck if j == 1 else act[1], stuck if j == 2 else act[2]), stuck


def remus_step_with_faults(
    p: Remus6, h: Any, t: Any, eta: Any, nu: Any, act: Any, cmd: Any, kind: Any, j: Any, onset: Any, held: Any,
    factor: Any, stuck: Any,
) -> tuple[Vec6, Vec6, Vec3, Any]:  # fmt: skip
    """:func:`remus_euler_step` from ``t`` through the vehicle's actuator fault: ``(eta, nu, act, stuck)`` after it.

    The fault (``kind`` one of ``REMUS_*``, actuator ``j``, ``onset``, ``held`` as :func:`remus_fin_hold` reads it,
    ``factor = sqrt(1 - severity)`` of a propeller loss): a fin held at the step's start and end; a propeller losing
    effectiveness driven and acting at ``factor`` of its speed (its shaft, the actuator state, turns as commanded)."""
    dmax = p.act.delta_max
    act, stuck = remus_fin_hold(kind, onset, held, t, act, j, stuck, dmax)
    lo = kind == REMUS_LOE and t >= onset
    c = factor if lo else 1.0
    a_in = (act[0], act[1], act[2] * c) if lo else act
    c_in = (cmd[0], cmd[1], cmd[2] * c) if lo else cmd
    e1, n1, a1 = remus_euler_step(p, h, eta, nu, a_in, c_in)
    a1 = (a1[0], a1[1], a1[2] / c) if lo else a1
    a1, stuck = remus_fin_hold(kind, onset, held, t + h, a1, j, stuck, dmax)
    return e1, n1, a1, stuck


# ---------------------------------------------------------------- attitude as a unit quaternion
#: Largest |pitch| (deg) an Euler-angle run accepts: ``T(Theta)`` has ``1 / cos(theta)`` (singular at 90 deg).
EULER_PITCH_LIMIT_DEG = 89.0


def euler_to_quaternion(phi: Any, theta: Any, psi: Any) -> tuple[Any, Any, Any, Any]:
    """The unit quaternion ``(eta, eps1, eps2, eps3)`` of zyx Euler angles (Fossen 2021, eq. 2.83; his ``euler2q``)."""
    cp, sp = cos(0.5 * phi), sin(0.5 * phi)
    ct, st = cos(0.5 * theta), sin(0.5 * theta)
    cy, sy = cos(0.5 * psi), sin(0.5 * psi)
    return (
        cp * ct * cy + sp * st * sy,
        sp * ct * cy - cp * st * sy,
        cp * st * cy + sp * ct * sy,
        cp * ct * sy - sp * st * cy,
    )


def quaternion_to_euler(qe: Any, q1: Any, q2: Any, q3: Any) -> Vec3:
    """zyx Euler angles of a unit quaternion from ``R(q)`` (his ``q2euler``): ``theta`` in [-90, 90] deg."""
    r = quaternion_rotation(qe, q1, q2, q3)
    s = minimum(maximum(-r[6], -1.0), 1.0)
    return arctan2(r[7], r[8]), arctan2(s, sqrt(maximum(1.0 - s * s, 0.0))), arctan2(r[3], r[0])


def restoring_rotation(h: Hull6, r: Any) -> Vec6:
    """``g`` of a submerged body from the rotation matrix (row-major), valid at any attitude (Fossen's ``gRvect``).

    Equal to :func:`restoring` with ``sin(theta) = -R31``, ``cos(theta) sin(phi) = R32``, ``cos(theta) cos(phi) = R33``.
    """
    r31, r32, r33 = r[6], r[7], r[8]
    wb = h.W - h.B
    gx, gy, gz = h.xg * h.W - h.xb * h.B, h.yg * h.W - h.yb * h.B, h.zg * h.W - h.zb * h.B
    return (
        -wb * r31,
        -wb * r32,
        -wb * r33,
        -gy * r33 + gz * r32,
        -gz * r31 + gx * r33,
        -gx * r32 + gy * r31,
    )


# ---------------------------------------------------------------- a 3-D current (shoal.models.current3d)
def transpose_times(r: Any, v0: Any, v1: Any, v2: Any) -> Vec3:
    """``R^T v`` for a row-major rotation ``r``: an NED vector in the body frame."""
    return (
        r[0] * v0 + r[3] * v1 + r[6] * v2,
        r[1] * v0 + r[4] * v1 + r[7] * v2,
        r[2] * v0 + r[5] * v1 + r[8] * v2,
    )


def current_in_body(r: Any, nu: Any, vn: Any, an: Any) -> tuple[Vec6, Vec6]:
    """``(nu_r, d/dt nu_c)`` for an NED current ``vn`` whose rate along the path is ``an`` (both 3-vectors).

    ``nu_c = [R^T v_c^n; 0]`` and ``d/dt nu_c = [nu_c x omega + R^T dv_c^n/dt; 0]`` (the body frame
    turning under the current, ``-S(omega) nu_c``, and the current's own change); ``nu_r = nu - nu_c``.
    """
    c0, c1, c2 = transpose_times(r, vn[0], vn[1], vn[2])
    a0, a1, a2 = transpose_times(r, an[0], an[1], an[2])
    p, q, rr = nu[3], nu[4], nu[5]
    z = 0.0 * c0
    nr = (nu[0] - c0, nu[1] - c1, nu[2] - c2, p, q, rr)
    dnc = (c1 * rr - c2 * q + a0, c2 * p - c0 * rr + a1, c0 * q - c1 * p + a2, z, z, z)
    return nr, dnc


def relative_forces(h: Hull6, nr: Any, g: Any) -> Vec6:
    """``tau_hull - C(nu_r) nu_r - D(nu_r) nu_r - g``: :func:`hull_forces` for a given ``nu_r`` and ``g``."""
    ur = sqrt(nr[0] * nr[0] + nr[1] * nr[1] + nr[2] * nr[2])
    alpha = arctan2(nr[2], nr[0])
    c = mat6_sum(coriolis_matrix(h.MRB, nr), masked(coriolis_matrix(h.MA, nr), h.ca_mask))
    cn = mat6_times(c, nr)
    dn = damping_times(h, nr, ur)
    lx, lz = lift_drag(h, alpha, ur)
    cy, cnn = crossflow(h, nr[1], nr[5])
    z = 0.0 * ur
    hull = (lx, cy, lz, z, z, cnn)
    return (
        hull[0] - (cn[0] + dn[0]) - g[0],
        hull[1] - (cn[1] + dn[1]) - g[1],
        hull[2] - (cn[2] + dn[2]) - g[2],
        hull[3] - (cn[3] + dn[3]) - g[3],
        hull[4] - (cn[4] + dn[4]) - g[4],
        hull[5] - (cn[5] + dn[5]) - g[5],
    )


def acceleration_relative(h: Hull6, nr: Any, dnc: Any, g: Any, tau: Any) -> Vec6:
    """``nu_dot = d/dt nu_c + M^-1 (tau + tau_hull(nu_r) - C(nu_r) nu_r - D(nu_r) nu_r - g)``."""
    f = relative_forces(h, nr, g)
    a = mat6_times(h.Minv, (tau[0] + f[0], tau[1] + f[1], tau[2] + f[2], tau[3] + f[3], tau[4] + f[4], tau[5] + f[5]))
    return dnc[0] + a[0], dnc[1] + a[1], dnc[2] + a[2], dnc[3] + a[3], dnc[4] + a[4], dnc[5] + a[5]


def pose_rotation(pose: Any, quaternion: bool) -> tuple[Any, ...]:
    """``R`` of a pose: ``(x, y, z, phi, theta, psi)`` (Euler) or ``(x, y, z, eta, eps1, eps2, eps3)`` (quaternion)."""
    if quaternion:
        return quaternion_rotation(pose[3], pose[4], pose[5], pose[6])
    return rotation(pose[3], pose[4], pose[5])


def pose_rates(pose: Any, nu: Any, quaternion: bool, gain: Any) -> tuple[Any, ...]:
    """The pose's rate: :func:`euler_kinematics` (6) or :func:`quaternion_kinematics` with ``gain`` (7)."""
    if quaternion:
        return quaternion_kinematics(pose, nu, gain)
    return euler_kinematics(pose, nu)


def hull_rates_in_current(
    h: Hull6, pose: Any, nu: Any, tau: Any, vn: Any, an: Any, quaternion: bool = False, gain: Any = 0.0
) -> tuple[tuple[Any, ...], Vec6]:
    """``(pose_dot, nu_dot)`` of the hull under ``tau`` in an NED current ``vn`` (rate ``an``), any attitude form.

    The current is mapped by the full rotation (:func:`current_in_body`), the restoring forces by
    :func:`restoring_rotation`; ``hull.vc`` and ``hull.beta_c`` (Fossen's yaw-only current) are not used.
    ``gain`` is the norm-keeping gain of :func:`quaternion_kinematics` (1/s; quaternion form only).
    """
    r = pose_rotation(pose, quaternion)
    nr, dnc = current_in_body(r, nu, vn, an)
    return pose_rates(pose, nu, quaternion, gain), acceleration_relative(h, nr, dnc, restoring_rotation(h, r), tau)


def remus_force_relative(p: Remus6, nu: Any, nr: Any, act: Any) -> Vec6:
    """:func:`remus_control_force` for a given relative velocity ``nu_r`` (the advance speed from the ground speed)."""
    a, h = p.act, p.hull
    dr, ds, nn = saturate(act[0], a.delta_max), saturate(act[1], a.delta_max), saturate(act[2], a.n_max)
    u_speed = sqrt(nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2])
    rps = nn / 60.0
    va = a.wake * u_speed
    fwd = (rps > 0.0) * 1.0
    x_prop = h.rho * a.d_prop**4 * (a.kt0 * abs(rps) * rps + fwd * ((a.kt_max - a.kt0) / a.ja_max * (va / a.d_prop) * abs(rps)))
    k_prop = h.rho * a.d_prop**5 * (a.kq0 * abs(rps) * rps + fwd * ((a.kq_max - a.kq0) / a.ja_max * (va / a.d_prop) * abs(rps)))
    return fin_forces(p, nr, dr, ds, x_prop, k_prop)


def remus_rates_in_current(
    p: Remus6, pose: Any, nu: Any, act: Any, cmd: Any, vn: Any, an: Any, quaternion: bool = False,
    gain: Any = 0.0,
) -> tuple[tuple[Any, ...], Vec6, Vec3]:  # fmt: skip
    """:func:`remus_rates` in a 3-D current and with either attitude form (:func:`hull_rates_in_current`)."""
    r = pose_rotation(pose, quaternion)
    nr, dnc = current_in_body(r, nu, vn, an)
    tau = remus_force_relative(p, nu, nr, act)
    nu_dot = acceleration_relative(p.hull, nr, dnc, restoring_rotation(p.hull, r), tau)
    return pose_rates(pose, nu, quaternion, gain), nu_dot, remus_actuator_rates(p, act, cmd)
