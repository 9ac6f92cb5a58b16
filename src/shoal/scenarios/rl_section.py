"""The ``[rl]`` section of a scenario: what a learning agent acts on, observes and is rewarded for.

Keys (docs/rl.md has the full reference)::

    [rl]
    action = "residual"          # | "force": added to the scheme's command, or in place of it
    scheme = "semi_desired"      # the scheme whose controller runs (default: the scenario's first)
    case = ""                    # the case (default: the only one)
    action_scale = [20.0, 20.0, 5.0]   # N, N, N m: an action of 1 is this force (per DOF)
    observation = ["state", "error", "neighbours"]   # | "estimate", "formation_error", "time"
    episode_length = 20.0        # s (default: the scenario's t_final)
    steps_per_action = 1         # integration steps per env step
    collision_radius = 0.0       # m; 0: from the catalog vehicles' length (half of it)

    [rl.reward]
    formation = 1.0              # weight of the formation error |eta_xy - (leader + sigma)_xy|
    effort = 1e-7                # weight of |tau|^2 (the commanded force)
    divergence = 100.0           # penalty when the run diverges (the episode then ends)
    collision = 10.0             # penalty per vehicle closer than two radii to another

    [rl.randomize]               # drawn per episode from the episode's seed
    position = 0.0               # m: uniform +- on every initial x, y
    heading = 0.0                # rad: uniform +- on every initial heading
    fault_onset = []             # [lo, hi] s: every actuator fault's onset
    fault_severity = []          # [lo, hi]: every actuator fault's severity
    loss = []                    # [lo, hi]: the network's default loss probability
    current_speed = []           # [lo, hi] m/s: a constant current's speed
    current_direction = []       # [lo, hi] rad: its direction

Every value error names its dotted key (``rl.reward.effort``, ``rl.observation[1]``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from shoal.scenarios.validation import validation_to_error

#: What an agent may observe, and what each item is.
OBSERVABLE = {
    "state": "own pose and body velocity (eta, nu), true (refused where sensing is on)",
    "estimate": "own pose and velocity as the vehicle's navigation has them (sensing on), else the true ones",
    "error": "pose and rate errors to the desired trajectory of the scheme (eta - z1d, eta_dot - z1d_dot)",
    "formation_error": "pose error to the formation point (eta - leader - sigma)",
    "neighbours": "what each in-neighbour's last message said, relative to the own value, and its age (s)",
    "time": "the fraction of the episode done",
}

#: Quantities a vehicle cannot know (refused with a message that says so).
UNKNOWABLE = {
    "fault": "the true fault is plant truth; a vehicle knows only what its FDI reports",
    "true_fault": "the true fault is plant truth; a vehicle knows only what its FDI reports",
    "fault_severity": "the true fault is plant truth; a vehicle knows only what its FDI reports",
    "current": "the true current is not measured by the vehicle",
}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _range(v: list[float], what: str) -> list[float]:
    if v and (len(v) != 2 or v[0] > v[1]):
        raise ValueError(f"{what} must be [] (not drawn) or [low, high] with low <= high, got {v}")
    return v


class RewardSection(_Strict):
    """``[rl.reward]``: the weights of the reward's terms (finite, >= 0)."""

    formation: float = Field(1.0, ge=0, description="weight of the formation position error (m)")
    effort: float = Field(1e-7, ge=0, description="weight of the squared commanded force (N^2)")
    divergence: float = Field(100.0, ge=0, description="penalty when the run diverges")
    collision: float = Field(10.0, ge=0, description="penalty per vehicle inside another's collision distance")


class RandomizeSection(_Strict):
    """``[rl.randomize]``: what is drawn per episode (uniform), from the episode's seed."""

    position: float = Field(0.0, ge=0, description="m: +- on every initial x and y")
    heading: float = Field(0.0, ge=0, description="rad: +- on every initial heading")
    fault_onset: list[float] = Field(default_factory=list, description="[lo, hi] s: every actuator fault's onset")
    fault_severity: list[float] = Field(default_factory=list, description="[lo, hi]: every actuator fault's severity")
    loss: list[float] = Field(default_factory=list, description="[lo, hi]: the network's default loss probability")
    current_speed: list[float] = Field(default_factory=list, description="[lo, hi] m/s: a constant current's speed")
    current_direction: list[float] = Field(default_factory=list, description="[lo, hi] rad: its direction")

    @field_validator("fault_onset", "fault_severity", "loss", "current_speed", "current_direction")
    @classmethod
    def _ranges(cls, v: list[float]) -> list[float]:
        return _range(v, "a range")


class RlSection(_Strict):
    """``[rl]``: the learning task of the scenario (docs/rl.md); a scenario without one gets the default task."""

    action: Literal["residual", "force"] = Field("residual", description="residual: added to the scheme's command")
    scheme: str | None = Field(None, description="the scheme whose controller runs (default: the first)")
    case: str | None = Field(None, description="the case (default: the only one)")
    action_scale: list[float] = Field(default_factory=lambda: [20.0, 20.0, 5.0], min_length=1)
    observation: list[str] = Field(default_factory=lambda: ["state", "error", "neighbours"], min_length=1)
    episode_length: float | None = Field(None, gt=0, description="s (default: the scenario's t_final)")
    steps_per_action: int = Field(1, ge=1, description="integration steps per env step")
    collision_radius: float = Field(0.0, ge=0, description="m; 0: half the catalog vehicles' length")
    reward: RewardSection = Field(default_factory=RewardSection)
    randomize: RandomizeSection = Field(default_factory=RandomizeSection)

    @field_validator("action_scale")
    @classmethod
    def _scale(cls, v: list[float]) -> list[float]:
        if any(x <= 0 for x in v):
            raise ValueError(f"every action scale must be > 0 (N or N m per unit action), got {v}")
        return v

    @field_validator("observation")
    @classmethod
    def _items(cls, v: list[str]) -> list[str]:
        for item in v:
            if item in UNKNOWABLE:
                raise ValueError(f"{item!r} cannot be observed: {UNKNOWABLE[item]}")
            if item not in OBSERVABLE:
                raise ValueError(f"unknown observation {item!r}; the observations are {', '.join(OBSERVABLE)}")
        if len(set(v)) != len(v):
            raise ValueError(f"an observation is listed twice: {v}")
        return v


def validated_section(data: Mapping[str, Any], source: str) -> RlSection:
    """``data`` (an ``[rl]`` table, options over it) as an :class:`RlSection`; a bad key or value is refused naming it
    (``rl.reward.effort``)."""
    try:
        return RlSection.model_validate(dict(data))
    except ValidationError as exc:
        raise validation_to_error(exc, source, "rl", RlSection) from None
