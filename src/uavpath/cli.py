"""The ``uavpath`` command line: ``grid``, ``plan``, ``check``, ``experiment``, ``report``,
``tune``.

Exit codes: 0 success, 1 no collision-free path exists (``plan``: no path, or a planned
mission failed the vector check; ``check``: the mission is unsafe), 2 bad input, 3 the
system failed (disk full or read-only, out of memory), 130 interrupted (Ctrl-C or SIGTERM).
Every error is one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import math
import os
import re
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from .errors import ResourceError, UavpathError

EXIT_OK, EXIT_NO_PATH, EXIT_BAD_INPUT, EXIT_SYSTEM = 0, 1, 2, 3


@contextlib.contextmanager
def _flag(name: str | None = None, *, mismatch: bool = False):
    """Say a library error in the CLI's words: the parameter ``name`` becomes ``--name``,
    and a database of another spec gets the flags that get past it."""
    from .errors import DatabaseMismatch, ParameterError

    try:
        yield
    except DatabaseMismatch as e:
        if not mismatch:
            raise
        raise UavpathError(
            f"{e}; use another --db or pass --force to add this spec's runs"
        ) from None
    except ParameterError as e:
        if name is None or e.param is not None or not str(e).startswith(name):
            raise
        raise ParameterError(str(e), param=name) from None  # _in_flags names the flag


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line and exit 2
        self.exit(EXIT_BAD_INPUT, f"uavpath: error: {message}\n")


def _grid_from_args(args):
    """The grid of ``--map`` with the grid flags given (None: not given). A flag that cannot
    apply to the map is refused by ``load_map``; its message names the flag."""
    from .world.load import load_map
    from .world.mapoptions import map_fields

    if args.map is not None and not str(args.map).strip():
        raise UavpathError(
            "--map is empty: give a map file, or leave --map out for the sample city"
        )
    kw = {f.name: getattr(args, f.name, None) for f in map_fields()}
    if not isinstance(kw["risk_weight"], float | None):  # plan: a list of weights, swept
        kw["risk_weight"] = None
    return load_map(args.map, **{k: v for k, v in kw.items() if v is not None})


def _in_flags(e: Exception) -> str:
    """An error's message in the CLI's words: the parameter it is about becomes its flag."""
    text = str(e)
    param = getattr(e, "param", None)
    if param and text.startswith(param):
        return "--" + param.replace("_", "-") + text[len(param) :]
    return text


def _command(args) -> str:
    """The command line of this run, as a shell would take it back."""
    import shlex

    return "uavpath " + shlex.join(args.argv)


def _weights(text: str | None) -> list[float] | None:
    """``--risk-weight W1,W2,...`` -> the weights (finite, >= 0, distinct), or None."""
    if text is None:
        return None
    try:
        ws = [float(v) for v in text.split(",")]
    except ValueError:
        raise UavpathError(
            f"--risk-weight must be numbers separated by commas, like 0,1,4,16, got {text!r}"
        ) from None
    from .world.risk import MAX_WEIGHT

    if not ws or not all(math.isfinite(w) and 0 <= w <= MAX_WEIGHT for w in ws):
        raise UavpathError(
            f"--risk-weight values must be finite numbers in [0, {MAX_WEIGHT:g}], got {text!r}"
        )
    if len(set(ws)) != len(ws):
        raise UavpathError(f"--risk-weight lists a weight twice: {text!r}")
    if len(ws) > 64:
        raise UavpathError(f"--risk-weight takes at most 64 weights, got {len(ws)}")
    return ws


def cmd_grid(args) -> int:
    from .io import check_output_file

    t0 = time.perf_counter()
    for flag, path in (("--out", args.out), ("--png", args.png)):
        if path is not None:  # refused before the map is read: '', a folder, a file's child
            check_output_file(path, flag=flag)
    grid = _grid_from_args(args)
    if args.out:
        grid.save(args.out)
    if args.png:
        from .viz import save_grid_png

        save_grid_png(grid, args.png, title=_title(grid))
    from .pipeline import grid_line, grid_summary

    summary = grid_summary(grid)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{grid_line(summary)} in {time.perf_counter() - t0:.2f} s")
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


def _problem(args, grid):
    """--start/--goal cells, --start-lonlat/--goal-lonlat, or the paper's positions."""
    from .planners import Problem

    ends = {}
    for which in ("start", "goal"):
        cell, ll = getattr(args, which), getattr(args, f"{which}_lonlat")
        if cell and ll:
            raise UavpathError(f"give --{which} or --{which}-lonlat, not both")
        ends[which] = _pair(cell, f"--{which}") if cell else None
        ends[f"{which}_lonlat"] = _pair(ll, f"--{which}-lonlat", float) if ll else None
    return Problem.make(grid, **ends)


