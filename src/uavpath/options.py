"""Every planner parameter, once: its default, its range, its help and its validation.

One frozen dataclass per planner (:class:`AStarOptions`, :class:`DEOptions`,
:class:`ADEOptions`). Everything that takes planner parameters is derived from their fields:
:func:`~uavpath.planners.plan`, the CLI flags of ``uavpath plan``, the keys of an experiment
spec's ``[[algorithms]]`` tables, the ``--params`` files and the search space of ``tune``.

A field's ``metadata`` holds:

``help``
    One line for ``help()`` and ``--help``.
``kind``
    ``int``, ``float``, ``str`` or ``bool``; the types a value may have (booleans are never
    taken for numbers: ``F=True`` is refused).
``lo``, ``hi``, ``lo_open``, ``hi_open``
    The closed (or open) range of a number.
``choices``
    The allowed values of a string.
``tune``
    The range ``(lo, hi)`` or the categories that ``tune`` searches, when it tunes the field.
``runtime``
    True for settings that change how a run is carried out but never its result
    (ADE's ``workers`` and ``prune``): they are not spec keys, CLI flags or tuned.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .errors import ParameterError

__all__ = [
    "AStarOptions",
    "EvolutionOptions",
    "DEOptions",
    "ADEOptions",
    "OPTIONS",
    "STRATEGIES",
    "MIN_POP",
    "resolve_strategy",
    "Algorithm",
    "make_options",
    "parameters",
    "DEFAULT_OVERLAP",
    "MAX_REGIONS",
]

#: The paper's five strategies, numbered as in its Table 2 / irace setup, -> scipy names.
STRATEGIES: dict[int, tuple[str, str]] = {
    1: ("DE/rand/1", "rand1bin"),
    2: ("DE/best/1", "best1bin"),
    3: ("DE/rand-to-best/1", "currenttobest1bin"),  # x_i + F(best - x_i) + F(r1 - r2)
    4: ("DE/best/2", "best2bin"),
    5: ("DE/rand/2", "rand2bin"),
}
_BY_NAME = {}
for _num, (_paper, _scipy) in STRATEGIES.items():
    for _alias in (
        str(_num),
        _paper.lower(),
        _scipy,
        _scipy.removesuffix("bin"),
        _paper.lower().removeprefix("de/").replace("/", ""),
    ):
        _BY_NAME[_alias] = _scipy
# scipy needs this many individuals: 5 for any init array, and r1..r5 distinct from i for rand/2.
MIN_POP = {"rand1bin": 5, "best1bin": 5, "currenttobest1bin": 5, "best2bin": 5, "rand2bin": 6}


def resolve_strategy(strategy: object) -> str:
    """A paper name (``DE/rand/1``), a number 1..5 or a scipy name -> the scipy name."""
    key = str(strategy).strip().lower()
    if key not in _BY_NAME:
        good = ", ".join(f"{n} = {p} ({s})" for n, (p, s) in STRATEGIES.items())
        raise ParameterError(f"unknown DE strategy {strategy!r}; use one of: {good}")
    return _BY_NAME[key]


Algorithm = Literal["astar", "de", "ade"]

#: ADE band overlap in cells. 8 was best with octile-only region searches
#: (docs/benchmarks/regions.md); with landmarks a wider band costs a found path little and
#: saves failed band searches, which explore their whole strip before the band is widened:
#: ADE D=4 on the dense city (Monaco, 5 m; 2 seeds, paper defaults) took 9.3 s at 8, 5.6 s
#: at 16, 4.5 s at 24, 3.8 s at 32, 5.9 s at 48, 6.4 s at 128; the bundled city and the
#: paper grid were flat within noise (0.15-0.17 s); every run found the optimal cost.
DEFAULT_OVERLAP = 32.0
#: Largest number of ADE regions D.
MAX_REGIONS = 64
#: Sane maxima: beyond them a run would take hours on any map (and the memory grows with
#: ``pop x design variables``).
MAX_POP = 10_000
MAX_ITERATIONS = 100_000
MAX_WAYPOINTS = 1_000


def _opt(default: Any, help: str, kind: type, **meta: Any) -> Any:
    return field(default=default, metadata={"help": help, "kind": kind, **meta})


def _number_ok(value: Any, kind: type) -> bool:
    if isinstance(value, bool | np.bool_):
        return False
    if kind is int:
        return isinstance(value, int | np.integer)
    return isinstance(value, int | float | np.integer | np.floating) and math.isfinite(value)


def _check(name: str, value: Any, meta: Mapping[str, Any]) -> Any:
    """Validate one value against its field's metadata; return it in its canonical type."""
    kind = meta["kind"]
    name = meta.get("label", name)
    if kind is bool:
        if not isinstance(value, bool | np.bool_):
            raise ParameterError(f"{name} must be true or false, got {value!r}")
        return bool(value)
    if kind is str:
        if not isinstance(value, str) or value not in meta["choices"]:
            raise ParameterError(
                f"{name} must be one of {', '.join(meta['choices'])}, got {value!r}"
            )
        return value
    if meta.get("optional") and value is None:
        return None
    lo, hi = meta.get("lo"), meta.get("hi")
    lo_open, hi_open = meta.get("lo_open", False), meta.get("hi_open", False)
    ok = _number_ok(value, kind)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        if lo is not None and hi is not None:
            rng = f"in {left}{lo:g}, {hi:g}{right}"
        else:
            rng = f"{'>' if lo_open else '>='} {lo:g}"
        what = (
            f"an integer {rng}"
            if kind is int
            else (f"in {rng[3:]}" if hi is not None else f"a number {rng}")
        )
        raise ParameterError(f"{name} must be {what}, got {value!r}")
    return int(value) if kind is int else float(value)


