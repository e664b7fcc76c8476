"""Terrain: the height of the ground from digital elevation models (DEMs).

The questions a planner and a three-dimensional check ask of the ground, answered exactly
for one well-defined surface: how high is the ground at a point (take-off, landing), what is
the highest ground anywhere in a grid cell or under a building's footprint (obstacles), and
how close does a straight flight leg come to the ground (the check).

The surface
-----------
A DEM is a lattice of height samples. The ground is the DEM's **bilinear interpolation**
between the sample points: in the patch between four neighbouring samples the height is the
bilinear blend of their values, and nothing else is assumed (no smoothing, no averaging).
The sample points are the centres of GDAL's pixels, for every driver: GDAL gives a
pixel-is-area transform even for point samples. SRTM ``.hgt`` tiles are point samples
(``AREA_OR_POINT=Point``), and GDAL's transform for them puts the pixel centres on the whole
multiples of the sample spacing (``N43E007.hgt``: pixel (0, 0) is centred on 7 E, 44 N
exactly, pixel (1200, 1200) on 8 E, 43 N); GeoTIFFs tagged PixelIsPoint are shifted by
half a pixel by GDAL when read, to the same effect.

Heights are metres above mean sea level (the geoid) as the DEM gives them, with its scale
and offset applied: SRTM's are above the EGM96 geoid, as are most global DEMs' (Copernicus'
are above EGM2008; the two differ by well under a metre). :attr:`Terrain.datum` says what
the files state. A DEM whose heights are not in metres, or are above the ellipsoid (a 3D
geographic CRS), is refused: its numbers are not heights above sea level.

Voids (nodata, SRTM's -32768, NaN, a masked pixel) are never read as heights. They are
filled from their highest valid neighbours: each void with a valid 8-neighbour takes the
highest of them, and void areas fill inward one ring at a time, each ring from the values of
the ring before. That keeps the surface defined, but it is no bound on the real ground (a
summit in a void is higher than its rim): by default (``voids="unknown"``) the patches that
touch a void are where the ground is unknown (:attr:`Terrain.unknown`), which a planner
keeps out of and a check refuses to pass; ``voids="fill"`` trusts the filled heights, and
``voids="error"`` refuses the DEM.

Tiles
-----
Tiles on one lattice (the same CRS, sample spacing and alignment, as SRTM's or Copernicus'
tiles are) are mosaicked into one array: where they overlap (SRTM tiles share their edge row
and column) the highest valid value counts, and a sample void in one tile but valid in
another is not a void. Tiles on other lattices (another CRS, another spacing) are **not**
resampled, which would change the surface by an amount nothing bounds: each lattice stays a
surface of its own, in its own CRS, and where several cover a point the ground is the
highest of them. A point is covered where some lattice has all four samples of its patch.

Exact maxima
------------
A bilinear patch has no strict interior maximum (its Hessian's determinant is ``-e**2 <=
0``), so the highest point of the surface over a region is on the region's boundary or on a
grid line of the DEM inside it; along a grid line the surface is linear, so the maximum is
on the region's boundary or at a DEM sample inside it. Along a straight line inside one
patch the surface is a quadratic. The maximum over a polygon (a cell's square, a footprint)
is therefore exact: the polygon's edges are cut where they cross the DEM's grid lines, each
piece's quadratic is maximised (ends and vertex), and the samples inside the polygon are
added. Along a leg, ``altitude - surface`` is a quadratic per piece too, minimised exactly.

Edges that are straight in one CRS (a grid cell's in its UTM zone, a footprint's in lon/lat,
a leg's in a metric CRS) are curves in the DEM's CRS when the two differ. They are followed
by chords in the DEM's sample space, and the answer is made conservative by a bound added to
every maximum (taken from every clearance): a chord that strays at most ``d`` sample units
from its curve, over patches whose surface changes by at most ``g`` metres per sample unit
(the largest difference between neighbouring samples along each axis, summed, over each
patch crossed and its 8 neighbours), is at most ``g * d`` away in height. ``d`` is the
stray of a chord from a curve ``c`` with ``|c''| <= B``, ``B / 8`` per unit of length
squared; ``B`` comes from the second differences of points transformed exactly with pyproj
(every 16th cell corner of a grid, every 64 m along a leg or edge), with a tenth to spare,
and the points between are interpolated from those (cubic Lagrange) with the interpolation's
error measured against pyproj at random points and added twice over. Edges are cut into
chords until the stray is below :data:`CHORD_TOL_M` and the bound below :data:`BOUND_M`
(half a micrometre), so an answer is never below the true maximum (above the true
clearance) and at most a micrometre above it (below it). Where the CRSs are the same the
stray is zero and the bound is rounding (the positions of points with UTM coordinates of
millions of metres carry 1e-10 m of it).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np
import pyproj
import shapely
from numba import njit
from scipy import ndimage

from ..errors import MapError, ParameterError
from .costraster import first_line, grid_crs, grid_shape, pyproj_crs, raster_errors
from .georef import GeoRef, utm_crs_for
from .resources import check_memory

__all__ = [
    "BOUND_M",
    "CHORD_TOL_M",
    "VOIDS",
    "LegClearance",
    "Terrain",
    "TerrainSurface",
    "grid_lonlat_box",
    "read_terrain",
]

#: What ``read_terrain(voids=...)`` accepts: the ground at voids is unknown (filled from
#: the highest neighbours so that the surface is defined, and :attr:`Terrain.unknown` says
#: where that is), filled and trusted, or a DEM that has any where it is read refused.
VOIDS = ("unknown", "fill", "error")

#: How far the area over voids (:attr:`Terrain.unknown`) is grown, metres: its edges are
#: straight in the DEM's sample space, not in the CRS a leg or a footprint is straight in.
#: A grid closes the cells within twice this and the bow of its longest leg
#: (:meth:`Terrain.unknown_cells_area`), so that a plan's legs, straight in its UTM zone
#: between open cells, keep off the check's area both ways they may be flown.
_UNKNOWN_GROW_M = 0.5

#: The range of heights a DEM's valid samples may hold, metres: below the deepest ocean
#: trench (-10,994 m) or above Everest (8,849 m) a value is no ground, but a void the file
#: does not declare (:func:`read_terrain` refuses it).
LOWEST_GROUND_M = -11_500.0
HIGHEST_GROUND_M = 9_000.0

#: The smallest radius of curvature of WGS 84, metres: the bow of a lon/lat line off a
#: metric chord of length L is at most about ``L**2 tan(lat) / (8 R)``.
R_MIN_M = 6_335_439.0

#: Largest distance, metres on the ground, between a curved edge and the chords that stand
#: for it in the DEM's sample space (see the module notes): edges are cut at least this
#: finely (a tenth of a millimetre), and more finely where :data:`BOUND_M` asks for it.
CHORD_TOL_M = 1e-4
#: Largest bound, metres of height, added to a maximum (taken from a clearance) for the
#: chords' stray: an edge or leg is cut into more chords until ``slope * stray`` is below
#: it (or an edge has :data:`_MAX_CHORDS` chords), so a result is at most twice this above
#: the surface's true maximum (below its true clearance), and never under it (over it).
BOUND_M = 5e-7

#: Slack, in DEM sample units, for a point that rounding puts just outside the last patch.
_EPS = 1e-9
#: Slack, in grid cells, for a DEM sample that lies on a cell's edge: it counts in both cells.
_NODE_EPS = 1e-6
#: Cell corners transformed exactly with pyproj on every this-many'th corner; the corners
#: between are interpolated (cubic Lagrange), and the interpolation's error is measured.
_COARSE = 16
#: Largest number of chords per cell edge.
_MAX_CHORDS = 64
#: Peak bytes per DEM sample read (float64 values, masks, labels, fill and slope tables).
_BYTES_PER_SAMPLE = 64
#: Samples added on each side of a window when a void area reaches its edge.
_GROW = 64
#: Height units accepted, as GDAL names them (lower case; "" when the file says nothing).
_METRES = {"", "m", "metre", "metres", "meter", "meters"}
#: Uncovered area, square degrees, below which a gap is rounding (about 3 cm x 3 cm).
_GAP_DEG2 = 1e-13
#: Spacing of the points of a leg or polygon edge transformed exactly, metres; the points
#: between are interpolated (cubic Lagrange), and the interpolation's error is measured.
_SPACING_M = 64.0

_GEOD = pyproj.Geod(ellps="WGS84")


class LegClearance(NamedTuple):
    """The ground under straight flight legs (see :meth:`Terrain.min_clearance_along`).

    Attributes
    ----------
    clearance : ndarray of float64
        ``min over the leg of (altitude - ground)``, metres (negative: below the ground).
    t : ndarray of float64
        Where along the leg that minimum is, as a fraction in [0, 1] of the leg (0 at its
        start): the point ``(1 - t) A + t B`` in the leg's metric CRS, altitude likewise.
    ground_max : ndarray of float64
        The highest ground anywhere under the leg, metres AMSL.
    """

    clearance: np.ndarray
    t: np.ndarray
    ground_max: np.ndarray


@dataclass(frozen=True, eq=False)
class TerrainSurface:
    """One lattice of DEM samples: the window read, its CRS, and where its samples lie.

    Attributes
    ----------
    heights : ndarray of float64, shape (rows, cols), read-only
        Metres AMSL at each sample, voids filled; NaN where no tile covers the sample. Row 0
        is the first row of the window as the files lay it (the northern edge for north-up
        DEMs).
    crs : pyproj.CRS
        The horizontal CRS of the samples.
    transform : affine.Affine
        Sample space to the CRS: sample ``(col, row)`` of :attr:`heights` lies at
        ``(a col + b row + c, d col + e row + f)``; fractional coordinates are points
        between samples.
    sources : tuple of str
        The files whose samples are in the window.
    slope : ndarray of float64, shape (rows - 1, cols - 1), read-only
        For each patch (its top-left sample), the largest change of the surface per sample
        unit along the columns plus that along the rows, metres, the largest over the patch
        and its 8 neighbours: bounds how far the surface moves when a point moves by ``d``
        sample units (``slope * d``).
    metres_per_sample : float
        The longest ground distance between neighbouring samples in the window, metres (to
        decide how finely curves are followed; it is part of no bound).
    """

    heights: np.ndarray
    crs: pyproj.CRS
    transform: object
    sources: tuple[str, ...]
    slope: np.ndarray
    metres_per_sample: float
    _transformers: dict = field(default_factory=dict, repr=False, compare=False)
    #: Patches (``[row, col]`` of their top-left sample, shape ``(rows - 1, cols - 1)``)
    #: that touch a void whose filled height is not trusted; None when there is none.
    unknown_patches: np.ndarray | None = None

    @cached_property
    def inverse(self):
        """The CRS to sample space (the inverse of :attr:`transform`)."""
        return ~self.transform

    def to_samples(self, crs: str | pyproj.CRS):
        """A function ``(x, y) in crs -> (col, row)`` in this surface's sample space.

        Points that cannot be transformed come back as inf (never covered)."""
        key = crs if isinstance(crs, str) else crs.to_wkt()
        if key not in self._transformers:
            source = pyproj.CRS.from_user_input(crs)
            self._transformers[key] = (
                None
                if source == self.crs
                else pyproj.Transformer.from_crs(source, self.crs, always_xy=True)
            )
        tr = self._transformers[key]
        a, t = self.inverse, self.transform

        def to_samples(x, y):
            x = np.asarray(x, dtype=np.float64)
            y = np.asarray(y, dtype=np.float64)
            if tr is not None:
                with np.errstate(invalid="ignore"):
                    x, y = tr.transform(x, y, errcheck=False)
                x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
            # From the window's first sample, so that no digit is lost to its offset.
            dx, dy = x - t.c, y - t.f
            return a.a * dx + a.b * dy, a.d * dx + a.e * dy

        return to_samples

    def samples_to(self, crs: str | pyproj.CRS, col, row):
        """Sample-space points ``(col, row)`` in ``crs`` (x, y; lon, lat for EPSG:4326)."""
        t = self.transform
        col = np.asarray(col, dtype=np.float64)
        row = np.asarray(row, dtype=np.float64)
        x, y = t.a * col + t.b * row + t.c, t.d * col + t.e * row + t.f
        target = pyproj.CRS.from_user_input(crs)
        if target == self.crs:
            return x, y
        tr = pyproj.Transformer.from_crs(self.crs, target, always_xy=True)
        return tr.transform(x, y)

    @cached_property
    def domain(self) -> shapely.Geometry:
        """Where this surface is defined, a lon/lat (Multi)Polygon: the union of the patches
        whose four samples are known, edges followed every sample unit."""
        z = self.heights
        if z.shape[0] < 2 or z.shape[1] < 2:
            return shapely.Polygon()
        known = np.isfinite(z)
        return self._patches_lonlat(
            known[:-1, :-1] & known[:-1, 1:] & known[1:, :-1] & known[1:, 1:]
        )

    @cached_property
    def unknown(self) -> shapely.Geometry:
        """Where this surface's ground is unknown, a lon/lat (Multi)Polygon (empty when it
        is known everywhere): the patches of :attr:`unknown_patches`."""
        if self.unknown_patches is None or not self.unknown_patches.any():
            return shapely.Polygon()
        return self._patches_lonlat(self.unknown_patches)

    def _patches_lonlat(self, patches: np.ndarray) -> shapely.Geometry:
        """The union of the patches marked in ``patches`` (``[row, col]`` of their top-left
        sample), in lon/lat, edges followed every sample unit."""
        z = self.heights
        if patches.all():
            geom = shapely.box(0.0, 0.0, z.shape[1] - 1.0, z.shape[0] - 1.0)
        elif not patches.any():
            return shapely.Polygon()
        else:
            from affine import Affine
            from rasterio.features import shapes

            # Patch (row r, col c) spans [c, c + 1] x [r, r + 1] of sample space: with the
            # identity transform, rasterio's pixel (c, r) is that square.
            parts = [
                shapely.geometry.shape(g)
                for g, _ in shapes(
                    patches.astype(np.uint8),
                    mask=patches,
                    connectivity=4,
                    transform=Affine.identity(),
                )
            ]
            geom = shapely.union_all(parts)
        geom = shapely.segmentize(geom, 1.0)

        def to_lonlat(xy):
            lon, lat = self.samples_to("EPSG:4326", xy[:, 0], xy[:, 1])
            return np.column_stack([lon, lat])

        return shapely.make_valid(shapely.transform(geom, to_lonlat))


@dataclass(frozen=True, eq=False)
class Terrain:
    """The ground of a map: DEM surfaces read over a lon/lat box (see :func:`read_terrain`).

    Every height is metres above mean sea level (:attr:`datum`); every position is lon/lat
    degrees of WGS 84 unless said otherwise.

    Attributes
    ----------
    surfaces : tuple of TerrainSurface
        One per DEM lattice read (usually one: all tiles of one product share a lattice).
    bbox : (W, S, E, N)
        The lon/lat box the terrain was read for; it is wholly covered.
    voids_filled : int
        Void samples under the box (those whose patches reach it) that were filled from
        their highest valid neighbours: the heights the DEM did not have and the surface
        over the box uses.
    void_lonlat : ndarray of float64, shape (voids_filled, 2)
        Where they are (lon, lat of each sample).
    datum : str
        What the heights are above, as the files state it (e.g. "EGM96 geoid (SRTM)").
    sources : tuple of str
        The DEM files read.
    raised_by : tuple of (Spot, float)
        The map's spot heights that stand above the DEM's surface, each with how far, metres
        (:meth:`with_spots`): the surfaces are raised to them.
    standing : tuple of TerrainSurface or None
        The surfaces before :meth:`with_spots` raised them (None: not raised), the ground
        a vehicle stands on (:meth:`stand_at`).
    """

    surfaces: tuple[TerrainSurface, ...]
    bbox: tuple[float, float, float, float]
    voids_filled: int
    void_lonlat: np.ndarray
    datum: str
    sources: tuple[str, ...]
    raised_by: tuple = ()
    standing: tuple[TerrainSurface, ...] | None = None

    @cached_property
    def domain(self) -> shapely.Geometry:
        """Where the terrain is defined: the union of the surfaces' domains (lon/lat)."""
        return shapely.union_all([s.domain for s in self.surfaces])

    @cached_property
    def unknown(self) -> shapely.Geometry:
        """Where the ground is unknown: the patches that touch a void of the DEM whose
        filled height is not trusted (``read_terrain(voids="unknown")``), grown by at least
        :data:`_UNKNOWN_GROW_M` metres (:func:`_grown`), a lon/lat (Multi)Polygon, prepared for
        :func:`shapely.intersects`; empty when the ground is known everywhere.

        The surface is defined there (the voids are filled from their highest valid
        neighbours), but nothing bounds the real ground by it: a flight over this area, a
        home or landing in it, or a building standing on it cannot be verified."""
        return _grown(self._unknown_patches, _UNKNOWN_GROW_M)

    @cached_property
    def _unknown_patches(self) -> shapely.Geometry:
        """The surfaces' patches over voids, less where another surface knows the ground
        (its domain off its own voids): the ground there is at least that surface's
        (:meth:`ground_at` takes the highest), a DEM's own value."""
        parts = []
        for i, s in enumerate(self.surfaces):
            if s.unknown_patches is None or s.unknown.is_empty:
                continue
            part = s.unknown
            for j, other in enumerate(self.surfaces):
                if j != i:
                    part = shapely.difference(part, shapely.difference(other.domain, other.unknown))
            parts.append(part)
        return shapely.union_all(parts) if parts else shapely.Polygon()

    def unknown_cells_area(self, longest_m: float = 0.0) -> np.ndarray:
        """The patches of :attr:`unknown` grown by twice :data:`_UNKNOWN_GROW_M` plus the bow
        a lon/lat line may have off a metric chord ``longest_m`` metres long (a grid's
        diagonal: its longest leg), as an array of polygons (its parts): a grid closes every
        cell that meets one, so that its legs, however long, keep off :attr:`unknown` in
        the lon/lat line ArduPilot flies as well as on their metric chords."""
        area = self._unknown_patches
        if area.is_empty:
            return np.zeros(0, dtype=object)
        lat = min(89.0, max(abs(area.bounds[1]), abs(area.bounds[3])))
        # the lon/lat line's own bow, and a transverse Mercator chord's off the geodesic
        # (x / R, up to 0.07 for 440 km from the central meridian)
        bow = longest_m**2 * (math.tan(math.radians(lat)) + 0.07) / (8.0 * R_MIN_M)
        return shapely.get_parts(_grown(area, 2.0 * _UNKNOWN_GROW_M + bow))

    def for_thread(self) -> Terrain:
        """The same terrain (the same arrays, read-only) with pyproj transformers of its own,
        for use in a second thread while this one is used in the first: a
        ``pyproj.Transformer`` must not be used by two threads at once."""

        def own(surfaces):
            out = tuple(replace(s, _transformers={}) for s in surfaces)
            for new, old in zip(out, surfaces, strict=True):
                if "inverse" in old.__dict__:  # computed already: share it (an immutable Affine)
                    new.__dict__["inverse"] = old.__dict__["inverse"]
            return out

        standing = None if self.standing is None else own(self.standing)
        return replace(self, surfaces=own(self.surfaces), standing=standing)

    def with_spots(self, spots) -> Terrain:
        """This terrain raised to the map's spot heights that stand above it.

        A DEM smooths summits away: SRTM3 is 17 to 30 m under the named summits of Monaco's
        map (Mont Gros 671 m against its spot height of 688 m), and a flight between the two
        passed. Where a spot's elevation is above the surface at the spot, the four samples
        around it (the patch it lies in; on a line of samples, the patches on both sides)
        are raised to that elevation, so the surface is at
        least that high over the whole patch (a bilinear surface never exceeds its corners'
        range): cautious, as the summit's slopes are lower. The ground a vehicle stands on
        (:meth:`stand_at`) stays the DEM's.

        Parameters
        ----------
        spots : sequence of Spot
            :class:`~uavpath.world.osm.Spot` (lon/lat degrees, ``ele_m`` metres AMSL, taken
            in this terrain's datum); those off its surfaces are ignored.

        Returns
        -------
        Terrain
            With :attr:`raised_by` and :attr:`standing` set; this terrain when no spot
            stands above it.
        """
        if not len(spots):
            return self
        lon = np.array([p.lon for p in spots], float)
        lat = np.array([p.lat for p in spots], float)
        ele = np.array([p.ele_m for p in spots], float)
        lift: dict[int, float] = {}
        surfaces = []
        for surf in self.surfaces:
            z = np.array(surf.heights, dtype=np.float64)
            rows, cols = z.shape
            col, row = surf.to_samples("EPSG:4326")(lon, lat)
            with np.errstate(invalid="ignore"):
                on = (col >= 0) & (col <= cols - 1) & (row >= 0) & (row <= rows - 1)
            at, known = _bilinear(surf.heights, col[on], row[on])
            changed = False
            for k, h, ok in zip(np.flatnonzero(on), at, known, strict=True):
                if not ok or ele[k] <= h:
                    continue
                # every patch the spot lies in: on a line of samples (to a rounding that
                # depends on the window read) the patches on both sides, so that the grid's
                # window and a flight's raise the same samples
                c0 = max(0, min(int(math.floor(col[k] - _ON_LINE)), cols - 2))
                c1 = max(0, min(int(math.floor(col[k] + _ON_LINE)), cols - 2))
                r0 = max(0, min(int(math.floor(row[k] - _ON_LINE)), rows - 2))
                r1 = max(0, min(int(math.floor(row[k] + _ON_LINE)), rows - 2))
                patch = z[r0 : r1 + 2, c0 : c1 + 2]
                np.maximum(patch, ele[k], out=patch)
                lift[int(k)] = max(lift.get(int(k), 0.0), float(ele[k] - h))
                changed = True
            if not changed:
                surfaces.append(surf)
                continue
            z.setflags(write=False)
            slope = _slopes(z)
            slope.setflags(write=False)
            surfaces.append(replace(surf, heights=z, slope=slope, _transformers={}))
        if not lift:
            return self
        raised = tuple((spots[k], lift[k]) for k in sorted(lift, key=lambda k: -lift[k]))
        standing = self.surfaces if self.standing is None else self.standing
        return replace(
            self, surfaces=tuple(surfaces), raised_by=self.raised_by + raised, standing=standing
        )

    def stand_at(self, lon, lat) -> np.ndarray:
        """The ground a vehicle stands on at points (home, a landing): the DEM's surface,
        not raised to the spot heights (:meth:`with_spots`), so that a home in a raised
        patch is not taken higher than the DEM puts it (altitudes above home, and so the
        whole flight, would be taken higher too). As :meth:`ground_at` otherwise."""
        return self.dem.ground_at(lon, lat)

    @cached_property
    def dem(self) -> Terrain:
        """This terrain as the DEM gives it, before :meth:`with_spots` raised it (itself
        when not raised): where a vehicle stands, and the lowest ground."""
        if self.standing is None:
            return self
        return replace(self, surfaces=self.standing, standing=None, raised_by=())

    def ground_at(self, lon, lat) -> np.ndarray:
        """The ground at points: the surface's height there.

        Parameters
        ----------
        lon, lat : array_like of float
            Degrees, WGS 84; broadcast together.

        Returns
        -------
        ndarray of float64
            Metres AMSL, the broadcast shape (a NumPy float for scalars). Where several
            surfaces cover a point, the highest.

        Raises
        ------
        ParameterError
            A coordinate that is not finite or a latitude outside [-90, 90].
        MapError
            A point the terrain does not cover (the message names the first one).
        """
        lon, lat = _lonlat(lon, lat)
        best = np.full(lon.shape, -np.inf)
        covered = np.zeros(lon.shape, dtype=bool)
        for s in self.surfaces:
            col, row = s.to_samples("EPSG:4326")(lon, lat)
            value, ok = _bilinear(s.heights, col.ravel(), row.ravel())
            value, ok = value.reshape(lon.shape), ok.reshape(lon.shape)
            best = np.where(ok, np.maximum(best, value), best)
            covered |= ok
        if not covered.all():
            i = np.argwhere(~covered.reshape(-1))[0, 0]
            raise MapError(
                f"the terrain ({self._names()}) does not cover {int((~covered).sum())} of the "
                f"points, e.g. lon {lon.reshape(-1)[i]:.6f}, lat {lat.reshape(-1)[i]:.6f}"
            )
        return best[()]

    def cell_max(self, georef: GeoRef, shape) -> np.ndarray:
        """The highest ground anywhere in each grid cell's square.

        Parameters
        ----------
        georef : GeoRef
            The grid's georeference (``metric``: square cells of ``georef.cell`` metres in
            ``georef.crs``; ``degree``: cells of ``georef.cell`` degrees of lon/lat).
        shape : (int, int)
            ``(height, width)`` of the grid, cells.

        Returns
        -------
        ndarray of float64, shape (height, width)
            ``ground[y, x]`` for cell ``(x, y)`` in the grid convention (row 0 the southern
            edge on OSM grids; cell (x, y) spans native ``[origin + x cell, origin + (x + 1)
            cell)`` east and north): metres AMSL, the maximum of the surface over the whole
            closed square (exact, plus the chord bound of the module notes, never below the
            true maximum), never an average or the value at its centre.

        Raises
        ------
        ParameterError
            A grid without georeference, a bad shape.
        MapError
            Cells the terrain does not cover (the message names one and their lon/lat box).
        """
        return self._cells(georef, shape, False)[1]

    def cell_range(self, georef: GeoRef, shape) -> tuple[np.ndarray, np.ndarray]:
        """The lowest and the highest ground anywhere in each grid cell's square:
        ``(-negated(self).cell_max(...), self.cell_max(...))`` bit for bit, the lowest
        that of the ground before :meth:`with_spots` raised it (see
        :func:`~uavpath.world.envelope.negated` and :meth:`cell_max`, whose parameters and
        errors these are), in one pass over the cells' edges.

        Returns
        -------
        ground_min, ground_max : ndarray of float64, shape (height, width)
            Metres AMSL; ``ground_min`` never above the true minimum of the surface in
            the square (the chord bound below it).
        """
        if self.standing is not None:
            # the lowest ground is the DEM's, not raised to the spot heights (negated)
            low = self.dem._cells(georef, shape, True)[0]
            high = self._cells(georef, shape, False)[1]
        else:
            low, high = self._cells(georef, shape, True)
        assert low is not None
        return low, high

    def _cells(self, georef: GeoRef, shape, both: bool):
        """(the lowest ground with ``both``, else None; the highest ground) of each cell."""
        height, width = grid_shape(shape)
        native = grid_crs(georef, "terrain")
        # The answers, and each surface's answers and coverage until they are combined.
        per = 8 + 9 * len(self.surfaces)
        check_memory(
            height * width,
            f"the terrain of a grid of {width} x {height} cells",
            "use a larger cell or a smaller box",
            2 * per if both else per,
        )
        results = [_cells_on(s, georef, native, width, height, both) for s in self.surfaces]
        best, upside_down = results[0][0], results[0][1]
        whole = ~results[0][2]
        for value, flipped, partial in results[1:]:
            best = np.maximum(best, value)
            if both:
                upside_down = np.maximum(upside_down, flipped)
            whole |= ~partial
        if not whole.all():
            self._cells_covered(georef, native, ~whole)
        return (-upside_down if both else None), best

    def max_over(self, polygons) -> np.ndarray:
        """The highest ground under each footprint.

        Parameters
        ----------
        polygons : sequence of shapely Polygon or MultiPolygon
            Lon/lat degrees, WGS 84, edges straight in lon/lat (as
            :class:`~uavpath.world.obstacles.Obstacles` holds them); holes are not part of
            the footprint.

        Returns
        -------
        ndarray of float64, shape (N,)
            Metres AMSL: the maximum of the surface over each closed polygon (exact over
            its edges and the DEM samples inside, plus the chord bound of the module notes
            where the DEM is not in lon/lat). A building's top is this plus its height.

        Raises
        ------
        ParameterError
            Something that is not a non-empty polygon.
        MapError
            A polygon the terrain does not cover.
        """
        geoms = np.asarray(list(polygons), dtype=object).reshape(-1)
        ok = np.array([isinstance(g, shapely.Polygon | shapely.MultiPolygon) for g in geoms])
        if not ok.all():
            i = int(np.argwhere(~ok)[0, 0])
            raise ParameterError(f"max_over takes polygons; item {i} is {type(geoms[i]).__name__}")
        if len(geoms) == 0:
            return np.zeros(0)
        empty = shapely.is_empty(geoms)
        if empty.any():
            raise ParameterError(f"max_over: polygon {int(np.argwhere(empty)[0, 0])} is empty")
        parts, part_of = shapely.get_parts(geoms, return_index=True)
        rings, ring_of = shapely.get_rings(parts, return_index=True)
        xy, point_of = shapely.get_coordinates(rings, return_index=True)
        same = point_of[1:] == point_of[:-1]
        a, b = xy[:-1][same], xy[1:][same]
        edge_of = part_of[ring_of[point_of[:-1][same]]]
        tree = shapely.STRtree(geoms)
        best = np.full(len(geoms), -np.inf)
        whole = np.zeros(len(geoms), dtype=bool)
        # Edge lengths in metres, near enough to space the exact points.
        coslat = np.cos(np.radians(0.5 * (a[:, 1] + b[:, 1])))
        length = np.hypot((b[:, 0] - a[:, 0]) * 111_320.0 * coslat, (b[:, 1] - a[:, 1]) * 110_574.0)
        zero = np.zeros(len(a))
        for s in self.surfaces:
            lu, lv, spans, chords, stray, err = _follow(s, "EPSG:4326", a, b, length)
            edge_max, _, _, edge_unc = _segments_kernel(
                s.heights, s.slope, lu, lv, spans, chords, stray, err, zero, zero
            )
            fmax = np.full(len(geoms), -np.inf)
            np.maximum.at(fmax, edge_of, edge_max)
            unc = np.zeros(len(geoms), dtype=bool)
            np.logical_or.at(unc, edge_of, edge_unc)
            # The samples inside each footprint (or on its edge).
            col, row = s.to_samples("EPSG:4326")(a[:, 0], a[:, 1])
            window = _sample_box(s, col, row)
            if window is not None:
                cc, rr = window
                lon, lat = s.samples_to("EPSG:4326", cc, rr)
                pi, gi = tree.query(shapely.points(lon, lat), predicate="intersects")
                z = s.heights[rr[pi], cc[pi]]
                known = np.isfinite(z)
                np.maximum.at(fmax, gi[known], z[known])
                unc[gi[~known]] = True
            best = np.maximum(best, fmax)
            whole |= ~unc
        if not whole.all():
            missing = np.argwhere(~whole).reshape(-1)
            gap = shapely.difference(geoms[missing], self.domain)
            bad = shapely.area(gap) > _GAP_DEG2
            if bad.any():
                i = int(missing[np.argmax(bad)])
                raise MapError(
                    f"the terrain ({self._names()}) does not cover {int(bad.sum())} of the "
                    f"polygons, e.g. polygon {i}, at {_fmt_box(geoms[i].bounds)}"
                )
        return best

    def min_clearance_along(
        self, lon0, lat0, alt0, lon1, lat1, alt1, *, crs: str | None = None
    ) -> LegClearance:
        """How close straight legs come to the ground, and the highest ground under them.

        Parameters
        ----------
        lon0, lat0, alt0, lon1, lat1, alt1 : array_like of float
            Each leg's start and end: lon/lat degrees (WGS 84) and altitude, metres AMSL (the
            datum of :attr:`datum`); broadcast together. A leg with the same start and end
            position is vertical (a climb or a descent on the spot).
        crs : str, optional
            The metric CRS in which legs are straight and their altitude linear (the grid's
            :attr:`~uavpath.world.grid.GeoRef.metric_crs`). Default: the UTM zone of the
            centre of :attr:`bbox`.

        Returns
        -------
        LegClearance
            Arrays of the broadcast shape: the minimum of ``altitude - ground`` over each
            leg (exact per piece, less the chord bound), where it is (``t``), and the
            highest ground under the leg (plus the bound).

        Raises
        ------
        ParameterError
            Coordinates or altitudes that are not finite.
        MapError
            A leg the terrain does not cover wholly (the message names it).
        """
        lon0, lat0, lon1, lat1 = np.broadcast_arrays(*_lonlat(lon0, lat0), *_lonlat(lon1, lat1))
        alt0, alt1 = (np.asarray(v, dtype=np.float64) for v in (alt0, alt1))
        if not (np.isfinite(alt0).all() and np.isfinite(alt1).all()):
            raise ParameterError("leg altitudes must be finite metres")
        shape = np.broadcast_shapes(lon0.shape, alt0.shape, alt1.shape)
        lon0, lat0, lon1, lat1, alt0, alt1 = (
            np.array(np.broadcast_to(v, shape), dtype=np.float64).reshape(-1)
            for v in (lon0, lat0, lon1, lat1, alt0, alt1)
        )
        n = lon0.size
        if crs is None:
            w, s_, e, n_ = self.bbox
            crs = utm_crs_for(0.5 * (w + e), 0.5 * (s_ + n_)).to_string()
        tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        a = np.column_stack(tr.transform(lon0, lat0))
        b = np.column_stack(tr.transform(lon1, lat1))
        clearance = np.full(n, np.inf)
        t_min = np.zeros(n)
        ground = np.full(n, -np.inf)
        whole = np.zeros(n, dtype=bool)
        length = np.hypot(*(b - a).T)
        # Legs of like lengths together: _follow's arrays are as wide as the longest leg of
        # a call, so 100 legs of 77 km cut into 131,000 parts beside them took 21 GB.
        # Each surface's interpolation error (``err``) is the largest of its buckets', so
        # that no bucket's legs get a smaller bound than the others'.
        bucket = np.floor(np.log2(1.0 + np.nan_to_num(length) / _SPACING_M)).astype(np.int64)
        groups = [np.flatnonzero(bucket == k) for k in np.unique(bucket)]
        for s in self.surfaces:
            followed = [_follow(s, crs, a[at], b[at], length[at]) for at in groups]
            err = max((f[5] for f in followed), default=0.0)
            for at, (lu, lv, spans, chords, stray, _) in zip(groups, followed, strict=True):
                fmax, cmin, tmin, unc = _segments_kernel(
                    s.heights, s.slope, lu, lv, spans, chords, stray, err, alt0[at], alt1[at]
                )
                better = cmin < clearance[at]
                clearance[at] = np.where(better, cmin, clearance[at])
                t_min[at] = np.where(better, tmin, t_min[at])
                ground[at] = np.maximum(ground[at], fmax)
                whole[at] |= ~unc
        for i in np.argwhere(~whole).reshape(-1):
            t = self._leg_gap(crs, a[i], b[i])
            if t is not None:
                lon = lon0[i] + (lon1[i] - lon0[i]) * t
                lat = lat0[i] + (lat1[i] - lat0[i]) * t
                raise MapError(
                    f"the terrain ({self._names()}) does not cover all of leg {i}: e.g. near "
                    f"lon {lon:.6f}, lat {lat:.6f} (t = {t:.3f})"
                )
        return LegClearance(clearance.reshape(shape), t_min.reshape(shape), ground.reshape(shape))

    def _leg_gap(self, crs: str, a: np.ndarray, b: np.ndarray) -> float | None:
        """Where along the leg from ``a`` to ``b`` (x, y in ``crs``) no surface covers it
        (a fraction), None if the surfaces together cover it all: a leg on the seam between
        surfaces in different CRSs, checked a metre at a time (each metre wholly inside one
        surface)."""
        length = float(np.hypot(*(b - a)))
        n = max(1, math.ceil(length))
        t = np.arange(n + 1) / n
        starts = a + (b - a) * t[:-1, None]
        ends = a + (b - a) * t[1:, None]
        zero = np.zeros(n)
        whole = np.zeros(n, dtype=bool)
        for s in self.surfaces:
            lu, lv, spans, chords, stray, err = _follow(s, crs, starts, ends, zero + length / n)
            *_, unc = _segments_kernel(
                s.heights, s.slope, lu, lv, spans, chords, stray, err, zero, zero
            )
            whole |= ~unc
        return None if whole.all() else float(t[np.argmin(whole)])

    def _names(self) -> str:
        names = [os.path.basename(p) for p in self.sources]
        return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")

    def _cells_covered(self, georef: GeoRef, native: str, partial: np.ndarray) -> None:
        """Refuse cells outside the terrain; those covered by several surfaces together (no
        one surface wholly) are checked against their union, exactly in lon/lat."""
        ys, xs = np.nonzero(partial)
        if len(self.surfaces) > 1:
            cells = _cell_polygons(georef, native, xs, ys)
            gap = shapely.area(shapely.difference(cells, self.domain))
            bad = gap > _GAP_DEG2
            ys, xs = ys[bad], xs[bad]
        if len(xs):
            box = _cell_box(georef, native, xs, ys)
            raise MapError(
                f"the terrain ({self._names()}) does not cover {len(xs):,} grid cells, e.g. "
                f"cell ({xs[0]}, {ys[0]}); they lie within {_fmt_box(box)} (lon/lat W,S,E,N): "
                "read it over the whole grid (grid_lonlat_box)"
            )


