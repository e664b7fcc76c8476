"""ADE over altitude levels on Monaco against the exact 3D A* of the same problem.

    .venv/bin/python benchmarks/bench_ade_layered.py [--seeds 1 2 3] [--workers 2]

Writes ``docs/benchmarks/ade-layered.md``. The map: ``monaco.osm.pbf`` at 5 m over
``N43E007.hgt`` (SRTM3), ``--agl 30:120`` (10 m levels), clearance 10 m, default height 15 m,
the paper's relative start and goal (``Problem.make``). ADE runs with the paper's defaults
(``ADEOptions()``: NP 80, 100 generations, D = 4, F 0.5, CR 0.9) for each seed; the peers in
the same run are the layered A* (the optimum ADE is measured against: issue 21 asks for
ADE within 0.5 % of it) and the 2D ADE of the flat plan of the same map
(``--assume-flat``). Wall and CPU seconds (``time.process_time``, all threads) of each
planner call, the landmark fields' share measured by wrapping ``layered_field``.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

from _common import SHARED, md_table, write_doc

from uavpath import load_map
from uavpath.options import ADEOptions
from uavpath.planners import Problem, ade_layered, plan

HGT = SHARED / "data" / "dem" / "N43E007.hgt"
OSM = SHARED / "data" / "osm" / "monaco.osm.pbf"
KW = dict(default_height=15.0, clearance=10.0)


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        hills = load_map(OSM, terrain=str(HGT), agl="30:120", **KW)
        flat = load_map(OSM, assume_flat=True, **KW)
    p3, p2 = Problem.make(hills), Problem.make(flat)
    _ = p3.layered  # built outside the timings (the A* and ADE share it)
    a3, a3_wall, a3_cpu = timed(lambda: plan(p3, "astar"))
    field_s: list[float] = []
    original = ade_layered.layered_field

    def wrapped(*a, **k):
        t = time.perf_counter()
        out = original(*a, **k)
        field_s.append(time.perf_counter() - t)
        return out

    ade_layered.layered_field = wrapped
    rows, gaps, walls = [], [], []
    for seed in args.seeds:
        field_s.clear()
        opts = ADEOptions(workers=args.workers)
        r, wall, cpu = timed(lambda s=seed, o=opts: plan(p3, "ade", rng=s, options=o))
        gap = 100.0 * (r.cost / a3.cost - 1.0)  # below 0 by rounding only: A* is within 1e-12
        gaps.append(gap)
        walls.append(wall)
        rows.append([f"ADE 3D, seed {seed}", r.status.value, f"{r.cost:.3f}", f"{gap:.2g}",
                     r.searches, f"{wall:.1f}", f"{cpu:.1f}",
                     f"{max(field_s):.1f} (2 threads)" if field_s else "-"])  # fmt: skip
    ade_layered.layered_field = original
    rows.append(["layered A*", a3.status.value, f"{a3.cost:.3f}", "0", 1, f"{a3_wall:.1f}",
                 f"{a3_cpu:.1f}", "-"])  # fmt: skip
    r2, w2, c2 = timed(lambda: plan(p2, "ade", rng=args.seeds[0], options=ADEOptions()))
    a2 = plan(p2, "astar")
    rows.append([f"ADE 2D (flat map), seed {args.seeds[0]}", r2.status.value,
                 f"{r2.cost:.3f} cells", f"{100.0 * (r2.cost / a2.cost - 1.0):.2g}",
                 r2.searches, f"{w2:.1f}", f"{c2:.1f}", "-"])  # fmt: skip
    lg = p3.layered
    body = (
        f"Monaco at 5 m ({hills.width} x {hills.height} cells), `--agl 30:120`: "
        f"{lg.nodes:,} (cell, level) nodes in {lg.slots:,} slots, start {p3.start}, goal "
        f"{p3.goal}. ADE: the paper's defaults, {args.workers} workers.\n\n"
        + md_table(
            [
                "planner",
                "status",
                "cost (m)",
                "gap to A* %",
                "searches",
                "wall s",
                "CPU s",
                "landmark fields s",
            ],
            rows,
        )  # fmt: skip
        + f"\n\nMedian over seeds: gap {statistics.median(gaps):.2g} %, wall "
        f"{statistics.median(walls):.1f} s; ADE 3D / layered A* wall: "
        f"{statistics.median(walls) / a3_wall:.0f}x."
    )
    print(body)
    cmd = "python benchmarks/bench_ade_layered.py --seeds " + " ".join(map(str, args.seeds))
    print(f"wrote {write_doc('ade-layered.md', 'ADE over altitude levels on Monaco', cmd, body)}")


if __name__ == "__main__":
    main()
