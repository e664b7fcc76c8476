"""The check over unknown ground (DEM voids): its cost against trusting the fill, same run.

    .venv/bin/python benchmarks/bench_voids.py [--repeats 3]

Writes ``docs/benchmarks/voids.md``. A flat 10 m DEM (lon/lat, 0.001 degree) with one void
at 7.40 E, 43.73 N, written with rasterio; missions of 10,000 level legs of 8 km (7.35 to
7.45 E and back) at 50 m AMSL, either 1 km north of the void (no leg reaches it: only the
pieces near it are cut, none here) or across it (every leg cut every 50 m near it and
measured over its known parts). Each row: median wall seconds of ``check_flight`` over
``--repeats`` runs after one warm-up, with ``--terrain-voids unknown`` (the default) and
``fill`` (the peer: the same check over the filled surface), and their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import rasterio
from _common import md_table, write_doc
from rasterio.transform import from_origin

from uavpath.mission.check import check_flight
from uavpath.mission.read import FlightPath
from uavpath.world.obstacles import Obstacles
from uavpath.world.terrain import read_terrain

CRS = "EPSG:32632"
NONE = Obstacles(np.zeros(0, object), [], [], [])


def dem(path: Path) -> Path:
    z = np.full((61, 141), 10.0, np.float32)
    z[30, 70] = -32768.0
    with rasterio.open(
        path, "w", driver="GTiff", width=141, height=61, count=1, dtype="float32",
        crs="EPSG:4326", nodata=-32768.0,
        transform=from_origin(7.33 - 0.0005, 43.76 + 0.0005, 0.001, 0.001),
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    return path


def mission(n: int, lat: float) -> FlightPath:
    lon = np.where(np.arange(n) % 2 == 0, 7.35, 7.45)
    return FlightPath(
        lon=lon, lat=np.full(n, lat), alt=np.full(n, 50.0), home=(7.35, lat), source="bench",
        format="waypoints", labels=tuple(f"wp {i}" for i in range(n)),
        altitude_frames=("amsl",), home_alt=0.0,
    )  # fmt: skip


def timed(f, terrain, repeats: int):
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), rep


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        path = dem(Path(d) / "void.tif")
        unknown, fill = read_terrain(path), read_terrain(path, voids="fill")
        for name, lat in (("1 km north of the void", 43.739), ("across the void", 43.730)):
            f = mission(10_000, lat)
            t_u, rep_u = timed(f, unknown, args.repeats)
            t_f, rep_f = timed(f, fill, args.repeats)
            verdict = "unverifiable" if rep_u.unverified else ("safe" if rep_u.safe else "unsafe")
            rows.append([name, f"{t_u:.2f}", f"{t_f:.2f}", f"{t_u / t_f:.2f}", verdict,
                         "safe" if rep_f.safe else "unsafe"])  # fmt: skip
    body = md_table(
        ["10,000 legs of 8 km", "unknown s", "fill s", "unknown / fill", "verdict", "fill"],
        rows,
    )
    body += f"\n\nMedians of {args.repeats} runs each after a warm-up, both in this run."
    print(body)
    p = write_doc(
        "voids.md",
        "The check over DEM voids",
        "python benchmarks/bench_voids.py --repeats " + str(args.repeats),
        body,
    )
    print(f"wrote {p}")


if __name__ == "__main__":
    main()
