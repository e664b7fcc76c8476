"""A cost layer from a raster file: population density or ground risk, resampled onto a grid.

The raster may be in any CRS. Each grid cell takes the **largest** source value its footprint
overlaps, never an average or the value at its centre: the layer stands for the risk of
flying over the cell, and a planner must not be told that a cell is safe because most of it
is, or because its centre happens to fall between two dense blocks. Missing data is never
filled in silently: a cell any part of which has none (the raster's nodata, NaN, or the
outside of the raster) is an error, unless the caller says what nodata stands for.

Why not ``rasterio.warp.reproject(..., resampling=Resampling.max)``: GDAL's warp kernel
works with approximate bounds of each destination pixel in the source (an approximate
transformer, within 0.125 pixel by default, and the box of transformed corners), so where
the two CRSs differ a cell can miss the densest pixel it overlaps. Measured on the sample
city (a 5 m UTM grid under a random lon/lat raster of 2e-5 degree pixels), GDAL's maximum
was below the largest overlapping pixel on 1.3 % of the cells (and above it on 1.2 %).
Here all four corners of every cell are transformed exactly with pyproj, and the cell takes
the maximum over every source pixel in their bounding box, in the source's pixel space.
That box contains the cell's footprint (its edges are straight to within nanometres at cell
scale), so the result is never below the true maximum; it exceeds it only where a corner of
the box pokes past the footprint into a neighbouring pixel, the safe side. Where the CRSs
agree and the cells are aligned to the pixels, box and footprint are the same and each cell
gets exactly the pixel(s) it covers. rasterio reads the file (only the window under the
grid) and its nodata mask.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np
import pyproj
from scipy import ndimage

from ..errors import MapError, ParameterError
from .georef import GeoRef
from .resources import check_memory

__all__ = ["cost_from_raster"]

#: Slack, in source pixels, for a cell edge that falls on a pixel edge: a cell whose edge is
#: computed 1e-12 pixel past a boundary (rounding) does not take the neighbouring pixel too.
_EDGE_EPS = 1e-6

#: Grid cells whose corners are transformed at once: bounds the temporary arrays (about
#: 100 bytes per cell) on large grids.
_CHUNK_CELLS = 1 << 20

#: Peak bytes per source pixel read: the values, the masks, two summed-area tables, one
#: table of window maxima at a time and the running-maximum pass that builds it.
_BYTES_PER_PIXEL = 48


def cost_from_raster(path, georef: GeoRef, shape, *, scale=1.0, nodata=None) -> np.ndarray:
    """A cost layer for a grid from band 1 of a raster file: ``c = 1 + scale * value``.

    Parameters
    ----------
    path : str or path-like
        A raster GDAL reads (a GeoTIFF, typically population density or a risk index), in
        any CRS; it must have one.
    georef : GeoRef
        The grid's georeference: ``metric`` (cells of ``georef.cell`` metres in
        ``georef.crs``) or ``degree`` (cells of ``georef.cell`` degrees of WGS 84 lon/lat).
    shape : (int, int)
        ``(height, width)`` of the grid, cells.
    scale : float, default 1
        Cost factor per unit of the raster's values (for a density in people per km², the
        factor per person per km²); finite and >= 0. 0 gives a layer of ones.
    nodata : float, optional
        The value (in the raster's units, >= 0) that missing data stands for. Without it,
        missing data on any grid cell is an error.

    Returns
    -------
    ndarray of float64, shape (height, width)
        ``cost[y, x]`` for cell ``(x, y)`` in the grid convention (row 0 the southern edge,
        as :class:`~uavpath.world.georef.GeoRef` lays cells: cell ``(x, y)`` spans native
        ``[origin + x cell, origin + (x + 1) cell)`` east and north), finite, >= 1.

    Notes
    -----
    Resampling: cell ``(x, y)`` takes ``value = max`` over every source pixel that the
    bounding box of its four corners, transformed into the source's pixel space, overlaps
    by more than ``1e-6`` pixel (see the module notes for why not GDAL's ``max``).

    Missing data: a cell whose box touches a source pixel that is nodata (the file's nodata
    value, its mask, or NaN) or that reaches past the raster's edge (partly or wholly
    outside the raster; also a corner that cannot be transformed into the raster's CRS) has
    missing data. Without ``nodata`` that is an error; with it, the missing part counts as
    the value ``nodata``, so such a cell gets ``max(nodata, the largest valid value it
    overlaps)`` and a cell wholly outside the raster gets ``nodata``. A raster that covers
    no cell at all is an error even with ``nodata`` (the layer would owe nothing to the
    file); one whose pixels under the grid are all nodata gives a ``UserWarning``.

    Raises
    ------
    ParameterError
        ``scale`` or ``nodata`` out of range; a bad ``shape``; a grid without
        georeference; missing data without ``nodata``; a raster that covers no cell of the
        grid; a negative value on a cell (a density or a risk is never negative; c would
        fall below 1), or one giving a non-finite ``c``; rasterio not installed.
    MapError
        The file is missing, not a raster GDAL reads, has no bands or no CRS, or its CRS
        cannot be transformed to the grid's. The message is one line naming the file.
    ResourceError
        The part of the raster under the grid would not fit in memory.
    """
    scale = _number(scale, "cost_scale")
    if nodata is not None:
        nodata = _number(nodata, "cost_nodata")
    height, width = grid_shape(shape)
    dst_crs = grid_crs(georef)
    try:
        import rasterio
        from rasterio.windows import Window
    except ImportError:
        raise ParameterError(
            "reading a cost raster needs rasterio: pip install 'uavpath[risk]'"
        ) from None

    name = os.fspath(path)
    if not os.path.exists(name):
        raise MapError(f"cost raster {name}: no such file")
    if os.path.isdir(name):
        raise MapError(f"cost raster {name} is a directory, not a raster file")

    try:
        with rasterio.open(name) as src:
            if src.count < 1:
                raise MapError(f"cost raster {name} has no bands")
            if src.count > 1:  # an RGB picture or a stack of layers: say which one counts
                warnings.warn(
                    f"cost raster {name} has {src.count} bands; band 1 is the cost, the "
                    "others are not read",
                    UserWarning,
                    stacklevel=2,
                )
            if src.crs is None:
                raise MapError(
                    f"cost raster {name} has no CRS: georeference it (e.g. gdal_edit.py "
                    "-a_srs EPSG:4326)"
                )
            src_crs = pyproj_crs(src.crs, name)
            inverse = ~src.transform  # source CRS -> (column, row), float pixel coordinates
            rows, cols = src.height, src.width
            corners = _Corners(georef, dst_crs, src_crs, inverse, height, width, name)
            # The part of the raster that any cell's box reaches: read only that.
            r0, r1, c0, c1 = corners.extent(rows, cols)
            if r1 > r0 and c1 > c0:
                check_memory(
                    (r1 - r0) * (c1 - c0),
                    f"the {c1 - c0} x {r1 - r0} pixels of cost raster {name} under the grid",
                    "use a coarser raster or a smaller box",
                    _BYTES_PER_PIXEL,
                )
                win = Window(c0, r0, c1 - c0, r1 - r0)
                values = src.read(1, window=win, out_dtype=np.float64)
                # The mask covers the nodata value, an internal mask band and alpha alike.
                missing = src.read_masks(1, window=win) == 0
            else:
                # Not one cell touches the raster: its values would all be nodata's, a
                # constant layer that says nothing of the file (a wrong CRS or a raster of
                # another place), so it is refused whatever nodata says.
                b = src.bounds
                crs = ":".join(src_crs.to_authority() or ()) or src_crs.name
                box = (
                    f" ({', '.join(f'{v:.5f}' for v in georef.bbox)} lon/lat)"
                    if georef.bbox
                    else ""
                )
                raise ParameterError(
                    f"cost raster {name} does not cover any cell of the grid: its bounds "
                    f"{b.left:.6g}, {b.bottom:.6g}, {b.right:.6g}, {b.top:.6g} "
                    f"({crs}) miss the map{box}; check the raster's area and CRS"
                )
    except raster_errors() as e:
        raise MapError(f"cannot read cost raster {name}: {first_line(e)}") from None

    missing |= np.isnan(values)
    values[missing] = -np.inf  # never the maximum; missing cells are counted apart
    negative = values < 0  # -inf included, and excluded again just below
    negative &= ~missing
    tables = _WindowTables(values, missing, negative)

    out = np.empty((height, width), dtype=np.float64)
    n_missing = n_negative = 0
    any_valid = False  # a cell overlaps at least one valid pixel
    first_missing = first_negative = None
    for y0 in range(0, height, max(1, _CHUNK_CELLS // width)):
        y1 = min(height, y0 + max(1, _CHUNK_CELLS // width))
        wr0, wr1, wc0, wc1, outside = corners.windows(y0, y1, rows, cols)
        # Windows relative to the part read, clipped to it (an empty one has no valid data).
        wr0, wr1 = np.clip(wr0 - r0, 0, r1 - r0), np.clip(wr1 - r0, 0, r1 - r0)
        wc0, wc1 = np.clip(wc0 - c0, 0, c1 - c0), np.clip(wc1 - c0, 0, c1 - c0)
        vmax = tables.max(wr0, wr1, wc0, wc1)
        lack = outside | tables.any_missing(wr0, wr1, wc0, wc1)
        neg = tables.any_negative(wr0, wr1, wc0, wc1)
        any_valid = any_valid or bool(np.isfinite(vmax).any())
        if lack.any():
            n_missing += int(lack.sum())
            if first_missing is None:
                yy, xx = np.argwhere(lack)[0]
                first_missing = (int(xx), int(yy) + y0)
            if nodata is not None:
                vmax[lack] = np.maximum(vmax[lack], nodata)
        if neg.any():
            n_negative += int(neg.sum())
            if first_negative is None:
                yy, xx = np.argwhere(neg)[0]
                first_negative = (int(xx), int(yy) + y0)
        out[y0:y1] = vmax

    if nodata is not None and not any_valid:
        # Only nodata pixels under the grid: the layer is that one value everywhere.
        warnings.warn(
            f"cost raster {name} has no valid value under the grid (every pixel there is "
            f"nodata): every cell takes the nodata value {nodata:g}",
            UserWarning,
            stacklevel=2,
        )
    if n_missing and nodata is None:
        x, y = first_missing
        raise ParameterError(
            f"cost raster {name} has no data on {n_missing} grid cells (nodata, or outside "
            f"the raster), e.g. cell ({x}, {y}); pass cost_nodata=V to say what nodata means"
        )
    if n_negative:
        x, y = first_negative
        raise ParameterError(
            f"cost raster {name} has negative values on {n_negative} grid cells, e.g. cell "
            f"({x}, {y}): costs are 1 + scale * value and a value must be >= 0"
        )
    with np.errstate(over="ignore", invalid="ignore"):
        # scale 0 keeps inf * 0 from becoming a NaN that hides an infinite value below.
        cost = 1.0 + scale * out if scale > 0 else np.where(np.isfinite(out), 1.0, np.nan)
    bad = ~np.isfinite(cost)
    if bad.any():
        y, x = np.argwhere(bad)[0]
        raise ParameterError(
            f"cost raster {name} gives {int(bad.sum())} grid cells a non-finite cost "
            f"(1 + {scale:g} * {out[y, x]:g}), e.g. cell ({x}, {y})"
        )
    return cost


class _Corners:
    """The grid's cell corners in the source raster's pixel space (column, row)."""

    def __init__(self, georef, dst_crs, src_crs, inverse, height, width, name):
        self.georef, self.inverse = georef, inverse
        self.height, self.width, self.name = height, width, name
        try:
            self.same = pyproj.CRS.from_user_input(dst_crs) == src_crs
            self.tr = (
                None if self.same else pyproj.Transformer.from_crs(dst_crs, src_crs, always_xy=True)
            )
        except pyproj.exceptions.ProjError as e:
            raise MapError(
                f"cost raster {name}: its CRS cannot be transformed to the grid's "
                f"({dst_crs}): {first_line(e)}"
            ) from None

    def pixels(self, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        """Float (column, row) of corners ``(i, j)``, ``i`` in 0..width, ``j`` in y0..y1.

        Corner ``(i, j)`` is the south-west corner of cell ``(i, j)``: native
        ``origin + (i, j) * cell`` (see :meth:`GeoRef.native_to_cellf`).
        """
        g = self.georef
        u = g.origin[0] + np.arange(self.width + 1, dtype=np.float64) * g.cell
        v = g.origin[1] + np.arange(y0, y1 + 1, dtype=np.float64) * g.cell
        uu, vv = np.meshgrid(u, v)
        if self.tr is not None:
            # Exact per point (pyproj has no approximate mode); a point outside the
            # projection's domain comes back inf and its cells count as outside the raster.
            with np.errstate(invalid="ignore"):
                uu, vv = self.tr.transform(uu, vv, errcheck=False)
        a = self.inverse
        col = a.a * uu + a.b * vv + a.c
        row = a.d * uu + a.e * vv + a.f
        return col, row

    def windows(self, y0: int, y1: int, rows: int, cols: int):
        """Per cell of rows y0..y1: the source window ``[r0, r1) x [c0, c1)`` (ints, in the
        whole raster's pixels) and whether it reaches outside the raster."""
        col, row = self.pixels(y0, y1)

        def box(a):
            quad = np.stack([a[:-1, :-1], a[:-1, 1:], a[1:, :-1], a[1:, 1:]])
            return quad.min(axis=0), quad.max(axis=0)

        cmin, cmax = box(col)
        rmin, rmax = box(row)
        ok = np.isfinite(cmin) & np.isfinite(cmax) & np.isfinite(rmin) & np.isfinite(rmax)
        # Clipped to a little past the raster so that the casts to int stay in range; a
        # corner that could not be transformed puts its cell wholly outside.
        big = float(max(rows, cols) + 2)

        def edge(a, rounding, eps):
            return rounding(np.clip(np.where(ok, a, -big), -big, big) + eps).astype(np.int64)

        c0, c1 = edge(cmin, np.floor, _EDGE_EPS), edge(cmax, np.ceil, -_EDGE_EPS)
        r0, r1 = edge(rmin, np.floor, _EDGE_EPS), edge(rmax, np.ceil, -_EDGE_EPS)
        # A cell narrower than 2e-6 pixel between two pixel edges still takes its pixel.
        c1, r1 = np.maximum(c1, c0 + 1), np.maximum(r1, r0 + 1)
        outside = ~ok | (c0 < 0) | (r0 < 0) | (c1 > cols) | (r1 > rows)
        return r0, r1, c0, c1, outside

    def extent(self, rows: int, cols: int) -> tuple[int, int, int, int]:
        """The source rows and columns ``r0, r1, c0, c1`` that any cell's window reaches,
        clipped to the raster (empty when the grid misses it)."""
        r0, c0, r1, c1 = rows, cols, 0, 0
        for y0 in range(0, self.height, max(1, _CHUNK_CELLS // self.width)):
            y1 = min(self.height, y0 + max(1, _CHUNK_CELLS // self.width))
            wr0, wr1, wc0, wc1, _ = self.windows(y0, y1, rows, cols)
            r0, r1 = min(r0, int(wr0.min())), max(r1, int(wr1.max()))
            c0, c1 = min(c0, int(wc0.min())), max(c1, int(wc1.max()))
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1, rows), min(c1, cols)
        if r1 <= r0 or c1 <= c0:  # the grid misses the raster: nothing to read
            return 0, 0, 0, 0
        return r0, r1, c0, c1


class _WindowTables:
    """Maximum and "any" over rectangular windows of a source array, O(1) per window.

    The maximum uses 2-D sparse tables: ``T[a, b][r, c]`` is the maximum over rows
    ``r .. r + 2**a`` and columns ``c .. c + 2**b``; a window is the union of four such
    blocks (overlapping, harmless for a maximum). Only the few ``(a, b)`` that the windows
    need are built (their sizes barely vary across a grid), each by two O(n) running-maximum
    passes, and one is kept at a time. "Any" uses summed-area tables.
    """

    def __init__(self, values, missing, negative):
        self.values = values
        self.sat_missing = _summed(missing)
        self.sat_negative = _summed(negative)
        self._key = None
        self._table = None

    def _block_max(self, a: int, b: int) -> np.ndarray:
        if self._key != (a, b):
            t = self.values
            # origin -(n // 2): the output at r is the maximum of r .. r + n - 1.
            for axis, n in ((0, 1 << a), (1, 1 << b)):
                if n > 1:
                    t = ndimage.maximum_filter1d(
                        t, n, axis=axis, mode="constant", cval=-np.inf, origin=-(n // 2)
                    )
            self._key, self._table = (a, b), t
        return self._table

    def max(self, r0, r1, c0, c1) -> np.ndarray:
        out = np.full(r0.shape, -np.inf)
        empty = (r1 <= r0) | (c1 <= c0)
        h = np.where(empty, 1, r1 - r0)
        w = np.where(empty, 1, c1 - c0)
        la = np.floor(np.log2(h)).astype(np.int64)
        lb = np.floor(np.log2(w)).astype(np.int64)
        # log2 of an exact power of two can round below it; fix the floor either way.
        la += (1 << (la + 1)) <= h
        la -= (1 << la) > h
        lb += (1 << (lb + 1)) <= w
        lb -= (1 << lb) > w
        for a, b in sorted(set(zip(la[~empty].tolist(), lb[~empty].tolist(), strict=True))):
            sel = ~empty & (la == a) & (lb == b)
            t = self._block_max(a, b)
            ra, rb = r0[sel], r1[sel] - (1 << a)
            ca, cb = c0[sel], c1[sel] - (1 << b)
            out[sel] = np.maximum(
                np.maximum(t[ra, ca], t[ra, cb]), np.maximum(t[rb, ca], t[rb, cb])
            )
        return out

    def any_missing(self, r0, r1, c0, c1) -> np.ndarray:
        return _window_sum(self.sat_missing, r0, r1, c0, c1) > 0

    def any_negative(self, r0, r1, c0, c1) -> np.ndarray:
        return _window_sum(self.sat_negative, r0, r1, c0, c1) > 0


def _summed(mask: np.ndarray) -> np.ndarray:
    """Summed-area table of a boolean array, one row and column of zeros in front."""
    s = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int64)
    np.cumsum(np.cumsum(mask, axis=0, dtype=np.int64), axis=1, out=s[1:, 1:])
    return s


def _window_sum(s, r0, r1, c0, c1) -> np.ndarray:
    """Sum over ``[r0, r1) x [c0, c1)`` from summed-area table ``s`` (0 for an empty one)."""
    r1, c1 = np.maximum(r1, r0), np.maximum(c1, c0)
    return s[r1, c1] - s[r0, c1] - s[r1, c0] + s[r0, c0]


def _number(value, what: str) -> float:
    """``value`` as a float, finite and >= 0."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float | np.integer | np.floating)
        or not math.isfinite(value)
        or value < 0
    ):
        raise ParameterError(f"{what} must be a finite number >= 0, got {value!r}")
    return float(value)


def grid_shape(shape) -> tuple[int, int]:
    """``shape`` as ``(height, width)``, two ints > 0 (a ParameterError otherwise)."""
    try:
        height, width = (int(v) for v in shape)
        ok = height > 0 and width > 0 and tuple(shape) == (height, width)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ParameterError(f"grid shape must be (height, width) > 0 cells, got {shape!r}")
    return height, width


def grid_crs(georef: GeoRef, what: str = "a cost layer") -> str:
    """The CRS in which the grid's native coordinates are given (``what`` needs it)."""
    if georef.kind == "metric":
        return georef.crs
    if georef.kind == "degree":
        return "EPSG:4326"  # lon/lat (OSM's WGS 84), x = lon with always_xy
    raise ParameterError(f"{what} needs a georeferenced grid")


def pyproj_crs(crs, name: str, what: str = "cost raster") -> pyproj.CRS:
    """rasterio's CRS as pyproj's, by WKT (the whole definition, not only an EPSG code); a
    CRS PROJ cannot use is a MapError naming ``what`` and the file ``name``."""
    try:
        return pyproj.CRS.from_wkt(crs.to_wkt())
    except pyproj.exceptions.CRSError as e:
        raise MapError(f"{what} {name}: PROJ cannot use its CRS: {first_line(e)}") from None


def raster_errors() -> tuple[type[BaseException], ...]:
    """The exceptions rasterio raises for a file it cannot open or read: its own, GDAL's
    (``CPLE_BaseError``, from a private module: if that moves, ``RasterioError`` still
    covers opening) and the operating system's."""
    from rasterio.errors import RasterioError

    try:
        from rasterio._err import CPLE_BaseError
    except ImportError:
        return (RasterioError, OSError)
    return (RasterioError, CPLE_BaseError, OSError)


def first_line(e: BaseException) -> str:
    """The first line of the first message along the exception's chain that says something:
    rasterio wraps GDAL's reason for a failed read in "Read failed. See previous exception"."""
    seen = e
    while seen is not None:
        text = str(seen).strip()
        if text and "see previous exception" not in text.lower():
            return text.splitlines()[0][:200]
        seen = seen.__cause__ or seen.__context__
    text = str(e).strip()
    return text.splitlines()[0][:200] if text else type(e).__name__
