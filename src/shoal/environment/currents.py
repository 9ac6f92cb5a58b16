"""Ocean-current fields in the earth frame {U} (NED; Fossen 2011, ch. 10).

A current field answers one question: what is the earth-frame current velocity
``(V_x, V_y)`` (m/s) at time ``t`` (s) and position ``(x, y, z)`` (m, ``z`` depth, positive
down)?  Its direction ``beta_c`` is the direction the water flows *towards*, measured from
the x (north) axis, so ``V_x = V_c cos(beta_c)`` and ``V_y = V_c sin(beta_c)`` (Fossen 2011,
eq. 10.8 with ``w_c = 0`` in the horizontal plane).

Fields
------
* :class:`ConstantCurrent` -- ``V_c`` and ``beta_c`` fixed.
* :class:`ShearCurrent` -- linear shear with depth, ``V_c(z) = max(0, V_0 + s z)``.
* :class:`ExpressionCurrent` -- ``V_x`` and ``V_y`` as safe expressions of ``t, x, y, z``
  (parsed by :mod:`shoal.math.expr`; nothing is passed to ``eval``).
* :class:`GaussMarkovSeries` -- speed and direction sampled on a step grid from the
  first-order Gauss-Markov process of Fossen (2011, eq. 10.9)::

      V_dot + mu V = w,      V_min <= V_mean + V <= V_max

  (and the same for the direction).  The process itself is the pure step function
  :func:`gauss_markov_step`; :func:`sample_gauss_markov` runs it with seeded draws.

Discretisation.  The step is the exact discretisation of the linear part: with
``a = exp(-mu dt)`` the deviation obeys ``V_{k+1} = a V_k + sigma sqrt(1 - a^2) n_k``,
``n_k ~ N(0, 1)``, where ``sigma`` is the stationary standard deviation of the deviation
(white-noise intensity ``q = 2 mu sigma^2``).  This keeps the statistics of the current
independent of the step size, unlike the Euler step of Fossen's MSS toolbox.  The
saturation is applied to the full value after every step (Fossen's saturating integrator).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shoal.blocks.contract import KernelRecord
from shoal.blocks.ports import STEP, BlockInfo, Port, Signals, State
from shoal.errors import ExpressionError, ScenarioError
from shoal.math.expr import Expression
from shoal.models import current as current_model
from shoal.models import draws

FloatArray = NDArray[np.float64]

#: Variables an :class:`ExpressionCurrent` may use.
FIELD_VARIABLES = ("t", "x", "y", "z")

#: Spawn key of the current's stream of draws (see :func:`gauss_markov_noise`; :mod:`shoal.models.draws`).
STREAM_CURRENT = draws.STREAM_CURRENT


class CurrentField(Protocol):
    """Anything that gives the earth-frame current velocity."""

    def velocity(self, t: ArrayLike, x: ArrayLike, y: ArrayLike, z: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        """Return ``(V_x, V_y)`` (m/s), broadcast over the shapes of the arguments."""
        ...


def current_info(name: str, parameters: tuple[str, ...], signals: Signals, *, reads_pose: bool = False) -> BlockInfo:
    """A current block: output ``current``, the earth-frame water velocity (one component per position)."""
    pos = signals.position_index
    out = Port("current", (len(pos),), tuple(signals.pose_rate_units[k] for k in pos), "earth", False, "water velocity")
    ins = (signals.pose("eta", "where the vehicle is"),) if reads_pose else ()
    return BlockInfo(name, "current", parameters=parameters, inputs=ins, outputs=(out,))


def _shape(*args: ArrayLike) -> tuple[int, ...]:
    return np.broadcast_shapes(*(np.shape(a) for a in args))


def _check_finite(value: float, key: str, hint: str) -> None:
    if not np.isfinite(value):
        raise ScenarioError(f"must be a finite number, got {value!r}; {hint}", key=key)


@dataclass(frozen=True)
class ConstantCurrent:
    """A uniform, steady current.

    Parameters
    ----------
    speed
        ``V_c >= 0`` (m/s).
    direction
        ``beta_c`` (rad), the direction the water flows towards, from the x axis.
    """

    speed: float = 0.0
    direction: float = 0.0

    def block_info(self, signals: Signals) -> BlockInfo:
        """Output ``current`` (:func:`current_info`); no inputs."""
        return current_info("ConstantCurrent", ("speed", "direction"), signals)

    def __post_init__(self) -> None:
        _check_finite(self.speed, "current.speed", "give the current speed in m/s")
        _check_finite(self.direction, "current.direction", "give the direction in rad")
        if self.speed < 0:
            raise ScenarioError(f"must be >= 0 m/s, got {self.speed}; use direction to reverse it", key="current.speed")

    def velocity(self, t: ArrayLike, x: ArrayLike, y: ArrayLike, z: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        shape = _shape(t, x, y, z)
        cx, cy = current_model.earth_current(self.speed, np.cos(self.direction), np.sin(self.direction))
        return np.full(shape, cx), np.full(shape, cy)

    def kernel_record(self) -> KernelRecord:
        """Feature ``"current.constant"``: values ``speed`` (m/s) and ``direction`` (rad)."""
        return KernelRecord("ConstantCurrent", "current.constant", {"speed": self.speed, "direction": self.direction})


@dataclass(frozen=True)
class ShearCurrent:
    """Linear shear with depth: ``V_c(z) = max(0, surface_speed + shear * z)``, fixed direction.

    Parameters
    ----------
    surface_speed
        Speed at ``z = 0`` (m/s).
    shear
        ``dV_c/dz`` (1/s); negative for a current that weakens with depth.
    direction
        ``beta_c`` (rad).

    Notes
    -----
    A sheared current is not irrotational in 3-D; in the horizontal-plane model each vehicle
    sees the (uniform) current of its own depth, which is what the relative-velocity plant
    of :mod:`shoal.environment.relative` assumes.
    """

    surface_speed: float = 0.0
    shear: float = 0.0
    direction: float = 0.0

    def block_info(self, signals: Signals) -> BlockInfo:
        """Output ``current`` (:func:`current_info`) at each vehicle's depth (a parameter); no inputs."""
        return current_info("ShearCurrent", ("surface_speed", "shear", "direction"), signals)

    def __post_init__(self) -> None:
        _check_finite(self.surface_speed, "current.surface_speed", "give the surface speed in m/s")
        _check_finite(self.shear, "current.shear", "give dV/dz in 1/s")
        _check_finite(self.direction, "current.direction", "give the direction in rad")
        if self.surface_speed < 0:
            raise ScenarioError(f"must be >= 0 m/s, got {self.surface_speed}", key="current.surface_speed")

    def velocity(self, t: ArrayLike, x: ArrayLike, y: ArrayLike, z: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        shape = _shape(t, x, y, z)
        speed = current_model.shear_speed(self.surface_speed, self.shear, np.broadcast_to(np.asarray(z, dtype=float), shape))
        vx, vy = current_model.earth_current(speed, np.cos(self.direction), np.sin(self.direction))
        return vx, vy

    def kernel_record(self) -> KernelRecord:
        """Feature ``"current.shear"``: values ``surface_speed`` (m/s), ``shear`` (1/s) and ``direction`` (rad)."""
        values = {"surface_speed": self.surface_speed, "shear": self.shear, "direction": self.direction}
        return KernelRecord("ShearCurrent", "current.shear", values)


@dataclass(frozen=True)
class ExpressionCurrent:
    """A current field given by two safe expressions of ``t, x, y, z``.

    Examples
    --------
    >>> f = ExpressionCurrent("0.2 + 0.05*sin(t/60)", "0.01*x")
    >>> vx, vy = f.velocity(0.0, 10.0, 0.0)
    >>> float(vx), float(vy)
    (0.2, 0.1)
    """

    vx: str = "0"
    vy: str = "0"
    _ex: tuple[Expression, Expression] = field(init=False, repr=False, compare=False)

    def block_info(self, signals: Signals) -> BlockInfo:
        """Output ``current`` (:func:`current_info`); reads the vehicle's pose (``x``, ``y``)."""
        return current_info("ExpressionCurrent", ("vx", "vy"), signals, reads_pose=True)

    def __post_init__(self) -> None:
        parsed = []
        for key, text in (("current.vx", self.vx), ("current.vy", self.vy)):
            try:
                parsed.append(Expression(text, FIELD_VARIABLES))
            except ExpressionError as exc:
                raise ScenarioError(str(exc), key=key) from None
        object.__setattr__(self, "_ex", (parsed[0], parsed[1]))

    def velocity(self, t: ArrayLike, x: ArrayLike, y: ArrayLike, z: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        shape = _shape(t, x, y, z)
        env = {k: np.broadcast_to(np.asarray(v, dtype=float), shape) for k, v in zip(FIELD_VARIABLES, (t, x, y, z), strict=True)}
        return self._ex[0].evaluate(**env), self._ex[1].evaluate(**env)

    def kernel_record(self) -> KernelRecord:
        """Feature ``"current.expression"``: values ``vx``, ``vy`` (the expressions' text)."""
        return KernelRecord("ExpressionCurrent", "current.expression", {"vx": self.vx, "vy": self.vy})


# --------------------------------------------------------------------------- Gauss-Markov


@dataclass(frozen=True)
class GaussMarkovSpeedDirection:
    """The speed and direction keys of a Gauss-Markov current and their defaults, in one place: the fields of
    :class:`GaussMarkovParams` and the first of :class:`~shoal.environment.currents3d.GaussMarkovCurrent3D`
    (no checks here: each of the two checks its own)."""

    mean_speed: float = 0.2
    speed_sigma: float = 0.05
    speed_mu: float = 1.0 / 600.0
    speed_min: float = 0.0
    speed_max: float = 0.5
    mean_direction: float = 0.0
    direction_sigma: float = float(np.deg2rad(5.0))
    direction_mu: float = 1.0 / 600.0
    direction_min: float = -np.pi
    direction_max: float = np.pi


@dataclass(frozen=True)
class GaussMarkovParams(GaussMarkovSpeedDirection):
    """Parameters of the slowly varying current (Fossen 2011, eq. 10.9, speed and direction).

    Parameters
    ----------
    mean_speed, speed_sigma, speed_mu, speed_min, speed_max
        Mean speed (m/s), stationary standard deviation of the deviation (m/s), inverse time
        constant ``mu >= 0`` (1/s), and the saturation limits (m/s).  ``mu = 0`` is a random
        walk (then ``speed_sigma`` is the standard deviation of the increment over 1 s).
    mean_direction, direction_sigma, direction_mu, direction_min, direction_max
        The same for the direction ``beta_c`` (rad).

    Defaults: a 0.2 m/s mean current varying by about 0.05 m/s over ten minutes, its
    direction by about 5 degrees -- a calm coastal current (orders of magnitude as in
    Fossen 2011, sec. 10.3; the user sets the site's numbers); the fields and defaults are
    :class:`GaussMarkovSpeedDirection`'s.
    """

    def block_info(self, signals: Signals) -> BlockInfo:
        """Output ``current`` (:func:`current_info`); speed and direction as discrete state, one draw per step."""
        info = current_info("GaussMarkovCurrent", ("mean_speed", "speed_sigma", "speed_mu", "speed_min", "speed_max",
                                                   "mean_direction", "direction_sigma", "direction_mu", "direction_min",
                                                   "direction_max"), signals)  # fmt: skip
        state = (State("speed_direction", 2, "V_c and beta_c"),)
        return BlockInfo(info.name, info.kind, info.parameters, discrete_state=state, outputs=info.outputs, period=STEP,
                         features=frozenset({"random"}), description="Gauss-Markov process (Fossen 2011, eq. 10.9)")  # fmt: skip

    def __post_init__(self) -> None:
        for name in (
            "mean_speed",
            "speed_sigma",
            "speed_mu",
            "speed_min",
            "speed_max",
            "mean_direction",
            "direction_sigma",
            "direction_mu",
            "direction_min",
            "direction_max",
        ):
            _check_finite(float(getattr(self, name)), f"current.{name}", "give a finite number")
        for name in ("speed_sigma", "speed_mu", "direction_sigma", "direction_mu", "speed_min"):
            if getattr(self, name) < 0:
                raise ScenarioError(f"must be >= 0, got {getattr(self, name)}", key=f"current.{name}")
        if not self.speed_min <= self.mean_speed <= self.speed_max:
            raise ScenarioError(
                f"the mean speed {self.mean_speed} must lie within [speed_min, speed_max] = [{self.speed_min}, {self.speed_max}]",
                key="current.mean_speed",
            )
        if not self.direction_min <= self.mean_direction <= self.direction_max:
            raise ScenarioError(
                f"the mean direction {self.mean_direction} must lie within [direction_min, direction_max]",
                key="current.mean_direction",
            )

    def as_arrays(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(mean, sigma, mu, lower, upper)``, each of shape (2,) for (speed, direction)."""
        return (
            np.array([self.mean_speed, self.mean_direction]),
            np.array([self.speed_sigma, self.direction_sigma]),
            np.array([self.speed_mu, self.direction_mu]),
            np.array([self.speed_min, self.direction_min]),
            np.array([self.speed_max, self.direction_max]),
        )

    def kernel_record(self) -> KernelRecord:
        """Feature ``"current.gauss_markov"`` (:func:`shoal.models.draws.gauss_markov_series`).

        Values: ``mean``, ``sigma``, ``mu``, ``lower``, ``upper``, each (2,) for (speed, direction).
        """
        keys = ("mean", "sigma", "mu", "lower", "upper")
        return KernelRecord("GaussMarkovParams", "current.gauss_markov", dict(zip(keys, self.as_arrays(), strict=True)))

    def sample(self, seed: int, dt: float, n_steps: int) -> GaussMarkovSeries:
        """The current of a run: ``n_steps`` steps of ``dt`` from the seeded draws (:func:`sample_gauss_markov`)."""
        return sample_gauss_markov(self, seed, dt, n_steps)


def gauss_markov_init(params: GaussMarkovParams) -> FloatArray:
    """Initial state ``[V_c, beta_c]``: the means."""
    return np.array([params.mean_speed, params.mean_direction])


def gauss_markov_step(params: GaussMarkovParams, state: FloatArray, noise: FloatArray, dt: float) -> FloatArray:
    """One exact step of the saturated Gauss-Markov process.

    Parameters
    ----------
    params
        The process.
    state
        ``[..., 2]``: current speed and direction.
    noise
        ``[..., 2]`` standard normal draws for this step.
    dt
        Step (s).

    Returns
    -------
    The new state ``[..., 2]`` (a new array; the input is not modified).
    """
    mean, sigma, mu, lower, upper = params.as_arrays()
    a = np.exp(-mu * dt)
    # stationary form for mu > 0; for mu = 0 (random walk) sqrt(1 - a^2) -> 0, use sigma sqrt(dt)
    spread = np.where(mu > 0.0, sigma * np.sqrt(np.maximum(0.0, 1.0 - a * a)), sigma * np.sqrt(dt))
    new = mean + a * (np.asarray(state, dtype=float) - mean) + spread * np.asarray(noise, dtype=float)
    return np.clip(new, lower, upper)


def gauss_markov_noise(seed: int, n_steps: int) -> FloatArray:
    """Seeded standard normal draws ``(n_steps, 2)`` for :func:`gauss_markov_step`.

    The draws come from ``numpy.random.SeedSequence(seed, spawn_key=(STREAM_CURRENT,))``
    (no global generator): the same seed gives the same current whatever else draws.
    """
    if n_steps < 0:
        raise ScenarioError(f"must be >= 0, got {n_steps}", key="current.n_steps")
    return draws.gauss_markov_noise(seed, n_steps)


@dataclass(frozen=True)
class GaussMarkovSeries:
    """A Gauss-Markov current sampled on the grid ``t_k = k dt`` (spatially uniform).

    ``velocity(t, ...)`` holds the sample of step ``floor(t / dt)`` (zero-order hold, the
    value the engine's step sees); times past the end hold the last sample.
    """

    dt: float
    speed: FloatArray
    direction: FloatArray

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ScenarioError(f"must be a step > 0 s, got {self.dt}", key="current.dt")
        s = np.array(self.speed, dtype=float)
        d = np.array(self.direction, dtype=float)
        if s.shape != d.shape or s.ndim != 1 or s.size == 0:
            raise ScenarioError("speed and direction must be 1-D arrays of the same length", key="current")
        s.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "speed", s)
        object.__setattr__(self, "direction", d)

    def index(self, t: ArrayLike) -> NDArray[np.int64]:
        """Grid index of time(s) ``t``."""
        k = np.floor(np.asarray(t, dtype=float) / self.dt + 1e-9).astype(np.int64)
        return np.clip(k, 0, self.speed.size - 1)

    def velocity(self, t: ArrayLike, x: ArrayLike, y: ArrayLike, z: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        shape = _shape(t, x, y, z)
        k = np.broadcast_to(self.index(t), shape)
        s, d = self.speed[k], self.direction[k]
        return s * np.cos(d), s * np.sin(d)


def sample_gauss_markov(params: GaussMarkovParams, seed: int, dt: float, n_steps: int) -> GaussMarkovSeries:
    """Run :func:`gauss_markov_step` ``n_steps`` times from the means with seeded draws."""
    if not (np.isfinite(dt) and dt > 0):
        raise ScenarioError(f"must be a step > 0 s, got {dt}", key="current.dt")
    if n_steps < 0:
        raise ScenarioError(f"must be >= 0, got {n_steps}", key="current.n_steps")
    out = draws.gauss_markov_series(*params.as_arrays(), seed, dt, n_steps)  # gauss_markov_step's arithmetic
    return GaussMarkovSeries(dt=dt, speed=out[:, 0], direction=out[:, 1])
