"""The arithmetic of the seeded sensor models of :mod:`shoal.sensing.sensors`, componentwise.

Each function maps the true value and this step's standard normal draws to a
measurement; which measurements arrive (fix schedule, dropouts, bottom lock) is logic
the engines keep (:func:`shoal.sensing.sensors.sense`, :mod:`shoal.sim.engines.scalar_onboard`).
Used on arrays over agents by the numpy engine and inlined on numbers by the scalar kernel.
"""

from __future__ import annotations

from typing import Any

from shoal.models.navigation import wrap


def position_fix(
    x: Any, y: Any, sigma: Any, outlier_sigma: Any, n_x: Any, n_y: Any, o_x: Any, o_y: Any, outlier: Any
) -> tuple[Any, Any]:
    """An acoustic fix of ``(x, y)``: white error ``sigma n``, plus ``outlier_sigma o`` for an outlier (weight 1.0, else 0.0)."""
    return (x + sigma * n_x) + outlier * (outlier_sigma * o_x), (y + sigma * n_y) + outlier * (outlier_sigma * o_y)


def heading(psi: Any, bias: Any, sigma: Any, n: Any) -> Any:
    """A compass heading: ``wrap(psi + b + sigma n)``."""
    return wrap((psi + bias) + sigma * n)


def with_noise(value: Any, sigma: Any, n: Any) -> Any:
    """A white-noise measurement ``value + sigma n`` (gyro, DVL)."""
    return value + sigma * n


def bias_walk(bias: Any, step: Any, n: Any) -> Any:
    """The heading bias' random walk: ``b + step n`` with ``step = q sqrt(dt)``."""
    return bias + step * n


def fix_period(rate_hz: Any, dt: Any) -> Any:
    """Steps between position fixes at ``rate_hz`` on a grid of step ``dt`` (at least 1; scalars)."""
    return max(1, round(1.0 / (rate_hz * dt)))
