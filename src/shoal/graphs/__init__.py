"""Communication graphs: adjacency, Laplacian, leader pinning, H = L + diag(a_i0)."""

from shoal.graphs.graph import CommGraph, complete, from_edges, leader_only, ring
from shoal.graphs.thesis import thesis_graph, thesis_graph_names

__all__ = ["CommGraph", "complete", "from_edges", "leader_only", "ring", "thesis_graph", "thesis_graph_names"]
