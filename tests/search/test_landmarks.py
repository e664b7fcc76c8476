"""Landmark distance fields (ALT) and widened bands: the same exact costs, by other means."""

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from tests.helpers import assert_valid_path, grid_graph
from uavpath.search.astar import astar
from uavpath.search.core import Workspace, distance_fields, prepare, projection
from uavpath.search.jps import jps
from uavpath.search.regions import WIDEN_FIRST, region_batch, region_bounds, region_path


def _unpad(field, h, w):
    return field.reshape(h + 2, w + 2)[1:-1, 1:-1]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_queue_field_is_the_heap_field_bit_for_bit(seed):
    # Uniform grids get their fields from two FIFO queues, not the heap; the costs must be
    # the same floats (so ADE's bounds and runs do not change), also when the rings grow.
    from uavpath.search.core import distance_field, uniform_distance_field

    rng = np.random.default_rng(seed)
    h, w = (1, 40) if seed == 3 else (45, 61)
    blocked = rng.random((h, w)) < [0.0, 0.2, 0.4, 0.0][seed]
    p = prepare(blocked)
    free = np.argwhere(~blocked)
    y, x = free[rng.integers(len(free))]
    start = (y + 1) * p.pw + x + 1
    heap = np.empty(p.pad.shape[0])
    hk, hi = np.empty(1 << 16), np.empty(1 << 16, np.int64)
    assert distance_field(p.pad, p.pw, None, start, heap, hk, hi) == 0
    for cap in (1, 2, 4096):
        queue = np.empty(p.pad.shape[0])
        uniform_distance_field(p.pad, p.pw, start, queue, cap)
        assert np.array_equal(queue, heap)
    assert np.isfinite(heap).sum() > 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distance_fields_are_dijkstra(seed):
    rng = np.random.default_rng(seed)
    h, w = 37, 53
    blocked = rng.random((h, w)) < 0.3
    free = np.argwhere(~blocked)
    cells = [tuple(free[i][::-1]) for i in rng.choice(len(free), 3, replace=False)]
    fields = distance_fields(prepare(blocked), cells)
    graph = grid_graph(blocked)
    for (x, y), f in zip(cells, fields, strict=True):
        ref = dijkstra(graph, directed=False, indices=y * w + x).reshape(h, w)
        got = _unpad(f, h, w)
        assert np.array_equal(np.isinf(got), np.isinf(ref))  # unreachable and blocked: inf
        ok = np.isfinite(ref)
        np.testing.assert_allclose(got[ok], ref[ok], rtol=1e-12)
        assert np.all(np.isinf(f.reshape(h + 2, w + 2)[[0, -1]]))  # the border


@pytest.mark.parametrize("search", [astar, jps])
def test_landmarks_keep_searches_exact_and_expand_fewer_cells(search):
    rng = np.random.default_rng(7)
    h, w = 60, 80
    blocked = rng.random((h, w)) < 0.25
    p, ws = prepare(blocked), Workspace(blocked.shape)
    free = np.argwhere(~blocked)
    ends = [tuple(free[i][::-1]) for i in rng.choice(len(free), 2, replace=False)]
    lm = distance_fields(p, ends)
    dist = dijkstra(grid_graph(blocked), directed=False)
    tp = projection(blocked.shape, ends[0], (0.6, 0.8))
    plain = with_lm = 0
    for _ in range(60):
        a, b = (tuple(free[i][::-1]) for i in rng.choice(len(free), 2, replace=False))
        ref = dist[a[1] * w + a[0], b[1] * w + b[0]]
        c0, p0, e0 = search(p, a, b, workspace=ws)
        c1, p1, e1 = search(p, a, b, workspace=ws, landmarks=lm)
        if math.isinf(ref):
            assert p0 is None and p1 is None
            continue
        assert c1 == pytest.approx(ref, rel=1e-12) and c0 == pytest.approx(ref, rel=1e-12)
        assert_valid_path(blocked, p1, a, b)
        plain, with_lm = plain + e0, with_lm + e1
        # in a band too: the same cost with and without landmarks
        t = sorted((tp[(a[1] + 1) * (w + 2) + a[0] + 1], tp[(b[1] + 1) * (w + 2) + b[0] + 1]))
        band = (tp, t[0] - 5.0, t[1] + 5.0)
        cb0, _, _ = search(p, a, b, band=band, workspace=ws)
        cb1, _, _ = search(p, a, b, band=band, workspace=ws, landmarks=lm)
        assert cb1 == pytest.approx(cb0, rel=1e-12) or (math.isinf(cb0) and math.isinf(cb1))
    assert with_lm < plain  # fewer expansions over the queries (not a timing)


