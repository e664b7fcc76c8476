"""Where a grid lies on the Earth: :class:`GeoRef`, the UTM zone of a place, and laying a
grid of metric or degree cells over a lon/lat box (:func:`make_georef`).

Lon/lat are WGS 84 degrees (EPSG:4326, x = longitude); metric grids are in the UTM zone
(WGS 84) of their box centre, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pyproj

from ..errors import MapError, ParameterError
from .resources import MAX_CELLS

__all__ = ["GeoRef", "make_georef", "utm_crs_for", "finite_numbers"]

_GEOD = pyproj.Geod(ellps="WGS84")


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

    def lonlat_to_metric(self, lon, lat) -> tuple[np.ndarray, np.ndarray]:
        """Lon/lat degrees -> metres in :attr:`metric_crs` (easting, northing), as arrays."""
        u, v = self._from_metric_lonlat.transform(lon, lat)
        return np.asarray(u), np.asarray(v)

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

    @property
    def sampling_m(self) -> tuple[float, float]:
        """(row, column) spacing of the cells in metres: :attr:`cell_size_m` in the order a
        distance transform (``scipy.ndimage``'s ``sampling``) takes it."""
        sx, sy = self.cell_size_m
        return (float(sy), float(sx))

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
        cell = finite_numbers(d.get("cell"), "georeference cell", 1)[0]
        if not cell > 0:
            raise MapError(f"georeference cell must be > 0, got {cell!r}")
        origin = finite_numbers(d.get("origin", (0.0, 0.0)), "georeference origin", 2)
        bbox = d.get("bbox")
        if bbox is not None:
            bbox = finite_numbers(bbox, "georeference bbox", 4)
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


def pad_deg(box, metres: float) -> tuple[float, float]:
    """(lon, lat) degrees that cover ``metres`` everywhere in ``box`` (W, S, E, N)."""
    lat = metres / 110_000.0
    coslat = math.cos(math.radians(min(89.0, max(abs(box[1]), abs(box[3])))))
    return min(360.0, lat / coslat), lat


def finite_numbers(value, what: str, n: int) -> tuple[float, ...]:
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