def read_terrain(paths, *, bbox=None, voids: str = "unknown") -> Terrain:
    """Read DEM files over a lon/lat box.

    Parameters
    ----------
    paths : path or iterable of paths
        DEM files GDAL reads (GeoTIFF, SRTM ``.hgt``, ...), in any CRS; band 1 holds the
        heights (metres above mean sea level). Tiles on one lattice are mosaicked; tiles on
        others are kept as surfaces of their own (see the module notes).
    bbox : (W, S, E, N), optional
        Lon/lat degrees. Only the samples the surface needs over this box are read (plus
        what filling a void that reaches past it needs), and the box must be covered
        wholly. Default: every tile whole. For a grid, :func:`grid_lonlat_box` gives the
        box that covers all its cells.
    voids : {"unknown", "fill", "error"}
        ``unknown`` (default) and ``fill``: each void takes the highest of its valid
        neighbours, void areas inward ring by ring (:attr:`Terrain.voids_filled` counts
        those under the box); with ``unknown`` the patches touching them are where the
        ground is unknown (:attr:`Terrain.unknown`), with ``fill`` the filled heights are
        trusted. ``error``: a void under the box is refused (voids in the margin read
        around the box stay NaN: the terrain does not cover them).

    Returns
    -------
    Terrain

    Raises
    ------
    MapError
        A file missing, not a raster GDAL reads, without a CRS, with heights not in metres
        or above the ellipsoid; voids with ``voids="error"``, or with no valid sample to
        fill them from; a box the files do not cover (the uncovered part is named, lon/lat
        W,S,E,N). One line, naming the file.
    ParameterError
        A bad ``bbox`` or ``voids``; no files.
    ResourceError
        The samples to read would not fit in memory.
    """
    if voids not in VOIDS:
        raise ParameterError(f"voids must be one of {', '.join(VOIDS)}, got {voids!r}")
    if isinstance(paths, str | os.PathLike):
        paths = [paths]
    names = [os.fspath(p) for p in paths]
    if not names:
        raise ParameterError("read_terrain needs at least one DEM file")
    box = None if bbox is None else _box(bbox)
    tiles = [_open_tile(name) for name in names]
    lattices: list[_Lattice] = []
    for tile in tiles:
        for lattice in lattices:
            if lattice.add(tile):
                break
        else:
            lattices.append(_Lattice(tile))

    surfaces, filled = [], []
    for lattice in lattices:
        found = (lattice.extent, lattice.extent) if box is None else lattice.window_for(box)
        if found is None:
            continue
        window, core = found
        z, void, window = lattice.read(window)
        # The voids that count: those whose patches reach the box ("core"); the others are
        # in the margin read around it, or were read only to fill a void area that crosses
        # the box's edge.
        rows, cols = np.nonzero(void)
        inside = (
            (cols + window[0] >= core[0])
            & (cols + window[0] < core[1])
            & (rows + window[2] >= core[2])
            & (rows + window[2] < core[3])
        )
        lon, lat = lattice.lonlat(cols[inside] + window[0], rows[inside] + window[2])
        if voids == "error" and inside.any():
            raise MapError(
                f"terrain {lattice.names()} has {int(inside.sum()):,} "
                f"void{'' if inside.sum() == 1 else 's'} (no data) under "
                f"the box, e.g. at lon {lon[0]:.6f}, lat {lat[0]:.6f}; keep flights off "
                "them (--terrain-voids unknown), trust heights filled from their "
                "neighbours (--terrain-voids fill) or use a void-filled DEM"
            )
        if voids != "error" and void.any():
            z = _fill_voids(z, void, lattice.names())
        filled.append(np.column_stack([lon, lat]))
        if z.shape[0] >= 2 and z.shape[1] >= 2:  # fewer samples hold no patch
            surface = lattice.surface(z, window)
            if voids == "unknown" and void.any():
                touched = void[:-1, :-1] | void[:-1, 1:] | void[1:, :-1] | void[1:, 1:]
                touched.setflags(write=False)
                surface = replace(surface, unknown_patches=touched)
            surfaces.append(surface)
    if not surfaces:
        raise MapError(
            f"terrain {', '.join(os.path.basename(n) for n in names)} does not cover the box "
            f"{_fmt_box(box)} at all (lon/lat W,S,E,N)"
        )
    terrain_voids = np.concatenate(filled) if filled else np.zeros((0, 2))
    domain = shapely.union_all([s.domain for s in surfaces])
    if box is None:
        box = tuple(float(v) for v in domain.bounds)
    else:
        gap = shapely.box(*box).difference(domain)
        if gap.area > _GAP_DEG2:
            raise MapError(
                f"terrain {', '.join(os.path.basename(n) for n in names)} does not cover all "
                f"of the box {_fmt_box(box)}: nothing covers {_fmt_box(gap.bounds)} "
                "(lon/lat W,S,E,N)"
            )
    datums = sorted({t.datum for t in tiles})
    return Terrain(
        surfaces=tuple(surfaces),
        bbox=box,
        voids_filled=len(terrain_voids),
        void_lonlat=terrain_voids,
        datum="; ".join(datums),
        sources=tuple(names),
    )


