"""Line-of-sight guidance for a 3-D waypoint path: LOS and adaptive LOS (ALOS), pure functions.

A path is a sequence of waypoints ``(x, y, z)`` in NED (z positive down). The active leg runs
from waypoint ``k`` to ``k + 1``; the errors of a position in the leg's path frame are

    (x_e, y_e, z_e) = R_y(pi_v)^T R_z(pi_h)^T (p - p_k)

with the azimuth ``pi_h = atan2(dy, dx)`` and the elevation ``pi_v = -atan2(dz, hypot(dx, dy))``
of the leg (Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021,
ch. 12): ``y_e > 0`` is to the right of the leg, ``z_e > 0`` below it.

Guidance laws (Fossen and Aguiar, "A uniform semiglobal exponential stable adaptive line-of-sight
(ALOS) guidance law for 3-D path following", Automatica, 2024), as written here:

- LOS: ``psi_d = pi_h - atan(y_e / Delta_h)``, ``theta_d = pi_v + atan(z_e / Delta_v)``;
- ALOS: ``psi_d = pi_h - beta_hat - atan(y_e / Delta_h)``,
  ``theta_d = pi_v + alpha_hat + atan(z_e / Delta_v)``, with the adaptation laws
  ``d/dt beta_hat = gamma_h Delta_h / sqrt(Delta_h^2 + y_e^2) y_e`` and
  ``d/dt alpha_hat = gamma_v Delta_v / sqrt(Delta_v^2 + z_e^2) z_e``: the estimates take up the
  crab angle (sideslip and current) and the angle of attack, so the commanded heading and pitch
  steer the *course* and the *flight-path angle* onto the path.

Waypoint switching: the next leg becomes active when the vehicle is inside the circle of
acceptance (``acceptance_radius``, horizontal distance) of the leg's end, or when its along-track
distance passes the leg's length (a waypoint missed by more than the radius is still passed).
The estimates are kept across a switch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shoal.errors import ScenarioError

__all__ = [
    "GuidanceOutput",
    "GuidanceState",
    "LosGains",
    "LosParams",
    "check_path",
    "leg_errors",
    "los_step",
    "path_depth",
    "path_variable",
]

FloatArray = NDArray[np.float64]


class LosParams(NamedTuple):
    """:class:`LosGains` as plain numbers, the fields of the same names (what a compiled kernel reads)."""

    lookahead: float
    lookahead_vertical: float
    adaptive: bool
    adaptation_gain: float
    adaptation_gain_vertical: float
    acceptance_radius: float


@dataclass(frozen=True)
class LosGains:
    """Gains of the line-of-sight guidance.

    Attributes
    ----------
    lookahead
        Horizontal lookahead distance ``Delta_h`` (m), positive.
    lookahead_vertical
        Vertical lookahead distance ``Delta_v`` (m), positive.
    adaptive
        ``True`` for ALOS (the crab-angle and angle-of-attack estimates), ``False`` for LOS.
    adaptation_gain
        ``gamma_h`` of the crab-angle estimate (1/(m s)), non-negative.
    adaptation_gain_vertical
        ``gamma_v`` of the angle-of-attack estimate (1/(m s)), non-negative.
    acceptance_radius
        Radius of the circle of acceptance around each waypoint (m), positive.
    """

    lookahead: float = 20.0
    lookahead_vertical: float = 20.0
    adaptive: bool = False
    adaptation_gain: float = 0.001
    adaptation_gain_vertical: float = 0.0005
    acceptance_radius: float = 10.0

    def __post_init__(self) -> None:
        for key in ("lookahead", "lookahead_vertical", "acceptance_radius"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ScenarioError(f"must be a positive distance in m, got {value!r}", key=f"guidance.{key}")
        for key in ("adaptation_gain", "adaptation_gain_vertical"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ScenarioError(f"must be a non-negative gain, got {value!r}", key=f"guidance.{key}")

    @cached_property
    def params(self) -> LosParams:
        """The gains as :class:`LosParams`."""
        return LosParams(self.lookahead, self.lookahead_vertical, self.adaptive, self.adaptation_gain,
                         self.adaptation_gain_vertical, self.acceptance_radius)  # fmt: skip


class GuidanceState(NamedTuple):
    """The guidance's state: the active leg (from waypoint ``leg`` to ``leg + 1``) and the estimates (rad)."""

    leg: int = 0
    beta_hat: float = 0.0
    alpha_hat: float = 0.0


class GuidanceOutput(NamedTuple):
    """What the guidance commands and the errors it computed them from (m, rad)."""

    psi_d: float
    theta_d: float
    z_d: float
    along: float
    cross: float
    vertical: float
    finished: bool


