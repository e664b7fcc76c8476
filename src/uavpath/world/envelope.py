"""The flight envelope over terrain: how low and how high a vehicle may fly over each cell.

With a terrain (:mod:`uavpath.world.terrain`) the obstacles are no longer cells but heights.
For every grid cell :class:`Envelope` holds, in metres above mean sea level (the terrain's
datum):

``ground_max``
    the highest ground anywhere in the cell's square (exact for the DEM's bilinear surface);
``ground_min``
    the lowest ground anywhere in it (the ceiling is measured from there);
``roof_max``
    the highest building top within the horizontal margin of the cell's square: a
    building's top is the highest ground under its footprint plus its height (as
    :mod:`uavpath.world.osm` reads it; the default height for buildings without one),
    ``inf`` for a building of unknown height (as tall as the sky) and for a no-fly zone
    (it holds at every height), ``-inf`` where nothing is that close;
``unknown``
    the cells whose square reaches ground the DEM does not know (its voids, unless their
    filled heights are trusted: :attr:`~uavpath.world.terrain.Terrain.unknown`): closed at
    every height, as nothing bounds the ground there.

A vehicle at altitude ``A`` anywhere over the cell keeps the vertical clearance ``c`` above
the ground and above every roof within the horizontal margin, and stays under the ceiling
above the ground, exactly when::

    A > ground_max + c,   A > roof_max + c,   A <= ground_min + ceiling

(:meth:`Envelope.blocked_at`: "a cell whose ground or building top plus the clearance reaches
the flight's height is an obstacle"). Since the values are maxima and minima over the closed
square, a level leg between two cells free at ``A`` (and a diagonal one whose two side cells
are free too) keeps all three along its length.

The layered search (``--agl MIN:MAX``) flies on absolute levels ``k * step`` metres AMSL;
:meth:`Envelope.levels` gives each cell's interval of levels that are also between ``MIN``
and ``MAX`` above every point of its ground.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely

from ..errors import ParameterError
from .georef import pad_deg
from .obstacles import BUILDING, Obstacles
from .raster import Raster, cover_and_highest, rasterize

if TYPE_CHECKING:
    from .georef import GeoRef
    from .grid import Grid
    from .terrain import Terrain

__all__ = [
    "Envelope",
    "flight_envelope",
    "envelope_and_cover",
    "negated",
    "building_tops",
    "near_box",
    "reach",
    "fly_at",
    "fly_band",
    "home_amsl",
    "standing_on_unknown_ground",
]


@dataclass(frozen=True, eq=False)
class Envelope:
    """Per-cell heights of the ground and roofs, and the vertical limits of the flight.

    Attributes
    ----------
    ground_max, ground_min, roof_max : ndarray of float64, shape (height, width), read-only
        Metres AMSL (see the module docstring). Indexed ``[y, x]`` as the grid's layers.
    clearance_m : float
        Vertical clearance above the ground and roofs, metres.
    ceiling_m : float
        Highest flight above the ground, metres.
    datum : str
        What the heights are above (the terrain's vertical datum).
    unknown : ndarray of bool, shape (height, width), read-only
        Cells over ground the DEM does not know, closed at every height (default: none).
    """

    ground_max: np.ndarray
    ground_min: np.ndarray
    roof_max: np.ndarray
    clearance_m: float
    ceiling_m: float
    datum: str
    # None (no cell) becomes an all-False array in __post_init__
    unknown: np.ndarray = None  # type: ignore[assignment]
    # levels() of each (agl, step) asked for: the band's occupancy (fly_band) and the
    # layered search take the same ones. Not a parameter: a replace() starts it afresh.
    _levels: dict[tuple[float, float, float], tuple[np.ndarray, np.ndarray]] = dataclasses.field(
        init=False, repr=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        shape = None
        for name in ("ground_max", "ground_min", "roof_max"):
            a = np.array(getattr(self, name), dtype=np.float64, order="C", copy=True)
            if a.ndim != 2 or (shape is not None and a.shape != shape):
                raise ParameterError(f"Envelope.{name} must be 2-D, of one shape with the rest")
            shape = a.shape
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.isnan(self.ground_max).any() or np.isnan(self.ground_min).any():
            raise ParameterError("Envelope: the ground must be known in every cell")
        unknown = np.zeros(shape, bool) if self.unknown is None else self.unknown
        unknown = np.array(unknown, dtype=bool, order="C", copy=True)
        if unknown.shape != shape:
            raise ParameterError("Envelope.unknown must be of the shape of the heights")
        unknown.setflags(write=False)
        object.__setattr__(self, "unknown", unknown)

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self.ground_max.shape
        return (int(h), int(w))

    def lowest(self, at: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Per cell the altitude a flight must be above (strictly), metres AMSL; at the
        cells ``at`` = (rows, columns) only, when given."""
        g, r = (self.ground_max, self.roof_max) if at is None else (
            self.ground_max[at], self.roof_max[at])  # fmt: skip
        out: np.ndarray = np.maximum(g, r) + self.clearance_m
        # ground the DEM does not know bounds no flight: closed at every height
        unknown = self.unknown if at is None else self.unknown[at]
        if unknown.any():
            out[unknown] = np.inf
        return out

    def closed_to_ground(self) -> np.ndarray:
        """The cells a takeoff or landing may not use (bool, ``[y, x]``): those within the
        margin of a building or zone, and those over unknown ground (a vehicle standing
        there has no known height, nor has what it climbs past)."""
        out: np.ndarray = (self.roof_max > -np.inf) | self.unknown
        return out

    def highest(self, at: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Per cell the highest altitude a flight may reach, metres AMSL; at the cells
        ``at`` = (rows, columns) only, when given."""
        ground = self.ground_min if at is None else self.ground_min[at]
        return ground + self.ceiling_m

    def blocked_at(self, altitude_m: float) -> np.ndarray:
        """The cells a flight at ``altitude_m`` AMSL may not be over (bool, ``[y, x]``)."""
        if not math.isfinite(altitude_m):
            raise ParameterError(f"altitude must be finite metres AMSL, got {altitude_m!r}")
        return (self.lowest() >= altitude_m) | (self.highest() < altitude_m)

    def levels(self, agl: tuple[float, float], step_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Each cell's interval of flight levels, for the layered search.

        Level ``k`` is the altitude ``k * step_m`` metres AMSL. A cell's levels are those
        above its lowest altitude (:meth:`lowest`) and at least ``agl[0]`` above its highest
        ground, and at most ``agl[1]`` above its lowest ground (``agl[1]`` is under the
        ceiling: the options see to it).

        Returns
        -------
        floor, ceil : int32 arrays (height, width)
            The lowest and highest level of each cell; ``floor > ceil`` where none is
            (a building of unknown height, ground too steep for the band).
        """
        lo_agl, hi_agl = agl
        if not (0 <= lo_agl < hi_agl and step_m > 0):
            raise ParameterError(f"levels: need 0 <= MIN < MAX and a step > 0, got {agl}, {step_m}")
        key = (float(lo_agl), float(hi_agl), float(step_m))
        if key not in self._levels:
            self._levels[key] = self._levels_of(lo_agl, hi_agl, step_m)
        floor, ceil = self._levels[key]
        return floor.copy(), ceil.copy()  # the caller's own

    def _levels_of(
        self, lo_agl: float, hi_agl: float, step_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        # Strictly above roofs + clearance and ground + clearance; at least MIN above ground.
        # In place, each step the arithmetic of its expression (floor(strict / step) + 1,
        # ...) on arrays of its own: 0.09 s CPU on Monaco's 3.2 M cells where fresh
        # temporaries took 0.13 to 0.37 s.
        with np.errstate(invalid="ignore", over="ignore"):
            k_strict = self.lowest()
            k_strict /= step_m
            np.floor(k_strict, out=k_strict)
            k_strict += 1  # the first level > strict
            k_min = self.ground_max + lo_agl
            k_min /= step_m
            np.ceil(k_min, out=k_min)
            k_max = self.ground_min + hi_agl
            np.minimum(k_max, self.highest(), out=k_max)  # the top
            k_max /= step_m
            np.floor(k_max, out=k_max)
        floor = np.maximum(k_strict, k_min, out=k_strict)
        bad = ~np.isfinite(floor)
        bad |= floor > k_max
        limit = np.iinfo(np.int32).max // 2
        floor[bad] = limit
        k_max[bad] = -limit
        return floor.astype(np.int32), k_max.astype(np.int32)


def negated(terrain: Terrain) -> Terrain:
    """The terrain upside down (every height negated): its maxima are the true minima,
    negated, so one exact maximum serves both (the lowest ground of a cell, the highest
    flight above the ground along a leg)."""
    # the ground as the DEM gives it, not raised to the spot heights (Terrain.with_spots):
    # a raised patch is a cautious top, and its lowest ground is the DEM's (a ceiling above
    # the raised ground would let a flight climb higher above the real one)
    dem = terrain.dem
    surfaces = tuple(
        dataclasses.replace(s, heights=_readonly(-s.heights), _transformers={})
        for s in dem.surfaces
    )
    return dataclasses.replace(dem, surfaces=surfaces)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def near_box(obstacles: Obstacles, box: Sequence[float], margin_m: float) -> np.ndarray:
    """Which obstacles come within ``margin_m`` metres of the lon/lat ``box`` (W, S, E, N):
    the only ones whose tops matter to a grid (or a flight) inside it (bool, one each)."""
    w, s, e, n = box
    pad_lon, pad_lat = pad_deg(box, margin_m + 1.0)  # a metre more: rounded up
    grown = shapely.box(w - pad_lon, s - pad_lat, e + pad_lon, n + pad_lat)
    if not len(obstacles):
        return np.zeros(0, dtype=bool)
    return np.asarray(shapely.intersects(obstacles.geoms, grown), dtype=bool)


def reach(
    obstacles: Obstacles, box: Sequence[float], margin_m: float
) -> tuple[float, float, float, float]:
    """``box`` grown to hold every footprint that comes within ``margin_m`` of it: the box a
    terrain must cover for the tops of those footprints (their ground is under all of
    them, also beyond the box)."""
    near = near_box(obstacles, box, margin_m)
    if not near.any():
        return (float(box[0]), float(box[1]), float(box[2]), float(box[3]))
    w, s, e, n = shapely.total_bounds(obstacles.geoms[near])
    return (
        float(min(box[0], w)),
        float(min(box[1], s)),
        float(max(box[2], e)),
        float(max(box[3], n)),
    )


def building_tops(
    terrain: Terrain,
    obstacles: Obstacles,
    default_height_m: float | None,
    near: np.ndarray | None = None,
) -> np.ndarray:
    """Each obstacle's top, metres AMSL: the highest ground under the footprint plus its
    height (the default height where it has none; ``inf`` without either). A no-fly zone's
    top is ``inf``: it holds at every height. With ``near`` (a bool mask), only those
    obstacles are measured, the others are ``inf``: as tall as the sky, where the terrain
    need not reach."""
    is_building = _buildings(obstacles)
    if near is not None:
        is_building &= np.asarray(near, dtype=bool)
    heights = np.asarray(obstacles.heights, dtype=np.float64)
    if default_height_m is not None:
        heights = np.where(np.isnan(heights), default_height_m, heights)
    tops = np.full(len(obstacles), np.inf)
    idx = np.flatnonzero(is_building)
    if len(idx):
        ground = terrain.max_over(obstacles.geoms[idx])
        tops[idx] = np.where(np.isnan(heights[idx]), np.inf, ground + heights[idx])
        # standing on ground the DEM does not know: its top is unknown too
        tops[idx[_on_unknown(terrain, obstacles.geoms[idx])]] = np.inf
    return tops


def _buildings(obstacles: Obstacles) -> np.ndarray:
    """Which obstacles are buildings (bool), not no-fly zones or fences."""
    return np.array([k == BUILDING for k in obstacles.kinds], dtype=bool)


def _on_unknown(terrain: Terrain, geoms: np.ndarray) -> np.ndarray:
    """Which footprints (lon/lat) meet the terrain's unknown ground (bool)."""
    if terrain.unknown.is_empty or not len(geoms):
        return np.zeros(len(geoms), dtype=bool)
    out: np.ndarray = shapely.intersects(geoms, terrain.unknown)
    return out


def standing_on_unknown_ground(terrain: Terrain, obstacles: Obstacles) -> str | None:
    """One line naming the buildings that stand on ground the DEM does not know (their tops
    are as tall as the sky: :func:`building_tops`), None when none does."""
    idx = np.flatnonzero(_buildings(obstacles))
    on = idx[_on_unknown(terrain, obstacles.geoms[idx])]
    if not len(on):
        return None
    names = ", ".join(str(obstacles.ids[i]) for i in on[:3]) + (" ..." if len(on) > 3 else "")
    many = len(on) > 1
    return (
        f"{len(on)} building{'s' * many} ({names}) stand{'' if many else 's'} on ground the "
        "DEM does not know (its voids): as tall as the sky, whatever "
        f"{'their' if many else 'its'} height; --terrain-voids fill trusts the ground filled "
        "there"
    )


def flight_envelope(
    terrain: Terrain,
    obstacles: Obstacles,
    georef: GeoRef,
    shape: tuple[int, int],
    *,
    margin_m: float,
    clearance_m: float,
    ceiling_m: float,
    default_height_m: float | None,
) -> Envelope:
    """The :class:`Envelope` of a grid over ``terrain``.

    Parameters
    ----------
    terrain : Terrain
        Read over (at least) the grid's cells and the footprints within the margin of them
        (:func:`reach` of :func:`~uavpath.world.terrain.grid_lonlat_box`).
    obstacles : Obstacles
        The map's footprints (buildings) and no-fly zones (as tall as the sky).
    georef : GeoRef
        The grid's (``metric`` or ``degree``).
    shape : (int, int)
        ``(height, width)``, cells.
    margin_m : float
        Horizontal margin from footprint edges, metres: a roof within it of a cell's square
        counts for the cell.
    clearance_m, ceiling_m : float
        Vertical clearance above ground and roofs, and the ceiling above the ground, metres.
    default_height_m : float or None
        Height of buildings without one; None: they are as tall as the sky.
    """
    return envelope_and_cover(
        terrain, obstacles, georef, shape, margin_m=margin_m, clearance_m=clearance_m,
        ceiling_m=ceiling_m, default_height_m=default_height_m,
    )[0]  # fmt: skip


def envelope_and_cover(
    terrain: Terrain,
    obstacles: Obstacles,
    georef: GeoRef,
    shape: tuple[int, int],
    *,
    margin_m: float,
    clearance_m: float,
    ceiling_m: float,
    default_height_m: float | None,
) -> tuple[Envelope, Raster]:
    """:func:`flight_envelope` (see there for the parameters) and the cover of every
    obstacle on the grid, ``rasterize(obstacles.geoms, georef, width, height,
    rule="conservative")`` bit for bit, from one pass over the (cell, footprint) pairs
    (:func:`~uavpath.world.raster.cover_and_highest`): the roofs' pairs hold the cover's.
    """
    from concurrent.futures import ThreadPoolExecutor

    from .terrain import grid_lonlat_box

    height, width = shape
    # The ground pass (a numba kernel) runs in a second thread, on a copy of the terrain
    # with transformers of its own (pyproj's must not be shared between threads), while the
    # roofs' tops and the footprints' pass (shapely and numba, both releasing the GIL, the
    # latter itself in two threads) run here; the results are the same arrays.
    with ThreadPoolExecutor(1) as pool:
        ground = pool.submit(terrain.for_thread().cell_range, georef, shape)
        near = near_box(obstacles, grid_lonlat_box(georef, shape), margin_m)
        tops = building_tops(terrain, obstacles, default_height_m, near)
        # the obstacles not near count for the cover only (none of them is within the margin)
        values = np.where(near, tops, -np.inf)
        cover, roof = cover_and_highest(
            obstacles.geoms, values, georef, width, height, margin_m=margin_m,
            threads=2 if (os.cpu_count() or 1) > 1 else 1,
        )  # fmt: skip
        ground_min, ground_max = ground.result()
    unknown: Any = None
    if not terrain.unknown.is_empty:
        # its parts, not the whole: one MultiPolygon's bounds span the grid, and every
        # cell would be tested against it (13.5 s on Monaco against 0.02 s)
        w_m, h_m = georef.cell_size_m
        longest = math.hypot(width * w_m, height * h_m)  # the grid's diagonal
        unknown = rasterize(terrain.unknown_cells_area(longest), georef, width, height).cover
    env = Envelope(ground_max, ground_min, roof, float(clearance_m), float(ceiling_m),
                   terrain.datum, unknown)  # fmt: skip
    return env, cover


#: Altitude of a fixed-altitude flight above home when none is given, metres (the missions'
#: default, :data:`uavpath.mission.waypoints.DEFAULT_ALTITUDE_M`).
DEFAULT_ALTITUDE_M = 50.0


def home_amsl(grid: Grid, cell: tuple[int, int]) -> float:
    """Home of a flight from ``cell``: the terrain's ground at the cell's centre, metres AMSL
    (where the vehicle stands when it arms)."""
    if grid.terrain is None:
        raise ParameterError("home's altitude needs a grid over a terrain")
    georef: Any = grid.georef  # its conversions are not typed
    lon, lat = georef.cell_to_lonlat(int(cell[0]), int(cell[1]))
    return float(grid.terrain.stand_at(float(lon), float(lat)))


def fly_at(grid: Grid, start: tuple[int, int], altitude_m: float | None) -> Grid:
    """The grid a flight at one altitude above home sees over the terrain.

    Home is the ground at the centre of the ``start`` cell (the terrain's surface there),
    and the flight is at ``home + altitude_m`` metres AMSL for its whole route: every cell
    whose ground or building top plus the clearance reaches that height, or whose lowest
    ground lies more than the ceiling below it, is an obstacle (:meth:`Envelope.blocked_at`),
    besides the no-fly zones and their margin, which hold at every height.

    Parameters
    ----------
    grid : Grid
        A grid with a terrain (:attr:`~uavpath.world.grid.Grid.envelope` set).
    start : (x, y)
        The start cell (x the column, y the row; row 0 the southern edge).
    altitude_m : float or None
        Metres above home; None: :data:`DEFAULT_ALTITUDE_M`.

    Returns
    -------
    grid : Grid
        ``grid`` with that occupancy, its :attr:`~uavpath.world.grid.Grid.flight` set to
        ``(home_amsl, altitude_amsl)``.
    """
    env = grid.envelope
    if env is None or grid.terrain is None:
        raise ParameterError("fly_at needs a grid over a terrain (load_map(..., terrain=...))")
    alt = DEFAULT_ALTITUDE_M if altitude_m is None else float(altitude_m)
    home = home_amsl(grid, start)
    cruise = home + alt
    return grid.replace(occupied=env.blocked_at(cruise), flight=(home, cruise))


def fly_band(grid: Grid) -> Grid:
    """The grid a flight at varying altitudes (``grid.options.agl``) sees over the terrain:
    occupied where a cell has no valid level (:meth:`Envelope.levels`), so that the 2D
    questions (is an end free, are the ends connected) have their 3D answers.

    Parameters
    ----------
    grid : Grid
        A grid with a terrain and ``options.agl`` set.

    Returns
    -------
    grid : Grid
        ``grid`` with that occupancy.
    """
    env, opts = grid.envelope, grid.options
    if env is None or opts.agl is None:
        raise ParameterError("fly_band needs a grid over a terrain with an agl band")
    floor, ceil = env.levels(opts.agl, opts.level_step_m)
    return grid.replace(occupied=floor > ceil)
