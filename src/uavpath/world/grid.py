"""Grid: a boolean occupancy raster with its georeference and safety margin.

Cell convention: a cell is ``(x, y)``, ``x`` the column and ``y`` the row of
``occupied[y, x]``. On grids made from OSM files row 0 is the southern edge, so the grid is
north-up when drawn with ``origin="lower"``. On Moving AI grids row 0 is the file's first map
line and there is no georeference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pyproj
import shapely
from scipy import ndimage

from ..errors import MapError, ParameterError
from .obstacles import Obstacles

__all__ = [
    "GeoRef",
    "Grid",
    "MAX_CELLS",
    "inflate",
    "inflate_squares",
    "clearance_map",
    "parse_length",
    "make_georef",
    "utm_crs_for",
]

#: Largest grid we build (cells). Bigger boxes are refused before any memory is taken.
MAX_CELLS = 400_000_000

_GEOD = pyproj.Geod(ellps="WGS84")

#: Grid layers: name, the dtype kinds accepted, the dtype stored. Occupancy must already be
#: bool, not guessed from integers: ``~occupied`` (the free cells, as ``nearest_free`` and the
#: component labelling take them) is bitwise on integers, where ~0 and ~1 are both nonzero.
_LAYERS = (
    ("occupied", "b", np.bool_),
    ("buildings", "b", np.bool_),
    ("clearance", "f", np.float32),
)
_KIND_NAMES = {"b": "bool", "f": "floats"}


def utm_crs_for(lon: float, lat: float) -> pyproj.CRS:
    """The UTM zone CRS (WGS 84) that contains ``(lon, lat)``."""
    zone = int(math.floor((lon + 180.0) / 6.0)) % 60 + 1
    epsg = (32600 if lat >= 0 else 32700) + zone
    return pyproj.CRS.from_epsg(epsg)


@dataclass(frozen=True)
class GeoRef:
    """Where a grid lies on the Earth.

    Attributes
    ----------
    kind : {"metric", "degree", "none"}
        ``metric``: square cells of ``cell`` metres in the projected CRS ``crs`` (a UTM zone);
        ``degree``: cells of ``cell`` degrees of lon and lat, as in the paper;
        ``none``: an abstract grid (Moving AI), one cell is ``cell`` metres (default 1).
    cell : float
        Cell size, metres (``metric``, ``none``) or degrees (``degree``).
    origin : (float, float)
        Lower-left corner of cell (0, 0): projected metres (``metric``) or lon/lat degrees
        (``degree``); (0, 0) for ``none``.
    crs : str or None
        ``EPSG:326xx`` for ``metric`` grids.
    bbox : (W, S, E, N) or None
        The lon/lat box the grid was laid over.
    """

    kind: str
    cell: float
    origin: tuple[float, float] = (0.0, 0.0)
    crs: str | None = None
    bbox: tuple[float, float, float, float] | None = None

    @cached_property
    def _to_lonlat(self) -> pyproj.Transformer:
        return pyproj.Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)

    @cached_property
    def _from_lonlat(self) -> pyproj.Transformer:
        return pyproj.Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)

    @property
    def metric_crs(self) -> str:
        """The projected CRS in which distances are measured, metres: the grid's own UTM zone
        on metric grids, the UTM zone of the box centre on degree grids."""
        if self.kind == "metric":
            return self.crs
        if self.kind == "degree":
            w, s, e, n = self.bbox if self.bbox else (*self.origin, *self.origin)
            return utm_crs_for(0.5 * (w + e), 0.5 * (s + n)).to_string()
        raise MapError("this grid has no georeference (a Moving AI or bare grid)")

    @cached_property
    def _from_metric_lonlat(self) -> pyproj.Transformer:
        return pyproj.Transformer.from_crs("EPSG:4326", self.metric_crs, always_xy=True)

    @property
    def unit(self) -> str:
        return "deg" if self.kind == "degree" else "m"

    def lonlat_to_native(self, lon, lat):
        """Lon/lat degrees -> the grid's native plane (metres or degrees)."""
        lon = np.asarray(lon, dtype=float)
        lat = np.asarray(lat, dtype=float)
        if self.kind == "metric":
            return self._from_lonlat.transform(lon, lat)
        if self.kind == "degree":
            return lon, lat
        raise MapError("this grid has no georeference (a Moving AI or bare grid)")

    def native_to_cellf(self, u, v):
        """Native plane -> continuous cell coordinates (cell (x, y) spans [x, x+1))."""
        return (
            (np.asarray(u, float) - self.origin[0]) / self.cell,
            (np.asarray(v, float) - self.origin[1]) / self.cell,
        )

    def lonlat_to_cell(self, lon, lat):
        """Lon/lat degrees -> integer cells ``(x, y)`` that contain them (floor)."""
        u, v = self.lonlat_to_native(lon, lat)
        fx, fy = self.native_to_cellf(u, v)
        return np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)

    def cell_to_lonlat(self, x, y):
        """Cell ``(x, y)`` (integer or fractional) -> lon/lat of the cell centre, degrees."""
        u = self.origin[0] + (np.asarray(x, float) + 0.5) * self.cell
        v = self.origin[1] + (np.asarray(y, float) + 0.5) * self.cell
        if self.kind == "metric":
            return self._to_lonlat.transform(u, v)
        if self.kind == "degree":
            return u, v
        raise MapError("this grid has no georeference (a Moving AI or bare grid)")

    @property
    def cell_size_m(self) -> tuple[float, float]:
        """(width, height) of one cell in metres (approximate on degree grids)."""
        if self.kind != "degree":
            return (self.cell, self.cell)
        lat = 0.5 * (self.bbox[1] + self.bbox[3]) if self.bbox else self.origin[1]
        _, _, dx = _GEOD.inv(0.0, lat, self.cell, lat)
        _, _, dy = _GEOD.inv(0.0, lat - self.cell / 2, 0.0, lat + self.cell / 2)
        return (dx, dy)

    def polyline_length_m(self, cells: np.ndarray) -> float:
        """Ground length, metres, of the polyline through the centres of ``cells`` (N x 2)."""
        cells = np.asarray(cells, float)
        if len(cells) < 2:
            return 0.0
        if self.kind == "degree" or self.kind == "metric":
            lon, lat = self.cell_to_lonlat(cells[:, 0], cells[:, 1])
            if self.kind == "degree":
                return float(_GEOD.line_length(lon, lat))
        d = np.diff(cells, axis=0) * self.cell
        return float(np.hypot(d[:, 0], d[:, 1]).sum())

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "cell": self.cell,
            "origin": list(self.origin),
            "crs": self.crs,
            "bbox": list(self.bbox) if self.bbox else None,
        }

    @classmethod
    def from_dict(cls, d: dict) -> GeoRef:
        bbox = d.get("bbox")
        return cls(
            kind=d["kind"],
            cell=float(d["cell"]),
            origin=tuple(float(v) for v in d.get("origin", (0.0, 0.0))),
            crs=d.get("crs"),
            bbox=tuple(float(v) for v in bbox) if bbox else None,
        )


