"""Cell paths -> waypoints.

A mission's waypoints are the path's turn points: the start, every cell where the step
direction changes, and the goal. :func:`smooth_path` first replaces runs of the path by
straight shortcuts, which removes most of a grid path's stair steps. A shortcut is taken only
when every cell its segment touches is free: its supercover, the cells a straight line
between two cell centres passes through, plus all four cells around a grid corner that it
passes exactly through. The flown leg then lies inside free cells, so it keeps the grid's
metric margin along its whole length (see :mod:`uavpath.world.raster`). The 8-connected
raster line of the segment would not do: a thin line can graze a cell that it skips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import MapError, ParameterError
from ..search.lines import path_cost, shortcuts, supercover
from .read import ALTITUDE_AMSL, ALTITUDE_REFERENCE, FlightPath

__all__ = [
    "Mission",
    "make_mission",
    "smooth_path",
    "supercover",
    "turn_points",
    "DEFAULT_ALTITUDE_M",
    "ALTITUDE_REFERENCE",
    "ALTITUDE_AMSL",
    "ENDS",
    "FRAMES",
]

#: Mission altitude above home when none is given, metres.
DEFAULT_ALTITUDE_M = 50.0
#: Highest mission altitude accepted, metres (as for a grid's flight altitude).
MAX_ALTITUDE_M = 10_000.0


def turn_points(path: np.ndarray) -> np.ndarray:
    """Indices of the start, of every cell where the step direction changes, and of the goal."""
    p = np.asarray(path)
    if len(p) <= 2:
        return np.arange(len(p))
    d = np.diff(p, axis=0)
    change = np.any(d[1:] != d[:-1], axis=1)
    return np.concatenate([[0], np.nonzero(change)[0] + 1, [len(p) - 1]])


def smooth_path(
    occupied: np.ndarray, path: np.ndarray, cost: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Shorten a cell path with line-of-sight shortcuts whose supercover is free.

    Greedy: from each kept vertex, jump to the farthest later path cell it can see
    (:func:`uavpath.search.lines.shortcuts`); with a ``cost`` layer only to one whose leg
    costs no more along the layer than the steps it replaces. The path's own steps are
    always such legs (8-connected without corner cutting), so the result exists and never
    costs more than the path (nor is longer, without a layer).

    Returns
    -------
    vertices : int64 (K, 2)
        The kept path cells, start and goal included: the smoothed polyline.
    cells : int64 (N', 2)
        Every cell the smoothed polyline touches (the supercover of each leg, joints once);
        all of them are free.
    """
    p = np.ascontiguousarray(path, dtype=np.int64)
    if len(p) <= 2:
        return p.copy(), p.copy()
    blocked = np.ascontiguousarray(occupied, dtype=np.bool_)
    keep = shortcuts(blocked, p, cost)
    verts = p[keep]
    legs = [supercover(verts[i], verts[i + 1]) for i in range(len(verts) - 1)]
    cells = np.concatenate([legs[0]] + [leg[1:] for leg in legs[1:]])
    return verts, cells


#: What a mission does at the goal: land there, return to launch, or nothing (hover).
ENDS = ("land", "rtl", "none")
#: How a mission's files give its altitudes: ``amsl``, above mean sea level (MAVLink frame 0,
#: the terrain's datum; the default over a terrain), or ``home``, above the home point
#: (frame 3; the only choice without a terrain, where home's altitude is unknown).
FRAMES = ("amsl", "home")


