"""Depth, heading and speed autopilots of the REMUS 100 and a closed-loop path-following run.

Autopilots (after Fossen's PythonVehicleSimulator, ``vehicles/remus100.py`` and ``lib/control.py``,
commit ``c717e07``; re-implemented, see ``docs/guidance.md``):

- heading: a PID on the rudder with the gains placed on Fossen's Nomoto model of the REMUS 100
  (``T r_dot + r = K delta``, ``K = 5/20``, ``T = 1 s``) as his ``PIDpolePlacement`` does:
  ``Kp = m wn^2``, ``Kd = 2 zeta wn m - d``, ``Ki = wn / 10 Kp`` with ``m = T/K``, ``d = 1/K``;
  or (``law = "smc"``) his integral sliding-mode law of ``remus100.py`` behind his third-order
  reference model;
- depth: his successive-loop depth autopilot: a low-pass filtered depth reference, an outer PI
  from depth error to desired pitch, an inner PID on the stern plane from pitch error, pitch rate
  and heave velocity (his default gains);
- speed: propeller rpm from a feedforward ``rpm_per_speed * U_d`` and a PI on the surge speed.

:func:`follow` flies one REMUS 100 along a waypoint path with LOS or ALOS guidance
(:mod:`shoal.models.guidance`) and returns its time series.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shoal.errors import ScenarioError, SimulationError
from shoal.models import autopilots as ap
from shoal.models import fossen6 as f6
from shoal.models import guidance as gd
from shoal.models.autopilots import AutopilotState
from shoal.vehicles.open_loop import fossen_step
from shoal.vehicles.six_dof import SixDofVehicle, get_six_dof_vehicle

__all__ = [
    "AutopilotGains",
    "AutopilotState",
    "DepthGains",
    "FollowResult",
    "HeadingGains",
    "Navigator",
    "SpeedGains",
    "autopilot_step",
    "follow",
]

FloatArray = NDArray[np.float64]


def _positive(prefix: str, obj: object, keys: Sequence[str]) -> None:
    for key in keys:
        value = getattr(obj, key)
        if not (math.isfinite(value) and value > 0):
            raise ScenarioError(f"must be positive, got {value!r}", key=f"autopilot.{prefix}.{key}")


@dataclass(frozen=True)
class HeadingGains:
    """Heading autopilot on the rudder: ``law = "pid"`` (pole placement on the Nomoto model) or ``"smc"``.

    ``"smc"`` is Fossen's integral sliding-mode law of ``remus100.py`` (his eq. 16.479) with its
    third-order reference model of the heading (``ref_wn``, ``ref_zeta``, rate limit
    ``ref_rate_max_deg``) and his gains ``smc_lambda``, ``smc_phi_b``, ``smc_k_d``, ``smc_k_sigma``.
    """

    wn: float = 1.0
    zeta: float = 1.0
    k_nomoto: float = 0.25
    t_nomoto: float = 1.0
    rudder_limit_deg: float = 15.0
    law: str = "pid"
    smc_lambda: float = 0.1
    smc_phi_b: float = 0.1
    smc_k_d: float = 0.5
    smc_k_sigma: float = 0.05
    ref_wn: float = 0.1
    ref_zeta: float = 1.0
    ref_rate_max_deg: float = 5.0

    def __post_init__(self) -> None:
        if self.law not in ("pid", "smc"):
            raise ScenarioError(f"must be 'pid' or 'smc', got {self.law!r}", key="autopilot.heading.law")
        _positive("heading", self, ("wn", "zeta", "k_nomoto", "t_nomoto", "rudder_limit_deg"))
        _positive(
            "heading", self, ("smc_lambda", "smc_phi_b", "smc_k_d", "smc_k_sigma", "ref_wn", "ref_zeta", "ref_rate_max_deg")
        )

    def pid(self) -> tuple[float, float, float]:
        """``(Kp, Kd, Ki)`` of the rudder law (rad of rudder per rad, per rad/s, per rad s)."""
        m, d = self.t_nomoto / self.k_nomoto, 1.0 / self.k_nomoto
        kp = m * self.wn**2
        return kp, max(2.0 * self.zeta * self.wn * m - d, 0.0), self.wn / 10.0 * kp

    @cached_property
    def params(self) -> ap.HeadingParams:
        """The law's numbers (:class:`shoal.models.autopilots.HeadingParams`): the PID's gains placed, limits in rad."""
        kp, kd, ki = self.pid()
        return ap.HeadingParams(
            self.law == "smc", kp, kd, ki, math.radians(self.rudder_limit_deg), self.k_nomoto, self.t_nomoto,
            self.smc_lambda, self.smc_phi_b, self.smc_k_d, self.smc_k_sigma, self.ref_wn, self.ref_zeta,
            math.radians(self.ref_rate_max_deg),
        )  # fmt: skip


@dataclass(frozen=True)
class DepthGains:
    """Successive-loop depth autopilot (Fossen's defaults); pitch and stern-plane limits in degrees."""

    wn_ref: float = 0.02
    kp_z: float = 0.1
    t_z: float = 100.0
    kp_theta: float = 5.0
    kd_theta: float = 2.0
    ki_theta: float = 0.3
    k_w: float = 5.0
    pitch_limit_deg: float = 30.0
    stern_limit_deg: float = 15.0

    def __post_init__(self) -> None:
        _positive("depth", self, ("wn_ref", "t_z", "pitch_limit_deg", "stern_limit_deg"))
        for key in ("kp_z", "kp_theta", "kd_theta", "ki_theta", "k_w"):
            if not (math.isfinite(getattr(self, key)) and getattr(self, key) >= 0):
                raise ScenarioError(f"must be non-negative, got {getattr(self, key)!r}", key=f"autopilot.depth.{key}")

    @cached_property
    def params(self) -> ap.DepthParams:
        """The law's numbers (:class:`shoal.models.autopilots.DepthParams`), limits in rad."""
        return ap.DepthParams(
            self.wn_ref, self.kp_z, self.t_z, self.kp_theta, self.kd_theta, self.ki_theta, self.k_w,
            math.radians(self.pitch_limit_deg), math.radians(self.stern_limit_deg),
        )  # fmt: skip


@dataclass(frozen=True)
class SpeedGains:
    """Speed autopilot: desired surge speed (m/s), rpm feedforward and PI, rpm limit."""

    speed: float = 1.5
    rpm_per_speed: float = 1525.0 / 2.0
    kp: float = 300.0
    ki: float = 30.0
    rpm_limit: float = 1525.0

    def __post_init__(self) -> None:
        _positive("speed", self, ("speed", "rpm_per_speed", "rpm_limit"))

    @cached_property
    def params(self) -> ap.SpeedParams:
        """The law's numbers (:class:`shoal.models.autopilots.SpeedParams`)."""
        return ap.SpeedParams(self.speed, self.rpm_per_speed, self.kp, self.ki, self.rpm_limit)


@dataclass(frozen=True)
class AutopilotGains:
    """The three autopilots' gains and limits."""

    heading: HeadingGains = field(default_factory=HeadingGains)
    depth: DepthGains = field(default_factory=DepthGains)
    speed: SpeedGains = field(default_factory=SpeedGains)

    @cached_property
    def params(self) -> ap.AutopilotParams:
        """The three laws' numbers (:class:`shoal.models.autopilots.AutopilotParams`), what the laws read."""
        return ap.AutopilotParams(self.heading.params, self.depth.params, self.speed.params)


def autopilot_step(
    gains: AutopilotGains,
    st: AutopilotState,
    eta: Sequence[float],
    nu: Sequence[float],
    psi_d: float,
    depth_d: float,
    theta_los: float | None,
    dt: float,
) -> tuple[tuple[float, float, float], AutopilotState]:
    """Actuator commands ``(rudder rad, stern plane rad, rpm)`` for the references and the new state
    (:func:`shoal.models.autopilots.autopilot_step` on ``gains.params``).

    ``theta_los`` is ``None`` for the depth autopilot (the pitch reference from depth error) or a
    pitch reference of the vertical guidance (then the heave-velocity feedback is off).
    """
    use_los = theta_los is not None
    return ap.autopilot_step(gains.params, st, eta, nu, psi_d, depth_d, use_los, theta_los if use_los else 0.0, dt)


@dataclass(frozen=True)
class FollowResult:
    """A closed-loop run: samples at ``t`` (K,).

    ``eta``, ``nu`` (K, 6); ``command``, ``actual`` (K, 3) as (rudder rad, stern plane rad, rpm);
    ``psi_d``, ``theta_d``, ``z_d`` the references; ``along``, ``cross``, ``vertical`` the errors
    in the active leg's path frame (m); ``leg`` the active leg; ``beta_hat``, ``alpha_hat`` the
    ALOS estimates (rad); ``waypoints`` the path; ``reached_at`` the time each waypoint after the
    first was passed (nan if never).  With ``navigation``: ``eta_est``, ``nu_est`` (K, 6) the
    estimate the guidance and autopilots flew on (the errors ``along``, ``cross``, ``vertical``
    are then those the vehicle computed from it) and ``navigation`` the navigator's record.
    """

    t: FloatArray
    eta: FloatArray
    nu: FloatArray
    command: FloatArray
    actual: FloatArray
    psi_d: FloatArray
    theta_d: FloatArray
    z_d: FloatArray
    along: FloatArray
    cross: FloatArray
    vertical: FloatArray
    leg: NDArray[np.int64]
    beta_hat: FloatArray
    alpha_hat: FloatArray
    waypoints: FloatArray
    reached_at: FloatArray
    eta_est: FloatArray | None = None
    nu_est: FloatArray | None = None
    navigation: Any = None


class Navigator(Protocol):
    """What :func:`follow` flies on in place of the truth (:class:`shoal.sensing.navigation6.Navigation6`).

    ``start`` makes the run's navigation state from the true initial ``(eta, nu)``; ``step``
    measures the truth of step ``k`` (given the actuators' state ``act``: fin angles and rpm,
    which the vehicle measures) and returns the estimate ``(eta_hat, nu_hat)``; ``finish``
    returns its record (:attr:`FollowResult.navigation`).
    """

    def start(self, eta: Any, nu: Any, dt: float, n_steps: int) -> Any: ...

    def step(self, run: Any, k: int, eta: Any, nu: Any, act: Any) -> tuple[tuple[float, ...], tuple[float, ...]]: ...

    def finish(self, run: Any) -> Any: ...


def _euler(
    p: f6.Remus6, h: float, eta: tuple[float, ...], nu: tuple[float, ...], act: tuple[float, ...], cmd: tuple[float, float, float]
) -> tuple[tuple[float, ...], ...]:
    """Fossen's scheme (:func:`shoal.vehicles.open_loop.fossen_step`): velocity and actuators first, then the pose."""
    e1, n1, a1 = fossen_step(p, 0.0, h, eta, nu, act, cmd)
    return tuple(e1), tuple(n1), tuple(a1)


def _initial(eta0: ArrayLike | None, wp: gd.FloatArray) -> tuple[float, ...]:
    if eta0 is None:
        p0, p1 = wp[0], wp[1]
        return (float(p0[0]), float(p0[1]), 0.0, 0.0, 0.0, math.atan2(p1[1] - p0[1], p1[0] - p0[0]))
    arr = np.asarray(eta0, dtype=float)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"must be 6 finite numbers, got {eta0!r}", key="follow.eta0")
    return tuple(float(x) for x in arr)


