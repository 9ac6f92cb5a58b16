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
from functools import cached_property
from typing import Final

from shoal.errors import ScenarioError
from shoal.models import fossen6 as f6
from shoal.models import remus_fdi as rf

__all__ = [
    "ACTUATORS",
    "FAULT_KINDS",
    "FdiSpec",
    "FdiState",
    "RemusFault",
    "fault_numbers",
    "fdi_step",
    "numbers",
    "set_numbers",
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

    @cached_property
    def params(self) -> rf.FdiParams:
        """The FDI as numbers (:class:`shoal.models.remus_fdi.FdiParams`), the threshold in rad."""
        model = {"computed": rf.FDI_COMPUTED, "model": rf.FDI_MODEL, "none": rf.FDI_NONE}[self.model]
        return rf.FdiParams(model, math.radians(self.threshold_deg), self.persistence, self.speed_threshold,
                            self.speed_filter, self.arm_time, self.delay)  # fmt: skip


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
    """Advance one vehicle's FDI by one step (in place, :func:`shoal.models.remus_fdi.fdi_update`); ``limits`` = (fin
    limit rad, rpm limit, fin tc s, rpm tc s)."""
    if st.isolated is not None or spec.model == "none":
        return
    new = rf.fdi_update(spec.params, numbers(st), t, dt, measured, commanded, surge, rpm_per_speed, *limits,
                        -1 if fault is None else fault.index, math.inf if fault is None else fault.onset)  # fmt: skip
    set_numbers(st, new)


def numbers(st: FdiState) -> rf.FdiNumbers:
    """``st`` as :data:`shoal.models.remus_fdi.FdiNumbers`."""
    iso = rf.NOT_ISOLATED if st.isolated is None else ACTUATORS.index(st.isolated)
    e, h = st.expected, st.high_for
    return (e[0], e[1], e[2], st.speed_residual, h[0], h[1], h[2], iso, st.isolated_at)


def set_numbers(st: FdiState, new: rf.FdiNumbers | tuple[float, ...]) -> None:
    """Write :data:`shoal.models.remus_fdi.FdiNumbers` ``new`` into ``st``."""
    st.expected = [new[0], new[1], new[2]]
    st.speed_residual, st.high_for = new[3], (new[4], new[5], new[6])
    if int(new[7]) != rf.NOT_ISOLATED:
        st.isolated, st.isolated_at = ACTUATORS[int(new[7])], new[8]