def test_a_band_without_a_path_is_widened_before_the_whole_map():
    # An "H": s and g in two chambers that open only outward, so every path leaves the band
    # between them (x in 42..68 for a run along +x with 8 cells of overlap) on both sides,
    # and the way round fits a band widened by WIDEN_FIRST.
    h, w = 300, 300
    blocked = np.zeros((h, w), bool)
    blocked[99, 30:81] = True
    blocked[201, 30:81] = True
    blocked[99:202, 55] = True
    s, g = (50, 150), (60, 150)
    p, ws = prepare(blocked), Workspace(blocked.shape)
    tp = projection(blocked.shape, s, (1.0, 0.0))  # t = x - 50
    lo, hi = 0.0 - 8.0, 10.0 + 8.0
    t = tp.reshape(h + 2, w + 2)[1:-1, 1:-1]

    def band_cost(extra):
        graph = grid_graph(blocked, (t >= lo - extra) & (t <= hi + extra))
        return dijkstra(graph, directed=False, indices=s[1] * w + s[0])[g[1] * w + g[0]]

    assert math.isinf(band_cost(0.0))  # the band itself holds no path
    widened = band_cost(WIDEN_FIRST)
    assert math.isfinite(widened)
    q = np.array([[*s, *g]], dtype=np.int64)
    for lm in (None, distance_fields(p, [s, g])):
        cost = region_batch(p, tp, q, np.array([lo]), np.array([hi]), [ws], landmarks=lm)[0]
        assert cost == pytest.approx(widened, rel=1e-12)
        c, path, _ = region_path(p, tp, s, g, lo, hi, ws, landmarks=lm)
        assert c == pytest.approx(widened, rel=1e-12)
        assert_valid_path(blocked, path, s, g)
        assert np.all(t[path[:, 1], path[:, 0]] >= lo - WIDEN_FIRST)
        assert np.all(t[path[:, 1], path[:, 0]] <= hi + WIDEN_FIRST)


def test_a_widened_band_that_misses_the_whole_grid_path_is_searched():
    # With landmarks the whole grid's path is known before any band is tried, and a band that
    # holds it costs as much, so it is neither flooded nor searched. Here the first widened
    # band holding a path does not hold that one: s's chamber opens at the bottom and through
    # a chimney at the top, g's on its far right (x = 140, outside the band widened by 64)
    # and through a chimney at the top. The short way round leaves the widened band, the long
    # way over the chimneys keeps to it, and the band rule says the long way's cost.
    h, w = 300, 300
    b = np.zeros((h, w), bool)
    b[99, 0:141] = True  # the two chambers' top, bottom and middle walls
    b[201, 30:141] = True
    b[99:202, 55] = True
    b[99:202, 140] = True
    b[140:161, 140] = False  # g's right-hand opening
    for x0 in (3, 98):  # the chimneys, open at y < 3
        b[3:100, x0] = b[3:100, x0 + 4] = True
        b[99, x0 + 1 : x0 + 4] = False
    s, g = (50, 150), (60, 150)
    p, ws = prepare(b), Workspace(b.shape)
    tp = projection(b.shape, s, (1.0, 0.0))  # t = x - 50
    t = _unpad(tp, h, w)
    lo, hi = -8.0, 18.0

    def cost(allowed):
        graph = grid_graph(b, allowed)
        return dijkstra(graph, directed=False, indices=s[1] * w + s[0])[g[1] * w + g[0]]

    def band(extra):
        return (t >= lo - extra) & (t <= hi + extra)

    assert math.isinf(cost(band(0.0)))
    widened, whole = cost(band(WIDEN_FIRST)), cost(None)
    assert whole < widened < math.inf  # the cases this test is about
    q = np.array([[*s, *g]], dtype=np.int64)
    for lm in (None, distance_fields(p, [s, g])):
        got = region_batch(p, tp, q, np.array([lo]), np.array([hi]), [ws], landmarks=lm)[0]
        assert got == pytest.approx(widened, rel=1e-12)
        c, path, _ = region_path(p, tp, s, g, lo, hi, ws, landmarks=lm)
        assert c == got
        assert_valid_path(b, path, s, g, band(WIDEN_FIRST))


