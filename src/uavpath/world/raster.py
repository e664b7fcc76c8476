"""Footprints -> cells: the raster rules and the metric safety margin.

Two rules decide which cells a footprint (a lon/lat polygon, holes respected) covers:

``conservative`` (the default, safe)
    A cell is covered when the footprint intersects the cell's closed square, however small
    or thin the footprint is. No footprint that touches the grid can be lost.
``centre`` (the paper's rule, for reproduction)
    A cell is covered when its centre lies inside the footprint. Footprints that cover no
    cell centre vanish, and a straight leg between free cells can cut a building corner.

The metric margin is measured from the footprint's edge, not between cell centres: with a
margin of ``m`` metres a cell is occupied when any point of its square is closer than ``m``
to a footprint (``shapely.dwithin`` between the square and the footprint). Distances are
measured in the grid's metric CRS (its UTM zone; a degree grid's cells are mapped to that
zone as quadrilaterals). UTM distances are true distances times the zone's scale factor
``k`` (0.9996 on the central meridian, about 1.001 at a zone's edge), so the margin is
applied as ``m * k_max`` over the box, which keeps the guarantee in true metres.

The guarantee that follows: every point of every free cell is at least ``m`` from every
footprint, so a straight leg that stays inside free cells (and cuts no corner of an
occupied one) keeps the margin along its whole length.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pyproj
import shapely

from ..errors import ParameterError

__all__ = ["RULES", "Raster", "rasterize", "scale_factor_max", "to_metric", "cell_squares"]

#: The raster rules, the default first.
RULES = ("conservative", "centre")


def scale_factor_max(crs: str, bbox: tuple[float, float, float, float]) -> float:
    """Largest point scale factor of the projection ``crs`` over a lon/lat box.

    UTM is conformal, so one factor holds in every direction at a point; it grows with the
    distance from the central meridian, so its maximum over a box lies on the box's edge.
    """
    w, s, e, n = bbox
    t = np.linspace(0.0, 1.0, 9)
    lon = np.concatenate([w + (e - w) * t, w + (e - w) * t, np.full_like(t, w), np.full_like(t, e)])
    lat = np.concatenate([np.full_like(t, s), np.full_like(t, n), s + (n - s) * t, s + (n - s) * t])
    f = pyproj.Proj(crs).get_factors(lon, lat)
    k = np.maximum(np.asarray(f.meridional_scale), np.asarray(f.parallel_scale))
    return float(max(1.0, np.max(k)))


def to_metric(polygons, crs: str) -> np.ndarray:
    """Lon/lat shapely geometries -> the same geometries in the projected CRS ``crs``."""
    polys = np.asarray(list(polygons), dtype=object)
    if len(polys) == 0:
        return polys
    tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    # One vectorised transform over every vertex of every polygon (pyproj is slow per call).
    return shapely.transform(polys, lambda c: np.column_stack(tr.transform(c[:, 0], c[:, 1])))


def cell_squares(geo, x0: int, x1: int, y0: int, y1: int) -> np.ndarray:
    """The cells ``[y0, y1) x [x0, x1)`` as polygons in the grid's metric CRS, shape (ny, nx).

    Metric grids: exact squares. Degree grids: each lon/lat cell mapped to UTM by its four
    corners (its edges bow by far less than a millimetre over a cell).
    """
    xs = np.arange(x0, x1 + 1, dtype=float)
    ys = np.arange(y0, y1 + 1, dtype=float)
    if geo.kind == "metric":
        gx = geo.origin[0] + xs * geo.cell
        gy = geo.origin[1] + ys * geo.cell
        bx, by = np.meshgrid(gx, gy)
    else:
        lon, lat = np.meshgrid(geo.origin[0] + xs * geo.cell, geo.origin[1] + ys * geo.cell)
        bx, by = geo._from_metric_lonlat.transform(lon, lat)
        bx, by = np.asarray(bx), np.asarray(by)
    ring = np.stack(
        [
            np.stack([bx[:-1, :-1], by[:-1, :-1]], -1),
            np.stack([bx[:-1, 1:], by[:-1, 1:]], -1),
            np.stack([bx[1:, 1:], by[1:, 1:]], -1),
            np.stack([bx[1:, :-1], by[1:, :-1]], -1),
        ],
        axis=2,
    )  # (ny, nx, 4 corners, 2)
    return shapely.polygons(ring)


def _cell_window(cellpoly, pad: float, width: int, height: int):
    minx, miny, maxx, maxy = cellpoly.bounds
    x0 = max(int(math.floor(minx - pad)), 0)
    x1 = min(int(math.floor(maxx + pad)) + 1, width)
    y0 = max(int(math.floor(miny - pad)), 0)
    y1 = min(int(math.floor(maxy + pad)) + 1, height)
    return x0, x1, y0, y1


class Raster(NamedTuple):
    """What :func:`rasterize` found (see there)."""

    cover: np.ndarray
    within: np.ndarray | None
    touched: np.ndarray
    on_grid: np.ndarray


def rasterize(
    polygons,
    geo,
    width: int,
    height: int,
    *,
    rule: str = "conservative",
    margin_m: float = 0.0,
) -> Raster:
    """Mark the cells covered by lon/lat polygons and, optionally, those within a margin.

    Parameters
    ----------
    polygons : sequence of shapely Polygon / MultiPolygon
        Lon/lat degrees, WGS 84.
    geo : GeoRef
        A ``metric`` or ``degree`` georeference.
    width, height : int
        Grid size, cells.
    rule : {"conservative", "centre"}
        How a footprint covers a cell (see the module docstring).
    margin_m : float
        Metres from the footprint edge. When > 0, a second mask marks every cell any point of
        whose square is within this distance of a footprint (``<=``: the boundary case falls
        on the safe side). Such a cell is occupied whatever the raster rule.

    Returns
    -------
    cover : bool (height, width)
        Cells the footprints cover under ``rule``.
    within : bool (height, width) or None
        Cells within ``margin_m`` of a footprint (None when ``margin_m == 0``).
    touched : bool (len(polygons),)
        Which polygons cover at least one cell under ``rule``.
    on_grid : bool (len(polygons),)
        Which polygons intersect the grid's rectangle; ``on_grid & ~touched`` are the
        footprints the rule lost (only the centre rule loses any).
    """
    if rule not in RULES:
        raise ParameterError(f"raster rule {rule!r}: use one of {', '.join(RULES)}")
    if not (margin_m >= 0 and math.isfinite(margin_m)):
        raise ParameterError(f"margin must be a finite number of metres >= 0, got {margin_m!r}")
    cover = np.zeros((height, width), dtype=bool)
    within = np.zeros((height, width), dtype=bool) if margin_m > 0 else None
    polys = np.asarray(list(polygons), dtype=object)
    touched = np.zeros(len(polys), dtype=bool)
    if len(polys) == 0:
        return Raster(cover, within, touched, touched.copy())

    def to_cells(c):
        u, v = geo.lonlat_to_native(c[:, 0], c[:, 1])
        return np.column_stack(geo.native_to_cellf(u, v))

    cellpolys = shapely.transform(polys, to_cells)
    metric = None
    reach = 0.0
    pad = 0.5
    if rule == "conservative" or margin_m > 0:
        crs = geo.metric_crs
        metric = to_metric(polys, crs)
        if margin_m > 0:
            reach = margin_m * scale_factor_max(crs, geo.bbox)
        # Pad the polygon's cell-coordinate bounds by the margin in cells, plus one for the
        # slight skew between a degree grid's plane and UTM.
        pad = reach / min(geo.cell_size_m) + 1.0
    for i, cellpoly in enumerate(cellpolys):
        x0, x1, y0, y1 = _cell_window(cellpoly, pad, width, height)
        if x0 >= x1 or y0 >= y1:
            continue
        if rule == "centre":
            xs, ys = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
            # A centre on the boundary counts as outside.
            hit = shapely.contains_xy(cellpoly, xs, ys)
        squares = None
        if metric is not None:
            squares = cell_squares(geo, x0, x1, y0, y1)
            shapely.prepare(metric[i])
        if rule == "conservative":
            hit = shapely.intersects(squares, metric[i])
        if hit.any():
            touched[i] = True
            cover[y0:y1, x0:x1] |= hit
        if within is not None:
            within[y0:y1, x0:x1] |= shapely.dwithin(squares, metric[i], reach)
    on_grid = shapely.intersects(cellpolys, shapely.box(0, 0, width, height))
    return Raster(cover, within, touched, np.asarray(on_grid, dtype=bool))