class _Options:
    """Validation shared by every options class (run by each dataclass's ``__post_init__``)."""

    algorithm: str = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = _check(f.name, getattr(self, f.name), f.metadata)
            object.__setattr__(self, f.name, value)

    def as_dict(self) -> dict[str, Any]:
        """Every field that can change a result (runtime settings left out)."""
        return {f.name: getattr(self, f.name) for f in parameters(self.algorithm)}

    def replace(self, **changes: Any) -> _Options:
        """A copy with ``changes`` applied (validated, unknown keys refused)."""
        return make_options(self.algorithm, {**_all_fields(self), **changes})


def _all_fields(opts: Any) -> dict[str, Any]:
    return {f.name: getattr(opts, f.name) for f in dataclasses.fields(opts)}


@dataclass(frozen=True)
class AStarOptions(_Options):
    """Options of the A* planner (optimal; deterministic, so no seed).

    Attributes
    ----------
    search : {"jps", "astar"}
        ``jps`` (default): A* with jump point search pruning, the same optimal cost with a
        fraction of the expansions; ``astar``: the plain cell-by-cell A* kernel.
    """

    algorithm = "astar"
    search: str = _opt(
        "jps",
        "exact search: jps (jump point search) or astar (plain)",
        str,
        choices=("jps", "astar"),
    )


@dataclass(frozen=True)
class EvolutionOptions(_Options):
    """DE control parameters shared by DE and ADE. Defaults: the paper's irace result
    (Table 2 and section 4.2).

    Attributes
    ----------
    pop : int
        Population size NP (>= 5; >= 6 for DE/rand/2; at most 10,000).
    F : float
        Scale factor, 0 < F <= 2. scipy accepts F < 2 only, so F = 2 runs as the largest
        double below 2.
    CR : float
        Crossover rate, 0 <= CR <= 1.
    strategy : str
        A paper name (``DE/rand/1``), a number 1..5 or a scipy name; stored as the scipy
        name (see :data:`STRATEGIES`).
    iterations : int
        Generations, 0..100,000.
    patience : int or None
        Stop after this many generations in a row without a better best fitness (a strict
        decrease); None (the default, and the paper's protocol) runs every generation.
    """

    pop: int = _opt(
        80, "population size NP", int, lo=5, hi=MAX_POP, tune=(5, 100), label="pop (NP)"
    )
    F: float = _opt(
        1.0, "DE scale factor, (0, 2]", float, lo=0, hi=2, lo_open=True, tune=(0.1, 2.0)
    )
    CR: float = _opt(0.2, "DE crossover rate, [0, 1]", float, lo=0, hi=1, tune=(0.1, 1.0))
    strategy: str = _opt(
        "DE/rand/1",
        "DE/rand/1, DE/best/1, DE/rand-to-best/1, DE/best/2, DE/rand/2 or 1..5",
        str,
        choices=tuple(s for _, s in STRATEGIES.values()),
        tune=tuple(STRATEGIES),
        aliases=True,
    )
    iterations: int = _opt(100, "DE generations", int, lo=0, hi=MAX_ITERATIONS)
    patience: int | None = _opt(
        None, "stop after N generations without a better best fitness", int, lo=1,
        hi=MAX_ITERATIONS, optional=True,
    )  # fmt: skip

    def __post_init__(self) -> None:
        # A strategy may be given by its paper name or number: store scipy's name.
        if isinstance(self.strategy, str | int) and not isinstance(self.strategy, bool):
            object.__setattr__(self, "strategy", resolve_strategy(self.strategy))
        else:
            raise ParameterError(f"unknown DE strategy {self.strategy!r}")
        super().__post_init__()
        need = MIN_POP[self.strategy]
        if self.pop < need:
            raise ParameterError(
                f"pop (NP) must be an integer >= {need} for {self.strategy}, got {self.pop!r}"
            )