#: How near a line of samples (in sample units) a spot height is taken to lie on it
#: (:meth:`Terrain.with_spots`): sample coordinates carry ~1e-12 of rounding.
_ON_LINE = 1e-6


def spots_raised_message(terrain: Terrain, where: str) -> str:
    """What :meth:`Terrain.with_spots` did, in one line (``where``: "the grid", "the flight")."""
    n = len(terrain.raised_by)
    spot, lift = terrain.raised_by[0]  # the highest above the DEM first
    name = f" {spot.name!r}" if spot.name else ""
    which = f"{spot.osm_id}{name}, {spot.ele_m:g} m AMSL"
    return (
        f"{n} spot height{'s' if n > 1 else ''} of the map {'stand' if n > 1 else 'stands'} "
        f"above the terrain around {where}, by up to {lift:.1f} m ({which}): the ground around "
        "each is raised to it"
    )


def grid_lonlat_box(georef: GeoRef, shape) -> tuple[float, float, float, float]:
    """The lon/lat box that holds every cell of a grid, to read its terrain over.

    A metric grid's cells are squares in its UTM zone, so the grid reaches past the lon/lat
    box it was laid over (its corners); this box holds them all.

    Parameters
    ----------
    georef : GeoRef
        A ``metric`` or ``degree`` georeference.
    shape : (int, int)
        ``(height, width)``, cells.

    Returns
    -------
    (W, S, E, N)
        Degrees, WGS 84, rounded outwards by 1e-7 degree (about a centimetre).
    """
    height, width = grid_shape(shape)
    native = grid_crs(georef, "terrain")
    ox, oy = georef.origin
    c = georef.cell
    t = np.linspace(0.0, 1.0, 257)
    u = np.concatenate([t * width, np.full_like(t, width), (1 - t) * width, np.zeros_like(t)])
    v = np.concatenate([np.zeros_like(t), t * height, np.full_like(t, height), (1 - t) * height])
    x, y = ox + u * c, oy + v * c
    if native != "EPSG:4326":
        x, y = pyproj.Transformer.from_crs(native, "EPSG:4326", always_xy=True).transform(x, y)
    pad = 1e-7
    return (
        float(np.min(x)) - pad,
        float(np.min(y)) - pad,
        float(np.max(x)) + pad,
        float(np.max(y)) + pad,
    )


