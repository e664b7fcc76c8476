"""Growth with size: A* (JPS and plain) time and peak memory from 10^5 to 10^8 cells, and
ADE time against D and against grid size. Writes docs/benchmarks/growth.md and PNGs.

    .venv/bin/python benchmarks/bench_growth.py [--max-cells 1.1e8]

Grids are the sample city's paper grid (400 x 200, margin 1) tiled k x k; the query runs
from the free cell nearest the south-west corner to the one nearest the north-east corner.
Each size runs in a fresh subprocess, so its peak RSS (ru_maxrss) minus the RSS measured
just before the grid is built is the memory that size needs: the tiled grid itself
(1 byte a cell), the padded copy the kernels read, the workspace and the heap.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _common import DOCS, md_table, write_doc

HERE = Path(__file__).resolve().parent


def child(k: int, kernel: str) -> dict:
    import resource

    from uavpath import load_map
    from uavpath.search import warmup
    from uavpath.search.astar import Workspace, astar, prepare
    from uavpath.search.jps import jps

    base = load_map(cell="1e-4deg", margin=1).occupied
    warmup()
    # the ends: near the first tile's first corner and the last tile's last corner, in the
    # base map's largest component (a corner cell may sit in a closed pocket, which made
    # every query here end at once); the tiles repeat it, so the query crosses them all
    bh, bw = base.shape
    sx, sy = _free_near(base, 0, 0, _largest(base))
    gx, gy = _free_near(base, bw - 1, bh - 1, _largest(base))
    rss0 = _rss_now()
    blocked = np.tile(base, (k, k))
    h, w = blocked.shape
    s, g = (sx, sy), (gx + (k - 1) * bw, gy + (k - 1) * bh)
    t0 = time.perf_counter()
    p = prepare(blocked)
    ws = Workspace(blocked.shape, heap_capacity=1 << 16)
    t_setup = time.perf_counter() - t0
    fn = jps if kernel == "jps" else astar
    t0 = time.perf_counter()
    cost, path, expanded = fn(p, s, g, workspace=ws)
    t_query = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {
        "k": k,
        "cells": h * w,
        "width": w,
        "height": h,
        "kernel": kernel,
        "setup_s": t_setup,
        "query_s": t_query,
        "cost": cost,
        "expanded": expanded,
        "bytes_per_cell": (peak - rss0) / (h * w),
        "heap": len(ws.heap_k),
    }


def _rss_now() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def _largest(b):
    """Mask of the largest 4-connected component of free cells (without corner cutting,
    8-connected moves join the same cells as 4-connected ones)."""
    from scipy import ndimage

    labels, n = ndimage.label(~b)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    return labels == int(np.argmax(sizes))


def _free_near(b, x, y, allowed=None):
    h, w = b.shape
    ok = ~b if allowed is None else allowed
    for r in range(max(h, w)):
        ys, xs = np.nonzero(ok[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1])
        if len(xs):
            return int(xs[0] + max(0, x - r)), int(ys[0] + max(0, y - r))
    raise RuntimeError("no free cell")


def ade_rows(seeds: int) -> list[list]:
    from uavpath import load_map
    from uavpath.planners import plan, warmup
    from uavpath.world.georef import GeoRef
    from uavpath.world.grid import Grid

    warmup()
    base = load_map(cell="1e-4deg", margin=1)
    rows = []
    for k in (1, 2, 4):
        occ = np.tile(base.occupied, (k, k))
        grid = Grid(occ, occ, np.zeros(occ.shape, np.float32), GeoRef("none", 1.0))
        s = grid.nearest_free(73, 28)
        g = grid.nearest_free(occ.shape[1] - 66, occ.shape[0] - 24)
        a = plan(grid, s, g, "astar")
        for d in (2, 4, 6, 9):
            plan(grid, s, g, "ade", rng=0, regions=d, iterations=1)
            ts, cs = [], []
            for seed in range(seeds):
                r = plan(grid, s, g, "ade", rng=seed, regions=d)
                ts.append(r.seconds)
                cs.append(r.cost)
            gap = 100 * (np.mean(cs) / a.cost - 1)
            gap = 0.0 if abs(gap) < 1e-9 else gap  # JPS and A* round one cost differently
            rows.append([occ.size, d, float(np.median(ts)), gap, a.seconds])
            print(
                f"ADE {occ.shape[1]} x {occ.shape[0]} D={d}: median {np.median(ts):.3f} s, "
                f"mean cost {rows[-1][3]:+.2f}% vs A* (A* {a.seconds * 1e3:.2f} ms)",
                flush=True,
            )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-cells", type=float, default=1.1e8)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--child", nargs=2, metavar=("K", "KERNEL"))
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(int(args.child[0]), args.child[1])))
        return
    ks = [1, 2, 4, 7, 11, 18, 25, 36]
    runs = []
    for kernel in ("jps", "astar"):
        for k in ks:
            cells = 80_000 * k * k
            if cells > args.max_cells or (kernel == "astar" and cells > 3e7):
                continue
            out = subprocess.run(
                [sys.executable, __file__, "--child", str(k), kernel],
                capture_output=True,
                text=True,
                check=True,
                cwd=HERE,
            )
            r = json.loads(out.stdout.strip().splitlines()[-1])
            if not math.isfinite(r["cost"]):  # a query that ends at once measures nothing
                raise SystemExit(f"{kernel} on {r['width']} x {r['height']}: no path")
            runs.append(r)
            print(
                f"{kernel:5s} {r['width']:>6} x {r['height']:<6} {r['cells']:>11,} cells: "
                f"query {r['query_s'] * 1e3:10.1f} ms, setup {r['setup_s'] * 1e3:8.1f} ms, "
                f"{r['bytes_per_cell']:.2f} B/cell, {r['expanded']:,} expanded",
                flush=True,
            )
    ade = ade_rows(args.seeds)
    _plots(runs, ade)
    body = (
        "A* corner-to-corner queries on the tiled city grid (one run per size, fresh process):\n\n"
        + md_table(
            ["kernel", "grid", "cells", "query ms", "setup ms", "peak bytes/cell", "expanded"],
            [
                [
                    r["kernel"],
                    f"{r['width']} x {r['height']}",
                    f"{r['cells']:,}",
                    f"{r['query_s'] * 1e3:.1f}",
                    f"{r['setup_s'] * 1e3:.1f}",
                    f"{r['bytes_per_cell']:.2f}",
                    f"{r['expanded']:,}",
                ]
                for r in runs
            ],
        )
        + "\n\n![A* growth](growth.png)\n\nADE (paper defaults) against D and grid size, "
        f"median of {args.seeds} seeds:\n\n"
        + md_table(
            ["cells", "D", "median s", "mean cost vs A* %", "A* (JPS) s"],
            [[f"{c:,}", d, f"{t:.3f}", f"{gap:+.2f}", f"{a:.4f}"] for c, d, t, gap, a in ade],
        )
        + "\n\n![ADE growth](ade.png)\n"
    )
    cmd = ".venv/bin/python benchmarks/bench_growth.py"
    print(f"wrote {write_doc('growth.md', 'Growth with grid size', cmd, body)}")


def _plots(runs, ade) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    DOCS.mkdir(parents=True, exist_ok=True)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    for kernel, style in (("jps", "o-"), ("astar", "s--")):
        rs = [r for r in runs if r["kernel"] == kernel]
        if not rs:
            continue
        a1.loglog([r["cells"] for r in rs], [r["query_s"] for r in rs], style, label=kernel)
        a2.semilogx(
            [r["cells"] for r in rs], [r["bytes_per_cell"] for r in rs], style, label=kernel
        )
    a1.set_xlabel("cells")
    a1.set_ylabel("corner-to-corner query, s")
    a1.grid(alpha=0.3, which="both")
    a1.legend()
    a2.axhline(16, color="red", lw=0.8, ls=":", label="16 B/cell target")
    a2.set_xlabel("cells")
    a2.set_ylabel("peak memory, bytes per cell")
    a2.grid(alpha=0.3, which="both")
    a2.legend()
    fig.tight_layout()
    fig.savefig(DOCS / "growth.png")
    plt.close(fig)
    fig, (b1, b2) = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    sizes = sorted({r[0] for r in ade})
    for c in sizes:
        rs = [r for r in ade if r[0] == c]
        b1.plot([r[1] for r in rs], [r[2] for r in rs], "o-", label=f"{c:,} cells")
    b1.set_xlabel("regions D")
    b1.set_ylabel("ADE run, s (median)")
    b1.grid(alpha=0.3)
    b1.legend(fontsize=8)
    for d in sorted({r[1] for r in ade}):
        rs = [r for r in ade if r[1] == d]
        b2.loglog([r[0] for r in rs], [r[2] for r in rs], "o-", label=f"D={d}")
    b2.set_xlabel("cells")
    b2.set_ylabel("ADE run, s (median)")
    b2.grid(alpha=0.3, which="both")
    b2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(DOCS / "ade.png")
    plt.close(fig)


if __name__ == "__main__":
    main()
