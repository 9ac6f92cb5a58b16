"""3-D ocean currents for the 6-DOF vehicles: the user-facing, checked fields (:mod:`shoal.models.current3d`).

Named as the horizontal currents of :mod:`shoal.environment.currents`, with the vertical angle
``alpha_c`` added (Fossen's 3-D current; angles in rad):

* :class:`ConstantCurrent3D` -- ``speed``, ``direction`` (``beta_c``), ``vertical_angle`` (``alpha_c``);
* :class:`ShearCurrent3D` -- the speed a profile of depth: ``"linear"`` (``surface_speed``,
  ``shear`` 1/s, as :class:`~shoal.environment.currents.ShearCurrent`) or ``"power"``
  (``surface_speed``, ``depth`` of the seabed, ``exponent``), fixed angles;
* :class:`GaussMarkovCurrent3D` -- speed, direction and vertical angle each a saturated first-order
  Gauss-Markov process (``mean_*``, ``*_sigma``, ``*_mu``, ``*_min``, ``*_max`` as
  :class:`~shoal.environment.currents.GaussMarkovParams`), drawn from keyed hashes of the seed.

Each gives :meth:`field` ``(dt, n_steps, seed)``: the :class:`shoal.models.current3d.CurrentAt3D`
the 6-DOF model reads (``at(t, z, z_dot) -> (v_c^n, dv_c^n/dt)``).  A bad value is a
:class:`~shoal.errors.ScenarioError` naming its key (``current.<name>``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from shoal.blocks.contract import KernelRecord
from shoal.environment.currents import GaussMarkovSpeedDirection
from shoal.errors import ScenarioError
from shoal.models import current3d as c3

__all__ = ["ConstantCurrent3D", "Current3D", "GaussMarkovCurrent3D", "ShearCurrent3D"]


def _finite(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        v = float(getattr(obj, name))
        if not np.isfinite(v):
            raise ScenarioError(f"must be a finite number, got {v!r}", key=f"current.{name}")


def _nonnegative(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        if float(getattr(obj, name)) < 0:
            raise ScenarioError(f"must be >= 0, got {getattr(obj, name)}", key=f"current.{name}")


@dataclass(frozen=True)
class ConstantCurrent3D:
    """A uniform, steady 3-D current: ``speed`` (m/s), ``direction`` ``beta_c`` and ``vertical_angle`` ``alpha_c`` (rad)."""

    speed: float = 0.0
    direction: float = 0.0
    vertical_angle: float = 0.0

    def __post_init__(self) -> None:
        _finite(self, ("speed", "direction", "vertical_angle"))
        _nonnegative(self, ("speed",))

    def field(self, dt: float = 0.0, n_steps: int = 0, seed: int = 0) -> c3.CurrentAt3D:
        """The model's field (the arguments are unused)."""
        return c3.UniformCurrent3D(self.speed, self.direction, self.vertical_angle)

    def kernel_record(self) -> KernelRecord:
        """Feature ``"current3d.constant"``."""
        values = {"speed": self.speed, "direction": self.direction, "vertical_angle": self.vertical_angle}
        return KernelRecord("ConstantCurrent3D", "current3d.constant", values)


@dataclass(frozen=True)
class ShearCurrent3D(c3.ProfileParams):
    """A current sheared with depth: ``profile`` ``"linear"`` (``surface_speed + shear z``) or ``"power"``.

    ``"power"``: ``surface_speed (1 - z / depth)^exponent`` between the surface and the seabed at
    ``depth`` (m; ``exponent = 1/7``: the classical tidal profile).  The fields and their defaults:
    :class:`shoal.models.current3d.ProfileParams`; this class checks them.
    """

    def __post_init__(self) -> None:
        if self.profile not in ("linear", "power"):
            raise ScenarioError(f"must be 'linear' or 'power', got {self.profile!r}", key="current.profile")
        _finite(self, ("surface_speed", "shear", "depth", "exponent", "direction", "vertical_angle"))
        _nonnegative(self, ("surface_speed",))
        if self.profile == "power" and not (self.depth > 0 and self.exponent > 0):
            key = "current.depth" if not self.depth > 0 else "current.exponent"
            raise ScenarioError("must be > 0 for the power profile", key=key)

    def field(self, dt: float = 0.0, n_steps: int = 0, seed: int = 0) -> c3.CurrentAt3D:
        """The model's field (the arguments are unused)."""
        return c3.ProfileCurrent3D(**self._values())

    def kernel_record(self) -> KernelRecord:
        """Feature ``"current3d.shear"``."""
        return KernelRecord("ShearCurrent3D", "current3d.shear", self._values())

    def _values(self) -> dict[str, Any]:
        """The fields by name, in their order (``profile`` first)."""
        return {f.name: getattr(self, f.name) for f in fields(c3.ProfileParams)}


