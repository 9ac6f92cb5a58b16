"""Open-loop runs of a 6-DOF vehicle: actuator commands as expressions of time.

A model is checked against another implementation by driving both with the same commands,
for example Fossen's REMUS 100 step inputs (``docs/six-dof.md``)::

    open_loop(get_six_dof_vehicle("remus100"),
              {"rudder_deg": "5*(1 - step(t - 100))", "stern_plane_deg": "-5*(1 - step(t - 50))",
               "propeller_rpm": "1525"}, t_final=200.0, dt=0.02, integrator="fossen")

Integrators:

- ``"fossen"``: Fossen's own scheme (PythonVehicleSimulator's ``mainLoop.simulate``): forward
  Euler on the velocity and the actuator states from the state at step k (the actuator value
  clipped to its limit before the step, as his ``dynamics`` does), then the pose from the *new*
  velocity with the kinematics at the old pose, ``eta_{k+1} = eta_k + h J(eta_k) nu_{k+1}``;
- ``"rk4"``: the classical Runge-Kutta method on (pose, velocity, actuator states), the commands
  evaluated at each stage's time.

Attitude (``attitude``): ``"euler"`` integrates the zyx Euler angles (``J(Theta)``, singular at
``theta = +-90 deg``: a run whose pitch passes :data:`~shoal.models.fossen6.EULER_PITCH_LIMIT_DEG`
stops with an error that names the quaternion option); ``"quaternion"`` integrates the unit
quaternion (``q_dot = T(q) omega``, Fossen 2021, eq. 2.93, with the norm-keeping gain
``quaternion_gain``, 0 by default) and renormalises it after every step (as Fossen's
``gnc.quaternion`` does), so the norm is 1 to round-off; the result's ``eta`` then holds the Euler
angles of the quaternion (``phi`` and ``psi`` unwrapped) and ``quaternion`` the quaternion itself.

A 3-D current (``current3d``, a :class:`shoal.models.current3d.CurrentAt3D`) enters through the
full rotation (:func:`shoal.models.fossen6.current_in_body`); without it, and with Euler angles, the
run is the original one (Fossen's horizontal current mapped by the yaw, to the bit).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ExpressionError, ModelError, SimulationError
from shoal.math.expr import Expression
from shoal.models import fossen6 as f6
from shoal.models.current3d import CurrentAt3D, UniformCurrent3D
from shoal.models.thruster_dynamics import thruster_step
from shoal.vehicles.six_dof import OPEN_LOOP_COMMANDS, SixDofVehicle, get_six_dof_vehicle, six_dof_vehicles_from_file
from shoal.vehicles.thrusters import (
    ThrusterVehicle,
    bundled_thruster_vehicles,
    is_thruster_file,
    thruster_vehicles_from_file,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "ATTITUDES",
    "INTEGRATORS",
    "OpenLoopCheck",
    "OpenLoopResult",
    "bundled_open_loop_names",
    "command_function",
    "fossen_step",
    "load_open_loop",
    "open_loop",
    "result_columns",
    "result_table",
    "rk4_hull_step",
    "thruster_command_function",
    "thruster_open_loop",
]

#: The integrators of :func:`open_loop`.
INTEGRATORS = ("fossen", "rk4")
#: The attitude representations of :func:`open_loop`.
ATTITUDES = ("euler", "quaternion")

Attitude = Literal["euler", "quaternion"]

_TO_SI = (np.pi / 180.0, np.pi / 180.0, 1.0)  # degrees -> rad for the fins, rpm as it is


@dataclass(frozen=True)
class OpenLoopResult:
    """An open-loop run: samples at ``t`` (K,) of the pose and velocity (K, 6), the commands and actual actuators (K, a).

    Actuators are ``(rudder rad, stern plane rad, propeller rpm)`` of a REMUS-kind vehicle, the
    thrusts (N) ``thrust_0 ..`` of a thruster vehicle (``actuators`` names them).
    """

    t: FloatArray
    eta: FloatArray
    nu: FloatArray
    command: FloatArray
    actual: FloatArray
    integrator: str
    actuators: tuple[str, ...] = ("rudder", "stern_plane", "rpm")
    attitude: str = "euler"
    quaternion: FloatArray | None = None


def command_function(commands: Mapping[str, str | float]) -> Callable[[float], tuple[float, float, float]]:
    """The commands ``{name: expression of t}`` as a function of time returning SI values.

    Names are :data:`~shoal.vehicles.six_dof.OPEN_LOOP_COMMANDS` (a missing one is 0); an unknown
    name or a bad expression is a :class:`ModelError` naming it.
    """
    unknown = sorted(set(commands) - set(OPEN_LOOP_COMMANDS))
    if unknown:
        raise ModelError(f"unknown open-loop command {unknown[0]!r}; the commands are {', '.join(OPEN_LOOP_COMMANDS)}")
    exprs: list[Expression] = []
    for name in OPEN_LOOP_COMMANDS:
        text = commands.get(name, "0")
        try:
            exprs.append(Expression(str(text), ("t",)))
        except ExpressionError as exc:
            raise ModelError(f"open-loop command {name}: {exc}") from None

    def at(t: float) -> tuple[float, float, float]:
        v = [float(e.evaluate(t=t)) * k for e, k in zip(exprs, _TO_SI, strict=True)]
        return v[0], v[1], v[2]

    return at


def thruster_command_function(commands: Mapping[str, str | float], m: int) -> Callable[[float], FloatArray]:
    """Thruster commands ``{"thrust_J": expression of t}`` (N; a missing one is 0) as a function of time, (m,)."""
    names = [f"thrust_{j}" for j in range(m)]
    unknown = sorted(set(commands) - set(names))
    if unknown:
        raise ModelError(f"unknown open-loop command {unknown[0]!r}; this vehicle's commands are thrust_0 .. thrust_{m - 1} (N)")
    exprs: list[Expression] = []
    for name in names:
        try:
            exprs.append(Expression(str(commands.get(name, "0")), ("t",)))
        except ExpressionError as exc:
            raise ModelError(f"open-loop command {name}: {exc}") from None

    def at(t: float) -> FloatArray:
        return np.array([float(e.evaluate(t=t)) for e in exprs], dtype=float)

    return at


def thruster_open_loop(
    vehicle: ThrusterVehicle,
    commands: Mapping[str, str | float],
    t_final: float,
    dt: float,
    integrator: Literal["fossen", "rk4"] = "fossen",
    current: tuple[float, float] = (0.0, 0.0),
    *,
    attitude: Attitude = "euler",
    current3d: CurrentAt3D | None = None,
    quaternion_gain: float = 0.0,
) -> OpenLoopResult:
    """Drive a thruster vehicle with thrust commands (expressions of ``t``, N) from rest at the origin.

    Each step the thrusters respond to the command at ``t_k`` (:func:`shoal.models.thruster_dynamics.thruster_step`:
    saturation, rate limit, exact first order over the step) and their force ``B f`` is held over the step;
    the hull is integrated by Fossen's scheme (Euler on the velocity, the pose from the new velocity) or RK4.
    ``attitude``, ``current3d`` and ``quaternion_gain`` as for :func:`open_loop` (``current``, Fossen's
    horizontal current, then becomes a uniform 3-D current mapped by the full rotation).
    """
    if integrator not in INTEGRATORS:
        raise SimulationError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    if not (dt > 0 and t_final > 0):
        raise SimulationError(f"dt and t_final must be positive, got dt={dt}, t_final={t_final}")
    _check_attitude(attitude)
    m = vehicle.n_thrusters
    cmd_at = thruster_command_function(commands, m)
    if attitude == "quaternion" or current3d is not None:
        field = current3d if current3d is not None else _uniform(current)
        return _thruster_general(vehicle, cmd_at, t_final, dt, integrator, attitude == "quaternion", field, quaternion_gain)
    hull = vehicle.hull._replace(vc=float(current[0]), beta_c=math.radians(current[1]))
    b, lo, hi, tc, rate = vehicle.b, vehicle.lower, vehicle.upper, vehicle.time_constants, vehicle.rate_limits
    n = round(t_final / dt)
    eta, nu, c, f = np.zeros(6), np.zeros(6), np.zeros(m), np.zeros(m)
    out, cmds, act = np.zeros((n + 1, 12)), np.zeros((n + 1, m)), np.zeros((n + 1, m))
    for k in range(n + 1):
        t = k * dt
        cmd = cmd_at(t)
        out[k], cmds[k], act[k] = np.concatenate([eta, nu]), cmd, f
        c, f = thruster_step(c, f, cmd, dt, lo, hi, tc, rate)
        tau = tuple(b @ f)
        if integrator == "fossen":
            nu1 = nu + dt * np.array(f6.body_acceleration(hull, tuple(eta), tuple(nu), tau))
            eta = eta + dt * np.array(f6.euler_kinematics(tuple(eta), tuple(nu1)))
            nu = nu1
        else:
            eta, nu = rk4_hull_step(hull, eta, nu, tau, dt)
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))):
            raise SimulationError(f"the open-loop run diverged at t = {t + dt:g} s; reduce dt")
        _check_pitch(float(eta[4]), t + dt)
    times = dt * np.arange(n + 1, dtype=np.float64)
    names = tuple(f"thrust_{j}" for j in range(m))
    return OpenLoopResult(times, out[:, 0:6], out[:, 6:12], cmds, act, integrator, names)


def rk4_hull_step(hull: f6.Hull6, eta: FloatArray, nu: FloatArray, tau: Any, h: float) -> tuple[FloatArray, FloatArray]:
    """One classical RK4 step of a 6-DOF hull (``fossen6.hull_derivatives``) under a generalized force held over it."""
    tau = tuple(tau)

    def f(y: FloatArray) -> FloatArray:
        ed, nd = f6.hull_derivatives(hull, tuple(y[0:6]), tuple(y[6:12]), tau)
        return np.array([*ed, *nd], dtype=float)

    x = np.concatenate([eta, nu])
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x[0:6], x[6:12]


def fossen_step(p: f6.Remus6, t: float, h: float, eta: Any, nu: Any, act: Any, cmd: Any) -> tuple[Any, Any, Any]:
    """One step of Fossen's own scheme for the REMUS 100 (:func:`shoal.models.fossen6.remus_euler_step`): forward
    Euler on the velocity and the actuator states (from the held, saturated actuators), then the pose from the new
    velocity. ``t`` is unused (kept for the signature of a time-varying step)."""
    return f6.remus_euler_step(p, h, eta, nu, act, cmd)


def _rk4_step(
    p: f6.Remus6, t: float, h: float, x: FloatArray, cmd_at: Callable[[float], tuple[float, float, float]]
) -> FloatArray:
    def f(tt: float, y: FloatArray) -> FloatArray:
        ed, nd, ad = f6.remus_rates(p, tuple(y[0:6]), tuple(y[6:12]), tuple(y[12:15]), cmd_at(tt))
        return np.array([*ed, *nd, *ad], dtype=float)

    k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + 0.5 * h * k1)
    k3 = f(t + 0.5 * h, x + 0.5 * h * k2)
    k4 = f(t + h, x + h * k3)
    return np.asarray(x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), dtype=float)


def open_loop(
    vehicle: SixDofVehicle,
    commands: Mapping[str, str | float],
    t_final: float,
    dt: float,
    integrator: Literal["fossen", "rk4"] = "fossen",
    eta0: Any = None,
    nu0: Any = None,
    *,
    attitude: Attitude = "euler",
    current3d: CurrentAt3D | None = None,
    quaternion_gain: float = 0.0,
) -> OpenLoopResult:
    """Drive ``vehicle`` with actuator ``commands`` (expressions of ``t``) from rest at the surface.

    Returns the samples ``t_k = k dt``, ``k = 0 .. round(t_final / dt)`` (the state before step k).
    ``attitude`` is ``"euler"`` or ``"quaternion"`` (``eta0`` gives Euler angles either way);
    ``current3d`` a 3-D current (it replaces the vehicle's own horizontal current, which is then
    not used); ``quaternion_gain`` the norm-keeping gain (1/s) of the quaternion kinematics.
    """
    if integrator not in INTEGRATORS:
        raise SimulationError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    if not (dt > 0 and t_final > 0):
        raise SimulationError(f"dt and t_final must be positive, got dt={dt}, t_final={t_final}")
    _check_attitude(attitude)
    cmd_at = command_function(commands)
    p = vehicle.params
    n = round(t_final / dt)
    x = np.zeros(15)
    for name, value, at in (("eta0", eta0, 0), ("nu0", nu0, 6)):
        if value is None:
            continue
        arr = np.asarray(value, dtype=float)
        if arr.shape != (6,) or not np.all(np.isfinite(arr)):
            raise SimulationError(f"{name} must be 6 finite numbers, got {value!r}")
        x[at : at + 6] = arr
    if attitude == "quaternion" or current3d is not None:
        h = vehicle.params.hull
        field = current3d if current3d is not None else _uniform((h.vc, math.degrees(h.beta_c)))
        return _remus_general(p, cmd_at, x, n, dt, integrator, attitude == "quaternion", field, quaternion_gain)
    out, cmds = np.zeros((n + 1, 15)), np.zeros((n + 1, 3))
    for k in range(n + 1):
        t = k * dt
        cmd = cmd_at(t)
        out[k], cmds[k] = x, cmd
        if integrator == "fossen":
            e1, n1, a1 = fossen_step(p, t, dt, tuple(x[0:6]), tuple(x[6:12]), tuple(x[12:15]), cmd)
            x = np.array([*e1, *n1, *a1], dtype=float)
        else:
            x = _rk4_step(p, t, dt, x, cmd_at)
        if not np.all(np.isfinite(x)):
            raise SimulationError(f"the open-loop run diverged at t = {t + dt:g} s; reduce dt")
        _check_pitch(float(x[4]), t + dt)
    times = dt * np.arange(n + 1, dtype=np.float64)
    return OpenLoopResult(times, out[:, 0:6], out[:, 6:12], cmds, out[:, 12:15], integrator)


# ---------------------------------------------------------------- quaternion attitude and 3-D currents
def _check_attitude(attitude: str) -> None:
    if attitude not in ATTITUDES:
        raise SimulationError(f"attitude must be one of {', '.join(ATTITUDES)}, got {attitude!r}")


def _check_pitch(theta: float, t: float) -> None:
    """Refuse an Euler-angle run whose pitch reaches the singularity of ``T(Theta)``."""
    if abs(theta) > math.radians(f6.EULER_PITCH_LIMIT_DEG):
        raise SimulationError(
            f"attitude = 'euler': the pitch reached {math.degrees(theta):.2f} deg at t = {t:g} s, where the Euler-angle "
            f"kinematics are singular (beyond +-{f6.EULER_PITCH_LIMIT_DEG:g} deg); use attitude = 'quaternion'"
        )


def _uniform(current: tuple[float, float]) -> UniformCurrent3D:
    """Fossen's horizontal current ``(speed m/s, direction deg)`` as a uniform 3-D current."""
    return UniformCurrent3D(float(current[0]), math.radians(float(current[1])), 0.0)


