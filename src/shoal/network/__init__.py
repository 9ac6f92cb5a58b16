"""The communication network between the vehicles: delays, loss, schedules, holds (docs/network.md)."""

from shoal.network.channel import Network, NetworkState, build_network
from shoal.network.params import LEADER, LinkParams, NetworkError, NetworkParams, TopologyEntry
from shoal.network.theory import consensus_delay_bound, sampled_consensus_bound

__all__ = [
    "LEADER",
    "LinkParams",
    "Network",
    "NetworkError",
    "NetworkParams",
    "NetworkState",
    "TopologyEntry",
    "build_network",
    "consensus_delay_bound",
    "sampled_consensus_bound",
]
