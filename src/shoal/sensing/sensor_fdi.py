"""Sensor FDI: a chi-square window test on each sensor's normalised innovations, isolation by sensor, reconfiguration.

The navigation filter's innovation ``y`` of a sensor with covariance ``S`` has, while the
sensor and the filter are healthy, a normalised innovation squared ``NIS = y^T S^-1 y`` that is
chi-square with ``dof`` degrees of freedom (1: heading, gyro; 2: position fix, DVL).  Every
sensor of every vehicle keeps its own test: the NIS of its used measurements (those that
arrived and passed the filter's gate) are summed over consecutive windows of ``samples``
measurements; a window whose sum exceeds the chi-square quantile of ``samples * dof`` degrees
of freedom at ``false_alarm_probability`` raises the alarm.  On white, consistent innovations the
false-alarm probability of every window of every test is exactly ``false_alarm_probability``
(the design rate; per hour: that times the windows per hour).

Isolation is structured by sensor: the alarm names the sensor whose test fired (a compass bias
makes the heading innovations biased at once, while the fixes see its effect only through the
dead-reckoned track, later).  Reconfiguration: once isolated, the filter no longer uses that
sensor's measurements on that vehicle (``exclude``; off: detection and isolation only).  The
window's mean innovation is the estimate of the fault (a bias, in the sensor's unit).

The gyro's test pauses while the DVL does not measure (out of bottom lock, dropped or
excluded) and for one window after it measures again: the filter's yaw-rate prediction then
rests on a drifting velocity estimate (the model couples ``r`` to ``u, v``), and on the
six-vehicle test fleet its innovations were biased by about 2 sigma through long lock losses,
which raised false gyro alarms (6 in 30 vehicle-hours) before this pause, and 1 in the half
second after lock returned.

A dropout is no measurement: no innovation test sees it (the filter predicts through it as
through a bottom-lock loss).  The position fixes' outliers are rejected by the gate before the
test, so an outlier burst on the fixes is handled by the gate, not by the test.

The CUSUM alternative (``test = "cusum"``): every used measurement adds ``NIS - k dof`` to a
statistic that is kept at or above 0 (Page's one-sided CUSUM on the NIS; ``k`` =
``cusum_reference`` per degree of freedom, > 1 so that it drifts down while healthy), and the
alarm is raised when it exceeds ``h``.  ``h`` is ``cusum_threshold`` when given; otherwise it is
derived from the design average run length to a false alarm of one test, ``arl_hours``, on
white, consistent innovations (:func:`cusum_arl`: the Brook-Evans Markov chain of the
statistic with chi-square increments, solved for ``h`` by :func:`cusum_threshold`).  The
estimate of the fault is the mean innovation since the statistic last left 0 (the estimate of
the change time).  The warm-up and the gyro's pause are the chi-square test's.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.models import sensors as sensor_model

FloatArray = NDArray[np.float64]

#: The tested sensors' names (the order of the filter's updates) and their degrees of freedom.
TESTED = ("position", "heading", "dvl", "gyro")
DOF = (2, 1, 2, 1)
#: The innovation tests (``[sensing.fdi] test``), by their code in the engines' table.
TESTS = ("chi2", "cusum")
#: Columns of the engines' (4, 8) table, one row per tested sensor (shoal.models.sensors.C_*).
C_SAMPLES, C_THRESHOLD, C_EXCLUDE, C_WARMUP, C_TEST, C_REFERENCE, C_TRIAL, C_TRIAL_THRESHOLD = range(8)
N_CONFIG = 8


@dataclass(frozen=True)
class SensorFdiParams:
    """The sensor FDI's tuning.

    Parameters
    ----------
    window_s
        Window of the heading, DVL and gyro tests (s of measurements at the step rate; chi-square).
    position_fixes
        Window of the position fix's test (fixes; chi-square).
    false_alarm_probability
        Design false-alarm probability of one window of one test (white, consistent innovations; chi-square).
    exclude
        Reconfigure: stop using an isolated sensor's measurements.
    warmup_s
        Time from the start of the run without tests (the filter settles from its initial
        covariance: its first seconds' innovations are not yet consistent).
    test
        ``"chi2"`` (the window test) or ``"cusum"`` (Page's CUSUM on the NIS).
    cusum_reference
        The CUSUM's reference ``k`` per degree of freedom (> 1): each measurement adds ``NIS - k dof``.
    cusum_threshold
        The CUSUM's alarm threshold ``h`` (> 0); None: derived from ``arl_hours``.
    arl_hours
        The CUSUM's design average run length to a false alarm of one test (hours of measurements).
    trial_s
        The compass' exclusion trial (s; 0: none): after the heading test fires, the compass is
        excluded and its innovation against the filter without it tells a compass fault (an
        offset) from a gyro fault (a drift); the gyro is isolated on a drift whose slope exceeds
        the two-sided normal quantile at ``false_alarm_probability``.
    """

    window_s: float = 1.0
    position_fixes: int = 5
    false_alarm_probability: float = 1e-7
    exclude: bool = True
    warmup_s: float = 10.0
    test: str = "chi2"
    cusum_reference: float = 3.0
    cusum_threshold: float | None = None
    arl_hours: float = 4000.0
    trial_s: float = 5.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.window_s) and self.window_s > 0):
            raise ScenarioError(f"must be a finite time > 0 s, got {self.window_s!r}", key="sensing.fdi.window_s")
        if self.position_fixes < 1:
            raise ScenarioError(f"must be >= 1, got {self.position_fixes}", key="sensing.fdi.position_fixes")
        if not (np.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise ScenarioError(f"must be a finite time >= 0 s, got {self.warmup_s!r}", key="sensing.fdi.warmup_s")
        p = self.false_alarm_probability
        if not (np.isfinite(p) and 0.0 < p < 1.0):
            raise ScenarioError(f"must be a finite probability in (0, 1), got {p!r}", key="sensing.fdi.false_alarm_probability")
        self._check_cusum()

    def _check_cusum(self) -> None:
        if self.test not in TESTS:
            raise ScenarioError(f"must be one of {', '.join(map(repr, TESTS))}, got {self.test!r}", key="sensing.fdi.test")
        k = self.cusum_reference
        if not (np.isfinite(k) and k > 1.0):
            raise ScenarioError(f"must be a finite number > 1 (the NIS' mean per degree of freedom is 1), got {k!r}",
                                key="sensing.fdi.cusum_reference")  # fmt: skip
        h = self.cusum_threshold
        if h is not None and not (np.isfinite(h) and h > 0.0):
            raise ScenarioError(f"must be a finite number > 0, got {h!r}", key="sensing.fdi.cusum_threshold")
        a = self.arl_hours
        if not (np.isfinite(a) and a > 0.0):
            raise ScenarioError(f"must be a finite time > 0 h, got {a!r}", key="sensing.fdi.arl_hours")
        if not (np.isfinite(self.trial_s) and self.trial_s >= 0.0):
            raise ScenarioError(f"must be a finite time >= 0 s, got {self.trial_s!r}", key="sensing.fdi.trial_s")

    def samples(self, dt: float) -> tuple[int, int, int, int]:
        """Measurements per window of each test (position, heading, DVL, gyro) on a grid of step ``dt``."""
        n = max(1, round(self.window_s / dt))
        return (self.position_fixes, n, n, n)

    def config(self, dt: float, fix_period_s: float | None = None) -> FloatArray:
        """The (4, 8) table of the engines (columns ``C_*``): samples per window, the threshold (on the NIS sum of a
        window, or the CUSUM's ``h``), exclude (1.0 / 0.0), warm-up, the test (0: chi-square, 1: CUSUM), the CUSUM's
        reference on the NIS (``k dof``; 0 for chi-square), and in the heading's row the compass' exclusion trial (s)
        and its threshold on the slope's ``t^2``.  ``fix_period_s``: the position fixes' period (the
        CUSUM's run length in fixes; default ``dt``)."""
        out = np.zeros((sensor_model.N_TESTED, N_CONFIG))
        period = (dt if fix_period_s is None else fix_period_s, dt, dt, dt)
        from shoal.math import chi2  # scipy.stats.chi2's numbers without importing scipy.stats (~0.6 s)

        for s, (m, dof) in enumerate(zip(self.samples(dt), DOF, strict=True)):
            if self.test == "cusum":
                ref = self.cusum_reference * dof
                thr = self.cusum_threshold
                if thr is None:
                    thr = cusum_threshold(ref, dof, self.arl_hours * 3600.0 / period[s])
                out[s, :6] = (m, thr, 0.0, self.warmup_s, 1.0, ref)
            else:
                out[s, :6] = (m, float(chi2.isf(self.false_alarm_probability, m * dof)), 0.0, self.warmup_s, 0.0, 0.0)
            out[s, C_EXCLUDE] = 1.0 if self.exclude else 0.0
        out[1, C_TRIAL] = self.trial_s
        out[1, C_TRIAL_THRESHOLD] = float(chi2.isf(self.false_alarm_probability, 1))
        return out

    def design_rates(self, dt: float, fix_period_s: float) -> dict[str, tuple[float, float]]:
        """Per tested sensor, the design average run length to a false alarm (h) and false alarms per hour, on white,
        consistent innovations measured at every step (``fix_period_s`` for the fixes); the sum over the sensors is
        the rate per vehicle-hour."""
        table = self.config(dt, fix_period_s)
        out = {}
        for s, name in enumerate(TESTED):
            per_hour = 3600.0 / (fix_period_s if s == 0 else dt)  # measurements per hour
            if self.test == "cusum":
                arl = cusum_arl(table[s, C_THRESHOLD], table[s, C_REFERENCE], DOF[s]) / per_hour
            else:
                arl = table[s, C_SAMPLES] / (self.false_alarm_probability * per_hour)
            out[name] = (arl, 1.0 / arl)
        return out


def cusum_arl(threshold: float, reference: float, dof: int, cells: int = 400) -> float:
    """Average run length (measurements) to the alarm of the CUSUM ``g = max(0, g + NIS - reference)``, ``g > threshold``,
    from ``g = 0``, with ``NIS`` chi-square of ``dof`` degrees of freedom (Brook and Evans' Markov chain of ``cells``
    states; the increments' distribution through its CDF, so the chi-square's singular density at 0 does no harm)."""
    w = 2.0 * threshold / (2 * cells - 1)
    centre = np.arange(cells) * w
    upper = centre[None, :] + 0.5 * w - centre[:, None] + reference  # NIS below which g lands at or below cell j
    from shoal.math import chi2  # scipy.stats.chi2's numbers without importing scipy.stats (~0.6 s)

    cdf = chi2.cdf(upper, dof)
    R = np.diff(np.concatenate([np.zeros((cells, 1)), cdf], axis=1), axis=1)  # R[i, 0] = P(g lands in [0, w/2))
    run = np.linalg.solve(np.eye(cells) - R, np.ones(cells))
    return float(run[0])


@cache
def cusum_threshold(reference: float, dof: int, arl: float) -> float:
    """The CUSUM's threshold whose average run length to a false alarm is ``arl`` measurements (:func:`cusum_arl`)."""
    if arl <= 1.0:
        raise ScenarioError(f"the design run length is {arl:g} measurements, must be > 1", key="sensing.fdi.arl_hours")

    from scipy.optimize import brentq  # imported here: see chi2 above

    def gap(h: float) -> float:
        return float(np.log(cusum_arl(h, reference, dof)) - np.log(arl))

    hi = 10.0 * reference
    while gap(hi) < 0.0:
        hi *= 2.0
    return float(brentq(gap, 1e-6, hi, xtol=1e-6))