@dataclass(frozen=True)
class GaussMarkovCurrent3D(GaussMarkovSpeedDirection):
    """Speed, direction and vertical angle as saturated first-order Gauss-Markov processes.

    ``x_dot + mu x = w`` about each mean, with the stationary standard deviation ``sigma`` and the
    limits ``[min, max]`` (the exact discretisation of :func:`shoal.models.current3d.gauss_markov_series_3d`;
    ``mu = 0``: a random walk, ``sigma`` then per square-root second).  Defaults: the 3-DOF
    :class:`~shoal.environment.currents.GaussMarkovParams` values for speed and direction (the fields
    of :class:`~shoal.environment.currents.GaussMarkovSpeedDirection`, first), a vertical angle fixed at 0.
    """

    mean_vertical_angle: float = 0.0
    vertical_angle_sigma: float = 0.0
    vertical_angle_mu: float = 1.0 / 600.0
    vertical_angle_min: float = float(-np.pi / 2)
    vertical_angle_max: float = float(np.pi / 2)

    def __post_init__(self) -> None:
        names = tuple(self.__dataclass_fields__)
        _finite(self, names)
        _nonnegative(self, (*(n for n in names if n.endswith(("_sigma", "_mu"))), "speed_min"))
        for comp in c3.GM_COMPONENTS:
            lo, mean, hi = getattr(self, f"{comp}_min"), getattr(self, f"mean_{comp}"), getattr(self, f"{comp}_max")
            if not lo <= mean <= hi:
                raise ScenarioError(f"{mean} must lie within [{comp}_min, {comp}_max] = [{lo}, {hi}]", key=f"current.mean_{comp}")

    def as_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(mean, sigma, mu, lower, upper)``, each (3,) for (speed, direction, vertical angle)."""
        comps = c3.GM_COMPONENTS
        return (
            np.array([getattr(self, f"mean_{c}") for c in comps], dtype=float),
            np.array([getattr(self, f"{c}_sigma") for c in comps], dtype=float),
            np.array([getattr(self, f"{c}_mu") for c in comps], dtype=float),
            np.array([getattr(self, f"{c}_min") for c in comps], dtype=float),
            np.array([getattr(self, f"{c}_max") for c in comps], dtype=float),
        )

    def series(self, dt: float, n_steps: int, seed: int) -> np.ndarray:
        """``(n_steps + 1, 3)`` samples of (speed, direction, vertical angle) at ``t_k = k dt``."""
        if not (np.isfinite(dt) and dt > 0):
            raise ScenarioError(f"must be a step > 0 s, got {dt}", key="current.dt")
        if n_steps < 0:
            raise ScenarioError(f"must be >= 0, got {n_steps}", key="current.n_steps")
        return c3.gauss_markov_series_3d(*self.as_arrays(), int(seed), float(dt), int(n_steps))

    def field(self, dt: float, n_steps: int, seed: int) -> c3.CurrentAt3D:
        """The sampled current of a run of ``n_steps`` steps of ``dt`` (linear between samples)."""
        return c3.sampled_ned(self.series(dt, n_steps, seed), dt)

    def kernel_record(self) -> KernelRecord:
        """Feature ``"current3d.gauss_markov"``: ``mean``, ``sigma``, ``mu``, ``lower``, ``upper`` (3,) each."""
        keys = ("mean", "sigma", "mu", "lower", "upper")
        return KernelRecord("GaussMarkovCurrent3D", "current3d.gauss_markov", dict(zip(keys, self.as_arrays(), strict=True)))


Current3D = ConstantCurrent3D | ShearCurrent3D | GaussMarkovCurrent3D
