"""Metrics of thesis 3.7 (and 4.3) as pure functions of a Result."""

from shoal.metrics.definitions import (
    METRIC_NAMES,
    MetricSpec,
    compute_metrics,
    formation_distance_error,
    max_abs_control_effort,
    max_error,
    settling_time,
    steady_state_error,
    team_rms,
)
from shoal.metrics.integral import INTEGRAL_METRIC_NAMES, control_energy, iae, integral_metrics, ise

__all__ = [
    "INTEGRAL_METRIC_NAMES",
    "METRIC_NAMES",
    "MetricSpec",
    "compute_metrics",
    "control_energy",
    "formation_distance_error",
    "iae",
    "integral_metrics",
    "ise",
    "max_abs_control_effort",
    "max_error",
    "settling_time",
    "steady_state_error",
    "team_rms",
]
