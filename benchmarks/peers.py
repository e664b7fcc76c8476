"""Adapters for the libraries people would use instead of uavpath, on one blocked grid.

Each adapter takes a bool grid ``blocked[y, x]`` and returns ``setup()`` -> ``query(s, g)``
where ``query`` returns the path as (x, y) cells (or None). Costs are then measured by the
same function for everyone (:func:`evaluate`), under uavpath's movement rule.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix

SQRT2 = math.sqrt(2.0)


def octile_graph(blocked: np.ndarray) -> csr_matrix:
    """The no-corner-cutting octile graph as a sparse matrix (vectorised)."""
    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        ys = slice(0, h - dy)
        xs = slice(max(0, -dx), w - max(0, dx))
        a = free[ys, xs]
        b = free[dy:h, max(0, dx) : w - max(0, -dx) if dx < 0 else w][:, : a.shape[1]]
        ok = a & b
        if dx and dy:
            c1 = free[ys, max(0, dx) : w - max(0, -dx) if dx < 0 else w][:, : a.shape[1]]
            c2 = free[dy:h, xs]
            ok &= c1 & c2
        src = idx[ys, xs][ok]
        dst = idx[dy:h, max(0, dx) : w - max(0, -dx) if dx < 0 else w][:, : a.shape[1]][ok]
        rows.append(src)
        cols.append(dst)
        vals.append(np.full(len(src), SQRT2 if dx and dy else 1.0))
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    m = csr_matrix(
        (np.concatenate([v, v]), (np.concatenate([r, c]), np.concatenate([c, r]))),
        shape=(h * w, h * w),
    )
    return m


def evaluate(blocked: np.ndarray, path) -> tuple[float, int]:
    """Cost of a path (x, y) under the octile rule, and how many steps break the rule."""
    if path is None or len(path) == 0:
        return math.inf, 0
    p = np.asarray(path, dtype=np.int64)
    d = p[1:] - p[:-1]
    cost = 0.0
    bad = int(blocked[p[:, 1], p[:, 0]].sum())
    for (x, y), (dx, dy) in zip(p[:-1], d, strict=True):
        if abs(dx) > 1 or abs(dy) > 1 or (dx == 0 and dy == 0):
            bad += 1
        if dx and dy:
            cost += SQRT2
            if blocked[y, x + dx] or blocked[y + dy, x]:
                bad += 1  # clips a blocked corner
        else:
            cost += 1.0
    return cost, bad


def uavpath_jps(blocked):
    from uavpath.search.astar import Workspace, prepare
    from uavpath.search.jps import jps

    def setup():
        p, ws = prepare(blocked), Workspace(blocked.shape)
        return lambda s, g: jps(p, s, g, workspace=ws)[1]

    return setup


def uavpath_astar(blocked):
    from uavpath.search.astar import Workspace, astar, prepare

    def setup():
        p, ws = prepare(blocked), Workspace(blocked.shape)
        return lambda s, g: astar(p, s, g, workspace=ws)[1]

    return setup


def uavpath_astar_cutting(blocked):
    from uavpath.search.astar import Workspace, astar, prepare

    def setup():
        p, ws = prepare(blocked), Workspace(blocked.shape)
        return lambda s, g: astar(p, s, g, workspace=ws, corner_cutting=True)[1]

    return setup


def tcod_astar(blocked):
    import tcod.path

    def setup():
        # tcod's old AStar reads cost[x, y] with 0 = blocked; diagonal multiplier sqrt 2.
        cost = np.ascontiguousarray((~blocked).T.astype(np.int8))
        astar = tcod.path.AStar(cost, diagonal=SQRT2)

        def query(s, g):
            p = astar.get_path(int(s[0]), int(s[1]), int(g[0]), int(g[1]))
            return [tuple(s)] + [tuple(c) for c in p] if p else None

        return query

    return setup


def pyastar2d_astar(blocked):
    import pyastar2d

    def setup():
        w = np.where(blocked, np.inf, 1.0).astype(np.float32)

        def query(s, g):
            p = pyastar2d.astar_path(
                w, (int(s[1]), int(s[0])), (int(g[1]), int(g[0])), allow_diagonal=True
            )
            return None if p is None else p[:, ::-1]

        return query

    return setup


def skimage_mcp(blocked):
    from skimage.graph import MCP_Geometric

    def setup():
        costs = np.where(blocked, np.inf, 1.0)

        def query(s, g):
            m = MCP_Geometric(costs, fully_connected=True)
            m.find_costs([(int(s[1]), int(s[0]))], [(int(g[1]), int(g[0]))])
            return np.asarray(m.traceback((int(g[1]), int(g[0]))))[:, ::-1]

        return query

    return setup


def pathfinding_astar(blocked):
    from pathfinding.core.diagonal_movement import DiagonalMovement
    from pathfinding.core.grid import Grid
    from pathfinding.finder.a_star import AStarFinder

    def setup():
        grid = Grid(matrix=(~blocked).astype(int).tolist())
        finder = AStarFinder(diagonal_movement=DiagonalMovement.only_when_no_obstacle)

        def query(s, g):
            grid.cleanup()
            path, _ = finder.find_path(
                grid.node(int(s[0]), int(s[1])), grid.node(int(g[0]), int(g[1])), grid
            )
            return [(n.x, n.y) for n in path] if path else None

        return query

    return setup


def scipy_dijkstra(blocked):
    from scipy.sparse.csgraph import dijkstra

    def setup():
        graph = octile_graph(blocked)
        w = blocked.shape[1]

        def query(s, g):
            src = int(s[1]) * w + int(s[0])
            _, pred = dijkstra(graph, indices=src, return_predecessors=True)
            cur = int(g[1]) * w + int(g[0])
            if pred[cur] < 0 and cur != src:
                return None
            out = [cur]
            while cur != src:
                cur = int(pred[cur])
                out.append(cur)
            out = np.array(out[::-1])
            return np.column_stack([out % w, out // w])

        return query

    return setup


def networkx_astar(blocked):
    import networkx as nx

    def setup():
        graph = octile_graph(blocked)
        G = nx.from_scipy_sparse_array(graph)
        w = blocked.shape[1]

        def h(a, b):
            ax, ay, bx, by = a % w, a // w, b % w, b // w
            dx, dy = abs(ax - bx), abs(ay - by)
            return max(dx, dy) + (SQRT2 - 1) * min(dx, dy)

        def query(s, g):
            p = nx.astar_path(
                G,
                int(s[1]) * w + int(s[0]),
                int(g[1]) * w + int(g[0]),
                heuristic=h,
                weight="weight",
            )
            p = np.array(p)
            return np.column_stack([p % w, p // w])

        return query

    return setup


#: name -> (adapter, movement rule it implements, largest grid (cells) it is run on)
PEERS = {
    "uavpath JPS": (uavpath_jps, "octile, no corner cutting", None),
    "uavpath A*": (uavpath_astar, "octile, no corner cutting", None),
    "uavpath A*, corner_cutting=True": (uavpath_astar_cutting, "octile, cuts corners", None),
    "python-tcod AStar": (tcod_astar, "octile, cuts corners", None),
    "pyastar2d": (pyastar2d_astar, "diagonal costs 1, cuts corners", None),
    "scikit-image MCP_Geometric": (skimage_mcp, "octile (Dijkstra), cuts corners", None),
    "scipy csgraph.dijkstra": (scipy_dijkstra, "octile, no corner cutting", 2_000_000),
    "python-pathfinding AStar": (pathfinding_astar, "octile, no corner cutting", 100_000),
    "networkx astar_path": (networkx_astar, "octile, no corner cutting", 100_000),
}
