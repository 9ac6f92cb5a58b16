"""Communication graph of the followers and the virtual leader (thesis 2.4.1).

``adjacency[i, j] = a_ij > 0`` means agent i *receives* from agent j (edge
(v_j, v_i)); ``pinning[i] = a_i0 > 0`` means agent i receives from the
virtual leader (agent 0).  The Laplacian is ``L = D - A`` with the in-degree
``D = diag(sum_j a_ij)`` and ``H = L + diag(a_i0)`` (Lemma 2.3).  Agents are
numbered 1..N in messages and files, 0..N-1 in arrays.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shoal.errors import GraphError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CommGraph:
    """A validated, immutable leader-follower communication graph.

    Parameters
    ----------
    adjacency
        (N, N) non-negative weights, zero diagonal.
    pinning
        (N,) non-negative leader weights a_i0.
    name
        Label used in reports.

    Raises
    ------
    GraphError
        On wrong sizes, negative or non-finite weights, self loops, or when
        the leader cannot reach every agent along directed edges.
    """

    adjacency: FloatArray
    pinning: FloatArray
    name: str = "custom"
    laplacian: FloatArray = field(init=False, repr=False, compare=False)
    H: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        A = np.array(self.adjacency, dtype=float)
        a0 = np.array(self.pinning, dtype=float).reshape(-1)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise GraphError(f"graph {self.name!r}: adjacency must be a square matrix, got shape {A.shape}")
        n = A.shape[0]
        if n == 0:
            raise GraphError(f"graph {self.name!r}: needs at least one agent")
        if a0.shape != (n,):
            raise GraphError(f"graph {self.name!r}: pinning has {a0.size} entries but the adjacency has {n} agents")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(a0))):
            raise GraphError(f"graph {self.name!r}: weights must be finite numbers")
        if np.any(A < 0) or np.any(a0 < 0):
            i, j = (int(x) for x in np.argwhere(A < 0)[0]) if np.any(A < 0) else (int(np.argmin(a0)), -1)
            where = f"edge {j + 1}->{i + 1}" if j >= 0 else f"leader->{i + 1}"
            raise GraphError(f"graph {self.name!r}: negative weight on {where}; weights must be >= 0")
        if np.any(np.diag(A) != 0):
            i = int(np.flatnonzero(np.diag(A))[0])
            raise GraphError(f"graph {self.name!r}: self loop at agent {i + 1}; remove it")
        unreachable = _unreachable_from_leader(A, a0)
        if unreachable:
            listed = ", ".join(str(k + 1) for k in unreachable)
            raise GraphError(
                f"graph {self.name!r}: the virtual leader cannot reach agent(s) {listed}; "
                "pin one of them to the leader (pinning) or add an edge that carries "
                "information to them (every agent needs a directed path from the leader)"
            )
        A.setflags(write=False)
        a0.setflags(write=False)
        L = np.diag(A.sum(axis=1)) - A
        H = L + np.diag(a0)
        L.setflags(write=False)
        H.setflags(write=False)
        object.__setattr__(self, "adjacency", A)
        object.__setattr__(self, "pinning", a0)
        object.__setattr__(self, "laplacian", L)
        object.__setattr__(self, "H", H)

    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        return int(self.adjacency.shape[0])

    @property
    def is_undirected(self) -> bool:
        """True if every edge is bidirectional with equal weights."""
        return bool(np.array_equal(self.adjacency, self.adjacency.T))

    def neighbours(self, agent: int) -> list[int]:
        """1-based ids of the agents that agent ``agent`` (1-based) receives from."""
        row = self.adjacency[agent - 1]
        return [int(j) + 1 for j in np.flatnonzero(row)]

    def edges(self) -> list[tuple[int, int, float]]:
        """Directed edges (j, i, a_ij) with 1-based ids: i receives from j."""
        return [(int(j) + 1, int(i) + 1, float(self.adjacency[i, j])) for i, j in np.argwhere(self.adjacency > 0)]

    def scaled(self, adjacency_weight: float, pinning_weight: float, name: str | None = None) -> CommGraph:
        """Same topology with every edge weight set to the given values."""
        A = np.where(self.adjacency > 0, adjacency_weight, 0.0)
        a0 = np.where(self.pinning > 0, pinning_weight, 0.0)
        return CommGraph(A, a0, name or self.name)

    def disagreement(self, values: FloatArray, leader: FloatArray, channel: str = "") -> FloatArray:
        """Return ``sum_j a_ij (x_i - x_j) + a_i0 (x_i - x_0)`` for each agent.

        ``values`` has shape (..., N, d) and ``leader`` shape (..., d).
        This is the only place where the whole graph is used: each row only
        combines what agent i receives from its neighbours and the leader.
        ``channel`` names the message the values are (``"z1d"``, ``"eta"``, ...):
        ignored here, where every agent sees every neighbour's current value; a
        network (:class:`shoal.network.exchange.ExchangeGraph`) uses it.
        """
        Lx = np.einsum("ij,...jd->...id", self.laplacian, values)
        return Lx + self.pinning[:, None] * (values - leader[..., None, :])


def _unreachable_from_leader(A: FloatArray, a0: FloatArray) -> list[int]:
    n = A.shape[0]
    seen = np.zeros(n, dtype=bool)
    queue: deque[int] = deque(int(i) for i in np.flatnonzero(a0 > 0))
    for start in queue:
        seen[start] = True
    while queue:
        j = queue.popleft()
        for k in np.flatnonzero(A[:, j] > 0):  # agent k receives from j
            if not seen[k]:
                seen[k] = True
                queue.append(int(k))
    return [int(k) for k in np.flatnonzero(~seen)]


def _pinning_vector(n: int, pinned: Iterable[int], weight: float) -> FloatArray:
    a0 = np.zeros(n)
    for p in pinned:
        if not 1 <= int(p) <= n:
            raise GraphError(f"pinned agent {p} does not exist (agents are 1..{n})")
        a0[int(p) - 1] = weight
    return a0


def from_edges(
    n: int,
    edges: Sequence[tuple[int, int] | tuple[int, int, float]],
    pinned: Iterable[int],
    *,
    undirected: bool = True,
    weight: float = 1.0,
    pinning_weight: float = 1.0,
    name: str = "custom",
) -> CommGraph:
    """Build a graph from 1-based edges ``(j, i[, w])`` (i receives from j).

    With ``undirected=True`` each edge is added in both directions.
    """
    if n < 1:
        raise GraphError(f"a graph needs at least one agent, got n={n}")
    A = np.zeros((n, n))
    for k, e in enumerate(edges):
        if len(e) not in (2, 3):
            raise GraphError(f"edges[{k}] must be (from, to) or (from, to, weight), got {e!r}")
        j, i = int(e[0]), int(e[1])
        w = float(e[2]) if len(e) == 3 else weight
        for a in (i, j):
            if not 1 <= a <= n:
                raise GraphError(f"edges[{k}]: agent {a} does not exist (agents are 1..{n})")
        if i == j:
            raise GraphError(f"edges[{k}]: self loop at agent {i}; remove it")
        A[i - 1, j - 1] = w
        if undirected:
            A[j - 1, i - 1] = w
    return CommGraph(A, _pinning_vector(n, pinned, pinning_weight), name)


def ring(n: int, pinned: Iterable[int] = (1,), *, weight: float = 1.0, pinning_weight: float = 1.0) -> CommGraph:
    """Undirected ring 1-2-...-n-1 (a path for n = 2)."""
    edges = [(k, k + 1) for k in range(1, n)]
    if n > 2:
        edges.append((n, 1))
    return from_edges(n, edges, pinned, weight=weight, pinning_weight=pinning_weight, name=f"ring{n}")


def complete(n: int, pinned: Iterable[int] = (1,), *, weight: float = 1.0, pinning_weight: float = 1.0) -> CommGraph:
    """Undirected complete graph on n agents."""
    edges = [(i, j) for i in range(1, n + 1) for j in range(i + 1, n + 1)]
    return from_edges(n, edges, pinned, weight=weight, pinning_weight=pinning_weight, name=f"complete{n}")


def leader_only(n: int, *, pinning_weight: float = 1.0) -> CommGraph:
    """Every agent hears only the leader (the decentralized topology of 3.7.3)."""
    return CommGraph(np.zeros((n, n)), np.full(n, pinning_weight), f"leader-only{n}")
