"""A 6-DOF vehicle's navigation: its sensors, faults, filter and sensor FDI, stepped with the vehicle.

:class:`Navigation6` is what :func:`shoal.vehicles.remus_autopilot.follow` takes as
``navigation=``: at every step it measures the true pose and velocity with the vehicle's
sensors (:mod:`shoal.sensing.sensors6`), applies the sensor faults
(:mod:`shoal.sensing.faults6`), predicts and updates the filter (:mod:`shoal.sensing.ekf6`),
runs the sensor FDI (:mod:`shoal.sensing.sensor_fdi6`, optional) and hands the estimate to the
guidance and autopilots in place of the truth.  Step ``k``: the filter predicts from ``k - 1``
to ``k`` (at ``k = 0`` it starts from the truth plus a keyed draw of its initial standard
deviations: a GPS fix at the surface), then takes the measurements of step ``k``.

Two paths give the same step: numpy (the modules above; the reference) and a compiled
:class:`FilterKernel` that :meth:`Navigation6.start` is given a factory for
(:class:`shoal.sim.engines.remus_navigation.CompiledFilter6`, what the compiled path-following
engine passes): the whole step in one call, agreeing with numpy to rounding.

:meth:`Navigation6.finish` returns a :class:`Navigation6Record`: the estimate, its standard
deviations, the truth of the same 16 states, the NEES per step, the innovations, and the
FDI's alarms.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError, SimulationError
from shoal.models import fossen6 as f6
from shoal.models.navigation import wrap
from shoal.sensing import ekf6, sensors6
from shoal.sensing.faults6 import FAULT_SLOTS, apply_faults6, fault_table6
from shoal.sensing.sensor_fdi import SensorFdiParams
from shoal.sensing.sensor_fdi6 import Fdi6State, fdi6_init, fdi6_step

FloatArray = NDArray[np.float64]


class FilterKernel(Protocol):
    """A compiled step of the filter (:class:`shoal.sim.engines.remus_navigation.CompiledFilter6`): what
    :meth:`Navigation6.start` is given, through its factory, in place of the numpy filter.  After a :meth:`step`,
    per sensor of :data:`~shoal.sensing.ekf6.SENSORS6`: ``arrived``, ``inno`` (6, 3), ``nis`` (6), ``used``."""

    inno: FloatArray
    nis: FloatArray
    used: NDArray[np.bool_]
    arrived: NDArray[np.bool_]

    def step(self, x: FloatArray, P: FloatArray, q: FloatArray, dt: float, predict: bool, m: FloatArray,
             act_prev: tuple[float, ...] | None, excluded: NDArray[np.bool_]) -> int:  # fmt: skip
        """Predict (with ``predict``) and update ``x``, ``P`` in place; 0, or 1 for a singular innovation covariance."""
        ...

    def nees_std(self, x: FloatArray, P: FloatArray, truth: FloatArray) -> tuple[float, FloatArray]:
        """The NEES of ``x`` against ``truth`` (NaN for a singular ``P``) and the standard deviations."""
        ...

    m: FloatArray
    truth: FloatArray
    std: FloatArray
    fired: NDArray[np.bool_]

    def navigate(self, k: int, dt: float, eta: tuple[float, ...], nu: tuple[float, ...], act_prev: tuple[float, ...] | None,
                 sensors: FloatArray, suite: FloatArray, n: FloatArray, u: FloatArray, faults: FloatArray,
                 slots: FloatArray, agent: int, x: FloatArray, P: FloatArray, q: FloatArray,
                 excluded: NDArray[np.bool_], fdi: tuple[FloatArray, ...] | None) -> tuple[int, float, int]:  # fmt: skip
        """A whole step of the navigation: the sensors, their faults, the filter, the sensor FDI's tests, the
        record's NEES; ``(status, nees, how many tests fired)`` (status 0: done; else the filter diverged), the
        step's ``m``, ``truth``, ``std``, ``fired`` (and ``inno``, ``nis``: NaN where a sensor did not arrive)."""
        ...


#: What builds a :class:`FilterKernel` for a vehicle: from the filter's numbers
#: (:func:`~shoal.sensing.ekf6.filter_numbers`), the measurement layout (:data:`~shoal.sensing.ekf6.FILTER_LAYOUT`)
#: and the model of its prediction.
FilterKernelFactory = Callable[[FloatArray, NDArray[np.int64], "f6.Remus6 | None"], FilterKernel]