def _pose0(x6: FloatArray, quaternion: bool) -> FloatArray:
    """The initial pose: Euler angles as given, or their quaternion."""
    if not quaternion:
        return np.array(x6, dtype=float)
    return np.array([*x6[0:3], *f6.euler_to_quaternion(float(x6[3]), float(x6[4]), float(x6[5]))], dtype=float)


def _current_at(field: CurrentAt3D, t: float, pose: Any, nu: Any, quaternion: bool, before: bool) -> tuple[Any, Any]:
    """``(v_c^n, dv_c^n/dt)`` at the vehicle (its depth and its rate of descent from the kinematics).

    ``before``: the stage at the end of a step reads the current's rate of that step's interval.
    """
    r = f6.pose_rotation(pose, quaternion)
    z_dot = r[6] * nu[0] + r[7] * nu[1] + r[8] * nu[2]
    return field.at(t, float(pose[2]), float(z_dot), before)


def _renormalised(pose: FloatArray, quaternion: bool) -> FloatArray:
    if quaternion:
        pose[3:7] = pose[3:7] / np.sqrt(np.sum(pose[3:7] ** 2))
    return pose


def _general_result(
    times: FloatArray, poses: FloatArray, nus: FloatArray, cmds: FloatArray, act: FloatArray, integrator: str,
    quaternion: bool, actuators: tuple[str, ...],
) -> OpenLoopResult:  # fmt: skip
    """The result of a run of either attitude form: ``eta`` with Euler angles (of the quaternion, unwrapped)."""
    if not quaternion:
        return OpenLoopResult(times, poses, nus, cmds, act, integrator, actuators, "euler", None)
    q = poses[:, 3:7]
    phi, theta, psi = (np.asarray(a, dtype=float) for a in f6.quaternion_to_euler(q[:, 0], q[:, 1], q[:, 2], q[:, 3]))
    eta = np.column_stack([poses[:, 0:3], np.unwrap(phi), theta, np.unwrap(psi)])
    return OpenLoopResult(times, eta, nus, cmds, act, integrator, actuators, "quaternion", q.copy())


