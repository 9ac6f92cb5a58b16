"""The result of one finished run as the outputs read it: what ran, its time series and its metrics.

A :class:`RunOutcome` is what every writer of a run directory, every figure and
every report takes; the studies (:mod:`shoal.study.runner`, the sweeps, the
fleet) make them.  Everything else a figure needs (fault onsets, FDI reports,
actuator limits, the scenario graph) is plain data in ``result.metadata``
(:mod:`shoal.io.events`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shoal.metrics.definitions import MetricSpec
from shoal.sim.result import Result

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RunOutcome:
    """A finished run and its metrics (empty when the run diverged).

    ``metric_spec`` is how the metrics were computed (it says which signal the
    control effort is, and so its unit).
    """

    case: str
    scheme: str
    label: str
    result: Result
    metrics: dict[str, FloatArray] = field(default_factory=dict)
    elapsed: float = 0.0
    formation_error: FloatArray | None = None
    metric_spec: MetricSpec = field(default_factory=MetricSpec)

    @property
    def ok(self) -> bool:
        """True when the run finished without diverging."""
        return self.result.status == "ok"
