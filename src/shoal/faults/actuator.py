"""Plant-side actuator faults of Table 2.2.

For actuator j of agent i with commanded input u_c and delivered u_a:

* loss of effectiveness (``loe``): ``u_a = k(t) u_c`` for t >= t_F, with a
  constant ``k = 1 - severity`` or a time-varying ``k(t)`` (an expression of
  t) clipped to ``[min_effectiveness, 1]``;
* ``float``: ``u_a = 0`` for t >= t_F;
* lock-in-place (``lock``): ``u_a = u_c(t_F)`` for t >= t_F;
* hard-over (``hard_over``): ``u_a = u_max`` (or ``u_min``) for t >= t_F,
  which needs actuator limits.

Frame.  Eq. (4.1.1) applies the effectiveness to the earth-frame input
``tau_eta``; physical thrusters act in the body frame.  ``frame="body"``
(default) applies the fault to the body-frame surge force, sway force and
yaw moment; ``frame="earth"`` reproduces eq. (4.1.1) literally,
``tau_applied = R^T (I - F) R tau``.  With the same severity on all three
actuators (every thesis experiment) the two coincide because
``R^T (f I) R = f I``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord, declared_record
from shoal.blocks.ports import BlockInfo, Signals, State
from shoal.errors import ScenarioError
from shoal.math.expr import Expression
from shoal.math.rotation import body_to_earth, earth_to_body

FloatArray = NDArray[np.float64]

FaultKind = Literal["loe", "float", "lock", "hard_over"]
FaultFrame = Literal["body", "earth"]
ACTUATOR_NAMES = ("surge", "sway", "yaw")


@dataclass(frozen=True)
class ActuatorFault:
    """One fault on one or more actuators of one agent.

    Parameters
    ----------
    agent
        1-based agent id.
    actuators
        0-based actuator indices (0 surge, 1 sway, 2 yaw).
    kind
        ``loe``, ``float``, ``lock`` or ``hard_over``.
    onset
        Fault time t_F (s).
    severity
        LOE: fraction of effectiveness lost, ``0 <= severity < 1``.
    effectiveness
        LOE: optional time-varying effectiveness k(t) (expression of t); overrides severity.
    min_effectiveness
        Lower clip of k(t) (the epsilon_i of Table 2.2).
    hard_over
        ``"max"`` or ``"min"`` limit for a hard-over fault.
    """

    agent: int
    actuators: tuple[int, ...]
    kind: FaultKind
    onset: float
    severity: float = 0.0
    effectiveness: Expression | None = None
    min_effectiveness: float = 0.01
    hard_over: Literal["max", "min"] = "max"

    def __post_init__(self) -> None:
        if self.kind == "loe" and self.effectiveness is None and not 0.0 <= self.severity < 1.0:
            raise ScenarioError(
                f"agent {self.agent}: loss-of-effectiveness severity must be in [0, 1), got {self.severity}; "
                "1 would be a total loss (use kind = 'float')"
            )
        if not 0.0 < self.min_effectiveness <= 1.0:
            raise ScenarioError(f"agent {self.agent}: min_effectiveness must be in (0, 1], got {self.min_effectiveness}")
        if not np.isfinite(self.onset) or self.onset < 0:
            raise ScenarioError(f"agent {self.agent}: fault onset must be a time >= 0, got {self.onset}")
        if not self.actuators or any(a not in (0, 1, 2) for a in self.actuators):
            raise ScenarioError(f"agent {self.agent}: actuators must be among surge, sway, yaw")

    def kernel_record(self) -> KernelRecord:
        """Feature ``"fault.<kind>"`` (``"fault.loe"``, ``"fault.float"``, ``"fault.lock"``,
        ``"fault.hard_over"``; ``"fault.loe_effectiveness"`` for a loss of effectiveness given as an
        expression of time): values ``agent`` (1-based), ``actuators`` (0-based), ``onset``,
        ``severity``, ``effectiveness`` (the expression or None), ``min_effectiveness``, ``hard_over``."""
        varying = self.kind == "loe" and self.effectiveness is not None
        return KernelRecord(
            "ActuatorFault",
            "fault.loe_effectiveness" if varying else f"fault.{self.kind}",
            {
                "agent": self.agent,
                "actuators": self.actuators,
                "onset": self.onset,
                "severity": self.severity,
                "effectiveness": self.effectiveness,
                "min_effectiveness": self.min_effectiveness,
                "hard_over": self.hard_over,
            },
        )


@dataclass(frozen=True)
class ActuatorLimits:
    """Actuator limits (N, 3) for saturation and hard-over; ``None`` means unlimited."""

    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        lo = np.asarray(self.lower, dtype=float)
        hi = np.asarray(self.upper, dtype=float)
        if lo.shape != hi.shape or lo.ndim != 2 or lo.shape[1] != 3:
            raise ScenarioError("actuator limits must be (N, 3) arrays for lower and upper")
        if np.any(lo >= hi):
            raise ScenarioError("every actuator lower limit must be below its upper limit")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)


@dataclass(frozen=True)
class FaultyActuators:
    """The plant's actuator stage: commanded body thrust in, delivered thrust out.

    Immutable: the value held by a lock-in-place fault is captured at the
    fault's onset by :meth:`at_event`, which returns a new stage.
    """

    n_agents: int
    faults: tuple[ActuatorFault, ...] = ()
    frame: FaultFrame = "body"
    limits: ActuatorLimits | None = None
    held: FloatArray | None = field(default=None, repr=False)

    def block_info(self, signals: Signals) -> BlockInfo:
        """The actuator stage: commanded body thrust in, delivered thrust out; the Table 2.2 modes as discrete state.

        Discrete state per actuator: ``mode`` (healthy, ``loe``, ``float``, ``lock`` or
        ``hard_over``, switched at the fault onsets: feature ``"events"``) and ``held`` (the
        value a lock-in-place fault captured at its onset).  With ``frame = "earth"`` it also
        reads the heading (input ``eta``).
        """
        ins = [signals.force("tau_cmd", "commanded body thrust")]
        if self.frame == "earth":
            ins.append(signals.pose("eta", "pose (the heading turns earth-frame faults into body thrust)"))
        features = {f"fault.{k}" for k in sorted({f.kind for f in self.faults})}
        if self.faults:
            features.add("events")
        if self.limits is not None:
            features.add("saturation")
        return BlockInfo(
            "FaultyActuators",
            "actuators",
            parameters=("faults", "frame", "limits"),
            discrete_state=(
                State("mode", signals.dof, "Table 2.2 mode per actuator: healthy, loe, float, lock, hard_over"),
                State("held", signals.dof, "value held by a lock-in-place fault"),
            ),
            inputs=tuple(ins),
            outputs=(signals.force("tau", "delivered body thrust"),),
            features=frozenset(features),
            description=f"{len(self.faults)} faults, {self.frame} frame",
        )

    def __post_init__(self) -> None:
        for f in self.faults:
            if not 1 <= f.agent <= self.n_agents:
                raise ScenarioError(f"fault on agent {f.agent}, but agents are 1..{self.n_agents}")
            if f.kind == "hard_over" and self.limits is None:
                raise ScenarioError(f"agent {f.agent}: a hard-over fault needs actuator limits ([fault_model] limits)")
        if self.limits is not None and self.limits.lower.shape != (self.n_agents, 3):
            raise ScenarioError(f"actuator limits must have one row per agent ({self.n_agents})")

    def event_times(self) -> list[float]:
        """Times at which the stage changes (fault onsets), sorted."""
        return sorted({f.onset for f in self.faults})

    def at_event(self, t: float, tau_cmd: FloatArray) -> FaultyActuators:
        """Capture the commanded values of lock-in-place faults that start at ``t``."""
        held = np.full((self.n_agents, 3), np.nan) if self.held is None else self.held.copy()
        changed = False
        for f in self.faults:
            if f.kind == "lock" and abs(f.onset - t) < 1e-9:
                for a in f.actuators:
                    held[f.agent - 1, a] = tau_cmd[f.agent - 1, a]
                changed = True
        return replace(self, held=held) if changed else self

    def fault_events(self) -> tuple[dict[str, object], ...]:
        """The faults as plain records (``agent``, ``actuators``, ``kind``, ``onset``, ``severity``,
        ``effectiveness`` as text or None, ``min_effectiveness``): what a run's results carry about them."""
        return tuple(
            {
                "agent": int(f.agent),
                "actuators": tuple(int(a) for a in f.actuators),
                "kind": str(f.kind),
                "onset": float(f.onset),
                "severity": float(f.severity),
                "effectiveness": None if f.effectiveness is None else f.effectiveness.text,
                "min_effectiveness": float(f.min_effectiveness),
            }
            for f in self.faults
        )

    def effectiveness(self, t: float) -> FloatArray:
        """LOE effectiveness k (N, 3) at time t (1 where healthy)."""
        k = np.ones((self.n_agents, 3))
        for f in self.faults:
            if f.kind != "loe" or t < f.onset:
                continue
            if f.effectiveness is not None:
                val = float(np.clip(f.effectiveness.evaluate(t=t), f.min_effectiveness, 1.0))
            else:
                val = 1.0 - f.severity
            for a in f.actuators:
                k[f.agent - 1, a] *= val
        return k

    def __call__(self, t: float, tau: FloatArray, eta: FloatArray | None = None) -> FloatArray:
        """Delivered body thrust for commanded body thrust ``tau`` (N, 3)."""
        k = self.effectiveness(t)
        if self.frame == "earth":
            if eta is None:  # pragma: no cover - the simulator always passes eta
                raise ValueError("earth-frame faults need the vehicle headings")
            psi = eta[:, 2]
            out = earth_to_body(psi, k * body_to_earth(psi, tau))
        else:
            out = k * tau
        if self.limits is not None:
            out = np.clip(out, self.limits.lower, self.limits.upper)
        for f in self.faults:
            if t < f.onset or f.kind == "loe":
                continue
            i = f.agent - 1
            for a in f.actuators:
                if f.kind == "float":
                    out[i, a] = 0.0
                elif f.kind == "lock":
                    held = np.nan if self.held is None else self.held[i, a]
                    out[i, a] = tau[i, a] if np.isnan(held) else held
                else:
                    assert self.limits is not None
                    out[i, a] = self.limits.upper[i, a] if f.hard_over == "max" else self.limits.lower[i, a]
        return out

    def kernel_record(self) -> KernelRecord:
        """Feature ``"actuators.faulty"``: values ``n_agents``, ``frame``, ``lower`` and ``upper`` (the
        limits, (N, 3), or None), ``held`` (the lock-in-place values, (N, 3), or None), ``faults`` (the
        faults' records) and ``events`` (the fault onsets)."""
        lim = self.limits
        return KernelRecord(
            "FaultyActuators",
            "actuators.faulty",
            {
                "n_agents": self.n_agents,
                "frame": self.frame,
                "lower": None if lim is None else lim.lower,
                "upper": None if lim is None else lim.upper,
                "held": self.held,
                "faults": tuple(declared_record(f) for f in self.faults),
                "events": tuple(self.event_times()),
            },
        )


def parse_actuators(value: str | Sequence[str]) -> tuple[int, ...]:
    """``"all"``, ``"surge"`` or a list of names -> 0-based indices."""
    names = ACTUATOR_NAMES if value == "all" else ([value] if isinstance(value, str) else list(value))
    out = []
    for n in names:
        if n not in ACTUATOR_NAMES:
            raise ScenarioError(f"unknown actuator {n!r}; use surge, sway, yaw or 'all'")
        out.append(ACTUATOR_NAMES.index(n))
    return tuple(out)