def _remus_general(
    p: f6.Remus6, cmd_at: Callable[[float], tuple[float, float, float]], x6: FloatArray, n: int, dt: float,
    integrator: str, quaternion: bool, field: CurrentAt3D, gain: float,
) -> OpenLoopResult:  # fmt: skip
    """:func:`open_loop` with either attitude form and a 3-D current (state: pose 6 or 7, velocity, actuators)."""
    pose, nu, act = _pose0(x6[0:6], quaternion), np.array(x6[6:12]), np.array(x6[12:15])
    k_pose = pose.size
    poses, nus, acts, cmds = np.zeros((n + 1, k_pose)), np.zeros((n + 1, 6)), np.zeros((n + 1, 3)), np.zeros((n + 1, 3))

    def rates(t: float, y: FloatArray, cmd: Any, before: bool = False) -> FloatArray:
        ps, v, a = tuple(y[0:k_pose]), tuple(y[k_pose : k_pose + 6]), tuple(y[k_pose + 6 :])
        vn, an = _current_at(field, t, ps, v, quaternion, before)
        pd, nd, ad = f6.remus_rates_in_current(p, ps, v, a, cmd, vn, an, quaternion, gain)
        return np.array([*pd, *nd, *ad], dtype=float)

    lim = p.act
    for k in range(n + 1):
        t = k * dt
        cmd = cmd_at(t)
        poses[k], nus[k], acts[k], cmds[k] = pose, nu, act, cmd
        y = np.concatenate([pose, nu, act])
        if integrator == "fossen":
            d = rates(t, y, cmd)
            held = np.array(
                [f6.saturate(act[0], lim.delta_max), f6.saturate(act[1], lim.delta_max), f6.saturate(act[2], lim.n_max)]
            )
            nu1 = nu + dt * d[k_pose : k_pose + 6]
            act = held + dt * d[k_pose + 6 :]
            pose = pose + dt * np.array(f6.pose_rates(tuple(pose), tuple(nu1), quaternion, gain))
            nu = nu1
        else:
            k1 = rates(t, y, cmd_at(t))
            k2 = rates(t + 0.5 * dt, y + 0.5 * dt * k1, cmd_at(t + 0.5 * dt))
            k3 = rates(t + 0.5 * dt, y + 0.5 * dt * k2, cmd_at(t + 0.5 * dt))
            k4 = rates(t + dt, y + dt * k3, cmd_at(t + dt), True)
            y = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            pose, nu, act = y[0:k_pose], y[k_pose : k_pose + 6], y[k_pose + 6 :]
        pose = _renormalised(np.array(pose, dtype=float), quaternion)
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(nu)) and np.all(np.isfinite(act))):
            raise SimulationError(f"the open-loop run diverged at t = {t + dt:g} s; reduce dt")
        if not quaternion:
            _check_pitch(float(pose[4]), t + dt)
    times = dt * np.arange(n + 1, dtype=np.float64)
    return _general_result(times, poses, nus, cmds, acts, integrator, quaternion, ("rudder", "stern_plane", "rpm"))


