"""What happens on board and around a vehicle during a run: the current, the sensors and navigation, the computed FDI.

:class:`OnboardParams` (frozen, part of a :class:`~shoal.sim.problem.FleetProblem`) holds
three optional blocks, each off unless the scenario turns it on:

* ``current`` -- an ocean current entering the plant through the relative velocity
  (:meth:`~shoal.sim.plant.FleetPlant.derivatives_in_current`; Fossen 2011, ch. 10),
  unknown to the controllers unless ``known`` (then :meth:`OnboardRun.command` adds its
  feed-forward);
* ``sensing`` -- the seeded sensors of :mod:`shoal.sensing` and the EKF: the controller
  computes its command from the navigation estimate, held over each step (sampled-data
  control), instead of the true state;
* ``estimator`` -- the computed FDI of :mod:`shoal.diagnosis` run every ``m`` steps on the
  measured body velocity and the commanded thrust; its decisions reach a fault-tolerant
  controller through a :class:`~shoal.faults.fdi.LiveFDI` (causal: the controller knows a
  fault only once the estimator has flagged it).

:class:`OnboardRun` is the per-run state the numpy engine drives (explicit, owned by one
run, never shared).  Every array is vectorised over agents.  The compiled scalar kernel runs
the same blocks with the same arithmetic and draws (:mod:`shoal.sim.engines.scalar_onboard`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.diagnosis.observer import FdiParams, FdiState, fdi_init, fdi_step, summarize
from shoal.diagnosis.thresholds import (
    current_bound_body,
    discretisation_bound,
    hessian_bound,
    jacobian_bound,
    noise_sigma,
    uncertainty_bound_body,
)
from shoal.environment.currents import CurrentField, GaussMarkovParams, sample_gauss_markov
from shoal.faults.fdi import FDIModel, LiveFDI
from shoal.math.components import split, stack
from shoal.math.dataclass_tree import rewrite_leaves
from shoal.models import current as current_model
from shoal.models import fossen3
from shoal.models.fossen3 import DOF
from shoal.sensing.ekf import EkfParams, ekf_init, ekf_step
from shoal.sensing.params import SensorSuite
from shoal.sensing.sensors import Measurement, SensorDraws, SensorState, draw_sensor_noise, sense, sensor_init
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import UncertaintyModel

FloatArray = NDArray[np.float64]

#: Why the SIMD kernel and the batch kernel refuse a problem with any on-board block (the scalar kernel,
#: :mod:`shoal.sim.engines.scalar_onboard`, runs them, also for a compiled block).
ONBOARD_SCALAR_ONLY = (
    "currents, sensors and the computed FDI have no SIMD or batch kernel "
    "(engine='numba', the scalar kernel, and engine='numpy' run them)"
)
#: The former name of :data:`ONBOARD_SCALAR_ONLY` (kept for its importers).
ONBOARD_NUMPY_ONLY = ONBOARD_SCALAR_ONLY


@dataclass(frozen=True)
class CurrentSpec:
    """The current of a run: a field, or the Gauss-Markov process sampled on the step grid.

    ``depth`` (N,) is each vehicle's depth (m), the ``z`` a field is evaluated at.
    ``known``: the controllers know the current (at the position they believe they are
    at) and add the feed-forward of :meth:`OnboardRun.command`; off by default (the
    thesis' schemes run unchanged on top of an unknown current).
    """

    field: CurrentField | None = None
    gauss_markov: GaussMarkovParams | None = None
    seed: int = 0
    depth: tuple[float, ...] = ()
    known: bool = False

    @property
    def max_speed(self) -> float | None:
        """The largest speed, where the model says (Gauss-Markov: ``speed_max``; constant: ``speed``)."""
        if self.gauss_markov is not None:
            return float(self.gauss_markov.speed_max)
        speed = getattr(self.field, "speed", None)
        return None if speed is None else float(speed)


@dataclass(frozen=True)
class SensingSpec:
    """The sensors, the navigation filter, the seed and the filter's initial standard deviations (6,).

    ``model_input``: the filter predicts with the nominal model driven by the commanded
    thrust, ``a = M^-1 (tau_cmd - C(nu_hat) nu_hat - D(nu_hat) nu_hat)``
    (:func:`~shoal.sensing.ekf.ekf_predict`); without it (the constant-velocity model) a
    controlled vehicle that loses bottom lock runs away from its own estimate: the
    controller's thrust is invisible to the filter until the next fixes, which the gate
    then rejects.
    """

    suite: SensorSuite
    ekf: EkfParams
    seed: int = 0
    initial_sigma: tuple[float, ...] = (1.0, 1.0, 0.02, 0.05, 0.05, 0.01)
    model_input: bool = True


@dataclass(frozen=True)
class EstimatorSpec:
    """The computed FDI: its tuning (``fdi.dt`` a multiple of the step) and the design bounds of its threshold.

    Parameters
    ----------
    fdi
        The residual generator and decision logic.
    design_current
        Current speed (m/s) the threshold is designed for (0: still water).
    speed_max, yaw_rate_max
        Bounds on ``|u|, |v|`` (m/s) and ``|r|`` (rad/s) used by the current and noise terms.
    max_severity
        Largest severity estimate passed to the controller (the compensation divides by
        ``1 - f_hat``).
    """

    fdi: FdiParams
    design_current: float = 0.0
    speed_max: float = 2.0
    yaw_rate_max: float = 0.5
    max_severity: float = 0.8


@dataclass(frozen=True)
class OnboardParams:
    """The on-board blocks of a run; ``None`` = off."""

    current: CurrentSpec | None = None
    sensing: SensingSpec | None = None
    estimator: EstimatorSpec | None = None

    @property
    def active(self) -> bool:
        """True when any block is on."""
        return self.current is not None or self.sensing is not None or self.estimator is not None


def with_knowledge(controller: Any, knowledge: LiveFDI) -> Any:
    """A copy of ``controller`` whose FDI (a field named ``fdi``, at any depth of its dataclass fields) is ``knowledge``."""
    return rewrite_leaves(controller, lambda name, value: knowledge if name == "fdi" and isinstance(value, FDIModel) else None)


@dataclass
class _Estimator:
    spec: EstimatorSpec
    every: int
    state: FdiState
    noise_threshold: FloatArray
    current_bound: FloatArray
    jacobian: FloatArray
    hessian: FloatArray
    tau_sum: FloatArray
    steps: int = 0
    max_ratio: FloatArray = field(default_factory=lambda: np.zeros(0))


class OnboardRun:
    """The on-board state of one fixed-step run (step ``h``, ``n_steps`` steps), driven by the numpy engine.

    Call order per step ``k``: the stages ask :meth:`current` and :meth:`view` (the
    controller's state) and report their commands to :meth:`stage_command`; after the
    step, :meth:`after_step` senses the state at ``t_{k+1}``, updates the filter and, every
    ``m`` steps, the FDI and the controller's knowledge.
    """

    def __init__(
        self,
        params: OnboardParams,
        fleet: FleetModel,
        uncertainty: UncertaintyModel,
        h: float,
        n_steps: int,
        X0: FloatArray,
        t0: float = 0.0,
    ) -> None:
        self.params = params
        self.fleet = fleet
        self.uncertainty = uncertainty
        self.h = h
        self.t0 = t0
        n = fleet.n_agents
        self.n = n
        eta0, nu0 = X0[:, :DOF], X0[:, DOF : 2 * DOF]
        cur = params.current
        self._series = None
        self._depth = np.zeros(n)
        if cur is not None:
            if cur.depth:
                self._depth = np.broadcast_to(np.asarray(cur.depth, dtype=float), (n,)).copy()
            if cur.gauss_markov is not None:
                self._series = sample_gauss_markov(cur.gauss_markov, cur.seed, h, n_steps + 1)
        self._stage_tau: list[FloatArray] = []
        self.eta_hat: FloatArray = eta0.copy()
        self.nu_hat: FloatArray = nu0.copy()
        self.measurement: Measurement | None = None
        sens = params.sensing
        self._draws: SensorDraws | None = None
        self._sensor: SensorState | None = None
        if sens is not None:
            self._draws = draw_sensor_noise(sens.seed, n_steps + 1, n)
            self._sensor = sensor_init(sens.suite, n)
            self._x, self._P = ekf_init(np.concatenate([eta0, nu0], axis=1), np.asarray(sens.initial_sigma))
        self.knowledge = LiveFDI(n)
        self._est: _Estimator | None = None
        est = params.estimator
        if est is not None:
            f = est.fdi
            every = max(1, round(f.dt / h))
            sigma_nu = np.zeros(DOF)
            if sens is not None:
                sigma_nu = np.array([sens.suite.dvl.sigma_mps, sens.suite.dvl.sigma_mps, sens.suite.heading.rate_sigma_rad_s])
            noise = f.n_sigma * noise_sigma(f, fleet, sigma_nu, est.speed_max, est.yaw_rate_max)
            self._est = _Estimator(
                spec=est,
                every=every,
                state=fdi_init(fleet, nu0, self._rho_bound(eta0, nu0), t0),
                noise_threshold=noise,
                current_bound=current_bound_body(fleet, est.design_current, est.speed_max, est.yaw_rate_max),
                jacobian=jacobian_bound(fleet, est.speed_max, est.yaw_rate_max),
                hessian=hessian_bound(fleet),
                tau_sum=np.zeros((n, DOF)),
                max_ratio=np.zeros((n, DOF)),
            )

    # ------------------------------------------------------------------ plant side
    @property
    def has_current(self) -> bool:
        """True when a current acts on the plant."""
        return self.params.current is not None

    def current(self, t: float, eta: FloatArray) -> FloatArray:
        """Earth-frame current ``(V_x, V_y)`` (N, 2) at each vehicle at time ``t``."""
        cur = self.params.current
        assert cur is not None
        src = self._series if self._series is not None else cur.field
        assert src is not None
        vx, vy = src.velocity(np.full(self.n, t - self.t0), eta[:, 0], eta[:, 1], self._depth)
        return np.stack([vx, vy], axis=-1)

    # ------------------------------------------------------------------ controller side
    def command(self, t: float, eta_c: FloatArray, nu_c: FloatArray, tau: FloatArray) -> FloatArray:
        """The thrust a controller commands: ``tau``, plus the known current's feed-forward when ``current.known``.

        The controllers invert the still-water model ``M nu_dot + C(nu) nu + D(nu) nu``;
        the plant runs on ``nu_r = nu - nu_c`` with ``d(nu_c)/dt = -S(r) nu_c``
        (:meth:`~shoal.sim.plant.FleetPlant.derivatives_in_current`).  The feed-forward
        ``C(nu_r) nu_r + D(nu_r) nu_r - C(nu) nu - D(nu) nu - M [r nu_c,v, -r nu_c,u, 0]``,
        evaluated on the controller's view of the state ``(eta_c, nu_c)``, makes the
        nominal closed loop the still-water one (exactly so without sensors).
        """
        cur = self.params.current
        if cur is None or not cur.known:
            return tau
        vc = self.current(t, eta_c)
        psi = eta_c[:, 2]
        cu, cv = current_model.body_current(np.cos(psi), np.sin(psi), vc[:, 0], vc[:, 1])
        cmd = current_model.known_current_command(self.fleet.params, cu, cv, *split(nu_c), *split(tau))
        return stack(*cmd)

    def view(self, eta: FloatArray, nu: FloatArray) -> tuple[FloatArray, FloatArray]:
        """What the controller computes from: the held estimate (sensors on) or the true state."""
        if self.params.sensing is None:
            return eta, nu
        return self.eta_hat, self.nu_hat

    def start_step(self) -> None:
        """Forget the previous step's stage commands."""
        self._stage_tau = []

    def stage_command(self, tau: FloatArray) -> None:
        """The command of one stage evaluation (in stage order)."""
        if self._est is not None or self.params.sensing is not None:
            self._stage_tau.append(tau)

    # ------------------------------------------------------------------ after a step
    def after_step(self, k1: int, X: FloatArray, weights: tuple[float, ...]) -> None:
        """Sense the state at step ``k1``, update the filter and, when due, the FDI and the knowledge."""
        eta, nu = X[:, :DOF], X[:, DOF : 2 * DOF]
        sens = self.params.sensing
        tau = np.zeros((self.n, DOF))
        if self._stage_tau:
            for w, tk in zip(weights, self._stage_tau, strict=True):
                tau = tau + w * tk
        if sens is not None:
            assert self._draws is not None and self._sensor is not None
            self._sensor, meas = sense(
                sens.suite, self._sensor, eta, nu, k1, self.h, self._draws.normal[k1], self._draws.uniform[k1]
            )
            accel = None
            if sens.model_input:
                accel = stack(*fossen3.body_acceleration(self.fleet.params, *split(self._x[:, DOF : 2 * DOF]), *split(tau)))
            self._x, self._P, _ = ekf_step(sens.ekf, self._x, self._P, meas, self.h, accel)
            self.eta_hat, self.nu_hat = self._x[:, :DOF].copy(), self._x[:, DOF : 2 * DOF].copy()
            self.measurement = meas
        est = self._est
        if est is None:
            return
        est.tau_sum = est.tau_sum + tau
        est.steps += 1
        if est.steps % est.every:
            return
        tau_cmd = est.tau_sum / est.every
        est.tau_sum = np.zeros((self.n, DOF))
        if sens is not None and self.measurement is not None:
            m = self.measurement
            nu_meas = np.empty((self.n, DOF))
            nu_meas[:, 0:2] = np.where(m.velocity_valid[:, None], m.velocity, self.nu_hat[:, 0:2])
            nu_meas[:, 2] = m.yaw_rate
            valid = m.velocity_valid
            eta_k = self.eta_hat
        else:
            nu_meas, valid, eta_k = nu, None, eta
        f = est.spec.fdi
        bound = (
            self._rho_bound(eta_k, nu_meas)
            + est.current_bound
            + discretisation_bound(f, self.fleet, est.jacobian, est.hessian, nu_meas, tau_cmd)
        )
        est.state, out = fdi_step(f, self.fleet, est.state, nu_meas, tau_cmd, bound, est.noise_threshold, valid)
        est.max_ratio = np.maximum(est.max_ratio, np.abs(out.residual) / out.threshold)
        summary = summarize(est.state)
        active = ~np.isnan(summary.detected_at)
        f_hat = np.where(summary.isolated, np.clip(1.0 - est.state.k_hat, 0.0, est.spec.max_severity), 0.0)
        self.knowledge.inform(active, f_hat)

    def _rho_bound(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        return uncertainty_bound_body(self.fleet, self.uncertainty.bound(eta, nu), self.uncertainty.frame)

    # ------------------------------------------------------------------ summary
    def metadata(self) -> dict[str, object]:
        """What the run reports in ``Result.metadata``: the estimator's decisions, as plain lists."""
        out: dict[str, object] = {}
        if self.params.current is not None:
            out["current"] = "on"
        if self.params.sensing is not None:
            out["sensing"] = "on"
        est = self._est
        if est is not None:
            out.update(estimator_metadata(est.state, est.steps * self.h, est.spec.fdi.dt, est.max_ratio))
        return out


def estimator_metadata(state: FdiState, seconds: float, fdi_dt: float, max_ratio: FloatArray) -> dict[str, object]:
    """The computed FDI's entries of ``Result.metadata`` (both engines): its decisions, as plain lists.

    ``state``: the FDI's final state; ``seconds``: the time it ran (for the false-alarm rate);
    ``fdi_dt``: its period; ``max_ratio``: the largest residual-to-threshold ratio per actuator.
    """
    s = summarize(state)
    out: dict[str, object] = {"fdi_source": "estimator"}
    detected = np.asarray(s.detected_at, dtype=float)
    if np.any(np.isfinite(detected)):
        # the recovery time counts from the estimator's own flags (per agent), not the FDI model's t_c
        out["t_detect"] = float(np.nanmin(detected))
        out["t_detect_agents"] = _plain(detected)
    out["fdi_detected_at"] = _plain(s.detected_at)
    out["fdi_isolated_at"] = _plain(s.isolated_at)
    out["fdi_severity"] = _plain(np.clip(1.0 - state.k_hat, -1.0, 2.0))
    out["fdi_hours"] = float(seconds / 3600.0)
    out["fdi_dt"] = float(fdi_dt)
    out["fdi_max_ratio"] = _plain(max_ratio)
    return out


def _plain(a: FloatArray) -> list[Any]:
    """A float array as nested lists of Python floats (NaN kept)."""
    out: list[Any] = np.asarray(a, dtype=float).tolist()
    return out
