"""3-D ocean currents for the 6-DOF vehicles: constant, sheared with depth, Gauss-Markov (Fossen 2021, sec. 10.3).

A current is given in NED by its speed ``V_c``, its horizontal direction ``beta_c`` (towards which
the water flows, from north) and its vertical angle ``alpha_c`` (positive: flowing down)::

    v_c^n = V_c (cos(alpha_c) cos(beta_c), sin(beta_c), sin(alpha_c) cos(beta_c))

(``v_c^n = R_y,alpha_c^T R_z,-beta_c^T [V_c, 0, 0]``, Fossen's 3-D irrotational current; Fossen 2011,
sec. 8.3, and 2021, sec. 10.3), the horizontal current of :mod:`shoal.models.current` when ``alpha_c = 0``.  The vehicle
model (:func:`shoal.models.fossen6.current_in_body`) takes ``v_c^n`` at the vehicle and its rate
along the path, ``dv_c^n/dt = d/dt|_fixed point + (d v_c^n / dz) z_dot``; every field here answers
``at(t, z, z_dot) -> (v_c^n, dv_c^n/dt)``.

* :class:`UniformCurrent3D` -- speed and both angles fixed.
* :class:`ProfileCurrent3D` -- the speed a function of the depth ``z`` (m, down), fixed angles:
  ``"linear"``: ``V_c(z) = max(0, surface_speed + shear z)`` (:func:`shoal.models.current.shear_speed`);
  ``"power"``: ``V_c(z) = surface_speed (1 - z / depth)^exponent`` for ``0 <= z < depth`` (the
  seabed at ``depth``; ``exponent = 1/7`` is the classical tidal profile), ``surface_speed``
  above the surface and 0 below the seabed.
* :class:`SampledCurrent3D` -- the first-order Gauss-Markov process (as the 3-DOF current's,
  :mod:`shoal.environment.currents`) ``x_dot + mu x = w`` of the speed, the direction and the
  vertical angle, each saturated, sampled on a grid (:func:`gauss_markov_series_3d`) and linearly
  interpolated between samples, so the current is continuous and its rate the slope of its interval.

The draws are keyed hashes (:func:`shoal.models.draws.keyed_normal`: SplitMix64 of (seed,
:data:`~shoal.models.draws.STREAM_CURRENT_3D`, component, step), Box-Muller), as the sensors'
are: a longer run repeats a shorter one over their common time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from shoal.models import draws

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: Components of the Gauss-Markov state, in order.
GM_COMPONENTS = ("speed", "direction", "vertical_angle")

__all__ = [
    "GM_COMPONENTS",
    "CurrentAt3D",
    "ProfileCurrent3D",
    "ProfileParams",
    "SampledCurrent3D",
    "UniformCurrent3D",
    "current_ned",
    "gauss_markov_normals",
    "gauss_markov_series_3d",
    "linear_speed",
    "power_speed",
    "sampled_ned",
]


class CurrentAt3D(Protocol):
    """A 3-D current field as the 6-DOF model reads it."""

    def at(self, t: float, z: float, z_dot: float, before: bool = False) -> tuple[Vec3, Vec3]:
        """``(v_c^n, dv_c^n/dt)`` (m/s, m/s^2) at time ``t``, depth ``z``, for a vehicle moving down at ``z_dot``.

        ``before``: the rate just before ``t`` (where it jumps at ``t``: an integration step that ends at ``t``).
        """
        ...


def current_ned(speed: float, direction: float, vertical_angle: float) -> Vec3:
    """``v_c^n`` of a current of speed ``V_c`` towards ``beta_c = direction`` at ``alpha_c = vertical_angle`` (rad)."""
    ca, sa = np.cos(vertical_angle), np.sin(vertical_angle)
    cb, sb = np.cos(direction), np.sin(direction)
    return float(speed * ca * cb), float(speed * sb), float(speed * sa * cb)


def linear_speed(surface_speed: float, shear: float, z: float) -> tuple[float, float]:
    """``(V_c, dV_c/dz)`` of the linear profile ``max(0, V_0 + s z)``."""
    v = surface_speed + shear * z
    return (float(v), float(shear)) if v > 0.0 else (0.0, 0.0)


def power_speed(surface_speed: float, depth: float, exponent: float, z: float) -> tuple[float, float]:
    """``(V_c, dV_c/dz)`` of the power profile ``V_0 (1 - z / depth)^exponent`` (``V_0`` above 0, 0 below the seabed)."""
    if z <= 0.0:
        return float(surface_speed), 0.0
    if z >= depth:
        return 0.0, 0.0
    f = 1.0 - z / depth
    return float(surface_speed * f**exponent), float(-surface_speed * exponent / depth * f ** (exponent - 1.0))


@dataclass(frozen=True)
class UniformCurrent3D:
    """A uniform, steady current: ``speed`` (m/s), ``direction`` ``beta_c`` and ``vertical_angle`` ``alpha_c`` (rad)."""

    speed: float = 0.0
    direction: float = 0.0
    vertical_angle: float = 0.0

    def at(self, t: float, z: float, z_dot: float, before: bool = False) -> tuple[Vec3, Vec3]:
        """The same velocity everywhere, no rate."""
        return current_ned(self.speed, self.direction, self.vertical_angle), (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ProfileParams:
    """The parameters of a current sheared with depth and their defaults, in one place: the fields of
    :class:`ProfileCurrent3D` and of the checked :class:`shoal.environment.currents3d.ShearCurrent3D`.

    ``profile`` ``"linear"`` (``surface_speed``, m/s, ``shear``, 1/s) or ``"power"`` (``surface_speed``,
    the seabed's ``depth``, m, ``exponent``); the angles ``direction`` and ``vertical_angle`` (rad) fixed.
    """

    profile: Literal["linear", "power"] = "linear"
    surface_speed: float = 0.0
    shear: float = 0.0
    depth: float = 100.0
    exponent: float = 1.0 / 7.0
    direction: float = 0.0
    vertical_angle: float = 0.0


@dataclass(frozen=True)
class ProfileCurrent3D(ProfileParams):
    """A current whose speed changes with depth (``profile``: ``"linear"`` or ``"power"``), fixed angles
    (the fields: :class:`ProfileParams`)."""

    def speed(self, z: float) -> tuple[float, float]:
        """``(V_c, dV_c/dz)`` at depth ``z``."""
        if self.profile == "linear":
            return linear_speed(self.surface_speed, self.shear, z)
        return power_speed(self.surface_speed, self.depth, self.exponent, z)

    def at(self, t: float, z: float, z_dot: float, before: bool = False) -> tuple[Vec3, Vec3]:
        """The profile's velocity at ``z`` and its rate ``(dv/dz) z_dot`` along the path."""
        v, dv = self.speed(z)
        unit = current_ned(1.0, self.direction, self.vertical_angle)
        return (v * unit[0], v * unit[1], v * unit[2]), (dv * z_dot * unit[0], dv * z_dot * unit[1], dv * z_dot * unit[2])


@dataclass(frozen=True)
class SampledCurrent3D:
    """A uniform current sampled at ``t_k = k dt`` (``velocity`` (K, 3) in NED), linear between samples.

    Past the last sample the current holds it (rate 0).
    """

    dt: float
    velocity: FloatArray

    def at(self, t: float, z: float, z_dot: float, before: bool = False) -> tuple[Vec3, Vec3]:
        """The interpolated velocity and the slope of its interval (``before``: of the interval ending at ``t``)."""
        last = self.velocity.shape[0] - 1
        x = t / self.dt
        k = int(np.ceil(x - 1e-9)) - 1 if before else int(np.floor(x + 1e-9))
        k = min(max(k, 0), last)
        if k >= last:
            v = self.velocity[last]
            return (float(v[0]), float(v[1]), float(v[2])), (0.0, 0.0, 0.0)
        a, b = self.velocity[k], self.velocity[k + 1]
        f = min(max(x - k, 0.0), 1.0)
        v = a + f * (b - a)
        s = (b - a) / self.dt
        return (float(v[0]), float(v[1]), float(v[2])), (float(s[0]), float(s[1]), float(s[2]))


def gauss_markov_normals(seed: int, component: int, n_steps: int) -> FloatArray:
    """Standard normal draws of one component at steps ``0 .. n_steps - 1``: Box-Muller of two keyed uniform draws.

    Draw ``k`` is a function of ``(seed, component, k)`` only (keys ``2 component`` and ``2 component + 1``
    of the stream :data:`~shoal.models.draws.STREAM_CURRENT_3D`).
    """
    steps = np.arange(n_steps, dtype=np.int64)
    return draws.keyed_normal(int(seed), draws.STREAM_CURRENT_3D, 2 * component, 2 * component + 1, steps)


def gauss_markov_series_3d(
    mean: FloatArray, sigma: FloatArray, mu: FloatArray, lower: FloatArray, upper: FloatArray,
    seed: int, dt: float, n_steps: int,
) -> FloatArray:  # fmt: skip
    """The saturated Gauss-Markov process of (speed, direction, vertical angle) from its means: (n_steps + 1, 3).

    The exact discretisation ``x' = clip(m + a (x - m) + s n, lower, upper)``, ``a = exp(-mu dt)``,
    ``s = sigma sqrt(1 - a^2)`` (``sigma sqrt(dt)`` for ``mu = 0``, a random walk), as the 3-DOF
    current's (:func:`shoal.models.draws.gauss_markov_series`): ``sigma`` is the stationary standard
    deviation, independent of ``dt``.
    """
    out = np.empty((n_steps + 1, 3))
    a = np.exp(-mu * dt)
    spread = np.where(mu > 0.0, sigma * np.sqrt(np.maximum(0.0, 1.0 - a * a)), sigma * np.sqrt(dt))
    for j in range(3):
        m, aj, sj, lo, hi = float(mean[j]), float(a[j]), float(spread[j]), float(lower[j]), float(upper[j])
        x = m
        out[0, j] = x
        nz = gauss_markov_normals(seed, j, n_steps).tolist()
        for k in range(n_steps):
            x = min(max(m + aj * (x - m) + sj * nz[k], lo), hi)
            out[k + 1, j] = x
    return out


def sampled_ned(series: FloatArray, dt: float) -> SampledCurrent3D:
    """The NED velocity of a (speed, direction, vertical angle) series as a :class:`SampledCurrent3D`."""
    s, b, al = series[:, 0], series[:, 1], series[:, 2]
    vel = np.column_stack([s * np.cos(al) * np.cos(b), s * np.sin(b), s * np.sin(al) * np.cos(b)])
    return SampledCurrent3D(dt=float(dt), velocity=vel)
