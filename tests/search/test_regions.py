"""Region batches (ADE's searches): kernel choice, threads and fallback never change a cost."""

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from tests.helpers import grid_graph
from uavpath.search.core import Workspace, prepare, projection
from uavpath.search.regions import _connected, region_batch, region_path


@pytest.fixture(scope="module")
def case(city_deg, city_endpoints):
    s, g = city_endpoints
    d = np.subtract(g, s) / np.hypot(*np.subtract(g, s))
    tp = projection(city_deg.shape, s, d)
    rng = np.random.default_rng(2)
    free = np.argwhere(~city_deg.occupied)
    n = 120
    pick = free[rng.integers(len(free), size=(n, 2))]
    q = np.column_stack([pick[:, 0, 1], pick[:, 0, 0], pick[:, 1, 1], pick[:, 1, 0]])
    w = city_deg.width + 2
    t_a = tp[(pick[:, 0, 0] + 1) * w + pick[:, 0, 1] + 1]
    t_b = tp[(pick[:, 1, 0] + 1) * w + pick[:, 1, 1] + 1]
    lo, hi = np.minimum(t_a, t_b) - 3, np.maximum(t_a, t_b) + 3
    return prepare(city_deg.occupied), tp, q, lo, hi


def test_kernel_choice_threads_and_split_do_not_change_costs(case, city_deg):
    p, tp, q, lo, hi = case
    ws = [Workspace(city_deg.shape, 4) for _ in range(3)]
    ref = region_batch(p, tp, q, lo, hi, ws[:1], jps_from=math.inf)  # plain A* only
    for jps_from in (0.0, 40.0):
        # JPS adds a jump's length at once, A* step by step: the same cost up to rounding
        got = region_batch(p, tp, q, lo, hi, ws[:1], jps_from=jps_from)
        np.testing.assert_allclose(got, ref, rtol=1e-12)
    serial = region_batch(p, tp, q, lo, hi, ws[:1])
    with ThreadPoolExecutor(2) as ex:
        assert np.array_equal(region_batch(p, tp, q, lo, hi, ws, ex), serial)  # bit for bit


def test_costs_match_dijkstra_in_the_band_or_the_whole_map(case, city_deg):
    p, tp, q, lo, hi = case
    occ = city_deg.occupied
    h, w = occ.shape
    costs = region_batch(p, tp, q[:25], lo[:25], hi[:25], [Workspace(city_deg.shape)])
    full = grid_graph(occ)
    t = tp.reshape(h + 2, w + 2)[1:-1, 1:-1]
    one = Workspace(city_deg.shape)
    for k in range(25):
        graph = grid_graph(occ, (t >= lo[k]) & (t <= hi[k]))
        src = q[k, 1] * w + q[k, 0]
        dst = q[k, 3] * w + q[k, 2]
        ref = dijkstra(graph, indices=src, directed=False)[dst]
        if math.isinf(ref):  # the band holds no path: the whole map is searched
            ref = dijkstra(full, indices=src, directed=False)[dst]
        c, path, _ = region_path(p, tp, q[k, :2], q[k, 2:4], lo[k], hi[k], one)
        if math.isinf(ref):  # random cells in two components: no path anywhere
            assert math.isinf(costs[k]) and math.isinf(c) and path is None
            continue
        assert costs[k] == pytest.approx(ref, rel=1e-12)
        assert c == costs[k] and tuple(path[0]) == tuple(q[k, :2])


@pytest.mark.parametrize("seed", range(6))
def test_the_band_flood_finds_a_path_exactly_when_dijkstra_does(seed):
    # _connected decides which bands are searched: it must agree with a reference search in
    # the band (scipy on the band's own graph), also when its ring is too small and must grow.
    rng = np.random.default_rng(seed)
    h, w = 40, 50
    blocked = rng.random((h, w)) < 0.35
    p = prepare(blocked)
    ws = Workspace(blocked.shape)
    ang = rng.uniform(0, 2 * math.pi)
    tp = projection(blocked.shape, (w / 2, h / 2), (math.cos(ang), math.sin(ang)))
    t = tp.reshape(h + 2, w + 2)[1:-1, 1:-1]
    free = np.argwhere(~blocked)
    agree = {True: 0, False: 0}
    for _ in range(30):
        (ay, ax), (by, bx) = free[rng.choice(len(free), 2, replace=False)]
        lo = min(t[ay, ax], t[by, bx]) - rng.uniform(0, 4)
        hi = max(t[ay, ax], t[by, bx]) + rng.uniform(0, 4)
        band = grid_graph(blocked, (t >= lo) & (t <= hi))
        ref = dijkstra(band, directed=False, indices=ay * w + ax)[by * w + bx]
        a, b = (ay + 1) * p.pw + ax + 1, (by + 1) * p.pw + bx + 1
        for cap in (1, 4, 4096):
            ring = np.empty(cap, np.int64)
            got = _connected(p.pad, p.pw, tp, lo, hi, a, b, ws.stamp, ws.state, ring)
            while got < 0:
                cap *= 4
                ring = np.empty(cap, np.int64)
                got = _connected(p.pad, p.pw, tp, lo, hi, a, b, ws.stamp, ws.state, ring)
            assert got == int(math.isfinite(ref))
        agree[math.isfinite(ref)] += 1
    assert agree[True] and agree[False]  # both answers were exercised