def _thruster_general(
    vehicle: ThrusterVehicle, cmd_at: Callable[[float], FloatArray], t_final: float, dt: float, integrator: str,
    quaternion: bool, field: CurrentAt3D, gain: float,
) -> OpenLoopResult:  # fmt: skip
    """:func:`thruster_open_loop` with either attitude form and a 3-D current."""
    m, hull = vehicle.n_thrusters, vehicle.hull
    b, lo, hi, tc, rate = vehicle.b, vehicle.lower, vehicle.upper, vehicle.time_constants, vehicle.rate_limits
    n = round(t_final / dt)
    pose, nu, c, f = _pose0(np.zeros(6), quaternion), np.zeros(6), np.zeros(m), np.zeros(m)
    k_pose = pose.size
    poses, nus, cmds, act = np.zeros((n + 1, k_pose)), np.zeros((n + 1, 6)), np.zeros((n + 1, m)), np.zeros((n + 1, m))

    def rates(t: float, y: FloatArray, tau: Any, before: bool = False) -> FloatArray:
        ps, v = tuple(y[0:k_pose]), tuple(y[k_pose:])
        vn, an = _current_at(field, t, ps, v, quaternion, before)
        pd, nd = f6.hull_rates_in_current(hull, ps, v, tau, vn, an, quaternion, gain)
        return np.array([*pd, *nd], dtype=float)

    for k in range(n + 1):
        t = k * dt
        cmd = cmd_at(t)
        poses[k], nus[k], cmds[k], act[k] = pose, nu, cmd, f
        c, f = thruster_step(c, f, cmd, dt, lo, hi, tc, rate)
        tau = tuple(b @ f)
        y = np.concatenate([pose, nu])
        if integrator == "fossen":
            nu1 = nu + dt * rates(t, y, tau)[k_pose:]
            pose = pose + dt * np.array(f6.pose_rates(tuple(pose), tuple(nu1), quaternion, gain))
            nu = nu1
        else:
            k1 = rates(t, y, tau)
            k2 = rates(t + 0.5 * dt, y + 0.5 * dt * k1, tau)
            k3 = rates(t + 0.5 * dt, y + 0.5 * dt * k2, tau)
            k4 = rates(t + dt, y + dt * k3, tau, True)
            y = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            pose, nu = y[0:k_pose], y[k_pose:]
        pose = _renormalised(np.array(pose, dtype=float), quaternion)
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(nu))):
            raise SimulationError(f"the open-loop run diverged at t = {t + dt:g} s; reduce dt")
        if not quaternion:
            _check_pitch(float(pose[4]), t + dt)
    times = dt * np.arange(n + 1, dtype=np.float64)
    return _general_result(times, poses, nus, cmds, act, integrator, quaternion, tuple(f"thrust_{j}" for j in range(m)))


