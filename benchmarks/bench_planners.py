"""A* query and full ADE runs on the sample city at the paper's grid (1e-4 deg, 400 x 200).

Prints the median time of one A* query (buffers reused, as a server would), the median of one
full ADE run per D with the paper's defaults, and ADE's mean cost over 20 seeds relative to
A*'s optimum (the paper saw +2.9 % for D = 4).

    .venv/bin/python benchmarks/bench_planners.py [--seeds 20] [--regions 2,4,6,9]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _common import md_table, timeit, write_doc

from uavpath import load_map
from uavpath.planners import plan
from uavpath.search import warmup
from uavpath.search.astar import Workspace, astar, prepare
from uavpath.search.jps import jps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--regions", default="2,4,6,9")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    grid = load_map(cell="1e-4deg", margin=1)
    s, g = grid.nearest_free(73, 28), grid.nearest_free(335, 177)
    warmup()
    p, ws = prepare(grid.occupied), Workspace(grid.shape)
    print(f"grid {grid.width} x {grid.height}, start {s} goal {g}")
    rows = []
    for name, fn in (("JPS (uavpath A* default)", jps), ("plain A*", astar)):
        med, lo, hi, (cost, _, expanded) = timeit(lambda f=fn: f(p, s, g, workspace=ws), 51)
        print(
            f"{name}: median {med * 1e3:.3f} ms (min {lo * 1e3:.3f}, max {hi * 1e3:.3f}), "
            f"cost {cost:.3f}, {expanded} expansions"
        )
        rows.append([f"{name}, one query", f"{med * 1e3:.3f}", f"{cost:.3f}", "0.0", "-"])
    for d in [int(v) for v in args.regions.split(",")]:
        plan(grid, s, g, "ade", rng=0, regions=d, iterations=2, workers=args.workers)  # warm
        times, costs = [], []
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            r = plan(grid, s, g, "ade", rng=seed, regions=d, workers=args.workers)
            times.append(time.perf_counter() - t0)
            costs.append(r.cost)
        gap = 100 * (np.mean(costs) / cost - 1)
        gap = 0.0 if abs(gap) < 1e-9 else gap  # JPS and A* round the same cost differently
        print(
            f"ADE D={d}: median {statistics.median(times):.3f} s over {args.seeds} seeds, "
            f"mean cost {np.mean(costs):.3f} (+{gap:.2f}% vs A*), best {min(costs):.3f}"
        )
        rows.append(
            [
                f"ADE D={d} (full run)",
                f"{statistics.median(times) * 1e3:.1f}",
                f"{np.mean(costs):.3f}",
                f"{gap:.2f}",
                f"{min(costs):.3f}",
            ]
        )
    body = md_table(["planner", "median ms", "mean cost (cells)", "vs A* %", "best"], rows)
    out = write_doc(
        "planners.md",
        "A* and ADE on the sample city, paper's grid",
        "make bench  (or .venv/bin/python benchmarks/bench_planners.py)",
        body,
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
