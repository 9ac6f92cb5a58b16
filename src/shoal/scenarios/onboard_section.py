"""The ``[current]``, ``[sensing]`` and ``[fdi.estimator]`` sections of a scenario, and their translation.

Keys (docs/scenarios.md and docs/environment-and-sensing.md have the full reference)::

    [current]                    # off by default (model = "none")
    model = "constant"           # | "shear" | "expression" | "gauss_markov"
    speed = 0.2                  # m/s   } constant
    direction = 0.0              # rad   } (towards, from the x axis)
    # shear: surface_speed, shear, direction; expression: vx, vy (of t, x, y, z)
    # gauss_markov: mean_speed, speed_sigma, speed_mu, speed_min, speed_max and the same for direction
    depth = 0.0                  # m, every vehicle's (or one per vehicle)
    seed = 0
    known = false                # true: the controllers compensate it (feed-forward)

    [sensing]                    # off by default
    enabled = true
    seed = 0
    position = { rate_hz = 0.5, sigma_m = 1.0 }
    heading = { sigma_rad = 0.017 }
    dvl = { sigma_mps = 0.01 }
    navigation = { accel_psd = [1e-2, 1e-2, 1e-3] }

    [fdi]
    source = "estimator"         # "model" (default: the thesis' FDI model) | "estimator"
    [fdi.estimator]
    dt = 0.1
    n_sigma = 5.0
    design_current = 0.0

Every value error names its dotted key (``current.speed``, ``sensing.dvl.sigma_mps``,
``fdi.estimator.gain``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoal.diagnosis.observer import FdiParams
from shoal.environment.currents import ConstantCurrent, ExpressionCurrent, GaussMarkovParams, ShearCurrent
from shoal.errors import ScenarioError
from shoal.scenarios.current_keys import GaussMarkovKeys, refuse_other_keys
from shoal.sensing.ekf import EkfParams
from shoal.sensing.faults import SensorFault
from shoal.sensing.params import DvlParams, HeadingParams, PositionFixParams, SensorSuite
from shoal.sensing.sensor_fdi import SensorFdiParams
from shoal.sim.onboard import CurrentSpec, EstimatorSpec, OnboardParams, SensingSpec

#: Which EKF updates a run gates by default: the position fixes, the only sensor with outliers
#: (gating the DVL, gyro and compass only risks locking the filter out during hard manoeuvres).
WIRED_GATES = (True, False, False, False)
#: The acceleration noise (u, v, r) of a run's filter (EkfParams.accel_psd; m^2/s^3, m^2/s^3, rad^2/s^3).  The DVL and
#: the gyro measure u, v, r at every step, and a random-walk velocity of small noise on a velocity the model predicts
#: well averages them over many steps: its error variance is then P / (2 - K) (K the gain), half what the filter
#: believes (normalised velocity error 0.5 at 1e-4 and at 1e-7 alike).  At 1e-2 (gain near 0.9) the filter trusts its
#: DVL and gyro (normalised 0.85-0.93), and it leaves the position fixes room to correct a prediction that is wrong
#: through a bottom-lock loss (an actuator fault the FDI has not reported: at 1e-4 thesis/4.3.2's sensor seed 15 ran
#: away from its vehicles); docs/environment-and-sensing.md.
WIRED_ACCEL_PSD = (1e-2, 1e-2, 1e-3)
#: The factor on that noise once the vehicle's FDI reports it faulty (EkfParams.fault_accel_scale): 1, the wired
#: noise already is the 1e-2 that 100 times the former 1e-4 gave reported agents (more made the velocity estimate
#: follow the fixes' noise through a bottom-lock loss).
WIRED_FAULT_ACCEL_SCALE = 1.0


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    def given(self) -> dict[str, Any]:
        """The keys that were set (not None)."""
        return {k: v for k, v in self.model_dump().items() if v is not None}


class _CurrentModelKeys(_Strict):
    """The first keys of ``[current]``: the model and the keys of the constant, shear and expression models."""

    model: Literal["none", "constant", "shear", "expression", "gauss_markov"] = "none"
    speed: float | None = Field(None, description="constant: V_c (m/s)")
    direction: float | None = Field(None, description="constant, shear: beta_c (rad), the direction the water flows towards")
    surface_speed: float | None = Field(None, description="shear: speed at z = 0 (m/s)")
    shear: float | None = Field(None, description="shear: dV_c/dz (1/s)")
    vx: str | None = Field(None, description="expression: V_x of t, x, y, z (m/s)")
    vy: str | None = Field(None, description="expression: V_y of t, x, y, z (m/s)")


# The keys in order: _CurrentModelKeys', the gauss_markov ones (GaussMarkovKeys), then these (shoal.scenarios.current_keys).
class CurrentSection(GaussMarkovKeys, _CurrentModelKeys):
    """``[current]``: the ocean current (Fossen 2011, ch. 10); ``model = "none"`` by default."""

    depth: float | list[float] = Field(0.0, description="Depth of every vehicle, or one per vehicle (m)")
    seed: int = Field(0, ge=0, description="gauss_markov: seed of the draws")
    known: bool = Field(
        False,
        description="The controllers know the current and add its feed-forward (their model in relative velocity)",
    )


_CURRENT_KEYS: dict[str, tuple[str, ...]] = {
    "constant": ("speed", "direction"),
    "shear": ("surface_speed", "shear", "direction"),
    "expression": ("vx", "vy"),
    "gauss_markov": tuple(GaussMarkovParams.__dataclass_fields__),
}


class PositionKeys(_Strict):
    """``[sensing.position]``: acoustic position fixes (:class:`~shoal.sensing.params.PositionFixParams`)."""

    rate_hz: float | None = None
    sigma_m: float | None = None
    outlier_probability: float | None = None
    outlier_sigma_m: float | None = None
    dropout_probability: float | None = None


class HeadingKeys(_Strict):
    """``[sensing.heading]``: compass and rate gyro (:class:`~shoal.sensing.params.HeadingParams`)."""

    sigma_rad: float | None = None
    bias_walk_rad_per_sqrt_s: float | None = None
    initial_bias_rad: float | None = None
    rate_sigma_rad_s: float | None = None
    rate_bias_walk_rad_s_per_sqrt_s: float | None = None
    initial_rate_bias_rad_s: float | None = None


class DvlKeys(_Strict):
    """``[sensing.dvl]``: Doppler velocity log (:class:`~shoal.sensing.params.DvlParams`)."""

    sigma_mps: float | None = None
    loss_rate_per_s: float | None = None
    mean_loss_duration_s: float | None = None


class NavigationKeys(_Strict):
    """``[sensing.navigation]``: the EKF (:class:`~shoal.sensing.ekf.EkfParams`); its noise defaults to the sensors'."""

    accel_psd: list[float] | None = Field(None, description="Acceleration noise on u, v, r while the DVL measures")
    accel_psd_unlocked: list[float] | None = Field(None, description="Acceleration noise on u, v, r without a DVL sample")
    position_psd: float | None = Field(None, description="White velocity error on the position (m^2/s)")
    fault_accel_scale: float | None = Field(None, description="Factor on accel_psd once the vehicle's FDI reports a fault")
    bias_psd: list[float] | None = Field(None, description="Walks of the compass and gyro biases (default: the sensors')")
    position_sigma: float | None = None
    heading_sigma: float | None = None
    velocity_sigma: float | None = None
    rate_sigma: float | None = None
    initial_sigma: list[float] | None = Field(
        None, description="Initial std of x, y, psi, u, v, r (and of the compass and gyro biases: 8 numbers)"
    )
    model_input: bool | None = Field(None, description="Predict with the nominal model and the commanded thrust (default true)")
    gated: list[bool] | None = Field(
        None, description="Gate position, heading, velocity, rate updates (default: position fixes only, the only outliers)"
    )


