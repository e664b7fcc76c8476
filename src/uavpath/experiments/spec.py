"""Experiment specs: TOML -> validated, expanded configurations, scenarios and seeds.

A spec (see ``experiments/paper.toml``)::

    name = "paper"            # free text
    runs = 20                 # independent runs per configuration and scenario
    seed = 2021               # master seed

    [map]                     # any load_map option; path relative to the spec file
    cell = "1e-4deg"
    margin = 1

    [[scenarios]]             # start/goal: [x, y] cells, "paper" (the paper's relative
    name = "paper"            # positions, snapped to free cells) or *_lonlat = [lon, lat]
    start = "paper"
    goal = "paper"

    [[algorithms]]            # a list value expands to one configuration per element
    name = "ade"
    regions = [1, 2, 3]

Seeds: run ``r`` of every configuration and scenario uses
``SeedSequence(seed).spawn(runs)[r]``, reduced to a 63-bit integer that is stored with the
row, so any run can be repeated alone with ``plan(..., rng=that_seed)``. Sharing seeds across
configurations is the common-random-numbers design: differences between configurations are
not blurred by different random streams. ``runs`` and ``name`` are left out of the spec hash,
so raising ``runs`` later resumes the same experiment.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ParameterError, SpecError, UavpathError
from ..options import OPTIONS, make_options, parameters
from ..values import seed_of
from ..world.mapoptions import map_fields

__all__ = ["Spec", "Config", "Scenario", "load_spec", "parse_spec", "run_seeds", "ALGO_PARAMS"]

TOP_KEYS = {"name", "runs", "seed", "map", "scenarios", "algorithms"}
#: Most runs per configuration and scenario: a typo (an extra zero or three) would otherwise
#: queue millions of runs and their seeds before the first one starts.
MAX_RUNS = 10_000
#: Most configurations a spec's ``[[algorithms]]`` may expand to: five parameters of ten values
#: each are 100,000, each run ``runs`` times on every scenario; refused before they are built.
MAX_CONFIGURATIONS = 10_000
#: ``[map]`` keys: the map file and every :class:`~uavpath.world.mapoptions.MapOptions` field.
MAP_KEYS = {"path", *(f.name for f in map_fields())}
#: ``[map]`` keys that name files, resolved against the spec's folder (``risk`` unless it is
#: a preset name).
_PATH_KEYS = ("path", *(f.name for f in map_fields() if f.metadata["kind"] in ("file", "text")))
#: ``[map]`` keys that name several files (a list, or one comma-separated string).
_FILES_KEYS = tuple(f.name for f in map_fields() if f.metadata["kind"] == "files")
_FLOAT_KEYS = tuple(f.name for f in map_fields() if f.metadata["kind"] == "float")
SCENARIO_KEYS = {"name", "start", "goal", "start_lonlat", "goal_lonlat"}


def _spec_types(f) -> tuple:
    """The TOML types a spec value of options field ``f`` may have."""
    kind = f.metadata["kind"]
    if f.metadata.get("aliases"):  # a DE strategy by name or by its paper number
        return (str, int)
    return (kind,)


#: Parameters each algorithm accepts in a spec, with their TOML types: the fields of its
#: options class (:mod:`uavpath.options`) that can change a result.
ALGO_PARAMS: dict[str, dict] = {
    algo: {f.name: _spec_types(f) for f in parameters(algo)} for algo in OPTIONS
}
LABELS = {"astar": "A*", "de": "DE", "ade": "ADE"}


@dataclass(frozen=True)
class Config:
    """One algorithm with one value per parameter."""

    algorithm: str
    params: dict

    @property
    def key(self) -> str:
        return json.dumps({"algorithm": self.algorithm, "params": self.params}, sort_keys=True)

    def label(self, varying: set[str] | None = None) -> str:
        base = LABELS[self.algorithm]
        shown = {"regions": "D"}
        keys = sorted(varying if varying is not None else self.params)
        if self.algorithm == "ade" and "regions" not in keys and "regions" in self.params:
            keys = ["regions", *keys]
        parts = [f"{shown.get(k, k)}={self.params[k]}" for k in keys if k in self.params]
        return f"{base} ({', '.join(parts)})" if parts else base


@dataclass(frozen=True)
class Scenario:
    name: str
    start: tuple | str
    goal: tuple | str
    start_lonlat: tuple | None = None
    goal_lonlat: tuple | None = None


@dataclass(frozen=True)
class Spec:
    name: str
    runs: int
    seed: int
    map: dict
    scenarios: tuple[Scenario, ...]
    configs: tuple[Config, ...]
    base_dir: Path = field(default=Path("."), compare=False)
    source: dict = field(default_factory=dict, compare=False)

    @property
    def hash(self) -> str:
        given = dict(self.map)
        if "terrain" in given and "terrain_voids" not in given:
            # the default it runs with: filled voids were trusted before "unknown" became
            # the default, and a database of those rows must not be resumed on the new grid
            given["terrain_voids"] = "unknown"
        doc = {
            "seed": self.seed,
            "map": {
                k: (str(v) if k in _PATH_KEYS else list(v) if k in _FILES_KEYS else v)
                for k, v in given.items()
            },
            "scenarios": [s.__dict__ for s in self.scenarios],
            "configs": [c.key for c in self.configs],
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=list).encode()).hexdigest()[
            :16
        ]

    def map_options(self) -> dict:
        """Keyword arguments for :func:`uavpath.load_map` (paths resolved)."""
        opts = dict(self.map)
        path = opts.pop("path", None)
        if path is not None:
            path = str((self.base_dir / path).resolve())
        return {"path": path, **_resolved(opts, self.base_dir)}

    def labels(self) -> dict[str, str]:
        """Config key -> a short label naming the parameters that vary within its algorithm."""
        out = {}
        for algo in ALGO_PARAMS:
            cs = [c for c in self.configs if c.algorithm == algo]
            varying = {
                k for k in ALGO_PARAMS[algo] if len({json.dumps(c.params.get(k)) for c in cs}) > 1
            }
            for c in cs:
                out[c.key] = c.label(varying)
        return out


def run_seeds(master: int, runs: int) -> list[int]:
    """Per-run seeds: ``SeedSequence(master).spawn(runs)``, each as a 63-bit integer."""
    kids = np.random.SeedSequence(master).spawn(runs)
    return [seed_of(k) for k in kids]


def _check_keys(table: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise SpecError(
            f"{where}: unknown key {unknown[0]!r}; allowed keys: {', '.join(sorted(allowed))}"
        )


def _typed(value, types, key: str, where: str, *, swept: bool = True):
    """``value`` as one of ``types``; ``swept``: a list of them is allowed where ``value``
    came from (an ``[[algorithms]]`` entry, whose lists expand), and the message says so."""
    types = types if isinstance(types, tuple) else (types,)
    ok = any(
        (t is int and isinstance(value, int) and not isinstance(value, bool))
        or (t is float and isinstance(value, int | float) and not isinstance(value, bool))
        or (t is str and isinstance(value, str))
        for t in types
    )
    if not ok:
        names = " or ".join(
            "integer" if t is int else "number" if t is float else "string" for t in types
        )
        a = "an" if names.startswith("integer") else "a"
        if swept:
            raise SpecError(
                f"{where}: {key} must be {a} {names} (or a list of them), got {value!r}"
            )
        if isinstance(value, list):  # a list is a sweep in [[algorithms]] (and plan's weights)
            also = ""
            if key == "risk_weight" and all(isinstance(v, int | float) for v in value):
                also = (
                    f", or sweep them with uavpath plan --risk-weight {','.join(map(str, value))}"
                )
            raise SpecError(
                f"{where}: {key} must be one {names}, got {value!r}: [{where}] values are not "
                f"swept, only [[algorithms]] lists are (write one spec per value{also})"
            )
        raise SpecError(f"{where}: {key} must be {a} {names}, got {value!r}")
    return float(value) if types == (float,) else value


def _pair(value, key: str, where: str, kind=float):
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise SpecError(f"{where}: {key} must be [a, b], got {value!r}")
    return tuple(kind(v) for v in value)


def _label(name: object, what: str) -> str:
    """A name the tables, Markdown and the report print on one line: a non-empty string
    with no control character (a newline in a scenario's name broke table3.md's rows)."""
    if not isinstance(name, str):
        raise SpecError(f"{what} must be a string")
    if not name.strip() or any(not c.isprintable() for c in name):
        raise SpecError(f"{what} must be a non-empty line of printable characters, got {name!r}")
    return name


def _scenario(d: dict, i: int) -> Scenario:
    where = f"scenarios[{i}]"
    if not isinstance(d, dict):
        raise SpecError(f"{where} must be a table")
    _check_keys(d, SCENARIO_KEYS, where)
    ends = {}
    for end in ("start", "goal"):
        cell, ll = d.get(end), d.get(f"{end}_lonlat")
        if cell is not None and ll is not None:
            raise SpecError(f"{where}: give {end} or {end}_lonlat, not both")
        if ll is not None:
            ends[end] = ("lonlat", _pair(ll, f"{end}_lonlat", where))
        elif cell is None or cell == "paper":
            ends[end] = ("paper", None)
        else:
            if (
                not all(
                    isinstance(v, int) and not isinstance(v, bool)
                    for v in (cell if isinstance(cell, list) else [None])
                )
                or len(cell) != 2
            ):
                raise SpecError(
                    f'{where}: {end} must be [x, y] integer cells or "paper", got {cell!r}'
                )
            ends[end] = ("cell", tuple(cell))
    name = _label(d.get("name", f"scenario{i + 1}"), f"{where}: name")

    def pick(e):
        kind, v = ends[e]
        return "paper" if kind == "paper" else (v if kind == "cell" else None)

    return Scenario(
        name,
        pick("start"),
        pick("goal"),
        ends["start"][1] if ends["start"][0] == "lonlat" else None,
        ends["goal"][1] if ends["goal"][0] == "lonlat" else None,
    )


def _configs(d: dict, i: int) -> list[Config]:
    where = f"algorithms[{i}]"
    if not isinstance(d, dict):
        raise SpecError(f"{where} must be a table")
    name = d.get("name")
    if name not in ALGO_PARAMS:
        raise SpecError(f"{where}: name must be one of {', '.join(ALGO_PARAMS)}, got {name!r}")
    allowed = ALGO_PARAMS[name]
    _check_keys(d, {"name", *allowed}, where)
    grid: dict[str, list] = {}
    for key, value in d.items():
        if key == "name":
            continue
        values = value if isinstance(value, list) else [value]
        if not values:
            raise SpecError(f"{where}: {key} is an empty list")
        grid[key] = [_typed(v, allowed[key], key, where) for v in values]
    count = math.prod(len(v) for v in grid.values())
    if count > MAX_CONFIGURATIONS:
        lists = " x ".join(f"{len(grid[k])} {k}" for k in sorted(grid) if len(grid[k]) > 1)
        raise SpecError(
            f"{where} expands to {count:,} configurations ({lists}), more than "
            f"{MAX_CONFIGURATIONS:,}: list fewer values, or split the spec"
        )
    out = []
    keys = sorted(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        params = dict(zip(keys, combo, strict=True))
        try:
            opts = make_options(name, params)
        except ParameterError as e:
            raise SpecError(f"{where}: {e}") from None
        if "strategy" in params:  # stored as scipy's name, as the runs record it
            params["strategy"] = opts.strategy  # type: ignore[attr-defined]
        out.append(Config(name, params))
    return out


def _resolved(opts: dict, base_dir: Path) -> dict:
    """``opts`` with its file keys (but ``path``) resolved against ``base_dir``."""
    from ..world.risk import PRESETS

    out = dict(opts)
    for key in _PATH_KEYS[1:]:
        if out.get(key) and not (key == "risk" and out[key] in PRESETS):
            out[key] = str((base_dir / out[key]).resolve())
    for key in _FILES_KEYS:
        value = out.get(key)
        if value:
            items = value.split(",") if isinstance(value, str) else value
            if isinstance(items, list | tuple) and all(isinstance(v, str) for v in items):
                out[key] = [str((base_dir / v.strip()).resolve()) for v in items]
    return out


def _check_map(mp: dict, base_dir: Path) -> None:
    """The ``[map]`` keys as :func:`uavpath.load_map` takes them: a key that cannot apply to
    the map's kind (``cell`` for a saved ``.npz``, ``no_fly`` for a ``.map``) or a number out
    of range is refused now, before any run, as the CLI refuses the flags."""
    from ..world.load import check_map_options

    opts = _resolved({k: v for k, v in mp.items() if k != "path"}, base_dir)
    try:
        with warnings.catch_warnings():  # "no effect" notices: load_map gives them at the run
            warnings.simplefilter("ignore")
            check_map_options(mp.get("path"), **opts)
    except UavpathError as e:
        raise SpecError(f"map: {_in_keys(str(e))}") from None


def _in_keys(text: str) -> str:
    """A map option's message in a spec's words: a flag it names (``--terrain``, written for
    the command line) becomes the ``[map]`` key (``terrain``), from the options' schema."""
    import re

    for f in map_fields():
        text = re.sub(rf"(?<![\w-])--{f.name.replace('_', '-')}(?![\w-])", f.name, text)
    return text


