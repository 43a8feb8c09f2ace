"""Route search on the map: the shortest drive to a goal node, from every node at once.

One Dijkstra from the goal over the reversed graph gives every node's distance to the goal and
its next hop, so re-planning after a recovery or a wrong turn costs one lookup; edges that failed
during a trial are left out of the search (``exclude``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from scaleframe.navigation.topological_map import TopologicalMap


@dataclass(frozen=True)
class RouteField:
    goal: int
    distance: np.ndarray  # float [M], cost to the goal (the map's unit; inf where it cannot be reached)
    next_hop: np.ndarray  # int [M], the next node toward the goal (-1 at the goal or unreachable)

    def reachable(self, node: int) -> bool:
        return bool(np.isfinite(self.distance[node]))

    def route(self, start: int, limit: int = 100_000) -> list[int]:
        """Node ids from ``start`` to the goal (``[start]`` if unreachable or already there)."""
        path = [start]
        while path[-1] != self.goal and self.next_hop[path[-1]] >= 0 and len(path) < limit:
            path.append(int(self.next_hop[path[-1]]))
        return path


def route_field(tmap: TopologicalMap, goal: int, exclude: set[tuple[int, int]] | None = None) -> RouteField:
    """Every node's route to ``goal``, without the edges (i, j) in ``exclude``."""
    graph = tmap.graph()
    if exclude:
        graph = graph.tolil()
        for i, j in exclude:
            graph[i, j] = 0
        graph = graph.tocsr()
        graph.eliminate_zeros()
    graph_to_goal = graph.T.tocsr()  # edges reversed: search outward from the goal
    dist, pred = dijkstra(graph_to_goal, directed=True, indices=goal, return_predecessors=True)
    next_hop = np.where(pred >= 0, pred, -1).astype(np.int64)
    return RouteField(goal, dist, next_hop)