class SensorFdiKeys(_Strict):
    """``[sensing.fdi]``: the sensor FDI (:class:`~shoal.sensing.sensor_fdi.SensorFdiParams`); off by default."""

    enabled: bool = False
    window_s: float | None = Field(None, description="Window of the heading, DVL and gyro tests (s)")
    position_fixes: int | None = Field(None, description="Window of the position fix's test (fixes)")
    false_alarm_probability: float | None = Field(None, description="Design false-alarm probability per window and test")
    exclude: bool | None = Field(None, description="Stop using an isolated sensor (default true)")
    warmup_s: float | None = Field(None, description="Time from the start without tests (s, default 10)")
    test: str | None = Field(None, description='The innovation test: "chi2" (windows, default) or "cusum"')
    cusum_reference: float | None = Field(None, description="CUSUM: reference k per degree of freedom, > 1 (default 3)")
    cusum_threshold: float | None = Field(None, description="CUSUM: alarm threshold h (default: derived from arl_hours)")
    arl_hours: float | None = Field(None, description="CUSUM: design mean time to a false alarm per test (h, default 4000)")
    trial_s: float | None = Field(
        None, description="Compass exclusion trial after a heading alarm, compass or gyro (s, default 5)"
    )


class SensingSection(_Strict):
    """``[sensing]``: sensors and navigation per vehicle; off by default (the controller reads the true state)."""

    enabled: bool = False
    seed: int = Field(0, ge=0, description="Seed of every vehicle's sensor draws")
    position: PositionKeys = Field(default_factory=PositionKeys)
    heading: HeadingKeys = Field(default_factory=HeadingKeys)
    dvl: DvlKeys = Field(default_factory=DvlKeys)
    navigation: NavigationKeys = Field(default_factory=NavigationKeys)
    fdi: SensorFdiKeys = Field(default_factory=SensorFdiKeys)