# --- reading ---------------------------------------------------------------------------


@dataclass
class _Tile:
    name: str
    crs: pyproj.CRS
    transform: object  # affine.Affine, pixel corners (GDAL's)
    width: int
    height: int
    scale: float
    offset: float
    datum: str


def _open_tile(name: str) -> _Tile:
    """A DEM file's header, checked (the values are read later, only in the window)."""
    import rasterio

    if not os.path.exists(name):
        raise MapError(f"terrain {name}: no such file")
    if os.path.isdir(name):
        raise MapError(f"terrain {name} is a directory, not a DEM file")
    try:
        with warnings.catch_warnings():
            # rasterio warns of a file without georeference; the missing CRS is refused below.
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(name) as src:
                count, crs, transform = src.count, src.crs, src.transform
                width, height, driver = src.width, src.height, src.driver
                units = src.units[0] if count else ""
                scale = src.scales[0] if count else 1.0
                offset = src.offsets[0] if count else 0.0
    except raster_errors() as e:
        raise MapError(f"cannot read terrain {name}: {first_line(e)}") from None
    if count < 1:
        raise MapError(f"terrain {name} has no bands")
    if count > 1:
        warnings.warn(
            f"terrain {name} has {count} bands; band 1 holds the heights, the others are not read",
            UserWarning,
            stacklevel=3,
        )
    if crs is None:
        raise MapError(
            f"terrain {name} has no CRS: georeference it (e.g. gdal_edit.py -a_srs EPSG:4326)"
        )
    unit = (units or "").strip().lower()
    if unit.split(" ")[0] not in _METRES:
        raise MapError(f"terrain {name} gives heights in {units!r}: they must be metres")
    full = pyproj_crs(crs, name, "terrain")
    horizontal, datum = full, "not stated by the file (taken as mean sea level)"
    if driver == "SRTMHGT":
        datum = "EGM96 geoid (SRTM)"
    if full.is_compound:
        horizontal = full.sub_crs_list[0]
        for sub in full.sub_crs_list[1:]:
            if sub.is_vertical:
                unit_name = sub.axis_info[0].unit_name if sub.axis_info else "metre"
                if unit_name not in ("metre", "meter"):
                    raise MapError(
                        f"terrain {name}: its vertical CRS ({sub.name}) is in {unit_name}, "
                        "not metres"
                    )
                axis = sub.axis_info[0] if sub.axis_info else None
                what = (axis.name + " " + axis.direction).lower() if axis else ""
                if "ellipsoidal" in what or "depth" in what or "down" in what:
                    # ESRI's "WGS_1984" vertical CRS; or depths (EPSG:5715), positive down
                    raise MapError(
                        f"terrain {name}: its vertical CRS ({sub.name}) gives "
                        f"{'depths' if 'ellipsoidal' not in what else 'ellipsoidal heights'}, "
                        "not heights above mean sea level; convert them (e.g. gdalwarp "
                        "-t_srs EPSG:4326+5773)"
                    )
                # said so: the mission files state it, and their readers take nothing else
                # for heights above mean sea level (an "unknown" name included)
                datum = f"{sub.name} (mean sea level)"
    elif len(full.axis_info) == 3:
        raise MapError(
            f"terrain {name} is in a 3D CRS ({full.name}): its heights are above the "
            "ellipsoid, not mean sea level; convert them to the geoid (e.g. gdalwarp -t_srs "
            "EPSG:4326+5773)"
        )
    if not (math.isfinite(scale) and math.isfinite(offset)) or scale == 0:
        raise MapError(f"terrain {name} has a bad scale/offset ({scale}, {offset})")
    return _Tile(name, horizontal, transform, width, height, float(scale), float(offset), datum)