def _option_flags():
    """(flag dest, options field) for every planner parameter, once (first algorithm wins)."""
    from .options import OPTIONS, parameters

    seen = {}
    for algo in OPTIONS:
        for f in parameters(algo):
            seen.setdefault(f.name, f)
    return list(seen.values())


def _planner_params(args) -> dict[str, dict]:
    """Algorithm -> its parameters: the --params file, then the flags given (which win).

    A flag that none of the chosen algorithms takes is refused rather than ignored.
    """
    from .options import OPTIONS, parameters

    file_algo, from_file = None, {}
    if args.params:
        from .experiments.tune import read_params

        file_algo, from_file = read_params(args.params)
    algorithm = args.algorithm or file_algo or "ade"
    algos = list(OPTIONS) if algorithm == "all" else [algorithm]
    if file_algo is not None and file_algo not in algos:
        raise UavpathError(
            f"--params {args.params} holds {file_algo} parameters, not for --algorithm {algorithm}"
        )
    given = {f.name: getattr(args, f.name) for f in _option_flags()}
    given = {k: v for k, v in given.items() if v is not None}
    takers = {k: [a for a in algos if k in {f.name for f in parameters(a)}] for k in given}
    for k, who in takers.items():
        if not who:
            owners = [a for a in OPTIONS if k in {f.name for f in parameters(a)}]
            raise UavpathError(
                f"--{k} is a parameter of {' and '.join(owners)}, not of --algorithm {algorithm}"
            )
    out = {}
    for a in algos:
        names = {f.name for f in parameters(a)}
        p = dict(from_file) if a == file_algo else {}
        p.update({k: v for k, v in given.items() if k in names})
        out[a] = p
    return out


