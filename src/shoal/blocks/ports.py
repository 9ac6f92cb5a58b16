"""Ports, state and the declaration of a block: what every block of the closed loop says about itself.

A block (the vehicle model, the uncertainty, a current, the actuators, a controller, the
leader, a network channel, the sensors, the navigation filter, the FDI) declares

- its **parameters** (frozen data, by name),
- its **continuous state** (integrated by the engine) and **discrete state** (updated at
  sample times or events), each a name and a size per agent,
- its **input and output ports** (:class:`Port`: name, shape, units, frame),
- its **sample period** (``None``: continuous, evaluated at every stage of the integrator;
  :data:`STEP`: once per integration step; a number: every that many seconds),
- the **features** an engine may refuse it by (``"events"``, ``"adaptive_step"``,
  ``"centralized"``, the feature of its :class:`~shoal.blocks.contract.KernelRecord`, ...),
- the **channels** it exchanges with its neighbours (:class:`ChannelPort`: an output port it
  sends, the input port that receives the disagreement, the leader's value ``w_0``).

The declaration is a :class:`BlockInfo`, returned by a block's method
``block_info(self, signals: Signals) -> BlockInfo``.  ``signals`` (:class:`Signals`) is the
vehicle model's signal space: the number of degrees of freedom and the names and units of
pose, velocity and force, so a port whose shape depends on the DOF is written in terms of
it and a model of another DOF count gives other port shapes with no edit.  A user block
written to the :class:`~shoal.blocks.contract.KernelSpec` contract gets a declaration
derived from its spec (:func:`kernel_spec_info`); :func:`block_info_of` gives the
declaration of any block.  Blocks are wired into an agent diagram by
:mod:`shoal.blocks.diagram`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Literal, cast, get_args

from shoal.blocks.contract import ChannelLeader, KernelSpec, kernel_record_of
from shoal.errors import DiagramError

__all__ = [
    "ANY_UNIT",
    "STEP",
    "BlockInfo",
    "ChannelPort",
    "Period",
    "Port",
    "Signals",
    "State",
    "block_info_of",
    "controller_info",
    "kernel_spec_info",
    "rate_unit",
]

#: A unit that agrees with every unit (a user block's channel whose quantity shoal cannot know).
ANY_UNIT = "*"

#: The period of a block that runs once per integration step, whatever the step is.
STEP: Literal["step"] = "step"

#: A block's sample period: ``None`` (continuous), :data:`STEP` or seconds.
Period = float | Literal["step"] | None

Frame = Literal["earth", "body"]


def rate_unit(unit: str) -> str:
    """The unit of the time derivative: ``m`` -> ``m/s``, ``m/s`` -> ``m/s2``, ``rad/s`` -> ``rad/s2``."""
    if unit == ANY_UNIT:
        return ANY_UNIT
    if unit.endswith("/s"):
        return unit + "2"
    if unit.endswith("/s2"):
        return unit[:-1] + "3"
    return f"{unit}/s" if unit else "1/s"


def _units_text(units: tuple[str, ...]) -> str:
    return ",".join(units) if units else "-"


@dataclass(frozen=True)
class Port:
    """One input or output port of a block, per agent.

    Parameters
    ----------
    name
        The port's name within its block (an identifier).
    shape
        Shape of the value of one agent, e.g. ``(3,)`` for a 3-DOF pose, ``(1,)`` for a flag.
    units
        One unit per component of the last axis (``("m", "m", "rad")``), or one unit for
        every component; :data:`ANY_UNIT` agrees with every unit.
    frame
        ``"earth"``, ``"body"`` or ``None`` (no frame, or a frame-free quantity).
    optional
        An input that may stay unconnected (it then reads zero): a current, a disturbance.
    description
        What the port carries, for the diagram's text.
    """

    name: str
    shape: tuple[int, ...]
    units: tuple[str, ...]
    frame: Frame | None = None
    optional: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise DiagramError(f"port {self.name!r}: a port name must be an identifier (letters, digits, _)", port=self.name)
        shape = self.shape if type(self.shape) is tuple else tuple(self.shape)
        if any(type(k) is not int or k < 0 for k in shape):
            shape = tuple(int(k) for k in shape)
            if any(k < 0 for k in shape):
                raise DiagramError(f"port {self.name!r}: shape {shape} has a negative size", port=self.name)
        units = (self.units,) if isinstance(self.units, str) else self.units if type(self.units) is tuple else tuple(self.units)
        width = shape[-1] if shape else 1
        if len(units) == 1 and width != 1:
            units = units * width
        if len(units) != width:
            raise DiagramError(
                f"port {self.name!r}: {len(units)} units ({_units_text(units)}) for shape {shape}; give one unit per "
                "component or one for all",
                port=self.name,
            )
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "units", units)

    @property
    def size(self) -> int:
        """Number of components per agent."""
        n = 1
        for k in self.shape:
            n *= k
        return n

    def describe(self) -> str:
        """``(3,) m,m,rad earth``: shape, units and frame as one short text."""
        text = f"{self.shape} {_units_text(self.units)}"
        return f"{text} {self.frame}" if self.frame else text

    def mismatch(self, other: Port) -> str | None:
        """Why a value of port ``other`` cannot feed this port (shape, units or frame), or None when it can."""
        if self.shape == other.shape and self.units == other.units and self.frame == other.frame:
            return None
        if self.shape != other.shape:
            return "the shapes differ"
        bad = [k for k, (a, b) in enumerate(zip(self.units, other.units, strict=True)) if ANY_UNIT not in (a, b) and a != b]
        if bad:
            k = bad[0]
            return f"the units differ (component {k}: {other.units[k]} into {self.units[k]})"
        if self.frame is not None and other.frame is not None and self.frame != other.frame:
            return f"the frames differ ({other.frame} into {self.frame})"
        return None


@dataclass(frozen=True)
class State:
    """A block's state variable: name and number of components per agent."""

    name: str
    size: int
    description: str = ""


