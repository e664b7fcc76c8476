"""ADE at city scale: the paper's defaults on the bundled city (5 m, 2 m) and a dense city.

For each grid, the yardstick is one ``scipy.sparse.csgraph.dijkstra`` from the start on the
same movement graph (8-connected, diagonal sqrt 2, no corner cutting; graph built outside
the timing), in the same process. ADE runs with the paper's defaults (NP 80, F 1, CR 0.2,
DE/rand/1, 100 generations) for D = 2, 4, 6, 9 and 5 seeds each; every path is checked
(8-connected, free, no corner cut). Printed and written to docs/benchmarks/ade-scale.md:
median seconds, the ratio to Dijkstra, region searches, mean cost / A*'s optimum.

    .venv/bin/python benchmarks/bench_ade_scale.py [--seeds 5] [--regions 2,4,6,9] [--quick]

The dense city is ``../shared/data/osm/monaco.osm.pbf``; it is skipped (and said so) when
absent.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _common import SHARED, md_table, write_doc
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from uavpath import load_map
from uavpath.planners import Problem, plan, warmup

MONACO = SHARED / "data" / "osm" / "monaco.osm.pbf"


def movement_graph(blocked: np.ndarray):
    """The octile graph without corner cutting, vectorised (numpy only, not uavpath)."""
    h, w = blocked.shape
    pad = np.pad(~blocked, 1, constant_values=False)  # outside the grid: blocked
    cell = pad[1 : h + 1, 1 : w + 1]
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ok = cell & pad[1 + dy : h + 1 + dy, 1 + dx : w + 1 + dx]
        if dx and dy:  # both orthogonal cells the diagonal passes must be free
            ok &= pad[1 : h + 1, 1 + dx : w + 1 + dx] & pad[1 + dy : h + 1 + dy, 1 : w + 1]
        src = idx[ok]
        rows.append(src)
        cols.append(src + dy * w + dx)
        vals.append(np.full(len(src), np.sqrt(2.0) if dx and dy else 1.0))
    r, c, v = (np.concatenate(x) for x in (rows, cols, vals))
    return coo_matrix((v, (r, c)), shape=(h * w, h * w)).tocsr()


def valid(blocked, path, s, g) -> bool:
    if tuple(path[0]) != tuple(s) or tuple(path[-1]) != tuple(g):
        return False
    d = np.diff(path, axis=0)
    if not (np.all(np.abs(d) <= 1) and np.all(np.abs(d).sum(axis=1) >= 1)):
        return False
    if blocked[path[:, 1], path[:, 0]].any():
        return False
    diag = (d[:, 0] != 0) & (d[:, 1] != 0)
    p = path[:-1][diag]
    dd = d[diag]
    return not (
        blocked[p[:, 1], p[:, 0] + dd[:, 0]].any() or blocked[p[:, 1] + dd[:, 1], p[:, 0]].any()
    )


def run_grid(name: str, grid, regions, seeds: int) -> list[list]:
    problem = Problem.paper(grid)
    s, g = problem.start, problem.goal
    graph = movement_graph(grid.occupied)
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        dist = dijkstra(graph, directed=False, indices=s[1] * grid.width + s[0])
        ts.append(time.perf_counter() - t0)
    t_dij = statistics.median(ts)
    opt = plan(problem, "astar").cost
    assert abs(dist[g[1] * grid.width + g[0]] - opt) < 1e-6 * opt, "A* is not optimal"
    print(f"{name}: {grid.width} x {grid.height}, Dijkstra {t_dij:.3f} s, A* cost {opt:.2f}")
    rows = []
    for d in regions:
        times, costs, searches, ok = [], [], [], True
        for seed in range(seeds):
            r = plan(problem, "ade", rng=seed, regions=d)
            times.append(r.seconds)
            costs.append(r.cost)
            searches.append(r.searches)
            ok &= r.status.value == "exact" and valid(grid.occupied, r.path, s, g)
        med = statistics.median(times)
        gap = float(np.mean(costs)) / opt
        print(
            f"  ADE D={d}: {med:.2f} s median ({med / t_dij:.1f}x Dijkstra), "
            f"{statistics.median(searches):.0f} region searches, cost {gap:.4f} x A*"
            + ("" if ok else "  INVALID PATH")
        )
        rows.append(
            [name, f"{grid.width} x {grid.height}", d, f"{med:.3f}", f"{t_dij:.3f}",
             f"{med / t_dij:.1f}", f"{statistics.median(searches):.0f}", f"{gap:.4f}",
             "yes" if ok else "NO"]
        )  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--regions", default="2,4,6,9")
    ap.add_argument("--quick", action="store_true", help="bundled city at 5 m only")
    args = ap.parse_args()
    regions = [int(v) for v in args.regions.split(",")]
    warmup()
    grids = [("bundled city, 5 m", lambda: load_map(cell="5m"))]
    if not args.quick:
        grids.append(("bundled city, 2 m", lambda: load_map(cell="2m")))
        if MONACO.is_file():
            grids.append(("dense city (Monaco), 5 m", lambda: load_map(MONACO, cell="5m")))
        else:
            print(f"dense city skipped: {MONACO} is absent")
    rows = []
    for name, make in grids:
        rows += run_grid(name, make(), regions, args.seeds)
    headers = ["grid", "cells", "D", "ADE s (median)", "Dijkstra s", "ratio", "region searches",
               "mean cost / A*", "paths valid"]  # fmt: skip
    body = (
        "ADE with the paper's defaults (NP 80, F 1, CR 0.2, DE/rand/1, 100 generations), "
        f"{args.seeds} seeds per D, start and goal at the paper's relative positions; the "
        "yardstick is one scipy Dijkstra from the start in the same process.\n\n"
        + md_table(headers, rows)
    )
    if not args.quick:
        p = write_doc(
            "ade-scale.md",
            "ADE at city scale",
            "make bench, or .venv/bin/python benchmarks/bench_ade_scale.py",
            body,
        )
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
