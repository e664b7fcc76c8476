"""The ``uavpath`` command line: ``grid``, ``plan``, ``check``, ``experiment``, ``report``,
``tune``.

Exit codes: 0 success, 1 no collision-free path exists (``plan``: no path, or every planned
mission failed the vector check; ``check``: the mission is unsafe), 2 bad input. Every user
error is one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

from .errors import UavpathError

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
        "--margin",
        default=None,
        help="safety margin: metres from the footprint edge (5m, the default for OSM maps) or, "
        "without a unit, the paper's N cells between cell centres (guarantees no metres)",
    )
    g.add_argument(
        "--raster",
        choices=["conservative", "centre"],
        default=None,
        help="conservative (default, safe): every cell a footprint touches is a building "
        "cell; centre: the paper's rule, cells whose centre is inside (small footprints vanish)",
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
        raster=args.raster,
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
        "footprints_read": grid.meta.get("buildings_in_file"),
        "footprints_obstacles": grid.meta.get("obstacle_buildings"),
        "footprints_on_grid": grid.meta.get("buildings_on_grid"),
        "footprints_lost": grid.meta.get("footprints_lost"),
        "raster": grid.raster,
        "margin_m": grid.margin_m,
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
        read = summary["footprints_read"]
        if grid.margin_m is not None:
            margin = f"margin {grid.margin_m:g} m from footprint edges"
        else:
            margin = f"margin {grid.margin_cells:g} cells between centres"
        print(
            f"grid {grid.width} x {grid.height} cells of {grid.georef.cell:g} "
            f"{summary['cell']['unit']}, "
            + (f"{read} footprints read, " if read is not None else "")
            + f"{grid.n_buildings} on the grid ({grid.raster}), "
            f"{100 * grid.occupied_fraction:.1f}% occupied ({margin}) "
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


def _pair(text: str, what: str, kind=int):
    try:
        a, b = (kind(v) for v in text.split(","))
        return a, b
    except ValueError:
        raise UavpathError(f"{what} must be two numbers A,B, got {text!r}") from None


def _endpoint(args, grid, which: str, notices: list[str]):
    """--start / --start-lonlat (or the paper's relative position) -> a cell."""
    cell_arg = getattr(args, which)
    ll_arg = getattr(args, f"{which}_lonlat")
    if cell_arg and ll_arg:
        raise UavpathError(f"give --{which} or --{which}-lonlat, not both")
    if cell_arg:
        return _pair(cell_arg, f"--{which}")
    if ll_arg:
        lon, lat = _pair(ll_arg, f"--{which}-lonlat", float)
        if grid.georef.kind == "none":
            raise UavpathError(f"--{which}-lonlat needs a georeferenced map (not a .map grid)")
        x, y = grid.georef.lonlat_to_cell(lon, lat)
        if not grid.in_bounds(int(x), int(y)):
            box = grid.georef.bbox
            where = f" (map box {','.join(f'{v:.5f}' for v in box)})" if box else ""
            raise UavpathError(f"--{which}-lonlat {lon:g},{lat:g} is outside the map{where}")
        return int(x), int(y)
    from .planners.common import paper_cell

    cell, notice = paper_cell(grid, which)
    if notice:
        notices.append(notice)
    return cell


def _algorithms(args) -> list[str]:
    return ["astar", "de", "ade"] if args.algorithm == "all" else [args.algorithm]


def _params_for(algo: str, args) -> dict:
    de = {
        "pop": args.pop,
        "F": args.F,
        "CR": args.CR,
        "strategy": args.strategy,
        "iterations": args.iterations,
    }
    if algo == "de":
        return {**de, "waypoints": args.waypoints}
    if algo == "ade":
        return {
            **de,
            "regions": args.regions,
            **({"overlap": args.overlap} if args.overlap is not None else {}),
        }
    return {}


class _Progress:
    """A one-line progress bar on stderr; silent when stderr is not a terminal."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled = label, enabled

    def __call__(self, gen: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        width = 30
        done = int(width * gen / total)
        sys.stderr.write(f"\r{self.label:<10} [{'#' * done}{'.' * (width - done)}] {gen}/{total}")
        if gen >= total:
            sys.stderr.write("\r" + " " * (width + 30) + "\r")
        sys.stderr.flush()


def cmd_plan(args) -> int:
    from dataclasses import replace

    from .mission import make_mission, smooth_path, write_mission_files
    from .mission.check import check_mission
    from .planners import plan
    from .planners.evolution import DEParams
    from .result import PlanStatus

    if args.params:
        from .experiments.tune import read_params

        name, values = read_params(args.params)
        args.algorithm = args.algorithm or name
        for key, value in values.items():
            if key not in {
                "pop",
                "F",
                "CR",
                "strategy",
                "iterations",
                "regions",
                "overlap",
                "waypoints",
            }:
                raise UavpathError(f"{args.params}: unknown parameter {key!r}")
            setattr(args, key, value)
    args.algorithm = args.algorithm or "ade"
    # Parameters first: a bad one is reported before any map is read.
    DEParams.make(args.pop, args.F, args.CR, args.strategy, args.iterations)
    if args.algorithm in ("ade", "all"):
        from .planners.ade import DEFAULT_OVERLAP, check_ade_params

        overlap = DEFAULT_OVERLAP if args.overlap is None else args.overlap
        check_ade_params(args.regions, overlap, None)
    grid = _grid_from_args(args)
    notices: list[str] = []
    start = _endpoint(args, grid, "start", notices)
    goal = _endpoint(args, grid, "goal", notices)
    tty = sys.stderr.isatty() and not args.json
    # Load the compiled kernels first, so that no planner's time includes numba's start-up.
    from .planners import warmup

    warmup()
    from .planners.common import make_rng

    seed = args.seed if args.seed is not None else make_rng(None)[1]  # one seed for all
    results = []
    for algo in _algorithms(args):
        params = _params_for(algo, args)
        if algo != "astar":
            params["progress"] = _Progress(algo.upper(), tty)
        r = plan(grid, start, goal, algo, rng=seed, **params)
        if r.status in (PlanStatus.INVALID_START, PlanStatus.INVALID_GOAL):
            raise UavpathError(r.message)
        results.append(r)
    for n in notices:
        print(f"uavpath: notice: {n}", file=sys.stderr)
    n_notices = len(notices)
    checks: dict = {}
    extra: dict[str, dict] = {}
    if args.smooth:
        for r in results:
            if r.status is PlanStatus.EXACT:
                verts, _ = smooth_path(grid.occupied, r.path)
                extra[r.algorithm] = {
                    "smoothed_waypoints": len(verts),
                    "smoothed_length_m": grid.georef.polyline_length_m(verts),
                }
    written: list[str] = []
    if args.out:
        from .viz import save_convergence_png, save_paths_png

        out = Path(args.out)
        ok = [r for r in results if r.status in (PlanStatus.EXACT, PlanStatus.APPROXIMATE)]
        save_paths_png(grid, ok, out / "paths.png", start=start, goal=goal, title=_title(grid))
        written.append(str(out / "paths.png"))
        if any(len(r.history) for r in results):
            save_convergence_png(
                [r for r in results if len(r.history) > 1], out / "convergence.png"
            )
            written.append(str(out / "convergence.png"))
        if grid.georef.kind == "none":
            print(
                "uavpath: notice: the map has no georeference: mission files skipped",
                file=sys.stderr,
            )
    missions, unsafe = {}, {}
    if grid.georef.kind != "none":
        for i, r in enumerate(results):
            if r.status is not PlanStatus.EXACT:
                continue
            m = make_mission(
                grid,
                r.path,
                altitude_m=args.altitude,
                smooth=args.smooth,
                name=f"uavpath {r.label}",
                properties={
                    "algorithm": r.algorithm,
                    "cost_cells": r.cost,
                    "seed": r.seed,
                    "status": r.status.value,
                },
                end=args.end,
                speed_m_s=args.speed,
            )
            rep = check_mission(grid, m)
            if rep is None:
                notices.append("the map holds no vector footprints: missions are not checked")
            else:
                m = m.with_properties(
                    clearance_m=rep.min_clearance_m, margin_m=rep.margin_m, safe=rep.safe
                )
                results[i] = r = replace(r, clearance_m=rep.min_clearance_m)
                checks[r.algorithm] = rep
                if not rep.safe:
                    unsafe[r.algorithm] = rep
                    continue
            missions[r.algorithm] = m
    for n in dict.fromkeys(notices[n_notices:]):
        print(f"uavpath: notice: {n}", file=sys.stderr)
    if args.out:
        for algo, m in missions.items():
            written += [str(p) for p in write_mission_files(out, algo, m)]
    if args.json:
        docs = []
        for r in results:
            d = r.to_dict()
            d.update(extra.get(r.algorithm, {}))
            d["start"], d["goal"] = list(start), list(goal)
            if r.algorithm in checks:
                rep = checks[r.algorithm].to_dict()
                d["mission_check"] = {k: v for k, v in rep.items() if k != "legs"}
            docs.append(d)
        print(json.dumps(docs if args.algorithm == "all" else docs[0]))
    else:
        print(f"{grid.width} x {grid.height} grid, start {start} -> goal {goal}")
        print(
            f"{'algorithm':<12}{'status':<13}{'cost':>10}{'steps':>7}{'length m':>11}"
            f"{'clearance m':>13}{'seconds':>10}" + ("  smoothed m" if args.smooth else "")
        )
        for r in results:
            cost = f"{r.cost:.2f}" if r.path.size else "-"
            length = f"{r.length_m:.1f}" if r.path.size else "-"
            clr = "-" if r.clearance_m is None else f"{r.clearance_m:.2f}"
            sm = extra.get(r.algorithm, {}).get("smoothed_length_m")
            print(
                f"{r.label:<12}{r.status.value:<13}{cost:>10}{r.steps:>7}{length:>11}"
                f"{clr:>13}{r.seconds:>10.3f}" + (f"{sm:>12.1f}" if sm is not None else "")
            )
        seeds = {r.seed for r in results if r.algorithm != "astar"}
        if seeds - {None}:
            print(f"seed {', '.join(str(s) for s in sorted(seeds - {None}))}")
        for w in written:
            print(f"  wrote {w}")
    failed = [r for r in results if r.status is not PlanStatus.EXACT]
    for r in failed:
        print(f"uavpath: {r.label}: {r.message}", file=sys.stderr)
    for r in results:
        if r.algorithm in unsafe:
            print(
                f"uavpath: {r.label}: mission not written, {unsafe[r.algorithm].message()}",
                file=sys.stderr,
            )
    if (
        len(failed) == len(results)
        or any(r.status is PlanStatus.NO_PATH for r in results)
        or unsafe
    ):
        return EXIT_NO_PATH
    return EXIT_OK


def cmd_check(args) -> int:
    from .mission.check import check_flight
    from .mission.read import read_mission
    from .world.grid import parse_length
    from .world.load import load_obstacles

    margin, unit = parse_length(args.margin, what="--margin", allow=("m", "cells"))
    if unit != "m" or not margin >= 0:
        raise UavpathError(f"--margin must be metres >= 0, like 5m, got {args.margin!r}")
    for name in ("clearance", "default_height"):
        v = getattr(args, name)
        if v is not None and not (v >= 0 and v < float("inf")):
            raise UavpathError(f"--{name.replace('_', '-')} must be metres >= 0, got {v!r}")
    flight = read_mission(args.mission)
    obstacles, crs, source = load_obstacles(args.map, no_fly=args.no_fly, near=flight)
    rep = check_flight(
        flight,
        obstacles,
        crs,
        margin,
        overfly_clearance_m=args.clearance,
        default_height_m=args.default_height,
    )
    if args.json:
        doc = {"mission": str(args.mission), "map": source, "crs": crs, **rep.to_dict()}
        doc["notes"] = list(flight.notes)
        print(json.dumps(doc))
    else:
        print(
            f"{args.mission}: {len(rep.legs)} legs against {len(obstacles)} obstacles of {source}"
        )
        print(
            f"{'leg':>4}  {'from':<10}{'to':<10}{'length m':>10}{'alt m':>14}"
            f"{'clearance m':>13}  nearest"
        )
        for leg in rep.legs:
            alt = "-".join("?" if a != a else f"{a:g}" for a in leg.alt_m)
            c = "-" if leg.clearance_m == float("inf") else f"{leg.clearance_m:.2f}"
            flag = (
                "" if leg.ok else "  TOO CLOSE" if not (leg.crossed or leg.no_fly) else "  ENTERS"
            )
            print(
                f"{leg.index:>4}  {leg.start:<10}{leg.end:<10}{leg.length_m:>10.1f}{alt:>14}"
                f"{c:>13}  {leg.nearest or '-'}{flag}"
            )
        for label, items in (
            ("buildings crossed", rep.crossed),
            ("no-fly zones entered", rep.no_fly),
            ("buildings as high as a leg passing within the margin", rep.below_roof),
        ):
            print(f"{label}: {', '.join(items) if items else 'none'}")
        for n in flight.notes:
            print(f"note: {n}")
        print(rep.message())
    return EXIT_OK if rep.safe else EXIT_NO_PATH


class _Counter:
    """``done/total`` runs on one stderr line; silent when stderr is not a terminal."""

    def __init__(self, enabled: bool):
        self.enabled = enabled

    def __call__(self, done: int, total: int) -> None:
        if self.enabled:
            sys.stderr.write(f"\rruns {done}/{total}")
            if done >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()


def cmd_experiment(args) -> int:
    from .experiments.report import write_report
    from .experiments.runner import dask_executor, local_executor, run_experiment
    from .experiments.spec import load_spec
    from .experiments.store import Store

    spec = load_spec(args.spec)
    out = Path(args.out)
    db = Path(args.db) if args.db else out / "results.sqlite"
    client = None
    if args.scheduler:
        executor, client = dask_executor(args.scheduler)
        threads = 1
    else:
        executor, threads = local_executor(args.workers)
    t0 = time.perf_counter()
    try:
        with Store(db) as store:
            ran, skipped = run_experiment(
                spec,
                store,
                executor,
                force=args.force,
                threads=threads,
                progress=_Counter(sys.stderr.isatty()),
            )
            files = write_report(store, out, spec.hash)
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
        if client is not None:
            client.close()
    print(
        f"{spec.name}: {ran} runs now, {skipped} already in {db}, {time.perf_counter() - t0:.1f} s"
    )
    for f in files:
        print(f"  wrote {f}")
    return EXIT_OK


def cmd_report(args) -> int:
    from .experiments.report import write_report
    from .experiments.store import Store

    if not Path(args.db).is_file():
        raise UavpathError(f"results database not found: {args.db}")
    with Store(args.db) as store:
        files = write_report(store, args.out, args.spec_hash)
    for f in files:
        print(f"  wrote {f}")
    return EXIT_OK


def cmd_tune(args) -> int:
    from .experiments.spec import load_spec
    from .experiments.tune import tune
    from .io import atomic_write_text

    spec = load_spec(args.spec)
    rep = tune(
        spec,
        args.budget,
        storage=args.storage,
        out_dir=args.out,
        progress=_Counter(sys.stderr.isatty()),
    )
    out = Path(args.out)
    best = atomic_write_text(out / "best.toml", rep.toml())
    report = atomic_write_text(out / "tune-report.txt", rep.text() + "\n")
    print(rep.text())
    print(f"  wrote {best}\n  wrote {report}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="uavpath", description="Offline UAV path planning over real cities.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("grid", help="build the safe occupancy grid of a map")
    _add_grid_options(g)
    g.add_argument("--out", help="write the grid as .npz")
    g.add_argument("--png", help="write the grid picture as .png")
    g.add_argument("--json", action="store_true", help="print one JSON object")
    g.set_defaults(func=cmd_grid)

    pl = sub.add_parser("plan", help="plan a path and write the mission files")
    _add_grid_options(pl)
    e = pl.add_argument_group("start and goal (default: the paper's relative positions)")
    e.add_argument("--start", help="start cell X,Y (x column, y row; row 0 = south)")
    e.add_argument("--start-lonlat", help="start as LON,LAT degrees")
    e.add_argument("--goal", help="goal cell X,Y")
    e.add_argument("--goal-lonlat", help="goal as LON,LAT degrees")
    a = pl.add_argument_group("planner (defaults: the paper's irace result)")
    a.add_argument(
        "--algorithm",
        choices=["astar", "de", "ade", "all"],
        default=None,
        help="default: ade, or the algorithm of --params",
    )
    a.add_argument("--params", help="TOML [[algorithms]] fragment, e.g. the best.toml of tune")
    a.add_argument("--regions", type=int, default=4, help="ADE regions D (1 = plain A*)")
    a.add_argument("--overlap", type=float, default=None, help="ADE band overlap, cells")
    a.add_argument("--pop", type=int, default=80, help="population size NP")
    a.add_argument("--F", type=float, default=1.0, help="DE scale factor, (0, 2]")
    a.add_argument("--CR", type=float, default=0.2, help="DE crossover rate, [0, 1]")
    a.add_argument(
        "--strategy",
        default="DE/rand/1",
        help="DE/rand/1, DE/best/1, DE/rand-to-best/1, DE/best/2, DE/rand/2 or 1..5",
    )
    a.add_argument("--iterations", type=int, default=100, help="DE generations")
    a.add_argument("--waypoints", type=int, default=4, help="DE baseline waypoints K")
    a.add_argument("--seed", type=int, default=None, help="seed (default: drawn and printed)")
    o = pl.add_argument_group("output")
    o.add_argument(
        "--smooth",
        action="store_true",
        help="shorten the path with collision-free line-of-sight shortcuts",
    )
    o.add_argument(
        "--end",
        choices=["land", "rtl", "none"],
        default="land",
        help="at the goal: land (default), rtl (return to launch: a straight leg home, "
        "checked like the others) or none",
    )
    o.add_argument("--speed", type=float, default=None, help="cruise speed, m/s")
    o.add_argument("--out", help="directory for the figures and mission files")
    o.add_argument("--json", action="store_true", help="print the results as JSON")
    pl.set_defaults(func=cmd_plan)

    ck = sub.add_parser(
        "check", help="check a mission file against the map's footprints (before a flight)"
    )
    ck.add_argument("mission", help=".waypoints, .plan, .geojson or .kml")
    ck.add_argument(
        "--map", help=".osm/.osm.bz2/.osm.pbf or a saved .npz (default: the bundled sample city)"
    )
    ck.add_argument("--margin", default="5m", help="clearance every leg must keep (default 5m)")
    ck.add_argument("--no-fly", help="GeoJSON file of no-fly polygons (lon/lat)")
    ck.add_argument(
        "--clearance",
        type=float,
        default=None,
        help="vertical clearance over roofs, metres: with it, a leg may overfly a building "
        "whose known height is at least this far below the leg (default: every building is "
        "an obstacle at every altitude)",
    )
    ck.add_argument(
        "--default-height",
        type=float,
        default=None,
        help="height in metres for buildings with no height tag (with --clearance)",
    )
    ck.add_argument("--json", action="store_true", help="print the report as JSON")
    ck.set_defaults(func=cmd_check)

    ex = sub.add_parser("experiment", help="run a TOML experiment spec (the paper's protocol)")
    ex.add_argument("spec", help="experiment spec (.toml), e.g. experiments/paper.toml")
    ex.add_argument("--out", default="results", help="directory for tables and figures")
    ex.add_argument("--db", help="results database (default: OUT/results.sqlite)")
    ex.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: all cores)"
    )
    ex.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786")
    ex.add_argument(
        "--force", action="store_true", help="add to a database that holds another spec's runs"
    )
    ex.set_defaults(func=cmd_experiment)

    rp = sub.add_parser("report", help="rebuild the tables and figures from a results database")
    rp.add_argument("--db", required=True, help="results database")
    rp.add_argument("--out", default="results", help="directory for tables and figures")
    rp.add_argument("--spec-hash", default=None, help="which spec (default: the latest)")
    rp.set_defaults(func=cmd_report)

    tu = sub.add_parser("tune", help="irace-style tuning of DE/ADE with optuna")
    tu.add_argument("spec", help="experiment spec (.toml): its map, scenarios, runs, seed")
    tu.add_argument("--budget", type=int, required=True, help="trials in the study")
    tu.add_argument("--storage", help="optuna storage URL (default: sqlite:///OUT/tune.sqlite)")
    tu.add_argument("--out", default="tuning", help="directory for best.toml and the report")
    tu.set_defaults(func=cmd_tune)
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
        except KeyboardInterrupt:
            print("uavpath: interrupted", file=sys.stderr)
            code = 130
    for w in caught:
        if issubclass(w.category, UserWarning | RuntimeWarning):
            print(f"uavpath: warning: {w.message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