class EstimatorSection(_Strict):
    """``[fdi.estimator]``: the computed FDI (:mod:`shoal.diagnosis`), used when ``fdi.source = "estimator"``."""

    dt: float = Field(0.1, gt=0, description="FDI step (s), rounded to a multiple of simulation.dt")
    gain: float | list[float] | None = Field(None, description="Observer bandwidth K (1/s), one or three")
    smoothing_time: float | None = None
    n_sigma: float | None = None
    floor: list[float] | None = None
    confirm_steps: int | None = None
    forgetting: float | None = None
    min_excitation: float | None = None
    warmup: float | None = None
    relock_hold: float | None = Field(None, description="Seconds without decisions after the DVL regains bottom lock")
    design_current: float | None = Field(None, ge=0, description="Current speed the threshold allows for (default: [current]'s)")
    speed_max: float = Field(2.0, gt=0, description="Bound on |u|, |v| (m/s) for the threshold")
    yaw_rate_max: float = Field(0.5, gt=0, description="Bound on |r| (rad/s) for the threshold")
    max_severity: float = Field(0.8, gt=0, lt=1, description="Largest severity estimate the controller is given")


def _err(exc: ScenarioError, source: str) -> ScenarioError:
    return ScenarioError(exc.reason, source=source, key=exc.key or "current")


def current_spec(section: CurrentSection, n_agents: int, source: str) -> CurrentSpec | None:
    """The ``[current]`` section as a :class:`CurrentSpec` (None when off)."""
    if section.model == "none":
        extra = [k for k in section.given() if k not in ("model", "depth", "seed", "known")]
        if extra:
            raise ScenarioError("is set but current.model = 'none'; choose a model (constant, shear, ...)", source=source,
                                key=f"current.{extra[0]}")  # fmt: skip
        return None
    given = {k: v for k, v in section.given().items() if k not in ("model", "depth", "seed", "known")}
    refuse_other_keys(given, section.model, _CURRENT_KEYS[section.model], "current", source)
    depth = section.depth
    if isinstance(depth, list) and len(depth) != n_agents:
        raise ScenarioError(f"needs one depth per vehicle ({n_agents}), got {len(depth)}", source=source, key="current.depth")
    depths = tuple(float(d) for d in (depth if isinstance(depth, list) else [depth] * n_agents))
    try:
        if section.model == "constant":
            return CurrentSpec(field=ConstantCurrent(**given), depth=depths, known=section.known)
        if section.model == "shear":
            return CurrentSpec(field=ShearCurrent(**given), depth=depths, known=section.known)
        if section.model == "expression":
            return CurrentSpec(field=ExpressionCurrent(**given), depth=depths, known=section.known)
        return CurrentSpec(gauss_markov=GaussMarkovParams(**given), seed=section.seed, depth=depths, known=section.known)
    except ScenarioError as exc:
        raise _err(exc, source) from None


def sensing_spec(section: SensingSection, source: str) -> SensingSpec | None:
    """The ``[sensing]`` section as a :class:`SensingSpec` (None when off).

    The values are checked whether or not the sensors are on, so a bad value is an error
    even in a scenario (or a sweep point) that leaves them off.
    """
    spec = _checked_sensing(section, source)
    return spec if section.enabled else None


def _checked_sensing(section: SensingSection, source: str) -> SensingSpec:
    try:
        suite = SensorSuite(
            position=PositionFixParams(**section.position.given()),
            heading=HeadingParams(**section.heading.given()),
            dvl=DvlParams(**section.dvl.given()),
        )
        nav = section.navigation.given()
        initial = nav.pop("initial_sigma", None)
        model_input = bool(nav.pop("model_input", True))
        for key in ("accel_psd", "accel_psd_unlocked", "bias_psd"):
            if key in nav:
                nav[key] = tuple(nav[key])
        nav["gated"] = tuple(nav.get("gated", WIRED_GATES))
        nav.setdefault("accel_psd", WIRED_ACCEL_PSD)
        nav.setdefault("fault_accel_scale", WIRED_FAULT_ACCEL_SCALE)
        base = EkfParams.matching(suite)
        ekf = EkfParams(**{**base.__dict__, **nav})
        fdi_keys = section.fdi.given()
        sensor_fdi = SensorFdiParams(**{k: v for k, v in fdi_keys.items() if k != "enabled"})
    except ScenarioError as exc:
        key = exc.key or "sensing"
        if key.startswith("navigation."):
            key = f"sensing.{key}"
        raise ScenarioError(exc.reason, source=source, key=key) from None
    except TypeError as exc:  # pragma: no cover - pydantic already refused unknown keys
        raise ScenarioError(str(exc), source=source, key="sensing") from None
    if initial is not None:
        ok = len(initial) in (6, 8) and all(np.isfinite(v) and v > 0 for v in initial[:6])
        if not ok or any(not (np.isfinite(v) and v >= 0) for v in initial[6:]):
            raise ScenarioError(f"needs six numbers > 0 (x, y, psi, u, v, r), then optionally two >= 0 (the compass and "
                                f"gyro biases), got {initial!r}", source=source,
                                key="sensing.navigation.initial_sigma")  # fmt: skip
        return SensingSpec(suite, ekf, section.seed, tuple(float(v) for v in initial), model_input,
                           sensor_fdi if section.fdi.enabled else None)  # fmt: skip
    return SensingSpec(suite, ekf, section.seed, model_input=model_input, fdi=sensor_fdi if section.fdi.enabled else None)