class _Lattice:
    """Tiles on one lattice: the same CRS and sample spacing, offsets of whole samples.

    Lattice coordinates are the first tile's pixel indices (col, row): a sample of another
    tile is at its own indices plus the tile's offset.
    """

    def __init__(self, tile: _Tile):
        self.crs = tile.crs
        self.transform = tile.transform
        self.tiles = [(tile, 0, 0)]
        try:
            self.from_lonlat = pyproj.Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)
            self.to_lonlat = pyproj.Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)
        except pyproj.exceptions.ProjError as e:
            raise MapError(
                f"terrain {tile.name}: its CRS ({self.crs.name}) cannot be transformed to "
                f"lon/lat: {first_line(e)}"
            ) from None

    def add(self, tile: _Tile) -> bool:
        t0, t = self.transform, tile.transform
        step = max(abs(t0.a), abs(t0.b), abs(t0.d), abs(t0.e))
        spacing0, spacing = (t0.a, t0.b, t0.d, t0.e), (t.a, t.b, t.d, t.e)
        if any(abs(p - q) > 1e-9 * step for p, q in zip(spacing0, spacing, strict=True)):
            return False
        if tile.crs != self.crs:
            return False
        col, row = _apply(~t0, t.c, t.f)
        if abs(col - round(col)) > 1e-6 or abs(row - round(row)) > 1e-6:
            return False
        self.tiles.append((tile, int(round(col)), int(round(row))))
        return True

    def names(self) -> str:
        names = [os.path.basename(t.name) for t, _, _ in self.tiles]
        return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")

    @property
    def extent(self) -> tuple[int, int, int, int]:
        """``(c0, c1, r0, r1)``: the lattice columns and rows any tile covers (ends excluded)."""
        return (
            min(c for _, c, _ in self.tiles),
            max(c + t.width for t, c, _ in self.tiles),
            min(r for _, _, r in self.tiles),
            max(r + t.height for t, _, r in self.tiles),
        )

    def lonlat(self, col, row):
        """Lon/lat of lattice samples (pixel centres)."""
        x, y = _apply(self.transform, np.asarray(col, float) + 0.5, np.asarray(row, float) + 0.5)
        if self.crs == pyproj.CRS("EPSG:4326"):
            return np.asarray(x), np.asarray(y)
        return self.to_lonlat.transform(x, y)

    def window_for(self, box):
        """The samples to read for the box: ``(window, core)``, each ``(c0, c1, r0, r1)``
        in lattice coordinates (ends excluded), within the tiles: ``core`` the samples whose
        patches reach the box, ``window`` those plus one more on each side. None when the
        box misses the tiles."""
        t = np.linspace(0.0, 1.0, 257)
        w, s, e, n = box
        lon = np.concatenate(
            [w + (e - w) * t, np.full_like(t, e), e - (e - w) * t, np.full_like(t, w)]
        )
        lat = np.concatenate(
            [np.full_like(t, s), s + (n - s) * t, np.full_like(t, n), n - (n - s) * t]
        )
        # Also the inside: where a projection's extremes are not on the box's outline.
        gx, gy = np.meshgrid(np.linspace(w, e, 17), np.linspace(s, n, 17))
        lon, lat = np.concatenate([lon, gx.ravel()]), np.concatenate([lat, gy.ravel()])
        with np.errstate(invalid="ignore"):
            x, y = self.from_lonlat.transform(lon, lat, errcheck=False)
        col, row = _apply(~self.transform, np.asarray(x), np.asarray(y))
        col, row = np.asarray(col) - 0.5, np.asarray(row) - 0.5
        ok = np.isfinite(col) & np.isfinite(row)
        if not ok.any():
            return None
        e0, e1, f0, f1 = self.extent
        lo_c, hi_c = int(np.floor(col[ok].min())), int(np.ceil(col[ok].max()))
        lo_r, hi_r = int(np.floor(row[ok].min())), int(np.ceil(row[ok].max()))
        window = (max(e0, lo_c - 1), min(e1, hi_c + 2), max(f0, lo_r - 1), min(f1, hi_r + 2))
        core = (max(e0, lo_c), min(e1, hi_c + 1), max(f0, lo_r), min(f1, hi_r + 1))
        if window[1] <= window[0] or window[3] <= window[2]:
            return None
        return window, core

    def read(self, window):
        """The heights in the window (NaN where no tile is), the voids, and the window,
        grown until every void area and its valid neighbours are inside it."""
        grow = _GROW
        while True:
            z, void = self._read(window)
            if not void.any():
                return z, void, window
            labels, _ = ndimage.label(void, structure=np.ones((3, 3), dtype=bool))
            c0, c1, r0, r1 = window
            e0, e1, f0, f1 = self.extent
            # A void area on the window's edge may go on past it: read further that way.
            edges = (
                (labels[:, 0].any() and c0 > e0, 0),
                (labels[:, -1].any() and c1 < e1, 1),
                (labels[0, :].any() and r0 > f0, 2),
                (labels[-1, :].any() and r1 < f1, 3),
            )
            more = [side for touches, side in edges if touches]
            if not more:
                return z, void, window
            window = (
                max(e0, c0 - grow) if 0 in more else c0,
                min(e1, c1 + grow) if 1 in more else c1,
                max(f0, r0 - grow) if 2 in more else r0,
                min(f1, r1 + grow) if 3 in more else r1,
            )
            grow *= 2

    def _read(self, window):
        import rasterio
        from rasterio.windows import Window

        c0, c1, r0, r1 = window
        check_memory(
            (c1 - c0) * (r1 - r0),
            f"the {c1 - c0} x {r1 - r0} samples of terrain {self.names()}",
            "read a smaller box",
            _BYTES_PER_SAMPLE,
        )
        z = np.full((r1 - r0, c1 - c0), np.nan)
        covered = np.zeros(z.shape, dtype=bool)
        for tile, tc, tr in self.tiles:
            a0, a1 = max(c0, tc), min(c1, tc + tile.width)
            b0, b1 = max(r0, tr), min(r1, tr + tile.height)
            if a1 <= a0 or b1 <= b0:
                continue
            win = Window(a0 - tc, b0 - tr, a1 - a0, b1 - b0)
            try:
                with rasterio.open(tile.name) as src:
                    values = src.read(1, window=win, out_dtype=np.float64)
                    # The mask covers the nodata value, an internal mask band and alpha alike.
                    valid = src.read_masks(1, window=win) != 0
            except raster_errors() as e:
                raise MapError(f"cannot read terrain {tile.name}: {first_line(e)}") from None
            values = values * tile.scale + tile.offset
            valid &= np.isfinite(values)
            odd = valid & ((values < LOWEST_GROUND_M) | (values > HIGHEST_GROUND_M))
            if odd.any():
                # no ground is there: a void value the file does not declare (-32768 in an
                # int16 GeoTIFF without a nodata tag was read as a height, 32 km under a leg)
                v, k = float(values[odd][0]), int(odd.sum())
                raise MapError(
                    f"terrain {tile.name} holds {k:,} height{'' if k == 1 else 's'} outside "
                    f"{LOWEST_GROUND_M:g}..{HIGHEST_GROUND_M:g} m (e.g. {v:g}), which no ground "
                    "has: a void value without a nodata tag? Set its nodata (gdal_edit.py "
                    "-a_nodata) or use another DEM"
                )
            part = (slice(b0 - r0, b1 - r0), slice(a0 - c0, a1 - c0))
            old = z[part]
            z[part] = np.where(valid, np.fmax(old, values), old)
            covered[part] = True
        return z, covered & np.isnan(z)

    def surface(self, z: np.ndarray, window) -> TerrainSurface:
        from affine import Affine

        c0, _, r0, _ = window
        # Sample (col, row) of the window is the centre of lattice pixel (c0 + col, r0 + row).
        t = self.transform
        x0, y0 = _apply(t, c0 + 0.5, r0 + 0.5)
        transform = Affine(t.a, t.b, x0, t.d, t.e, y0)
        z.setflags(write=False)
        slope = _slopes(z)
        slope.setflags(write=False)
        return TerrainSurface(
            heights=z,
            crs=self.crs,
            transform=transform,
            sources=tuple(t.name for t, _, _ in self.tiles),
            slope=slope,
            metres_per_sample=_metres_per_sample(self.crs, transform, z.shape),
        )


def _apply(t, x, y):
    """An affine transform applied to points (written out: affine's ``*`` on points is
    deprecated in its newer releases, and ``@`` missing in its older ones)."""
    return t.a * x + t.b * y + t.c, t.d * x + t.e * y + t.f


def _grown(area: shapely.Geometry, metres: float) -> shapely.Geometry:
    """A lon/lat ``area`` grown by at least ``metres`` every way, prepared: by one number of
    degrees, that of the shortest degree (of longitude at its pole-most latitude, of
    latitude at the equator: 110,574 m), so more north-south at high latitudes; mitred
    corners (rounded ones cut the growth by their chords)."""
    if area.is_empty:
        return area
    lat = min(89.0, max(abs(area.bounds[1]), abs(area.bounds[3])))
    deg = metres / (110_574.0 * math.cos(math.radians(lat)))
    out = shapely.buffer(area, deg, join_style="mitre", mitre_limit=10.0)
    shapely.prepare(out)
    return out


