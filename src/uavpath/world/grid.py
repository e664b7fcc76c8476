"""Grid: a boolean occupancy raster with its georeference and safety margin.

Cell convention: a cell is ``(x, y)``, ``x`` the column and ``y`` the row of
``occupied[y, x]``. On grids made from OSM files row 0 is the southern edge, so the grid is
north-up when drawn with ``origin="lower"``. On Moving AI grids row 0 is the file's first map
line and there is no georeference.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pyproj
import shapely
from scipy import ndimage

from ..errors import MapError, ParameterError, ResourceError
from .obstacles import Obstacles

__all__ = [
    "GeoRef",
    "Grid",
    "DeferredClearance",
    "MAX_CELLS",
    "inflate",
    "inflate_squares",
    "clearance_map",
    "parse_length",
    "make_georef",
    "utm_crs_for",
    "available_memory",
    "check_memory",
    "PEAK_BYTES_PER_CELL",
]

#: Largest grid we build (cells). Bigger boxes are refused before any memory is taken.
MAX_CELLS = 400_000_000

#: Peak memory of building a grid, bytes per cell, for the memory check made before any
#: layer is allocated. Measured with /proc/self/status VmHWM (minus the resident size before
#: the call) on the sample city: OSM at 1 m, 0.5 m and 0.35 m cells (4.9 M to 40 M cells)
#: 38.8, 37.8 and 37.3 B/cell, at 2e-6 deg (200 M cells, margin in cells) 35.7; a Moving AI
#: .map of 20 M cells 36-37; an .npz re-rasterized for a new margin 42-45 (loading included).
#: The peak is the distance transform of the clearance layer (float64 distances and int32
#: feature indices) beside the occupancy, footprint and margin masks. 40 covers the builds
#: from vectors and rasters; the .npz figure below is for reading a saved grid as it is.
PEAK_BYTES_PER_CELL = 40
#: Peak of reading a saved ``.npz`` grid as it is (13.0 B/cell measured at 19.6 M cells:
#: the compressed layers, their decoded copies and the grid's own read-only copies).
NPZ_BYTES_PER_CELL = 16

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
        """The inverse of :meth:`to_dict`, checked: a saved file may have been damaged.

        Raises
        ------
        MapError
            Not an object, an unknown kind, a cell that is not a finite number > 0, an origin
            that is not two finite numbers, a bbox that is not W, S, E, N degrees, or (metric
            grids) a CRS that PROJ does not know as a projected one.
        """
        if not isinstance(d, dict):
            raise MapError(f"georeference must be a JSON object, got a {type(d).__name__}")
        kind = d.get("kind")
        if kind not in ("metric", "degree", "none"):
            raise MapError(f"georeference kind {kind!r}: must be metric, degree or none")
        cell = _finite(d.get("cell"), "georeference cell", 1)[0]
        if not cell > 0:
            raise MapError(f"georeference cell must be > 0, got {cell!r}")
        origin = _finite(d.get("origin", (0.0, 0.0)), "georeference origin", 2)
        bbox = d.get("bbox")
        if bbox is not None:
            bbox = _finite(bbox, "georeference bbox", 4)
            w, s, e, n = bbox
            if not (-180 <= w <= e <= 180 and -90 <= s <= n <= 90):
                raise MapError(f"georeference bbox {list(bbox)} is not W < E, S < N in degrees")
        crs = d.get("crs")
        if kind == "metric":
            try:
                ok = isinstance(crs, str) and pyproj.CRS.from_user_input(crs).is_projected
            except pyproj.exceptions.CRSError:
                ok = False
            if not ok:
                raise MapError(f"georeference CRS {crs!r} is not a projected CRS PROJ knows")
        elif crs is not None and not isinstance(crs, str):
            raise MapError(f"georeference CRS must be a string or null, got {crs!r}")
        return cls(kind=kind, cell=cell, origin=tuple(origin), crs=crs, bbox=bbox)


def _finite(value, what: str, n: int) -> tuple[float, ...]:
    """``n`` finite floats from a number (``n == 1``) or a list of ``n`` numbers."""
    items = [value] if n == 1 else value
    if (
        not isinstance(items, list | tuple)
        or len(items) != n
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in items)
        or not all(math.isfinite(v) for v in items)
    ):
        want = "a finite number" if n == 1 else f"{n} finite numbers"
        raise MapError(f"{what} must be {want}, got {value!r}")
    return tuple(float(v) for v in items)


_CLEARANCE_LOCK = threading.Lock()


class DeferredClearance:
    """A :attr:`Grid.clearance` layer to be computed on its first read: the distance
    transform of the grid's ``buildings`` with ``sampling`` (row and column spacing; see
    :func:`clearance_map`).

    The layer is exact and the same as when given as an array; deferring it saves its
    distance transform (0.5 s and the build's peak memory on the dense city) wherever no one
    reads it, as a plan does not (saving a grid does).
    """

    def __init__(self, sampling: tuple[float, float] = (1.0, 1.0)):
        self.sampling = (float(sampling[0]), float(sampling[1]))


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
        Read-only. Given as a :class:`DeferredClearance`, it is computed on first read.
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
    cost : ndarray of float64, shape (height, width), or None
        Cost factor per cell (finite, >= 1): a step between 8-neighbours ``a -> b`` costs its
        length (1 or sqrt 2) times ``(c_a + c_b) / 2`` (scikit-image ``MCP_Geometric``'s
        rule), so every planner finds the least-cost path instead of the shortest.
        Obstacles stay in ``occupied``. None (the default): every factor is 1. Read-only; set
        it with :meth:`with_cost`.
    data_bbox : (W, S, E, N) or None
        The lon/lat box (degrees) in which the map file has data: beyond it buildings are
        unknown, not absent, although the grid's cells there are free (a ``bbox`` larger
        than the data). Set for grids built from OSM files (the file's header box, else the
        extent of its buildings) and kept by ``.npz`` files; None when not recorded (a
        Moving AI map, a grid made in code or saved by an older uavpath).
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
    cost: np.ndarray | None = None
    data_bbox: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        shape = None
        deferred = self.__dict__.get("clearance")
        if isinstance(deferred, DeferredClearance):
            # kept aside; __getattr__ computes the layer when it is first read
            object.__delattr__(self, "clearance")
            object.__setattr__(self, "_deferred_clearance", deferred)
        for name, kind, dtype in _LAYERS:
            if name == "clearance" and isinstance(deferred, DeferredClearance):
                continue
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
        if self.cost is not None:
            object.__setattr__(self, "cost", _cost_layer(self.cost, self.occupied.shape))

    def __getattr__(self, name: str):
        # Only called when normal lookup fails: a deferred clearance layer not yet computed.
        d = self.__dict__.get("_deferred_clearance") if name == "clearance" else None
        if d is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        with _CLEARANCE_LOCK:  # two threads reading it first compute it once
            a = self.__dict__.get("clearance")
            if a is None:
                a = clearance_map(self.buildings, *d.sampling)
                a.setflags(write=False)
                object.__setattr__(self, "clearance", a)
        return a

    def replace(self, **changes) -> Grid:
        """This grid with some fields changed (``dataclasses.replace``). A deferred clearance
        layer stays deferred, read or not, so it always follows the new grid's buildings."""
        d = self.__dict__.get("_deferred_clearance")
        if "clearance" not in changes and d is not None:
            changes["clearance"] = d
        return dataclasses.replace(self, **changes)

    def with_cost(self, cost) -> Grid:
        """This grid with the cost layer ``cost`` (None removes it).

        Parameters
        ----------
        cost : array-like of float, shape (height, width), or None
            Cost factor per cell, finite and >= 1 (cells that are occupied too: their value
            is never used, but must still be valid).

        Raises
        ------
        ParameterError
            Wrong shape or type, a NaN or infinite factor, or one below 1.
        """
        return self.replace(cost=cost)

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
                **({} if self.cost is None else {"cost": self.cost}),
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
                            "data_bbox": self.data_bbox,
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

        Raises
        ------
        MapError
            The file is not a saved grid (empty, random bytes, another archive), or one of
            its parts is damaged (a layer, the georeference, the metadata, the footprints);
            the message names the file. ParameterError when the grid would not fit in the
            memory available (:func:`check_memory`).
        """
        import json
        import zipfile
        import zlib

        named = isinstance(path, str | os.PathLike)
        what = f"grid file {path}" if named else "grid data"
        if not _looks_like_npz(path):
            raise MapError(f"cannot read {what}: not an .npz archive (empty or another format)")
        try:
            with np.load(path, allow_pickle=False) as z:
                shape = _npz_shape(z, "occupied")
                if shape is not None and len(shape) == 2:
                    check_memory(
                        shape[0] * shape[1],
                        f"the {shape[1]} x {shape[0]} grid of {path if named else 'the data'}",
                        "use a smaller grid",
                        NPZ_BYTES_PER_CELL,
                    )
                occ = z["occupied"].astype(bool)
                bld = z["buildings"].astype(bool) if "buildings" in z else occ.copy()
                if occ.ndim != 2 or bld.shape != occ.shape:
                    raise MapError("inconsistent layers")
                clr = z["clearance"] if "clearance" in z else clearance_map(bld, 1.0, 1.0)
                geo = GeoRef.from_dict(json.loads(str(z["georef"])))
                info = json.loads(str(z["info"])) if "info" in z else {}
                if not isinstance(info, dict) or not isinstance(info.get("meta", {}), dict):
                    raise MapError("its info must be a JSON object with a meta object")
                margin_m = info.get("margin_m")
                fields = (
                    float(info.get("margin_cells", 0.0)),
                    int(info.get("n_buildings", 0)),
                    str(info.get("clearance_unit", "cells")),
                    dict(info.get("meta", {})),
                    None if margin_m is None else float(margin_m),
                    str(info.get("raster", "raster")),
                )
                if fields[2] not in ("cells", "m"):
                    raise MapError(f"clearance unit {fields[2]!r}: must be cells or m")
                margins = [fields[0]] + ([] if fields[4] is None else [fields[4]])
                if not all(math.isfinite(v) and v >= 0 for v in margins):
                    raise MapError("its margin must be a finite number >= 0")
                obstacles = Obstacles.from_arrays(z) if "obstacle_wkb" in z else None
                cost = z["cost"] if "cost" in z else None
                data_bbox = info.get("data_bbox")
                if data_bbox is not None:
                    data_bbox = _finite(data_bbox, "data bbox", 4)
                    w, s, e, n = data_bbox
                    if not (-180 <= w <= e <= 180 and -90 <= s <= n <= 90):
                        raise MapError(f"data bbox {list(data_bbox)} is not W, S, E, N degrees")
        except ParameterError:
            raise
        except (
            OSError,
            EOFError,
            KeyError,
            ValueError,  # MapError too
            TypeError,
            IndexError,
            zipfile.BadZipFile,
            zlib.error,
            json.JSONDecodeError,
            shapely.errors.GEOSException,
        ) as e:
            if isinstance(e, ResourceError):  # too big for this machine: not a broken file
                raise
            why = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
            raise MapError(f"cannot read {what}: {why}") from None
        try:
            return cls(occ, bld, clr, geo, *fields, obstacles, cost, data_bbox=data_bbox)
        except ParameterError as e:  # a layer of the wrong shape or type: the file is bad
            raise MapError(f"{what} is not a valid grid: {e}") from None


#: Largest cost factor a grid takes: a path's cost then stays far below float64's range
#: (1e9 times the 4e8 cells of the largest grid is 4e17), and risk stays a finite number.
MAX_COST_FACTOR = 1e9


def _cost_layer(cost, shape: tuple[int, int]) -> np.ndarray:
    """``cost`` checked and copied as a read-only float64 layer of ``shape``."""
    if isinstance(cost, np.ma.MaskedArray):
        raise ParameterError(
            "a cost layer must be a plain array: a masked array's mask has no meaning here"
        )
    if not isinstance(cost, np.ndarray):
        try:
            cost = np.asarray(cost)
        except (TypeError, ValueError):
            raise ParameterError("a cost layer must be an array of floats") from None
    if cost.dtype.kind not in "fiu":
        raise ParameterError(f"a cost layer must be an array of numbers, got {cost.dtype}")
    if cost.shape != tuple(shape):
        raise ParameterError(
            f"the cost layer has shape {cost.shape}, the grid {tuple(shape)}: they must match"
        )
    c = np.array(cost, dtype=np.float64, order="C", copy=True)
    bad = ~np.isfinite(c)
    if bad.any():
        y, x = np.argwhere(bad)[0]
        raise ParameterError(
            f"the cost layer has {int(bad.sum())} non-finite factors, e.g. at cell ({x}, {y})"
        )
    low = c < 1.0
    if low.any():
        y, x = np.argwhere(low)[0]
        raise ParameterError(
            f"cost factors must be >= 1 (a step never costs less than its length); "
            f"{int(low.sum())} are below, e.g. {float(c[y, x])!r} at cell ({x}, {y})"
        )
    high = c > MAX_COST_FACTOR
    if high.any():
        y, x = np.argwhere(high)[0]
        raise ParameterError(
            f"cost factors must be at most {MAX_COST_FACTOR:g}; {int(high.sum())} are above, "
            f"e.g. {c[y, x]:g} at cell ({x}, {y}) (lower the scale or the weight)"
        )
    c.setflags(write=False)
    return c


def _looks_like_npz(path) -> bool:
    """Whether the file (a path or a seekable binary file object) starts as a zip archive
    does (``PK``): numpy would take any other bytes for a pickle (and refuse it with a long
    message), or fail on an empty file with an EOFError."""
    try:
        if hasattr(path, "read"):
            at = path.tell()
            head = path.read(2)
            path.seek(at)
            return head == b"PK"
        with open(path, "rb") as f:
            return f.read(2) == b"PK"
    except (OSError, AttributeError, ValueError):
        return True  # let np.load name the failure (a directory, no permission)


def _npz_shape(z, key: str) -> tuple[int, ...] | None:
    """The shape of array ``key`` of an open ``.npz``, from its header, before it is read
    (None when the header cannot be read: loading it then names the fault)."""
    try:
        with z.zip.open(f"{key}.npy") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape = np.lib.format.read_array_header_1_0(f)[0]
            elif version == (2, 0):
                shape = np.lib.format.read_array_header_2_0(f)[0]
            else:
                return None
    except (KeyError, ValueError, OSError, EOFError):
        return None
    return tuple(int(v) for v in shape)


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
        width = _cells_along(e - w, cell)
        height = _cells_along(n - s, cell)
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
        width = _cells_along(float(np.max(px)) - x0, cell)
        height = _cells_along(float(np.max(py)) - y0, cell)
        geo = GeoRef("metric", float(cell), (x0, y0), crs.to_string(), tuple(bbox))
    width, height = max(width, 1), max(height, 1)
    if width * height > MAX_CELLS:
        raise ParameterError(
            f"grid of {_count(width)} x {_count(height)} = {_count(width * height)} cells "
            f"exceeds the limit of {MAX_CELLS:,}; use a larger cell or a smaller box"
        )
    return geo, int(width), int(height)


def _cells_along(span: float, cell: float) -> int | float:
    """Cells that cover ``span`` (``ceil(span / cell - 1e-9)``); past 1e15 the float quotient,
    which may be inf: such a grid is refused, and its count is not worth an exact integer
    of hundreds of digits (``--cell 1e-300deg``)."""
    q = span / cell - 1e-9
    return math.ceil(q) if q < 1e15 else q


def _count(n: float) -> str:
    """A cell count for a message: ``1,234,567``, or ``4e+298`` when it is absurd."""
    return f"{int(n):,}" if n < 1e15 else f"{n:.3g}"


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


def _proc_kib(path: str, key: str) -> int | None:
    """The ``key:  N kB`` figure of a /proc file, bytes; None where there is none."""
    try:
        with open(path, encoding="ascii") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def available_memory() -> int | None:
    """Bytes this process can still take, the least of what is known; None if nothing is.

    The machine's ``MemAvailable`` (free memory plus the caches the kernel can drop; else
    the free pages of ``sysconf``), the address space left under ``ulimit -v`` (the soft
    ``RLIMIT_AS`` less this process's virtual size), and the room left under a cgroup v2
    memory limit (a container's).
    """
    known = []
    avail = _proc_kib("/proc/meminfo", "MemAvailable")
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    if avail is not None and avail > 0:
        known.append(avail)
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        size = _proc_kib("/proc/self/status", "VmSize")
        if soft != resource.RLIM_INFINITY and size is not None:
            known.append(max(soft - size, 0))
    except (ImportError, OSError, ValueError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as f:
            limit = f.read().strip()
        with open("/sys/fs/cgroup/memory.current", encoding="ascii") as f:
            current = int(f.read().strip())
        if limit != "max":
            known.append(max(int(limit) - current, 0))
    except (OSError, ValueError):
        pass
    return min(known) if known else None


def _gb(n: float) -> str:
    """Bytes for a message: ``12.1 GB``, ``741 MB``, ``767 kB``."""
    if n >= 1e9:
        return f"{n / 1e9:.1f} GB"
    return f"{n / 1e6:.0f} MB" if n >= 1e6 else f"{n / 1e3:.0f} kB"


def check_memory(cells: float, what: str, hint: str, per_cell: float = PEAK_BYTES_PER_CELL):
    """Refuse, before anything is allocated, a grid whose build would not fit in memory.

    Parameters
    ----------
    cells : float
        Cells of the grid to build.
    what : str
        The grid, for the message (``"a grid of 400 x 200 cells"``).
    hint : str
        What the user can do instead (``"use a larger cell or a smaller box"``).
    per_cell : float
        Peak bytes per cell of the build (:data:`PEAK_BYTES_PER_CELL`).

    Raises
    ------
    ResourceError
        The estimated peak, ``cells * per_cell`` bytes, exceeds :func:`available_memory`.
    """
    need = float(cells) * per_cell
    free = available_memory()
    if free is not None and need > free:
        raise ResourceError(
            f"{what} needs about {_gb(need)} of memory at its peak ({per_cell:g} bytes per "
            f"cell), more than the {_gb(free)} available; {hint}"
        )