@dataclass(frozen=True)
class Mission:
    """One flight: takeoff at the start, the waypoints at one altitude, then the end action.

    Attributes
    ----------
    lon, lat : float arrays (K,)
        Waypoints, degrees, WGS 84; element 0 is the start (home and takeoff point), the last
        is the goal.
    alt_m : float
        Cruise altitude, metres above the takeoff point (home).
    cells : int64 (K, 2)
        The grid cells (x, y) of the waypoints.
    name : str
    length_m : float
        Ground length of the waypoint polyline, metres.
    properties : dict
        Extra fields written into the files (algorithm, cost, clearance, ...).
    end : {"land", "rtl", "none"}
        At the goal: land there (MAV_CMD_NAV_LAND), return to launch (the straight leg home
        at cruise altitude, then a landing at home), or nothing.
    speed_m_s : float or None
        Cruise speed, m/s (a DO_CHANGE_SPEED item and the ``.plan`` cruise speed).
    fence : tuple of (lon, lat)
        The grid's outline (its four corners), written as the ``.plan`` inclusion fence:
        every waypoint lies inside it.
    no_fly : tuple of shapely Polygon
        No-fly zones (lon/lat), written as ``.plan`` exclusion fences.
    home_amsl_m : float or None
        Over a terrain: the ground at home, metres above mean sea level (:attr:`datum`),
        written as the home altitude of every file. None: flat ground, home's altitude
        unknown.
    home_assumed_m : float or None
        Without a terrain, over a map with spot heights: the home elevation, metres AMSL,
        that the plan's own check took, sea level (or the map's lowest spot height when that
        is below it), where the flight is lowest: no map tells home's elevation. Written as
        the files' home altitude, so that ``check`` takes the same one. None: no spot
        heights, or over a terrain (:attr:`home_amsl_m`).
    land_m : float
        The ground at the goal, metres above home (0 on flat ground): where a landing ends.
    frame : {"home", "amsl"}
        How the files give altitudes (:data:`FRAMES`); ``amsl`` needs :attr:`home_amsl_m`.
    datum : str or None
        What AMSL altitudes are above (the terrain's vertical datum, e.g. "EGM96 geoid
        (SRTM)").
    wp_alt_m : float array (K,) or None
        A flight at varying altitudes (``agl``): each waypoint's altitude above home, metres
        (the first is the takeoff's); None: every waypoint at :attr:`alt_m`.
    """

    lon: np.ndarray
    lat: np.ndarray
    alt_m: float
    cells: np.ndarray
    name: str
    length_m: float
    properties: dict
    end: str = "land"
    speed_m_s: float | None = None
    fence: tuple = ()
    no_fly: tuple = ()
    home_amsl_m: float | None = None
    home_assumed_m: float | None = None
    land_m: float = 0.0
    frame: str = "home"
    datum: str | None = None
    wp_alt_m: np.ndarray | None = None

    def altitudes(self) -> np.ndarray:
        """Each waypoint's altitude above home, metres (K,)."""
        if self.wp_alt_m is None:
            return np.full(len(self.lon), float(self.alt_m))
        return np.asarray(self.wp_alt_m, float)

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ParameterError(f"frame {self.frame!r}: use one of {', '.join(FRAMES)}")
        if self.frame == "amsl" and self.home_amsl_m is None:
            raise ParameterError(
                "frame amsl needs home's altitude above sea level: plan over a terrain"
            )

    @property
    def offset_m(self) -> float:
        """What turns an altitude above home into the files' (home's AMSL altitude, or 0)."""
        return float(self.home_amsl_m) if self.frame == "amsl" and self.home_amsl_m else 0.0

    @property
    def home_alt_m(self) -> float | None:
        """Home's altitude AMSL as the files state it: the ground at home over a terrain,
        the assumed one over spot heights (:attr:`home_assumed_m`), else None (unknown)."""
        for v in (self.home_amsl_m, self.home_assumed_m):
            if v is not None:
                return float(v)
        return None

    def flight(self):
        """The positions flown, in order, as a :class:`~uavpath.mission.read.FlightPath`.

        Home on the ground at the start, the vertical climb to the cruise altitude, every
        waypoint after the start, then the end: the descent to the ground at the goal
        (``land``), the straight leg home and the descent there (``rtl``), or nothing
        (``none``). Altitudes are above home, as a reader gives them from the files.
        """

        lon0, lat0 = float(self.lon[0]), float(self.lat[0])
        alts = self.altitudes()
        pts = [(lon0, lat0, 0.0, "home"), (lon0, lat0, float(alts[0]), "takeoff")]
        # Labels carry the item numbers of the written .waypoints/.plan (home 0, takeoff 1,
        # the speed item 2 when there is one), as the readers label them.
        first = 1 if self.speed_m_s is None else 2
        for i in range(1, len(self.lon)):
            pts.append((float(self.lon[i]), float(self.lat[i]), float(alts[i]), f"wp {first + i}"))
        if self.end == "land":
            pts.append((float(self.lon[-1]), float(self.lat[-1]), float(self.land_m), "land"))
        elif self.end == "rtl":
            pts.append((lon0, lat0, float(alts[-1]), "rtl"))
            pts.append((lon0, lat0, 0.0, "land"))
        lo, la, al, labels = zip(*pts, strict=True)
        return FlightPath(
            lon=np.array(lo),
            lat=np.array(la),
            alt=np.array(al),
            home=(lon0, lat0),
            source=self.name,
            format="mission",
            labels=tuple(labels),
            altitude_frames=(self.frame,),
            home_alt=math.nan if self.home_alt_m is None else self.home_alt_m,
        )

    def with_properties(self, **extra) -> Mission:
        from dataclasses import replace

        return replace(self, properties={**self.properties, **extra})


