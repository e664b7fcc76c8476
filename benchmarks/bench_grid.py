"""Grid building time: the conservative raster with a metric margin against the paper's rule.

Cities: the bundled sample city (2,171 footprints), a synthetic city ten times its size
(21,710 rectangular footprints of 6-30 m on a 4.4 x 4.4 km box, written as an .osm file
in a temporary folder), and the dense real city in ../shared/data/osm/monaco.osm.pbf when
it is there. Each figure is the median of ``--repeat`` runs of ``load_map`` (file reading
included); the ratio column is the time over the paper's rule (centre, 1 cell) on the same
city in the same run.

    .venv/bin/python benchmarks/bench_grid.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
from _common import SHARED, md_table, timeit, write_doc

from uavpath import load_map, sample_city

CONFIGS = [
    ("paper rule: centre, 1 cell", {"raster": "centre", "margin": 1}),
    ("default: conservative, 5 m", {}),
    ("conservative, 0 m", {"margin": "0m"}),
    ("2 m cells, 3 m margin", {"cell": "2m", "margin": "3m"}),
]


def synthetic_city(path: Path, n: int, seed: int = 0) -> Path:
    """``n`` random rectangles (6-30 m a side) as closed building ways around Kotka."""
    rng = np.random.default_rng(seed)
    lon0, lat0, size_deg = 26.90, 60.50, 0.08  # 0.08 x 0.04 deg: about 4.4 x 4.4 km
    m_lon = 1 / (111_320 * math.cos(math.radians(lat0 + size_deg / 2)))
    m_lat = 1 / 110_574
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="bench">']
    lines.append(
        f'<bounds minlat="{lat0}" minlon="{lon0}" maxlat="{lat0 + size_deg / 2}" '
        f'maxlon="{lon0 + size_deg}"/>'
    )
    ways = []
    nid = 1
    for w in range(n):
        cx = lon0 + rng.uniform(0, size_deg)
        cy = lat0 + rng.uniform(0, size_deg / 2)
        a, b = rng.uniform(6, 30, 2)
        refs = []
        for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            lines.append(
                f'<node id="{nid}" lat="{cy + dy * b / 2 * m_lat:.7f}" '
                f'lon="{cx + dx * a / 2 * m_lon:.7f}"/>'
            )
            refs.append(nid)
            nid += 1
        refs.append(refs[0])
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        ways.append(f'<way id="{w + 1}">{nds}<tag k="building" v="yes"/></way>')
    lines += ways
    lines.append("</osm>")
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    cities = [("sample city (2,171)", sample_city())]
    cities.append(("synthetic 10x (21,710)", synthetic_city(tmp / "synthetic.osm", 21_710)))
    monaco = SHARED / "data" / "osm" / "monaco.osm.pbf"
    if monaco.is_file():
        cities.append(("Monaco (23,329)", monaco))
    else:
        print(f"note: {monaco} is absent: the dense real city is skipped")
    rows = []
    for name, path in cities:
        base = None
        for label, kw in CONFIGS:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                med, lo, hi, g = timeit(lambda: load_map(path, **kw), args.repeat, 0)  # noqa: B023
            base = base or med
            rows.append(
                [
                    name,
                    label,
                    f"{g.width} x {g.height}",
                    g.meta.get("buildings_on_grid"),
                    g.meta.get("footprints_lost"),
                    round(100 * g.occupied_fraction, 1),
                    med,
                    f"{med / base:.2f}",
                ]
            )
            print(" | ".join(str(v) for v in rows[-1]), flush=True)
    table = md_table(
        [
            "city",
            "grid",
            "cells",
            "on grid",
            "lost",
            "occupied %",
            "median s",
            "vs paper rule",
        ],
        rows,
    )
    p = write_doc(
        "grid.md",
        "Grid building time",
        "benchmarks/bench_grid.py",
        f"Median of {args.repeat} `load_map` calls (file reading included).\n\n{table}",
    )
    print(f"wrote {p}")


if __name__ == "__main__":
    main()
