"""Graph validation and the thesis graphs (thesis 2.4.1, Fig. 3.2, Tables 3.15, 3.22, 4.9)."""

from __future__ import annotations

import numpy as np
import pytest

from shoal.errors import GraphError
from shoal.graphs.graph import CommGraph, complete, from_edges, leader_only, ring
from shoal.graphs.thesis import thesis_graph, thesis_graph_names

EXPECTED_SIZES = {
    "fig3.2": 6,
    "G1": 3,
    "G2": 4,
    "G3": 5,
    "G4": 6,
    "G5": 7,
    "3.2-case1": 6,
    "3.2-case2": 6,
    "3.2-case3": 6,
    "G6": 6,
    "G7": 4,
}


def test_thesis_graph_names_complete() -> None:
    assert set(thesis_graph_names()) == set(EXPECTED_SIZES)


@pytest.mark.parametrize("name", sorted(EXPECTED_SIZES))
def test_thesis_graphs_valid_and_sized(name: str) -> None:
    g = thesis_graph(name)
    assert isinstance(g, CommGraph)
    assert g.n_agents == EXPECTED_SIZES[name]
    assert g.adjacency.shape == (g.n_agents, g.n_agents)
    assert np.all(np.diag(g.adjacency) == 0)
    assert np.all(g.adjacency >= 0) and np.all(g.pinning >= 0)
    assert g.pinning.sum() > 0
    # re-validating the same arrays succeeds (leader reaches every agent)
    CommGraph(g.adjacency, g.pinning, name)


def test_unknown_thesis_graph() -> None:
    with pytest.raises(GraphError, match="unknown thesis graph 'G9'"):
        thesis_graph("G9")


def test_g6_directed_pinned_agents_hear_only_leader() -> None:
    """Table 4.9: two agents hear the leader and receive from no other vehicle; G6 is directed.

    (Which two is a reconstruction -- see the G6 docstring -- so the test checks the structure.)
    """
    g = thesis_graph("G6")
    assert not g.is_undirected
    pinned = [int(i) + 1 for i in np.flatnonzero(g.pinning)]
    assert len(pinned) == 2
    others = [a for a in range(1, 7) if a not in pinned]
    for agent in pinned:
        assert g.neighbours(agent) == []  # receives from nobody but the leader
        assert any(agent in g.neighbours(o) for o in others)  # but still sends to the group
    for agent in others:
        assert g.neighbours(agent), agent
    # the ring of Fig. 3.2 underlies it: every edge joins ring neighbours
    for j, i, _ in g.edges():
        assert (i - j) % 6 in (1, 5)


def test_fig_3_2_ring_pinned_at_agent_1() -> None:
    g = thesis_graph("fig3.2")
    assert g.is_undirected
    assert list(np.flatnonzero(g.pinning) + 1) == [1]
    assert sorted(g.neighbours(1)) == [2, 6]
    assert sorted(g.neighbours(4)) == [3, 5]
    assert np.all(g.adjacency.sum(axis=1) == 2)


def test_case_2_and_3_layers() -> None:
    c2, c3 = thesis_graph("3.2-case2"), thesis_graph("3.2-case3")
    assert list(np.flatnonzero(c2.pinning) + 1) == [1, 4]
    assert sorted(c2.neighbours(2)) == [1, 4]
    assert sorted(c3.neighbours(2)) == [1, 3, 4, 5, 6]
    np.testing.assert_array_equal(c3.pinning, c2.pinning)


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7])
def test_ring_graphs_g1_to_g5(n: int) -> None:
    g = thesis_graph(f"G{n - 2}")
    assert g.n_agents == n
    assert np.all(g.adjacency.sum(axis=1) == 2)
    assert list(np.flatnonzero(g.pinning) + 1) == [1]


def test_leader_cannot_reach_agent_names_it() -> None:
    # agents 1-2 connected and pinned; agent 3 isolated
    A = np.zeros((3, 3))
    A[0, 1] = A[1, 0] = 1.0
    with pytest.raises(GraphError, match=r"cannot reach agent\(s\) 3\b"):
        CommGraph(A, np.array([1.0, 0.0, 0.0]))


def test_direction_matters_for_reachability() -> None:
    # 2 -> 1 only (1 receives from 2), leader pins 1: agent 2 unreachable
    with pytest.raises(GraphError, match=r"agent\(s\) 2"):
        from_edges(2, [(2, 1)], [1], undirected=False)
    # 1 -> 2: reachable
    g = from_edges(2, [(1, 2)], [1], undirected=False)
    assert g.neighbours(2) == [1] and g.neighbours(1) == []


