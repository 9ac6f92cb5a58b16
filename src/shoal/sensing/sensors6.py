"""Sensors of a 6-DOF vehicle: pressure depth, AHRS (attitude and gyro rates), a 3-axis DVL, acoustic fixes and ranges.

Models (one vehicle; ``k`` the step index, ``dt`` the step; ``eta = (x, y, z, phi, theta, psi)``,
``nu = (u, v, w, p, q, r)`` the true pose and body velocity over ground, NED):

* depth, every step: ``z_m = z + b_z + sigma_z n`` (a constant offset ``b_z``, zeroed at the
  surface before the dive by default; no random walk);
* AHRS attitude, every step: ``(phi + sigma_rp n, theta + sigma_rp n', wrap(psi + b_psi + sigma_psi n''))``
  with the heading bias a random walk ``b_psi' = b_psi + q_psi sqrt(dt) n`` (roll and pitch
  come from the gravity reference and have no walk);
* AHRS rate gyros, every step: ``omega_m = (p, q, r) + b_g + sigma_g n`` with each axis' bias a
  random walk of intensity ``q_g``;
* DVL, every step while in bottom lock: ``(u, v, w) + sigma n``; lock is the two-state Markov
  chain of the 3-DOF DVL (lost with probability ``loss_rate dt`` per step, regained with
  probability ``dt / mean_loss_duration``);
* position fix (USBL/LBL-like, horizontal: the depth comes from the pressure sensor), every
  ``round(1 / (rate dt))`` steps: ``(x, y) + sigma n``, an outlier adds ``outlier_sigma n'``,
  a dropout loses the fix (the 3-DOF fix's model and parameters,
  :class:`~shoal.sensing.params.PositionFixParams`);
* optionally a slant range to a beacon at a known NED position, every ``round(1 / (rate dt))``
  steps: ``|p - p_b| + sigma n``, lost with its dropout probability.

Draws.  Every draw is keyed by the event it belongs to, as the 3-DOF sensors' are: the
SplitMix64 hash of (seed, :data:`~shoal.models.draws.STREAM_SENSING6`, agent and column, step)
(:func:`shoal.models.draws.keyed_uniform` / :func:`~shoal.models.draws.keyed_normal`), so a
longer run repeats a shorter one over their common time and a vehicle's draws do not depend
on the size of its fleet.  Columns of one agent's key (``agent * 64 + column``): the normal
draw ``j`` (:data:`N6_DEPTH` ...) uses columns ``2 j``, ``2 j + 1``; the uniform draws
(:data:`U6_FIX_DROPOUT` ...) columns 40-43; the initial estimate error columns 44, 45 with the
state index in place of the step.

Defaults (orders of magnitude from the survey literature, not one product's data sheet):

* depth: pressure sensors of 0.01-0.1 % of full scale (Kinsey, Eustice & Whitcomb, "A survey
  of underwater vehicle navigation: recent advances and new challenges", IFAC MCMC 2006,
  sec. 2); 2 cm on the 100 m rating of a REMUS 100;
* AHRS: roll and pitch to about 0.1-0.5 degree, heading to 0.5-2 degrees with a slowly
  drifting bias (Paull, Saeedi, Seto & Li, "AUV navigation and localization: a review", IEEE
  J. Oceanic Eng. 39(1), 2014, sec. II-A): 0.25 degree, 1 degree and 0.5 degree per sqrt(hour)
  (the 3-DOF compass' defaults, :class:`~shoal.sensing.params.HeadingParams`);
* gyros: 0.002 rad/s white noise per sample (the 3-DOF gyro's) and a bias walk of
  1e-6 rad/s per sqrt(s) (12 degree/h after one hour), the bias instability of industrial
  MEMS gyros (1-100 degree/h: Groves, "Principles of GNSS, Inertial, and Multisensor
  Integrated Navigation Systems", 2nd ed., 2013, sec. 4.4);
* DVL: 1 cm/s per component, one lock loss per 10 minutes of 20 s mean (the 3-DOF DVL's,
  :class:`~shoal.sensing.params.DvlParams`; Kinsey et al. 2006, sec. 2);
* position fixes: the 3-DOF fixes' (0.5 Hz, 1 m, 2 % outliers of 20 m, 10 % dropouts);
* ranges (off by default): one-way travel-time ranges every 5 s with 0.5 m error (a sound
  speed known to about 0.1-0.3 % over a few hundred metres; Kinsey et al. 2006, sec. 3) and
  10 % dropouts.

Every value is a named field; a bad one is refused naming ``sensing6.<group>.<field>`` (the
fix's and the DVL's groups are the 3-DOF classes, which name ``sensing.<group>.<field>`` when
built directly; :func:`suite6_from_mapping` names every key ``sensing6.*``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.models import draws
from shoal.models import sensors6 as ms6
from shoal.models.sensors import fix_period

# the layout, defined with the arithmetic in shoal.models.sensors6, re-exported here where the sensing code reads it
from shoal.models.sensors6 import M6_ATT_OK as M6_ATT_OK
from shoal.models.sensors6 import M6_FIX_OK as M6_FIX_OK
from shoal.models.sensors6 import M6_P as M6_P
from shoal.models.sensors6 import M6_PITCH as M6_PITCH
from shoal.models.sensors6 import M6_Q as M6_Q
from shoal.models.sensors6 import M6_R as M6_R
from shoal.models.sensors6 import M6_RANGE as M6_RANGE
from shoal.models.sensors6 import M6_RANGE_OK as M6_RANGE_OK
from shoal.models.sensors6 import M6_RATE_OK as M6_RATE_OK
from shoal.models.sensors6 import M6_ROLL as M6_ROLL
from shoal.models.sensors6 import M6_U as M6_U
from shoal.models.sensors6 import M6_V as M6_V
from shoal.models.sensors6 import M6_VEL_OK as M6_VEL_OK
from shoal.models.sensors6 import M6_W as M6_W
from shoal.models.sensors6 import M6_X as M6_X
from shoal.models.sensors6 import M6_Y as M6_Y
from shoal.models.sensors6 import M6_YAW as M6_YAW
from shoal.models.sensors6 import M6_Z as M6_Z
from shoal.models.sensors6 import M6_Z_OK as M6_Z_OK
from shoal.models.sensors6 import N6_BP as N6_BP
from shoal.models.sensors6 import N6_BQ as N6_BQ
from shoal.models.sensors6 import N6_BR as N6_BR
from shoal.models.sensors6 import N6_DEPTH as N6_DEPTH
from shoal.models.sensors6 import N6_DVL_U as N6_DVL_U
from shoal.models.sensors6 import N6_DVL_V as N6_DVL_V
from shoal.models.sensors6 import N6_DVL_W as N6_DVL_W
from shoal.models.sensors6 import N6_FIX_X as N6_FIX_X
from shoal.models.sensors6 import N6_FIX_Y as N6_FIX_Y
from shoal.models.sensors6 import N6_NORMAL as N6_NORMAL
from shoal.models.sensors6 import N6_OUT_X as N6_OUT_X
from shoal.models.sensors6 import N6_OUT_Y as N6_OUT_Y
from shoal.models.sensors6 import N6_P as N6_P
from shoal.models.sensors6 import N6_PITCH as N6_PITCH
from shoal.models.sensors6 import N6_Q as N6_Q
from shoal.models.sensors6 import N6_R as N6_R
from shoal.models.sensors6 import N6_RANGE as N6_RANGE
from shoal.models.sensors6 import N6_ROLL as N6_ROLL
from shoal.models.sensors6 import N6_SLOTS as N6_SLOTS
from shoal.models.sensors6 import N6_UNIFORM as N6_UNIFORM
from shoal.models.sensors6 import N6_YAW as N6_YAW
from shoal.models.sensors6 import N6_YAW_BIAS as N6_YAW_BIAS
from shoal.models.sensors6 import SLOT_NOISE as SLOT_NOISE
from shoal.models.sensors6 import U6_FIX_DROPOUT as U6_FIX_DROPOUT
from shoal.models.sensors6 import U6_FIX_OUTLIER as U6_FIX_OUTLIER
from shoal.models.sensors6 import U6_LOCK as U6_LOCK
from shoal.models.sensors6 import U6_RANGE_DROPOUT as U6_RANGE_DROPOUT
from shoal.sensing.params import DvlParams, PositionFixParams

FloatArray = NDArray[np.float64]

#: The draws' columns and the measurement vector's slots are :mod:`shoal.models.sensors6`'s (the arithmetic of
#: :func:`sense6` is written there once, for the numpy path and the compiled one).
_UNIFORM_COLUMN = 40
_INITIAL_COLUMN = 44


def _check(value: float, key: str, *, lower: float = 0.0, upper: float = math.inf, open_lower: bool = False) -> None:
    ok = math.isfinite(value) and (value > lower if open_lower else value >= lower) and value <= upper
    if not ok:
        bound = f"{'>' if open_lower else '>='} {lower}" + (f" and <= {upper}" if math.isfinite(upper) else "")
        raise ScenarioError(f"must be a finite number {bound}, got {value!r}", key=f"sensing6.{key}")


@dataclass(frozen=True)
class DepthParams:
    """Pressure depth sensor: white noise ``sigma_m`` (m) and a constant offset ``bias_m`` (m; the filter assumes 0)."""

    sigma_m: float = 0.02
    bias_m: float = 0.0

    def __post_init__(self) -> None:
        _check(self.sigma_m, "depth.sigma_m", open_lower=True)
        _check(self.bias_m, "depth.bias_m", lower=-10.0, upper=10.0)


@dataclass(frozen=True)
class AhrsParams:
    """Attitude and heading reference system: attitude (rad) and rate gyros (rad/s).

    Parameters
    ----------
    roll_pitch_sigma_rad
        White noise of roll and pitch (rad).
    heading_sigma_rad
        White noise of the heading (rad).
    heading_bias_walk_rad_per_sqrt_s
        Random-walk intensity of the heading bias (rad / sqrt(s)).
    initial_heading_bias_rad
        Heading bias at t = 0 (rad).
    rate_sigma_rad_s
        White noise of each gyro axis (rad/s).
    rate_bias_walk_rad_s_per_sqrt_s
        Random-walk intensity of each gyro axis' bias (rad/s / sqrt(s)).
    initial_rate_bias_rad_s
        Gyro biases ``(p, q, r)`` at t = 0 (rad/s).
    """

    roll_pitch_sigma_rad: float = float(np.deg2rad(0.25))
    heading_sigma_rad: float = float(np.deg2rad(1.0))
    heading_bias_walk_rad_per_sqrt_s: float = float(np.deg2rad(0.5) / 60.0)
    initial_heading_bias_rad: float = 0.0
    rate_sigma_rad_s: float = 0.002
    rate_bias_walk_rad_s_per_sqrt_s: float = 1e-6
    initial_rate_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check(self.roll_pitch_sigma_rad, "ahrs.roll_pitch_sigma_rad", open_lower=True)
        _check(self.heading_sigma_rad, "ahrs.heading_sigma_rad", open_lower=True)
        _check(self.heading_bias_walk_rad_per_sqrt_s, "ahrs.heading_bias_walk_rad_per_sqrt_s")
        _check(self.initial_heading_bias_rad, "ahrs.initial_heading_bias_rad", lower=-math.pi, upper=math.pi)
        _check(self.rate_sigma_rad_s, "ahrs.rate_sigma_rad_s", open_lower=True)
        _check(self.rate_bias_walk_rad_s_per_sqrt_s, "ahrs.rate_bias_walk_rad_s_per_sqrt_s")
        if len(self.initial_rate_bias_rad_s) != 3:
            raise ScenarioError("must be three rates (p, q, r)", key="sensing6.ahrs.initial_rate_bias_rad_s")
        for b in self.initial_rate_bias_rad_s:
            _check(float(b), "ahrs.initial_rate_bias_rad_s", lower=-1.0, upper=1.0)


@dataclass(frozen=True)
class RangeParams:
    """Acoustic slant ranges to one beacon at ``beacon`` (NED, m); ``None``: no ranges."""

    beacon: tuple[float, float, float] | None = None
    rate_hz: float = 0.2
    sigma_m: float = 0.5
    dropout_probability: float = 0.1

    def __post_init__(self) -> None:
        if self.beacon is not None and (len(self.beacon) != 3 or not all(math.isfinite(float(b)) for b in self.beacon)):
            raise ScenarioError(f"must be three finite numbers (x, y, z), got {self.beacon!r}", key="sensing6.range.beacon")
        _check(self.rate_hz, "range.rate_hz", open_lower=True)
        _check(self.sigma_m, "range.sigma_m", open_lower=True)
        _check(self.dropout_probability, "range.dropout_probability", upper=1.0)


@dataclass(frozen=True)
class SensorSuite6:
    """The sensors of a 6-DOF vehicle (the fix and DVL reuse the 3-DOF parameter sets; keys ``sensing.position.*``,
    ``sensing.dvl.*``), and its sensor faults (:class:`~shoal.sensing.faults6.SensorFault6`)."""

    depth: DepthParams = field(default_factory=DepthParams)
    ahrs: AhrsParams = field(default_factory=AhrsParams)
    dvl: DvlParams = field(default_factory=DvlParams)
    position: PositionFixParams = field(default_factory=PositionFixParams)
    range: RangeParams = field(default_factory=RangeParams)
    faults: tuple[Any, ...] = ()

    def __post_init__(self) -> None:
        from shoal.sensing.faults6 import check_sensor_present

        for k, f in enumerate(self.faults):
            check_sensor_present(f, self.sensors(), f"sensor_faults[{k}]")

    def sensors(self) -> tuple[str, ...]:
        """The sensors this suite has (``range`` only with a beacon)."""
        base = ("depth", "attitude", "gyro", "dvl", "position")
        return base + (("range",) if self.range.beacon is not None else ())

    def numbers(self, dt: float) -> tuple[float, ...]:
        """The suite as :func:`shoal.models.sensors6.measure` reads it on a grid of step ``dt`` (the ``S_*`` row; the
        fixes' and ranges' periods in steps)."""
        a, d, pf, rg = self.ahrs, self.dvl, self.position, self.range
        b = rg.beacon if rg.beacon is not None else (0.0, 0.0, 0.0)
        row = (self.depth.bias_m, self.depth.sigma_m, a.roll_pitch_sigma_rad, a.heading_sigma_rad, a.rate_sigma_rad_s,
               a.rate_bias_walk_rad_s_per_sqrt_s, a.heading_bias_walk_rad_per_sqrt_s, d.sigma_mps, d.loss_rate_per_s,
               d.mean_loss_duration_s, int(fix_period(pf.rate_hz, dt)), pf.dropout_probability,
               pf.outlier_probability, pf.sigma_m, pf.outlier_sigma_m, 0.0 if rg.beacon is None else 1.0,
               int(fix_period(rg.rate_hz, dt)), rg.dropout_probability, rg.sigma_m, *b)  # fmt: skip
        out = tuple(float(v) for v in row)
        if len(out) != ms6.N_SUITE:
            raise AssertionError("SensorSuite6.numbers is out of step with shoal.models.sensors6")
        return out


_GROUPS: dict[str, type] = {"depth": DepthParams, "ahrs": AhrsParams, "dvl": DvlParams, "position": PositionFixParams,
                            "range": RangeParams}  # fmt: skip


def _value(v: Any, key: str) -> Any:
    if isinstance(v, list | tuple):
        return tuple(_value(x, key) for x in v)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ScenarioError(f"must be a number, got {v!r}", key=key)
    return float(v)


def _group(name: str, cls: type, table: Any) -> Any:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"must be a table of {cls.__name__} fields", key=f"sensing6.{name}")
    known = {f.name for f in fields(cls)}
    for key in table:
        if key not in known:
            raise ScenarioError(f"unknown key; {name} has {', '.join(sorted(known))}", key=f"sensing6.{name}.{key}")
    values = {k: _value(v, f"sensing6.{name}.{k}") for k, v in table.items()}
    try:
        return cls(**values)
    except ScenarioError as exc:  # the 3-DOF groups name their keys sensing.<group>.<field>
        key = exc.key or ""
        raise ScenarioError(exc.reason, key="sensing6." + key.removeprefix("sensing6.").removeprefix("sensing.")) from None


def suite6_from_mapping(table: Mapping[str, Any]) -> SensorSuite6:
    """A :class:`SensorSuite6` from a ``[sensing6]``-like table of groups (``depth``, ``ahrs``, ``dvl``, ``position``,
    ``range``); an unknown group or key (such as a bias walk on the DVL) is refused naming it."""
    groups = {}
    for name, sub in table.items():
        if name not in _GROUPS:
            raise ScenarioError(f"unknown sensor group; choose from {', '.join(_GROUPS)}", key=f"sensing6.{name}")
        groups[name] = _group(name, _GROUPS[name], sub)
    return SensorSuite6(**groups)


class Draws6(NamedTuple):
    """One vehicle's draws over a run: ``normal`` (K, 19), ``uniform`` (K, 4), ``initial`` (16,) standard normal."""

    normal: FloatArray
    uniform: FloatArray
    initial: FloatArray