@dataclass
class Nav6Run:
    """The navigation of one run (mutable, owned by that run)."""

    dt: float
    draws: sensors6.Draws6
    sensor_state: sensors6.SensorState6
    faults: FloatArray
    x: FloatArray
    P: FloatArray
    q: FloatArray
    fdi: Fdi6State | None
    model: f6.Remus6 | None
    params: ekf6.Ekf6Params
    gates: tuple[float, float]
    act: tuple[float, ...] | None = None
    excluded: set[str] = field(default_factory=set)
    #: the last steps' (k, measurement, actuators of k - 1, posterior x, P), for the re-run after an exclusion
    history: deque[tuple[int, FloatArray, tuple[float, ...] | None, FloatArray, FloatArray]] = field(default_factory=deque)
    rows: list[tuple[FloatArray, FloatArray, FloatArray, float, FloatArray, FloatArray]] = field(default_factory=list)
    #: the suite's numbers on this run's grid (:meth:`~shoal.sensing.sensors6.SensorSuite6.numbers`)
    sensor_numbers: tuple[float, ...] = ()
    #: the compiled step (``None``: the numpy sensors and filter of :mod:`shoal.sensing.ekf6`)
    kernel: FilterKernel | None = None
    #: with a kernel: the sensors' state as its five numbers, the suite's numbers and the FDI's arrays as it reads them
    kernel_sensors: FloatArray | None = None
    kernel_suite: FloatArray | None = None
    kernel_fdi: tuple[FloatArray, ...] | None = None
    #: ``excluded`` as the kernel reads it (a flag per sensor of :data:`~shoal.sensing.ekf6.SENSORS6`; set by ``_exclude``)
    kernel_excluded: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(len(ekf6.SENSORS6), dtype=bool))


@dataclass(frozen=True)
class Navigation6Record:
    """What a run's navigation saw, per step (K samples).

    ``x``, ``std``, ``truth`` (K, 16): the posterior, its standard deviations, the true states
    (:data:`shoal.sensing.ekf6.NX6` order); ``nees`` (K,); ``innovation`` (K, 6, 3) per sensor
    of :data:`~shoal.sensing.ekf6.SENSORS6` (NaN where it did not arrive), ``nis`` (K, 6);
    ``alarms``: sensor -> (time s, estimated fault per component); ``excluded``: the sensors
    the filter stopped using.
    """

    x: FloatArray
    std: FloatArray
    truth: FloatArray
    nees: FloatArray
    innovation: FloatArray
    nis: FloatArray
    alarms: dict[str, tuple[float, FloatArray]]
    excluded: tuple[str, ...]

    def error(self) -> FloatArray:
        """Estimation error (K, 16), the yaw's wrapped."""
        e = self.x - self.truth
        e[:, 5] = wrap(e[:, 5])
        return e

    def rms_error(self) -> FloatArray:
        """RMS over time of the estimation error of each of the 16 states."""
        out: FloatArray = np.sqrt(np.mean(self.error() ** 2, axis=0))
        return out

    def nees_in_band(self, level: float = 0.95, start: int = 1) -> float:
        """Share of the samples from ``start`` whose NEES is inside the two-sided ``level`` chi-square band of 16 dof."""
        from shoal.sensing.consistency import band_fraction

        return band_fraction(self.nees[start:], ekf6.NX6, level)