# ---------------------------------------------------------------- the file form
@dataclass(frozen=True)
class OpenLoopCheck:
    """An open-loop check as a file gives it: the vehicle, the commands, the time grid, the integrator, a current."""

    name: str
    vehicle: SixDofVehicle | ThrusterVehicle
    commands: dict[str, str]
    t_final: float
    dt: float
    integrator: Literal["fossen", "rk4"]
    description: str = ""
    current: tuple[float, float] = field(default=(0.0, 0.0))

    def run(self) -> OpenLoopResult:
        """The run (:func:`open_loop`, or :func:`thruster_open_loop` for a thruster vehicle)."""
        if isinstance(self.vehicle, ThrusterVehicle):
            return thruster_open_loop(self.vehicle, self.commands, self.t_final, self.dt, self.integrator, self.current)
        v = self.vehicle.with_current(*self.current) if self.current[0] else self.vehicle
        return open_loop(v, self.commands, self.t_final, self.dt, self.integrator)


_KEYS = {"description", "vehicle", "vehicle_file", "t_final", "dt", "integrator", "commands", "current"}


def _bundled() -> dict[str, dict[str, Any]]:
    text = resources.files("shoal.vehicles").joinpath("open_loop.toml").read_text(encoding="utf-8")
    return dict(tomllib.loads(text)["open_loop"])