def draw6(seed: int, agent: int, n_steps: int, n_initial: int = 16) -> Draws6:
    """Every draw of vehicle ``agent`` (0-based) over ``n_steps`` steps (each entry a function of (seed, agent, column, step))."""
    steps = np.arange(n_steps, dtype=np.int64)
    base = int(agent) * draws.SENSOR_KEY_COLUMNS
    s6 = draws.STREAM_SENSING6
    normal = np.empty((n_steps, N6_NORMAL))
    for j in range(N6_NORMAL):
        normal[:, j] = draws.keyed_normal(seed, s6, base + 2 * j, base + 2 * j + 1, steps)
    uniform = np.empty((n_steps, N6_UNIFORM))
    for j in range(N6_UNIFORM):
        uniform[:, j] = draws.keyed_uniform(seed, s6, base + _UNIFORM_COLUMN + j, steps)
    idx = np.arange(n_initial, dtype=np.int64)
    initial = draws.keyed_normal(seed, s6, base + _INITIAL_COLUMN, base + _INITIAL_COLUMN + 1, idx)
    return Draws6(normal, uniform, initial)


class SensorState6(NamedTuple):
    """The sensors' own state: the true heading bias (rad), gyro biases (3,), the DVL's bottom lock."""

    heading_bias: float
    rate_bias: tuple[float, float, float]
    dvl_lock: bool