class _Progress:
    """``label [####....] done/total`` on one stderr line, cleared at the end; silent when
    stderr is not a terminal (or under --json)."""

    def __init__(self, label: str, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        width = 30
        bar = int(width * done / total)
        sys.stderr.write(f"\r{self.label:<10} [{'#' * bar}{'.' * (width - bar)}] {done}/{total}")
        if done >= total:
            sys.stderr.write("\r" + " " * (width + 30) + "\r")
        sys.stderr.flush()


#: How ``plan`` and ``check`` end the line of a mission refused for leaving the map's data.
_UNMAPPED_HINT = "give --unmapped empty if the area beyond the data is known to hold no building"


@contextlib.contextmanager
def _unmapped_hint():
    """A flight beyond the map's data, refused by the library, with the flag that allows it."""
    from .world.load import UnmappedError

    try:
        yield
    except UnmappedError as e:
        raise UavpathError(f"{e}; {_UNMAPPED_HINT}") from None


def cmd_plan(args) -> int:
    from .io import check_output_dir
    from .options import make_options
    from .pipeline import (
        check_outputs,
        json_value,
        make_missions,
        pareto_rows,
        pareto_table,
        plan_table,
        run_planners,
        sweep_weights,
        write_outputs,
    )
    from .planners import warmup
    from .result import PlanStatus

    if args.out is not None:  # refused before any work: '' or a file where the folder goes
        check_output_dir(args.out)
    params = _planner_params(args)
    if args.out is not None:  # and a file of the user's (or a folder) where the run's go
        check_outputs(args.out, list(params))
    for algo, p in params.items():  # a bad parameter is reported before any map is read
        make_options(algo, p)
    weights = _weights(args.risk_weight)
    with warnings.catch_warnings():
        if args.unmapped == "empty":  # the user knows: no warning that buildings are unknown
            from .world.load import UnmappedWarning

            warnings.simplefilter("ignore", UnmappedWarning)
        grid = _grid_from_args(args)
    if weights is not None and grid.cost is None:
        raise UavpathError("--risk-weight needs a cost layer: give --risk or --cost-raster")
    problem = _problem(args, grid)
    bad, msg = problem.check()
    if bad is not None:
        raise UavpathError(msg)
    tty = sys.stderr.isatty() and not args.json
    warmup()  # no planner's time includes numba's start-up
    progress = lambda a: _Progress(a.upper(), tty)  # noqa: E731
    pareto: list = []
    if weights is None:
        results = run_planners(problem, params, seed=args.seed, progress=progress)
    else:
        runs, chosen = sweep_weights(problem, params, weights, seed=args.seed, progress=progress)
        pareto = pareto_rows(runs, chosen)
        problem, results = runs[chosen].problem, runs[chosen].results
        grid = problem.grid
    for n in problem.notices:
        print(f"uavpath: notice: {n}", file=sys.stderr)
    ms = make_missions(
        results,
        grid,
        # a saved grid keeps the altitude it was built for (--altitude is refused there)
        altitude_m=args.altitude if args.altitude is not None else grid.options.altitude,
        smooth=args.smooth,
        end=args.end,
        speed_m_s=args.speed,
        unmapped=args.unmapped,
    )
    for n in ms.notices:
        if args.out or "mission files skipped" not in n:
            print(f"uavpath: notice: {n}", file=sys.stderr)
    if args.out and grid.georef.kind == "none":
        print(
            "uavpath: notice: report.html skipped: the map has no georeference",
            file=sys.stderr,
        )
    written = (
        write_outputs(
            args.out,
            grid,
            ms,
            problem,
            title=_title(grid),
            pareto=pareto,
            command=_command(args),
            notice=lambda n: print(f"uavpath: notice: {n}", file=sys.stderr),
        )
        if args.out
        else []
    )
    results = ms.results
    if args.json:
        docs = []
        for r in results:
            d = r.to_dict()
            d.update(ms.smoothed.get(r.algorithm, {}))
            d["start"], d["goal"] = list(problem.start), list(problem.goal)
            if r.algorithm in ms.checks:
                rep = ms.checks[r.algorithm].to_dict()
                d["mission_check"] = {k: v for k, v in rep.items() if k != "legs"}
            if r.algorithm in ms.unmapped:
                d["mission_unmapped"] = ms.unmapped[r.algorithm]
            if pareto:  # the chosen weight, and a row per weight for this algorithm
                d["risk_weight"] = next(row["weight"] for row in pareto if row["chosen"])
                d["pareto"] = [
                    {k: json_value(v) for k, v in row.items() if k not in ("algorithm", "label")}
                    for row in pareto
                    if row["algorithm"] == r.algorithm
                ]
            docs.append(d)
        print(json.dumps(docs if len(docs) > 1 else docs[0]))
    else:
        lines = plan_table(grid, problem, ms, written)
        if pareto:
            k = next((i for i, x in enumerate(lines) if x.startswith("  wrote ")), len(lines))
            lines[k:k] = [
                "risk weights (cost under each weight; risk under weight 1; * chosen, the "
                "knee of length against risk):"
            ]
            lines[k + 1 : k + 1] = pareto_table(pareto)
        print("\n".join(lines))
    failed = [r for r in results if r.status is not PlanStatus.EXACT]
    for r in failed:
        print(f"uavpath: {r.label}: {r.message}", file=sys.stderr)
    for r in results:
        if r.algorithm in ms.unsafe:
            rep = ms.unsafe[r.algorithm]
            print(f"uavpath: {r.label}: mission not written, {rep.message()}", file=sys.stderr)
    beyond = [r.label for r in results if r.algorithm in ms.unmapped]
    for r in results:
        if r.algorithm in ms.unmapped:
            why = ms.unmapped[r.algorithm]
            print(f"uavpath: {r.label}: mission not written, {why}", file=sys.stderr)
    if beyond:  # the run asked for an area without data: bad input, said last
        box = ",".join(f"{v:.5f}" for v in grid.data_bbox or grid.georef.bbox)
        raise UavpathError(
            f"the mission{'s' * (len(beyond) > 1)} of {', '.join(beyond)} not written: "
            f"{'they fly' if len(beyond) > 1 else 'it flies'} beyond the data of "
            f"{Path(grid.meta.get('source', 'the map')).name} (W,S,E,N {box}), where "
            f"buildings are unknown; {_UNMAPPED_HINT}"
        )
    no_path = any(r.status is PlanStatus.NO_PATH for r in results)
    return EXIT_NO_PATH if len(failed) == len(results) or no_path or ms.unsafe else EXIT_OK


def _terrain_options(args):
    """The terrain options of ``check`` (``--terrain``, ``--terrain-voids``, ``--ceiling``)."""
    from .world.mapoptions import MapOptions

    with _flag():
        opts = MapOptions(
            terrain=args.terrain, terrain_voids=args.terrain_voids, ceiling=args.ceiling
        )
        opts.check("osm", str(args.map))
    return opts


def _check_terrain(opts, flight, obstacles, margin_m: float):
    """The terrain of ``check --terrain`` under the flight, its margin and the footprints
    within it."""
    from .world.envelope import reach
    from .world.terrain import read_terrain

    lon, lat = flight.extent_lonlat()
    box = (float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max()))
    box = reach(obstacles, box, margin_m + 1.0)
    pad = 2.0 / 110_000.0  # 2 m: the flight's own extent, rounded outwards
    box = (box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad)
    terrain = read_terrain(opts.terrain, bbox=box, voids=opts.terrain_voids or "fill")
    if terrain.voids_filled:
        warnings.warn(
            f"{terrain.voids_filled} void samples of the terrain near the flight filled from "
            "the highest valid neighbours; --terrain-voids error refuses them",
            stacklevel=1,
        )
    return terrain