def check_path(waypoints: ArrayLike, key: str = "path.waypoints") -> FloatArray:
    """The waypoints as an ``(N, 3)`` float array; fewer than two, or two equal in a row, is a :class:`ScenarioError`."""
    try:
        wp = np.asarray(waypoints, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError("must be a list of [x, y, z] waypoints (m)", key=key) from None
    if wp.ndim != 2 or wp.shape[1] != 3:
        raise ScenarioError(f"must be a list of [x, y, z] waypoints (m), got shape {wp.shape}", key=key)
    if wp.shape[0] < 2:
        raise ScenarioError(f"needs at least two waypoints, got {wp.shape[0]}", key=key)
    if not np.all(np.isfinite(wp)):
        raise ScenarioError("waypoints must be finite numbers", key=key)
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    if np.any(seg <= 0):
        i = int(np.argmin(seg))
        raise ScenarioError(f"waypoints {i} and {i + 1} are equal; a leg needs a length", key=key)
    return wp


#: A checked path: an ``(N, 3)`` array, or its rows as tuples of floats.
Waypoints = FloatArray | Sequence[Sequence[float]]


def _leg_angles(p0: Sequence[float], p1: Sequence[float]) -> tuple[float, float]:
    dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    return math.atan2(dy, dx), -math.atan2(dz, math.hypot(dx, dy))


def leg_errors(p0: Sequence[float], p1: Sequence[float], pos: Sequence[float]) -> tuple[float, float, float]:
    """``(x_e, y_e, z_e)`` of ``pos`` in the path frame of the leg from ``p0`` to ``p1`` (m)."""
    pi_h, pi_v = _leg_angles(p0, p1)
    dx, dy, dz = pos[0] - p0[0], pos[1] - p0[1], pos[2] - p0[2]
    ch, sh, cv, sv = math.cos(pi_h), math.sin(pi_h), math.cos(pi_v), math.sin(pi_v)
    a = ch * dx + sh * dy
    return cv * a - sv * dz, -sh * dx + ch * dy, sv * a + cv * dz


def _length(p0: Sequence[float], p1: Sequence[float]) -> float:
    dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def path_depth(p0: Sequence[float], p1: Sequence[float], along: float) -> float:
    """The leg's depth at the along-track distance ``along`` (clipped to the leg)."""
    length = _length(p0, p1)
    s = min(max(along / length, 0.0), 1.0)
    return p0[2] + s * (p1[2] - p0[2])


def _switch(wp: Waypoints, leg: int, pos: Sequence[float], radius: float) -> int:
    last = len(wp) - 2
    while leg <= last:
        p0, p1 = wp[leg], wp[leg + 1]
        along, _, _ = leg_errors(p0, p1, pos)
        near = math.hypot(pos[0] - p1[0], pos[1] - p1[1]) <= radius
        if not (near or along >= _length(p0, p1)):
            break
        leg += 1
    return leg


def los_step(
    wp: Waypoints, gains: LosGains | LosParams, state: GuidanceState, pos: Sequence[float], dt: float
) -> tuple[GuidanceOutput, GuidanceState]:
    """One sample of LOS/ALOS guidance at position ``pos`` (NED, m); the estimates advance by ``dt`` (Euler).

    ``wp`` is a path checked by :func:`check_path` (an ``(N, 3)`` array, or its rows as tuples of floats: the same
    numbers, read faster); ``gains`` a :class:`LosGains` or its :class:`LosParams` (a compiled kernel's).  Past the
    last waypoint the last leg stays active (its extension is followed) and ``finished`` is ``True``.
    """
    leg = _switch(wp, state.leg, pos, gains.acceptance_radius)
    finished = leg > len(wp) - 2
    k = min(leg, len(wp) - 2)
    p0, p1 = wp[k], wp[k + 1]
    pi_h, pi_v = _leg_angles(p0, p1)
    xe, ye, ze = leg_errors(p0, p1, pos)
    dh, dv = gains.lookahead, gains.lookahead_vertical
    beta, alpha = state.beta_hat, state.alpha_hat
    if gains.adaptive:
        psi_d = pi_h - beta - math.atan(ye / dh)
        theta_d = pi_v + alpha + math.atan(ze / dv)
        beta += dt * gains.adaptation_gain * dh / math.sqrt(dh * dh + ye * ye) * ye
        alpha += dt * gains.adaptation_gain_vertical * dv / math.sqrt(dv * dv + ze * ze) * ze
    else:
        psi_d = pi_h - math.atan(ye / dh)
        theta_d = pi_v + math.atan(ze / dv)
    out = GuidanceOutput(psi_d, theta_d, path_depth(p0, p1, xe), xe, ye, ze, finished)
    return out, GuidanceState(leg, beta, alpha)


def path_variable(starts: Any, units: Any, leg: int, last: int, along: float, eta_dot: Sequence[float]) -> tuple[float, float]:
    """The path variable ``s`` (m along the whole path) of a vehicle ``along`` its active ``leg`` (clipped to the
    ``last``) and its rate: the path-frame velocity ``eta_dot`` (NED) on the leg's unit vector; ``starts`` (legs,)
    where each leg starts along the path, ``units`` (legs, 3) each leg's unit vector
    (:func:`shoal.formation.path_coordination.progress_starts`)."""
    k = min(leg, last)
    return starts[k] + along, eta_dot[0] * units[k, 0] + eta_dot[1] * units[k, 1] + eta_dot[2] * units[k, 2]
