"""Sensor FDI of a 6-DOF vehicle: a chi-square window test on each sensor's normalised innovations, isolation, exclusion.

The test of :mod:`shoal.sensing.sensor_fdi` on the 6-DOF filter's sensors
(:data:`shoal.sensing.ekf6.SENSORS6`: position fix, range, depth, AHRS attitude, DVL, gyros),
with the same tuning (:class:`~shoal.sensing.sensor_fdi.SensorFdiParams`): the NIS of a
sensor's used measurements (``dof`` 2, 1, 1, 3, 3, 3) are summed over consecutive windows of
``window_s`` of measurements (the fix and the range: ``position_fixes`` measurements); a
window whose sum exceeds the chi-square quantile of ``samples * dof`` degrees of freedom at
``false_alarm_probability`` raises the alarm of that sensor (structured isolation: one test per
sensor), and with ``exclude`` the filter stops using it on that vehicle.  The window's mean
innovation is the fault's estimate (a bias, in the sensor's unit, per component).  Nothing is
tested before ``warmup_s``.  On white, consistent innovations the false-alarm probability of
each window of each test is ``false_alarm_probability``: with the defaults (1e-7, 1 s windows
at the step rate) about ``1e-7 * (4 * 3600 + 360)`` = 1.5e-3 per vehicle-hour for the four
step-rate sensors and the 0.5 Hz fixes.

A dropout is no measurement and no test sees it; the fixes' and the ranges' outliers are
rejected by the filter's gate before the test.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shoal.models import sensors6 as ms6
from shoal.sensing.ekf6 import DIMS6, SENSORS6, Update
from shoal.sensing.sensor_fdi import SensorFdiParams

FloatArray = NDArray[np.float64]


def window_samples(params: SensorFdiParams, dt: float) -> tuple[int, ...]:
    """Measurements per window of each sensor of :data:`~shoal.sensing.ekf6.SENSORS6` on a grid of step ``dt``."""
    n = max(1, round(params.window_s / dt))
    return tuple(params.position_fixes if s in ("position", "range") else n for s in SENSORS6)


def thresholds(params: SensorFdiParams, dt: float) -> tuple[float, ...]:
    """The threshold on each test's window NIS sum: the chi-square quantile at the design false-alarm probability."""
    from shoal.math import chi2  # scipy.stats.chi2's numbers without importing scipy.stats (~0.6 s)

    return tuple(
        float(chi2.isf(params.false_alarm_probability, m * d)) for m, d in zip(window_samples(params, dt), DIMS6, strict=True)
    )


@dataclass
class Fdi6State:
    """The tests of one vehicle (mutable, owned by one run): window sums, counts, innovation sums, alarms."""

    samples: tuple[int, ...]
    threshold: tuple[float, ...]
    nis_sum: FloatArray = field(default_factory=lambda: np.zeros(len(SENSORS6)))
    count: FloatArray = field(default_factory=lambda: np.zeros(len(SENSORS6)))
    y_sum: FloatArray = field(default_factory=lambda: np.zeros((len(SENSORS6), 3)))
    #: when each test fired (s; NaN before)
    fired_at: FloatArray = field(default_factory=lambda: np.full(len(SENSORS6), np.nan))
    #: the mean innovation of the window that fired
    estimate: FloatArray = field(default_factory=lambda: np.full((len(SENSORS6), 3), np.nan))
    #: when each test's current window began (s)
    window_start: FloatArray = field(default_factory=lambda: np.zeros(len(SENSORS6)))


def fdi6_init(params: SensorFdiParams, dt: float) -> Fdi6State:
    """The tests at the start of a run."""
    return Fdi6State(window_samples(params, dt), thresholds(params, dt))


def fdi6_step(state: Fdi6State, params: SensorFdiParams, updates: dict[str, Update], t: float) -> list[str]:
    """Add this step's used measurements to their tests (in place); the sensors whose test fired this step."""
    if t < params.warmup_s:
        return []
    used = np.zeros(len(SENSORS6), dtype=bool)
    nis, inno = np.zeros(len(SENSORS6)), np.zeros((len(SENSORS6), 3))
    for s, name in enumerate(SENSORS6):
        up = updates.get(name)
        if up is not None:
            used[s], nis[s], inno[s] = up.used, up.nis, up.innovation
    return fdi6_arrays(state, t, used, nis, inno)


def fdi6_arrays(state: Fdi6State, t: float, used: NDArray[np.bool_], nis: FloatArray, inno: FloatArray) -> list[str]:
    """:func:`fdi6_step` on the step's updates as arrays (``used``, ``nis`` (6), ``inno`` (6, 3) per sensor of
    :data:`~shoal.sensing.ekf6.SENSORS6`), from the warm-up on: :func:`shoal.models.sensors6.fdi_window`."""
    fired = np.zeros(len(SENSORS6), dtype=bool)
    if ms6.fdi_window(state.nis_sum, state.count, state.y_sum, state.fired_at, state.estimate, state.window_start,
                      state.samples, state.threshold, t, used, nis, inno, fired) == 0:  # fmt: skip
        return []
    return [name for s, name in enumerate(SENSORS6) if fired[s]]
