"""ADE's region searches: plain A* against JPS by region length, the JPS_FROM threshold and
the band overlap, on the sample city at the paper's grid. Writes docs/benchmarks/regions.md.

    .venv/bin/python benchmarks/bench_regions.py [--seeds 6]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _common import md_table, write_doc

from uavpath import load_map
from uavpath.planners import ade as ade_mod
from uavpath.planners import plan
from uavpath.planners.ade import _Regions
from uavpath.planners.problem import Problem
from uavpath.search import regions as regions_mod
from uavpath.search import warmup
from uavpath.search.regions import region_batch


def per_length(grid, s, g) -> list[list]:
    reg = _Regions(Problem(grid, s, g), ade_mod.DEFAULT_OVERLAP, 1, None)
    rng = np.random.default_rng(0)
    rows = []
    for length in (5, 10, 20, 40, 80, 160, 250):
        a = rng.integers(0, reg.m - length, 2000)
        b = a + length
        q = np.column_stack([reg.cuts[a], reg.cuts[b]])
        lo = np.minimum(reg.t[a], reg.t[b]) - reg.overlap
        hi = np.maximum(reg.t[a], reg.t[b]) + reg.overlap
        res = []
        for jf in (np.inf, 0.0):  # plain A* only, JPS only
            region_batch(reg.prepared, reg.tp, q[:5], lo[:5], hi[:5], reg.workspaces, jps_from=jf)
            t0 = time.perf_counter()
            region_batch(reg.prepared, reg.tp, q, lo, hi, reg.workspaces, jps_from=jf)
            res.append((time.perf_counter() - t0) / len(a) * 1e6)
        rows.append([length, f"{res[0]:.1f}", f"{res[1]:.1f}", "A*" if res[0] < res[1] else "JPS"])
        print(f"region of {length:3d} line cells: A* {res[0]:7.1f} us, JPS {res[1]:7.1f} us")
    return rows


def ade_sweep(grid, s, g, seeds, name, values, regions=(4, 9)) -> list[list]:
    a = plan(grid, s, g, "astar").cost
    rows = []
    for v in values:
        for d in regions:
            kw = {"overlap": float(v)} if name == "overlap" else {}
            if name == "jps_from":
                regions_mod.JPS_FROM = float(v)
            ts, cs = [], []
            for seed in range(seeds):
                r = plan(grid, s, g, "ade", rng=seed, regions=d, workers=1, **kw)
                ts.append(r.seconds)
                cs.append(r.cost)
            gap = 100 * (np.mean(cs) / a - 1)
            rows.append([v, d, f"{statistics.median(ts):.3f}", f"{gap:+.2f}"])
            print(f"{name}={v} D={d}: median {statistics.median(ts):.3f} s, cost {gap:+.2f}% vs A*")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=6)
    args = ap.parse_args()
    grid = load_map(cell="1e-4deg", margin=1)
    s, g = grid.nearest_free(73, 28), grid.nearest_free(335, 177)
    warmup()
    default_jf = regions_mod.JPS_FROM
    lengths = per_length(grid, s, g)
    jf = ade_sweep(grid, s, g, args.seeds, "jps_from", (0, 20, 40, 80, 160, 1e9))
    regions_mod.JPS_FROM = default_jf
    ov = ade_sweep(grid, s, g, args.seeds, "overlap", (0, 2, 4, 8, 16, 32))
    body = (
        "Time per region search in a batch (2,000 random regions of each length along the "
        "start-goal line, band overlap "
        f"{ade_mod.DEFAULT_OVERLAP:g} cells, one thread):\n\n"
        + md_table(["region length (line cells)", "plain A* us", "JPS us", "faster"], lengths)
        + f"\n\nADE run time against the JPS_FROM threshold (octile distance; current default "
        f"{default_jf:g}), one worker, median of {args.seeds} seeds:\n\n"
        + md_table(["JPS_FROM", "D", "median s", "mean cost vs A* %"], jf)
        + "\n\nADE against the band overlap (cells each side):\n\n"
        + md_table(["overlap", "D", "median s", "mean cost vs A* %"], ov)
    )
    out = write_doc(
        "regions.md",
        "ADE region searches: kernel, threshold, overlap",
        ".venv/bin/python benchmarks/bench_regions.py",
        body,
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