def cmd_check(args) -> int:
    from types import SimpleNamespace

    from .mission.check import check_flight
    from .mission.read import read_mission
    from .units import parse_length
    from .world.load import load_obstacles
    from .world.mapoptions import DEFAULT_CEILING_M

    margin, unit = parse_length(args.margin, what="--margin", allow=("m", "cells"))
    if unit != "m":
        raise UavpathError(f"--margin must be metres, like 5m, got {args.margin!r}")
    if args.default_height is not None and args.clearance is None:
        warnings.warn(
            "--default-height has no effect without --clearance: every building is an "
            "obstacle at every altitude",
            stacklevel=1,
        )
    flight = read_mission(args.mission)
    opts = _terrain_options(args)
    if opts.terrain is None and args.clearance is not None and flight.altitude_guesses:
        raise UavpathError(
            f"{args.mission}: --clearance compares altitudes above home with building heights, "
            f"and the file has {flight.altitude_guesses[0]}: unverifiable until terrain data "
            "is used; check without --clearance (every building an obstacle at every altitude)"
        )
    # The map must know the buildings around every point flown, loiter circles included:
    # the regions' points come after the positions, labelled with their region.
    lon, lat = flight.extent_lonlat()
    labels = [*flight.labels, *(r.label for r in flight.regions for _ in r.lon)]
    near = SimpleNamespace(lon=lon, lat=lat, labels=labels)
    with _unmapped_hint():
        obstacles, crs, source = load_obstacles(
            args.map, no_fly=args.no_fly, near=near, unmapped=args.unmapped
        )
    terrain = None if opts.terrain is None else _check_terrain(opts, flight, obstacles, margin)
    with _flag("margin"), _flag("clearance"), _flag("default_height"), _flag("terrain"):
        rep = check_flight(
            flight,
            obstacles,
            crs,
            margin,
            overfly_clearance_m=args.clearance,
            default_height_m=args.default_height,
            terrain=terrain,
            ceiling_m=None if terrain is None else (args.ceiling or DEFAULT_CEILING_M),
        )
    if args.json:
        doc = {"mission": str(args.mission), "map": source, "crs": crs, **rep.to_dict()}
        doc["notes"] = list(flight.notes)
        doc["altitude_guesses"] = list(flight.altitude_guesses)
        print(json.dumps(doc))
    else:
        print(
            f"{args.mission}: {len(rep.legs)} legs against {len(obstacles)} obstacles of {source}"
        )
        print("\n".join(rep.table() + [f"note: {n}" for n in flight.notes] + [rep.message()]))
    return EXIT_OK if rep.safe else EXIT_NO_PATH


