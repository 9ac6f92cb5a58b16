"""The communication graphs of the thesis, reconstructed from its text.

The figures (Fig. 3.2, Tables 3.15, 3.22 and 4.9) are pictures missing from
the text copy; each builder below states what the text says and what was
assumed.  docs/thesis-notes.md records the same reconstruction.
"""

from __future__ import annotations

from collections.abc import Callable

from shoal.errors import GraphError
from shoal.graphs.graph import CommGraph, from_edges, ring


def fig_3_2() -> CommGraph:
    """Fig. 3.2: six agents in the ring 1-2-3-4-5-6-1, leader pinned to agent 1.

    The text gives the neighbour distances (v2,v3)=(v5,v6)=6 and
    (v1,v2)=(v3,v4)=(v4,v5)=(v6,v1)=3*sqrt(2), i.e. exactly the ring edges.
    Scenario 3.2 case 1 ("a simple ring ... only one agent directly connected
    to the virtual leader", agent 1 a first-layer follower in all cases) is
    taken to be this graph, hence the leader pins agent 1.
    """
    g = ring(6, pinned=(1,))
    return CommGraph(g.adjacency, g.pinning, "fig3.2")


def ring_graph(n: int) -> CommGraph:
    """G1..G5 of Table 3.15: rings of 3..7 agents with only agent 1 pinned."""
    g = ring(n, pinned=(1,))
    return CommGraph(g.adjacency, g.pinning, f"G{n - 2}")


def scenario_3_2_case_2() -> CommGraph:
    """Table 3.22 case 2: first layer {1, 4} pinned and linked to every second-layer agent.

    Second-layer agents (2, 3, 5, 6) do not talk to each other; the two
    first-layer agents are not linked to each other (the text does not
    mention such a link).  Which agent besides 1 is first-layer is not in the
    text; agent 4 (opposite agent 1 in the ring) is assumed.
    """
    first, second = (1, 4), (2, 3, 5, 6)
    edges = [(f, s) for f in first for s in second]
    return from_edges(6, edges, first, name="3.2-case2")


def scenario_3_2_case_3() -> CommGraph:
    """Table 3.22 case 3: case 2 plus links among all second-layer agents."""
    first, second = (1, 4), (2, 3, 5, 6)
    edges = [(f, s) for f in first for s in second]
    edges += [(a, b) for k, a in enumerate(second) for b in second[k + 1 :]]
    return from_edges(6, edges, first, name="3.2-case3")


def g6() -> CommGraph:
    """G6 of Table 4.9: six agents; agents 2 and 3 hear only the leader.

    The text: "two of them are directly connected to the virtual leader and
    they do not receive information from other vehicles".  Which two follows
    from Table 4.9: case 2 ("all vehicles faulty except the ones directly
    connected to the virtual leader") lists agents 1, 4, 5, 6 and case 3
    ("only the vehicles directly connected to the leader") lists agents 2
    and 3.  Assumed edges: the ring 1-2-3-4-5-6-1 of Fig. 3.2 made directed
    at agents 2 and 3 (they send to their ring neighbours but receive from
    nobody but the leader).
    """
    edges: list[tuple[int, int]] = []
    ring_edges = [(1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 1)]
    for a, b in ring_edges:
        for j, i in ((a, b), (b, a)):
            if i not in (2, 3):  # agents 2 and 3 receive from nobody but the leader
                edges.append((j, i))
    return from_edges(6, edges, (2, 3), undirected=False, name="G6")


def g7() -> CommGraph:
    """G7 of Table 4.9: four agents in a ring, only agent 1 pinned, receiving from its neighbours.

    Table 4.9 case 5 ("all faulty except the one connected to the leader")
    lists agents 2, 3, 4 and case 6 lists agent 1, so agent 1 is the pinned one.
    """
    g = ring(4, pinned=(1,))
    return CommGraph(g.adjacency, g.pinning, "G7")


_BUILDERS: dict[str, Callable[[], CommGraph]] = {
    "fig3.2": fig_3_2,
    "G1": lambda: ring_graph(3),
    "G2": lambda: ring_graph(4),
    "G3": lambda: ring_graph(5),
    "G4": lambda: ring_graph(6),
    "G5": lambda: ring_graph(7),
    "3.2-case1": fig_3_2,
    "3.2-case2": scenario_3_2_case_2,
    "3.2-case3": scenario_3_2_case_3,
    "G6": g6,
    "G7": g7,
}


def thesis_graph_names() -> list[str]:
    """Names accepted by :func:`thesis_graph`."""
    return sorted(_BUILDERS)


def thesis_graph(name: str) -> CommGraph:
    """Return a named thesis graph (see :func:`thesis_graph_names`)."""
    if name not in _BUILDERS:
        raise GraphError(f"unknown thesis graph {name!r}; known: {', '.join(thesis_graph_names())}")
    return _BUILDERS[name]()
