"""The REMUS 100's depth, heading and speed autopilots as pure functions of plain numbers (both engines' source).

The laws, their citations and their gains' meaning are those of :mod:`shoal.vehicles.remus_autopilot` (the
validated gains, :class:`~shoal.vehicles.remus_autopilot.AutopilotGains`, whose ``params`` are the named tuples
here, limits in radians and the heading PID's gains placed once).  The numpy loop of a path-following run calls
these functions vehicle by vehicle; the compiled fleet step (:mod:`shoal.sim.engines.remus_control`) calls the same
functions, compiled from this source, for the whole fleet.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from shoal.models.navigation import wrap

__all__ = [
    "AutopilotParams",
    "AutopilotState",
    "DepthParams",
    "HeadingParams",
    "SpeedParams",
    "autopilot_step",
    "speed_rpm",
    "ssa",
    "vehicle_commands",
]


class HeadingParams(NamedTuple):
    """The heading autopilot's numbers: ``smc`` (Fossen's sliding-mode law, else the PID), the PID's ``kp``, ``kd``,
    ``ki``, the rudder limit (rad), the Nomoto model, the sliding-mode gains and the reference model (rate limit in
    rad/s)."""

    smc: bool
    kp: float
    kd: float
    ki: float
    rudder_limit: float
    k_nomoto: float
    t_nomoto: float
    smc_lambda: float
    smc_phi_b: float
    smc_k_d: float
    smc_k_sigma: float
    ref_wn: float
    ref_zeta: float
    ref_rate_max: float


class DepthParams(NamedTuple):
    """The successive-loop depth autopilot's numbers (limits in rad)."""

    wn_ref: float
    kp_z: float
    t_z: float
    kp_theta: float
    kd_theta: float
    ki_theta: float
    k_w: float
    pitch_limit: float
    stern_limit: float


class SpeedParams(NamedTuple):
    """The speed autopilot's numbers: the nominal surge speed (m/s), the rpm feedforward, the PI, the rpm limit."""

    speed: float
    rpm_per_speed: float
    kp: float
    ki: float
    rpm_limit: float


class AutopilotParams(NamedTuple):
    """The three autopilots' numbers."""

    heading: HeadingParams
    depth: DepthParams
    speed: SpeedParams


class AutopilotState(NamedTuple):
    """Integrator and filter states of the autopilots."""

    psi_int: float = 0.0
    z_ref: float = 0.0
    z_int: float = 0.0
    theta_int: float = 0.0
    u_int: float = 0.0
    psi_ref: float = 0.0
    r_ref: float = 0.0
    a_ref: float = 0.0


#: The smallest signed angle (Fossen's ``ssa``): an angle wrapped to ``[-pi, pi)``, :func:`shoal.models.navigation.wrap`
#: (a compiled kernel calling this module registers ``shoal.models.navigation`` for it).
ssa = wrap


def _heading_pid(h: HeadingParams, e_psi: Any, r: Any, e_int: Any, dt: Any) -> tuple[Any, Any]:
    raw = -h.kp * e_psi - h.kd * r - h.ki * e_int
    cmd = min(max(raw, -h.rudder_limit), h.rudder_limit)
    # conditional integration (anti-windup): no integration while the rudder saturates
    return cmd, e_int + (dt * e_psi if cmd == raw else 0.0)


def _reference3(h: HeadingParams, psi_cmd: Any, st: AutopilotState, dt: Any) -> tuple[Any, Any, Any]:
    # Fossen's refModel3 on the heading (the error wrapped to [-pi, pi)), forward Euler, rate limit
    wn, z2 = h.ref_wn, 2.0 * h.ref_zeta + 1.0
    jerk = wn**3 * ssa(psi_cmd - st.psi_ref) - z2 * wn**2 * st.r_ref - z2 * wn * st.a_ref
    rmax = h.ref_rate_max
    r_ref = min(max(st.r_ref + dt * st.a_ref, -rmax), rmax)
    return ssa(st.psi_ref + dt * st.r_ref), r_ref, st.a_ref + dt * jerk


def _smc(h: HeadingParams, psi: Any, r: Any, st: AutopilotState, dt: Any) -> tuple[Any, Any]:
    lam, e_x, e_v = h.smc_lambda, ssa(psi - st.psi_ref), r - st.r_ref
    v_r_dot = st.a_ref - 2.0 * lam * e_v - lam**2 * e_x
    v_r = st.r_ref - 2.0 * lam * e_x - lam**2 * st.psi_int
    sigma = e_v + 2.0 * lam * e_x + lam**2 * st.psi_int
    switch = min(max(sigma / h.smc_phi_b, -1.0), 1.0)
    raw = (h.t_nomoto * v_r_dot + v_r - h.smc_k_d * sigma - h.smc_k_sigma * switch) / h.k_nomoto
    return min(max(raw, -h.rudder_limit), h.rudder_limit), st.psi_int + dt * e_x


