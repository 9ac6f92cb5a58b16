"""A lost vehicle drops out of its receivers' consensus: its links carry weight 0 (``--on-lost drop``).

A controller's only use of its communication graphs is the disagreement
``e_i = sum_j a_ij (x_i - x_j) + a_i0 (x_i - x_0)`` (:mod:`shoal.network.exchange`).  A
receiver that saw agent j's process go replaces each graph its controller holds by a
:class:`MaskedGraph`, whose disagreement is the graph's with every link to and from j at
weight exactly 0 (the graph of the same fleet with j's links removed), the way the
network block (:mod:`shoal.network`) gives weight 0 to a link that holds nothing usable.
A run with a network does the same inside the network block
(:attr:`shoal.network.exchange.NetworkContext.silenced`).

:func:`unreachable_from_leader` says which remaining vehicles no longer have a directed
path from the virtual leader once the lost ones are removed (the clock warns about them).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.graphs.graph import CommGraph
from shoal.math.dataclass_tree import instances_in, rewrite_leaves

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MaskedGraph:
    """A communication graph without the links of some agents: ``disagreement`` with their weights at 0.

    Everything else (``n_agents``, ``adjacency``, ...) is the wrapped graph's.

    Parameters
    ----------
    graph
        The graph.
    dropped
        Agents (0-based) whose links, both ways, carry weight 0.
    """

    graph: CommGraph
    dropped: frozenset[int]
    laplacian_masked: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        A = np.array(self.graph.adjacency, dtype=float)
        gone = sorted(self.dropped)
        A[:, gone] = 0.0
        A[gone, :] = 0.0
        object.__setattr__(self, "laplacian_masked", np.diag(A.sum(axis=1)) - A)

    def disagreement(self, values: FloatArray, leader: FloatArray, channel: str = "") -> FloatArray:
        """:meth:`shoal.graphs.graph.CommGraph.disagreement` on the masked graph (same arithmetic)."""
        Lx = np.einsum("ij,...jd->...id", self.laplacian_masked, values)
        return Lx + self.graph.pinning[:, None] * (values - leader[..., None, :])

    def __getattr__(self, name: str) -> Any:
        return getattr(self.graph, name)


def without_agents(controller: Any, dropped: Iterable[int]) -> Any:
    """A copy of ``controller`` whose graphs (at any depth of its dataclass fields) drop ``dropped`` (0-based).

    ``controller`` itself when ``dropped`` is empty.  Works for any frozen-dataclass
    controller, as :func:`shoal.network.exchange.through_network` does.
    """
    gone = frozenset(int(j) for j in dropped)
    if not gone:
        return controller
    return rewrite_leaves(controller, lambda _name, value: MaskedGraph(value, gone) if isinstance(value, CommGraph) else None)


def graphs_of(controller: Any) -> list[CommGraph]:
    """Every :class:`CommGraph` a controller holds (at any depth of its dataclass fields)."""
    return instances_in(controller, CommGraph)


def unreachable_from_leader(controller: Any, n_agents: int, lost: Iterable[int]) -> list[int]:
    """The agents (0-based, not lost) with no directed path from the leader once ``lost`` (0-based) are removed.

    The paths are those of the union of the controller's graphs (an edge or a pinning in any
    of them).  A controller holding no graph reads the leader directly: nobody is unreachable.
    """
    graphs = graphs_of(controller)
    if not graphs:
        return []
    gone = {int(j) for j in lost}
    A = np.zeros((n_agents, n_agents), dtype=bool)
    pinned = np.zeros(n_agents, dtype=bool)
    for g in graphs:
        A |= np.asarray(g.adjacency) > 0
        pinned |= np.asarray(g.pinning) > 0
    keep = np.ones(n_agents, dtype=bool)
    keep[sorted(gone)] = False
    seen = pinned & keep
    queue = deque(int(i) for i in np.flatnonzero(seen))
    while queue:
        j = queue.popleft()
        for k in np.flatnonzero(A[:, j] & keep & ~seen):  # k receives from j
            seen[k] = True
            queue.append(int(k))
    return [int(k) for k in np.flatnonzero(keep & ~seen)]
