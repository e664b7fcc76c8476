"""Correctness suite: every scenario of the Moving AI street maps in ../shared.

For each map, the share of scenarios whose cost equals the listed optimal length (relative
tolerance 1e-6) and the median time per query; writes docs/benchmarks/movingai.md.

    .venv/bin/python benchmarks/bench_movingai.py [--kernel jps|astar] [--limit N]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

from _common import MOVINGAI, md_table, write_doc

from uavpath.search import warmup
from uavpath.search.astar import Workspace, astar, prepare
from uavpath.search.jps import jps
from uavpath.world.movingai import read_map, read_scen


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--kernel", choices=["jps", "astar"], default="jps")
    ap.add_argument("--limit", type=int, default=None, help="scenarios per map (default: all)")
    args = ap.parse_args()
    if not MOVINGAI.is_dir():
        print(f"Moving AI street benchmark not found at {MOVINGAI}: nothing to run")
        return 0
    fn = jps if args.kernel == "jps" else astar
    warmup()
    t_all = time.perf_counter()
    rows, total, good, times = [], 0, 0, []
    for mp in sorted(MOVINGAI.glob("*.map")):
        blocked = read_map(mp)
        scen = read_scen(mp.with_name(mp.name + ".scen"))[: args.limit]
        p, ws = prepare(blocked), Workspace(blocked.shape)
        ok, ts = 0, []
        for s in scen:
            t0 = time.perf_counter()
            cost = fn(p, s.start, s.goal, workspace=ws)[0]
            ts.append(time.perf_counter() - t0)
            ok += math.isclose(cost, s.optimal, rel_tol=1e-6, abs_tol=1e-6)
        total += len(scen)
        good += ok
        times += ts
        rows.append(
            [
                mp.stem,
                f"{blocked.shape[1]} x {blocked.shape[0]}",
                len(scen),
                ok,
                f"{100 * ok / len(scen):.2f}%",
                f"{statistics.median(ts) * 1e3:.3f}",
                f"{max(ts) * 1e3:.2f}",
            ]
        )
        print(
            f"{mp.stem:22s} {ok}/{len(scen)} optimal, median {statistics.median(ts) * 1e3:.3f} ms",
            flush=True,
        )
    wall = time.perf_counter() - t_all
    summary = (
        f"{good} of {total} scenarios optimal ({100 * good / total:.3f}%), median "
        f"{statistics.median(times) * 1e3:.3f} ms per query, whole suite {wall:.1f} s "
        f"(kernel: {args.kernel})"
    )
    print(summary)
    body = (
        summary
        + "\n\n"
        + md_table(["map", "size", "scenarios", "optimal", "share", "median ms", "max ms"], rows)
    )
    out = write_doc(
        f"movingai-{args.kernel}.md",
        "Moving AI street benchmark: correctness",
        f".venv/bin/python benchmarks/bench_movingai.py --kernel {args.kernel}",
        body,
    )
    print(f"wrote {out}")
    return 0 if good == total else 1


if __name__ == "__main__":
    sys.exit(main())