def _pitch_law(d: DepthParams, theta: Any, theta_d: Any, q: Any, w: Any, st: AutopilotState, dt: Any) -> tuple[Any, Any]:
    e = ssa(theta - theta_d)
    # Fossen's delta_s = -(Kp e + Kd q + Ki int + K_w w); the stern-plane command is -delta_s
    cmd = d.kp_theta * e + d.kd_theta * q + d.ki_theta * st.theta_int + d.k_w * w
    return min(max(cmd, -d.stern_limit), d.stern_limit), st.theta_int + dt * e


def autopilot_step(
    p: AutopilotParams,
    st: AutopilotState,
    eta: Any,
    nu: Any,
    psi_d: Any,
    depth_d: Any,
    use_los: bool,
    theta_los: Any,
    dt: Any,
) -> tuple[tuple[Any, Any, Any], AutopilotState]:
    """Actuator commands ``(rudder rad, stern plane rad, rpm at the nominal speed)`` for the references and the new
    state.

    ``use_los``: the pitch reference is ``theta_los`` (the vertical guidance's; the heave-velocity feedback off),
    else the depth autopilot's from the depth error (``theta_los`` unread).
    """
    h, d, s = p.heading, p.depth, p.speed
    if h.smc:
        rudder, psi_int = _smc(h, eta[5], nu[5], st, dt)
        ref = _reference3(h, psi_d, st, dt)
    else:
        rudder, psi_int = _heading_pid(h, ssa(eta[5] - psi_d), nu[5], st.psi_int, dt)
        ref = (psi_d, 0.0, 0.0)
    a = math.exp(-dt * d.wn_ref)
    z_ref = a * st.z_ref + (1.0 - a) * depth_d
    lim = d.pitch_limit
    if use_los:
        theta_d, w = theta_los, 0.0
    else:
        theta_d, w = d.kp_z * ((eta[2] - st.z_ref) + st.z_int / d.t_z), nu[2]
    theta_d = min(max(theta_d, -lim), lim)
    stern, theta_int = _pitch_law(d, eta[4], theta_d, nu[4], w, st, dt)
    e_u = s.speed - nu[0]
    rpm = min(max(s.rpm_per_speed * s.speed + s.kp * e_u + s.ki * st.u_int, -s.rpm_limit), s.rpm_limit)
    new = AutopilotState(psi_int, z_ref, st.z_int + dt * (eta[2] - st.z_ref), theta_int, st.u_int + dt * e_u,
                         ref[0], ref[1], ref[2])  # fmt: skip
    return (rudder, stern, rpm), new


def speed_rpm(s: SpeedParams, u_d: Any, u: Any, u_int: Any, dt: Any) -> tuple[Any, Any]:
    """The speed autopilot on a varying reference ``u_d`` (the coordination's): the rpm and the new integral
    (conditional integration: none while the propeller saturates)."""
    e = u_d - u
    raw = s.rpm_per_speed * u_d + s.kp * e + s.ki * u_int
    rpm = min(max(raw, -s.rpm_limit), s.rpm_limit)
    return rpm, u_int + (dt * e if rpm == raw else 0.0)


def vehicle_commands(
    p: AutopilotParams,
    st: AutopilotState,
    eta: Any,
    nu: Any,
    psi_d: Any,
    theta_d: Any,
    z_d: Any,
    u_d: Any,
    u_int: Any,
    active: bool,
    los_vertical: bool,
    stop_propeller: bool,
    abort_speed: Any,
    dt: Any,
) -> tuple[tuple[Any, Any, Any], AutopilotState, Any]:
    """A path-following vehicle's commands ``(rudder, stern plane, rpm)``, its new autopilot state and speed integral.

    An ``active`` vehicle follows the guidance (``psi_d``, the depth ``z_d``, the pitch ``theta_d`` with
    ``los_vertical``) at the coordination's speed ``u_d``; one out of the formation surfaces (depth 0, the depth
    autopilot) at ``abort_speed``, its propeller stopped with ``stop_propeller`` (its stern plane failed).
    """
    depth, speed = (z_d, u_d) if active else (0.0, abort_speed)
    (rudder, stern, _), new = autopilot_step(p, st, eta, nu, psi_d, depth, los_vertical and active, theta_d, dt)
    rpm, u_int = speed_rpm(p.speed, speed, nu[0], u_int, dt)
    if not active and stop_propeller:
        rpm = 0.0
    return (rudder, stern, rpm), new, u_int
