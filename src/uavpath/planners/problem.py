"""A planning problem: a grid, a start and a goal, and what every planner derives from them.

:class:`Problem` holds the grid with its two cells and computes, once and only when a planner
asks, the state that does not depend on the planner: the padded layout the search kernels
read and the connected components of the free cells. An experiment that plans hundreds of
runs on one map and scenario builds one Problem and shares it.

Endpoints are cells ``(x, y)``: x the column, y the row of ``grid.occupied[y, x]`` (row 0 is
the southern edge on OSM grids, the first map line on Moving AI grids). They are given as
cells, as lon/lat degrees on a georeferenced grid, or left out for the paper's relative
positions (Table 2's start and goal scaled to the grid, snapped to the nearest free cell).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import ndimage

from ..errors import ParameterError
from ..result import PlanStatus

if TYPE_CHECKING:
    from ..search.astar import Prepared
    from ..search.layered import LayeredGrid
    from ..world.grid import Grid

__all__ = [
    "Problem",
    "PAPER_GRID",
    "PAPER_START",
    "PAPER_GOAL",
    "paper_cell",
    "lonlat_cell",
    "check_endpoints",
    "components",
]

#: Largest grid (cells) for which :attr:`Problem.landmarks` are built (16 bytes a cell).
LANDMARK_MAX_CELLS = 50_000_000

#: The paper's Table 2: a 461 x 286 grid, start (84, 40), goal (387, 251).
PAPER_GRID = (461, 286)
PAPER_START = (84, 40)
PAPER_GOAL = (387, 251)


def paper_cell(grid: Grid, which: str) -> tuple[tuple[int, int], str | None]:
    """The paper's start or goal at the same relative position of ``grid``, snapped to the
    nearest free cell; returns the cell and a notice when it had to move (else None)."""
    rel = PAPER_START if which == "start" else PAPER_GOAL
    x = round(rel[0] / PAPER_GRID[0] * (grid.width - 1))
    y = round(rel[1] / PAPER_GRID[1] * (grid.height - 1))
    near = grid.nearest_free(x, y)
    if near is None:
        raise ParameterError("the grid has no free cell")
    if near != (x, y):
        return near, (
            f"{which} ({x}, {y}) (the paper's relative position) is occupied; "
            f"using the nearest free cell {near}"
        )
    return near, None


def lonlat_cell(grid: Grid, lonlat: Any, which: str = "point") -> tuple[int, int]:
    """The cell holding ``(lon, lat)`` degrees; ParameterError off the map or on a bare grid."""
    try:
        lon, lat = (float(v) for v in lonlat)
    except (TypeError, ValueError):
        raise ParameterError(f"{which} must be a (lon, lat) pair, got {lonlat!r}") from None
    if grid.georef.kind == "none":
        raise ParameterError(f"{which}_lonlat needs a georeferenced map (not a .map grid)")
    if not (np.isfinite(lon) and np.isfinite(lat)):
        raise ParameterError(f"{which} {lon:g},{lat:g} is not a finite lon/lat")
    georef: Any = grid.georef
    x, y = georef.lonlat_to_cell(lon, lat)
    if not grid.in_bounds(int(x), int(y)):
        box = grid.georef.bbox
        where = f" (map box {','.join(f'{v:.5f}' for v in box)})" if box else ""
        raise ParameterError(f"{which} {lon:g},{lat:g} is outside the map{where}")
    return int(x), int(y)


def _cell(c: Any, what: str) -> tuple[int, int]:
    try:
        x, y = c
        if isinstance(x, bool) or isinstance(y, bool) or int(x) != x or int(y) != y:
            raise ValueError
        return int(x), int(y)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{what} must be an (x, y) pair of integer cells, got {c!r}") from None


def _no_fly_at(grid: Grid, x: int, y: int) -> str | None:
    """``"no-fly zone 2"`` when a no-fly zone of the grid covers cell ``(x, y)``, else None.

    The occupancy's obstacle layer does not tell a footprint from a zone; the grid's vectors
    do: a zone covers the cell when it meets the cell's square (``conservative``) or holds
    its centre (``centre``), as the raster rules put it there (:mod:`uavpath.world.raster`).
    """
    obstacles = grid.obstacles
    if obstacles is None or grid.georef.kind == "none" or "no_fly" not in obstacles.kinds:
        return None
    import shapely

    from ..world.raster import cell_squares, to_metric

    square = cell_squares(grid.georef, x, x + 1, y, y + 1)[0, 0]
    probe = shapely.centroid(square) if grid.raster == "centre" else square
    zones = [i for i, kind in enumerate(obstacles.kinds) if kind == "no_fly"]
    metric = to_metric(obstacles.geoms[zones], grid.georef.metric_crs)
    for i, zone in zip(zones, metric, strict=True):
        if shapely.intersects(zone, probe):
            name = obstacles.ids[i]
            number = name.removeprefix("no-fly ").strip()
            return f"no-fly zone {number}" if number != name else "a no-fly zone"
    return None


#: Why a cell over the DEM's voids is closed (:attr:`~uavpath.world.envelope.Envelope.unknown`).
_UNKNOWN_GROUND = (
    "over ground the DEM does not know (a void; --terrain-voids fill trusts the heights "
    "filled from its highest valid neighbours)"
)


def _over_terrain_why(grid: Grid, x: int, y: int) -> str:
    """Why cell ``(x, y)`` is closed to a fixed-altitude flight over a terrain."""
    env, flight = grid.envelope, grid.flight
    assert env is not None and flight is not None
    cruise = flight[1]
    zone = _no_fly_at(grid, x, y)
    if zone is not None:
        return f"inside {zone}"
    ground, roof = float(env.ground_max[y, x]), float(env.roof_max[y, x])
    if roof >= ground and roof + env.clearance_m >= cruise:
        top = "of unknown height" if roof == np.inf else f"up to {roof:.1f} m AMSL"
        return f"under a building {top} (flight at {cruise:.1f} m AMSL)"
    if ground + env.clearance_m >= cruise:
        return f"where the ground reaches {ground:.1f} m AMSL (flight at {cruise:.1f} m AMSL)"
    return (
        f"where the ground falls to {float(env.ground_min[y, x]):.1f} m AMSL, more than the "
        f"ceiling of {env.ceiling_m:g} m below the flight at {cruise:.1f} m AMSL"
    )


def _ground_free(grid: Grid) -> Grid:
    """``grid`` with the cells a takeoff or landing may not use closed too: those within the
    margin of a building and those over unknown ground (over a terrain,
    :meth:`~uavpath.world.envelope.Envelope.closed_to_ground`; the grid itself elsewhere)."""
    if grid.envelope is None:
        return grid
    return grid.replace(occupied=grid.occupied | grid.envelope.closed_to_ground())


def check_endpoints(
    grid: Grid, start: Any, goal: Any
) -> tuple[tuple[int, int], tuple[int, int], PlanStatus | None, str]:
    """Validate start and goal; return them with a failing status and its message, if any."""
    s = _cell(start, "start")
    g = _cell(goal, "goal")
    for cell, what, status in (
        (s, "start", PlanStatus.INVALID_START),
        (g, "goal", PlanStatus.INVALID_GOAL),
    ):
        x, y = cell
        near = None
        ground_end = (
            grid.envelope is not None
            and grid.in_bounds(x, y)
            and not grid.occupied[y, x]
            and grid.envelope.closed_to_ground()[y, x]
        )
        if ground_end:
            # The takeoff climbs from the ground and the landing descends to it: beside a
            # building (within the margin) they would brush its walls, however low it is.
            near = _ground_free(grid).nearest_free(x, y)
            why = (
                f"{what} ({x}, {y}) is within the margin of a building, where a "
                f"{'takeoff' if what == 'start' else 'landing'} would pass its walls"
            )
        elif not grid.in_bounds(x, y):
            near = grid.nearest_free(x, y)
            why = f"{what} ({x}, {y}) is outside the {grid.width} x {grid.height} grid"
        elif grid.occupied[y, x]:
            near = grid.nearest_free(x, y)
            if grid.envelope is not None and grid.envelope.unknown[y, x]:
                where = _UNKNOWN_GROUND
            elif grid.flight is not None and grid.envelope is not None:
                where = _over_terrain_why(grid, x, y)
            elif not grid.buildings[y, x]:
                where = "inside the safety margin"
            else:
                zone = _no_fly_at(grid, x, y)
                where = "inside a building" if zone is None else f"inside {zone}"
            why = f"{what} ({x}, {y}) is {where}"
            if near is None:
                why += "; no cell is free"
        else:
            continue
        if near is not None:
            why += f"; nearest free cell is ({near[0]}, {near[1]})"
        return s, g, status, why
    return s, g, None, ""


def components(occupied: np.ndarray) -> np.ndarray:
    """Connected components of the free cells under the movement rule.

    A diagonal step needs both orthogonal cells free, so two cells joined by a diagonal step
    are also joined through 4-neighbours: the components are the 4-connected ones.
    """
    labels, _ = ndimage.label(~occupied)
    out: np.ndarray = labels
    return out


@dataclass(frozen=True, eq=False)
class Problem:
    """A grid with a start and a goal cell.

    Parameters
    ----------
    grid : Grid
    start, goal : (x, y)
        Integer cells. They are not required to be free: a planner given an occupied or
        off-grid endpoint returns ``INVALID_START`` / ``INVALID_GOAL`` with the nearest free
        cell in its message (see :meth:`check`).
    notices : tuple of str
        What the constructor decided for the user (an endpoint snapped to a free cell).

    Notes
    -----
    :attr:`prepared` and :attr:`labels` are computed on first use and kept, so planners that
    share a Problem share them (they are read-only for every planner).
    """

    grid: Grid
    start: tuple[int, int]
    goal: tuple[int, int]
    notices: tuple[str, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _cell(self.start, "start"))
        object.__setattr__(self, "goal", _cell(self.goal, "goal"))
        object.__setattr__(self, "notices", tuple(self.notices))
        grid = self.grid
        fixed = grid.envelope is not None and grid.options.agl is None
        if fixed and grid.flight is None and grid.in_bounds(*self.start):
            # Over a terrain the obstacles of a fixed-altitude flight depend on its home,
            # the ground at the start: every planner sees the grid of that flight.
            from ..world.envelope import fly_at

            object.__setattr__(self, "grid", fly_at(grid, self.start, grid.options.altitude))
        elif fixed and grid.flight is not None and grid.in_bounds(*self.start):
            # a grid flown from one home cannot serve another start: its obstacles are
            # those of a flight at that home's height
            from ..world.envelope import home_amsl

            home = home_amsl(grid, self.start)
            if abs(home - grid.flight[0]) > 1e-6:
                raise ParameterError(
                    f"the grid's flight is set for a home at {grid.flight[0]:.2f} m AMSL, and "
                    f"the start {self.start} stands at {home:.2f} m: plan on the grid as "
                    "loaded (load_map), whose flight the problem sets from its start"
                )

    @classmethod
    def make(
        cls,
        grid: Grid,
        start: Any = None,
        goal: Any = None,
        *,
        start_lonlat: Any = None,
        goal_lonlat: Any = None,
    ) -> Problem:
        """Each end from a cell, a lon/lat pair, or (neither given) the paper's relative
        position snapped to a free cell, with a notice when it moved.

        Raises
        ------
        ParameterError
            Both forms given for one end, a lon/lat off the map or on a bare grid, or no
            free cell for a paper position.
        """
        ends = []
        notices = []
        for which, cell, ll in (("start", start, start_lonlat), ("goal", goal, goal_lonlat)):
            if cell is not None and ll is not None:
                raise ParameterError(f"give the {which} as a cell or as lon/lat, not both")
            if cell is not None:
                ends.append(_cell(cell, which))
            elif ll is not None:
                ends.append(lonlat_cell(grid, ll, which))
            else:
                c, notice = paper_cell(_ground_free(grid), which)
                ends.append(c)
                if notice:
                    notices.append(notice)
            fixed = grid.envelope is not None and grid.options.agl is None
            if which == "start" and fixed and grid.flight is None:
                if grid.in_bounds(*ends[0]):
                    # the flight's own obstacles, so that the goal snaps to a cell it can reach
                    from ..world.envelope import fly_at

                    grid = fly_at(grid, ends[0], grid.options.altitude)
        return cls(grid, ends[0], ends[1], tuple(notices))

    @classmethod
    def from_lonlat(cls, grid: Grid, start_lonlat: Any, goal_lonlat: Any) -> Problem:
        """Start and goal as ``(lon, lat)`` degrees on a georeferenced grid."""
        return cls.make(grid, start_lonlat=start_lonlat, goal_lonlat=goal_lonlat)

    @classmethod
    def paper(cls, grid: Grid) -> Problem:
        """The paper's start and goal at the same relative positions of ``grid``."""
        return cls.make(grid)

    def check(self) -> tuple[PlanStatus | None, str]:
        """``(None, "")`` when both ends are free cells of the grid, else the failing status
        and one line saying why (with the nearest free cell)."""
        _, _, bad, msg = check_endpoints(self.grid, self.start, self.goal)
        return bad, msg

    @cached_property
    def prepared(self) -> Prepared:
        """The grid laid out for the search kernels (padded, flat, with the cost layer when
        the grid has one; built once)."""
        from ..search.astar import prepare

        return prepare(self.grid.occupied, self.grid.cost)

    @cached_property
    def landmarks(self) -> np.ndarray | None:
        """Whole-grid cost fields from the start and from the goal (float64, padded layout,
        inf where unreachable), or None on grids above :data:`LANDMARK_MAX_CELLS`.

        ADE's region searches use them as landmarks (ALT): the cost between two cells is at
        least the difference of their costs from either end, a bound far tighter than the
        octile distance along the start-goal corridor. Built on first use, in two threads.
        """
        from ..search.core import distance_fields

        if self.grid.width * self.grid.height > LANDMARK_MAX_CELLS:
            return None  # 16 bytes a cell: a 400 M-cell grid would need 6.4 GB more
        return distance_fields(self.prepared, [self.start, self.goal])

    @cached_property
    def layered(self) -> LayeredGrid:
        """The layered graph of a flight at varying altitudes (``grid.options.agl``): each
        cell's valid levels from the grid's envelope (built once)."""
        from ..search.layered import LayeredGrid

        env, opts = self.grid.envelope, self.grid.options
        if env is None or opts.agl is None:
            raise ParameterError("a layered graph needs a grid over a terrain with an agl band")
        floor, ceil = env.levels(opts.agl, opts.level_step_m)
        sx, sy = self.grid.georef.cell_size_m
        return LayeredGrid(floor, ceil, cell_m=(sx, sy), level_step_m=opts.level_step_m)

    @cached_property
    def labels(self) -> np.ndarray:
        """Connected-component label of every free cell (0 on occupied cells)."""
        return components(self.grid.occupied)

    @property
    def connected(self) -> bool:
        """Start and goal are free and in one component (a collision-free path exists)."""
        if self.check()[0] is not None:
            return False
        (sx, sy), (gx, gy) = self.start, self.goal
        return bool(self.labels[sy, sx] == self.labels[gy, gx])