def _random_queries(rng, blocked, n, tp):
    h, w = blocked.shape
    free = np.argwhere(~blocked)
    pick = free[rng.choice(len(free), (n, 2))]
    q = np.column_stack([pick[:, 0, 1], pick[:, 0, 0], pick[:, 1, 1], pick[:, 1, 0]])
    ta = tp[(q[:, 1] + 1) * (w + 2) + q[:, 0] + 1]
    tb = tp[(q[:, 3] + 1) * (w + 2) + q[:, 2] + 1]
    return q.astype(np.int64), np.minimum(ta, tb) - 3.0, np.maximum(ta, tb) + 3.0


def _band_rule_cost(blocked, t, lo, hi, src, dst) -> tuple[float, int]:
    """Dijkstra in the band, then in the widened bands, then the whole grid (the band rule);
    returns the cost and how many bands held no path."""
    empty = 0
    for extra in (0.0, 64.0, 512.0, 4096.0, math.inf):
        graph = grid_graph(blocked, (t >= lo - extra) & (t <= hi + extra))
        ref = dijkstra(graph, directed=False, indices=src)[dst]
        if math.isfinite(ref):
            return ref, empty
        empty += 1
    return math.inf, empty


def test_whole_grid_first_gives_the_band_costs_of_dijkstra():
    # With landmarks a region is searched on the whole grid first and its band only when that
    # path leaves it: the costs must still be the band rule's (checked against Dijkstra in the
    # band, then in the widened bands, as tests/search/test_regions.py does without them).
    rng = np.random.default_rng(11)
    h, w = 70, 90
    blocked = rng.random((h, w)) < 0.3
    p, ws = prepare(blocked), Workspace(blocked.shape)
    free = np.argwhere(~blocked)
    lm = distance_fields(p, [tuple(free[i][::-1]) for i in rng.choice(len(free), 2)])
    tp = projection(blocked.shape, (0, 0), (0.8, 0.6))
    q, lo, hi = _random_queries(rng, blocked, 80, tp)
    got = region_batch(p, tp, q, lo, hi, [ws], landmarks=lm)
    t = _unpad(tp, h, w)
    left_band = 0
    for k in range(len(q)):
        src, dst = q[k, 1] * w + q[k, 0], q[k, 3] * w + q[k, 2]
        ref, empty = _band_rule_cost(blocked, t, lo[k], hi[k], src, dst)
        left_band += empty
        if math.isinf(ref):
            assert math.isinf(got[k])
            continue
        assert got[k] == pytest.approx(ref, rel=1e-12)
        c, path, _ = region_path(p, tp, q[k, :2], q[k, 2:], lo[k], hi[k], ws, landmarks=lm)
        assert c == got[k]  # the same searches, bit for bit
        assert_valid_path(blocked, path, tuple(q[k, :2]), tuple(q[k, 2:]))
    assert left_band > 0  # some bands held no path: the widening was exercised


