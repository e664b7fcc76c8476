"""The layered (x, y, altitude level) A* against scipy's Dijkstra, and at Monaco's size.

Worlds are synthetic and seeded (the Monaco DEM crop comes with the terrain loader): smooth
hills (a sum of Gaussian bumps, 0 to about 250 m) sampled at the cell corners, and
building-like blocks (rectangles of 3-10 cells on 8 % of the cells, 6-60 m tall, one in
ten a 100-200 m tower) widened by
one cell of margin. A cell's levels, 10 m apart, run from the highest of (its highest corner
+ 30 m, a roof within the margin + 10 m clearance), rounded up, to its lowest corner + 130 m,
rounded down: about 10 levels on flat ground, fewer on slopes and under tall roofs.

* ~1 M nodes (330 x 330 cells of 5 m): A* (reused workspace) against
  ``scipy.sparse.csgraph.dijkstra`` on the same directed graph, built here with numpy (its
  build timed apart and excluded from the ratio), for pairs of nodes far apart (take-off
  level at both ends), with PX4-like weights (5 per metre up, 1 down) and with 1 and 1.
  Scipy's Dijkstra solves the whole single-source problem (it has no target); it is also
  timed with ``limit`` at the goal's cost, where it stops near where a Dijkstra that stops
  at the goal would.
* Monaco's size (2313 x 1377 cells of 5 m, about 30 M nodes), the kernel alone, in a child
  process so that its peak resident memory is its own: grid preparation, workspace, and
  searches corner to corner and between random far pairs; peak RSS and tracemalloc's peak
  of the numpy arrays.

    .venv/bin/python benchmarks/bench_layered.py [--repeat 5] [--pairs 5]
    .venv/bin/python benchmarks/bench_layered.py --heap-ab [--rounds 7]

``--heap-ab`` informs one choice in the kernel and writes no file: the kernel as it is (a
4-ary heap with decrease-key, written out) against the same source with lazy deletion (an
improved node pushed again, stale entries skipped) on a 4-ary heap written out and on the
binary heap of ``uavpath.search.core`` (``heap_pop``, ``heap_push`` calls), and a second copy
of the kernel as an A/A control whose ratio shows the noise; all compiled in this process,
checked to return the same costs, timed on the ~1 M node world's queries in interleaved
rounds, order rotated each round (CPU seconds).
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import re
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
from functools import partial

import numpy as np
from _common import md_table, write_doc

import uavpath.search.layered as layered_mod
from uavpath.search.layered import (
    BYTES_PER_CELL,
    BYTES_PER_NODE,
    LayeredGrid,
    LayeredWorkspace,
    layered_astar,
    move_costs,
)

CELL_M = 5.0
STEP_M = 10.0
MIN_AGL_M, MAX_AGL_M, CLEARANCE_M = 30.0, 130.0, 10.0
WEIGHTS = [(5.0, 1.0), (1.0, 1.0)]  # (climb, descent) per metre


def cpu_timeit(fn, repeat: int, warmup: int = 0) -> tuple[float, object]:
    """Median CPU seconds (``time.process_time``) of ``repeat`` calls after ``warmup``, and the
    last value. CPU time, not wall time: the machine is shared, and both A* and scipy run in
    one thread, so CPU time is what each costs and waiting for the CPU is left out."""
    out = None
    for _ in range(warmup):
        out = fn()
    ts = []
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        ts.append(time.process_time() - t0)
    return statistics.median(ts), out


def terrain_world(w: int, h: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Seeded synthetic (floor, ceil) int32 level arrays [h, w] (see the module docstring)."""
    from scipy.ndimage import maximum_filter

    rng = np.random.default_rng(seed)
    ys = np.arange(h + 1, dtype=np.float64)[:, None] * CELL_M
    xs = np.arange(w + 1, dtype=np.float64)[None, :] * CELL_M
    ground = np.zeros((h + 1, w + 1))
    for _ in range(40):  # hills: Gaussian bumps of 60-600 m radius, up to 120 m high
        cx, cy = rng.uniform(0, w * CELL_M), rng.uniform(0, h * CELL_M)
        r = rng.uniform(60, 600)
        ground += rng.uniform(10, 120) * np.exp(
            -(((xs - cx) ** 2) / (2 * r * r)) - ((ys - cy) ** 2) / (2 * r * r)
        )
    corners = np.stack([ground[:-1, :-1], ground[1:, :-1], ground[:-1, 1:], ground[1:, 1:]])
    gmax, gmin = corners.max(axis=0), corners.min(axis=0)
    roof = np.full((h, w), -np.inf)
    covered = 0
    while covered < 0.08 * w * h:
        bw, bh = rng.integers(3, 11, size=2)
        x0, y0 = rng.integers(0, w - bw), rng.integers(0, h - bh)
        tall = rng.random() < 0.1  # one in ten a tower that no level clears
        top = gmax[y0 : y0 + bh, x0 : x0 + bw].max() + rng.uniform(
            *((100, 200) if tall else (6, 60))
        )
        roof[y0 : y0 + bh, x0 : x0 + bw] = np.maximum(roof[y0 : y0 + bh, x0 : x0 + bw], top)
        covered += bw * bh
    roof = maximum_filter(roof, size=3, mode="nearest")  # one cell of horizontal margin
    low = np.maximum(gmax + MIN_AGL_M, roof + CLEARANCE_M)
    floor = np.ceil(low / STEP_M).astype(np.int32)
    ceil = np.floor((gmin + MAX_AGL_M) / STEP_M).astype(np.int32)
    return floor, ceil


