"""The fault detection and isolation (FDI) model: what the controller is told.

An :class:`FDIModel` is a list of reports "agent i is faulty from time t_c
with estimated loss f_hat (per actuator)".  It is built from the scenario's
``[fdi]`` section (possibly derived from the true faults with a delay and an
estimation error, which is how an *imperfect* FDI is modelled) and is the
only fault information a fault-tolerant controller receives.  A perfect FDI
is the special case with zero delay, exact severities and correct isolation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord
from shoal.blocks.ports import BlockInfo, Port, Signals
from shoal.errors import ScenarioError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FDIReport:
    """One FDI decision.

    Parameters
    ----------
    agent
        1-based agent reported faulty (may be a healthy agent: an isolation error).
    detected_at
        t_c, when the report is issued (s).
    severity
        Estimated loss of effectiveness f_hat per actuator (surge, sway, yaw), each in [0, 1).
    """

    agent: int
    detected_at: float
    severity: tuple[float, float, float]

    def __post_init__(self) -> None:
        f = np.asarray(self.severity, dtype=float)
        if f.shape != (3,):
            raise ScenarioError(f"FDI report for agent {self.agent}: severity needs 3 values (surge, sway, yaw)")
        if np.any(f < 0) or np.any(~np.isfinite(f)):
            raise ScenarioError(f"FDI report for agent {self.agent}: estimated severity must be in [0, 1)")
        if np.any(f >= 1.0):
            raise ScenarioError(
                f"FDI report for agent {self.agent}: an estimated severity of 100% makes "
                "varsigma = 1 - max(f_hat) = 0 and the compensation of eq. (4.1.14) undefined; "
                "give an estimate below 1 (e.g. 0.99)"
            )
        if not np.isfinite(self.detected_at) or self.detected_at < 0:
            raise ScenarioError(f"FDI report for agent {self.agent}: detected_at must be a time >= 0")


@dataclass(frozen=True)
class FDIModel:
    """All FDI reports for a fleet of ``n_agents``."""

    n_agents: int
    reports: tuple[FDIReport, ...] = ()

    def block_info(self, signals: Signals) -> BlockInfo:
        """What the FDI tells the fault-tolerant compensation: ``active`` (reported faulty) and ``f_hat`` per actuator.

        The reports switch at their detection times (feature ``"events"``).
        """
        return BlockInfo(
            type(self).__name__,
            "fdi",
            parameters=("reports",),
            outputs=(
                Port("active", (1,), ("1",), None, False, "1 where the agent is reported faulty"),
                signals.per_dof("f_hat", "1", "estimated loss of effectiveness per actuator"),
            ),
            features=frozenset({"events"} if self.reports else ()),
            description=f"{len(self.reports)} reports",
        )

    def __post_init__(self) -> None:
        seen = set()
        for r in self.reports:
            if not 1 <= r.agent <= self.n_agents:
                raise ScenarioError(f"FDI report names agent {r.agent}, but agents are 1..{self.n_agents}")
            if r.agent in seen:
                raise ScenarioError(f"FDI reports agent {r.agent} twice; give one report per agent")
            seen.add(r.agent)

    def report_events(self) -> tuple[dict[str, object], ...]:
        """The reports as plain records (``agent``, ``detected_at``, ``severity`` per actuator):
        what a run's results carry about what the controller is told."""
        return tuple(
            {"agent": int(r.agent), "detected_at": float(r.detected_at), "severity": tuple(float(x) for x in r.severity)}
            for r in self.reports
        )

    def detection_times(self) -> list[float]:
        """Times at which the FDI output changes, sorted."""
        return sorted({r.detected_at for r in self.reports})

    def status(self, t: float) -> tuple[NDArray[np.bool_], FloatArray]:
        """(reported faulty (N,), estimated severities f_hat (N, 3)) at time t."""
        active = np.zeros(self.n_agents, dtype=bool)
        f_hat = np.zeros((self.n_agents, 3))
        for r in self.reports:
            if t >= r.detected_at:
                active[r.agent - 1] = True
                f_hat[r.agent - 1] = r.severity
        return active, f_hat

    def kernel_record(self) -> KernelRecord:
        """Feature ``"fdi.reports"``: values ``n_agents`` and ``reports``, one plain
        ``(agent (1-based), detected_at, severity (3 numbers))`` tuple per report.

        A :class:`LiveFDI` (the computed FDI's decisions) declares no compiled feature.
        """
        return KernelRecord(
            "FDIModel",
            "fdi.reports",
            {"n_agents": self.n_agents, "reports": tuple((r.agent, r.detected_at, r.severity) for r in self.reports)},
        )


@dataclass(frozen=True)
class LiveFDI(FDIModel):
    """The decisions of a computed FDI (:mod:`shoal.diagnosis`), as the controller knows them during one run.

    An :class:`FDIModel` without reports whose :meth:`status` is what the estimator has
    decided so far: the engine owns one per run and calls :meth:`inform` after each FDI
    step, so the controller learns of a fault only once the estimator has flagged it
    (causal); nothing is known in advance (:meth:`detection_times` is empty).  The
    decision arrays are the run's state, written in place (the object itself is frozen).
    """

    active: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool), compare=False)
    f_hat: FloatArray = field(default_factory=lambda: np.zeros((0, 3)), compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.active.shape != (self.n_agents,):
            object.__setattr__(self, "active", np.zeros(self.n_agents, dtype=bool))
            object.__setattr__(self, "f_hat", np.zeros((self.n_agents, 3)))

    def inform(self, active: NDArray[np.bool_], f_hat: FloatArray) -> None:
        """The estimator's latest decisions: agents flagged (N,) and their severity estimates (N, 3) in [0, 1)."""
        self.active[:] = np.asarray(active, dtype=bool)
        self.f_hat[:] = np.asarray(f_hat, dtype=float)

    def status(self, t: float) -> tuple[NDArray[np.bool_], FloatArray]:
        """The latest decisions (``t`` is not used: the engine informs this object at FDI steps)."""
        return self.active.copy(), self.f_hat.copy()