def sensor6_init(suite: SensorSuite6) -> SensorState6:
    """The sensors at t = 0: the initial biases, the DVL in lock."""
    a = suite.ahrs
    b = a.initial_rate_bias_rad_s
    return SensorState6(a.initial_heading_bias_rad, (float(b[0]), float(b[1]), float(b[2])), True)


def sense6(
    suite: SensorSuite6, state: SensorState6, eta: Any, nu: Any, k: int, dt: float, n: FloatArray, u: FloatArray,
    numbers: tuple[float, ...] | None = None,
) -> tuple[SensorState6, FloatArray]:  # fmt: skip
    """``(state, measurement)`` at step ``k`` from the truth ``eta``, ``nu`` and this step's draws ``n`` (19,), ``u`` (4,).

    The measurement is the fault-free :data:`N6_SLOTS` vector (:data:`M6_Z` ...); the biases'
    walks then advance by one step for the next (:func:`shoal.models.sensors6.measure`).
    ``numbers``: ``suite.numbers(dt)``, computed once per run by the caller (or here).
    """
    m = np.zeros(N6_SLOTS)
    st = [state.heading_bias, state.rate_bias[0], state.rate_bias[1], state.rate_bias[2], 1.0 if state.dvl_lock else 0.0]
    ms6.measure(numbers if numbers is not None else suite.numbers(dt), st, eta, nu, k, dt, n, u, m)
    return SensorState6(st[0], (st[1], st[2], st[3]), st[4] != 0.0), m