def csgraph(floor: np.ndarray, ceil: np.ndarray, climb: float, descent: float):
    """The same layered graph as a scipy csr matrix, built with numpy from the rules alone
    (its own node numbering: cell by cell in row-major order, levels up inside a cell).
    Returns (csr, node id function (x, y, k) -> int)."""
    from scipy.sparse import csr_matrix

    h, w = floor.shape
    lo = np.full((h + 2, w + 2), 1, np.int64)
    hi = np.zeros((h + 2, w + 2), np.int64)
    lo[1:-1, 1:-1], hi[1:-1, 1:-1] = floor, ceil
    count = np.maximum(hi - lo + 1, 0)
    first = (np.cumsum(count.ravel()) - count.ravel()).reshape(count.shape)
    n = int(count.sum())
    rows, cols, vals = [], [], []

    def add(src_cells, dst_cells, k0, k1, cost):
        # one edge per level k0..k1 of each (src, dst) cell pair
        m = np.maximum(k1 - k0 + 1, 0)
        keep = m > 0
        src_cells, dst_cells, k0, m = src_cells[keep], dst_cells[keep], k0[keep], m[keep]
        rep = np.repeat(np.arange(len(m)), m)
        k = k0[rep] + (np.arange(rep.size) - np.repeat(np.cumsum(m) - m, m))
        rows.append(first.ravel()[src_cells[rep]] + k - lo.ravel()[src_cells[rep]])
        cols.append(first.ravel()[dst_cells[rep]] + k - lo.ravel()[dst_cells[rep]] + 0)
        vals.append(np.full(rep.size, cost))

    yy, xx = np.mgrid[1 : h + 1, 1 : w + 1]
    cell = (yy * (w + 2) + xx).ravel()
    pw = w + 2
    flo, fhi = lo.ravel(), hi.ravel()
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            nb = cell + dy * pw + dx
            k0 = np.maximum(flo[cell], flo[nb])
            k1 = np.minimum(fhi[cell], fhi[nb])
            if dx and dy:  # both orthogonal cells valid at the level too
                a, b = cell + dx, cell + dy * pw
                k0 = np.maximum(k0, np.maximum(flo[a], flo[b]))
                k1 = np.minimum(k1, np.minimum(fhi[a], fhi[b]))
                cost = math.hypot(CELL_M, CELL_M)
            else:
                cost = CELL_M
            add(cell, nb, k0, k1, cost)
    # vertical: k -> k + 1 (climb) and k + 1 -> k (descent) for k in floor..ceil - 1
    m = np.maximum(fhi[cell] - flo[cell], 0)
    rep = np.repeat(cell, m)
    off = np.arange(rep.size) - np.repeat(np.cumsum(m) - m, m)
    lower = first.ravel()[rep] + off
    rows += [lower, lower + 1]
    cols += [lower + 1, lower]
    vals += [np.full(rep.size, climb * STEP_M), np.full(rep.size, descent * STEP_M)]
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    g = csr_matrix((v, (r, c)), shape=(n, n))

    def node(x: int, y: int, k: int) -> int:
        return int(first[y + 1, x + 1] + k - lo[y + 1, x + 1])

    return g, node