@dataclass(frozen=True, eq=False)
class Grid:
    """A safe occupancy grid.

    Attributes
    ----------
    The three layers are copied when the grid is made and the copies are read-only, so a
    grid never changes under a planner and the caller's arrays stay as they were (writable,
    theirs to reuse). A layer of the wrong type or shape raises
    :class:`~uavpath.errors.ParameterError`.

    Attributes
    ----------
    occupied : ndarray of bool, shape (height, width)
        True where the UAV may not be: building cells and the safety margin around them.
        Indexed ``occupied[y, x]``. Read-only.
    buildings : ndarray of bool, shape (height, width)
        The raw footprint layer (obstacles before the margin). Read-only.
    clearance : ndarray of float32, shape (height, width)
        Distance from each cell centre to the nearest building cell centre, in cells
        (metres if ``clearance_unit == "m"``); 0 on building cells, ``inf`` when there is
        no building at all. Any floating-point array is accepted and stored as float32.
        Read-only.
    georef : GeoRef
    margin_cells : float
        The margin in cells: the radius applied between cell centres for a margin given in
        cells (the paper's meaning), else ``margin_m`` over the smaller cell side.
    n_buildings : int
        Footprints (and no-fly zones) that cover at least one cell under the raster rule.
    clearance_unit : {"cells", "m"}
    meta : dict
        Where the grid came from and what was read (``source``, ``buildings_in_file``, ...).
    margin_m : float or None
        The margin in metres from the footprint edge, when it was given in metres: every point
        of every free cell is at least this far from every obstacle polygon. None for a margin
        in cells, which guarantees nothing in metres.
    raster : {"conservative", "centre", "raster"}
        The rule that put footprints on cells (see :mod:`uavpath.world.raster`); ``raster``
        for a grid read from a raster file (Moving AI).
    obstacles : Obstacles or None
        The vector polygons behind the occupancy, for checking missions; None when the grid
        comes from a raster file.
    """

    occupied: np.ndarray
    buildings: np.ndarray
    clearance: np.ndarray
    georef: GeoRef
    margin_cells: float = 0.0
    n_buildings: int = 0
    clearance_unit: str = "cells"
    meta: dict = field(default_factory=dict)
    margin_m: float | None = None
    raster: str = "raster"
    obstacles: Obstacles | None = None

    def __post_init__(self) -> None:
        shape = None
        for name, kind, dtype in _LAYERS:
            a = getattr(self, name)
            want = f"Grid.{name} must be a numpy array of {_KIND_NAMES[kind]}"
            if not isinstance(a, np.ndarray):
                raise ParameterError(f"{want}, got {type(a).__name__}")
            if a.dtype.kind not in kind:
                raise ParameterError(f"{want}, got an array of {a.dtype}")
            if a.ndim != 2:
                raise ParameterError(
                    f"Grid.{name} must be 2-D (height, width), got shape {a.shape}"
                )
            if shape is None:
                shape = a.shape
            elif a.shape != shape:
                raise ParameterError(
                    f"Grid.{name} has shape {a.shape}, but occupied has {shape}: every layer "
                    "must have the same shape"
                )
            # A copy of our own, so a caller who later writes to (or reuses) the array cannot
            # change the grid; C order, the layout the search kernels are written for.
            a = np.array(a, dtype=dtype, order="C", copy=True)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def height(self) -> int:
        return self.occupied.shape[0]

    @property
    def width(self) -> int:
        return self.occupied.shape[1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    @property
    def occupied_fraction(self) -> float:
        return float(self.occupied.mean()) if self.occupied.size else 0.0

    def in_bounds(self, x: int, y: int) -> bool:
        return 0 <= x < self.width and 0 <= y < self.height

    def nearest_free(self, x: int, y: int) -> tuple[int, int] | None:
        """The free cell nearest (Euclidean, in cells) to ``(x, y)``; None if none is free."""
        free = ~self.occupied
        if not free.any():
            return None
        x = min(max(int(x), 0), self.width - 1)
        y = min(max(int(y), 0), self.height - 1)
        if free[y, x]:
            return (x, y)
        r = 1
        while r <= max(self.width, self.height):
            y0, y1 = max(0, y - r), min(self.height, y + r + 1)
            x0, x1 = max(0, x - r), min(self.width, x + r + 1)
            ys, xs = np.nonzero(free[y0:y1, x0:x1])
            if len(xs):
                d2 = (xs + x0 - x) ** 2 + (ys + y0 - y) ** 2
                k = int(np.lexsort((xs, ys, d2))[0])
                # A cell found in the square of radius r can still be farther than one
                # just outside it; widen once to the circle that contains the best hit.
                best = math.isqrt(int(d2[k])) + 1
                if best > r:
                    r = best
                    continue
                return (int(xs[k] + x0), int(ys[k] + y0))
            r *= 2
        return None

    def save(self, path) -> None:
        """Write the grid to ``.npz``: its layers, georeference, margin, metadata and vectors.

        Parameters
        ----------
        path : str, path-like or binary file object
            A path is written atomically (a temporary file, then a rename); a file object
            (``io.BytesIO``, say) is written in place and left open.
        """
        import json

        from ..io import atomic_write

        vectors = self.obstacles.to_arrays() if self.obstacles is not None else {}

        def _write(f):
            np.savez_compressed(
                f,
                **vectors,
                occupied=self.occupied,
                buildings=self.buildings,
                clearance=self.clearance,
                georef=np.array(json.dumps(self.georef.to_dict())),
                info=np.array(
                    json.dumps(
                        {
                            "margin_cells": self.margin_cells,
                            "n_buildings": self.n_buildings,
                            "clearance_unit": self.clearance_unit,
                            "meta": self.meta,
                            "margin_m": self.margin_m,
                            "raster": self.raster,
                        }
                    )
                ),
            )

        if hasattr(path, "write"):
            _write(path)
        else:
            atomic_write(path, _write, binary=True)

    @classmethod
    def load(cls, path) -> Grid:
        """Read a grid written by :meth:`save` (a path or a binary file object).

        Layers an older file lacks are rebuilt: ``buildings`` as ``occupied``, ``clearance``
        as the distance in cells to the nearest building cell.
        """
        import json
        import os
        import zipfile

        what = f"grid file {path}" if isinstance(path, str | os.PathLike) else "grid data"
        try:
            with np.load(path, allow_pickle=False) as z:
                occ = z["occupied"].astype(bool)
                bld = z["buildings"].astype(bool) if "buildings" in z else occ.copy()
                clr = z["clearance"] if "clearance" in z else clearance_map(bld, 1.0, 1.0)
                geo = GeoRef.from_dict(json.loads(str(z["georef"])))
                info = json.loads(str(z["info"])) if "info" in z else {}
                obstacles = Obstacles.from_arrays(z) if "obstacle_wkb" in z else None
        except (
            OSError,
            KeyError,
            ValueError,
            TypeError,
            zipfile.BadZipFile,
            json.JSONDecodeError,
            shapely.errors.GEOSException,
        ) as e:
            raise MapError(f"cannot read {what}: {e}") from None
        if occ.ndim != 2 or bld.shape != occ.shape:
            raise MapError(f"{what} has inconsistent layers")
        try:
            return cls(
                occ,
                bld,
                clr,
                geo,
                float(info.get("margin_cells", 0.0)),
                int(info.get("n_buildings", 0)),
                info.get("clearance_unit", "cells"),
                info.get("meta", {}),
                info.get("margin_m"),
                info.get("raster", "raster"),
                obstacles,
            )
        except ParameterError as e:  # a layer of the wrong shape or type: the file is bad
            raise MapError(f"{what} is not a valid grid: {e}") from None


def parse_length(text: str | float, *, what: str, allow: tuple[str, ...]) -> tuple[float, str]:
    """Parse ``"5m"``, ``"1e-4deg"``, ``"2"`` (cells) into ``(value, unit)``.

    ``allow`` lists the accepted units among ``"m"``, ``"deg"``, ``"cells"``; a bare number
    takes the last unit in ``allow``.
    """
    if isinstance(text, int | float):
        value, unit = float(text), allow[-1]
    else:
        s = str(text).strip().lower()
        unit = allow[-1]
        for suffix, u in (("deg", "deg"), ("cells", "cells"), ("cell", "cells"), ("m", "m")):
            if s.endswith(suffix):
                s, unit = s[: -len(suffix)].strip(), u
                break
        try:
            value = float(s)
        except ValueError:
            raise ParameterError(
                f"{what} {text!r} is not a number with a unit ({', '.join(allow)})"
            ) from None
    if unit not in allow:
        raise ParameterError(f"{what} {text!r}: unit must be one of {', '.join(allow)}")
    if not math.isfinite(value):
        raise ParameterError(f"{what} {text!r} must be finite")
    return value, unit


def make_georef(
    bbox: tuple[float, float, float, float], cell: float, unit: str
) -> tuple[GeoRef, int, int]:
    """Lay a grid over a lon/lat box; return the georeference, width and height.

    ``unit="deg"``: the paper's grid, cell (x, y) spans lon [W + x c, W + (x+1) c) and
    lat [S + y c, S + (y+1) c), width = ceil((E - W) / c - 1e-9), likewise height.
    ``unit="m"``: square cells in the UTM zone of the box centre, covering the projected box.
    """
    w, s, e, n = bbox
    if not cell > 0:
        raise ParameterError(f"cell size must be > 0, got {cell}")
    if unit == "deg":
        width = math.ceil((e - w) / cell - 1e-9)
        height = math.ceil((n - s) / cell - 1e-9)
        geo = GeoRef("degree", float(cell), (float(w), float(s)), None, tuple(bbox))
    else:
        crs = utm_crs_for(0.5 * (w + e), 0.5 * (s + n))
        tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        # The box's edges are curves in UTM: densify them so the grid covers the whole box.
        t = np.linspace(0.0, 1.0, 33)
        lon = np.concatenate(
            [w + (e - w) * t, np.full_like(t, e), e - (e - w) * t, np.full_like(t, w)]
        )
        lat = np.concatenate(
            [np.full_like(t, s), s + (n - s) * t, np.full_like(t, n), n - (n - s) * t]
        )
        px, py = tr.transform(lon, lat)
        x0, y0 = float(np.min(px)), float(np.min(py))
        width = math.ceil((float(np.max(px)) - x0) / cell - 1e-9)
        height = math.ceil((float(np.max(py)) - y0) / cell - 1e-9)
        geo = GeoRef("metric", float(cell), (x0, y0), crs.to_string(), tuple(bbox))
    width, height = max(width, 1), max(height, 1)
    if width * height > MAX_CELLS:
        raise ParameterError(
            f"grid of {width} x {height} = {width * height:,} cells exceeds the limit of "
            f"{MAX_CELLS:,}; use a larger cell or a smaller box"
        )
    return geo, width, height


def clearance_map(buildings: np.ndarray, sy: float, sx: float) -> np.ndarray:
    """Distance from each cell centre to the nearest building cell's centre, in the units of
    the sampling ``(sy, sx)`` (row and column spacing); inf everywhere without buildings."""
    if not buildings.any():
        return np.full(buildings.shape, np.inf, dtype=np.float32)
    return ndimage.distance_transform_edt(~buildings, sampling=(sy, sx)).astype(np.float32)


def inflate(
    buildings: np.ndarray, margin: float, sampling: tuple[float, float] = (1.0, 1.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Grow obstacles by a Euclidean safety margin.

    Parameters
    ----------
    buildings : bool array [height, width]
    margin : float
        Radius in the units of ``sampling`` (cells by default). A cell whose centre is at
        distance <= margin from a building cell's centre becomes occupied; margin 1 cell
        therefore adds the 4 orthogonal neighbours (the paper's "1 unit").
    sampling : (row spacing, column spacing)

    Returns
    -------
    occupied, clearance
    """
    if margin < 0:
        raise ParameterError(f"margin must be >= 0, got {margin}")
    clearance = clearance_map(buildings, *sampling)
    # A small tolerance so that a margin of exactly 1 cell catches cells at distance 1.0.
    occupied = buildings | (clearance <= margin * (1 + 1e-9))
    return occupied, clearance


def inflate_squares(
    buildings: np.ndarray, margin: float, sampling: tuple[float, float] = (1.0, 1.0)
) -> np.ndarray:
    """Grow raster obstacles by a margin measured between cell squares, not centres.

    For a grid that has lost its vectors (a Moving AI map, an ``.npz`` without footprints),
    each obstacle cell is taken as its whole square: a cell is occupied when any point of its
    square is within ``margin`` of an obstacle square. Two squares ``dx, dy`` cells apart are
    ``hypot(max(|dx| - 1, 0) sx, max(|dy| - 1, 0) sy)`` apart.

    Parameters
    ----------
    buildings : bool array [height, width]
    margin : float
        Radius in the units of ``sampling`` (metres per cell).
    sampling : (row spacing, column spacing)
    """
    if not margin >= 0:
        raise ParameterError(f"margin must be >= 0, got {margin}")
    sy, sx = sampling
    ry = int(math.floor(margin / sy)) + 1
    rx = int(math.floor(margin / sx)) + 1
    dy, dx = np.mgrid[-ry : ry + 1, -rx : rx + 1]
    gap = np.hypot(np.maximum(np.abs(dx) - 1, 0) * sx, np.maximum(np.abs(dy) - 1, 0) * sy)
    # A free cell exactly at the margin keeps the guarantee (distance >= margin).
    structure = gap < margin
    if not buildings.any():
        return buildings.copy()
    return ndimage.binary_dilation(buildings, structure=structure)