@dataclass(frozen=True)
class DEOptions(EvolutionOptions):
    """Options of the DE baseline: :class:`EvolutionOptions` plus its path encoding.

    Attributes
    ----------
    waypoints : int
        K, free waypoints between start and goal (1..1,000). Design variables: 2K.
    penalty : float
        Fitness added per violation (a blocked cell entered or a corner cut), cells, > 0.
    """

    algorithm = "de"
    waypoints: int = _opt(
        4, "DE baseline waypoints K", int, lo=1, hi=MAX_WAYPOINTS, label="waypoints (K)"
    )
    penalty: float = _opt(100.0, "DE fitness per violation, cells", float, lo=0, lo_open=True)


@dataclass(frozen=True)
class ADEOptions(EvolutionOptions):
    """Options of ADE: :class:`EvolutionOptions` plus its regions.

    Attributes
    ----------
    regions : int
        D, the number of regions (the paper: 1..9; at most 64). DE evolves D - 1 cuts;
        D = 1 is plain A* on the whole map.
    overlap : float
        Band widening on each side of a region, cells (>= 0).
    workers : int or None
        Threads for the region searches (default: the CPU count, at most 8). The result does
        not depend on it.
    prune : bool
        Skip the region searches of a trial whose lower bound already exceeds its parent's
        fitness (DE rejects it anyway): the same run, fewer searches. False evaluates every
        trial in full (for checking).
    """

    algorithm = "ade"
    # Not tuned by default: ``tune`` searches regions over the span a spec lists.
    regions: int = _opt(
        4, "ADE regions D (1 = plain A*)", int, lo=1, hi=MAX_REGIONS, label="regions (D)"
    )
    overlap: float = _opt(DEFAULT_OVERLAP, "ADE band overlap, cells", float, lo=0)
    workers: int | None = _opt(
        None, "threads for region searches", int, lo=1, optional=True, runtime=True
    )
    prune: bool = _opt(True, "skip searches of trials that cannot win", bool, runtime=True)


#: Algorithm name -> its options class.
OPTIONS: dict[str, Any] = {
    "astar": AStarOptions,
    "de": DEOptions,
    "ade": ADEOptions,
}


def parameters(algorithm: str) -> tuple[dataclasses.Field[Any], ...]:
    """The fields of ``algorithm``'s options that can change a result (no runtime ones):
    the keys of a spec's ``[[algorithms]]`` table and of a ``--params`` file."""
    cls = OPTIONS[algorithm]
    return tuple(f for f in dataclasses.fields(cls) if not f.metadata.get("runtime"))


def _allowed() -> str:
    return "; ".join(
        f"{a}: {', '.join(f.name for f in dataclasses.fields(c))}" for a, c in OPTIONS.items()
    )


def make_options(algorithm: str, params: Mapping[str, Any] | None = None) -> _Options:
    """Validated options of ``algorithm`` from a mapping of parameters.

    Raises
    ------
    ParameterError
        An unknown algorithm, an unknown or misspelt key (the message lists the keys of
        every algorithm), or a value of the wrong type or out of range.
    """
    if algorithm not in OPTIONS:
        raise ParameterError(f"unknown algorithm {algorithm!r}; use one of {', '.join(OPTIONS)}")
    cls = OPTIONS[algorithm]
    params = dict(params or {})
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - names)
    if unknown:
        raise ParameterError(
            f"{algorithm} takes no parameter {unknown[0]!r}; parameters are {_allowed()}"
        )
    opts: _Options = cls(**params)
    return opts