def _fill_voids(z: np.ndarray, void: np.ndarray, names: str) -> np.ndarray:
    """Each void takes the highest of its valid 8-neighbours, ring by ring inward (a ring
    is filled from the values before it, so an area fills from its rim, never from itself)."""
    z = z.copy()
    left = void.copy()
    while left.any():
        rows, cols = np.nonzero(left)
        r0, r1 = max(rows.min() - 1, 0), rows.max() + 2
        c0, c1 = max(cols.min() - 1, 0), cols.max() + 2
        sub, todo = z[r0:r1, c0:c1], left[r0:r1, c0:c1]
        known = np.where(np.isfinite(sub), sub, -np.inf)
        high = ndimage.maximum_filter(known, size=3, mode="constant", cval=-np.inf)
        ring = todo & (high > -np.inf)
        if not ring.any():
            raise MapError(
                f"terrain {names} has {int(left.sum()):,} voids with no valid sample anywhere "
                "near them to fill them from"
            )
        sub[ring] = high[ring]
        todo[ring] = False
    return z


def _slopes(z: np.ndarray) -> np.ndarray:
    """Per patch, the largest change along the columns plus that along the rows, metres per
    sample unit, the largest over the patch and its neighbours (0 where unknown)."""
    if z.shape[0] < 2 or z.shape[1] < 2:
        return np.zeros((max(z.shape[0] - 1, 0), max(z.shape[1] - 1, 0)))
    with np.errstate(invalid="ignore"):
        along = np.fmax(np.abs(z[:-1, 1:] - z[:-1, :-1]), np.abs(z[1:, 1:] - z[1:, :-1]))
        down = np.fmax(np.abs(z[1:, :-1] - z[:-1, :-1]), np.abs(z[1:, 1:] - z[:-1, 1:]))
    g = np.nan_to_num(along + down, nan=0.0)
    return ndimage.maximum_filter(g, size=3, mode="nearest")


def _metres_per_sample(crs: pyproj.CRS, transform, shape) -> float:
    """The longest ground distance between neighbouring samples, at the window's corners
    and centre, metres."""
    rows, cols = shape
    col = np.array([0.0, cols - 1.0, 0.0, cols - 1.0, 0.5 * (cols - 1)])
    row = np.array([0.0, 0.0, rows - 1.0, rows - 1.0, 0.5 * (rows - 1)])
    t = transform
    pts = []
    for dc, dr in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)):
        x = t.a * (col + dc) + t.b * (row + dr) + t.c
        y = t.d * (col + dc) + t.e * (row + dr) + t.f
        if crs != pyproj.CRS("EPSG:4326"):
            x, y = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True).transform(x, y)
        pts.append((np.asarray(x), np.asarray(y)))
    (x0, y0), (x1, y1), (x2, y2) = pts
    d1 = _GEOD.inv(x0, y0, x1, y1)[2]
    d2 = _GEOD.inv(x0, y0, x2, y2)[2]
    longest = float(np.nanmax(np.concatenate([d1, d2])))
    return longest if math.isfinite(longest) and longest > 0 else 1.0


# --- queries ---------------------------------------------------------------------------