def estimator_spec(section: EstimatorSection, sim_dt: float, current: CurrentSpec | None, source: str) -> EstimatorSpec:
    """The ``[fdi.estimator]`` section as an :class:`EstimatorSpec` on the step grid of ``sim_dt``."""
    every = max(1, round(section.dt / sim_dt))
    kw: dict[str, Any] = {}
    for k in ("smoothing_time", "n_sigma", "confirm_steps", "forgetting", "min_excitation", "warmup", "relock_hold"):
        v = getattr(section, k)
        if v is not None:
            kw[k] = v
    if section.gain is not None:
        g = section.gain
        kw["gain"] = tuple(float(x) for x in (g if isinstance(g, list) else [g] * 3))
    if section.floor is not None:
        kw["floor"] = tuple(float(x) for x in section.floor)
    try:
        fdi = FdiParams(dt=every * sim_dt, **kw)
    except ScenarioError as exc:
        key = (exc.key or "fdi").replace("fdi.", "fdi.estimator.", 1)
        raise ScenarioError(exc.reason, source=source, key=key) from None
    design = section.design_current
    if design is None:
        design = 0.0 if current is None else (current.max_speed if current.max_speed is not None else 0.0)
        if current is not None and current.max_speed is None:
            raise ScenarioError(
                "the current's largest speed is not known for this model; give the speed the threshold allows for",
                source=source,
                key="fdi.estimator.design_current",
            )
    return EstimatorSpec(fdi, float(design), section.speed_max, section.yaw_rate_max, section.max_severity)


def sensor_faults(entries: Sequence[Any], sensing: SensingSection, n_agents: int, source: str) -> tuple[SensorFault, ...]:
    """The ``[[sensor_faults]]`` entries as :class:`~shoal.sensing.faults.SensorFault` (checked against the scenario).

    A fault on a sensor the scenario does not have (``[sensing]`` off) or of an agent it does
    not have is an error naming ``sensor_faults[k].<key>``.
    """
    out = []
    for k, e in enumerate(entries):
        key = f"sensor_faults[{k}]"
        if not sensing.enabled:
            raise ScenarioError(f"a {e.sensor} fault needs the sensor, but the scenario has no sensors; set [sensing] "
                                "enabled = true or remove the entry", source=source, key=f"{key}.sensor")  # fmt: skip
        if e.agent > n_agents:
            raise ScenarioError(f"agent {e.agent} does not exist (agents are 1..{n_agents})", source=source,
                                key=f"{key}.agent")  # fmt: skip
        try:
            end = float("inf") if e.end is None else float(e.end)
            out.append(SensorFault(e.agent, e.sensor, e.kind, float(e.onset), end, float(e.magnitude)))
        except ScenarioError as exc:
            raise ScenarioError(exc.reason, source=source, key=f"{key}.{exc.key}") from None
    return tuple(out)


def onboard_params(
    current: CurrentSection,
    sensing: SensingSection,
    estimator: EstimatorSection | None,
    *,
    n_agents: int,
    sim_dt: float,
    source: str,
    faults: Sequence[Any] = (),
) -> OnboardParams | None:
    """The on-board blocks of a run, or None when every one is off (then the run is today's, to the bit).

    ``faults``: the ``[[sensor_faults]]`` entries (:func:`sensor_faults`).
    """
    cur = current_spec(current, n_agents, source)
    sens = sensing_spec(sensing, source)
    found = sensor_faults(faults, sensing, n_agents, source)
    if sens is not None and found and isinstance(sens.suite, SensorSuite):
        sens = replace(sens, suite=replace(sens.suite, faults=found))
    est = None if estimator is None else estimator_spec(estimator, sim_dt, cur, source)
    if cur is None and sens is None and est is None:
        return None
    return OnboardParams(current=cur, sensing=sens, estimator=est)
