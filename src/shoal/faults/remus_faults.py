"""Faults of an underactuated REMUS 100 (rudder, stern plane, propeller) and their detection.

Faults (plant truth, applied to the actuator states by :func:`shoal.models.fossen6.remus_step_with_faults`, which
both path-following engines run; :func:`fault_numbers` gives a fault as its numbers):

- ``stuck`` (lock-in-place) of a fin: from the onset the fin stays at ``angle_deg`` if given,
  else at the angle it had at the onset;
- ``hard_over`` of a fin: from the onset the fin is at its limit, with the sign of ``angle_deg``
  (positive if not given);
- ``loe`` (loss of effectiveness) of the propeller: from the onset it acts as a propeller turning
  at ``sqrt(1 - severity)`` of its speed, so its thrust at zero advance ratio (``~ n |n|``) is
  ``1 - severity`` of the nominal one; its shaft (and tachometer) turns as commanded.

FDI (what the vehicle knows), :class:`FdiSpec`:

- ``computed``: residuals against the vehicle's own actuator model. The fins: the measured fin
  angle (the servo's position feedback) against the expected one, the commands passed through the
  nominal first-order fin model with its limits; isolated when ``|residual| > threshold_deg`` for
  ``persistence`` s. The propeller: the surge speed against the steady speed of the measured rpm
  (``rpm / rpm_per_speed``, the speed autopilot's feedforward map), low-pass filtered (time
  constant ``speed_filter`` s), armed ``arm_time`` s after the start (the start from rest and the
  dive are transients); isolated when the filtered residual exceeds ``speed_threshold`` m/s for
  ``persistence`` s;
- ``model``: the thesis' imperfect-FDI model (a delay): the true fault is isolated ``delay`` s
  after its onset;
- ``none``: never isolated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from shoal.errors import ScenarioError
from shoal.models import fossen6 as f6

__all__ = [
    "ACTUATORS",
    "FAULT_KINDS",
    "FdiSpec",
    "FdiState",
    "RemusFault",
    "fault_numbers",
    "fdi_step",
]

#: The actuators of a REMUS 100, in the order of the actuator state.
ACTUATORS: Final = ("rudder", "stern_plane", "propeller")
#: The fault kinds each actuator can have.
FAULT_KINDS: Final = {"rudder": ("stuck", "hard_over"), "stern_plane": ("stuck", "hard_over"), "propeller": ("loe",)}
FDI_MODELS: Final = ("computed", "model", "none")


@dataclass(frozen=True)
class RemusFault:
    """One actuator fault of one vehicle (0-based ``vehicle``)."""

    vehicle: int
    actuator: str
    kind: str
    onset: float
    angle_deg: float | None = None
    severity: float = 0.5

    def __post_init__(self) -> None:
        if self.actuator not in ACTUATORS:
            raise ScenarioError(f"unknown actuator {self.actuator!r}; actuators are {', '.join(ACTUATORS)}", key="actuator")
        kinds = FAULT_KINDS[self.actuator]
        if self.kind not in kinds:
            raise ScenarioError(f"a {self.actuator} fault is one of {', '.join(kinds)}, got {self.kind!r}", key="kind")
        if not (math.isfinite(self.onset) and self.onset >= 0):
            raise ScenarioError(f"must be a time >= 0 s, got {self.onset!r}", key="onset")
        if not 0.0 < self.severity < 1.0:
            raise ScenarioError(f"must be in (0, 1), got {self.severity!r}", key="severity")

    @property
    def index(self) -> int:
        """The actuator's index in the actuator state."""
        return ACTUATORS.index(self.actuator)


