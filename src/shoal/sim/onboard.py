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
run, never shared).  Every array is vectorised over agents.  It calls each block through
its own methods, typed by the protocols of :mod:`shoal.blocks.protocols` (the current's
``velocity`` / ``sample``, the sensors' ``draw`` / ``init`` / ``sense``, the filter's
``init`` / ``step``, the FDI's ``observer`` and the observer's ``init`` / ``step`` /
``knowledge``), so it imports no domain class and a user's object with these methods runs
in place of a built-in one.  The compiled scalar kernel runs
the same blocks with the same arithmetic and draws (:mod:`shoal.sim.engines.scalar_onboard`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.protocols import (
    CurrentLike,
    CurrentProcessLike,
    EstimatorLike,
    FdiConfigLike,
    FdiKnowledgeLike,
    FdiObserverLike,
    FdiReportsLike,
    FdiStateLike,
    MeasurementLike,
    SensorsLike,
    UncertaintyLike,
    VehicleLike,
)
from shoal.math.dataclass_tree import rewrite_leaves
from shoal.models import fdi as fdi_model
from shoal.models import sensor_tables
from shoal.models import sensors as sensor_model

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Why the scalar engine's batch kernel refuses a problem with any on-board block (the scalar kernel,
#: :mod:`shoal.sim.engines.scalar_onboard`, runs them one run per call, also for a compiled block; the SIMD
#: lanes batch currents, :mod:`shoal.sim.engines.simd_current`, and say why they refuse the rest).
ONBOARD_SCALAR_ONLY = (
    "currents, sensors and the computed FDI have no batch kernel of the scalar engine "
    "(engine='numba' runs them one run per call, engine='numpy' too; the SIMD lanes batch currents)"
)


@dataclass(frozen=True)
class CurrentSpec:
    """The current of a run: a field, or the Gauss-Markov process sampled on the step grid.

    ``depth`` (N,) is each vehicle's depth (m), the ``z`` a field is evaluated at.
    ``known``: the controllers know the current (at the position they believe they are
    at) and add the feed-forward of :meth:`OnboardRun.command`; off by default (the
    thesis' schemes run unchanged on top of an unknown current).
    """

    field: CurrentLike | None = None
    gauss_markov: CurrentProcessLike | None = None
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
    """The sensors, the navigation filter, the seed and the filter's initial standard deviations.

    ``initial_sigma``: six numbers (x, y, psi, u, v, r; the sensors' biases then start known,
    at their calibrated initial values, and walk) or eight (with the compass and gyro biases').

    ``model_input``: the filter predicts with the nominal model driven by the thrust the
    vehicle believes it delivers, ``a = M^-1 (k_hat tau_cmd - C(nu_hat) nu_hat - D(nu_hat) nu_hat)``
    (:func:`~shoal.sensing.ekf.ekf_predict`, ``k_hat`` from :meth:`OnboardRun.effectiveness`);
    without it (the constant-velocity model) a controlled vehicle that loses bottom lock runs
    away from its own estimate: the controller's thrust is invisible to the filter until the
    next fixes, which the gate then rejects.

    ``fdi``: the sensor FDI (:class:`~shoal.sensing.sensor_fdi.SensorFdiParams`, duck-typed by
    its ``config(dt, fix_period_s)`` table), or None (off: the filter uses every measurement).
    """

    suite: SensorsLike
    ekf: EstimatorLike
    seed: int = 0
    initial_sigma: tuple[float, ...] = (1.0, 1.0, 0.02, 0.05, 0.05, 0.01)
    model_input: bool = True
    fdi: Any = None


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

    fdi: FdiConfigLike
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


def with_knowledge(controller: Any, knowledge: FdiKnowledgeLike) -> Any:
    """A copy of ``controller`` whose FDI (a field named ``fdi``, at any depth of its dataclass fields) is ``knowledge``.

    The field is recognised by what it does (:class:`~shoal.blocks.protocols.FdiReportsLike`), not by its class.
    """

    def informed(name: str, value: object) -> object:
        return knowledge if name == "fdi" and isinstance(value, FdiReportsLike) else None

    return rewrite_leaves(controller, informed)


@dataclass
class _Estimator:
    spec: EstimatorSpec
    every: int
    observer: FdiObserverLike
    state: Any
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
        fleet: VehicleLike,
        uncertainty: UncertaintyLike,
        h: float,
        n_steps: int,
        X0: FloatArray,
        t0: float = 0.0,
        controller: Any = None,
    ) -> None:
        self.params = params
        self.fleet = fleet
        self.uncertainty = uncertainty
        self.h = h
        self.t0 = t0
        n, d = fleet.n_agents, fleet.dof
        self.n, self.d = n, d
        eta0, nu0 = X0[:, :d], X0[:, d : 2 * d]
        cur = params.current
        self._series: CurrentLike | None = None
        self._depth = np.zeros(n)
        if cur is not None:
            if cur.depth:
                self._depth = np.broadcast_to(np.asarray(cur.depth, dtype=float), (n,)).copy()
            if cur.gauss_markov is not None:
                self._series = cur.gauss_markov.sample(cur.seed, h, n_steps + 1)
        self._stage_tau: list[FloatArray] = []
        self.eta_hat: FloatArray = eta0.copy()
        self.nu_hat: FloatArray = nu0.copy()
        self.measurement: MeasurementLike | None = None
        sens = params.sensing
        self._draws: Any = None
        self._sensor: Any = None
        self.nav_record: FloatArray | None = None
        self._sfdi: FloatArray | None = None  # the sensor FDI's tests (N, 4, 13) and their (4, 8) configuration
        self._sfdi_config = np.zeros((0, 8))
        if sens is not None and sens.fdi is not None:
            steps = getattr(sens.suite, "fix_period_steps", None)  # the fixes' period (the CUSUM's run length in fixes)
            period = h * steps(h) if steps is not None else h
            self._sfdi_config = np.asarray(sens.fdi.config(h, period), dtype=float)
            self._sfdi = sensor_fdi_state(n)
        if sens is not None:
            self._draws = sens.suite.draw(sens.seed, n_steps + 1, n)
            self._sensor = sens.suite.init(n)
            self._x, self._P = sens.ekf.init(np.concatenate([eta0, nu0], axis=1), np.asarray(sens.initial_sigma))
            self._x[:, 2 * d :] = sensor_biases(self._sensor, n, self._x.shape[1] - 2 * d)
            if self._x.shape[1] == NAV_STATES:
                self.nav_record = np.full((n_steps + 1, n, NAV_COLUMNS), np.nan)
                self._record_navigation(0, np.concatenate([eta0, nu0, self._x[:, 2 * d :]], axis=1), None)
        self.knowledge: FdiKnowledgeLike | None = None
        self._est: _Estimator | None = None
        self._effectiveness: FloatArray = np.ones((n, d))
        self._reports: FdiReportsLike | None = None
        if params.estimator is not None:
            self._est = self._start_estimator(params.estimator, eta0, nu0, t0)
            self.knowledge = self._est.observer.knowledge()
        elif controller is not None:
            self._reports = reports_of(controller)

    def _start_estimator(self, est: EstimatorSpec, eta0: FloatArray, nu0: FloatArray, t0: float) -> _Estimator:
        """The computed FDI at ``t0``: its observer for this fleet (threshold designed once) and its state."""
        sens = self.params.sensing
        sigma_nu = np.zeros(self.d) if sens is None else sens.suite.velocity_sigma()
        observer = est.fdi.observer(self.fleet, self.uncertainty, sigma_nu, est.design_current, est.speed_max, est.yaw_rate_max)
        return _Estimator(
            spec=est,
            every=max(1, round(est.fdi.dt / self.h)),
            observer=observer,
            state=observer.init(eta0, nu0, t0),
            tau_sum=np.zeros((self.n, self.d)),
            max_ratio=np.zeros((self.n, self.d)),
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
        return self.fleet.with_known_current(eta_c, nu_c, tau, self.current(t, eta_c))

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
        d = self.d
        eta, nu = X[:, :d], X[:, d : 2 * d]
        tau = np.zeros((self.n, d))
        if self._stage_tau:
            for w, tk in zip(weights, self._stage_tau, strict=True):
                tau = tau + w * tk
        if self.params.sensing is not None:
            self._navigate(k1, eta, nu, tau)
        if self._est is not None:
            self._diagnose(self._est, eta, nu, tau)

    def _navigate(self, k1: int, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> None:
        """The sensors at step ``k1`` and the navigation filter's step (predicting with the step's mean command ``tau``)."""
        sens = self.params.sensing
        assert sens is not None  # the draws and the state are the suite's own objects (None allowed)
        d = self.d
        truth_bias = sensor_biases(self._sensor, self.n, self._x.shape[1] - 2 * d)  # the biases of this step's measurements
        self._sensor, meas = sens.suite.sense(self._sensor, self._draws, k1, self.h, eta, nu)
        arrived = None  # the compass fixes before reconfiguration (its exclusion trial; a user's suite need not have them)
        if self._sfdi is not None:  # reconfiguration: the isolated sensors' measurements are not used
            arrived = np.asarray(meas.heading_valid, dtype=bool)
            meas = without_excluded(meas, self._sfdi, self._sfdi_config)
        accel = None
        if sens.model_input:
            accel = self.fleet.body_acceleration(self._x[:, d : 2 * d], self.effectiveness(k1 - 1) * tau)
        reported = self.reported(k1 - 1)
        if reported is not None and reported.any() and hasattr(sens.ekf, "fault_accel_scale"):  # more process noise
            step: Any = sens.ekf.step  # EkfParams.step takes ``reported``; a user's filter need not
            self._x, self._P, diag = step(self._x, self._P, meas, self.h, accel, reported)
        else:
            self._x, self._P, diag = sens.ekf.step(self._x, self._P, meas, self.h, accel)
        if self._sfdi is not None:
            used = np.array(diag.accepted, dtype=bool)
            paused = ~np.asarray(meas.velocity_valid, dtype=bool)  # the gyro's test pauses without the DVL
            used[:, 3] &= ~paused
            for i in np.flatnonzero(paused):
                sensor_model.pause_test(self._sfdi[i, 3], self._sfdi_config[3, 0])
            sensor_model.run_sensor_tests(self._sfdi, self._sfdi_config, diag.nis, used, diag.innovation,
                                          self.t0 + k1 * self.h)  # fmt: skip
            assert arrived is not None
            self._compass_trials(meas, arrived, self.t0 + k1 * self.h)
        if self.nav_record is not None:
            self._record_navigation(k1, np.concatenate([eta, nu, truth_bias], axis=1), getattr(diag, "innovation", None))
        self.eta_hat, self.nu_hat = self._x[:, :d].copy(), self._x[:, d : 2 * d].copy()
        self.measurement = meas

    def _compass_trials(self, meas: Any, arrived: BoolArray, t: float) -> None:
        """The compass' exclusion trial of every agent on trial after its filter step (shoal.models.sensors.trial_step;
        the compass innovation against the filter's heading and bias, and its variance)."""
        assert self._sfdi is not None and self.params.sensing is not None
        d = self.d
        r = float(getattr(self.params.sensing.ekf, "heading_sigma", 0.0))
        for i in range(self.n):
            if sensor_model.in_trial(self._sfdi[i, sensor_model.T_HEADING]):
                x, P = self._x[i], self._P[i]
                y = sensor_model.wrap(float(meas.heading[i]) - (x[d - 1] + x[2 * d]))
                var = r * r + P[d - 1, d - 1] + 2.0 * P[d - 1, 2 * d] + P[2 * d, 2 * d]
                sensor_model.trial_step(self._sfdi[i], self._sfdi_config, y, var, bool(arrived[i]), t, self.h)

    def _record_navigation(self, k: int, truth: FloatArray, innovation: FloatArray | None) -> None:
        """Row ``k`` of :attr:`nav_record`: the estimate, its standard deviations, the NEES against ``truth`` and the
        innovations (:data:`NAV_COLUMNS` per agent; :func:`navigation_nees`)."""
        assert self.nav_record is not None
        row = self.nav_record[k]
        row[:, NAV_MEAN] = self._x
        row[:, NAV_STD] = np.sqrt(np.diagonal(self._P, axis1=1, axis2=2))
        row[:, NAV_NEES] = navigation_nees(self._x - truth, self._P)
        if innovation is not None:
            row[:, NAV_INNOVATION] = innovation

    def _diagnose(self, est: _Estimator, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> None:
        """Add the step's command to the FDI period's; at the period's end, the FDI's step and the controllers' knowledge."""
        est.tau_sum = est.tau_sum + tau
        est.steps += 1
        if est.steps % est.every:
            return
        tau_cmd = est.tau_sum / est.every
        est.tau_sum = np.zeros((self.n, self.d))
        valid: BoolArray | None = None
        if self.params.sensing is not None and self.measurement is not None:
            nu_meas, valid = self.measurement.body_velocity(self.nu_hat)
            eta_k = self.eta_hat
        else:
            nu_meas, eta_k = nu, eta
        est.state, out = est.observer.step(est.state, eta_k, nu_meas, tau_cmd, valid)
        est.max_ratio = np.maximum(est.max_ratio, np.abs(out.residual) / out.threshold)
        state: FdiStateLike = est.state
        summary = state.summary()
        active = ~np.isnan(summary.detected_at)
        f_hat = np.where(summary.isolated, np.clip(1.0 - state.k_hat, 0.0, est.spec.max_severity), 0.0)
        assert self.knowledge is not None
        self.knowledge.inform(active, f_hat)

    def reported(self, k: int) -> BoolArray | None:
        """Which agents the FDI that informs the controllers has reported faulty at step ``k`` (None without one)."""
        reports: Any = self.knowledge if self._est is not None else self._reports
        if reports is None:
            return None
        active, _ = reports.status(self.t0 + k * self.h)
        return np.asarray(active, dtype=bool)

    def effectiveness(self, k: int) -> FloatArray:
        """The actuators' effectiveness (N, dof) the vehicles believe in at step ``k``, for the filter's prediction.

        What the fault-tolerant compensation believes: once an agent is reported faulty by the
        FDI that informs the controllers (the computed FDI, or the thesis' FDI model),
        ``varsigma = 1 - max_j f_hat_j`` on every actuator of that agent (the only number the
        compensation acts on); 1 before a report and without an FDI (the commanded thrust).
        The computed FDI's per-actuator estimates are not used one by one: an actuator it has
        not (yet) isolated, or whose estimate the excitation has not settled, would be taken at
        full effectiveness, and a filter predicting so diverged in 3 of 20 sensor seeds of
        thesis/4.3.2 (none with ``varsigma``).
        """
        reports: Any = self.knowledge if self._est is not None else self._reports  # LiveFDI: an FdiReportsLike too
        if reports is None:
            return self._effectiveness
        active, f_hat = reports.status(self.t0 + k * self.h)
        vs = np.where(active, 1.0 - np.asarray(f_hat).max(axis=1), 1.0)
        return np.broadcast_to(vs[:, None], (self.n, self.d))

    # ------------------------------------------------------------------ summary
    def metadata(self) -> dict[str, object]:
        """What the run reports in ``Result.metadata``: the estimator's decisions, as plain lists."""
        out: dict[str, object] = {}
        if self.params.current is not None:
            out["current"] = "on"
        if self.params.sensing is not None:
            out["sensing"] = "on"
        if self._sfdi is not None:
            out.update(sensor_fdi_metadata(self._sfdi))
        est = self._est
        if est is not None:
            out.update(estimator_metadata(est.state, est.steps * self.h, est.spec.fdi.dt, est.max_ratio))
        return out


#: The navigation record of a run, per step and agent: the estimate (8), its standard deviations (8), the NEES and the
#: innovations of the fix (x, y), heading, DVL (u, v) and gyro (6); both engines write this layout.
NAV_STATES = 8
NAV_MEAN, NAV_STD, NAV_NEES, NAV_INNOVATION = slice(0, 8), slice(8, 16), 16, slice(17, 23)
NAV_COLUMNS = 23


def navigation_nees(e: FloatArray, P: FloatArray) -> FloatArray:
    """``e^T P^-1 e`` (N,) over the states of positive variance of each agent (e: (N, 8), the heading error wrapped)."""
    e = np.array(e, dtype=float)
    e[:, 2] = (e[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
    out = np.empty(e.shape[0])
    for i in range(e.shape[0]):
        keep = np.diagonal(P[i]) > 0.0
        ek = e[i, keep]
        out[i] = float(ek @ np.linalg.solve(P[i][np.ix_(keep, keep)], ek))
    return out


def navigation_rows(record: FloatArray, t: FloatArray, t0: float, h: float) -> dict[str, FloatArray]:
    """The navigation record (n_steps + 1, N, 23) at the times ``t`` of a Result, as ``Result.navigation``'s arrays."""
    k = np.clip(np.rint((np.asarray(t) - t0) / h).astype(np.int64), 0, record.shape[0] - 1)
    rows = record[k]
    return {"mean": rows[..., NAV_MEAN], "std": rows[..., NAV_STD], "nees": rows[..., NAV_NEES],
            "innovation": rows[..., NAV_INNOVATION]}  # fmt: skip


def reports_of(controller: Any) -> FdiReportsLike | None:
    """The FDI (a field named ``fdi``, at any depth of ``controller``'s dataclass fields) that informs a controller, or None."""
    found: list[FdiReportsLike] = []

    def look(name: str, value: object) -> object:
        if name == "fdi" and isinstance(value, FdiReportsLike) and not found:
            found.append(value)
        return None

    rewrite_leaves(controller, look)
    return found[0] if found else None


def sensor_biases(sensor_state: Any, n: int, n_bias: int) -> FloatArray:
    """The sensors' calibrated initial biases (n, n_bias) the filter starts from: compass, gyro (zeros where unknown)."""
    out = np.zeros((n, n_bias))
    for j, name in enumerate(("heading_bias", "rate_bias")[:n_bias]):
        value = getattr(sensor_state, name, None)
        if value is not None:
            out[:, j] = np.asarray(value, dtype=float)
    return out


def estimator_metadata(state: FdiStateLike, seconds: float, fdi_dt: float, max_ratio: FloatArray) -> dict[str, object]:
    """The computed FDI's entries of ``Result.metadata`` (both engines: :func:`shoal.models.fdi.estimator_metadata`).

    ``state``: the FDI's final state (when each actuator alarmed, its effectiveness estimates);
    ``seconds``: the time it ran (for the false-alarm rate); ``fdi_dt``: its period;
    ``max_ratio``: the largest residual-to-threshold ratio per actuator.
    """
    return fdi_model.estimator_metadata(state.summary().isolated_at, state.k_hat, seconds, fdi_dt, max_ratio)


def without_excluded(meas: Any, tests: FloatArray, config: FloatArray) -> Any:
    """``meas`` without the measurements of the sensors the sensor FDI has isolated (where ``config`` excludes them)."""
    on = ~np.isnan(tests[:, :, sensor_model.D_AT]) | ~np.isnan(tests[:, :, sensor_model.D_TRIAL])  # isolated, or on trial
    ex = on & (config[None, :, 2] != 0.0)
    if not ex.any():
        return meas
    return dataclasses.replace(
        meas, position_valid=meas.position_valid & ~ex[:, 0], heading_valid=meas.heading_valid & ~ex[:, 1],
        velocity_valid=meas.velocity_valid & ~ex[:, 2], yaw_rate_valid=meas.yaw_rate_valid & ~ex[:, 3],
    )  # fmt: skip


sensor_fdi_state = sensor_tables.sensor_fdi_state
sensor_fdi_metadata = sensor_tables.sensor_fdi_metadata
