"""What the numpy engine and the vehicle process call on a block: structural protocols, no domain class.

The numpy engine (:mod:`shoal.sim.numpy_stepper`, :mod:`shoal.sim.onboard`,
:mod:`shoal.sim.plant`) and the fleet's vehicle process evaluate every block of the closed
loop through the methods below, vectorised over agents.  A built-in block (the vehicle
model, the uncertainty, the current, the sensors, the navigation filter, the computed FDI,
the network, the leader) implements them; so can a user's object of any class: the engine
asks for the methods, never for a type.  Arrays are ``(N, ...)`` with the agent axis first
unless noted; ``dof`` is the vehicle model's number of degrees of freedom.

The protocols are grouped by the block they describe:

- the plant: :class:`VehicleLike`, :class:`UncertaintyLike`, :class:`PlantLike`;
- the environment: :class:`CurrentLike`, :class:`CurrentProcessLike`;
- on board: :class:`SensorsLike`, :class:`MeasurementLike`, :class:`EstimatorLike`,
  :class:`FdiConfigLike`, :class:`FdiObserverLike`, :class:`FdiStateLike`, :class:`FdiKnowledgeLike`;
- around the fleet: :class:`ReferenceLike`, :class:`LeaderSamplesLike`, :class:`NetworkLike`,
  :class:`NetworkRunLike`; and :class:`FdiReportsLike`, what a controller's ``fdi`` field is.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "CurrentLike",
    "CurrentProcessLike",
    "EstimatorLike",
    "FdiConfigLike",
    "FdiKnowledgeLike",
    "FdiObserverLike",
    "FdiReportsLike",
    "FdiStateLike",
    "FdiSummaryLike",
    "LeaderSamplesLike",
    "MeasurementLike",
    "NetworkLike",
    "NetworkRunLike",
    "PlantLike",
    "ReferenceLike",
    "SensorsLike",
    "UncertaintyLike",
    "VehicleLike",
]


# --------------------------------------------------------------------------- plant


class VehicleLike(Protocol):
    """The vehicle model of a fleet (:class:`shoal.vehicles.model.FleetModel`)."""

    @property
    def n_agents(self) -> int:
        """Number of vehicles N."""
        ...

    @property
    def dof(self) -> int:
        """Degrees of freedom per vehicle."""
        ...

    def mass_times(self, w: FloatArray) -> FloatArray:
        """``M w`` per agent."""
        ...

    def derivatives(
        self,
        eta: FloatArray,
        nu: FloatArray,
        tau: FloatArray,
        disturbance: FloatArray,
        frame: str,
        current: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """``(eta_dot, nu_dot)`` for the delivered thrust ``tau`` and the uncertainty ``disturbance`` acting in ``frame``.

        ``current``: an earth-frame current ``(V_x, V_y)`` (N, 2) at each vehicle; None: still water.
        """
        ...

    def body_acceleration(self, nu: FloatArray, tau: FloatArray) -> FloatArray:
        """The nominal model's body acceleration for the thrust ``tau`` (what the navigation filter predicts with)."""
        ...

    def with_known_current(self, eta: FloatArray, nu: FloatArray, tau: FloatArray, current: FloatArray) -> FloatArray:
        """A still-water command ``tau`` plus the feed-forward of a known earth-frame ``current`` (N, 2)."""
        ...