def test_corridor_searches_give_the_band_costs_of_dijkstra():
    # Queries from the landmark's own cell: the start field's bound is then exact for every
    # query, so each corridor search (JPS within the bound) finds the path. The costs must
    # still be the band rule's, also where that path leaves the band and the band is searched.
    rng = np.random.default_rng(3)
    h, w = 60, 90
    blocked = rng.random((h, w)) < 0.25
    p, ws = prepare(blocked), Workspace(blocked.shape)
    free = np.argwhere(~blocked)
    s0 = tuple(free[rng.integers(len(free))][::-1])
    lm = distance_fields(p, [s0])
    tp = projection(blocked.shape, s0, (0.6, 0.8))
    far = free[np.abs(free[:, 1] - s0[0]) + np.abs(free[:, 0] - s0[1]) > 25]
    goals = far[rng.choice(len(far), 60, replace=False)]
    q = np.array([[s0[0], s0[1], x, y] for y, x in goals], dtype=np.int64)
    tb = tp[(q[:, 3] + 1) * (w + 2) + q[:, 2] + 1]
    lo, hi = np.minimum(0.0, tb) - 2.0, np.maximum(0.0, tb) + 2.0
    got = region_batch(p, tp, q, lo, hi, [ws], landmarks=lm)
    t = _unpad(tp, h, w)
    dist = dijkstra(grid_graph(blocked), directed=False, indices=s0[1] * w + s0[0])
    corridor = left = 0
    for k in range(len(q)):
        dst = q[k, 3] * w + q[k, 2]
        if math.isinf(dist[dst]):
            assert math.isinf(got[k])
            continue
        found, _, _ = jps(p, s0, tuple(q[k, 2:]), workspace=ws, landmarks=lm,
                          within=dist[dst] * (1 + 1e-8))  # fmt: skip
        corridor += math.isfinite(found)
        ref, _ = _band_rule_cost(blocked, t, lo[k], hi[k], s0[1] * w + s0[0], dst)
        left += ref > dist[dst] + 1e-9  # the band costs more: its whole-map path left it
        assert got[k] == pytest.approx(ref, rel=1e-12)
        c, path, _ = region_path(p, tp, q[k, :2], q[k, 2:], lo[k], hi[k], ws, landmarks=lm)
        assert c == got[k]  # the same searches, bit for bit
        assert_valid_path(blocked, path, tuple(q[k, :2]), tuple(q[k, 2:]))
    assert corridor > 40  # the corridor searches found (nearly) every path ...
    assert left > 0  # ... and some left their band, so the band was searched after them


def test_limited_searches_are_exact_or_bound_the_cost_above_the_limit():
    rng = np.random.default_rng(5)
    h, w = 60, 80
    blocked = rng.random((h, w)) < 0.3
    p = prepare(blocked)
    ws = [Workspace(blocked.shape), Workspace(blocked.shape)]
    free = np.argwhere(~blocked)
    lm = distance_fields(p, [tuple(free[i][::-1]) for i in rng.choice(len(free), 2)])
    tp = projection(blocked.shape, (0, 0), (1.0, 0.0))
    q, lo, hi = _random_queries(rng, blocked, 120, tp)
    exact = region_batch(p, tp, q, lo, hi, ws[:1], landmarks=lm)
    ok = np.isfinite(exact)
    q, lo, hi, exact = q[ok], lo[ok], hi[ok], exact[ok]
    limits = exact * rng.uniform(0.5, 1.5, len(exact))
    values, bounded = region_bounds(p, tp, q, lo, hi, limits, ws[:1], landmarks=lm)
    assert bounded.any() and (~bounded).any()
    assert np.array_equal(values[~bounded], exact[~bounded])  # exact where not stopped
    assert np.all(values[bounded] > limits[bounded])  # stopped: above the limit ...
    assert np.all(values[bounded] <= exact[bounded] * (1 + 1e-12))  # ... and a lower bound
    assert not np.any(bounded & (exact <= limits))  # never stopped below its cost
    with ThreadPoolExecutor(2) as ex:  # and the split over threads changes nothing
        v2, b2 = region_bounds(p, tp, q, lo, hi, limits, ws, ex, landmarks=lm)
    assert np.array_equal(v2, values) and np.array_equal(b2, bounded)