def bundled_open_loop_names() -> list[str]:
    """The names of the bundled open-loop checks."""
    return sorted(_bundled())


def _number(name: str, table: Mapping[str, Any], key: str, default: float | None = None) -> float:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not v > 0:
        raise ModelError(f"open-loop check {name!r}: {key} must be a positive number, got {v!r}")
    return float(v)


def _vehicle_of(name: str, table: Mapping[str, Any], base: Path | None) -> SixDofVehicle | ThrusterVehicle:
    """The check's vehicle: from ``vehicle_file`` (REMUS or thruster kind), the 6-DOF catalog or the thruster example."""
    if "vehicle_file" in table:
        path = Path(str(table["vehicle_file"]))
        path = path if path.is_absolute() or base is None else base / path
        vehicles: Mapping[str, SixDofVehicle | ThrusterVehicle]
        vehicles = thruster_vehicles_from_file(path) if is_thruster_file(path) else six_dof_vehicles_from_file(path)
        want = str(table.get("vehicle", next(iter(vehicles))))
        if want not in vehicles:
            raise ModelError(f"open-loop check {name!r}: vehicle {want!r} is not in vehicle_file ({', '.join(vehicles)})")
        return vehicles[want]
    want = str(table.get("vehicle", ""))
    bundled = bundled_thruster_vehicles()
    return bundled[want] if want in bundled else get_six_dof_vehicle(want)


