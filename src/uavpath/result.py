"""How a plan ended: :class:`PlanStatus` and the frozen :class:`PlanResult`."""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from .values import finite_or_none

__all__ = ["PlanStatus", "PlanResult"]


class PlanStatus(enum.StrEnum):
    """How a planner ended.

    ``EXACT``: a collision-free path from start to goal (optimal for A*, the best found for
    DE and ADE). ``APPROXIMATE``: DE's best path still crosses obstacles or cuts corners;
    it is returned for inspection but is not safe to fly. ``NO_PATH``: start and goal are
    valid but no collision-free path joins them. ``NOT_FOUND``: start and goal are connected
    (a path exists) but the planner returned none; ADE when its best placement of the cuts
    puts one where no usable cell is (raise ``iterations`` or ``pop``, or lower ``regions``).
    ``INVALID_START`` / ``INVALID_GOAL``: the
    cell is outside the grid or occupied (building or margin).
    """

    EXACT = "exact"
    APPROXIMATE = "approximate"
    NO_PATH = "no_path"
    NOT_FOUND = "not_found"
    INVALID_START = "invalid_start"
    INVALID_GOAL = "invalid_goal"

    @property
    def solved(self) -> bool:
        return self is PlanStatus.EXACT


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The outcome of one planner run.

    Attributes
    ----------
    status : PlanStatus
    path : int64 array (N, 2) of cells (x, y), start first; empty (0, 2) when there is none.
        Every step goes to one of the 8 neighbours.
    cost : float
        Sum of step costs in cells: step lengths (1 orthogonal, sqrt(2) diagonal), each times
        the mean cost factor of its two cells when the grid has a cost layer; inf without a
        path.
    risk : float
        ``cost`` minus the unweighted cost (the step lengths) of the same path: what the cost
        layer added; 0 on a grid without one, inf without a path.
    steps : int
        N - 1, the paper's "path length" in cells.
    length_m : float
        Ground length of the polyline through the cell centres, metres (geodesic on degree
        grids; ``cost x cell`` on bare grids).
    seconds : float
        Wall time of the planner, grid preparation included.
    evaluations : int
        Fitness evaluations (DE, ADE); A* searches run (A*).
    generations : int
        DE generations run (0 for A*).
    history : float64 array
        Best fitness after the initial population and after each generation (DE, ADE).
    seed : int or None
        The seed that reproduces this run (None when a Generator was passed in).
    algorithm : str
        ``astar``, ``de`` or ``ade``.
    params : mapping
        The parameters used, defaults filled in.
    message : str
        One line for the user.
    expanded : int
        Cells expanded by A*'s search; for ADE only by the final region searches that
        rebuild the best candidate's path (the evolution's batched searches do not count
        their expansions, to keep the batch kernel lean; ``searches`` counts them); 0 for
        DE, which runs no search.
    searches : int
        Exact searches run: 1 for A* (and ADE with D = 1), ADE's region searches (evolution
        and final path), 0 for DE.
    clearance_m : float or None
        Smallest distance, metres, between the flown mission (straight legs between its
        waypoints, takeoff and landing included) and any footprint or no-fly zone, measured
        on the vectors; negative when a leg enters one. None until a mission is checked.
    risk : float
        What the cost layer added to the path's cost (cells).
    altitudes_m : float64 array (N,) or empty
        A path over altitude levels (``agl``): the altitude of each path cell, metres AMSL
        (a cell repeats where the path climbs or descends in it; ``cost`` is then in metres:
        the horizontal length plus the climb and descent weights). Empty for a 2D path.
    """

    status: PlanStatus
    path: np.ndarray
    cost: float
    steps: int
    length_m: float
    seconds: float
    evaluations: int
    generations: int
    history: np.ndarray
    seed: int | None
    algorithm: str
    params: Mapping[str, Any] = field(default_factory=dict)
    message: str = ""
    expanded: int = 0
    clearance_m: float | None = None
    searches: int = 0
    risk: float = 0.0
    altitudes_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        path = np.asarray(self.path, dtype=np.int64).reshape(-1, 2).copy()
        path.setflags(write=False)
        alts = np.asarray(self.altitudes_m, dtype=np.float64).reshape(-1).copy()
        if len(alts) and len(alts) != len(path):
            raise ValueError("PlanResult: one altitude per path cell, or none")
        alts.setflags(write=False)
        object.__setattr__(self, "altitudes_m", alts)
        hist = np.asarray(self.history, dtype=np.float64).copy()
        hist.setflags(write=False)
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "history", hist)
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))
        object.__setattr__(self, "status", PlanStatus(self.status))

    @property
    def label(self) -> str:
        if self.algorithm == "ade":
            return f"ADE (D={self.params.get('regions')})"
        return {"astar": "A*", "de": "DE"}.get(self.algorithm, self.algorithm)

    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON-ready values (path as a list of [x, y])."""

        num = finite_or_none
        return {
            "algorithm": self.algorithm,
            "status": self.status.value,
            "cost": num(self.cost),
            "risk": num(self.risk),
            "steps": self.steps,
            "length_m": num(self.length_m),
            "seconds": self.seconds,
            "evaluations": self.evaluations,
            "generations": self.generations,
            "expanded": self.expanded,
            "searches": self.searches,
            "clearance_m": None if self.clearance_m is None else num(self.clearance_m),
            "seed": self.seed,
            "params": dict(self.params),
            "message": self.message,
            "history": [num(v) for v in self.history],
            "path": self.path.tolist(),
            **({"altitudes_m": self.altitudes_m.tolist()} if len(self.altitudes_m) else {}),
        }