def far_pairs(floor, ceil, count, rng):
    """``count`` (start, goal) node pairs at least half the grid's diagonal apart, each at
    its cell's floor (take-off height), on cells with a valid level."""
    h, w = floor.shape
    ok = np.argwhere(ceil >= floor)
    out = []
    while len(out) < count:
        (ay, ax), (by, bx) = ok[rng.integers(len(ok), size=2)]
        if math.hypot(ax - bx, ay - by) >= 0.5 * math.hypot(w, h):
            out.append(
                ((int(ax), int(ay), int(floor[ay, ax])), (int(bx), int(by), int(floor[by, bx])))
            )
    return out


def small_case(args) -> tuple[str, list[float]]:
    floor, ceil = terrain_world(330, 330, seed=1)
    t0 = time.perf_counter()
    grid = LayeredGrid(floor, ceil, cell_m=CELL_M, level_step_m=STEP_M)
    ws = LayeredWorkspace(grid)
    prep = time.perf_counter() - t0
    pairs = far_pairs(floor, ceil, args.pairs, np.random.default_rng(2))
    layered_astar(grid, *pairs[0], climb_cost=1.0, descent_cost=1.0, workspace=ws)  # compile
    rows, ratios = [], []
    per_node: list[tuple[float, int, float]] = []  # (A* s, expansions, scipy s) per query
    for climb, descent in WEIGHTS:
        t0 = time.perf_counter()
        g, node = csgraph(floor, ceil, climb, descent)
        build = time.perf_counter() - t0
        nnz = g.nnz
        assert g.shape[0] == grid.nodes
        from scipy.sparse.csgraph import dijkstra

        for i, (s, t) in enumerate(pairs):
            search = partial(
                layered_astar, grid, s, t, climb_cost=climb, descent_cost=descent, workspace=ws
            )
            ta, r = cpu_timeit(search, args.repeat, 1)
            ts, dist = cpu_timeit(partial(dijkstra, g, indices=node(*s)), args.repeat)
            ref = float(dist[node(*t)])
            limit = ref * (1 + 1e-9)
            tl, _ = cpu_timeit(partial(dijkstra, g, indices=node(*s), limit=limit), args.repeat)
            err = abs(r.cost - ref) / ref if math.isfinite(ref) else (0.0 if not r.found else 1.0)
            ratios.append(ts / ta)
            per_node.append((ta, r.expanded, ts))
            rows.append(
                [
                    f"{climb:g} / {descent:g}",
                    i,
                    f"{r.cost:.1f}",
                    f"{err:.1e}",
                    r.expanded,
                    f"{ta * 1e3:.1f}",
                    f"{ts * 1e3:.0f}",
                    f"{tl * 1e3:.0f}",
                    f"{ts / ta:.1f}",
                    f"{tl / ta:.1f}",
                ]
            )
            print(" | ".join(str(v) for v in rows[-1]), flush=True)
        rows.append(
            [f"{climb:g} / {descent:g}", "csr build s", f"{build:.2f}", "", "", "", "", "", "", ""]
        )
    table = md_table(
        [
            "climb / descent",
            "pair",
            "cost m",
            "rel. diff vs scipy",
            "A* expanded",
            "A* CPU ms",
            "scipy CPU ms",
            "scipy limit CPU ms",
            "scipy / A*",
            "scipy limit / A*",
        ],
        rows,
    )
    cells = floor.size
    astar_ns = sum(a for a, _, _ in per_node) / sum(e for _, e, _ in per_node) * 1e9
    scipy_ns = statistics.median(t for _, _, t in per_node) / grid.nodes * 1e9
    head = (
        f"World: 330 x 330 cells of {CELL_M:g} m, {grid.nodes:,} (cell, level) nodes "
        f"({grid.nodes / cells:.2f} per cell, {grid.slots:,} slots of {grid.levels} levels), "
        f"{int((ceil < floor).sum()):,} cells without a valid level; levels {STEP_M:g} m "
        f"apart; scipy's graph has {nnz:,} edges. LayeredGrid + workspace: {prep * 1e3:.0f} ms "
        f"(excluded). Medians of {args.repeat} runs per pair, CPU time (process_time); the "
        "csr build (numpy) is excluded from the ratios.\n\n"
        f"Median ratio scipy / A*: **{statistics.median(ratios):.0f}x** "
        f"(min {min(ratios):.0f}x, max {max(ratios):.0f}x).\n\n"
        f"Per node, A* took {astar_ns:.0f} ns CPU an expansion and scipy {scipy_ns:.0f} ns "
        "a node of "
        "the graph: the ratio is mostly the share of the nodes A* expands (its octile and "
        "net-climb bound does not see the hills in between, so with dear climbs it expands "
        "up to a tenth of the graph).\n\n"
    )
    return head + table, ratios


