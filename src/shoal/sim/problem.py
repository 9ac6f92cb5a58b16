"""The definition of one closed-loop run: :class:`FleetProblem` and the :class:`Actuator` protocol.

Every engine takes a :class:`FleetProblem`; this module imports no engine.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import Controller
from shoal.blocks.protocols import NetworkLike, ReferenceLike
from shoal.errors import SimulationError
from shoal.sim.integrators import Integrator
from shoal.sim.onboard import OnboardParams
from shoal.sim.plant import FleetPlant

FloatArray = NDArray[np.float64]

__all__ = ["ENGINES", "Actuator", "FleetProblem", "check_lock_onsets"]

#: the engines a problem can ask for (:func:`shoal.sim.simulate`, :func:`shoal.sim.init`)
ENGINES = ("auto", "numpy", "numba", "simd")


class Actuator(Protocol):
    """A plant-side actuator stage (e.g. :class:`shoal.faults.FaultyActuators`)."""

    def __call__(self, t: float, tau: FloatArray, eta: FloatArray) -> FloatArray:
        """Delivered body thrust for the commanded body thrust ``tau``."""
        ...

    def event_times(self) -> list[float]:
        """Times at which the stage switches (fault onsets)."""
        ...

    def at_event(self, t: float, tau_cmd: FloatArray) -> Actuator:
        """The stage after the switch at ``t`` (e.g. capturing a locked value)."""
        ...


@dataclass(frozen=True)
class FleetProblem:
    """Everything that defines one closed-loop run, validated once.

    Parameters
    ----------
    plant
        True vehicles and uncertainty.
    controller
        The fleet controller (scheme).
    reference
        Virtual-leader trajectory (:class:`shoal.formation.reference.Reference`, or any
        :class:`~shoal.blocks.protocols.ReferenceLike`).
    eta0, nu0
        Initial earth pose and body velocity, (N, 3).
    t_final
        End time (s).
    sigma
        Formation offsets (N, 3), for error reporting.
    t0
        Start time (s).
    actuator
        Plant-side actuator stage (faults); ``None`` means healthy actuators.
    network
        The communication network between the controllers (:mod:`shoal.network`: a
        :class:`~shoal.blocks.protocols.NetworkLike`);
        ``None`` or an ideal one means every agent sees its neighbours' current values.
    onboard
        Current, sensors and navigation, computed FDI (:mod:`shoal.sim.onboard`); ``None``:
        still water, the controller reads the true state, the FDI is the model.
    integrator
        The time grid of the run (``rk4(dt)``, ``heun``, ``euler`` or :class:`~shoal.sim.Adaptive`);
        ``None``: ``rk4(0.01)``.  :func:`shoal.sim.simulate` takes it unless given another.
    engine
        The engine the scenario asks for (``"auto"``, ``"numpy"``, ``"numba"``, ``"simd"``).
    divergence_threshold
        A state component with ``|x| >=`` this (or NaN) stops the run as diverged.
    """

    plant: FleetPlant
    controller: Controller
    reference: ReferenceLike
    eta0: FloatArray
    nu0: FloatArray
    t_final: float
    sigma: FloatArray
    t0: float = 0.0
    metadata: dict[str, object] = field(default_factory=dict)
    actuator: Actuator | None = None
    network: NetworkLike | None = None
    onboard: OnboardParams | None = None
    integrator: Integrator | None = None
    engine: str = "auto"
    divergence_threshold: float = 1e6

    @property
    def has_onboard(self) -> bool:
        """True when a current, the sensors or the computed FDI are on (shoal.sim.onboard; compiled: engines.scalar_onboard)."""
        return self.onboard is not None and self.onboard.active

    @property
    def has_network(self) -> bool:
        """True when a network changes what the controllers receive (not ideal)."""
        return self.network is not None and not self.network.is_ideal

    def __post_init__(self) -> None:
        n, dof = self.plant.fleet.n_agents, self.plant.fleet.dof
        for name in ("eta0", "nu0", "sigma"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n, dof):
                raise SimulationError(f"{name} must have shape ({n}, {dof}) for {n} agents, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(arr))[0][0]) + 1
                raise SimulationError(f"{name} of agent {bad} is not a finite number; give finite initial values")
            object.__setattr__(self, name, arr)
        if not (np.isfinite(self.t_final) and self.t_final > self.t0):
            raise SimulationError(f"t_final must be a finite time after t0={self.t0}, got {self.t_final}")
        if self.engine not in ENGINES:
            raise SimulationError(f"engine must be one of {', '.join(map(repr, ENGINES))}, got {self.engine!r}")
        if not self.divergence_threshold > 0:
            raise SimulationError(f"divergence_threshold must be positive, got {self.divergence_threshold}")

    def event_times(self) -> list[float]:
        """Switching times inside (t0, t_final): fault onsets and FDI detections."""
        times: set[float] = set()
        if self.actuator is not None:
            times.update(self.actuator.event_times())
        ctrl_events = getattr(self.controller, "event_times", None)
        if callable(ctrl_events):
            times.update(ctrl_events())
        return sorted(t for t in times if self.t0 < t < self.t_final)


def check_lock_onsets(problem: FleetProblem, h: float) -> None:
    """A lock-in-place fault must start on the step grid, where its held value is captured."""
    for f in getattr(problem.actuator, "faults", ()):
        if getattr(f, "kind", "") == "lock":
            k_f = round((f.onset - problem.t0) / h)
            if abs(problem.t0 + k_f * h - f.onset) > 1e-9 * max(1.0, abs(f.onset)):
                raise SimulationError(
                    f"the lock-in-place fault of agent {f.agent} starts at t = {f.onset:g} s, between two steps of "
                    f"dt = {h:g} s; choose a dt that divides the onset time so the locked value can be captured"
                )