@dataclass(frozen=True)
class FdiSpec:
    """The FDI of the fleet (``[path_following.fdi]``); see the module's description."""

    model: str = "computed"
    threshold_deg: float = 1.0
    persistence: float = 1.0
    speed_threshold: float = 0.15
    speed_filter: float = 10.0
    arm_time: float = 100.0
    delay: float = 2.0

    def __post_init__(self) -> None:
        if self.model not in FDI_MODELS:
            raise ScenarioError(f"must be one of {', '.join(FDI_MODELS)}, got {self.model!r}", key="fdi.model")
        for key in ("threshold_deg", "persistence", "speed_threshold", "speed_filter"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise ScenarioError(f"must be positive, got {v!r}", key=f"fdi.{key}")
        for key in ("arm_time", "delay"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise ScenarioError(f"must be >= 0 s, got {v!r}", key=f"fdi.{key}")


@dataclass
class FdiState:
    """One vehicle's FDI: the expected actuators, the filtered speed residual, how long each residual has been high."""

    expected: list[float]
    speed_residual: float = 0.0
    high_for: tuple[float, float, float] = (0.0, 0.0, 0.0)
    isolated: str | None = None
    isolated_at: float = math.nan


def fault_numbers(fault: RemusFault | None) -> tuple[int, int, float, float, float]:
    """``(kind, actuator, onset, held, factor)``: the fault as :func:`shoal.models.fossen6.remus_step_with_faults`
    applies it (the plant's truth, in both engines): its kind (``fossen6.REMUS_*``), the actuator's index, the onset
    (s; inf: none), the stuck angle (rad; nan: the angle at the onset) or the hard-over's sign as a number, and the
    propeller's speed factor ``sqrt(1 - severity)`` (1: none)."""
    if fault is None:
        return f6.REMUS_NO_FAULT, 0, math.inf, math.nan, 1.0
    kind = {"stuck": f6.REMUS_STUCK, "hard_over": f6.REMUS_HARD_OVER, "loe": f6.REMUS_LOE}[fault.kind]
    held = math.nan
    if fault.kind == "hard_over":
        held = fault.angle_deg if fault.angle_deg is not None else 1.0
    elif fault.kind == "stuck" and fault.angle_deg is not None:
        held = math.radians(fault.angle_deg)
    factor = math.sqrt(1.0 - fault.severity) if fault.kind == "loe" else 1.0
    return kind, fault.index, fault.onset, held, factor


def _first_order(x: float, cmd: float, limit: float, tc: float, dt: float) -> float:
    # the plant's actuator model (fossen6.remus_actuator_rates, Fossen's scheme): from the saturated state
    x = min(max(x, -limit), limit)
    return x + dt * (cmd - x) / tc


def fdi_step(
    spec: FdiSpec,
    st: FdiState,
    t: float,
    dt: float,
    measured: tuple[float, float, float],
    commanded: tuple[float, float, float],
    surge: float,
    rpm_per_speed: float,
    limits: tuple[float, float, float, float],
    fault: RemusFault | None,
) -> None:
    """Advance one vehicle's FDI by one step (in place); ``limits`` = (fin limit rad, rpm limit, fin tc s, rpm tc s)."""
    if st.isolated is not None or spec.model == "none":
        return
    if spec.model == "model":
        if fault is not None and t >= fault.onset + spec.delay:
            st.isolated, st.isolated_at = fault.actuator, t
        return
    d_max, n_max, t_d, t_n = limits
    # the expected actuators after this step's commands, then the residuals of the measured ones
    st.expected = [
        _first_order(st.expected[0], commanded[0], d_max, t_d, dt),
        _first_order(st.expected[1], commanded[1], d_max, t_d, dt),
        _first_order(st.expected[2], commanded[2], n_max, t_n, dt),
    ]
    res = [abs(measured[j] - st.expected[j]) for j in (0, 1)]
    a = dt / spec.speed_filter
    steady = measured[2] / rpm_per_speed
    st.speed_residual += a * ((steady - surge) - st.speed_residual)
    speed_high = t >= spec.arm_time and st.speed_residual > spec.speed_threshold
    high = [r > math.radians(spec.threshold_deg) for r in res] + [speed_high]
    st.high_for = tuple(h + dt if flag else 0.0 for h, flag in zip(st.high_for, high, strict=True))  # type: ignore[assignment]
    for j, h in enumerate(st.high_for):
        if h >= spec.persistence:
            st.isolated, st.isolated_at = ACTUATORS[j], t
            return