def _assumed_home(grid) -> float | None:
    """Without a terrain, where the map has spot heights (and the ground is not assumed
    flat): the home elevation the mission's check takes, metres AMSL, sea level or the
    lowest spot when below it (:func:`~uavpath.mission.check._spot_base` for a file that
    states none); else None."""
    if grid.terrain is not None or grid.options.assume_flat or not grid.spots:
        return None
    return min(0.0, float(min(p.ele_m for p in grid.spots)))


def _outline(grid) -> tuple:
    """The grid's four outer corners in lon/lat (cell corners sit at centre - 0.5)."""
    w, h = grid.width - 0.5, grid.height - 0.5
    lon, lat = grid.georef.cell_to_lonlat(
        np.array([-0.5, w, w, -0.5]), np.array([-0.5, -0.5, h, h])
    )
    return tuple((float(a), float(b)) for a, b in zip(lon, lat, strict=True))


#: Largest cruise speed accepted, m/s (360 km/h: beyond any multirotor or small fixed wing).
MAX_SPEED_M_S = 100.0


def make_mission(
    grid,
    path,
    *,
    altitude_m: float | None = None,
    smooth: bool = False,
    name: str = "uavpath",
    properties: dict | None = None,
    end: str = "land",
    speed_m_s: float | None = None,
    frame: str | None = None,
    altitudes_m=None,
) -> Mission:
    """Turn a cell path into a :class:`Mission` (turn points, optionally smoothed first).

    The grid's outline becomes the inclusion fence and its no-fly zones the exclusion
    fences. Over a terrain (``grid.envelope``) the mission flies the grid's fixed-altitude
    flight (:func:`~uavpath.world.envelope.fly_at` from the path's first cell, unless the
    grid has it already): home is the ground at the start, the cruise ``altitude_m`` above
    it, the landing at the ground of the goal, and shortcuts (``smooth``) stay in the cells
    that flight may be over. ``frame`` (:data:`FRAMES`) defaults to ``amsl`` over a terrain,
    ``home`` without.

    A path over altitude levels (``grid.options.agl``) comes with ``altitudes_m``, metres
    AMSL per path cell (:attr:`~uavpath.result.PlanResult.altitudes_m`): its waypoints are
    where it turns or changes altitude, each at its own altitude (level legs and vertical
    ones, as the search moved), home the ground at the start.
    """
    if grid.georef.kind == "none":
        raise MapError("this grid has no georeference (Moving AI or bare grid): no mission")
    if end not in ENDS:
        raise ParameterError(f"end {end!r}: use one of {', '.join(ENDS)}")
    alt = float(DEFAULT_ALTITUDE_M if altitude_m is None else altitude_m)
    if not (math.isfinite(alt) and 0 < alt <= MAX_ALTITUDE_M):
        raise ParameterError(
            f"mission altitude must be a number of metres in (0, {MAX_ALTITUDE_M:,.0f}], "
            f"got {alt!r}"
        )
    if speed_m_s is not None and not (math.isfinite(speed_m_s) and 0 < speed_m_s <= MAX_SPEED_M_S):
        raise ParameterError(f"speed must be in (0, {MAX_SPEED_M_S:g}] m/s, got {speed_m_s!r}")
    path = np.asarray(path, dtype=np.int64)
    home_amsl = land = None
    levels = None
    if grid.options.agl is not None and grid.envelope is not None:
        levels = np.asarray([] if altitudes_m is None else altitudes_m, float).reshape(-1)
        if len(levels) != len(path):
            raise ParameterError(
                "a path over altitude levels (agl) needs its altitudes, one per path cell"
            )
        if smooth:
            raise ParameterError(
                "smooth does not apply to a flight at varying altitudes (agl): its shortcuts "
                "are checked at one altitude",
                param="smooth",
            )
        from ..world.envelope import home_amsl as ground_at_cell

        home_amsl = ground_at_cell(grid, (int(path[0, 0]), int(path[0, 1])))
    elif altitudes_m is not None and len(altitudes_m):
        raise ParameterError("altitudes_m is for a path over altitude levels (agl) only")
    elif grid.envelope is not None and len(path):
        from ..world.envelope import fly_at

        if grid.flight is None:
            grid = fly_at(grid, (int(path[0, 0]), int(path[0, 1])), alt)
        home_amsl, cruise = grid.flight
        if abs(cruise - home_amsl - alt) > 1e-6:
            raise ParameterError(
                f"mission altitude {alt:g} m is not the grid's flight "
                f"({cruise - home_amsl:g} m above home): its obstacles were laid for that one"
            )
    frame = ("amsl" if home_amsl is not None else "home") if frame is None else frame
    if frame not in FRAMES:
        raise ParameterError(f"frame {frame!r}: use one of {', '.join(FRAMES)}")
    if frame == "amsl" and home_amsl is None:
        raise ParameterError("frame amsl needs a terrain: without one home's altitude is unknown")
    wp_alt = None
    if levels is not None:
        keep = turn_points(np.column_stack([path, np.round(levels * 1e6).astype(np.int64)]))
        verts = path[keep]
        assert home_amsl is not None
        wp_alt = levels[keep] - home_amsl
        alt = float(wp_alt[0])
    elif smooth:
        verts, _ = smooth_path(grid.occupied, path, grid.cost)
    else:
        verts = path[turn_points(path)]
    lon, lat = grid.georef.cell_to_lonlat(verts[:, 0], verts[:, 1])
    props = dict(properties or {})
    props.setdefault("grid_path_cost_cells", path_cost(path))
    props.setdefault("grid_path_length_m", grid.georef.polyline_length_m(path))
    obstacles = grid.obstacles
    no_fly = ()
    if obstacles is not None:
        no_fly = tuple(
            g for g, k in zip(obstacles.geoms, obstacles.kinds, strict=True) if k == "no_fly"
        )
    lon = np.atleast_1d(np.asarray(lon, float))
    lat = np.atleast_1d(np.asarray(lat, float))
    if home_amsl is not None:
        assert grid.terrain is not None
        land = float(grid.terrain.stand_at(float(lon[-1]), float(lat[-1]))) - home_amsl
    return Mission(
        lon=lon,
        lat=lat,
        alt_m=alt,
        cells=verts,
        name=name,
        length_m=grid.georef.polyline_length_m(verts),
        properties=props,
        end=end,
        speed_m_s=speed_m_s,
        fence=_outline(grid),
        no_fly=no_fly,
        home_amsl_m=home_amsl,
        home_assumed_m=_assumed_home(grid) if home_amsl is None else None,
        land_m=0.0 if land is None else land,
        frame=frame,
        datum=None if grid.terrain is None else grid.terrain.datum,
        wp_alt_m=wp_alt,
    )
