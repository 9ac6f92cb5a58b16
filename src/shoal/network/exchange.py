"""The network between the controllers of a fleet: what a controller's disagreement is computed from.

A controller's only use of the communication graph is the disagreement
``e_i = sum_j a_ij (x_i - x_j) + a_i0 (x_i - x_0)`` of one *channel* (the values its
neighbours send: desired trajectories, their rates, positions, velocity estimates).
Without a network, :meth:`shoal.graphs.graph.CommGraph.disagreement` computes it from
everyone's current values.  With one, the engine replaces each graph a controller holds
by an :class:`ExchangeGraph`, which computes the disagreement from what each receiver
*holds* of each channel: the sender's value delayed, sampled, lost and held by the
network block (:mod:`shoal.network.channel`).

One message carries every channel of a sender, so every channel's network uses the same
link parameters and the same counter-based draws: a packet lost is lost on every channel.
The engine drives a :class:`NetworkContext` (the run's network states) with the stage
time, the positions and whether the evaluation is at a step time; at the first
evaluation of a step time each channel commits (delivers what arrived, sends what is
scheduled).  A channel's rate, for ``hold = "extrapolate"``, is the sender's
finite-difference rate over the last step (what a vehicle would send as its velocity,
to first order in the step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.graphs.graph import CommGraph
from shoal.math.dataclass_tree import rewrite_leaves
from shoal.network.channel import Network, NetworkState, build_network, link_statistics
from shoal.network.params import NetworkParams

FloatArray = NDArray[np.float64]


@dataclass
class _Channel:
    network: Network
    state: NetworkState | None = None
    last_commit: float = -math.inf
    last_values: FloatArray | None = None
    last_time: float = -math.inf


@dataclass
class NetworkContext:
    """The network states of one run, driven by the engine (explicit, per run, never shared).

    Parameters
    ----------
    params
        The network.
    dt
        The integration step (s).
    n_agents
        Fleet size N.
    silenced
        Agents (0-based) whose links, both ways, carry weight 0 whatever is held (a fleet
        receiver that saw the agent's process go: :mod:`shoal.fleet`); empty in the engines.
    """

    params: NetworkParams
    dt: float
    n_agents: int
    tau: float = 0.0
    at_step: bool = False
    positions: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    channels: dict[str, _Channel] = field(default_factory=dict)
    silenced: frozenset[int] = frozenset()

    def update(self, tau: float, eta: FloatArray, leader_p: FloatArray, *, at_step: bool) -> None:
        """Before a controller evaluation: its time, the horizontal positions, whether it is at a step time."""
        pos = np.empty((self.n_agents + 1, 2))
        pos[: self.n_agents] = eta[:, 0:2]
        pos[self.n_agents] = leader_p[0:2]
        self.tau, self.positions, self.at_step = float(tau), pos, at_step

    def disagreement(self, channel: str, graph: CommGraph, values: FloatArray, leader: FloatArray) -> FloatArray:
        """The disagreement of ``channel`` from what each receiver holds (see the module docstring)."""
        key = f"{channel}@{graph.name}"
        ch = self.channels.get(key)
        if ch is None:
            ch = _Channel(build_network(self.params, graph, self.dt, values.shape[-1]))
            self.channels[key] = ch
        payload = np.empty((self.n_agents + 1, values.shape[-1]))
        payload[: self.n_agents] = values
        payload[self.n_agents] = leader
        net = ch.network
        if self.at_step and self.tau > ch.last_commit:
            rates = np.zeros_like(payload)
            if ch.last_values is not None and self.tau > ch.last_time:
                rates = (payload - ch.last_values) / (self.tau - ch.last_time)
            if ch.state is None:
                ch.state = net.start(self.tau, payload, rates, self.positions)
            else:
                net.commit(ch.state, self.tau, payload, rates, self.positions)
            ch.last_commit, ch.last_values, ch.last_time = self.tau, payload.copy(), self.tau
        if ch.state is None:  # an evaluation before the first step time (cannot happen in the engines)
            ch.state = net.start(self.tau, payload, np.zeros_like(payload), self.positions)
            ch.last_commit = self.tau
        sent, own, w = net.received(ch.state, self.tau, payload, self.positions)
        if self.silenced:
            gone = list(self.silenced)
            w = np.where(np.isin(net.sender, gone) | np.isin(net.receiver, gone), 0.0, w)
        return net.disagreement(sent, own, w)

    def statistics(self) -> dict[str, Any]:
        """Packets sent, lost and delivered and the latency of the first channel, in total and per link
        (:func:`shoal.network.channel.link_statistics`).

        Empty for a continuous network (no packets: the receivers see the delayed values).
        """
        if not self.channels or self.params.is_continuous:
            return {}
        ch = next(iter(self.channels.values()))
        st = ch.state
        if st is None:
            return {}
        net = ch.network
        return link_statistics(net.sender, net.receiver, self.n_agents, st.sent, st.lost, st.delivered, st.latency_sum,
                               st.latency_max, st.age_sum, st.age_max, st.age_count)  # fmt: skip

    def through(self, controller: Any) -> Any:
        """``controller`` with its communication graphs seen through this network (:func:`through_network`)."""
        return through_network(controller, self)


@dataclass(frozen=True)
class ExchangeGraph:
    """A communication graph seen through the network: ``disagreement`` from what receivers hold.

    Everything else (``n_agents``, ``adjacency``, ...) is the wrapped graph's.
    """

    graph: CommGraph
    context: NetworkContext

    def disagreement(self, values: FloatArray, leader: FloatArray, channel: str = "") -> FloatArray:
        """The channel's disagreement through the network (same signature as :class:`CommGraph`)."""
        return self.context.disagreement(channel or "values", self.graph, values, leader)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.graph, name)


def through_network(controller: Any, context: NetworkContext) -> Any:
    """A copy of ``controller`` whose communication graphs (at any depth of its dataclass fields) go through the network.

    Works for any frozen-dataclass controller without knowing its type: every field that
    holds a :class:`CommGraph` is replaced by an :class:`ExchangeGraph`, and every field
    that holds a dataclass (a wrapped base controller) is rewritten the same way.
    """
    return rewrite_leaves(
        controller, lambda _name, value: ExchangeGraph(value, context) if isinstance(value, CommGraph) else None
    )
