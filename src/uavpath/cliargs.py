"""The ``uavpath`` command line's grammar and words: its commands and flags, the flags'
values made into the library's inputs, and the library's errors said in the flags' words.

The flags of the map and of the planners are made from the options' metadata
(:func:`uavpath.world.mapoptions.map_fields`, :func:`uavpath.options.parameters`);
:mod:`uavpath.cli` runs the commands and prints. Importing this module stays light: the
options are loaded when the parser is built.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import re

from .errors import UavpathError

__all__ = [
    "EXIT_OK",
    "EXIT_NO_PATH",
    "EXIT_BAD_INPUT",
    "EXIT_SYSTEM",
    "UNMAPPED_HINT",
    "build_parser",
    "negatives_joined",
    "in_flags",
    "command_line",
    "parse_weights",
    "parse_pair",
    "option_flags",
    "planner_params",
    "CHECK_MAP",
    "check_options",
    "grid_from_args",
    "problem_from_args",
    "flag_errors",
    "unmapped_hint",
    "os_error",
]

#: The exit codes: success, no safe path (or an unsafe mission), bad input (argparse's own
#: errors included), the system failed.
EXIT_OK, EXIT_NO_PATH, EXIT_BAD_INPUT, EXIT_SYSTEM = 0, 1, 2, 3
#: How ``plan`` and ``check`` end the line of a mission refused for leaving the map's data.
UNMAPPED_HINT = "give --unmapped empty if the area beyond the data is known to hold no building"


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line and exit 2
        self.exit(EXIT_BAD_INPUT, f"uavpath: error: {message}\n")


def in_flags(e: Exception, *, flags: bool = True) -> str:
    """An error's message in the CLI's words. With ``flags`` (a command whose options are
    flags, not a spec's keys) the parameter it is about becomes its flag, and so do the map
    options it names (``give risk or cost_raster`` -> ``give --risk or --cost-raster``,
    ``pass cost_nodata=V`` -> ``pass --cost-nodata V``); without, it is left as it is."""
    import re

    from .world.mapoptions import map_fields

    text = str(e)
    if not flags:
        return text
    param = getattr(e, "param", None)
    if param and text.startswith(param):
        text = "--" + param.replace("_", "-") + text[len(param) :]
    flag_of = {f.name: "--" + f.name.replace("_", "-") for f in map_fields()}
    for name, flag in flag_of.items():
        if "_" in name:  # one word of its own: cost_raster, never "raster" in a sentence
            text = re.sub(rf"(?<![\w-]){name}=(\S+)", rf"{flag} \1", text)
            text = re.sub(rf"(?<![\w-]){name}\b", flag, text)

    def options(m: re.Match) -> str:  # "give risk or cost_raster": a list of options
        return "give " + " or ".join(flag_of.get(w, w) for w in m[1].split(" or "))

    return re.sub(r"\bgive ([\w-]+(?: or [\w-]+)+)\b", options, text)


def command_line(args) -> str:
    """The command line of this run, as a shell would take it back."""
    import shlex

    return "uavpath " + shlex.join(args.argv)


def parse_weights(text: str | None) -> list[float] | None:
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


def parse_pair(text: str, what: str, kind=int):
    try:
        a, b = (kind(v) for v in text.split(","))
        return a, b
    except ValueError:
        raise UavpathError(f"{what} must be two numbers A,B, got {text!r}") from None


def option_flags():
    """(flag dest, options field) for every planner parameter, once (first algorithm wins)."""
    from .options import OPTIONS, parameters

    seen = {}
    for algo in OPTIONS:
        for f in parameters(algo):
            seen.setdefault(f.name, f)
    return list(seen.values())


def planner_params(args) -> dict[str, dict]:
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
    given = {f.name: getattr(args, f.name) for f in option_flags()}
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


def _f(flag: str, help: str, **kw) -> tuple[str, dict]:
    return flag, {"help": help, **kw}


#: The kinds of a map option (:mod:`uavpath.world.mapoptions`) and their argparse keywords;
#: the other kinds are strings, parsed by MapOptions.
_KIND_ARGS = {
    "float": {"type": float},
    "flag": {"action": "store_true", "default": None},
}


def _map_flag(f, help: str | None = None, **kw) -> tuple[str, dict]:
    """The flag of the map option ``f`` (a MapOptions field): its type or choices and its
    help from the field's metadata, ``help`` where a command gives the option a meaning of
    its own (``check``'s ``--margin`` and ``--clearance``)."""
    kind = f.metadata["kind"]
    args = {**_KIND_ARGS.get(kind, {}), **kw}
    if kind == "choice":
        args["choices"] = f.metadata["choices"]
    return _f("--" + f.name.replace("_", "-"), f.metadata["help"] if help is None else help, **args)


#: The map options ``check`` takes, as flags of its own (:func:`check_options`).
CHECK_MAP = (
    "margin", "no_fly", "clearance", "default_height", "terrain", "terrain_voids", "ceiling",
    "assume_flat",
)  # fmt: skip


#: ``--unmapped`` of ``plan`` and ``check``: what the area beyond the map's data holds.
UNMAPPED_FLAG = {
    "help": "beyond the map's data (its header box): unknown (default: a mission that flies "
    "there is refused, exit 2) or empty (known to hold no building)",
    "choices": ["unknown", "empty"],
    "default": "unknown",
}


def _commands() -> dict:
    """Command -> (help, [(flag, argparse keywords)]). Built when the parser is, so that
    importing the CLI stays light."""
    from .mission.waypoints import ENDS, FRAMES
    from .options import OPTIONS
    from .world.mapoptions import map_fields

    fields = {f.name: f for f in map_fields()}
    _GRID = [  # the options of every command that builds a grid, from MapOptions
        _f("--map", ".osm[.bz2|.gz|.pbf], Moving AI .map or saved .npz (default: the sample city)"),
        *[_map_flag(f) for f in map_fields() if f.metadata.get("flag", True)],
    ]
    said = {  # check's own words, for the options it gives a meaning of its own
        "margin": "clearance every leg must keep",
        "clearance": "overfly buildings this many metres below a leg",
        "terrain": fields["terrain"].metadata["help"] + "; every leg is checked in 3D",
    }
    default = {"margin": "5m"}  # a check always has a margin: the one plan's default grid has
    _CHECK = [_map_flag(fields[n], said.get(n), default=default.get(n)) for n in CHECK_MAP]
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
            for o in option_flags()
        ],
        _f("--seed", "seed (default: drawn and printed)", type=int),
        _f("--smooth", "shorten the path by collision-free shortcuts", action="store_true"),
        _f("--end", "at the goal: land (default), rtl or none", choices=ENDS, default="land"),
        _f("--speed", "cruise speed, m/s", type=float),
        _f(
            "--altitude-frame",
            "mission altitudes: amsl (the default over a terrain) or home (above take-off)",
            choices=FRAMES,
        ),
        _f("--unmapped", **UNMAPPED_FLAG),
        _f("--out", "directory for the figures and mission files"),
        _f("--json", "print the results as JSON", action="store_true"),
    ]
    return {  # command -> (help, options)
        "grid": (
            "build the safe occupancy grid of a map",
            [
                *_GRID,
                _map_flag(fields["risk_weight"]),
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
                *_CHECK,
                _f("--unmapped", **UNMAPPED_FLAG),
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
                _f(
                    "--algorithm",
                    "the spec's entry to tune (needed when it lists both)",
                    choices=["de", "ade"],
                ),  # fmt: skip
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
    return p


#: A negative number or a list that starts with one (``-74.0,40.7,-73.9,40.8``).
_NEGATIVE = re.compile(r"-(?:\d|\.\d)[\d.,eE+\-]*")


def negatives_joined(argv: list[str]) -> list[str]:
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


@contextlib.contextmanager
def flag_errors(*names: str, mismatch: bool = False):
    """Say a library error in the CLI's words: a parameter of ``names`` that a message starts
    with becomes ``--name``, and a database of another spec gets the flags that get past it."""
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
        name = next((n for n in names if str(e).startswith(n)), None)
        if name is None or e.param is not None:
            raise
        # named here, not by in_flags: experiment and tune leave a spec's keys as they are
        flag = "--" + name.replace("_", "-")
        raise ParameterError(flag + str(e)[len(name) :], param=name) from None


def grid_from_args(args):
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


def check_options(args):
    """``check``'s map options (:data:`CHECK_MAP`) as a
    :class:`~uavpath.world.mapoptions.MapOptions`, validated as ``plan``'s are (types,
    ranges, what needs what) and its files found, and its margin in metres; a warning when
    ``--default-height`` can have no effect (without ``--clearance``).

    Returns ``(options, margin_m)``. The refusals by kind of map file do not apply: the
    check reads the footprints (and their heights) of an OSM file or a saved grid alike.
    """
    import warnings

    from .units import parse_length
    from .world.mapoptions import MapOptions

    opts = MapOptions(**{n: getattr(args, n) for n in CHECK_MAP if getattr(args, n) is not None})
    opts.check_files()
    margin, unit = parse_length(opts.margin, what="--margin", allow=("m", "cells"))
    if unit != "m":
        raise UavpathError(f"--margin must be metres, like 5m, got {args.margin!r}")
    if opts.default_height is not None and opts.clearance is None:
        warnings.warn(
            "--default-height has no effect without --clearance: every building is an "
            "obstacle at every altitude",
            stacklevel=1,
        )
    return opts, margin


def problem_from_args(args, grid):
    """--start/--goal cells, --start-lonlat/--goal-lonlat, or the paper's positions."""
    from .planners import Problem

    ends = {}
    for which in ("start", "goal"):
        cell, ll = getattr(args, which), getattr(args, f"{which}_lonlat")
        if cell and ll:
            raise UavpathError(f"give --{which} or --{which}-lonlat, not both")
        ends[which] = parse_pair(cell, f"--{which}") if cell else None
        ends[f"{which}_lonlat"] = parse_pair(ll, f"--{which}-lonlat", float) if ll else None
    return Problem.make(grid, **ends)


@contextlib.contextmanager
def unmapped_hint():
    """A flight beyond the map's data, refused by the library, with the flag that allows it."""
    from .world.load import UnmappedError

    try:
        yield
    except UnmappedError as e:
        raise UavpathError(f"{e}; {UNMAPPED_HINT}") from None


#: OSError numbers that mean the user pointed at the wrong thing (exit 2), not that the
#: system failed (disk full, read-only, I/O error, no permission: exit 3).
_BAD_PATH = {errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.ENAMETOOLONG}


def os_error(e: OSError) -> tuple[int, str]:
    """An OSError as the exit code (2 a wrong path, 3 the system failed) and its words."""
    where = f"{e.filename}: " if e.filename else ""
    why = e.strerror or str(e) or type(e).__name__  # rasterio's errors have no strerror
    code = EXIT_BAD_INPUT if e.errno in _BAD_PATH else EXIT_SYSTEM
    return code, f"{where}{why}"
