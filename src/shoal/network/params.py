"""Parameters of the communication network between the vehicles (and from the virtual leader).

A network is a set of directed *links* ``sender -> receiver``: one per edge of the
communication graph (``a_ij > 0``: agent i receives from agent j) and one per pinned agent
(``a_i0 > 0``: agent i receives from the virtual leader).  Every link has the parameters of
:class:`LinkParams`; :class:`NetworkParams` holds what the whole network shares (the
broadcast schedule, the TDMA slot, the seed, how a receiver holds a value between packets).

The key names are the ones of the scenario section ``[network]`` (see docs/network.md),
so that an error can name the key a user wrote.  Units: seconds, metres, bit, bit/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal

from shoal.blocks.contract import KernelRecord
from shoal.blocks.ports import STEP, BlockInfo, Period, Signals, State
from shoal.errors import ShoalError
from shoal.models.link_tables import link_max_delay

if TYPE_CHECKING:
    from shoal.network.exchange import NetworkContext

LossModel = Literal["bernoulli", "gilbert-elliott", "range"]
Hold = Literal["zoh", "extrapolate"]
NetworkKind = Literal["ideal", "acoustic"]

#: The sender index of the virtual leader in link tables (agents are 0..N-1 in arrays).
LEADER = -1


class NetworkError(ShoalError, ValueError):
    """A network parameter is invalid; the message names the ``[network]`` key and the fix.

    Parameters
    ----------
    message
        ``"<key>: <what is wrong and how to fix it>"`` or ``"<key> = <value>: ..."``.
    """

    @property
    def key(self) -> str:
        """The dotted key the message names (``network.delay``, ``network.links[1->2]``, ...)."""
        head = str(self).split(":", 1)[0]
        return head.split(" = ", 1)[0].strip()

    @property
    def reason(self) -> str:
        """The message without its key."""
        msg = str(self)
        head, sep, rest = msg.partition(":")
        if not sep:
            return msg
        value = head.split(" = ", 1)
        return (f"{value[1].strip()} is invalid: " if len(value) == 2 else "") + rest.strip()


@dataclass(frozen=True)
class LinkParams:
    """What one directed link does to a packet.

    Parameters
    ----------
    delay
        Fixed part of the delay (s): processing, modem latency.
    sound_speed
        Speed of sound (m/s) for the range-dependent delay ``distance / sound_speed``,
        the distance taken between sender and receiver at the send time; 0 turns it off.
    bit_rate, packet_bits
        Modem bit rate (bit/s) and packet length (bit): the packet duration
        ``packet_bits / bit_rate`` adds to the delay; 0 for either turns it off.
    jitter
        Extra delay drawn uniformly from [0, jitter] per packet (s).
    loss
        Packet-loss probability.  For ``"bernoulli"`` every packet is lost independently with
        this probability; for ``"gilbert-elliott"`` it is the stationary loss rate of the
        two-state chain (bursts of mean length ``burst_length``); for ``"range"`` it is the
        loss within ``range_reliable``, rising linearly to 1 at ``range``.
    loss_model
        ``"bernoulli"``, ``"gilbert-elliott"`` or ``"range"``.
    burst_length
        Gilbert-Elliott: mean number of consecutive packets lost in the bad state (>= 1).
    range
        Hard cutoff (m): a packet sent over a longer distance is lost.
    range_reliable
        ``"range"`` loss model: distance (m) up to which the loss is ``loss``.
    quantization_bits
        Bits per transmitted number (0: full double precision); values are quantized
        uniformly over ``[-quantization_span, quantization_span]``.
    quantization_span
        Half-width of the quantizer's range, in the unit of each transmitted number.
    """

    delay: float = 0.0
    sound_speed: float = 0.0
    bit_rate: float = 0.0
    packet_bits: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    loss_model: LossModel = "bernoulli"
    burst_length: float = 3.0
    range: float = math.inf
    range_reliable: float = 0.0
    quantization_bits: int = 0
    quantization_span: float = 1000.0

    @property
    def packet_duration(self) -> float:
        """Time to transmit one packet (s)."""
        if self.bit_rate > 0 and self.packet_bits > 0:
            return self.packet_bits / self.bit_rate
        return 0.0

    @property
    def is_instant(self) -> bool:
        """No delay of any kind on this link."""
        return self.delay == 0 and self.sound_speed == 0 and self.packet_duration == 0 and self.jitter == 0

    @property
    def is_lossless(self) -> bool:
        """No packet is ever dropped by the loss model or the range cutoff."""
        return self.loss == 0 and math.isinf(self.range) and (self.loss_model != "range")

    def max_delay(self, max_distance: float) -> float:
        """The largest delay a packet can take over at most ``max_distance`` metres."""
        return link_max_delay(self.kernel_record().values, max_distance)

    def validate(self, where: str = "network") -> None:
        """Raise :class:`NetworkError` naming the key if a value is out of range."""
        for name in ("delay", "sound_speed", "bit_rate", "packet_bits", "jitter", "range_reliable"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise NetworkError(f"{where}.{name} = {v!r}: must be a finite number >= 0")
        if not (0.0 <= self.loss <= 1.0):
            raise NetworkError(f"{where}.loss = {self.loss!r}: a probability must lie in [0, 1]")
        if self.loss_model not in ("bernoulli", "gilbert-elliott", "range"):
            raise NetworkError(f"{where}.loss_model = {self.loss_model!r}: use 'bernoulli', 'gilbert-elliott' or 'range'")
        if not (math.isfinite(self.burst_length) and self.burst_length >= 1.0):
            raise NetworkError(f"{where}.burst_length = {self.burst_length!r}: the mean burst is at least one packet (>= 1)")
        if self.loss_model == "gilbert-elliott" and self.loss >= 1.0:
            raise NetworkError(f"{where}.loss = 1 with loss_model = 'gilbert-elliott': the chain needs a good state; use < 1")
        if not (self.range > 0):
            raise NetworkError(f"{where}.range = {self.range!r}: must be > 0 (m); leave it out for no cutoff")
        if self.loss_model == "range" and not (self.range_reliable < self.range and math.isfinite(self.range)):
            raise NetworkError(
                f"{where}: loss_model = 'range' needs a finite range larger than range_reliable "
                f"(got range = {self.range!r}, range_reliable = {self.range_reliable!r})"
            )
        if (self.bit_rate > 0) != (self.packet_bits > 0):
            raise NetworkError(f"{where}: give both bit_rate and packet_bits (bit/s and bit) or neither")
        if not (isinstance(self.quantization_bits, int) and 0 <= self.quantization_bits <= 52):
            raise NetworkError(f"{where}.quantization_bits = {self.quantization_bits!r}: an integer in 0..52 (0: off)")
        if not (math.isfinite(self.quantization_span) and self.quantization_span > 0):
            raise NetworkError(f"{where}.quantization_span = {self.quantization_span!r}: must be a finite number > 0")

    def gilbert_elliott(self) -> tuple[float, float]:
        """Transition probabilities (good->bad, bad->good) whose stationary loss is ``loss``.

        The bad state loses every packet and the good state none, so the stationary
        probability of the bad state is the loss rate and a burst lasts
        ``1 / p_bg = burst_length`` packets on average.
        """
        p_bg = 1.0 / self.burst_length
        if self.loss <= 0:
            return 0.0, p_bg
        p_gb = self.loss * p_bg / (1.0 - self.loss)
        return min(p_gb, 1.0), p_bg

    def kernel_record(self) -> KernelRecord:
        """Feature ``"link.<loss_model>"`` (``link.bernoulli``, ``link.gilbert-elliott``, ``link.range``).

        Values: the fields, ``packet_duration`` (s) and the Gilbert-Elliott transition
        probabilities ``p_gb``, ``p_bg`` (0 and 1 for another loss model).
        """
        names = ("delay", "sound_speed", "bit_rate", "packet_bits", "jitter", "loss", "loss_model", "burst_length",
                 "range", "range_reliable", "quantization_bits", "quantization_span")  # fmt: skip
        p_gb, p_bg = self.gilbert_elliott() if self.loss_model == "gilbert-elliott" else (0.0, 1.0)
        values = {**{k: getattr(self, k) for k in names}, "packet_duration": self.packet_duration, "p_gb": p_gb, "p_bg": p_bg}
        return KernelRecord("LinkParams", f"link.{self.loss_model}", values)


@dataclass(frozen=True)
class TopologyEntry:
    """One entry of a schedule of graphs: from ``t_start`` on, these links carry weight."""

    t_start: float
    adjacency: tuple[tuple[float, ...], ...]
    pinning: tuple[float, ...]


@dataclass(frozen=True)
class NetworkParams:
    """What the whole network shares.

    Parameters
    ----------
    model
        ``"ideal"``: instant, lossless, continuous exchange (shoal's behaviour without a
        network, to the bit); ``"acoustic"``: the link parameters apply.
    default
        Parameters of every link without an override.
    overrides
        Per-link parameters, keyed ``(sender, receiver)`` with 1-based agent ids and 0 for
        the virtual leader.
    broadcast_period
        Every vehicle (and the leader) sends one packet per period (s); 0 sends at every
        integration step, which with instant, lossless links is the continuous exchange.
    tdma_slot
        TDMA slot length (s); 0 turns TDMA off.  With TDMA the senders transmit one after
        the other, one per slot, in agent order (the virtual leader first, in slot 0, when
        ``tdma_leader_slot``), so a cycle lasts ``(N + 1) * tdma_slot`` (``N * tdma_slot``
        without the leader's slot) and a receiver hears each neighbour once per cycle.
    tdma_leader_slot
        Whether the virtual leader's broadcast takes a slot of the cycle.
    hold
        What a receiver uses between packets: ``"zoh"`` the last received value,
        ``"extrapolate"`` the last value moved on by the last received rate.
    stale_after
        A held value older than this (s) no longer counts: the link is treated as absent
        in the disagreement until a new packet arrives.
    delay_self
        Whether a receiver also uses its *own* value delayed by the link delay in the
        disagreement (the model ``x' = -L x(t - tau)`` of Olfati-Saber and Murray, 2004);
        off by default: a vehicle knows its own state now.
    seed
        Seed of the per-run random draws (loss, jitter); every draw is a function of
        (seed, link, packet number), so it is the same on every engine and chunking.
    topology
        Schedule of graphs (empty: the scenario's graph all the time).
    proximity_range
        If finite, a vehicle-to-vehicle link of the graph exists only while sender and
        receiver are within this distance (m): a proximity graph.
    max_delay
        Upper bound of any delay (s), which sizes the ring buffers; packets that would take
        longer are dropped and counted.
    """

    model: NetworkKind = "ideal"
    default: LinkParams = field(default_factory=LinkParams)
    overrides: tuple[tuple[tuple[int, int], LinkParams], ...] = ()
    broadcast_period: float = 0.0
    tdma_slot: float = 0.0
    tdma_leader_slot: bool = True
    hold: Hold = "zoh"
    stale_after: float = math.inf
    delay_self: bool = False
    seed: int = 0
    topology: tuple[TopologyEntry, ...] = ()
    proximity_range: float = math.inf
    max_delay: float = 60.0

    def block_info(self, signals: Signals) -> BlockInfo:
        """The network every channel between agents goes through (its channels are in the agent diagram).

        Period: ``None`` for the ideal exchange (continuous), else :data:`~shoal.blocks.ports.STEP`:
        the network commits once per step (a sender's packet leaves at the first step on or
        after its due time, every ``broadcast_period`` or in its TDMA slot, so a schedule off
        the step grid is allowed; the description says which).  Discrete state, per
        receiving agent and channel: what it holds of each neighbour, the packets in flight
        (a ring of ``max_delay / period`` entries per link, sized when the network is resolved
        for a graph) and the Gilbert-Elliott state of each link; their sizes depend on the graph (0 here).
        """
        period: Period = None if self.is_ideal else STEP
        if self.tdma_slot > 0:
            schedule = f"TDMA slot {self.tdma_slot:g} s"
        elif self.broadcast_period > 0:
            schedule = f"a packet every {self.broadcast_period:g} s"
        else:
            schedule = "a packet every step"
        links = [self.default] + [p for _, p in self.overrides]
        features = {f"network.{self.model}"}
        if not self.is_continuous:
            features.add("packets")
        if any(p.loss > 0 or p.jitter > 0 for p in links):
            features.add("random")
        if any(p.sound_speed > 0 or math.isfinite(p.range) for p in links) or math.isfinite(self.proximity_range):
            features.add("range")
        state = (
            State("held", 0, "last value received from each neighbour (and its time)"),
            State("ring", 0, "packets in flight per link"),
            State("link_state", 0, "Gilbert-Elliott state and packet counters per link"),
        )
        return BlockInfo(
            "Network",
            "network",
            parameters=(
                "model",
                "default",
                "overrides",
                "broadcast_period",
                "tdma_slot",
                "hold",
                "stale_after",
                "seed",
                "topology",
                "proximity_range",
                "max_delay",
            ),
            discrete_state=state,
            period=period,
            features=frozenset(features),
            description=f"{self.model} network, {schedule}" if not self.is_ideal else "ideal exchange",
        )

    def link(self, sender: int, receiver: int) -> LinkParams:
        """Parameters of the link ``sender -> receiver`` (1-based ids, 0 = leader)."""
        for key, p in self.overrides:
            if key == (sender, receiver):
                return p
        return self.default

    def with_default(self, **changes: object) -> NetworkParams:
        """The same network with some default link parameters changed."""
        return replace(self, default=replace(self.default, **changes))  # type: ignore[arg-type]

    def validate(self, n_agents: int) -> None:
        """Raise :class:`NetworkError` naming the key for any inconsistent value."""
        if self.model not in ("ideal", "acoustic"):
            raise NetworkError(f"network.model = {self.model!r}: use 'ideal' or 'acoustic'")
        if self.hold not in ("zoh", "extrapolate"):
            raise NetworkError(f"network.hold = {self.hold!r}: use 'zoh' or 'extrapolate'")
        self.default.validate("network")
        for (s, r), p in self.overrides:
            where = f"network.links[{s}->{r}]"
            for a, role in ((s, "sender"), (r, "receiver")):
                if not (0 <= a <= n_agents) or (role == "receiver" and a == 0):
                    valid = f"0 (leader) or 1..{n_agents}" if role == "sender" else f"1..{n_agents}"
                    raise NetworkError(f"{where}: {role} {a} does not exist ({role}s are {valid})")
            if s == r:
                raise NetworkError(f"{where}: a link from an agent to itself; remove it")
            p.validate(where)
        if self.broadcast_period > 0 and self.tdma_slot > 0:
            raise NetworkError(
                "network.tdma_slot: give broadcast_period or tdma_slot, not both (a TDMA cycle is the broadcast period)"
            )
        for name in ("broadcast_period", "tdma_slot"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise NetworkError(f"network.{name} = {v!r}: must be a finite number of seconds >= 0 (0: off)")
        if not (self.stale_after > 0):
            raise NetworkError(f"network.stale_after = {self.stale_after!r}: must be > 0 (s); leave it out for never")
        if not (math.isfinite(self.max_delay) and self.max_delay > 0):
            raise NetworkError(f"network.max_delay = {self.max_delay!r}: must be a finite number of seconds > 0")
        if not (self.proximity_range > 0):
            raise NetworkError(f"network.proximity_range = {self.proximity_range!r}: must be > 0 (m)")
        if self.tdma_slot > 0:
            links = [self.default] + [p for _, p in self.overrides]
            for p in links:
                guard = p.range / p.sound_speed if (p.sound_speed > 0 and math.isfinite(p.range)) else 0.0
                need = p.packet_duration + guard
                if self.tdma_slot < need:
                    raise NetworkError(
                        f"network.tdma_slot = {self.tdma_slot}: a slot is shorter than a packet plus its guard time "
                        f"({p.packet_duration:.4g} s + {guard:.4g} s = range / sound_speed); "
                        f"use tdma_slot >= {need:.4g} s or shorten packet_bits"
                    )
        last = -math.inf
        for k, entry in enumerate(self.topology):
            where = f"network.topology[{k}]"
            if not (math.isfinite(entry.t_start) and entry.t_start >= last):
                raise NetworkError(f"{where}.t: start times must be finite and ascending, got {entry.t_start!r}")
            last = entry.t_start
            if len(entry.adjacency) != n_agents or any(len(row) != n_agents for row in entry.adjacency):
                raise NetworkError(f"{where}: the graph must have the scenario's {n_agents} agents")
            if len(entry.pinning) != n_agents:
                raise NetworkError(f"{where}.pinned: the graph must have the scenario's {n_agents} agents")
            if any(not (math.isfinite(w) and w >= 0) for row in entry.adjacency for w in row):
                raise NetworkError(f"{where}: weights must be finite numbers >= 0")

    @property
    def is_ideal(self) -> bool:
        """True when the network changes nothing (the continuous, instant, lossless exchange)."""
        if self.model == "ideal":
            return True
        links = [self.default] + [p for _, p in self.overrides]
        return (
            all(p.is_instant and p.is_lossless and p.quantization_bits == 0 for p in links)
            and self.broadcast_period == 0
            and self.tdma_slot == 0
            and not self.topology
            and math.isinf(self.proximity_range)
        )

    @property
    def is_continuous(self) -> bool:
        """True when a receiver sees the sender's value delayed but continuously (a delay-differential system).

        That is the case with no packet schedule (no broadcast period, no TDMA), no loss,
        no jitter and no quantization: the received value is ``x_j(t - tau_ij)``,
        interpolated in the sender's history.  Otherwise the network is packetised.
        """
        if self.model == "ideal":
            return True
        links = [self.default] + [p for _, p in self.overrides]
        return (
            self.broadcast_period == 0
            and self.tdma_slot == 0
            and all(p.is_lossless and p.jitter == 0 and p.quantization_bits == 0 for p in links)
        )

    def kernel_record(self) -> KernelRecord:
        """Feature ``"network.<model>"`` (``network.ideal``, ``network.acoustic``; :mod:`shoal.models.link_tables`).

        Values: the fields as plain values (``default`` and each override's parameters as
        :class:`~shoal.blocks.contract.KernelRecord` s of :class:`LinkParams`, ``overrides`` as
        ``((sender, receiver), record)`` pairs, ``topology`` as ``(t_start, adjacency, pinning)``
        triples) and ``continuous`` (:attr:`is_continuous`).
        """
        names = ("model", "broadcast_period", "tdma_slot", "tdma_leader_slot", "hold", "stale_after", "delay_self", "seed",
                 "proximity_range", "max_delay")  # fmt: skip
        values = {
            **{k: getattr(self, k) for k in names},
            "default": self.default.kernel_record(),
            "overrides": tuple((key, p.kernel_record()) for key, p in self.overrides),
            "topology": tuple((e.t_start, e.adjacency, e.pinning) for e in self.topology),
            "continuous": self.is_continuous,
        }
        return KernelRecord("NetworkParams", f"network.{self.model}", values)

    def context(self, dt: float, n_agents: int) -> NetworkContext:
        """The network's state at the start of a run of step ``dt`` with ``n_agents`` vehicles (what an engine drives)."""
        from shoal.network.exchange import NetworkContext  # exchange imports this module

        return NetworkContext(self, dt, n_agents)