def follow(
    waypoints: ArrayLike,
    *,
    guidance: gd.LosGains | None = None,
    autopilot: AutopilotGains | None = None,
    vertical: Literal["depth", "los"] = "depth",
    current: tuple[float, float] = (0.0, 0.0),
    vehicle: SixDofVehicle | None = None,
    dt: float = 0.05,
    t_final: float | None = None,
    eta0: ArrayLike | None = None,
    navigation: Navigator | None = None,
) -> FollowResult:
    """Fly a REMUS 100 (or ``vehicle``) along ``waypoints`` ``[[x, y, z], ...]`` (NED, m).

    ``current`` is ``(speed m/s, direction deg from north)``; ``vertical`` chooses the depth
    autopilot on the path's depth or the vertical (A)LOS pitch reference. The run starts at the
    surface above the first waypoint heading along the first leg (or at ``eta0``), from rest, and
    ends ``t_final`` s later or once the last waypoint is passed (``t_final`` defaults to twice
    the path length over the speed). Integration: Fossen's Euler scheme at step ``dt``.

    ``navigation`` (default ``None``: the guidance and autopilots see the true state): a
    :class:`Navigator` whose estimate they fly on instead, measured from the truth at every
    step (:class:`shoal.sensing.navigation6.Navigation6`: the vehicle's own sensors, filter and
    sensor FDI).
    """
    wp = gd.check_path(waypoints)
    gains = guidance if guidance is not None else gd.LosGains()
    ap = autopilot if autopilot is not None else AutopilotGains()
    if vertical not in ("depth", "los"):
        raise ScenarioError(f"must be 'depth' or 'los', got {vertical!r}", key="follow.vertical")
    if not (math.isfinite(dt) and dt > 0):
        raise ScenarioError(f"must be positive, got {dt!r}", key="follow.dt")
    veh = (vehicle if vehicle is not None else get_six_dof_vehicle("remus100")).with_current(*current)
    length = float(np.sum(np.linalg.norm(np.diff(wp, axis=0), axis=1)))
    steps = round((t_final if t_final is not None else 2.0 * length / ap.speed.speed) / dt)
    return _run(veh.params, wp, gains, ap, vertical, dt, steps, _initial(eta0, wp), navigation)


