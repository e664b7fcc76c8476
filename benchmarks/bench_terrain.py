"""Terrain on Monaco: its parts, ``uavpath plan`` end to end, and 3D against fixed altitude.

    .venv/bin/python benchmarks/bench_terrain.py [--repeats 3]

Writes ``docs/benchmarks/terrain.md``. The grid is the 5 m UTM grid over the Monaco
extract's header box (``make_georef``), the DEM ``../shared/data/dem/N43E007.hgt`` read over
the box that holds every cell (``grid_lonlat_box``).

* The parts: medians of ``--repeats`` runs after one warm-up (numba's compilation
  excluded); memory is the peak resident size of the run above the resident size before it
  (``/proc/self/status`` VmHWM, reset through ``/proc/self/clear_refs``).
* End to end: ``uavpath plan --map monaco.osm.pbf --terrain N43E007.hgt --agl 30:120
  --default-height 15 --clearance 10 --algorithm astar --out DIR``, a fresh process each
  time (the numba cache warm), wall time and the child's peak resident size
  (``getrusage(RUSAGE_CHILDREN).ru_maxrss``, the largest of the runs); median of
  ``--repeats``. The issue asks for under 15 s and 4 GB.
* The 3D search against scipy: a crop of Monaco (``CROP``) with ``--agl 30:120`` and 10 m
  levels, about 1 M (cell, level) nodes, the layered graph of its envelope
  (``Envelope.levels``) searched by ``layered_astar`` and by
  ``scipy.sparse.csgraph.dijkstra`` on the same graph built as a csr matrix by
  ``bench_layered.csgraph`` (its build excluded); far pairs at their cells' lowest levels,
  median CPU seconds of ``--repeats`` runs each; the costs must agree.
* Use: the paper's relative start and goal, the same clearance (10 m) and default height
  (15 m), flown at a fixed 60 m above home and between 30 and 120 m above the ground: the
  path's length, the metres climbed (every rise, the takeoff's included), the highest
  point above the ground and its cost.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from functools import partial

import numpy as np
import osmium
from _common import SHARED, md_table, write_doc

from uavpath import load_map
from uavpath.mission import make_mission
from uavpath.mission.check import check_mission
from uavpath.planners import Problem, plan
from uavpath.world.georef import make_georef
from uavpath.world.load import load_obstacles
from uavpath.world.terrain import grid_lonlat_box, read_terrain

HGT = SHARED / "data" / "dem" / "N43E007.hgt"
OSM = SHARED / "data" / "osm" / "monaco.osm.pbf"


def _kib(key: str) -> int:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return 0


def measured(fn, repeats: int):
    """(median seconds, peak bytes above the resident size before, last result)."""
    out = fn()  # warm-up: numba's compilation, pyproj's set-up
    times, peaks = [], []
    for _ in range(repeats):
        try:
            with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
                f.write("5")  # resets VmHWM to the current resident size
        except OSError:
            pass
        before = _kib("VmRSS")
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        peaks.append(_kib("VmHWM") - before)
    return statistics.median(times), max(peaks), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    head = osmium.io.Reader(str(OSM), osmium.osm.osm_entity_bits.NOTHING).header().box()
    box = (head.bottom_left.lon, head.bottom_left.lat, head.top_right.lon, head.top_right.lat)
    geo, width, height = make_georef(box, 5.0, "m")
    shape = (height, width)
    read_box = grid_lonlat_box(geo, shape)

    t_read, m_read, terrain = measured(lambda: read_terrain(HGT, bbox=read_box), args.repeats)
    t_cells, m_cells, cells = measured(lambda: terrain.cell_max(geo, shape), args.repeats)
    centres = terrain.ground_at(*geo.cell_to_lonlat(*np.meshgrid(range(width), range(height))))

    obstacles, _, _ = load_obstacles(OSM)
    polys = obstacles.geoms
    t_poly, m_poly, tops = measured(lambda: terrain.max_over(polys), args.repeats)

    rng = np.random.default_rng(0)
    n = 10_000
    lon = rng.uniform(box[0] + 0.01, box[2] - 0.01, (2, n))
    lat = rng.uniform(box[1] + 0.005, box[3] - 0.005, (2, n))
    legs = (lon[0], lat[0], 300.0, lon[1], lat[1], 500.0)
    length = np.hypot((lon[1] - lon[0]) * 80_500, (lat[1] - lat[0]) * 111_100)
    t_legs, m_legs, _ = measured(lambda: terrain.min_clearance_along(*legs), args.repeats)

    from uavpath.world.osm import read_osm

    spots = read_osm(OSM).spots
    t_spots, m_spots, raised = measured(lambda: terrain.with_spots(spots), args.repeats)
    t_range, m_range, _ = measured(lambda: terrain.cell_range(geo, shape), args.repeats)
    t_raised, m_raised, _ = measured(lambda: raised.cell_range(geo, shape), args.repeats)

    from uavpath.world.raster import rasterize

    def unknown_cells():
        fresh = read_terrain(HGT, bbox=read_box)  # Terrain.unknown is cached: anew
        longest = 5.0 * np.hypot(width, height)
        return fresh.unknown, rasterize(fresh.unknown_cells_area(longest), geo, width, height).cover

    t_unknown, m_unknown, (area, closed) = measured(unknown_cells, args.repeats)

    s = terrain.surfaces[0]
    rows = [
        [
            "read_terrain (grid's box)",
            f"{t_read:.3f}",
            f"{m_read / 1e6:.0f}",
            f"window {s.heights.shape[1]} x {s.heights.shape[0]} samples, "
            f"{terrain.voids_filled} voids filled",
        ],
        [
            f"cell_max, {width} x {height} = {width * height:,} cells",
            f"{t_cells:.3f}",
            f"{m_cells / 1e6:.0f}",
            f"{1e9 * t_cells / (width * height):.0f} ns/cell; ground max {cells.min():.2f} .. "
            f"{cells.max():.2f} m, at centres {centres.min():.2f} .. {centres.max():.2f} m",
        ],
        [
            f"with_spots, {len(spots)} spot heights",
            f"{t_spots:.3f}",
            f"{m_spots / 1e6:.0f}",
            f"{len(raised.raised_by)} above the DEM, by up to "
            f"{max((lift for _, lift in raised.raised_by), default=0.0):.1f} m",
        ],
        [
            "cell_range, the DEM / raised to the spots",
            f"{t_range:.3f} / {t_raised:.3f}",
            f"{max(m_range, m_raised) / 1e6:.0f}",
            "raised: the highest ground raised, the lowest the DEM's (a pass of its own)",
        ],
        [
            "unknown ground (the voids' patches) and its cells, read included",
            f"{t_unknown:.3f}",
            f"{m_unknown / 1e6:.0f}",
            f"{area.area * 111_320 * 80_460 / 1e6:.2f} km2 (about), {int(closed.sum()):,} "
            "cells closed",
        ],
        [
            f"max_over, {len(polys):,} footprints",
            f"{t_poly:.3f}",
            f"{m_poly / 1e6:.0f}",
            f"highest ground under a footprint {np.nanmax(tops):.1f} m",
        ],
        [
            f"min_clearance_along, {n:,} legs",
            f"{t_legs:.3f}",
            f"{m_legs / 1e6:.0f}",
            f"mean leg {length.mean():.0f} m",
        ],
    ]
    parts = (
        f"Monaco box {box}, 5 m UTM grid ({geo.crs}), DEM {HGT.name} ({terrain.datum}).\n\n"
        + md_table(["step", "median s", "peak MB", "notes"], rows)
    )
    body = "\n\n".join(
        ["## The parts", parts, "## `uavpath plan` end to end", end_to_end(args.repeats),
         "## The 3D search against scipy's Dijkstra on a Monaco crop", versus_scipy(args.repeats),
         "## Flying over the terrain: fixed altitude against altitude levels", use()]
    )  # fmt: skip
    print(body)
    p = write_doc(
        "terrain.md",
        "Terrain on Monaco",
        "python benchmarks/bench_terrain.py --repeats " + str(args.repeats),
        body,
    )
    print(f"wrote {p}")


PLAN = ["--terrain", str(HGT), "--default-height", "15", "--clearance", "10"]


def _timed(cmd: list[str], repeats: int) -> tuple[list[float], int]:
    """Wall seconds of ``repeats`` fresh runs of ``cmd`` (after one warm-up), and the
    largest peak resident size of a child so far, bytes."""
    times = []
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([*cmd, "--out", d + "/warm"], check=True, capture_output=True)
        for i in range(repeats):
            t0 = time.perf_counter()
            r = subprocess.run([*cmd, "--out", f"{d}/{i}"], capture_output=True, text=True)
            times.append(time.perf_counter() - t0)
            if r.returncode != 0:
                raise SystemExit(f"plan failed: {r.stderr.strip()}")
    return times, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024


def end_to_end(repeats: int) -> str:
    """Wall time and peak memory of ``uavpath plan`` over the terrain, fresh processes, and
    of the flat plan of the same map measured in the same run (its peer)."""
    base = [sys.executable, "-m", "uavpath.cli", "plan", "--map", str(OSM)]
    flat, flat_peak = _timed([*base, "--algorithm", "astar", "--assume-flat"], repeats)
    hills, peak = _timed([*base, *PLAN, "--agl", "30:120", "--algorithm", "astar"], repeats)
    rows = [
        [" ".join(["uavpath plan --map monaco.osm.pbf", *PLAN[:1], "N43E007.hgt", *PLAN[2:],
                   "--agl 30:120 --algorithm astar"]), hills, peak],
        ["uavpath plan --map monaco.osm.pbf --algorithm astar --assume-flat (no terrain)",
         flat, flat_peak],
    ]  # fmt: skip
    out = [
        [cmd, f"{statistics.median(t):.2f}", f"{min(t):.2f}", f"{max(t):.2f}", f"{p / 1e6:.0f}"]
        for cmd, t, p in rows
    ]
    ratio = statistics.median(hills) / statistics.median(flat)
    return (
        md_table(["command", "median s", "min s", "max s", "peak MB (so far)"], out)
        + f"\n\n{repeats} runs each. Over the terrain / flat: {ratio:.2f}x. The flat run goes "
        "first, so its peak is its own; the terrain run's column is the larger of the two."
    )


def _flown(grid, kw):
    """Plan A* from the paper's relative start to its goal; the mission's figures."""
    problem = Problem.make(grid)
    r = plan(problem, "astar")
    if r.status.value != "exact":
        return [kw, r.status.value, "", "", "", "", r.message]
    alts = r.altitudes_m if len(r.altitudes_m) else None
    m = make_mission(problem.grid, r.path, altitudes_m=alts, altitude_m=grid.options.altitude)
    rep = check_mission(problem.grid, m)
    f = m.flight()
    rise = np.diff(f.alt)
    return [
        kw,
        f"{m.length_m:.0f}",
        f"{rise[rise > 0].sum():.0f}",
        f"{rep.vertical.max_agl_m:.1f}",
        f"{rep.vertical.min_ground_m:.1f}",
        f"{r.cost:.1f}",
        f"start {problem.start}, goal {problem.goal}; {'safe' if rep.safe else 'UNSAFE'}",
    ]


#: About 1 M (cell, level) nodes at 5 m cells and 10 m levels between 30 and 120 m.
CROP = "7.405,43.728,7.425,43.743"


def versus_scipy(repeats: int, pairs: int = 5) -> str:
    from bench_layered import cpu_timeit, csgraph, far_pairs
    from scipy.sparse.csgraph import dijkstra

    from uavpath.search.layered import LayeredGrid, LayeredWorkspace, layered_astar

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(OSM, bbox=CROP, terrain=str(HGT), agl="30:120", clearance=10.0,
                        default_height=15.0)  # fmt: skip
    floor, ceil = grid.envelope.levels(grid.options.agl, 10.0)
    lg = LayeredGrid(floor, ceil, cell_m=grid.georef.cell_size_m, level_step_m=10.0)
    ws = LayeredWorkspace(lg)
    climb, descent = grid.options.climb_descent
    g, node = csgraph(floor, ceil, climb, descent)
    assert g.shape[0] == lg.nodes
    rows, ratios = [], []
    for i, (s, t) in enumerate(far_pairs(floor, ceil, pairs, np.random.default_rng(3))):
        run = partial(layered_astar, lg, s, t, climb_cost=climb, descent_cost=descent,
                      workspace=ws)  # fmt: skip
        ta, r = cpu_timeit(run, repeats, 1)
        ts, dist = cpu_timeit(partial(dijkstra, g, indices=node(*s)), repeats)
        ref = float(dist[node(*t)])
        if abs(r.cost - ref) > 1e-9 * max(1.0, ref):
            raise SystemExit(f"pair {i}: A* {r.cost} against Dijkstra {ref}")
        ratios.append(ts / ta)
        rows.append([i, f"{r.cost:.1f}", r.expanded, f"{ta * 1e3:.1f}", f"{ts * 1e3:.0f}",
                     f"{ts / ta:.1f}"])  # fmt: skip
    head = (
        f"Crop {CROP}: {grid.width} x {grid.height} cells, {lg.nodes:,} (cell, level) nodes, "
        f"{g.nnz:,} edges; climb {climb:g}, descent {descent:g} per metre. Median ratio "
        f"scipy / A*: **{statistics.median(ratios):.0f}x** (min {min(ratios):.0f}x); "
        f"{lg.memory_bytes() / lg.nodes:.1f} bytes per (cell, level) node for the grid and "
        "its workspace, the heap aside.\n\n"
    )
    return head + md_table(
        ["pair", "cost m", "A* expanded", "A* CPU ms", "scipy CPU ms", "scipy / A*"], rows
    )


def use() -> str:
    rows = []
    for kw in ({"altitude": 60.0}, {"agl": "30:120"}):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            grid = load_map(OSM, terrain=str(HGT), default_height=15.0, clearance=10.0, **kw)
        label = " ".join(
            f"--{k} {v:g}" if isinstance(v, float) else f"--{k} {v}" for k, v in kw.items()
        )
        rows.append(_flown(grid, label))
    return (
        "Both over the terrain, clearance 10 m above ground and roofs, margin 5 m, buildings "
        "without a height 15 m; cost: cells for the fixed altitude, metres (level metres + "
        "5 per metre up + 1 per metre down) over the levels.\n\n"
        + md_table(["mode", "length m", "climbed m", "max above ground m",
                    "min above ground m", "cost", "notes"], rows)
    )  # fmt: skip


if __name__ == "__main__":
    main()
