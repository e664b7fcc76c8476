"""``check`` on long missions: legs measured in vectorised calls against a per-leg loop.

    .venv/bin/python benchmarks/bench_check.py [--repeats 3]

Writes ``docs/benchmarks/check.md``. The flight is the A* path over the sample city at its
default 50 m, its polyline cut into N legs (its own vertices kept, so the legs are the same
line), flat ground, the grid's 5 m margin and ``--clearance 5`` (the overfly rule on: the
buildings of known height under 45 m are overflown, those of unknown height kept).
``check_flight`` is timed (median of ``--repeats``) beside a peer measured in the same
run: a per-leg loop (one ``query_nearest`` and two ``query`` calls of the STRtree per leg,
every building kept), for N up to 10,000. Both must give the same least clearance.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pyproj
import shapely
from _common import md_table, write_doc

from uavpath import load_map, sample_city
from uavpath.mission.check import check_flight
from uavpath.mission.read import FlightPath
from uavpath.planners import Problem, plan
from uavpath.planners.problem import paper_cell
from uavpath.world.load import load_obstacles


def _flight(grid, path, n: int) -> FlightPath:
    lon, lat = (np.asarray(v) for v in grid.georef.cell_to_lonlat(path[:, 0], path[:, 1]))
    d = np.r_[0.0, np.cumsum(np.hypot(np.diff(lon) * 0.49, np.diff(lat)))]  # cos 60.5 N
    s = np.union1d(np.linspace(0.0, d[-1], n + 1 - len(d)), d)[: n + 1]
    lo, la = np.interp(s, d, lon), np.interp(s, d, lat)
    labels = tuple(f"v {i}" for i in range(len(lo)))
    return FlightPath(lo, la, np.full(len(lo), 50.0), (lo[0], la[0]), "bench", "geojson", labels)


def _per_leg(flight, obstacles, crs) -> float:
    tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = tr.transform(flight.lon, flight.lat)
    polys = obstacles.metric(crs)
    tree = shapely.STRtree(polys)
    best = np.inf
    for i in range(len(x) - 1):
        geom = shapely.LineString([(x[i], y[i]), (x[i + 1], y[i + 1])])
        _, dist = tree.query_nearest(geom, return_distance=True, all_matches=False)
        tree.query(geom, predicate="intersects")
        tree.query(geom, predicate="dwithin", distance=5.0)
        best = min(best, float(dist[0]))
    return best


def _median(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    grid = load_map(sample_city())
    start, _ = paper_cell(grid, "start")
    goal, _ = paper_cell(grid, "goal")
    res = plan(Problem(grid, start, goal), "astar")
    obstacles, crs, _ = load_obstacles(None)
    rows = []
    for n in (1_000, 10_000, 100_000):
        flight = _flight(grid, np.asarray(res.path), n)
        legs = len(flight.lon) - 1
        t, rep = _median(
            lambda f=flight: check_flight(f, obstacles, crs, 5.0, overfly_clearance_m=5.0),
            args.repeats,
        )
        peer = ratio = "-"
        if n <= 10_000:
            tp, best = _median(lambda f=flight: _per_leg(f, obstacles, crs), args.repeats)
            plain = check_flight(flight, obstacles, crs, 5.0)  # every building kept, as the peer
            assert abs(plain.min_clearance_m - best) < 1e-9, (plain.min_clearance_m, best)
            peer, ratio = f"{tp:.2f}", f"{tp / t:.1f}x"
        rows.append([legs, f"{t:.2f}", peer, ratio, f"{rep.min_clearance_m:.2f}", rep.safe])
        print(rows[-1], flush=True)
    body = (
        "The A* path over the sample city at 50 m cut into N legs, checked with the overfly "
        "rule (clearance 5 m, margin 5 m). Seconds, median of "
        f"{args.repeats}.\n\n"
        + md_table(
            ["legs", "check_flight s", "per-leg loop s", "loop / check", "min clearance m", "safe"],
            rows,
        )
    )
    print(write_doc("check.md", "check on long missions", "python benchmarks/bench_check.py",
                    body))  # fmt: skip


if __name__ == "__main__":
    main()
