"""The ``[network]`` section of a scenario: what each agent receives, and when.

Keys (docs/network.md has the full reference)::

    [network]
    model = "acoustic"          # "ideal" (default: instant, lossless, continuous) | "acoustic"
    delay = 0.5                 # s, fixed part
    sound_speed = 1500.0        # m/s, range-dependent delay (0: off)
    bit_rate = 500.0            # bit/s   } packet duration packet_bits / bit_rate
    packet_bits = 256           # bit     }
    jitter = 0.1                # s, uniform extra delay per packet
    loss = 0.1                  # probability
    loss_model = "bernoulli"    # | "gilbert-elliott" (burst_length) | "range" (range_reliable, range)
    range = 2000.0              # m, hard cutoff
    broadcast_period = 1.0      # s (0: every integration step)
    tdma_slot = 0.0             # s (0: no TDMA)
    quantization_bits = 0
    hold = "zoh"                # | "extrapolate"
    seed = 0

    [[network.links]]           # per-link overrides: from (0 = leader) -> to
    from = 1
    to = 2
    loss = 0.4

    [[network.topology]]        # a schedule of graphs
    t = 30.0
    edges = [[1, 2], [2, 3]]
    pinned = [1]
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoal.errors import ScenarioError
from shoal.network.params import LinkParams, NetworkError, NetworkParams, TopologyEntry


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class LinkKeys(_Strict):
    """The per-link keys (in ``[network]`` as defaults, in ``[[network.links]]`` as overrides)."""

    delay: float | None = Field(None, description="Fixed delay (s)")
    sound_speed: float | None = Field(None, description="Speed of sound for the range-dependent delay (m/s); 0 off")
    bit_rate: float | None = Field(None, description="Modem bit rate (bit/s)")
    packet_bits: float | None = Field(None, description="Packet length (bit)")
    jitter: float | None = Field(None, description="Uniform extra delay per packet, upper end (s)")
    loss: float | None = Field(None, description="Packet-loss probability")
    loss_model: Literal["bernoulli", "gilbert-elliott", "range"] | None = None
    burst_length: float | None = Field(None, description="Gilbert-Elliott mean burst length (packets)")
    range: float | None = Field(None, description="Hard range cutoff (m)")
    range_reliable: float | None = Field(None, description="'range' loss model: loss = `loss` up to here (m)")
    quantization_bits: int | None = Field(None, description="Bits per transmitted number (0: off)")
    quantization_span: float | None = Field(None, description="Quantizer half-range")

    def link_changes(self) -> dict[str, object]:
        """The keys that were given, as :class:`LinkParams` fields."""
        return {k: v for k, v in self.model_dump().items() if v is not None and k in LinkParams.__dataclass_fields__}


class LinkOverride(LinkKeys):
    """``[[network.links]]``: parameters of one directed link."""

    sender: int = Field(alias="from", description="Sending agent (1-based), 0 for the virtual leader")
    receiver: int = Field(alias="to", description="Receiving agent (1-based)")


class TopologyStep(_Strict):
    """``[[network.topology]]``: the graph in force from time ``t`` on."""

    t: float = Field(description="Start time (s)")
    edges: list[list[float]] = Field(description="[[from, to(, weight)], ...] 1-based")
    pinned: list[int] = Field(default_factory=list, description="Agents that hear the leader")
    undirected: bool = True
    weight: float = Field(1.0, gt=0)
    pinning_weight: float = Field(1.0, gt=0)


class NetworkSection(LinkKeys):
    """``[network]``: the communication network (``model = "ideal"`` by default: today's exchange)."""

    model: Literal["ideal", "acoustic"] = "ideal"
    broadcast_period: float = Field(0.0, description="Seconds between a sender's packets (0: every step)")
    tdma_slot: float = Field(0.0, description="TDMA slot (s); 0 = no TDMA")
    tdma_leader_slot: bool = Field(True, description="The virtual leader takes slot 0 of the TDMA cycle")
    hold: Literal["zoh", "extrapolate"] = "zoh"
    stale_after: float | None = Field(None, description="A held value older than this (s) no longer counts")
    delay_self: bool = Field(False, description="Own value delayed like the neighbours' (Olfati-Saber & Murray's model)")
    proximity_range: float | None = Field(None, description="Links exist only within this distance (m)")
    max_delay: float = Field(60.0, description="Upper bound of any delay (s); sizes the buffers")
    seed: int = Field(0, ge=0, description="Seed of the loss and jitter draws")
    links: list[LinkOverride] = Field(default_factory=list)
    topology: list[TopologyStep] = Field(default_factory=list)


def _adjacency(step: TopologyStep, n: int, key: str) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
    A = np.zeros((n, n))
    for k, e in enumerate(step.edges):
        if len(e) not in (2, 3):
            raise ScenarioError(f"must be [from, to] or [from, to, weight], got {e!r}", key=f"{key}.edges[{k}]")
        j, i = int(e[0]), int(e[1])
        for a in (i, j):
            if not 1 <= a <= n:
                raise ScenarioError(f"agent {a} does not exist (agents are 1..{n})", key=f"{key}.edges[{k}]")
        if i == j:
            raise ScenarioError(f"self loop at agent {i}; remove it", key=f"{key}.edges[{k}]")
        w = float(e[2]) if len(e) == 3 else step.weight
        A[i - 1, j - 1] = w
        if step.undirected:
            A[j - 1, i - 1] = w
    a0 = np.zeros(n)
    for p in step.pinned:
        if not 1 <= p <= n:
            raise ScenarioError(f"agent {p} does not exist (agents are 1..{n})", key=f"{key}.pinned")
        a0[p - 1] = step.pinning_weight
    return tuple(tuple(float(v) for v in row) for row in A), tuple(float(v) for v in a0)


def network_params(section: NetworkSection, n_agents: int, *, source: str | None = None) -> NetworkParams:
    """Turn a validated ``[network]`` section into :class:`NetworkParams`, checking it against the fleet.

    Raises
    ------
    ScenarioError
        Naming the file and the ``network...`` key, for any value out of range or any
        agent that does not exist.
    """
    default = LinkParams(**section.link_changes())  # type: ignore[arg-type]
    overrides = []
    for k, o in enumerate(section.links):
        for a, role in ((o.sender, "from"), (o.receiver, "to")):
            lo = 0 if role == "from" else 1
            if not lo <= a <= n_agents:
                valid = f"0 (leader) or 1..{n_agents}" if role == "from" else f"1..{n_agents}"
                raise ScenarioError(f"agent {a} does not exist ({valid})", source=source, key=f"network.links[{k}].{role}")
        base = default.__dict__ | o.link_changes()
        overrides.append(((o.sender, o.receiver), LinkParams(**base)))  # type: ignore[arg-type]
    topology = []
    for k, step in enumerate(section.topology):
        try:
            A, a0 = _adjacency(step, n_agents, f"network.topology[{k}]")
        except ScenarioError as exc:
            raise ScenarioError(exc.reason, source=source, key=exc.key) from None
        topology.append(TopologyEntry(float(step.t), A, a0))
    params = NetworkParams(
        model=section.model,
        default=default,
        overrides=tuple(overrides),
        broadcast_period=section.broadcast_period,
        tdma_slot=section.tdma_slot,
        tdma_leader_slot=section.tdma_leader_slot,
        hold=section.hold,
        stale_after=math.inf if section.stale_after is None else section.stale_after,
        delay_self=section.delay_self,
        seed=section.seed,
        topology=tuple(topology),
        proximity_range=math.inf if section.proximity_range is None else section.proximity_range,
        max_delay=section.max_delay,
    )
    try:
        params.validate(n_agents)
    except NetworkError as exc:
        raise ScenarioError(exc.reason, source=source, key=exc.key) from None
    return params
