"""The shared search state: the workspace's query counter wrapping before the int32 stamps do."""

import math

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components, dijkstra

from tests.helpers import grid_graph
from uavpath.search.astar import astar
from uavpath.search.core import STAMP_LIMIT, Workspace, prepare
from uavpath.search.jps import jps


@pytest.mark.parametrize("search", [astar, jps])
def test_query_counter_wrap_resets_the_stamps_and_costs_stay_optimal(search):
    rng = np.random.default_rng(5)
    h, w = 30, 40
    blocked = rng.random((h, w)) < 0.2
    # a free cell walled off in the corner: a search to it closes all it can reach, then fails
    blocked[h - 2 :, w - 2 :] = True
    blocked[h - 1, w - 1] = False
    graph = grid_graph(blocked)
    dist = dijkstra(graph, directed=False)
    _, label = connected_components(graph, directed=False)
    label = label.reshape(h, w)
    free = np.argwhere(~blocked)  # (y, x)
    big = np.bincount(label[~blocked]).argmax()
    main = free[label[free[:, 0], free[:, 1]] == big]  # the largest component's cells
    p, ws = prepare(blocked), Workspace(blocked.shape)

    def query(s, g):
        cost, path, _ = search(p, s, g, workspace=ws)
        ref = dist[s[1] * w + s[0], g[1] * w + g[0]]
        if math.isinf(ref):
            assert path is None
        else:
            assert cost == pytest.approx(ref, rel=1e-12)

    def random_queries(n):
        for _ in range(n):
            # distinct ends: jps answers start == goal without a search (no query number)
            i, j = rng.choice(len(main), size=2, replace=False)
            query(tuple(main[i][::-1]), tuple(main[j][::-1]))

    # Query q leaves stamps 2q (open) and 2q + 1 (closed) on the cells it touches; query 1's
    # marks are the ones numbering restarts with. Here query 1 closes the whole component
    # (its goal is unreachable), so without the reset the first query after the wrap would
    # find those cells closed already and miss its path.
    query(tuple(main[0][::-1]), (w - 1, h - 1))
    assert ws.state[0] == 1 and ws.stamp.max() == 3
    ws.state[0] = STAMP_LIMIT - 2
    random_queries(1)  # the last query before the wrap: marks near the top of int32
    assert ws.state[0] == STAMP_LIMIT - 1
    assert ws.stamp.max() == 2 * (STAMP_LIMIT - 1) + 1 < np.iinfo(np.int32).max
    random_queries(20)  # the wrap: stamps cleared, numbering restarts at 1
    assert ws.state[0] == 20
    assert ws.stamp.max() <= 2 * 20 + 1  # no mark of a query before the wrap is left
