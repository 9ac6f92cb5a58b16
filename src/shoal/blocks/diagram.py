"""One agent's closed loop as data: blocks, wires between their ports, the leader and the network channels.

An :class:`AgentDiagram` holds the declarations (:class:`~shoal.blocks.ports.BlockInfo`) of the
blocks of one agent, the wires from an output port to an input port, the leader (the virtual
leader's block, shared by every agent) and the network channels between agents (what an
agent sends to its neighbours and where it receives their disagreement).  Every agent of a
fleet has the same diagram; the values differ per agent.  The diagram is immutable: :meth:`add`,
:meth:`connect` and :meth:`add_channel` return a new one (as Drake's ``DiagramBuilder``, checked
when built: :meth:`validate`).

Validation (:meth:`AgentDiagram.validate`) checks, with a one-line
:class:`~shoal.errors.DiagramError` naming the block and port otherwise:

- every input port is connected exactly once (by a wire or a channel), unless optional;
- the shapes, units and frames at both ends of every wire and channel agree;
- every discrete period is a positive whole number of integration steps, and a block that
  runs once per step (or at a period) has a fixed step to run on.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

from shoal.blocks.ports import STEP, BlockInfo, Period, Port
from shoal.errors import DiagramError

__all__ = ["AgentDiagram", "Endpoint", "NetworkChannel", "Wire"]

#: relative tolerance of "a whole number of steps" (periods are read from decimal text: 1.2 / 0.01)
_PERIOD_RTOL = 1e-9


@dataclass(frozen=True)
class Endpoint:
    """A port of a block in a diagram: ``Block.port``."""

    block: str
    port: str

    @staticmethod
    def parse(value: str | Endpoint) -> Endpoint:
        """``"Block.port"`` (or an :class:`Endpoint`) as an :class:`Endpoint`."""
        if isinstance(value, Endpoint):
            return value
        block, sep, port = str(value).rpartition(".")
        if not sep or not block or not port:
            raise DiagramError(f"{value!r} names no port; write 'Block.port' (e.g. 'FleetModel.eta')")
        return Endpoint(block, port)

    def __str__(self) -> str:
        return f"{self.block}.{self.port}"


@dataclass(frozen=True)
class Wire:
    """A connection from an output port to an input port of the same agent."""

    src: Endpoint
    dst: Endpoint


@dataclass(frozen=True)
class NetworkChannel:
    """A channel between agents: every agent sends ``send``; each receives the disagreement at ``receive``.

    Parameters
    ----------
    name
        The channel's name (the sending block's channel name, e.g. ``"z1d"``).
    send
        The output port whose value an agent sends to its neighbours.
    receive
        The input port the disagreement ``sum_j a_ij (w_i - w_j) + a_i0 (w_i - w_0)`` arrives at.
    leader
        The leader's output that is ``w_0`` (``None``: zero).
    period
        How often a packet is sent: ``None`` continuous (the ideal exchange), :data:`STEP`
        every step, or seconds.
    via
        What carries it (``"ideal"`` or the network's block name).
    """

    name: str
    send: Endpoint
    receive: Endpoint
    leader: Endpoint | None = None
    period: Period = None
    via: str = "ideal"

    def describe(self) -> str:
        """``channel z1d (ConsensusDSC.w_z1d -> ConsensusDSC.e_z1d)``."""
        return f"channel {self.name} ({self.send} -> {self.receive})"


def _period_text(period: Period) -> str:
    if period is None:
        return "continuous"
    if period == STEP:
        return "every step"
    return f"every {period:g} s"


@dataclass(frozen=True)
class AgentDiagram:
    """The blocks of one agent, their wires, the leader and the channels between agents.

    Parameters
    ----------
    blocks
        The declarations, in evaluation-independent order (names unique).
    wires
        Output-to-input connections within the agent.
    channels
        The network channels between agents (:class:`NetworkChannel`).
    leader
        The name of the leader's block (a block of ``blocks``, shared by every agent).
    network
        The declaration of the network the channels go through (``None``: the ideal exchange).
    step
        The integration step (s); ``None`` for an adaptive integrator.
    name
        What the diagram is of (``"thesis/3.7.2 semi_desired"``), for messages and the text.
    """

    blocks: tuple[BlockInfo, ...] = ()
    wires: tuple[Wire, ...] = ()
    channels: tuple[NetworkChannel, ...] = ()
    leader: str | None = None
    network: BlockInfo | None = None
    step: float | None = None
    name: str = ""

    # ------------------------------------------------------------------ building
    def _with(self, **changes: object) -> AgentDiagram:
        """A copy with ``changes`` (:func:`dataclasses.replace` at a fraction of its cost: a diagram is built step by step)."""
        new = object.__new__(AgentDiagram)
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        return new

    def add(self, info: BlockInfo, *, leader: bool = False) -> AgentDiagram:
        """The diagram with one more block (``leader``: it is the virtual leader's)."""
        if any(b.name == info.name for b in self.blocks):
            raise DiagramError(f"block {info.name}: the diagram has a block of that name already; give it another "
                               "with info.named(...)", block=info.name)  # fmt: skip
        return self._with(blocks=(*self.blocks, info), leader=info.name if leader else self.leader)

    def block(self, name: str) -> BlockInfo:
        """The block ``name``; a :class:`~shoal.errors.DiagramError` listing the blocks if there is none."""
        for b in self.blocks:
            if b.name == name:
                return b
        have = ", ".join(b.name for b in self.blocks) or "none"
        raise DiagramError(f"the diagram has no block {name!r} (its blocks: {have})", block=name)

    def has_block(self, name: str) -> bool:
        """True when the diagram has a block ``name``."""
        return any(b.name == name for b in self.blocks)

    def connect(self, src: str | Endpoint, dst: str | Endpoint) -> AgentDiagram:
        """The diagram with a wire from output ``src`` to input ``dst`` (``"Block.port"``).

        The ports must exist (checked here); shapes and units are checked by :meth:`validate`.
        """
        s, d = Endpoint.parse(src), Endpoint.parse(dst)
        self.block(s.block).output(s.port)
        self.block(d.block).input(d.port)
        return self._with(wires=(*self.wires, Wire(s, d)))

    def add_channel(
        self,
        name: str,
        send: str | Endpoint,
        receive: str | Endpoint,
        leader: str | Endpoint | None = None,
        period: Period = None,
        via: str = "ideal",
    ) -> AgentDiagram:
        """The diagram with a network channel between agents (see :class:`NetworkChannel`)."""
        s, r = Endpoint.parse(send), Endpoint.parse(receive)
        lead = None if leader is None else Endpoint.parse(leader)
        self.block(s.block).output(s.port)
        self.block(r.block).input(r.port)
        if lead is not None:
            self.block(lead.block).output(lead.port)
        return self._with(channels=(*self.channels, NetworkChannel(name, s, r, lead, period, via)))

    # ------------------------------------------------------------------ queries
    def port(self, end: Endpoint, side: str) -> Port:
        """The :class:`~shoal.blocks.ports.Port` at ``end`` (``side``: ``"input"`` or ``"output"``)."""
        b = self.block(end.block)
        return b.input(end.port) if side == "input" else b.output(end.port)

    def feeds(self, block: str, port: str) -> list[str]:
        """What feeds input ``block.port``: ``"Src.port"`` of each wire, ``"channel NAME"`` of each channel."""
        return self._fed().get(Endpoint(block, port), [])

    def inputs(self) -> Iterator[tuple[BlockInfo, Port]]:
        """Every input port of every block."""
        for b in self.blocks:
            for p in b.inputs:
                yield b, p

    # ------------------------------------------------------------------ validation
    def _fed(self) -> dict[Endpoint, list[str]]:
        fed: dict[Endpoint, list[str]] = {}
        for w in self.wires:
            fed.setdefault(w.dst, []).append(str(w.src))
        for c in self.channels:
            fed.setdefault(c.receive, []).append(f"channel {c.name}")
        return fed

    def validate(self) -> AgentDiagram:
        """Check the diagram (module docstring); return it, or raise a one-line :class:`~shoal.errors.DiagramError`."""
        fed = self._fed()
        for b, p in self.inputs():
            self._check_input(b, p, fed.get(Endpoint(b.name, p.name), []))
        for w in self.wires:
            self._check_pair(self.port(w.src, "output"), w.dst, str(w.src), "is wired to")
        for c in self.channels:
            sent = self.port(c.send, "output")
            self._check_pair(sent, c.receive, str(c.send), f"receives {c.describe()}, sent from")
            if c.leader is not None:
                self._check_pair(self.port(c.leader, "output"), c.receive, str(c.leader),
                                 f"receives {c.describe()}, whose leader value is")  # fmt: skip
            self._check_period(c.period, f"block {c.receive.block}: input port '{c.receive.port}' receives {c.describe()}",
                               c.receive.block, c.receive.port)  # fmt: skip
        for b in self.blocks:
            self._check_period(b.period, f"block {b.name}", b.name, None)
        return self

    def _check_input(self, b: BlockInfo, p: Port, fed: list[str]) -> None:
        head = f"block {b.name}: input port '{p.name}' {p.describe()}"
        if not fed and not p.optional:
            raise DiagramError(f"{head} is not connected; wire an output to it (diagram.connect('Block.port', "
                               f"'{b.name}.{p.name}'))", block=b.name, port=p.name)  # fmt: skip
        if len(fed) > 1:
            raise DiagramError(f"{head} is connected {len(fed)} times (from {', '.join(fed)}); keep one",
                               block=b.name, port=p.name)  # fmt: skip

    def _check_pair(self, src: Port, dst: Endpoint, src_name: str, verb: str) -> None:
        port = self.port(dst, "input")
        why = port.mismatch(src)
        if why is not None:
            raise DiagramError(
                f"block {dst.block}: input port '{port.name}' {port.describe()} {verb} {src_name} {src.describe()}: {why}",
                block=dst.block,
                port=port.name,
            )

    def _check_period(self, period: Period, head: str, block: str, port: str | None) -> None:
        if period is None:
            return
        if period == STEP:
            if self.step is None:
                raise DiagramError(f"{head}: runs once per integration step, which an adaptive integrator does not have; "
                                   "use a fixed-step integrator (rk4)", block=block, port=port)  # fmt: skip
            return
        if isinstance(period, bool) or not isinstance(period, int | float):
            raise DiagramError(f"{head}: period {period!r}; give None (continuous), 'step' or a number of seconds",
                               block=block, port=port)  # fmt: skip
        p = float(period)
        if not (math.isfinite(p) and p > 0):
            raise DiagramError(f"{head}: period {p:g} s; a sample period must be a finite number of seconds > 0",
                               block=block, port=port)  # fmt: skip
        if self.step is None:
            raise DiagramError(f"{head}: period {p:g} s needs a fixed-step integrator (sample times lie on the step grid)",
                               block=block, port=port)  # fmt: skip
        k = p / self.step
        if abs(k - round(k)) > _PERIOD_RTOL * max(1.0, k) or round(k) < 1:
            raise DiagramError(
                f"{head}: period {p:g} s is not a whole number of integration steps of {self.step:g} s ({k:.6g} steps); "
                "give a period that is a multiple of the step",
                block=block,
                port=port,
            )

    # ------------------------------------------------------------------ text
    def to_text(self) -> str:
        """Blocks (ports with shape and unit, state, period, features), wires and channels as plain text."""
        step = "adaptive step" if self.step is None else f"step {self.step:g} s"
        lines = [f"agent diagram {self.name}".rstrip() + f": {len(self.blocks)} blocks, {len(self.wires)} wires, "
                 f"{len(self.channels)} channels, {step}"]  # fmt: skip
        for b in self.blocks:
            role = " (leader, shared by every agent)" if b.name == self.leader else ""
            when = _period_text(b.period) + (", switches at events" if "events" in b.features else "")
            lines.append(f"block {b.name} [{b.kind}]{role}: {when}")
            if b.parameters:
                lines.append(f"  parameters: {', '.join(b.parameters)}")
            for label, states in (("continuous state", b.continuous_state), ("discrete state", b.discrete_state)):
                if states:
                    lines.append(f"  {label}: " + ", ".join(f"{s.name} ({s.size})" for s in states))
            if b.features:
                lines.append(f"  features: {', '.join(sorted(b.features))}")
            for p in b.inputs:
                fed = ", ".join(self.feeds(b.name, p.name)) or ("(unconnected, optional)" if p.optional else "(unconnected)")
                lines.append(f"  in  {p.name} {p.describe()} <- {fed}")
            for p in b.outputs:
                lines.append(f"  out {p.name} {p.describe()}")
        lines.append("wires")
        lines += [f"  {w.src} -> {w.dst}" for w in self.wires]
        lines.append("channels" + ("" if self.channels else " (none)"))
        for c in self.channels:
            lead = f", leader {c.leader}" if c.leader is not None else ", leader 0"
            lines.append(f"  {c.name}: {c.send} -> [{c.via}] -> {c.receive}{lead}, {_period_text(c.period)}")
        if self.network is not None:
            n = self.network
            lines.append(
                f"network {n.name} [{n.kind}]: {_period_text(n.period)}" + (f" ({n.description})" if n.description else "")
            )
            if n.parameters:
                lines.append(f"  parameters: {', '.join(n.parameters)}")
            if n.discrete_state:
                lines.append("  discrete state: " + ", ".join(f"{s.name} ({s.size})" for s in n.discrete_state))
        return "\n".join(lines) + "\n"

    def to_mermaid(self) -> str:
        """A Mermaid ``flowchart`` of the diagram (blocks as nodes, wires solid, channels dotted)."""
        ids = {b.name: f"b{k}" for k, b in enumerate(self.blocks)}
        lines = ["flowchart LR"]
        for b in self.blocks:
            shape = ("([", "])") if b.name == self.leader else ("[", "]")
            lines.append(f'  {ids[b.name]}{shape[0]}"{b.name}<br/>{b.kind}, {_period_text(b.period)}"{shape[1]}')
        for w in self.wires:
            label = f"{w.src.port} → {w.dst.port}" if w.src.port != w.dst.port else w.src.port
            lines.append(f'  {ids[w.src.block]} -- "{label}" --> {ids[w.dst.block]}')
        for c in self.channels:
            lines.append(f'  {ids[c.send.block]} -. "{c.name} via {c.via}" .-> {ids[c.receive.block]}')
            if c.leader is not None:
                lines.append(f'  {ids[c.leader.block]} -. "{c.leader.port} (w0 of {c.name})" .-> {ids[c.receive.block]}')
        return "\n".join(lines) + "\n"