def _run(
    p: f6.Remus6,
    wp: FloatArray,
    gains: gd.LosGains,
    ap: AutopilotGains,
    vertical: str,
    dt: float,
    steps: int,
    eta: tuple[float, ...],
    navigation: Navigator | None = None,
) -> FollowResult:
    nu: tuple[float, ...] = (0.0,) * 6
    nav = navigation.start(eta, nu, dt, steps) if navigation is not None else None
    est: list[tuple[float, ...]] = []
    act: tuple[float, ...] = (0.0, 0.0, 0.0)
    gst, ast = gd.GuidanceState(), AutopilotState(z_ref=eta[2], psi_ref=eta[5])
    rows: list[tuple[float, ...]] = []
    reached = np.full(wp.shape[0] - 1, np.nan)
    for k in range(steps + 1):
        seen_eta, seen_nu = eta, nu
        if navigation is not None:
            seen_eta, seen_nu = navigation.step(nav, k, eta, nu, act)
            est.append((*seen_eta, *seen_nu))
        out, gnext = gd.los_step(wp, gains, gst, seen_eta[0:3], dt)
        reached[gst.leg : gnext.leg] = k * dt
        theta_los = out.theta_d if vertical == "los" else None
        cmd, ast = autopilot_step(ap, ast, seen_eta, seen_nu, out.psi_d, out.z_d, theta_los, dt)
        rows.append(
            (
                k * dt,
                *eta,
                *nu,
                *cmd,
                *act,
                out.psi_d,
                out.theta_d,
                out.z_d,
                out.along,
                out.cross,
                out.vertical,
                min(gst.leg, wp.shape[0] - 2),
                gst.beta_hat,
                gst.alpha_hat,
            )
        )
        if out.finished:
            break
        gst = gnext
        eta, nu, act = _euler(p, dt, eta, nu, act, cmd)
        if not all(math.isfinite(x) for x in eta):
            raise SimulationError(f"the closed-loop run diverged at t = {(k + 1) * dt:g} s; reduce dt")
    a = np.array(rows, dtype=float)
    e = np.array(est, dtype=float) if navigation is not None else None
    return FollowResult(
        a[:, 0],
        a[:, 1:7],
        a[:, 7:13],
        a[:, 13:16],
        a[:, 16:19],
        a[:, 19],
        a[:, 20],
        a[:, 21],
        a[:, 22],
        a[:, 23],
        a[:, 24],
        a[:, 25].astype(np.int64),
        a[:, 26],
        a[:, 27],
        wp,
        reached,
        e[:, 0:6] if e is not None else None,
        e[:, 6:12] if e is not None else None,
        navigation.finish(nav) if navigation is not None else None,
    )