def cmd_experiment(args) -> int:
    from .experiments.runner import run_spec
    from .experiments.spec import load_spec
    from .io import check_output_dir

    check_output_dir(args.out)
    spec = load_spec(args.spec)
    t0 = time.perf_counter()
    with _flag("workers"), _flag(mismatch=True):
        ran, skipped, db, files = run_spec(
            spec,
            args.out,
            db=args.db,
            workers=args.workers,
            scheduler=args.scheduler,
            force=args.force,
            progress=_Progress("runs"),
        )
    # skipped: the runs this process did not do, found done or done meanwhile by another
    # process on the same database, so the "now" counts of several processes add up
    print(
        f"{spec.name}: {ran} runs now, {skipped} done before or by another process, in {db}, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    for f in files:
        print(f"  wrote {f}")
    return EXIT_OK


def cmd_view(args) -> int:
    import webbrowser

    target = Path(args.dir)
    if target.is_dir():
        page = target / "report.html"
        if not page.is_file():
            raise UavpathError(
                f"no report.html in {target}: uavpath plan ... --out {target} writes one "
                "(on a map with a georeference; a Moving AI .map has none)"
            )
    elif target.is_file():
        if target.suffix.lower() not in (".html", ".htm"):
            raise UavpathError(f"{target} is not a report: give a plan's --out folder or its .html")
        page = target
    else:
        raise UavpathError(f"not found: {target}")
    uri = page.resolve().as_uri()
    if not webbrowser.open(uri):
        print(uri)  # no browser here: the address, to open elsewhere
        raise ResourceError(f"no browser could be started; open {uri}")
    print(f"opened {uri}")
    return EXIT_OK


def cmd_report(args) -> int:
    from .experiments import report
    from .experiments.store import Store
    from .io import check_output_dir

    check_output_dir(args.out)
    if not Path(args.db).is_file():
        raise UavpathError(f"results database not found: {args.db}")
    # read-only: a report never changes the database, nor makes one of a foreign file
    with Store(args.db, readonly=True, timeout=report.LOCK_TIMEOUT) as store:
        files = report.write_report(store, args.out, args.spec_hash)
    for f in files:
        print(f"  wrote {f}")
    return EXIT_OK


def cmd_tune(args) -> int:
    from . import __version__
    from .experiments.spec import load_spec
    from .experiments.tune import tune
    from .io import OutputSet, atomic_write_text, check_output_dir

    check_output_dir(args.out)
    spec = load_spec(args.spec)
    with _flag("budget"):
        rep = tune(
            spec,
            args.budget,
            storage=args.storage,
            out_dir=args.out,
            progress=_Progress("trials"),
            objective=args.objective,
        )
    # The files of one tuning go in as one set (as plan's do): an interrupt leaves the older
    # set whole, and a run without a front removes an older run's front. The study's
    # storage is not in the set: it outlives runs, so that the next one resumes it.
    info = {
        "uavpath": __version__, "study": rep.study, "objective": rep.objective,
        "trials": rep.trials, "complete": rep.complete, "pruned": rep.pruned,
    }  # fmt: skip
    with OutputSet(args.out, owns=TUNE_FILES.__contains__, manifest=TUNE_MANIFEST, info=info) as f:
        atomic_write_text(f.path("best.toml"), rep.toml())
        atomic_write_text(f.path("tune-report.txt"), rep.text() + "\n")
        if rep.front:
            from .viz import save_pareto_png

            save_pareto_png(rep.front, rep.best_params, f.path(TUNE_FRONT), title=rep.study)
    print(rep.text())
    print("\n".join(f"  wrote {Path(args.out) / n}" for n in f.files))  # the manifest last
    return EXIT_OK


#: The files ``tune`` writes into ``--out`` (one set, with :data:`TUNE_MANIFEST`); none has a
#: name of plan's files (``plan`` writes a pareto.png of its own), so that the two can share
#: a folder without either set removing the other's files.
TUNE_FRONT = "tune-pareto.png"
TUNE_FILES = frozenset({"best.toml", "tune-report.txt", TUNE_FRONT})
TUNE_MANIFEST = "tune.json"


def _f(flag: str, help: str, **kw) -> tuple[str, dict]:
    return flag, {"help": help, **kw}


#: ``--unmapped`` of ``plan`` and ``check``: what the area beyond the map's data holds.
_UNMAPPED_FLAG = {
    "help": "beyond the map's data (its header box): unknown (default: a mission that flies "
    "there is refused, exit 2) or empty (known to hold no building)",
    "choices": ["unknown", "empty"],
    "default": "unknown",
}


def _commands() -> dict:
    """Command -> (help, [(flag, argparse keywords)]). Built when the parser is, so that
    importing the CLI stays light."""
    from .mission.waypoints import ENDS
    from .options import OPTIONS
    from .world.mapoptions import map_fields

    _GRID = [  # the options of every command that builds a grid, from MapOptions
        _f("--map", ".osm[.bz2|.gz|.pbf], Moving AI .map or saved .npz (default: the sample city)"),
        *[
            _f(
                "--" + f.name.replace("_", "-"),
                f.metadata["help"],
                **{
                    "float": {"type": float},
                    "choice": {"choices": f.metadata.get("choices")},
                    "flag": {"action": "store_true", "default": None},
                }.get(f.metadata["kind"], {}),
            )
            for f in map_fields()
            if f.metadata.get("flag", True)
        ],
    ]
    _help = {f.name: f.metadata["help"] for f in map_fields()}
    _PLAN = [
        _f("--start", "start cell X,Y (x column, y row; row 0: south edge, or a .map's 1st line)"),
        _f("--start-lonlat", "start as LON,LAT degrees"),
        _f("--goal", "goal cell X,Y"),
        _f("--goal-lonlat", "goal as LON,LAT degrees"),
        _f("--algorithm", "default: ade, or that of --params", choices=[*OPTIONS, "all"]),
        _f("--params", "TOML [[algorithms]] table, e.g. the best.toml of tune"),
        # one flag per planner parameter, from the options classes
        *[
            _f(f"--{o.name}", f"{o.metadata['help']} ({o.default})", type=o.metadata["kind"])
            for o in _option_flags()
        ],
        _f("--seed", "seed (default: drawn and printed)", type=int),
        _f("--smooth", "shorten the path by collision-free shortcuts", action="store_true"),
        _f("--end", "at the goal: land (default), rtl or none", choices=ENDS, default="land"),
        _f("--speed", "cruise speed, m/s", type=float),
        _f("--unmapped", **_UNMAPPED_FLAG),
        _f("--out", "directory for the figures and mission files"),
        _f("--json", "print the results as JSON", action="store_true"),
    ]
    return {  # command -> (help, options)
        "grid": (
            "build the safe occupancy grid of a map",
            [
                *_GRID,
                _f("--risk-weight", _help["risk_weight"], type=float),
                _f("--out", "write the grid as .npz"),
                _f("--png", "write the grid picture as .png"),
                _f("--json", "print one JSON object", action="store_true"),
            ],
        ),
        "plan": (
            "plan a path and write the mission files",
            [
                *_GRID,
                _f(
                    "--risk-weight",
                    "W or W1,W2,...: plan at each weight of the cost layer (1 + W (c - 1)); "
                    "the knee of length against risk is chosen",
                ),
                *_PLAN,
            ],
        ),
        "check": (
            "check a mission file against the map's footprints",
            [
                _f("mission", ".waypoints, .plan, .geojson or .kml"),
                _f("--map", ".osm[.bz2|.gz|.pbf] or a saved .npz (default: the sample city)"),
                _f("--margin", "clearance every leg must keep", default="5m"),
                _f("--no-fly", "GeoJSON file of no-fly polygons (lon/lat)"),
                _f("--clearance", "overfly buildings this many metres below a leg", type=float),
                _f(
                    "--default-height",
                    "height, metres, of buildings with no height tag",
                    type=float,
                ),
                _f("--unmapped", **_UNMAPPED_FLAG),
                _f("--terrain", _help["terrain"] + "; every leg is checked in 3D"),
                _f("--terrain-voids", _help["terrain_voids"], choices=("fill", "error")),
                _f("--ceiling", _help["ceiling"], type=float),
                _f("--json", "print the report as JSON", action="store_true"),
            ],
        ),
        "experiment": (
            "run a TOML experiment spec (the paper's protocol)",
            [
                _f("spec", "experiment spec (.toml), e.g. experiments/paper.toml"),
                _f("--out", "directory for tables and figures", default="results"),
                _f("--db", "results database (default: OUT/results.sqlite)"),
                _f("--workers", "local worker processes (default: all cores)", type=int),
                _f("--scheduler", "Dask scheduler address, e.g. tcp://10.0.0.5:8786"),
                _f(
                    "--force",
                    "add to a database that holds another spec's runs",
                    action="store_true",
                ),
            ],
        ),
        "view": (
            "open the report.html of a plan's --out folder in the browser",
            [_f("dir", "the folder a plan --out wrote (or its report.html)")],
        ),
        "report": (
            "rebuild the tables and figures from a results database",
            [
                _f("--db", "results database", required=True),
                _f("--out", "directory for tables and figures", default="results"),
                _f("--spec-hash", "which spec (default: the latest)"),
            ],
        ),
        "tune": (
            "irace-style tuning of DE/ADE with optuna",
            [
                _f("spec", "experiment spec (.toml): its map, scenarios, runs, seed"),
                _f("--budget", "trials in the study", type=int, required=True),
                _f("--storage", "optuna storage URL (default: sqlite:///OUT/tune.sqlite)"),
                _f("--out", "directory for best.toml and the report", default="tuning"),
                _f(
                    "--objective",
                    "cost (the paper's), time, or both (a Pareto front, tune-pareto.png)",
                    choices=["cost", "time", "both"],
                    default="cost",
                ),
            ],
        ),
    }


_GROUPS = {"--map": "map and grid", "--start": "start and goal", "--algorithm": "planner",
           "--smooth": "output"}  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="uavpath", description="Offline UAV path planning over real cities.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (text, flags) in _commands().items():
        c = sub.add_parser(name, help=text)
        group = c if name != "plan" else None  # plan's many options come in groups
        for flag, kw in flags:
            if group is None or (name == "plan" and flag in _GROUPS):
                group = c.add_argument_group(_GROUPS[flag])
            group.add_argument(flag, **kw)
        c.set_defaults(func=globals()[f"cmd_{name}"])
    return p


#: OSError numbers that mean the user pointed at the wrong thing (exit 2), not that the
#: system failed (disk full, read-only, I/O error, no permission: exit 3).
_BAD_PATH = {errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.ENAMETOOLONG}


def _os_error(e: OSError) -> tuple[int, str]:
    where = f"{e.filename}: " if e.filename else ""
    why = e.strerror or type(e).__name__
    code = EXIT_BAD_INPUT if e.errno in _BAD_PATH else EXIT_SYSTEM
    return code, f"{where}{why}"


def _quiet_stdout() -> None:
    """stdout failed (a full disk, a closed pipe): point it at /dev/null, so that the
    interpreter's last flush cannot fail again with a traceback."""
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _terminate(signum, frame) -> None:  # SIGTERM: the same clean stop as Ctrl-C
    raise KeyboardInterrupt


#: A negative number or a list that starts with one (``-74.0,40.7,-73.9,40.8``).
_NEGATIVE = re.compile(r"-(?:\d|\.\d)[\d.,eE+\-]*")


def _negatives_joined(argv: list[str]) -> list[str]:
    """``--bbox -74,40.7,...`` as ``--bbox=-74,40.7,...``: argparse takes a value that starts
    with ``-`` for an option unless it is a plain negative number, so every western or
    southern box, start or goal would need ``=``."""
    out: list[str] = []
    for token in argv:
        prev = out[-1] if out else ""
        if _NEGATIVE.fullmatch(token) and prev.startswith("--") and "=" not in prev:
            out[-1] = f"{prev}={token}"
        else:
            out.append(token)
    return out


def _run(argv) -> tuple[int, str | None]:
    """Parse ``argv`` and run the command; return its exit code and the one line to end
    stderr with, if any. The parser is built in here too: it loads the planners' options and
    the mission module (numba, 0.5 s), and a Ctrl-C or SIGTERM then is a stop like any other,
    not an import's traceback."""
    try:
        given = list(sys.argv[1:] if argv is None else argv)
        args = build_parser().parse_args(_negatives_joined(given))
        args.argv = given  # the report's command line
        code = args.func(args)
        sys.stdout.flush()
        return code, None
    except ResourceError as e:
        return EXIT_SYSTEM, f"uavpath: error: {_in_flags(e)}"
    except UavpathError as e:
        return EXIT_BAD_INPUT, f"uavpath: error: {_in_flags(e)}"
    except KeyboardInterrupt:
        return 130, "uavpath: interrupted"
    except MemoryError:
        return (
            EXIT_SYSTEM,
            "uavpath: error: out of memory (try a smaller --bbox or a larger --cell)",
        )
    except OSError as e:
        stdout = e.errno in (errno.ENOSPC, errno.EPIPE, errno.EIO) and _is_stdout_error()
        if stdout:
            _quiet_stdout()
        code, why = _os_error(e)
        return code, f"uavpath: error: {'stdout: ' if stdout else ''}{why}"
    except ImportError as e:
        # A SIGTERM (or Ctrl-C) that lands while a C extension is being imported comes out
        # as an ImportError caused by the KeyboardInterrupt: it is still a stop. Otherwise a
        # module that cannot load here is the system failing (often memory, under ulimit -v).
        if isinstance(e.__cause__ or e.__context__, KeyboardInterrupt):
            return 130, "uavpath: interrupted"
        return EXIT_SYSTEM, f"uavpath: error: cannot load {e.name or 'a module'}: {e}"
    except Exception as e:  # a bug: still one line, and an exit code that is not "no path"
        where = e.__traceback__
        while where is not None and where.tb_next is not None:
            where = where.tb_next
        at = (
            f" at {Path(where.tb_frame.f_code.co_filename).name}:{where.tb_lineno}" if where else ""
        )
        return EXIT_SYSTEM, (
            f"uavpath: internal error ({type(e).__name__}{at}: {e}); please report it"
        )


def main(argv=None) -> int:
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code, last = _run(argv)
        finally:
            # From the console script the handler stays until the process exits, so that a
            # SIGTERM after the command (while the interpreter shuts down) is still a clean
            # stop; an in-process caller (tests, notebooks) gets its handler back.
            if in_main and argv is not None:
                signal.signal(signal.SIGTERM, previous)
    for w in caught:  # warnings first: the error, when there is one, is the last line
        if issubclass(w.category, UserWarning | RuntimeWarning):
            print(f"uavpath: warning: {w.message}", file=sys.stderr)
    if last is not None:
        print(last, file=sys.stderr)
    return code


def _is_stdout_error() -> bool:
    try:
        sys.stdout.flush()
    except OSError:
        return True
    return False


if __name__ == "__main__":
    sys.exit(main())