def parse_spec(doc: dict, base_dir: Path = Path(".")) -> Spec:
    """Validate a spec given as a dict (as read from TOML)."""
    if not isinstance(doc, dict):
        raise SpecError("a spec must be a TOML table")
    _check_keys(doc, TOP_KEYS, "spec")
    runs = doc.get("runs", 20)
    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
        raise SpecError(f"spec: runs must be an integer in [1, {MAX_RUNS:,}], got {runs!r}")
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"spec: seed must be an integer >= 0, got {seed!r}")
    name = _label(doc.get("name", "experiment"), "spec: name")
    mp = doc.get("map", {})
    if not isinstance(mp, dict):
        raise SpecError("spec: map must be a table")
    _check_keys(mp, MAP_KEYS, "map")
    for key in _FLOAT_KEYS:
        if key in mp:
            mp[key] = _typed(mp[key], float, key, "map", swept=False)
    for key in _PATH_KEYS:
        if key in mp and not isinstance(mp[key], str):
            raise SpecError(f"map: {key} must be a file path string")
    _check_map(mp, base_dir)
    scen = doc.get("scenarios", [{"name": "paper"}])
    if not isinstance(scen, list) or not scen:
        raise SpecError("spec: scenarios must be a non-empty array of tables")
    scenarios = tuple(_scenario(d, i) for i, d in enumerate(scen))
    if len({s.name for s in scenarios}) != len(scenarios):
        raise SpecError("spec: scenario names must be unique")
    algos = doc.get("algorithms")
    if not isinstance(algos, list) or not algos:
        raise SpecError("spec: algorithms must be a non-empty array of tables ([[algorithms]])")
    configs = []
    for i, d in enumerate(algos):
        configs += _configs(d, i)
        if len(configs) > MAX_CONFIGURATIONS:
            raise SpecError(
                f"spec: algorithms[0..{i}] expand to {len(configs):,} configurations, more "
                f"than {MAX_CONFIGURATIONS:,}: list fewer values, or split the spec"
            )
    if len({c.key for c in configs}) != len(configs):
        raise SpecError("spec: two algorithm entries give the same configuration")
    if mp.get("agl") is not None and any(c.algorithm == "de" for c in configs):
        raise SpecError(
            "map: agl (altitude levels) plans with astar or ade; de plans in 2D only: drop "
            "it, or fly at one altitude"
        )
    return Spec(name, runs, seed, dict(mp), scenarios, tuple(configs), base_dir, doc)


def load_spec(path) -> Spec:
    """Read and validate a TOML spec file."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"spec file not found: {path}")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: not valid TOML: {e}") from None
    return parse_spec(doc, path.parent)