def test_unreachable_lists_all_missing_agents() -> None:
    with pytest.raises(GraphError, match=r"agent\(s\) 3, 4"):
        from_edges(4, [(1, 2), (3, 4)], [1])


def test_negative_weights_rejected() -> None:
    A = np.array([[0.0, -1.0], [1.0, 0.0]])
    with pytest.raises(GraphError, match=r"negative weight on edge 2->1"):
        CommGraph(A, np.array([1.0, 1.0]))
    with pytest.raises(GraphError, match="negative weight on leader->2"):
        CommGraph(np.array([[0.0, 1.0], [1.0, 0.0]]), np.array([1.0, -1.0]))
    with pytest.raises(GraphError, match="negative"):
        from_edges(2, [(1, 2, -0.5)], [1])


def test_self_loops_rejected() -> None:
    A = np.array([[0.0, 1.0], [1.0, 1.0]])
    with pytest.raises(GraphError, match="self loop at agent 2"):
        CommGraph(A, np.array([1.0, 0.0]))
    with pytest.raises(GraphError, match=r"edges\[1\]: self loop at agent 2"):
        from_edges(3, [(1, 2), (2, 2)], [1])


@pytest.mark.parametrize(
    ("A", "a0", "fragment"),
    [
        (np.zeros((2, 3)), np.ones(2), "square"),
        (np.zeros(3), np.ones(3), "square"),
        (np.zeros((3, 3)), np.ones(2), "pinning has 2 entries but the adjacency has 3"),
        (np.zeros((0, 0)), np.ones(0), "at least one agent"),
        (np.array([[0.0, np.nan], [1.0, 0.0]]), np.ones(2), "finite"),
        (np.zeros((2, 2)), np.array([1.0, np.inf]), "finite"),
    ],
)
def test_wrong_sizes_and_values_rejected(A: np.ndarray, a0: np.ndarray, fragment: str) -> None:
    with pytest.raises(GraphError, match=fragment):
        CommGraph(A, a0)


def test_from_edges_nonexistent_agent() -> None:
    with pytest.raises(GraphError, match=r"edges\[0\]: agent 5 does not exist \(agents are 1..3\)"):
        from_edges(3, [(1, 5)], [1])
    with pytest.raises(GraphError, match="agent 0 does not exist"):
        from_edges(3, [(0, 1)], [1])
    with pytest.raises(GraphError, match="pinned agent 4 does not exist"):
        from_edges(3, [(1, 2), (2, 3)], [4])
    with pytest.raises(GraphError, match="edges"):
        from_edges(3, [(1,)], [1])  # type: ignore[list-item]
    with pytest.raises(GraphError, match="n=0"):
        from_edges(0, [], [1])


def test_from_edges_weights_and_direction() -> None:
    g = from_edges(3, [(1, 2, 2.5), (2, 3)], [1], weight=0.5, pinning_weight=4.0)
    assert g.adjacency[1, 0] == g.adjacency[0, 1] == 2.5
    assert g.adjacency[2, 1] == g.adjacency[1, 2] == 0.5
    np.testing.assert_array_equal(g.pinning, [4.0, 0.0, 0.0])
    d = from_edges(3, [(1, 2), (2, 3)], [1], undirected=False)
    assert d.adjacency[1, 0] == 1 and d.adjacency[0, 1] == 0
    assert sorted(d.edges()) == [(1, 2, 1.0), (2, 3, 1.0)]


def test_builders_and_scaled() -> None:
    assert ring(2).adjacency.sum() == 2  # path for n = 2
    assert complete(4).adjacency.sum() == 12
    lo = leader_only(3, pinning_weight=2.0)
    assert lo.adjacency.sum() == 0 and np.all(lo.pinning == 2.0)
    s = ring(4).scaled(3.0, 5.0)
    assert set(np.unique(s.adjacency)) == {0.0, 3.0}
    assert s.pinning[0] == 5.0 and s.pinning[1:].sum() == 0


def test_graph_arrays_are_read_only() -> None:
    g = ring(3)
    with pytest.raises(ValueError):
        g.adjacency[0, 1] = 5.0
    with pytest.raises(ValueError):
        g.H[0, 0] = 5.0


def test_disagreement_formula() -> None:
    g = from_edges(3, [(1, 2, 2.0), (2, 3)], [1], pinning_weight=3.0)
    x = np.array([[1.0], [4.0], [9.0]])
    leader = np.array([0.5])
    expected = np.array(
        [
            [2.0 * (1 - 4) + 3.0 * (1 - 0.5)],
            [2.0 * (4 - 1) + 1.0 * (4 - 9)],
            [1.0 * (9 - 4)],
        ]
    )
    np.testing.assert_allclose(g.disagreement(x, leader), expected)