def big_child(pairs: int, seed: int) -> dict:
    """The Monaco-size case; run in a child process (``--big-child``). Returns figures."""
    tracemalloc.start()
    t0 = time.perf_counter()
    floor, ceil = terrain_world(2313, 1377, seed=seed)
    world_s = time.perf_counter() - t0
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    grid = LayeredGrid(floor, ceil, cell_m=CELL_M, level_step_m=STEP_M)
    prep_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ws = LayeredWorkspace(grid)
    ws_s = time.perf_counter() - t0
    h, w = floor.shape
    ends = [
        ((0, 0), (w - 1, h - 1)),
        ((w - 1, 0), (0, h - 1)),
    ]
    rng = np.random.default_rng(seed + 1)
    queries = []
    for (ax, ay), (bx, by) in ends:  # nearest cells with a valid level to the corners
        okc = np.argwhere(ceil >= floor)
        a = okc[np.argmin(np.abs(okc[:, 0] - ay) + np.abs(okc[:, 1] - ax))]
        b = okc[np.argmin(np.abs(okc[:, 0] - by) + np.abs(okc[:, 1] - bx))]
        queries.append(
            (
                "corner to corner",
                (int(a[1]), int(a[0]), int(floor[a[0], a[1]])),
                (int(b[1]), int(b[0]), int(floor[b[0], b[1]])),
            )
        )
    queries += [("far pair", s, t) for s, t in far_pairs(floor, ceil, pairs, rng)]
    layered_astar(grid, *queries[0][1:], climb_cost=1.0, descent_cost=1.0, workspace=ws)
    runs = []
    for climb, descent in WEIGHTS:
        for name, s, t in queries:
            t0, c0 = time.perf_counter(), time.process_time()
            r = layered_astar(grid, s, t, climb_cost=climb, descent_cost=descent, workspace=ws)
            cpu = time.process_time() - c0
            runs.append(
                {
                    "weights": f"{climb:g} / {descent:g}",
                    "query": name,
                    "found": r.found,
                    "cost_m": r.cost,
                    "expanded": r.expanded,
                    "seconds": time.perf_counter() - t0,
                    "cpu_seconds": cpu,
                    "heap": len(ws.heap_k),
                }
            )
    _, peak = tracemalloc.get_traced_memory()
    return {
        "cells": int(floor.size),
        "nodes": grid.nodes,
        "world_s": world_s,
        "prep_s": prep_s,
        "workspace_s": ws_s,
        "slots": grid.slots,
        "levels": grid.levels,
        "grid_bytes": grid.memory_bytes(),
        "traced_peak_bytes": peak - base,
        "maxrss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "runs": runs,
    }


