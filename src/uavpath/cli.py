"""The ``uavpath`` command line: ``grid``, ``plan``.

Exit codes: 0 success, 1 no collision-free path exists, 2 bad input. Every user error is one
line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

from .errors import NoPathError, UavpathError

EXIT_OK, EXIT_NO_PATH, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line and exit 2
        self.exit(EXIT_BAD_INPUT, f"uavpath: error: {message}\n")


def _add_grid_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("map and grid")
    g.add_argument(
        "--map",
        help=".osm/.osm.bz2/.osm.pbf, Moving AI .map or saved .npz "
        "(default: the bundled sample city)",
    )
    g.add_argument("--bbox", help="W,S,E,N in degrees (default: the file's header box)")
    g.add_argument("--cell", default="5m", help="cell size: 5m (UTM, default) or 1e-4deg")
    g.add_argument(
        "--margin", default=None, help="safety margin: cells (1, the default) or metres (5m)"
    )
    g.add_argument(
        "--altitude",
        type=float,
        default=None,
        help="flight altitude in metres: lower buildings are no obstacle",
    )
    g.add_argument(
        "--clearance",
        type=float,
        default=0.0,
        help="vertical clearance above roofs, metres (with --altitude)",
    )
    g.add_argument(
        "--default-height",
        type=float,
        default=None,
        help="height in metres for buildings with no height tag (with --altitude)",
    )
    g.add_argument("--no-fly", help="GeoJSON file of no-fly polygons (lon/lat)")


def _grid_from_args(args):
    from .world.load import load_map

    return load_map(
        args.map,
        bbox=args.bbox,
        cell=args.cell,
        margin=args.margin,
        altitude=args.altitude,
        clearance=args.clearance,
        default_height=args.default_height,
        no_fly=args.no_fly,
    )


def _grid_summary(grid) -> dict:
    geo = grid.georef
    return {
        "width": grid.width,
        "height": grid.height,
        "cell": {"value": geo.cell, "unit": geo.unit if geo.kind != "none" else "cell"},
        "bbox": list(geo.bbox) if geo.bbox else None,
        "crs": geo.crs,
        "buildings": grid.n_buildings,
        "margin_cells": grid.margin_cells,
        "occupied_fraction": round(grid.occupied_fraction, 6),
    }


def cmd_grid(args) -> int:
    t0 = time.perf_counter()
    grid = _grid_from_args(args)
    if args.out:
        grid.save(args.out)
    if args.png:
        from .viz import save_grid_png

        save_grid_png(grid, args.png, title=_title(grid))
    summary = _grid_summary(grid)
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"grid {grid.width} x {grid.height} cells of {grid.georef.cell:g} "
            f"{summary['cell']['unit']}, {grid.n_buildings} buildings, "
            f"{100 * grid.occupied_fraction:.1f}% occupied (margin {grid.margin_cells:g} cells) "
            f"in {time.perf_counter() - t0:.2f} s"
        )
        for label, path in (("grid", args.out), ("picture", args.png)):
            if path:
                print(f"  {label}: {path}")
    return EXIT_OK


def _title(grid) -> str:
    src = Path(grid.meta.get("source", "grid")).name
    note = " - map data (c) OpenStreetMap contributors, ODbL" if grid.georef.kind != "none" else ""
    return f"{src}: {grid.width} x {grid.height} cells{note}"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="uavpath", description="Offline UAV path planning over real cities.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("grid", help="build the safe occupancy grid of a map")
    _add_grid_options(g)
    g.add_argument("--out", help="write the grid as .npz")
    g.add_argument("--png", help="write the grid picture as .png")
    g.add_argument("--json", action="store_true", help="print one JSON object")
    g.set_defaults(func=cmd_grid)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = args.func(args)
        except UavpathError as e:
            print(f"uavpath: error: {e}", file=sys.stderr)
            code = EXIT_BAD_INPUT
        except NoPathError as e:
            print(f"uavpath: no path: {e}", file=sys.stderr)
            code = EXIT_NO_PATH
        except KeyboardInterrupt:
            print("uavpath: interrupted", file=sys.stderr)
            code = 130
    for w in caught:
        if issubclass(w.category, UserWarning | RuntimeWarning):
            print(f"uavpath: warning: {w.message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
