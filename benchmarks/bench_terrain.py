"""Terrain on Monaco: reading the SRTM tile, cell maxima on the 5 m grid, footprints, legs.

    .venv/bin/python benchmarks/bench_terrain.py [--repeats 3]

The grid is the 5 m UTM grid over the Monaco extract's header box (``make_georef``), the DEM
``../shared/data/dem/N43E007.hgt`` read over the box that holds every cell
(``grid_lonlat_box``). Times are medians of ``--repeats`` runs after one warm-up (numba's
compilation excluded); memory is the peak resident size of the run above the resident size
before it (``/proc/self/status`` VmHWM, reset through ``/proc/self/clear_refs``). Prints a
Markdown table; nothing is written.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import osmium
from _common import SHARED, machine, md_table

from uavpath.world.grid import make_georef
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
    print(f"Machine: {machine()}\n")
    print(f"Monaco box {box}, 5 m UTM grid ({geo.crs}), DEM {HGT.name} ({terrain.datum}).\n")
    print(md_table(["step", "median s", "peak MB", "notes"], rows))


if __name__ == "__main__":
    main()