@dataclass(frozen=True)
class Navigation6:
    """Sensors, filter and (optional) sensor FDI of one 6-DOF vehicle, for ``follow(..., navigation=)``.

    Parameters
    ----------
    suite
        The vehicle's sensors and sensor faults.
    filter
        The filter's tuning (default: :meth:`~shoal.sensing.ekf6.Ekf6Params.matching` the suite).
    fdi
        The sensor FDI's tuning (``None``: no sensor FDI).
    seed
        Seed of the sensors' keyed draws.
    agent
        The vehicle's 1-based id (its draws' key, and the ``agent`` of its faults).
    model
        The vehicle model of a model-aided prediction: a 6-DOF catalogue name (default
        ``"remus100"``), its :class:`~shoal.models.fossen6.Remus6` parameters, or ``None`` (the
        constant-velocity prediction).  The filter adds the model's body acceleration at its
        prior estimate under the measured actuators (the REMUS measures its fin angles and
        propeller rpm) as a known input, in still water (the vehicle does not know the current;
        the process noise covers the difference).  Without it the filter's white-acceleration
        model cannot follow the angular acceleration of a turn or of the start (0.2 rad/s^2:
        5 gyro sigmas per step) and its gyro and AHRS tests cry wolf at the first waypoint.
    """

    suite: sensors6.SensorSuite6 = field(default_factory=sensors6.SensorSuite6)
    filter: ekf6.Ekf6Params | None = None
    fdi: SensorFdiParams | None = None
    seed: int = 0
    agent: int = 1
    model: str | f6.Remus6 | None = "remus100"

    def __post_init__(self) -> None:
        if self.agent < 1:
            raise ScenarioError(f"must be a 1-based agent id, got {self.agent}", key="navigation6.agent")
        f = self.filter
        if f is not None and (f.beacon is None) != (self.suite.range.beacon is None):
            raise ScenarioError("the filter's beacon and the sensors' must both be given or both be omitted",
                                key="navigation6.beacon")  # fmt: skip

    def params(self) -> ekf6.Ekf6Params:
        """The filter's tuning."""
        return self.filter if self.filter is not None else ekf6.Ekf6Params.matching(self.suite)

    def start(self, eta: Any, nu: Any, dt: float, n_steps: int, kernel: FilterKernelFactory | None = None) -> Nav6Run:
        """The navigation of a run of ``n_steps + 1`` samples of step ``dt`` from the true ``(eta, nu)``.

        ``kernel``: what builds the compiled filter step the run then calls in place of the numpy filter
        (:class:`shoal.sim.engines.remus_navigation.CompiledFilter6`; the same filter, to rounding)."""
        if not (math.isfinite(dt) and dt > 0):
            raise ScenarioError(f"must be a step > 0 s, got {dt!r}", key="navigation6.dt")
        p = self.params()
        dr = sensors6.draw6(self.seed, self.agent - 1, n_steps + 1, ekf6.NX6)
        st = sensors6.sensor6_init(self.suite)
        x, P = ekf6.ekf6_init(ekf6.truth16(eta, nu, st), p, dr.initial)
        fdi = fdi6_init(self.fdi, dt) if self.fdi is not None else None
        model, gates = self._model(), p.gates()
        run = Nav6Run(dt, dr, st, fault_table6(self.suite.faults), x, P, p.process_psd(), fdi, model, p, gates,
                      sensor_numbers=self.suite.numbers(dt))  # fmt: skip
        if kernel is not None:
            run.kernel = kernel(ekf6.filter_numbers(p, gates), ekf6.FILTER_LAYOUT, model)
            b = st.rate_bias
            run.kernel_sensors = np.array([st.heading_bias, b[0], b[1], b[2], 1.0 if st.dvl_lock else 0.0])
            run.kernel_suite = np.array(run.sensor_numbers)
            if fdi is not None:
                run.kernel_fdi = (fdi.nis_sum, fdi.count, fdi.y_sum, fdi.fired_at, fdi.estimate, fdi.window_start,
                                  np.array(fdi.samples, dtype=float), np.array(fdi.threshold, dtype=float))  # fmt: skip
        if self.fdi is not None:  # keep the steps of the longest window (the fixes', without dropouts) and some
            longest = max(self.fdi.window_s, self.fdi.position_fixes / min(self.suite.position.rate_hz, self.suite.range.rate_hz))
            run.history = deque(maxlen=round(1.5 * longest / dt) + 2)
        return run

    def _model(self) -> f6.Remus6 | None:
        if self.model is None or isinstance(self.model, f6.Remus6):
            return self.model
        from shoal.vehicles.six_dof import get_six_dof_vehicle

        return get_six_dof_vehicle(self.model).params

    @staticmethod
    def _accel(run: Nav6Run, act: tuple[float, ...] | None) -> tuple[FloatArray | None, FloatArray | None]:
        if run.model is None or act is None:
            return None, None
        x = run.x
        _, nu_dot, _ = f6.remus_rates(run.model, tuple(x[0:6]), tuple(x[6:12]), act, act)
        # the restoring moments' dependence on roll and pitch: d(nu_dot)/d(phi, theta) = -M^-1 dg/d(phi, theta)
        jac = np.zeros((6, ekf6.NX6))
        jac[:, 3], jac[:, 4] = f6.restoring_slopes(run.model.hull, x[3], x[4])
        return np.asarray(nu_dot, dtype=float), jac

    def _filter_step(self, run: Nav6Run, k: int, m: FloatArray, act_prev: tuple[float, ...] | None) -> Any:
        if run.kernel is not None:
            return self._kernel_step(run.kernel, run, k, m, act_prev)
        if k > 0:
            accel, jac = self._accel(run, act_prev)
            run.x, run.P = ekf6.ekf6_predict(run.x, run.P, run.dt, run.q, accel, jac)
        run.x, run.P, updates = ekf6.ekf6_update(run.x, run.P, m, run.params, frozenset(run.excluded), run.gates)
        return updates

    @staticmethod
    def _kernel_step(kf: FilterKernel, run: Nav6Run, k: int, m: FloatArray, act_prev: tuple[float, ...] | None) -> Any:
        if kf.step(run.x, run.P, run.q, run.dt, k > 0, m, act_prev, run.kernel_excluded) != 0:
            raise np.linalg.LinAlgError("singular innovation covariance")  # as numpy's solve: step() reports it
        return {name: ekf6.Update(kf.inno[s].copy(), float(kf.nis[s]), bool(kf.used[s]))
                for s, name in enumerate(ekf6.SENSORS6) if kf.arrived[s]}  # fmt: skip

    def _rerun(self, run: Nav6Run, k0: int, fired: list[str]) -> dict[str, FloatArray]:
        """Run the filter again from step ``k0`` (the start of the window that fired) without the excluded sensors;
        the mean innovation of each ``fired`` sensor against it (the fault's estimate), if the steps were kept."""
        past = list(run.history)
        starts = [i for i, h in enumerate(past) if h[0] == k0 - 1]
        if not starts:
            return {}
        i0 = starts[0]
        run.x, run.P = past[i0][3].copy(), past[i0][4].copy()
        seen: dict[str, list[FloatArray]] = {name: [] for name in fired}
        for i in range(i0 + 1, len(past)):
            kk, m, act_prev, _, _ = past[i]
            updates = self._filter_step(run, kk, m, act_prev)
            run.history[i] = (kk, m, act_prev, run.x.copy(), run.P.copy())
            for name in fired:
                if name in updates:
                    seen[name].append(updates[name].innovation)
        return {name: np.mean(v, axis=0) for name, v in seen.items() if v}

    def step(self, run: Nav6Run, k: int, eta: Any, nu: Any, act: Any = None) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Measure the truth of step ``k``, predict (after step 0) and update; the estimate ``(eta_hat, nu_hat)``.

        ``act``: the actuators' measured state at step ``k`` (rudder, stern plane rad, rpm),
        for the model-aided prediction to step ``k + 1``.  A filter that diverges (a singular
        innovation covariance, a state that is not finite, a negative variance) is a :class:`~shoal.errors.SimulationError`
        naming the vehicle, the time and the sensors it had excluded.
        """
        try:
            out = self._step(run, k, eta, nu, act)
        except np.linalg.LinAlgError:
            out = None
        if out is None or (run.kernel is None and not (np.all(np.isfinite(run.x)) and np.all(np.diagonal(run.P) >= 0.0))):
            excluded = ", ".join(sorted(run.excluded)) or "none"
            raise SimulationError(
                f"vehicle {self.agent}'s navigation filter diverged at t = {k * run.dt:g} s (sensors it had excluded: "
                f"{excluded}); a sensor FDI that excludes the attitude, gyro or DVL leaves the filter without them: "
                "check its thresholds, and that the filter's model knows the current"
            )
        return out

    def _step(self, run: Nav6Run, k: int, eta: Any, nu: Any, act: Any) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if run.kernel is not None:
            return self._step_compiled(run, run.kernel, k, eta, nu, act)
        truth = ekf6.truth16(eta, nu, run.sensor_state)
        n, u = run.draws.normal[k], run.draws.uniform[k]
        run.sensor_state, m = sensors6.sense6(self.suite, run.sensor_state, eta, nu, k, run.dt, n, u, run.sensor_numbers)
        apply_faults6(run.faults, self.agent - 1, k * run.dt, m, n)
        act_prev = run.act
        run.act = tuple(float(a) for a in act) if act is not None else None
        updates = self._filter_step(run, k, m, act_prev)
        if run.fdi is not None and self.fdi is not None:
            run.history.append((k, m, act_prev, run.x.copy(), run.P.copy()))
            self._exclude(run, fdi6_step(run.fdi, self.fdi, updates, k * run.dt))
        inno = np.full((len(ekf6.SENSORS6), 3), np.nan)
        nis = np.full(len(ekf6.SENSORS6), np.nan)
        for s, name in enumerate(ekf6.SENSORS6):
            if name in updates:
                inno[s] = updates[name].innovation
                nis[s] = updates[name].nis
        with np.errstate(invalid="ignore"):  # a negative variance is a divergence, reported by step()
            std = np.sqrt(np.diagonal(run.P))
        run.rows.append((run.x.copy(), std, truth, ekf6.nees16(run.x, run.P, truth), inno, nis))
        return tuple(float(v) for v in run.x[0:6]), tuple(float(v) for v in run.x[6:12])

    def _exclude(self, run: Nav6Run, fired: list[str]) -> None:
        """The sensors whose tests ``fired`` left out of the filter (with ``exclude``), and the filter re-run from the
        start of their windows: the mean innovation against it is each fault's estimate."""
        if not fired or run.fdi is None or self.fdi is None or not self.fdi.exclude:
            return
        run.excluded.update(fired)
        run.kernel_excluded[:] = [name in run.excluded for name in ekf6.SENSORS6]
        starts = [run.fdi.window_start[ekf6.SENSORS6.index(name)] for name in fired]
        for name, est in self._rerun(run, round(min(starts) / run.dt), fired).items():
            run.fdi.estimate[ekf6.SENSORS6.index(name)] = est

    def _step_compiled(
        self, run: Nav6Run, kf: FilterKernel, k: int, eta: Any, nu: Any, act: Any
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """:meth:`_step` as one compiled call (the sensors, their faults, the filter, the FDI's tests, the NEES); the
        exclusion's re-run, if a test fired, steps the compiled filter from Python."""
        assert run.kernel_sensors is not None and run.kernel_suite is not None
        act_prev = run.act
        run.act = tuple(float(a) for a in act) if act is not None else None
        fdi = run.kernel_fdi if self.fdi is not None and k * run.dt >= self.fdi.warmup_s else None
        status, nees, n_fired = kf.navigate(
            k, run.dt, tuple(map(float, eta)), tuple(map(float, nu)), act_prev, run.kernel_sensors, run.kernel_suite,
            run.draws.normal[k], run.draws.uniform[k], run.faults, FAULT_SLOTS, self.agent - 1, run.x, run.P, run.q,
            run.kernel_excluded, fdi,
        )  # fmt: skip
        if status != 0:
            raise np.linalg.LinAlgError("the filter diverged")  # as numpy's solve or step()'s checks: step() reports it
        inno, nis, truth, std = kf.inno.copy(), kf.nis.copy(), kf.truth.copy(), kf.std.copy()
        if run.fdi is not None:
            run.history.append((k, kf.m.copy(), act_prev, run.x.copy(), run.P.copy()))
            if n_fired:
                self._exclude(run, [name for s, name in enumerate(ekf6.SENSORS6) if kf.fired[s]])
                nees, std = kf.nees_std(run.x, run.P, truth)  # after the re-run, as the numpy step's
                if not (np.all(np.isfinite(run.x)) and np.all(np.diagonal(run.P) >= 0.0)):
                    raise np.linalg.LinAlgError("the filter diverged in its re-run")  # step() reports it
        if math.isnan(nees):  # a singular P (its state is finite: the kernel checked)
            raise np.linalg.LinAlgError("singular covariance")  # as nees16's solve: step() reports it
        run.rows.append((run.x.copy(), std, truth, nees, inno, nis))
        return tuple(run.x[0:6].tolist()), tuple(run.x[6:12].tolist())

    def finish(self, run: Nav6Run) -> Navigation6Record:
        """The run's :class:`Navigation6Record`."""
        x, std, truth, nees, inno, nis = (np.array([r[i] for r in run.rows]) for i in range(6))
        alarms: dict[str, tuple[float, FloatArray]] = {}
        if run.fdi is not None:
            for s, name in enumerate(ekf6.SENSORS6):
                if not math.isnan(run.fdi.fired_at[s]):
                    alarms[name] = (float(run.fdi.fired_at[s]), run.fdi.estimate[s, : ekf6.DIMS6[s]].copy())
        excluded = tuple(s for s in ekf6.SENSORS6 if s in run.excluded)
        return Navigation6Record(x, std, truth, nees, inno, nis, alarms, excluded)


def navigate_trajectory(
    nav: Navigation6, eta: Any, nu: Any, dt: float, act: Any = None, kernel: FilterKernelFactory | None = None
) -> Navigation6Record:
    """The navigation of a given trajectory (an open-loop run: nothing flies on the estimate).

    ``eta``, ``nu`` (K, 6) the true samples at step ``dt``; ``act`` (K, 3) the REMUS actuators
    (for the model-aided prediction) or ``None``; ``kernel``: the compiled filter step's factory
    (:meth:`Navigation6.start`).
    """
    eta, nu = np.asarray(eta, dtype=float), np.asarray(nu, dtype=float)
    run = nav.start(tuple(eta[0]), tuple(nu[0]), dt, eta.shape[0] - 1, kernel)
    for k in range(eta.shape[0]):
        nav.step(run, k, tuple(eta[k]), tuple(nu[k]), None if act is None else tuple(act[k]))
    return nav.finish(run)


_FILE_KEYS = ("sensing6", "sensor_faults", "seed")


def load_navigation6(path: str, *, model: str | f6.Remus6 | None = "remus100") -> Navigation6:
    """A :class:`Navigation6` from a TOML file: ``[sensing6]`` groups (:func:`~shoal.sensing.sensors6.suite6_from_mapping`)
    with an optional ``[sensing6.fdi]`` table (:class:`~shoal.sensing.sensor_fdi.SensorFdiParams` fields),
    ``[[sensor_faults]]`` entries and ``seed``; a bad key or value is a :class:`~shoal.errors.ScenarioError` naming it."""
    import tomllib
    from pathlib import Path

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read the sensors file: {exc}", source=str(path)) from None
    try:
        for key in data:
            if key not in _FILE_KEYS:
                raise ScenarioError(f"unknown key; the file has {', '.join(_FILE_KEYS)}", key=key)
        seed = data.get("seed", 0)
        return navigation6_from_tables(data.get("sensing6", {}), list(data.get("sensor_faults", [])), seed, model=model)
    except ScenarioError as exc:
        raise ScenarioError(exc.reason, source=str(path), key=exc.key) from None


def navigation6_from_tables(
    sensing6: Any, sensor_faults: list[Any], seed: Any, *, model: str | f6.Remus6 | None = "remus100", n_agents: int = 1
) -> Navigation6:
    """A :class:`Navigation6` (``agent = 1``) from the tables of a sensors file: the ``[sensing6]`` groups with their
    optional ``fdi`` table, the ``[[sensor_faults]]`` entries (of vehicles ``1..n_agents``) and the draws' ``seed``.
    A bad key or value is a :class:`~shoal.errors.ScenarioError` naming ``sensing6.<group>.<key>``,
    ``sensor_faults[k].<key>`` or ``seed``."""
    import dataclasses

    from shoal.sensing.faults6 import faults6_from_entries

    if not isinstance(sensing6, dict):
        raise ScenarioError("must be a table of sensor groups (depth, ahrs, dvl, position, range, fdi)", key="sensing6")
    groups = dict(sensing6)
    fdi_table = groups.pop("fdi", None)
    suite = sensors6.suite6_from_mapping(groups)
    faults = faults6_from_entries(sensor_faults, suite.sensors(), n_agents)
    fdi = _fdi_of(fdi_table) if fdi_table is not None else None
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"must be an integer >= 0, got {seed!r}", key="seed")
    return Navigation6(dataclasses.replace(suite, faults=faults), fdi=fdi, seed=seed, model=model)


def _fdi_of(table: Any) -> SensorFdiParams:
    from dataclasses import fields

    known = {f.name for f in fields(SensorFdiParams)}
    if not isinstance(table, dict):
        raise ScenarioError("must be a table of the sensor FDI's fields", key="sensing6.fdi")
    for key, value in table.items():
        if key not in known:
            raise ScenarioError(f"unknown key; fdi has {', '.join(sorted(known))}", key=f"sensing6.fdi.{key}")
        if key != "exclude" and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise ScenarioError(f"must be a number, got {value!r}", key=f"sensing6.fdi.{key}")
    try:
        return SensorFdiParams(**table)
    except ScenarioError as exc:
        raise ScenarioError(exc.reason, key="sensing6." + (exc.key or "").removeprefix("sensing.")) from None
