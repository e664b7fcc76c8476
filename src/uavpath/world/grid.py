"""Grid: a boolean occupancy raster with its georeference and safety margin, and its
``.npz`` file format (:meth:`Grid.save`, :meth:`Grid.load`).

Cell convention: a cell is ``(x, y)``, ``x`` the column and ``y`` the row of
``occupied[y, x]``. On grids made from OSM files row 0 is the southern edge, so the grid is
north-up when drawn with ``origin="lower"``. On Moving AI grids row 0 is the file's first map
line and there is no georeference.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import threading
import zipfile
import zlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import shapely

from ..errors import MapError, ParameterError
from .georef import GeoRef, finite_numbers
from .mapoptions import MapOptions, check_file
from .morphology import clearance_map
from .obstacles import Obstacles
from .resources import NPZ_BYTES_PER_CELL, check_memory

if TYPE_CHECKING:
    from .envelope import Envelope
    from .osm import Spot
    from .terrain import Terrain

__all__ = ["Grid", "DeferredClearance", "MAX_COST_FACTOR"]

#: Grid layers: name, the dtype kinds accepted, the dtype stored. Occupancy must already be
#: bool, not guessed from integers: ``~occupied`` (the free cells, as ``nearest_free`` and the
#: component labelling take them) is bitwise on integers, where ~0 and ~1 are both nonzero.
_LAYERS = (
    ("occupied", "b", np.bool_),
    ("buildings", "b", np.bool_),
    ("clearance", "f", np.float32),
)
_KIND_NAMES = {"b": "bool", "f": "floats"}


_CLEARANCE_LOCK = threading.Lock()


def _clearance_sampling(geo: GeoRef, unit: str) -> tuple[float, float]:
    """The (row, column) spacing of a clearance layer in ``unit`` over ``geo``'s cells: the
    cell size in metres for ``"m"`` (as :func:`uavpath.world.load.load_map` makes it), one
    for ``"cells"``."""
    return geo.sampling_m if unit == "m" else (1.0, 1.0)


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
    options : MapOptions
        The options the grid was built with (:func:`~uavpath.world.load.load_map`): the
        flight altitude, the vertical clearance, the default building height, the terrain
        and its ceiling are read from here. A saved grid gives back those it was built with.
        Empty (every option None) for a grid made in code.
    terrain : Terrain or None
        The ground under the grid (``options.terrain``), read over every cell; None: flat
        ground at home's height.
    envelope : Envelope or None
        With a terrain: per cell the heights of the ground and roofs and the vertical limits
        (:mod:`uavpath.world.envelope`), from which a flight's obstacles follow. Until a
        start is known (:attr:`flight`) the occupancy is the footprints' and their margin's.
    flight : (float, float) or None
        ``(home, cruise)`` metres AMSL (the terrain's datum) once a fixed-altitude flight
        over the terrain is set (:func:`~uavpath.world.envelope.fly_at`, done by
        :class:`~uavpath.planners.Problem`): home is the ground at the start cell's centre,
        and :attr:`occupied` then holds every cell the flight may not be over at cruise.
    spots : tuple of Spot
        The map's spot heights (OSM nodes with ``ele``): without a terrain they are what
        shows that the ground is not flat (:func:`~uavpath.mission.check.check_flight`).
    risk_weight : float or None
        The weight ``w`` the cost layer carries over its unweighted factors ``c``
        (``1 + w (c - 1)``, :func:`~uavpath.world.risk.weighted`): the ``risk_weight`` it was
        loaded with, times a saved grid's own when one is loaded with another weight, or a
        weight sweep's. None when none was recorded (no cost layer, or one set in code with
        :meth:`with_cost`; :attr:`cost_weight` is then 1). Kept by ``.npz`` files (in their
        ``meta``, where files of earlier versions have it too).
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
    options: MapOptions = field(default_factory=MapOptions)
    terrain: Terrain | None = None
    envelope: Envelope | None = None
    flight: tuple[float, float] | None = None
    spots: tuple[Spot, ...] = ()
    risk_weight: float | None = None

    def __post_init__(self) -> None:
        if self.risk_weight is not None:
            object.__setattr__(self, "risk_weight", _weight(self.risk_weight, ParameterError))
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
                # a grid loaded from a file was checked for its layers as they are, not for
                # this distance transform (float64 distances, int32 indices: the build's peak)
                h, w = self.buildings.shape
                check_memory(
                    h * w,
                    f"the clearance layer of a grid of {w} x {h} cells",
                    "read it on a smaller grid, or leave it unread (no plan needs it)",
                )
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
    def cost_weight(self) -> float:
        """The weight the cost layer carries: :attr:`risk_weight`, or 1 when none is recorded."""
        return 1.0 if self.risk_weight is None else self.risk_weight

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
        """The free cell nearest (Euclidean, in cells) to ``(x, y)``; None if none is free
        (:func:`uavpath.search.nearest.nearest_free`)."""
        from ..search.nearest import nearest_free

        return nearest_free(self.occupied, x, y)

    def save(self, path) -> None:
        """Write the grid to ``.npz``: its layers, georeference, margin, metadata and vectors
        (a deferred clearance layer as a marker, see :meth:`load`).

        Parameters
        ----------
        path : str, path-like or binary file object
            A path is written atomically (a temporary file, then a rename); a file object
            (``io.BytesIO``, say) is written in place and left open.
        """
        from ..io import atomic_write

        if self.terrain is not None:
            # Its envelope comes from the DEM files and the footprints; a file holding only
            # one flight's occupancy would fly another start into the hill it was cut for.
            raise ParameterError(
                "a grid over a terrain is not saved: plan from the OSM file with the terrain",
                param="terrain",
            )
        vectors = self.obstacles.to_arrays() if self.obstacles is not None else {}
        # A deferred clearance layer stays deferred in the file, read or not, when the
        # reader can tell its sampling from the georeference and unit (load_map's layers):
        # it is recomputed exactly from the buildings, while its distance transform is one
        # uninterruptible call (tens of seconds and 4 GB on a 132 M-cell grid, where a
        # SIGTERM waited for it) and its 4 bytes a cell barely compress (413 MB of that
        # grid's 413 MB file). It is saved as an empty 0 x 0 layer: a reader of before this
        # format then refuses the file ("not a valid grid") instead of rebuilding the layer
        # in cells under a unit of metres. Any other layer is written as it is.
        deferred = self.__dict__.get("_deferred_clearance")
        if deferred is not None and deferred.sampling == _clearance_sampling(
            self.georef, self.clearance_unit
        ):
            layers = {"clearance": np.zeros((0, 0), np.float32)}
        else:
            layers = {"clearance": self.clearance}

        def _write(f):
            np.savez_compressed(
                f,
                **vectors,
                occupied=self.occupied,
                buildings=self.buildings,
                **layers,
                **({} if self.cost is None else {"cost": self.cost}),
                georef=np.array(json.dumps(self.georef.to_dict())),
                info=np.array(
                    json.dumps(
                        {
                            "margin_cells": self.margin_cells,
                            "n_buildings": self.n_buildings,
                            "clearance_unit": self.clearance_unit,
                            "meta": _saved_meta(self.meta, self.risk_weight),
                            "margin_m": self.margin_m,
                            "raster": self.raster,
                            "data_bbox": self.data_bbox,
                            "spots": [
                                [p.osm_id, p.lon, p.lat, p.ele_m, p.name] for p in self.spots
                            ],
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
        as the distance in cells to the nearest building cell. A clearance saved deferred
        (an empty layer, see :meth:`save`) is deferred again: computed on its first read,
        in the file's unit, from the georeference's cell size, as the saved grid's was.

        Raises
        ------
        MapError
            The file is not a saved grid (empty, random bytes, another archive), or one of
            its parts is damaged (a layer, the georeference, the metadata, the footprints);
            the message names the file.
        ResourceError
            The grid would not fit in the memory available (:func:`check_memory
            <uavpath.world.resources.check_memory>`), checked from the layer's header
            before any layer is read.
        """
        named = isinstance(path, str | os.PathLike)
        what = f"grid file {path}" if named else "grid data"
        if named:  # a FIFO would block np.load; a folder gives "[Errno 21]"
            check_file(path, "grid file")
        if not _looks_like_npz(path):
            raise MapError(f"cannot read {what}: not an .npz archive (empty or another format)")
        try:
            z = np.load(path, allow_pickle=False)
        except _BROKEN as e:
            raise MapError(f"cannot read {what}: {_why(e)}") from None
        with z:
            shape = _npz_shape(z, "occupied")
            if shape is not None and len(shape) == 2:
                # outside the handler below: too big for this machine is not a broken file
                check_memory(
                    shape[0] * shape[1],
                    f"the {shape[1]} x {shape[0]} grid of {path if named else 'the data'}",
                    "use a smaller grid",
                    NPZ_BYTES_PER_CELL,
                )
            try:
                parts = _read_npz(z)
            except _BROKEN as e:
                raise MapError(f"cannot read {what}: {_why(e)}") from None
        try:
            return cls(*parts)
        except ParameterError as e:  # a layer of the wrong shape or type: the file is bad
            raise MapError(f"{what} is not a valid grid: {e}") from None