def big_case(args) -> str:
    out = subprocess.run(
        [sys.executable, __file__, "--big-child", "--pairs", str(args.pairs)],
        check=True,
        capture_output=True,
        text=True,
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    rows = [
        [
            r["weights"],
            r["query"],
            r["found"],
            f"{r['cost_m']:.0f}",
            f"{r['expanded']:,}",
            f"{r['expanded'] / res['nodes'] * 100:.1f}",
            f"{r['cpu_seconds']:.2f}",
            f"{r['seconds']:.2f}",
        ]
        for r in res["runs"]
    ]
    for r in rows:
        print(" | ".join(str(v) for v in r), flush=True)
    secs = [r["seconds"] for r in res["runs"]]
    cpu = [r["cpu_seconds"] for r in res["runs"]]
    table = md_table(
        [
            "climb / descent",
            "query",
            "found",
            "cost m",
            "expanded",
            "% of nodes",
            "CPU s",
            "wall s",
        ],
        rows,
    )
    return (
        f"World: 2313 x 1377 cells of {CELL_M:g} m (Monaco at 5 m), {res['nodes']:,} nodes "
        f"({res['nodes'] / res['cells']:.2f} per cell). One child process: synthetic world "
        f"{res['world_s']:.1f} s (not the kernel's), LayeredGrid {res['prep_s']:.2f} s, "
        f"workspace {res['workspace_s']:.2f} s; searches (one thread, one workspace "
        f"for all) CPU median {statistics.median(cpu):.2f} s, max {max(cpu):.2f} s; wall "
        f"median {statistics.median(secs):.2f} s, max {max(secs):.2f} s.\n\n"
        f"Memory: {BYTES_PER_NODE} bytes per (cell, level) slot in the workspace "
        f"({res['slots']:,} slots: {res['levels']} levels x padded cells) plus "
        f"{BYTES_PER_CELL} per padded cell in the grid, {res['grid_bytes'] / 1e9:.2f} GB "
        f"for this world ({res['grid_bytes'] / res['nodes']:.1f} bytes per valid node), plus the "
        f"heap (16 bytes an entry; capacity {max(r['heap'] for r in res['runs']):,} entries at "
        f"the end). Peak of numpy allocations after the world was built (tracemalloc): "
        f"{res['traced_peak_bytes'] / 1e9:.2f} GB; peak resident memory of the whole child "
        f"process (Python, numba, the world's float arrays included): "
        f"{res['maxrss_bytes'] / 1e9:.2f} GB.\n\n" + table
    )


# The kernel's heap blocks (its pop with the line after it, and its push or decrease-key).
POP_RE = re.compile(r"        # heap pop, written out.*?no stale entries\n", re.DOTALL)
PUSH_RE = re.compile(
    r"            # heap push or decrease-key, written out.*?pos\[nn\] = q\n", re.DOTALL
)
# Lazy deletion instead of decrease-key: an improved node is pushed again, stale entries
# are skipped when popped. With a 4-ary heap written out, and with the core's binary heap.
LAZY_POP_4 = """\
        node = hc[0]
        n -= 1
        if n > 0:
            lk = hk[n]
            li = hc[n]
            q = 0
            while True:
                c = 4 * q + 1
                if c >= n:
                    break
                m = c
                mk = hk[c]
                for t in range(c + 1, min(c + 4, n)):
                    if hk[t] < mk:
                        mk = hk[t]
                        m = t
                if mk < lk:
                    hk[q] = mk
                    hc[q] = hc[m]
                    q = m
                else:
                    break
            hk[q] = lk
            hc[q] = li
        if stamp[node] == closed_mark:
            continue
        stamp[node] = closed_mark
"""
LAZY_PUSH_4 = """\
            stamp[nn] = open_mark
            if n == cap:
                return HEAP_FULL
            q = n
            n += 1
            while q > 0:
                pq = (q - 1) >> 2
                if key < hk[pq]:
                    hk[q] = hk[pq]
                    hc[q] = hc[pq]
                    q = pq
                else:
                    break
            hk[q] = key
            hc[q] = nn
"""
LAZY_POP_2 = """\
        node, n = heap_pop(hk, hc, n)
        if stamp[node] == closed_mark:
            continue
        stamp[node] = closed_mark
"""
LAZY_PUSH_2 = """\
            stamp[nn] = open_mark
            if n == cap:
                return HEAP_FULL
            n = heap_push(hk, hc, n, key, nn)
"""


def kernel_variants() -> dict:
    """The kernel compiled from its current source: as is (4-ary heap with decrease-key),
    again (A/A), and with lazy deletion on a 4-ary heap and on the core's binary heap."""
    from numba import njit

    from uavpath.search.core import heap_pop, heap_push

    src = inspect.getsource(layered_mod.layered_kernel.py_func)
    src = src[src.index("def layered_kernel(") :]
    if len(POP_RE.findall(src)) != 1 or len(PUSH_RE.findall(src)) != 1:
        raise SystemExit("the kernel's heap blocks were not found: update POP_RE / PUSH_RE")

    def lazy(pop: str, push: str) -> str:
        return PUSH_RE.sub(lambda _: push, POP_RE.sub(lambda _: pop, src))

    out = {}
    for name, text in (
        ("4-ary decrease-key", src),
        ("A/A copy", src),
        ("4-ary lazy", lazy(LAZY_POP_4, LAZY_PUSH_4)),
        ("core binary lazy", lazy(LAZY_POP_2, LAZY_PUSH_2)),
    ):
        ns = dict(vars(layered_mod), heap_pop=heap_pop, heap_push=heap_push)
        exec(compile(text, f"<{name}>", "exec"), ns)
        out[name] = njit(nogil=True)(ns["layered_kernel"])
    return out


def heap_ab(args) -> None:
    floor, ceil = terrain_world(330, 330, seed=1)
    grid = LayeredGrid(floor, ceil, cell_m=CELL_M, level_step_m=STEP_M)
    pairs = far_pairs(floor, ceil, args.pairs, np.random.default_rng(2))
    tables = [move_costs(grid, c, d) for c, d in WEIGHTS]
    kernels = kernel_variants()
    spaces = {name: LayeredWorkspace(grid, heap_capacity=1 << 22) for name in kernels}

    def run(name):
        ws, kern = spaces[name], kernels[name]
        return [
            ws.solve(kern, grid.lo, grid.hi, grid.pw, 0, 0, grid.w, grid.h, mc, *s, *t, ws.pos)
            for mc in tables
            for s, t in pairs
        ]

    ref = run("4-ary decrease-key")
    for name in kernels:
        got = run(name)
        assert np.allclose(got, ref, rtol=1e-12), (name, got, ref)
    names = list(kernels)
    totals: dict[str, list[float]] = {n: [] for n in names}
    for r in range(args.rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            t0 = time.process_time()
            run(name)
            totals[name].append(time.process_time() - t0)
    base = totals["4-ary decrease-key"]
    print(f"{len(ref)} queries, {args.rounds} rounds, CPU seconds per round:")
    for name in names:
        ratios = [a / b for a, b in zip(totals[name], base, strict=True)]
        print(
            f"  {name:18s} median {statistics.median(totals[name]):.3f} s, "
            f"per-round ratio to 4-ary decrease-key: median {statistics.median(ratios):.3f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--heap-ab", action="store_true")
    ap.add_argument("--big-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.heap_ab:
        heap_ab(args)
        return
    if args.big_child:
        print(json.dumps(big_child(args.pairs, seed=7)))
        return
    small, _ = small_case(args)
    big = big_case(args)
    p = write_doc(
        "layered.md",
        "Layered (x, y, altitude level) A* against scipy's Dijkstra",
        "benchmarks/bench_layered.py",
        f"{__doc__.split(chr(10) + chr(10), 1)[1].rsplit(chr(10) + chr(10), 1)[0]}\n\n"
        f"## ~1 M nodes: A* against scipy.sparse.csgraph.dijkstra\n\n{small}\n\n"
        f"## Monaco's size: the kernel alone\n\n{big}",
    )
    print(f"wrote {p}")


if __name__ == "__main__":
    main()