def _check_from_table(name: str, table: Mapping[str, Any], base: Path | None) -> OpenLoopCheck:
    unknown = sorted(set(table) - _KEYS)
    if unknown:
        raise ModelError(f"open-loop check {name!r}: unknown key {unknown[0]!r}; the keys are {', '.join(sorted(_KEYS))}")
    vehicle = _vehicle_of(name, table, base)
    integ = table.get("integrator", "fossen")
    if integ not in INTEGRATORS:
        raise ModelError(f"open-loop check {name!r}: integrator must be one of {', '.join(INTEGRATORS)}, got {integ!r}")
    commands = table.get("commands", {})
    if not isinstance(commands, Mapping):
        raise ModelError(f"open-loop check {name!r}: commands must be a table of expressions of t")
    if isinstance(vehicle, ThrusterVehicle):  # checks names and expressions
        thruster_command_function(commands, vehicle.n_thrusters)
    else:
        command_function(commands)
    cur = table.get("current", {})
    current = (float(cur.get("speed", 0.0)), float(cur.get("direction_deg", 0.0))) if isinstance(cur, Mapping) else (0.0, 0.0)
    return OpenLoopCheck(
        name=name, vehicle=vehicle, commands={k: str(v) for k, v in commands.items()},
        t_final=_number(name, table, "t_final"), dt=_number(name, table, "dt"),
        integrator=cast(Literal["fossen", "rk4"], integ), description=str(table.get("description", "")), current=current,
    )  # fmt: skip


def load_open_loop(name_or_path: str) -> OpenLoopCheck:
    """A bundled open-loop check by name, or the ``[open_loop]`` table of a file (a :class:`ModelError` naming the key)."""
    bundled = _bundled()
    if name_or_path in bundled:
        return _check_from_table(name_or_path, bundled[name_or_path], None)
    path = Path(name_or_path)
    if not path.is_file():
        raise ModelError(
            f"no open-loop check {name_or_path!r}: give a .toml file or one of {', '.join(bundled_open_loop_names())}"
        )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ModelError(f"cannot read open-loop file {str(path)!r}: {exc}") from None
    table = data.get("open_loop")
    if not isinstance(table, Mapping):
        raise ModelError(f"open-loop file {str(path)!r} has no [open_loop] table")
    return _check_from_table(path.stem, table, path.parent)


#: Columns of :func:`result_table` (SI units: m, rad, m/s, rad/s, rpm).
COLUMNS = (
    "t", "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
    "rudder_cmd", "stern_plane_cmd", "rpm_cmd", "rudder", "stern_plane", "rpm",
)  # fmt: skip


def result_columns(res: OpenLoopResult) -> tuple[str, ...]:
    """The columns of :func:`result_table`: :data:`COLUMNS` (REMUS kind), or ``.., thrust_J_cmd, .., thrust_J`` (thrusters)."""
    if res.actuators == ("rudder", "stern_plane", "rpm"):
        return COLUMNS
    return (*COLUMNS[:13], *(f"{a}_cmd" for a in res.actuators), *res.actuators)


def result_table(res: OpenLoopResult) -> FloatArray:
    """The run as one array with the :func:`result_columns` (angles in rad)."""
    return np.column_stack([res.t, res.eta, res.nu, res.command, res.actual])