def _read_npz(z) -> tuple:
    """The fields of :class:`Grid`, in order, from an open ``.npz`` of :meth:`Grid.save`."""
    occ = z["occupied"].astype(bool)
    bld = z["buildings"].astype(bool) if "buildings" in z else occ.copy()
    if occ.ndim != 2 or bld.shape != occ.shape:
        raise MapError("inconsistent layers")
    geo = GeoRef.from_dict(json.loads(str(z["georef"])))
    info = json.loads(str(z["info"])) if "info" in z else {}
    if not isinstance(info, dict) or not isinstance(info.get("meta", {}), dict):
        raise MapError("its info must be a JSON object with a meta object")
    clr = z["clearance"] if "clearance" in z else None
    unit = str(info.get("clearance_unit", "cells"))
    if clr is None:  # an older file: in cells
        clr = DeferredClearance((1.0, 1.0))
    elif clr.shape == (0, 0) and unit in ("cells", "m"):  # saved deferred (see Grid.save)
        clr = DeferredClearance(_clearance_sampling(geo, unit))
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
        data_bbox = finite_numbers(data_bbox, "data bbox", 4)
        w, s, e, n = data_bbox
        if not (-180 <= w <= e <= 180 and -90 <= s <= n <= 90):
            raise MapError(f"data bbox {list(data_bbox)} is not W, S, E, N degrees")
    meta = fields[3]
    risk_weight = meta.pop("risk_weight", None)  # a typed field now (see _saved_meta)
    if risk_weight is not None:
        risk_weight = _weight(risk_weight, MapError)
    try:  # the options that decided its occupancy, as recorded in its meta
        options = MapOptions(
            altitude=meta.get("altitude_m"),
            clearance=meta.get("clearance_m") or None,
            default_height=meta.get("default_height_m"),
        )
    except ParameterError as e:
        raise MapError(f"its flight settings are not valid: {e}") from None
    from .osm import Spot

    spots = []
    for row in info.get("spots", []):
        if not (isinstance(row, list) and len(row) == 5):
            raise MapError("its spot heights must be [id, lon, lat, ele, name] rows")
        lon, lat, ele = finite_numbers(row[1:4], "spot height", 3)
        spots.append(Spot(str(row[0]), lon, lat, ele, str(row[4])))
    return (occ, bld, clr, geo, *fields, obstacles, cost, data_bbox, options, None, None,
            None, tuple(spots), risk_weight)  # fmt: skip


def _saved_meta(meta: dict, risk_weight: float | None) -> dict:
    """The ``meta`` object of a saved grid: ``meta`` with the grid's ``risk_weight`` under the
    key where earlier versions kept it (:func:`_read_npz` takes it back out), so that files
    read and written by every version agree."""
    out = {k: v for k, v in meta.items() if k != "risk_weight"}
    if risk_weight is not None:
        out["risk_weight"] = risk_weight
    return out


def _weight(value, error: type[Exception]) -> float:
    """``value`` as a risk weight (a finite number >= 0), else ``error`` saying so."""
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )
    if not (ok and math.isfinite(value) and value >= 0):
        raise error(f"its risk weight must be a finite number >= 0, got {value!r}")
    return float(value)


#: What reading a damaged ``.npz`` raises (MapError too, a ValueError).
_BROKEN = (
    OSError,
    EOFError,
    KeyError,
    ValueError,
    TypeError,
    IndexError,
    zipfile.BadZipFile,
    zlib.error,
    json.JSONDecodeError,
    shapely.errors.GEOSException,
)


def _why(e: BaseException) -> str:
    """The first line of an error's message (at most 200 characters), else its type."""
    return str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__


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