@dataclass(frozen=True)
class ChannelPort:
    """A channel a block exchanges with its neighbours over the communication graph.

    The block *sends* the value of its output port ``send``; the network delivers the
    disagreement ``e_i = sum_j a_ij (w_i - w_j) + a_i0 (w_i - w_0)`` to its input port
    ``receive``, with ``w_0`` the leader's position, velocity, acceleration or zero (``leader``).
    """

    name: str
    send: str
    receive: str
    leader: ChannelLeader = "p"


@dataclass(frozen=True)
class BlockInfo:
    """The declaration of one block of an agent's closed loop.

    Parameters
    ----------
    name
        The block's name in a diagram (its class name by default, e.g. ``"ConsensusDSC"``).
    kind
        What role it plays: ``"vehicle"``, ``"uncertainty"``, ``"current"``, ``"actuators"``,
        ``"law"``, ``"ftc"``, ``"reference"``, ``"network"``, ``"sensors"``, ``"navigation"``,
        ``"fdi"``, ``"block"``.
    parameters
        Names of its frozen parameters.
    continuous_state, discrete_state
        Its state variables (:class:`State`), per agent.
    inputs, outputs
        Its ports (:class:`Port`).
    period
        ``None`` continuous; :data:`STEP` once per integration step; seconds otherwise.
    features
        What an engine must implement to run it (an engine refuses a block by these, never
        by its class).
    channels
        The channels it exchanges with its neighbours (:class:`ChannelPort`).
    description
        One line on what it does.
    """

    name: str
    kind: str
    parameters: tuple[str, ...] = ()
    continuous_state: tuple[State, ...] = ()
    discrete_state: tuple[State, ...] = ()
    inputs: tuple[Port, ...] = ()
    outputs: tuple[Port, ...] = ()
    period: Period = None
    features: frozenset[str] = field(default_factory=frozenset)
    channels: tuple[ChannelPort, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name:
            raise DiagramError("a block needs a name")
        for side, ports in (("input", self.inputs), ("output", self.outputs)):
            seen: set[str] = set()
            for p in ports:
                if p.name in seen:
                    raise DiagramError(f"block {self.name}: two {side} ports named {p.name!r}; rename one",
                                       block=self.name, port=p.name)  # fmt: skip
                seen.add(p.name)
        for ch in self.channels:
            self.output(ch.send)
            self.input(ch.receive)
        object.__setattr__(self, "features", frozenset(self.features))

    def _find(self, ports: tuple[Port, ...], name: str, side: str) -> Port:
        for p in ports:
            if p.name == name:
                return p
        have = ", ".join(p.name for p in ports) or "none"
        raise DiagramError(f"block {self.name}: no {side} port {name!r} (its {side} ports: {have})", block=self.name, port=name)

    def input(self, name: str) -> Port:
        """The input port ``name``; a :class:`~shoal.errors.DiagramError` listing the ports if there is none."""
        return self._find(self.inputs, name, "input")

    def output(self, name: str) -> Port:
        """The output port ``name``; a :class:`~shoal.errors.DiagramError` listing the ports if there is none."""
        return self._find(self.outputs, name, "output")

    def named(self, name: str) -> BlockInfo:
        """The same declaration under another name (two blocks of one class in a diagram)."""
        return replace(self, name=name)

    def with_period(self, period: Period) -> BlockInfo:
        """The same declaration with another sample period."""
        return replace(self, period=period)

    def with_features(self, features: Iterable[str]) -> BlockInfo:
        """The same declaration with more features."""
        return replace(self, features=self.features | frozenset(features))


def _generic_names(prefix: str, dof: int) -> tuple[str, ...]:
    return tuple(f"{prefix}{k}" for k in range(dof))


@dataclass(frozen=True)
class Signals:
    """The signal space of a vehicle model: its DOF and the names and units of pose, velocity and force.

    Made from the model by :meth:`from_model` (a model declares ``dof`` and, optionally,
    ``pose_names``, ``pose_units``, ``velocity_names``, ``velocity_units``, ``force_names``,
    ``force_units``; a model that declares no units gets :data:`ANY_UNIT`).  The port
    helpers (:meth:`pose`, :meth:`velocity`, ...) give ports of the model's shape.
    """

    pose_names: tuple[str, ...]
    pose_units: tuple[str, ...]
    velocity_names: tuple[str, ...]
    velocity_units: tuple[str, ...]
    force_names: tuple[str, ...]
    force_units: tuple[str, ...]

    def __post_init__(self) -> None:
        dof = len(self.pose_names)
        for name in ("pose_units", "velocity_names", "velocity_units", "force_names", "force_units"):
            if len(getattr(self, name)) != dof:
                raise DiagramError(f"the vehicle model's {name} has {len(getattr(self, name))} entries for {dof} DOF")

    @staticmethod
    def generic(dof: int) -> Signals:
        """Names ``q0..``, ``v0..``, ``f0..`` and units that agree with anything, for a model that declares none."""
        anyu = (ANY_UNIT,) * dof
        return Signals(_generic_names("q", dof), anyu, _generic_names("v", dof), anyu, _generic_names("f", dof), anyu)

    @staticmethod
    def from_model(model: Any) -> Signals:
        """The signal space of a vehicle model (``FleetModel`` or any object with ``dof``)."""
        dof = int(model.dof)
        base = Signals.generic(dof)

        def get(name: str) -> tuple[str, ...]:
            value = getattr(model, name, None)
            return tuple(str(v) for v in value) if value is not None else getattr(base, name)

        names = ("pose_names", "pose_units", "velocity_names", "velocity_units", "force_names", "force_units")
        return Signals(*(get(n) for n in names))

    @property
    def dof(self) -> int:
        """Degrees of freedom."""
        return len(self.pose_names)

    @cached_property
    def pose_rate_units(self) -> tuple[str, ...]:
        """Units of the earth-frame pose rate (``m/s, m/s, rad/s``)."""
        return tuple(rate_unit(u) for u in self.pose_units)

    @cached_property
    def pose_accel_units(self) -> tuple[str, ...]:
        """Units of the earth-frame pose acceleration (``m/s2, m/s2, rad/s2``)."""
        return tuple(rate_unit(rate_unit(u)) for u in self.pose_units)

    @cached_property
    def position_index(self) -> tuple[int, ...]:
        """The pose components that are positions (unit ``m``; all of them if the model declares no units)."""
        idx = tuple(k for k, u in enumerate(self.pose_units) if u == "m")
        return idx or tuple(range(self.dof))

    @cached_property
    def heading_index(self) -> tuple[int, ...]:
        """The pose components that are angles (unit ``rad``)."""
        return tuple(k for k, u in enumerate(self.pose_units) if u == "rad")

    def pose(self, name: str, description: str = "", *, optional: bool = False) -> Port:
        """An earth-frame pose port, ``(dof,)``."""
        return Port(name, (self.dof,), self.pose_units, "earth", optional, description)

    def pose_rate(self, name: str, description: str = "", *, optional: bool = False) -> Port:
        """An earth-frame pose-rate port, ``(dof,)``."""
        return Port(name, (self.dof,), self.pose_rate_units, "earth", optional, description)

    def pose_accel(self, name: str, description: str = "", *, optional: bool = False) -> Port:
        """An earth-frame acceleration port, ``(dof,)``."""
        return Port(name, (self.dof,), self.pose_accel_units, "earth", optional, description)

    def velocity(self, name: str, description: str = "", *, optional: bool = False) -> Port:
        """A body-frame velocity port, ``(dof,)``."""
        return Port(name, (self.dof,), self.velocity_units, "body", optional, description)

    def force(self, name: str, description: str = "", *, optional: bool = False, frame: Frame = "body") -> Port:
        """A force port (body frame unless ``frame``), ``(dof,)``."""
        return Port(name, (self.dof,), self.force_units, frame, optional, description)

    def per_dof(self, name: str, unit: str = "1", description: str = "") -> Port:
        """A frame-free port with one number per DOF (a severity estimate per actuator)."""
        return Port(name, (self.dof,), (unit,), None, False, description)

    def leader(self, which: ChannelLeader, name: str) -> Port:
        """The port of the leader's ``p``, ``v`` or ``a`` (``zero``: a pose-shaped port of any unit)."""
        if which == "p":
            return self.pose(name)
        if which == "v":
            return self.pose_rate(name)
        if which == "a":
            return self.pose_accel(name)
        return Port(name, (self.dof,), (ANY_UNIT,), "earth")

    def leader_inputs(self) -> tuple[Port, ...]:
        """The three leader inputs every law of the :class:`~shoal.blocks.contract.Controller` protocol reads."""
        return (
            self.pose("leader_p", "leader position"),
            self.pose_rate("leader_v", "leader velocity"),
            self.pose_accel("leader_a", "leader acceleration"),
        )

    def law_outputs(self) -> tuple[Port, ...]:
        """The outputs of a controller (:class:`~shoal.blocks.contract.ControlOutput`)."""
        return (
            self.force("tau", "commanded body thrust"),
            self.pose("z1d", "desired trajectory"),
            self.pose_rate("z1d_dot", "desired trajectory rate"),
            self.pose_accel("u", "earth-frame command (acceleration)"),
            self.pose_rate("S2", "second error surface"),
        )


def controller_info(
    name: str,
    signals: Signals,
    *,
    n_states: int,
    kind: str = "law",
    parameters: Sequence[str] = (),
    channels: Sequence[tuple[str, str, Port]] = (),
    leader: bool = True,
    features: Iterable[str] = (),
    description: str = "",
) -> BlockInfo:
    """The declaration of a controller: own pose and velocity in, the :class:`ControlOutput` out.

    Parameters
    ----------
    channels
        ``(channel name, leader: "p", "v", "a" or "zero", port of the value sent)``: each gives an output ``w_<name>``
        and an input ``e_<name>`` (the disagreement) of the sent value's shape and units.
    leader
        Whether the law reads the leader's position, velocity and acceleration directly
        (``leader_p``, ``leader_v``, ``leader_a``; a law that hears the leader only through its
        channels has none).
    """
    ins = [signals.pose("eta", "own pose (estimate where sensing is on)"), signals.velocity("nu", "own body velocity")]
    outs = list(signals.law_outputs())
    if leader:
        ins.extend(signals.leader_inputs())
    decls = []
    for ch, lead, port in channels:
        if lead not in get_args(ChannelLeader):
            raise DiagramError(f"block {name}: channel {ch} has leader {lead!r}; use 'p', 'v', 'a' or 'zero'", block=name)
        outs.append(replace(port, name=f"w_{ch}", description=f"value sent on channel {ch}", optional=False))
        ins.append(replace(port, name=f"e_{ch}", description=f"disagreement of channel {ch}", optional=False))
        decls.append(ChannelPort(ch, f"w_{ch}", f"e_{ch}", cast(ChannelLeader, lead)))
    return BlockInfo(
        name,
        kind,
        parameters=tuple(parameters),
        continuous_state=(State("xc", n_states, "controller state"),) if n_states else (),
        inputs=tuple(ins),
        outputs=tuple(outs),
        features=frozenset(features),
        channels=tuple(decls),
        description=description,
    )


def kernel_spec_info(spec: KernelSpec, name: str, signals: Signals) -> BlockInfo:
    """The declaration of a user block from its :class:`~shoal.blocks.contract.KernelSpec`.

    Inputs: ``eta``, ``nu``, ``leader_p``, ``leader_v``, ``leader_a`` and one ``e_channel<k>`` per
    channel (the disagreement, with the units of the leader value of its channel: pose for
    ``"p"``, pose rate for ``"v"``, acceleration for ``"a"``, any unit for ``"zero"``);
    outputs: the :class:`~shoal.blocks.contract.ControlOutput` fields and one ``w_channel<k>``
    per channel; continuous state ``xc`` (``n_states``); parameters: the fields of ``params``.
    """
    from shoal.blocks.contract import channel_name

    fields = getattr(type(spec.params), "_fields", ())
    chans = [(channel_name(k), ch.leader, signals.leader(ch.leader, "w")) for k, ch in enumerate(spec.channels)]
    return controller_info(
        name,
        signals,
        n_states=spec.n_states,
        kind="block",
        parameters=tuple(fields),
        channels=chans,
        features=("kernel_spec",),
        description=f"user block (step {getattr(spec.step, '__qualname__', spec.step)!s})",
    )


def block_info_of(block: Any, signals: Signals, name: str | None = None) -> BlockInfo:
    """The declaration of any block: its ``block_info(signals)``, else one derived from its contract.

    A block with ``block_info`` gives its own; a :class:`~shoal.blocks.contract.CompiledBlock`
    (``kernel_spec()``) gets :func:`kernel_spec_info`; any other controller (``control`` and
    ``n_states``) gets :func:`controller_info` with no channels (the channels it reads, if any,
    are hidden in its code: give it a ``block_info`` to show them).  The feature of the block's
    :class:`~shoal.blocks.contract.KernelRecord`, where it has one, is added to its features.

    Raises
    ------
    shoal.errors.DiagramError
        The object declares no ports and is no controller.
    """
    label = name or type(block).__name__
    fn = getattr(block, "block_info", None)
    if callable(fn):
        info = fn(signals)
        if not isinstance(info, BlockInfo):
            raise DiagramError(f"block {label}: block_info returned {type(info).__name__}, not a BlockInfo", block=label)
    elif callable(getattr(block, "kernel_spec", None)):
        info = kernel_spec_info(block.kernel_spec(), label, signals)
    elif callable(getattr(block, "control", None)) and hasattr(block, "n_states"):
        info = controller_info(label, signals, n_states=int(block.n_states), kind="block", description="controller")
    else:
        raise DiagramError(
            f"block {label}: declares no ports; give it a method block_info(self, signals) -> BlockInfo (docs/blocks.md)",
            block=label,
        )
    if name is not None and info.name != name:
        info = info.named(name)
    record = kernel_record_of(block)
    return info.with_features((record.feature,)) if record is not None else info