class UncertaintyLike(Protocol):
    """The true model uncertainty (:mod:`shoal.vehicles.uncertainty`)."""

    @property
    def frame(self) -> str:
        """``"earth_acceleration"`` or ``"body_force"``: where the uncertainty acts."""
        ...

    def value(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        """``Delta f`` (N, dof)."""
        ...

    def bound(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        """``rho >= |Delta f|`` (N, dof)."""
        ...


class PlantLike(Protocol):
    """The true vehicles the engine integrates (:class:`shoal.sim.plant.FleetPlant`, or a user's)."""

    @property
    def fleet(self) -> Any:
        """The vehicle model (``n_agents``, ``dof``: :class:`VehicleLike`)."""
        ...

    def derivatives(self, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(eta_dot, nu_dot)`` for the delivered thrust ``tau`` (N, dof)."""
        ...


# --------------------------------------------------------------------------- environment


class CurrentLike(Protocol):
    """An ocean current field (:class:`shoal.environment.currents.CurrentField`)."""

    def velocity(self, t: ArrayLike, x: ArrayLike, y: ArrayLike, z: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        """Earth-frame current ``(V_x, V_y)`` at times and positions (broadcast)."""
        ...


class CurrentProcessLike(Protocol):
    """A random current sampled on the step grid (:class:`shoal.environment.currents.GaussMarkovParams`)."""

    @property
    def speed_max(self) -> float:
        """The largest speed the process reaches (m/s)."""
        ...

    def sample(self, seed: int, dt: float, n_steps: int) -> CurrentLike:
        """The current of a run: ``n_steps`` steps of ``dt`` from the seeded draws."""
        ...


# --------------------------------------------------------------------------- on board


class MeasurementLike(Protocol):
    """One step's measurements (:class:`shoal.sensing.sensors.Measurement`)."""

    def body_velocity(self, fallback: FloatArray) -> tuple[FloatArray, BoolArray]:
        """The measured body velocity (N, dof), ``fallback`` where it is not measured, and where it is valid (N,)."""
        ...


class SensorsLike(Protocol):
    """The sensors of every vehicle (:class:`shoal.sensing.params.SensorSuite`).

    The state (lock, bias) and the draws are the suite's own objects; the engine keeps and
    passes them back unchanged.
    """

    def draw(self, seed: int, n_steps: int, n_agents: int) -> Any:
        """Every random number the sensors of ``n_agents`` vehicles use over ``n_steps`` step times."""
        ...

    def init(self, n_agents: int) -> Any:
        """The sensors' state at the start of a run."""
        ...

    def sense(self, state: Any, draws: Any, k: int, dt: float, eta: FloatArray, nu: FloatArray) -> tuple[Any, Any]:
        """``(state, measurement)`` at step ``k`` of the true ``(eta, nu)`` (N, dof)."""
        ...

    def velocity_sigma(self) -> FloatArray:
        """The standard deviation of the measured body velocity (dof,)."""
        ...


class EstimatorLike(Protocol):
    """The navigation filter (:class:`shoal.sensing.ekf.EkfParams`): mean (N, 2 dof) and covariance."""

    def init(self, x0: FloatArray, sigma0: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(x, P)`` from the initial state and the initial standard deviations."""
        ...

    def step(
        self, x: FloatArray, P: FloatArray, measurement: Any, dt: float, accel: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, Any]:
        """``(x, P, diagnostics)`` after predicting over ``dt`` (with ``accel``) and updating with ``measurement``."""
        ...


class FdiSummaryLike(Protocol):
    """Per-agent decisions of a computed FDI (:class:`shoal.diagnosis.observer.FdiSummary`)."""

    @property
    def detected_at(self) -> FloatArray:
        """The agent's first alarm (N,), NaN before."""
        ...

    @property
    def isolated(self) -> BoolArray:
        """The actuators that alarmed (N, dof)."""
        ...

    @property
    def isolated_at(self) -> FloatArray:
        """When each actuator alarmed (N, dof), NaN before."""
        ...


class FdiStateLike(Protocol):
    """The state of a computed FDI (:class:`shoal.diagnosis.observer.FdiState`)."""

    @property
    def k_hat(self) -> FloatArray:
        """Estimated effectiveness per actuator (N, dof)."""
        ...

    def summary(self) -> FdiSummaryLike:
        """The agent-level decisions."""
        ...


class FdiKnowledgeLike(Protocol):
    """What a fault-tolerant controller is told during a run (:class:`shoal.faults.fdi.LiveFDI`)."""

    def inform(self, active: BoolArray, f_hat: FloatArray) -> None:
        """The estimator's latest decisions: agents flagged (N,) and their severity estimates (N, dof)."""
        ...


@runtime_checkable
class FdiReportsLike(Protocol):
    """A controller's FDI, the field named ``fdi`` the computed FDI replaces (:class:`shoal.faults.fdi.FDIModel`)."""

    def detection_times(self) -> list[float]:
        """Times at which the reports change."""
        ...

    def status(self, t: float) -> tuple[BoolArray, FloatArray]:
        """(reported faulty (N,), estimated severities (N, dof)) at ``t``."""
        ...


class FdiObserverLike(Protocol):
    """A computed FDI set up for one fleet (:class:`shoal.diagnosis.computed.ComputedFdi`)."""

    def init(self, eta0: FloatArray, nu0: FloatArray, t0: float) -> FdiStateLike:
        """The state at ``t0`` from the first measurement."""
        ...

    def step(self, state: Any, eta: FloatArray, nu: FloatArray, tau_cmd: FloatArray, valid: BoolArray | None) -> tuple[Any, Any]:
        """``(state, output)`` one FDI period later; ``output`` has ``residual`` and ``threshold`` (N, dof)."""
        ...

    def knowledge(self) -> FdiKnowledgeLike:
        """A fresh record of what the controllers know (nothing yet)."""
        ...


class FdiConfigLike(Protocol):
    """The tuning of a computed FDI (:class:`shoal.diagnosis.observer.FdiParams`)."""

    @property
    def dt(self) -> float:
        """Its period (s)."""
        ...

    def observer(
        self,
        fleet: Any,
        uncertainty: Any,
        sigma_nu: FloatArray,
        design_current: float,
        speed_max: float,
        yaw_rate_max: float,
    ) -> FdiObserverLike:
        """The observer of ``fleet`` with its threshold designed for these bounds and the sensor noise ``sigma_nu``."""
        ...


# --------------------------------------------------------------------------- around the fleet


class LeaderSamplesLike(Protocol):
    """The leader at some times: pose, velocity, acceleration (T, dof)."""

    @property
    def p(self) -> FloatArray:
        """Pose (T, dof)."""
        ...

    @property
    def v(self) -> FloatArray:
        """Velocity (T, dof)."""
        ...

    @property
    def a(self) -> FloatArray:
        """Acceleration (T, dof)."""
        ...


class ReferenceLike(Protocol):
    """The virtual leader's trajectory (:class:`shoal.formation.reference.Reference`)."""

    def sample(self, t: ArrayLike) -> Any:
        """The leader at times ``t`` (:class:`LeaderSamplesLike`)."""
        ...


class NetworkRunLike(Protocol):
    """The network's state in one run (:class:`shoal.network.exchange.NetworkContext`)."""

    silenced: frozenset[int]

    def update(self, tau: float, eta: FloatArray, leader_p: FloatArray, *, at_step: bool) -> None:
        """Before a controller evaluation: its time, the poses, whether it is at a step time."""
        ...

    def through(self, controller: Any) -> Any:
        """``controller`` with its communication graphs seen through this network."""
        ...

    def statistics(self) -> dict[str, Any]:
        """The packets' statistics (``Result.metadata``)."""
        ...


class NetworkLike(Protocol):
    """The communication network between the controllers (:class:`shoal.network.params.NetworkParams`)."""

    @property
    def is_ideal(self) -> bool:
        """True when it changes nothing the controllers receive."""
        ...

    def context(self, dt: float, n_agents: int) -> NetworkRunLike:
        """The network's state at the start of a run of step ``dt``."""
        ...
