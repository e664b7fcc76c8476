"""uavpath's A* against the libraries people would use instead: same grid, same query, same
process. Prints and writes docs/benchmarks/peers.md.

    .venv/bin/python benchmarks/bench_peers.py [--budget 2.0]

Grids: the sample city at the paper's grid (400 x 200), the same area 4x finer (1600 x 800,
margin 4 cells = the same metres), and Moving AI Berlin_0_1024 (read from ../shared; skipped
with a message when it is absent). "optimal" means: the path obeys uavpath's movement rule
(octile, no corner cutting) and its cost equals the optimum under that rule.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from _common import MOVINGAI, md_table, write_doc
from peers import PEERS, evaluate

from uavpath import load_map
from uavpath.search import warmup
from uavpath.world.movingai import read_map, read_scen


def grids():
    city = load_map(cell="1e-4deg", margin=1)
    s, g = city.nearest_free(73, 28), city.nearest_free(335, 177)
    yield "sample city, paper grid", np.ascontiguousarray(city.occupied), s, g
    fine = load_map(cell="2.5e-5deg", margin=4)
    yield (
        "sample city, 4x finer",
        np.ascontiguousarray(fine.occupied),
        fine.nearest_free(4 * s[0] + 2, 4 * s[1] + 2),
        fine.nearest_free(4 * g[0] + 2, 4 * g[1] + 2),
    )
    path = MOVINGAI / "Berlin_0_1024.map"
    if not path.exists():
        print(f"(skipping the Moving AI 1024 grid: {path} is absent)")
        return
    b = read_map(path)
    sc = max(read_scen(path.with_name(path.name + ".scen")), key=lambda s: s.optimal)
    yield "Moving AI Berlin_0_1024", b, sc.start, sc.goal


def measure(query, s, g, budget: float):
    ts = []
    t_end = time.perf_counter() + budget
    path = None
    while len(ts) < 3 or (time.perf_counter() < t_end and len(ts) < 51):
        t0 = time.perf_counter()
        path = query(s, g)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), max(ts), len(ts), path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=2.0, help="seconds of repeats per peer")
    args = ap.parse_args()
    warmup()
    sections = []
    headline = []
    for title, blocked, s, g in grids():
        h, w = blocked.shape
        print(f"\n## {title}: {w} x {h}, {s} -> {g}")
        results = []
        for name, (adapter, rule, cap) in PEERS.items():
            if cap is not None and blocked.size > cap:
                results.append([name, rule, "-", "-", "-", "-", "-", f"skipped (> {cap:,} cells)"])
                continue
            t0 = time.perf_counter()
            query = adapter(blocked)()
            setup = time.perf_counter() - t0
            query(s, g)  # first call: JIT, caches
            med, lo, hi, n, path = measure(query, s, g, args.budget)
            cost, bad = evaluate(blocked, path)
            results.append([name, rule, med, lo, hi, setup, cost, bad, n])
            print(
                f"{name:28s} median {med * 1e3:9.3f} ms  [{lo * 1e3:.3f}, {hi * 1e3:.3f}] "
                f"setup {setup * 1e3:8.1f} ms  cost {cost:.4f}  rule breaks {bad}  n={n}"
            )
        ours = next(r for r in results if r[0] == "uavpath JPS")
        best = ours[6]
        cutting = next(r for r in results if r[0] == "uavpath A*, corner_cutting=True")
        rows = []
        for r in results:
            if r[2] == "-":
                rows.append([r[0], r[1], "-", "-", "-", "-", "-", "-", r[7], "-"])
                continue
            optimal = r[7] == 0 and math.isclose(r[6], best, rel_tol=1e-9)
            verdict = (
                "yes"
                if optimal
                else (f"no: {r[7]} rule breaks" if r[7] else f"no: +{100 * (r[6] / best - 1):.2f}%")
            )
            own = "-"
            if r[1] == "octile, cuts corners":
                own = (
                    "yes"
                    if math.isclose(r[6], cutting[6], rel_tol=1e-9)
                    else (f"no: +{100 * (r[6] / cutting[6] - 1):.2f}%")
                )
            elif r[1] == "octile, no corner cutting":
                own = "yes" if optimal else "no"
            rows.append(
                [
                    r[0],
                    r[1],
                    f"{r[2] * 1e3:.3f}",
                    f"{r[3] * 1e3:.3f}-{r[4] * 1e3:.3f}",
                    f"{r[5] * 1e3:.1f}",
                    f"{r[6]:.3f}",
                    verdict,
                    own,
                    f"{r[2] / ours[2]:.1f}x",
                    f"{r[2] / cutting[2]:.1f}x",
                ]
            )
        opt_peers = [
            r
            for r in results
            if r[2] != "-"
            and not r[0].startswith("uavpath")
            and r[7] == 0
            and math.isclose(r[6], best, rel_tol=1e-9)
        ]
        all_peers = [r for r in results if r[2] != "-" and not r[0].startswith("uavpath")]
        cut_peers = [r for r in all_peers if r[1] == "octile, cuts corners"]
        fo = min(opt_peers, key=lambda r: r[2]) if opt_peers else None
        fa = min(all_peers, key=lambda r: r[2])
        fc = min(cut_peers, key=lambda r: r[2]) if cut_peers else None
        line = (
            f"{title} ({w} x {h}): uavpath JPS {ours[2] * 1e3:.3f} ms; fastest peer "
            f"{fa[0]} {fa[2] * 1e3:.3f} ms ({fa[2] / ours[2]:.1f}x ours)"
            + (
                f"; fastest optimal peer {fo[0]} {fo[2] * 1e3:.3f} ms ({fo[2] / ours[2]:.1f}x ours)"
                if fo
                else ""
            )
            + (
                f"; cutting corners, uavpath A* {cutting[2] * 1e3:.3f} ms vs {fc[0]} "
                f"{fc[2] * 1e3:.3f} ms ({fc[2] / cutting[2]:.1f}x)"
                if fc
                else ""
            )
        )
        headline.append(line)
        print(line)
        sections.append(
            f"## {title}: {w} x {h} cells, query {tuple(s)} -> {tuple(g)}\n\n"
            + md_table(
                [
                    "library",
                    "movement rule",
                    "median ms",
                    "min-max ms",
                    "setup ms",
                    "cost (cells)",
                    "optimal under our rule",
                    "optimal under its own rule",
                    "time / uavpath JPS",
                    "time / uavpath A* cutting corners",
                ],
                rows,
            )
        )
    body = (
        "Median of repeated queries (at most 51, about "
        f"{args.budget:g} s per peer) in one process; setup is the one-off cost of building "
        "the library's structures from the grid. Costs are re-measured on each returned "
        "path with the octile rule; a path that clips a blocked corner (or, for pyastar2d, "
        "counts a diagonal as 1) is not optimal under our rule even when it is shorter.\n\n"
        "Headline:\n\n" + "\n".join(f"- {x}" for x in headline) + "\n\n" + "\n\n".join(sections)
    )
    out = write_doc(
        "peers.md", "A* against peer libraries", ".venv/bin/python benchmarks/bench_peers.py", body
    )
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