def _cells_on(
    s: TerrainSurface, georef: GeoRef, native: str, width: int, height: int, both: bool = False
):
    """One surface's cell maxima, with ``both`` its cell maxima upside down (the minima,
    negated; else None), and the cells it does not wholly cover."""
    to_samples = s.to_samples(native)
    ox, oy = georef.origin
    cell = georef.cell
    rng = np.random.default_rng(0)
    check_x = rng.uniform(0.0, width, 256)
    check_y = rng.uniform(0.0, height, 256)
    exact_c, exact_r = to_samples(ox + check_x * cell, oy + check_y * cell)
    steepest = float(s.slope.max()) if s.slope.size else 0.0
    m = _COARSE
    while True:
        # Coarse node (J, I) is fine corner ((I - 1) m, (J - 1) m): one node beyond each end.
        xi = (np.arange(width // m + 4) - 1.0) * m
        yj = (np.arange(height // m + 4) - 1.0) * m
        gx, gy = np.meshgrid(ox + xi * cell, oy + yj * cell)
        cu, cv = to_samples(gx, gy)
        cu, cv = np.ascontiguousarray(cu), np.ascontiguousarray(cv)
        iu, iv = _interpolate(cu, cv, m, check_x, check_y)
        with np.errstate(invalid="ignore"):
            err = np.hypot(iu - exact_c, iv - exact_r)
        err = float(np.nanmax(err)) if np.isfinite(err).any() else 0.0
        # Interpolation that moves the surface by a tenth of BOUND_M at most, or every
        # corner exact.
        if m == 1 or 2.0 * err * steepest <= BOUND_M / 10:
            break
        m = max(1, m // 4)
    # How far a one-cell chord strays from its edge: a curve c(t), t in cells, strays by at
    # most max|c''| / 8 from its chord; c'' from the lattice's second differences along the
    # edges' direction (rows of the lattice for the east-west edges, columns for the
    # north-south ones), with a tenth to spare (c'' varies by far less across a grid than
    # that, a few parts in a million on a city's grid in UTM). Each direction starts with
    # the chords that keep the stray under CHORD_TOL_M; the kernel adds more where the
    # surface is steep.
    chords, strays = [], []
    for axis in (1, 0):
        with np.errstate(invalid="ignore"):
            d2 = np.hypot(np.diff(cu, 2, axis=axis), np.diff(cv, 2, axis=axis))
        bend = float(np.nanmax(d2)) / m**2 if d2.size and np.isfinite(d2).any() else 0.0
        stray = 1.1 * bend / 8.0
        k = 1
        if stray * s.metres_per_sample > CHORD_TOL_M:
            k = min(_MAX_CHORDS, math.ceil(math.sqrt(stray * s.metres_per_sample / CHORD_TOL_M)))
        chords.append(k)
        strays.append(stray)
    # the heights negated as negated() (envelope) turns a terrain upside down
    nz = -s.heights if both else s.heights
    out, outn, unc = _cells_kernel(
        s.heights, nz, both, s.slope, cu, cv, m, width, height, *chords, *strays, 2.0 * err
    )
    # The samples inside cells: exact positions, into every cell within _NODE_EPS.
    box = _sample_box(s, cu, cv)
    if box is not None:
        cc, rr = box
        x, y = s.samples_to(native, cc, rr)
        fx, fy = (np.asarray(x) - ox) / cell, (np.asarray(y) - oy) / cell
        z, zn = s.heights[rr, cc], nz[rr, cc]
        for ex in (-_NODE_EPS, _NODE_EPS):
            for ey in (-_NODE_EPS, _NODE_EPS):
                with np.errstate(invalid="ignore"):
                    ix, iy = np.floor(fx + ex), np.floor(fy + ey)
                inside = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
                ix, iy = ix[inside].astype(np.int64), iy[inside].astype(np.int64)
                zi = z[inside]
                known = np.isfinite(zi)
                np.maximum.at(out, (iy[known], ix[known]), zi[known])
                if both:
                    np.maximum.at(outn, (iy[known], ix[known]), zn[inside][known])
                unc[iy[~known], ix[~known]] = True
    return out, (outn if both else None), unc


def _sample_box(s: TerrainSurface, col, row):
    """The samples (col, row arrays) in the box of sample-space points, one beyond."""
    ok = np.isfinite(col) & np.isfinite(row)
    if not ok.any():
        return None
    rows, cols = s.heights.shape
    c0 = max(0, int(np.floor(np.min(col[ok]))) - 1)
    c1 = min(cols - 1, int(np.ceil(np.max(col[ok]))) + 1)
    r0 = max(0, int(np.floor(np.min(row[ok]))) - 1)
    r1 = min(rows - 1, int(np.ceil(np.max(row[ok]))) + 1)
    if c1 < c0 or r1 < r0:
        return None
    rr, cc = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
    return cc.ravel(), rr.ravel()


def _follow(s: TerrainSurface, crs: str, a: np.ndarray, b: np.ndarray, length_m: np.ndarray):
    """Straight segments from ``a[i]`` to ``b[i]`` (x, y in ``crs``, about ``length_m[i]``
    metres long) in the surface's sample space, ready for :func:`_segments_kernel`.

    Each segment gets ``spans`` stretches between points transformed exactly (every
    :data:`_SPACING_M` or so) and one point beyond each end, for the cubic interpolation
    between them. A chord of one stretch strays at most ``stray`` (sample units) from the
    segment's image: ``max|c''| / 8`` (with a tenth to spare) from the second differences
    of the exact points; ``chords`` per stretch keep it under :data:`CHORD_TOL_M`, and the
    kernel adds more where the ground is steep. ``err`` is the interpolation's largest
    error at the exact midpoints of up to 4096 stretches, twice over.
    """
    to_samples = s.to_samples(crs)
    spans = np.maximum(1, np.ceil(np.nan_to_num(length_m) / _SPACING_M)).astype(np.int64)
    width = int(spans.max()) + 3 if len(spans) else 3
    j = np.arange(width)
    valid = j[None, :] <= spans[:, None] + 2
    t = (j[None, :] - 1.0) / spans[:, None]
    x = a[:, :1] + (b[:, :1] - a[:, :1]) * t
    y = a[:, 1:] + (b[:, 1:] - a[:, 1:]) * t
    lu = np.full(t.shape, np.nan)
    lv = np.full(t.shape, np.nan)
    lu[valid], lv[valid] = to_samples(x[valid], y[valid])
    with np.errstate(invalid="ignore"):
        d2 = np.hypot(np.diff(lu, 2, axis=1), np.diff(lv, 2, axis=1))
        d2 = np.where(np.isfinite(d2), d2, 0.0)
    stray = 1.1 * d2.max(axis=1, initial=0.0) / 8.0
    geometric = stray * s.metres_per_sample / CHORD_TOL_M
    chords = np.where(geometric > 1, np.ceil(np.sqrt(geometric)), 1)
    chords = np.minimum(chords, _MAX_CHORDS).astype(np.int64)
    # The interpolation's error, measured at the middle of stretches.
    rng = np.random.default_rng(0)
    line = rng.integers(0, len(spans), 4096) if len(spans) > 4096 else np.arange(len(spans))
    at = rng.random(len(line)) * spans[line] if len(spans) > 4096 else 0.5 * spans[line]
    at = np.floor(at) + 0.5
    lu, lv = np.ascontiguousarray(lu), np.ascontiguousarray(lv)
    iu, iv = _along(lu, lv, line, spans[line] + 3, at)
    tt = at / spans[line]
    ex, ey = to_samples(
        a[line, 0] + (b[line, 0] - a[line, 0]) * tt, a[line, 1] + (b[line, 1] - a[line, 1]) * tt
    )
    with np.errstate(invalid="ignore"):
        miss = np.hypot(iu - ex, iv - ey)
    err = 2.0 * float(np.max(miss[np.isfinite(miss)], initial=0.0))
    return lu, lv, spans, chords, stray, err


def _cell_polygons(georef: GeoRef, native: str, xs, ys) -> np.ndarray:
    """Cells' squares as lon/lat polygons, each edge followed by 8 points."""
    t = np.linspace(0.0, 1.0, 9)[:-1]
    u = np.concatenate([t, np.ones_like(t), 1 - t, np.zeros_like(t)])
    v = np.concatenate([np.zeros_like(t), t, np.ones_like(t), 1 - t])
    x = georef.origin[0] + (xs[:, None] + u[None, :]) * georef.cell
    y = georef.origin[1] + (ys[:, None] + v[None, :]) * georef.cell
    if native != "EPSG:4326":
        x, y = pyproj.Transformer.from_crs(native, "EPSG:4326", always_xy=True).transform(x, y)
    return shapely.polygons(np.stack([x, y], axis=-1))


def _cell_box(georef: GeoRef, native: str, xs, ys) -> tuple[float, float, float, float]:
    """The lon/lat box of the cells between the lowest and highest ``xs`` and ``ys``."""
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    geo = GeoRef(
        georef.kind,
        georef.cell,
        (georef.origin[0] + x0 * georef.cell, georef.origin[1] + y0 * georef.cell),
        georef.crs,
        None,
    )
    return grid_lonlat_box(geo, (int(y1 - y0), int(x1 - x0)))


def _lonlat(lon, lat):
    lon, lat = np.broadcast_arrays(
        np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)
    )
    if not (np.isfinite(lon).all() and np.isfinite(lat).all()):
        raise ParameterError("lon/lat must be finite degrees")
    if (np.abs(lat) > 90).any():
        raise ParameterError("latitudes must be in [-90, 90] degrees")
    return lon, lat


def _box(bbox) -> tuple[float, float, float, float]:
    try:
        w, s, e, n = (float(v) for v in bbox)
    except (TypeError, ValueError):
        raise ParameterError(f"bbox must be (W, S, E, N) in degrees, got {bbox!r}") from None
    if not all(math.isfinite(v) for v in (w, s, e, n)):
        raise ParameterError(f"bbox {bbox!r} must be finite degrees")
    if not (-180 <= w < e <= 180 and -90 <= s < n <= 90):
        raise ParameterError(
            f"bbox {bbox!r} must have -180 <= W < E <= 180 and -90 <= S < N <= 90 (degrees)"
        )
    return w, s, e, n


def _fmt_box(box) -> str:
    """``W,S,E,N`` to a micro-degree (about 10 cm), without trailing zeros."""
    return ",".join(f"{v:.6f}".rstrip("0").rstrip(".") for v in box)


# --- kernels ---------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _piece(z, slope, c, r, ua, va, da, db, ha, hb):
    """The surface on a straight piece inside patch ``(c, r)`` (its top-left sample), from
    ``(ua, va)`` to ``(ua + da, va + db)`` in sample space, under an altitude going from
    ``ha`` to ``hb``: the highest ground, the lowest ``altitude - ground`` and where (a
    fraction of the piece), the patch's slope bound, and whether the patch is unknown.

    On the piece the bilinear surface is ``f(x) = f0 + f1 x + f2 x^2``, ``x`` in [0, 1]: its
    maximum is at an end or at the vertex of a concave parabola, and so is the minimum of
    the clearance ``altitude - f``, which is convex exactly when ``f`` is concave."""
    # One exit (see _one_patch_edge); the surface has at least 2 x 2 samples.
    rows, cols = z.shape
    ok = (c >= 0) & (r >= 0) & (c <= cols - 2) & (r <= rows - 2)
    if not ok:
        c, r = 0, 0
    z00 = z[r, c]
    z10 = z[r, c + 1]
    z01 = z[r + 1, c]
    z11 = z[r + 1, c + 1]
    ok = ok & (z00 == z00) & (z10 == z10) & (z01 == z01) & (z11 == z11)
    a0 = ua - c
    b0 = va - r
    p = z10 - z00
    q = z01 - z00
    e = z00 - z10 - z01 + z11
    f0 = z00 + p * a0 + q * b0 + e * a0 * b0
    f1 = p * da + q * db + e * (a0 * db + b0 * da)
    f2 = e * da * db
    top = max(f0, f0 + f1 + f2)
    g0 = ha - f0
    g1 = (hb - ha) - f1
    low, at = g0, 0.0
    if g0 + g1 - f2 < low:
        low, at = g0 + g1 - f2, 1.0
    if f2 < 0.0:
        x = -f1 / (2.0 * f2)
        if 0.0 < x < 1.0:
            top = max(top, f0 + x * (f1 + f2 * x))
        x = g1 / (2.0 * f2)
        if 0.0 < x < 1.0:
            g = g0 + x * (g1 - f2 * x)
            if g < low:
                low, at = g, x
    if not ok:
        top, low, at = -np.inf, np.inf, 0.0
    return top, low, at, slope[r, c] if ok else 0.0, not ok


@njit(cache=True, nogil=True, inline="always")
def _patch(x, n):
    """The patch index (0 .. n - 2) along an axis of ``n`` samples for coordinate ``x``
    inside a piece; -1 outside. A point on the last grid line belongs to the last patch."""
    return min(max(int(np.floor(x)), 0), n - 2) if (x >= -_EPS and x <= n - 1 + _EPS) else -1


@njit(cache=True, nogil=True, inline="always")
def _first_line(x0, dx):
    """The first grid line (a whole number) after ``x0`` going the way of ``dx``, and the
    step to the next one (0 when ``dx`` is 0: no line is ever crossed)."""
    step = 1.0 if dx > 0.0 else (-1.0 if dx < 0.0 else 0.0)
    first = np.floor(x0) + 1.0 if dx > 0.0 else (np.ceil(x0) - 1.0 if dx < 0.0 else 0.0)
    return first, step


@njit(cache=True, nogil=True, inline="always")
def _chord(z, slope, u0, v0, u1, v1, h0, h1):
    """The surface along the chord from ``(u0, v0)`` to ``(u1, v1)`` (sample space), with an
    altitude going linearly from ``h0`` to ``h1``.

    The chord is cut where it crosses the grid lines and each piece is solved exactly by
    :func:`_piece`. Returns the highest ground, the lowest clearance and its fraction along
    the chord, the largest patch slope crossed, and whether a piece lies where the surface
    is not defined (those pieces count for nothing else).
    """
    rows, cols = z.shape
    # One exit (see _one_patch_edge): a chord that cannot be placed walks from (0, 0) to
    # (0, 0) and is reported uncovered.
    finite = np.isfinite(u0) and np.isfinite(v0) and np.isfinite(u1) and np.isfinite(v1)
    if not finite:
        u0, v0, u1, v1 = 0.0, 0.0, 0.0, 0.0
    du = u1 - u0
    dv = v1 - v0
    fmax, cmin, smin, steep, unc = -np.inf, np.inf, 0.0, 0.0, False
    # The next grid line crossed along u and along v, and which way they go (most chords
    # of a cell's edge cross none: one piece).
    ku, su_step = _first_line(u0, du)
    kv, sv_step = _first_line(v0, dv)
    s = 0.0
    while True:
        su = (ku - u0) / du if du != 0.0 else np.inf
        sv = (kv - v0) / dv if dv != 0.0 else np.inf
        sn = min(su, sv, 1.0)
        if sn > s:
            span = sn - s
            ua = u0 + du * s
            va = v0 + dv * s
            c = _patch(ua + 0.5 * du * span, cols)
            r = _patch(va + 0.5 * dv * span, rows)
            ha = h0 + (h1 - h0) * s
            hb = h0 + (h1 - h0) * sn
            top, low, at, st, miss = _piece(z, slope, c, r, ua, va, du * span, dv * span, ha, hb)
            if miss:
                unc = True
            else:
                fmax = max(fmax, top)
                steep = max(steep, st)
                if low < cmin:
                    cmin, smin = low, s + at * span
        if sn >= 1.0:
            break
        if su <= sn:
            ku += su_step
        if sv <= sn:
            kv += sv_step
        s = sn
    if not finite:
        fmax, cmin, smin, steep, unc = -np.inf, np.inf, 0.0, 0.0, True
    return fmax, cmin, smin, steep, unc


@njit(cache=True, nogil=True, inline="always")
def _weights(x, m, n):
    """Cubic Lagrange weights at fine coordinate ``x`` on a lattice of every ``m``'th
    corner (node ``i`` at ``(i - 1) m``, ``n`` nodes): the first node and four weights."""
    xx = x / m + 1.0
    i = int(np.floor(xx))
    i = min(max(i, 1), n - 3)
    f = xx - i
    w0 = -f * (f - 1.0) * (f - 2.0) / 6.0
    w1 = (f + 1.0) * (f - 1.0) * (f - 2.0) / 2.0
    w2 = -(f + 1.0) * f * (f - 2.0) / 2.0
    w3 = (f + 1.0) * f * (f - 1.0) / 6.0
    return i - 1, w0, w1, w2, w3


@njit(cache=True, nogil=True)
def _interpolate(cu, cv, m, xs, ys):
    """Sample-space positions of fine points ``(xs, ys)`` (cells) from the coarse lattice."""
    nj, ni = cu.shape
    ou = np.empty(xs.shape[0])
    ov = np.empty(xs.shape[0])
    for p in range(xs.shape[0]):
        i, a0, a1, a2, a3 = _weights(xs[p], m, ni)
        j, b0, b1, b2, b3 = _weights(ys[p], m, nj)
        su = 0.0
        sv = 0.0
        for jj in range(4):
            wy = b0 if jj == 0 else (b1 if jj == 1 else (b2 if jj == 2 else b3))
            ru = a0 * cu[j + jj, i] + a1 * cu[j + jj, i + 1] + a2 * cu[j + jj, i + 2]
            ru += a3 * cu[j + jj, i + 3]
            rv = a0 * cv[j + jj, i] + a1 * cv[j + jj, i + 1] + a2 * cv[j + jj, i + 2]
            rv += a3 * cv[j + jj, i + 3]
            su += wy * ru
            sv += wy * rv
        ou[p] = su
        ov[p] = sv
    return ou, ov


@njit(cache=True, nogil=True, inline="always")
def _edge(z, slope, lu, lv, line, n, t0, k, m, ha, hb):
    """The surface along a stretch of a line, from fine coordinate ``t0`` to ``t0 + 1``
    (``lu[line, :n]``, ``lv[line, :n]``: the sample-space positions of the line's nodes,
    node ``i`` at fine ``(i - 1) m``), followed by ``k`` chords, under an altitude going
    from ``ha`` to ``hb``: the highest ground, the lowest clearance and where (a fraction of
    the stretch), the largest slope crossed, whether it leaves the surface."""
    best, low, at, steep, miss = -np.inf, np.inf, 0.0, 0.0, False
    pu, pv = 0.0, 0.0
    for q in range(k + 1):
        a, w0, w1, w2, w3 = _weights(t0 + q / k, m, n)
        nu = w0 * lu[line, a] + w1 * lu[line, a + 1] + w2 * lu[line, a + 2]
        nu += w3 * lu[line, a + 3]
        nv = w0 * lv[line, a] + w1 * lv[line, a + 1] + w2 * lv[line, a + 2]
        nv += w3 * lv[line, a + 3]
        if q > 0:
            h0 = ha + (hb - ha) * (q - 1) / k
            h1 = ha + (hb - ha) * q / k
            f, c, x, st, un = _chord(z, slope, pu, pv, nu, nv, h0, h1)
            best, steep, miss = max(best, f), max(steep, st), miss or un
            if c < low:
                low, at = c, (q - 1 + x) / k
        pu, pv = nu, nv
    return best, low, at, steep, miss


@njit(cache=True, nogil=True)
def _edge_max(z, slope, lu, lv, line, n, t0, k, m, stray, err, ha, hb):
    """:func:`_edge` with the bound for its chords, which stray at most ``stray / k**2 +
    err`` (sample units): ``k`` chords at first, more where the surface is steep enough to
    make the bound exceed :data:`BOUND_M`. Returns the highest ground plus the bound, the
    lowest clearance less it and where, and whether the stretch leaves the surface."""
    for _ in range(2):
        best, low, at, steep, miss = _edge(z, slope, lu, lv, line, n, t0, k, m, ha, hb)
        dev = stray / (k * k) + err
        if steep * dev <= BOUND_M or k >= _MAX_CHORDS:
            break
        k = min(_MAX_CHORDS, int(np.ceil(k * np.sqrt(steep * dev / BOUND_M))))
    return best + steep * dev, low - steep * dev, at, miss


@njit(cache=True, nogil=True)
def _cells_kernel(z, nz, both, slope, cu, cv, m, width, height, k, kv, stray, strayv, err):
    """Every cell's highest ground over its four edges (with their bounds, see
    :func:`_edge_max`), and whether an edge leaves the surface. East-west edges start with
    ``k`` chords that stray at most ``stray / k**2 + err`` (sample units), north-south ones
    with ``kv`` and ``strayv``. Each edge is walked once: cells share their edges.

    Most edges of a fine grid lie inside one DEM patch and need one chord: the surface at
    each corner is computed once, and such an edge only adds its parabola's vertex. The
    others (crossing a grid line, or steep enough to need more chords) take
    :func:`_edge_max`.

    With ``both``, also the highest of ``nz`` (``-z``, the terrain upside down: its cell
    maxima are the lowest ground, negated) on the same edges, exactly as a run on ``nz``
    alone gives it: the corners' positions and patches, and which edges take
    :func:`_edge_max`, are the same for both (they depend on the slopes and on where the
    surface is known, not on the heights' sign), and every height is computed from ``nz``
    by the same arithmetic. Without ``both``, ``nz`` is not read (any 2-D array will do)
    and the second result is empty.
    """
    rows, cols = z.shape
    nj, ni = cu.shape
    out = np.empty((height, width))
    outn = np.empty((height, width) if both else (0, 0))
    unc = np.zeros((height, width), dtype=np.bool_)
    # The lattice interpolated to every whole fine column (for the north-south edges),
    # and the weights of whole fine columns along a line.
    colu = np.empty((width + 1, nj))
    colv = np.empty((width + 1, nj))
    xa = np.empty(width + 1, dtype=np.int64)
    xw = np.empty((width + 1, 4))
    for i in range(width + 1):
        a, w0, w1, w2, w3 = _weights(float(i), m, ni)
        xa[i] = a
        xw[i, 0], xw[i, 1], xw[i, 2], xw[i, 3] = w0, w1, w2, w3
        for j in range(nj):
            colu[i, j] = w0 * cu[j, a] + w1 * cu[j, a + 1] + w2 * cu[j, a + 2] + w3 * cu[j, a + 3]
            colv[i, j] = w0 * cv[j, a] + w1 * cv[j, a + 1] + w2 * cv[j, a + 2] + w3 * cv[j, a + 3]
    rowu = np.empty((1, ni))
    rowv = np.empty((1, ni))
    # The corners of the last two lines: position, patch, surface (of z and of nz).
    pu = np.empty((2, width + 1))
    pv = np.empty((2, width + 1))
    pc = np.empty((2, width + 1), dtype=np.int64)
    pr = np.empty((2, width + 1), dtype=np.int64)
    ph = np.empty((2, width + 1))
    phn = np.empty((2, width + 1))
    hval = np.empty((2, width))
    hvaln = np.empty((2, width))
    hunc = np.zeros((2, width), dtype=np.bool_)
    vval = np.empty(width + 1)
    vvaln = np.empty(width + 1)
    vunc = np.zeros(width + 1, dtype=np.bool_)
    dev = stray + err
    devv = strayv + err
    for line in range(height + 1):
        cur = line % 2
        old = 1 - cur
        b, w0, w1, w2, w3 = _weights(float(line), m, nj)
        for i in range(ni):
            rowu[0, i] = w0 * cu[b, i] + w1 * cu[b + 1, i] + w2 * cu[b + 2, i] + w3 * cu[b + 3, i]
            rowv[0, i] = w0 * cv[b, i] + w1 * cv[b + 1, i] + w2 * cv[b + 2, i] + w3 * cv[b + 3, i]
        for i in range(width + 1):
            a = xa[i]
            u = xw[i, 0] * rowu[0, a] + xw[i, 1] * rowu[0, a + 1]
            u += xw[i, 2] * rowu[0, a + 2] + xw[i, 3] * rowu[0, a + 3]
            v = xw[i, 0] * rowv[0, a] + xw[i, 1] * rowv[0, a + 1]
            v += xw[i, 2] * rowv[0, a + 2] + xw[i, 3] * rowv[0, a + 3]
            pu[cur, i], pv[cur, i] = u, v
            c = _patch(u, cols) if np.isfinite(u) else -1
            r = _patch(v, rows) if np.isfinite(v) else -1
            h = np.nan
            hn = np.nan
            if c >= 0 and r >= 0:
                fa, fb = u - c, v - r
                h = _bilinear_at(z, c, r, fa, fb)
                if both:
                    hn = _bilinear_at(nz, c, r, fa, fb)
            pc[cur, i], pr[cur, i], ph[cur, i], phn[cur, i] = c, r, h, hn
        for i in range(width):
            val = _one_patch_edge(z, slope, pu, pv, pc, pr, ph, cur, i, cur, i + 1, k, dev)
            miss = False
            valn = np.nan
            if np.isnan(val):
                val, _, _, miss = _edge_max(
                    z, slope, rowu, rowv, 0, ni, float(i), k, m, stray, err, 0.0, 0.0
                )
                if both:
                    valn, _, _, _ = _edge_max(
                        nz, slope, rowu, rowv, 0, ni, float(i), k, m, stray, err, 0.0, 0.0
                    )
            elif both:
                valn = _one_patch_edge(nz, slope, pu, pv, pc, pr, phn, cur, i, cur, i + 1, k, dev)
            hval[cur, i], hvaln[cur, i], hunc[cur, i] = val, valn, miss
        if line == 0:
            continue
        for i in range(width + 1):
            val = _one_patch_edge(z, slope, pu, pv, pc, pr, ph, old, i, cur, i, kv, devv)
            miss = False
            valn = np.nan
            if np.isnan(val):
                val, _, _, miss = _edge_max(
                    z, slope, colu, colv, i, nj, float(line - 1), kv, m, strayv, err, 0.0, 0.0
                )
                if both:
                    valn, _, _, _ = _edge_max(
                        nz, slope, colu, colv, i, nj, float(line - 1), kv, m, strayv, err, 0.0,
                        0.0,
                    )  # fmt: skip
            elif both:
                valn = _one_patch_edge(nz, slope, pu, pv, pc, pr, phn, old, i, cur, i, kv, devv)
            vval[i], vvaln[i], vunc[i] = val, valn, miss
        j = line - 1  # the cells between lines j and j + 1
        for i in range(width):
            out[j, i] = max(max(hval[old, i], hval[cur, i]), max(vval[i], vval[i + 1]))
            unc[j, i] = hunc[old, i] or hunc[cur, i] or vunc[i] or vunc[i + 1]
            if both:
                outn[j, i] = max(max(hvaln[old, i], hvaln[cur, i]), max(vvaln[i], vvaln[i + 1]))
    return out, outn, unc


@njit(cache=True, nogil=True, inline="always")
def _bilinear_at(z, c, r, fa, fb):
    """The bilinear surface of patch ``(c, r)`` (its top-left sample) at ``(c + fa, r + fb)``."""
    z00, z10, z01, z11 = z[r, c], z[r, c + 1], z[r + 1, c], z[r + 1, c + 1]
    return z00 + (z10 - z00) * fa + (z01 - z00) * fb + (z00 - z10 - z01 + z11) * fa * fb


@njit(cache=True, nogil=True, inline="always")
def _one_patch_edge(z, slope, pu, pv, pc, pr, ph, l0, i0, l1, i1, k, dev):
    """The highest ground (plus bound) on the edge between corners ``(l0, i0)`` and
    ``(l1, i1)`` when one chord inside one known patch will do; NaN when it will not."""
    # One exit, no early returns: numba compiles an inlined function with several returns
    # into code many times slower here.
    c, r = pc[l0, i0], pr[l0, i0]
    ok = (k == 1) & (c >= 0) & (r >= 0) & (c == pc[l1, i1]) & (r == pr[l1, i1])
    if not ok:
        c, r = 0, 0
    h0, h1 = ph[l0, i0], ph[l1, i1]
    steep = slope[r, c]
    ok = ok & (h0 == h0) & (h1 == h1) & (steep * dev <= BOUND_M)
    # Along the chord f(x) = h0 + f1 x + f2 x^2, with f2 = e da db from the patch's twist.
    e = z[r, c] - z[r, c + 1] - z[r + 1, c] + z[r + 1, c + 1]
    f2 = e * (pu[l1, i1] - pu[l0, i0]) * (pv[l1, i1] - pv[l0, i0])
    top = max(h0, h1)
    if f2 < 0.0:
        f1 = h1 - h0 - f2
        x = -f1 / (2.0 * f2)
        if 0.0 < x < 1.0:
            top = max(top, h0 + x * (f1 + f2 * x))
    return top + steep * dev if ok else np.nan


@njit(cache=True, nogil=True)
def _segments_kernel(z, slope, lu, lv, spans, chords, stray, err, h0, h1):
    """Per segment (a line of ``spans + 3`` nodes, see :func:`_follow`): the highest ground
    plus the bound, the lowest clearance under an altitude going from ``h0`` to ``h1`` less
    the bound and where (a fraction of the segment), and whether it leaves the surface."""
    n = spans.shape[0]
    fmax = np.full(n, -np.inf)
    cmin = np.full(n, np.inf)
    tmin = np.zeros(n)
    unc = np.zeros(n, dtype=np.bool_)
    for g in range(n):
        ns = spans[g]
        for j in range(ns):
            ha = h0[g] + (h1[g] - h0[g]) * j / ns
            hb = h0[g] + (h1[g] - h0[g]) * (j + 1) / ns
            f, c, x, miss = _edge_max(
                z, slope, lu, lv, g, ns + 3, float(j), chords[g], 1, stray[g], err, ha, hb
            )
            fmax[g] = max(fmax[g], f)
            if c < cmin[g]:
                cmin[g], tmin[g] = c, (j + x) / ns
            unc[g] = unc[g] or miss
    return fmax, cmin, tmin, unc


@njit(cache=True, nogil=True)
def _along(lu, lv, line, n, x):
    """Positions at fine coordinates ``x`` of lines ``line`` (``n`` nodes each, m = 1)."""
    ou = np.empty(x.shape[0])
    ov = np.empty(x.shape[0])
    for p in range(x.shape[0]):
        g = line[p]
        a, w0, w1, w2, w3 = _weights(x[p], 1, n[p])
        ou[p] = w0 * lu[g, a] + w1 * lu[g, a + 1] + w2 * lu[g, a + 2] + w3 * lu[g, a + 3]
        ov[p] = w0 * lv[g, a] + w1 * lv[g, a + 1] + w2 * lv[g, a + 2] + w3 * lv[g, a + 3]
    return ou, ov


@njit(cache=True, nogil=True)
def _bilinear(z, u, v):
    """The surface at sample-space points, and whether each is covered."""
    rows, cols = z.shape
    n = u.shape[0]
    out = np.full(n, np.nan)
    ok = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        up, vp = u[p], v[p]
        if not (np.isfinite(up) and np.isfinite(vp)):
            continue
        c = int(np.floor(up))
        r = int(np.floor(vp))
        if c == cols - 1 and up <= cols - 1 + _EPS:
            c = cols - 2
        elif c == -1 and up >= -_EPS:
            c = 0
        if r == rows - 1 and vp <= rows - 1 + _EPS:
            r = rows - 2
        elif r == -1 and vp >= -_EPS:
            r = 0
        if c < 0 or r < 0 or c > cols - 2 or r > rows - 2:
            continue
        z00, z10, z01, z11 = z[r, c], z[r, c + 1], z[r + 1, c], z[r + 1, c + 1]
        if np.isnan(z00) or np.isnan(z10) or np.isnan(z01) or np.isnan(z11):
            continue
        a = up - c
        b = vp - r
        out[p] = z00 + (z10 - z00) * a + (z01 - z00) * b + (z00 - z10 - z01 + z11) * a * b
        ok[p] = True
    return out, ok
