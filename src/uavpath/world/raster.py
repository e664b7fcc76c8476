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

__all__ = [
    "RULES",
    "Raster",
    "rasterize",
    "highest",
    "cover_and_highest",
    "scale_factor_max",
    "to_metric",
    "cell_squares",
]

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
    corners (its edges bow by micrometres over a 1e-4 degree cell, by some 100 m over a
    1-degree one: the rasterizer also tests the lon/lat rectangle itself, see _Plan).
    """
    xs = np.arange(x0, x1 + 1, dtype=float)
    ys = np.arange(y0, y1 + 1, dtype=float)
    if geo.kind == "metric":
        gx = geo.origin[0] + xs * geo.cell
        gy = geo.origin[1] + ys * geo.cell
        bx, by = np.meshgrid(gx, gy)
    else:
        lon, lat = np.meshgrid(geo.origin[0] + xs * geo.cell, geo.origin[1] + ys * geo.cell)
        bx, by = geo.lonlat_to_metric(lon, lat)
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


#: (cell, footprint) pairs tested at once (a batch holds fewer than twice this). A pair costs
#: about 250 bytes of index and coordinate arrays, a cell square a few hundred more, so a
#: batch takes some tens of MB whatever the grid's size; per-call overheads, which dominated
#: when each footprint was tested on its own, are negligible at this size (on the Monaco
#: extract a batch of 2**15 is as fast as one of 2**18, and its peak memory 90 MB lower).
BATCH_CELLS = 1 << 15


def _cell_windows(cellpolys: np.ndarray, pad: float, width: int, height: int) -> np.ndarray:
    """The cells each footprint may cover: ``(n, 4)`` int64 ``x0, x1, y0, y1`` (half open).

    The footprint's bounds in cell coordinates, padded by ``pad`` cells and clipped to the
    grid; an empty window (``x0 >= x1`` or ``y0 >= y1``) for a footprint off the grid or
    empty.
    """
    b = shapely.bounds(cellpolys)
    empty = shapely.is_empty(cellpolys) | shapely.is_missing(cellpolys)
    b[empty] = 0.0
    if not np.isfinite(b).all():
        i = int(np.flatnonzero(~np.isfinite(b).all(axis=1))[0])
        raise ParameterError(f"footprint {i} has coordinates that cannot be put on the grid")
    # floor, then +1 on the upper side: the same integers as math.floor in the per-footprint
    # rule, the clipping done while they are still exact floats.
    x0 = np.maximum(np.floor(b[:, 0] - pad), 0)
    x1 = np.minimum(np.floor(b[:, 2] + pad) + 1, width)
    y0 = np.maximum(np.floor(b[:, 1] - pad), 0)
    y1 = np.minimum(np.floor(b[:, 3] + pad) + 1, height)
    win = np.column_stack([x0, x1, y0, y1]).astype(np.int64)
    win[empty] = 0
    return win


def _pieces(windows: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray]:
    """Split the non-empty windows into pieces of at most ``limit`` cells.

    Returns
    -------
    owner : int64 (p,)
        The footprint of each piece, in footprint order.
    piece : int64 (p, 4)
        ``x0, x1, y0, y1`` of each piece: whole rows of the window where they fit (a huge
        zone over a large grid gives many pieces, a building one).
    """
    x0, x1, y0, y1 = windows.T
    nx = np.maximum(x1 - x0, 0)
    ny = np.maximum(y1 - y0, 0)
    owner = np.flatnonzero((nx > 0) & (ny > 0))
    x0, x1, y0, y1, nx, ny = (a[owner] for a in (x0, x1, y0, y1, nx, ny))
    cols = np.minimum(nx, limit)  # columns per piece
    rows = np.maximum(limit // cols, 1)  # rows per piece
    n_cols = -(-nx // cols)
    n_rows = -(-ny // rows)
    count = n_cols * n_rows
    first = np.cumsum(count) - count
    which = np.repeat(np.arange(len(owner)), count)
    k = np.arange(count.sum()) - first[which]
    px0 = x0[which] + (k % n_cols[which]) * cols[which]
    py0 = y0[which] + (k // n_cols[which]) * rows[which]
    px1 = np.minimum(px0 + cols[which], x1[which])
    py1 = np.minimum(py0 + rows[which], y1[which])
    return owner[which], np.column_stack([px0, px1, py0, py1])


def _batches(piece: np.ndarray, limit: int):
    """Runs of consecutive pieces of about ``limit`` cells (under ``2 * limit``) together."""
    cells = (piece[:, 1] - piece[:, 0]) * (piece[:, 3] - piece[:, 2])
    start = (np.cumsum(cells) - cells) // limit
    cuts = np.flatnonzero(np.diff(start)) + 1
    bounds = np.concatenate([[0], cuts, [len(piece)]])
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def _piece_cells(piece: np.ndarray):
    """Every cell of every piece, row by row within a piece, and the corners of each.

    Returns
    -------
    which : int64 (n,)
        The piece of each cell.
    cx, cy : int64 (n,)
        The cell.
    corner_x, corner_y : int64 (m,)
        The grid corners of the pieces, each piece's ``(ny + 1) x (nx + 1)`` corners row by
        row (a corner shared by two pieces appears twice).
    ring : int64 (n, 4)
        Indices into the corners of each cell's lower-left, lower-right, upper-right and
        upper-left corner: the order :func:`cell_squares` gives a square's vertices in.
    """
    x0, x1, y0, y1 = piece.T
    nx, ny = x1 - x0, y1 - y0
    ncorner = (nx + 1) * (ny + 1)
    cfirst = np.cumsum(ncorner) - ncorner
    cw = np.repeat(np.arange(len(piece)), ncorner)
    k = np.arange(ncorner.sum()) - cfirst[cw]
    corner_x = x0[cw] + k % (nx[cw] + 1)
    corner_y = y0[cw] + k // (nx[cw] + 1)
    ncell = nx * ny
    first = np.cumsum(ncell) - ncell
    which = np.repeat(np.arange(len(piece)), ncell)
    k = np.arange(ncell.sum()) - first[which]
    w = nx[which]
    j, i = k // w, k % w
    cx, cy = x0[which] + i, y0[which] + j
    ll = cfirst[which] + j * (w + 1) + i
    ring = np.column_stack([ll, ll + 1, ll + w + 2, ll + w + 1])
    return which, cx, cy, corner_x, corner_y, ring


def _corner_xy(geo, corner_x, corner_y) -> tuple[np.ndarray, np.ndarray]:
    """Grid corners in the grid's metric CRS, with the arithmetic of :func:`cell_squares`
    (pyproj maps each point on its own, so a corner comes out the same in any batch)."""
    u = geo.origin[0] + corner_x.astype(float) * geo.cell
    v = geo.origin[1] + corner_y.astype(float) * geo.cell
    if geo.kind == "metric":
        return u, v
    return geo.lonlat_to_metric(u, v)


#: Slack, metres, of the two distance shortcuts of :class:`_Batch`. GEOS computes distances
#: between UTM coordinates (under 1e7 m) with rounding errors of nanometres, so a square whose
#: envelope is farther than the reach plus a millimetre from the footprint's is one
#: ``dwithin`` finds beyond the reach, and a square that meets the footprint (distance 0) is
#: one it finds within any reach over a millimetre.
_SLACK_M = 1e-3


def _min4(a: np.ndarray) -> np.ndarray:
    # Column by column: numpy's reductions along a short last axis are several times slower.
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), np.minimum(a[:, 2], a[:, 3]))


def _max4(a: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), np.maximum(a[:, 2], a[:, 3]))


class _Batch:
    """One batch of (cell, footprint) pairs, and shortcuts that give the answer of the
    per-pair predicate without its cell square: building the squares was most of the time.

    Two shortcuts are exact, for ``intersects``, from the square's vertices and the
    footprint's envelope (GEOS's predicates and point location are exact, so they agree):

    - ``overlap``: the square's envelope meets the footprint's (closed intervals). Where it
      does not, the two are disjoint and ``intersects`` is False.
    - ``corner_in``: a vertex of the square lies in the closed footprint
      (``intersects_xy``), so ``intersects`` is True.

    Two more, for ``dwithin``, hold with :data:`_SLACK_M` to spare (see there). Squares are
    built once per distinct cell of the batch, and only for pairs that still need a
    predicate.
    """

    def __init__(
        self, geo, width, metric, env, whose, cx, cy, corner_x, corner_y, ring, cells=None
    ):
        self.metric, self.whose, self.cx, self.cy = metric, whose, cx, cy
        self.cells = cells
        self.cell = cy * width + cx
        _, self._first, self._cell_of = np.unique(self.cell, return_index=True, return_inverse=True)
        self._built = np.full(len(self._first), None, dtype=object)
        bx, by = _corner_xy(geo, corner_x, corner_y)
        self.sx, self.sy = bx[ring], by[ring]  # (n, 4): the square's vertices
        lo_x, hi_x, lo_y, hi_y = _min4(self.sx), _max4(self.sx), _min4(self.sy), _max4(self.sy)
        e = env[whose]
        self.gap = np.hypot(
            np.maximum(np.maximum(e[:, 0] - hi_x, lo_x - e[:, 2]), 0.0),
            np.maximum(np.maximum(e[:, 1] - hi_y, lo_y - e[:, 3]), 0.0),
        )
        self.overlap = (lo_x <= e[:, 2]) & (hi_x >= e[:, 0]) & (lo_y <= e[:, 3]) & (hi_y >= e[:, 1])
        self.corner_in = np.zeros(len(whose), dtype=bool)
        k = np.flatnonzero(self.overlap)
        for j in range(4):
            self.corner_in[k] = shapely.intersects_xy(
                metric[whose[k]], self.sx[k, j], self.sy[k, j]
            )
            k = k[~self.corner_in[k]]

    def squares(self, pairs: np.ndarray) -> np.ndarray:
        """The squares of ``pairs`` (indices), built on first use, one per distinct cell."""
        u = self._cell_of[pairs]
        todo = np.unique(u[shapely.is_missing(self._built[u])])
        if len(todo):
            # Any pair of a cell gives its square; the vertices in cell_squares' order (shapely
            # closes the ring with the first vertex again).
            p = self._first[todo]
            self._built[todo] = shapely.polygons(np.stack([self.sx[p], self.sy[p]], axis=-1))
        return self._built[u]

    def intersects(self) -> np.ndarray:
        """``intersects(square, footprint)`` of every pair; on a degree grid, or the
        footprint meets the cell's lon/lat rectangle (see :data:`_Plan.cells`)."""
        hit = self.corner_in.copy()
        k = np.flatnonzero(self.overlap & ~self.corner_in)
        hit[k] = shapely.intersects(self.squares(k), self.metric[self.whose[k]])
        if self.cells is not None:
            polys, b = self.cells
            e = b[self.whose]
            cx, cy = self.cx.astype(float), self.cy.astype(float)
            k = np.flatnonzero(
                ~hit & (e[:, 0] <= cx + 1) & (e[:, 2] >= cx) & (e[:, 1] <= cy + 1) & (e[:, 3] >= cy)
            )
            if len(k):
                boxes = shapely.box(cx[k], cy[k], cx[k] + 1, cy[k] + 1)
                hit[k] = shapely.intersects(boxes, polys[self.whose[k]])
        return hit

    def mark_within(self, within: np.ndarray, reach: float, meets: np.ndarray) -> None:
        """Set ``within`` where any pair's ``dwithin(square, footprint, reach)`` holds.

        ``meets`` are pairs known to intersect: within the reach, when it exceeds the slack.
        ``within`` is an OR over footprints, so a pair whose cell is set already needs no
        test: the pairs left of each cell are tried one at a time, and a cell stops being
        tried once one of its pairs holds.
        """
        if reach > _SLACK_M:
            within[self.cy[meets], self.cx[meets]] = True
        pending = np.flatnonzero(self.gap <= reach + _SLACK_M)
        pending = pending[~within[self.cy[pending], self.cx[pending]]]
        while len(pending):
            _, first = np.unique(self.cell[pending], return_index=True)
            probe = pending[first]
            near = shapely.dwithin(self.squares(probe), self.metric[self.whose[probe]], reach)
            within[self.cy[probe[near]], self.cx[probe[near]]] = True
            rest = np.ones(len(pending), dtype=bool)
            rest[first] = False
            pending = pending[rest]
            pending = pending[~within[self.cy[pending], self.cx[pending]]]

    def mark_highest(self, best: np.ndarray, values: np.ndarray, reach: float) -> np.ndarray:
        """Raise ``best[cell]`` to the value of every footprint of the batch that meets the
        cell's square or lies within ``reach`` of it (``dwithin``); returns which pairs meet
        (``intersects``, for a cover drawn from the same pairs).

        A cell's pairs are tried from its highest value down, and a cell stops being tried
        once one holds or no value left exceeds its best, so most pairs need no predicate.
        """
        val = values[self.whose]
        hit = self.intersects()
        np.maximum.at(best, (self.cy[hit], self.cx[hit]), val[hit])
        if not reach > 0:
            return hit
        pending = np.flatnonzero((self.gap <= reach + _SLACK_M) & ~hit)
        pending = pending[np.argsort(-val[pending], kind="stable")]
        while len(pending):
            pending = pending[val[pending] > best[self.cy[pending], self.cx[pending]]]
            if not len(pending):
                break
            _, first = np.unique(self.cell[pending], return_index=True)  # highest per cell
            probe = pending[first]
            near = shapely.dwithin(self.squares(probe), self.metric[self.whose[probe]], reach)
            held = probe[near]
            best[self.cy[held], self.cx[held]] = val[held]
            rest = np.ones(len(pending), dtype=bool)
            rest[first] = False
            pending = pending[rest]
        return hit


class _Plan:
    """The (cell, footprint) pairs of a rasterization, batch by batch.

    Footprints in cell coordinates (``cellpolys``) and, when needed, in the metric CRS with
    the margin's reach scaled by the projection's largest scale factor. All footprints at
    once, in batches of cells, each batch one vectorised call per predicate over (square,
    footprint) pairs: per pair the call the per-footprint rule made, with the same arguments
    in the same order (shapely gives each element's result on its own), or a shortcut that
    gives the same answer (see _Batch), so the grid is the same bit for bit. Pieces go in
    row order so that a batch is a band of the map, where neighbouring footprints share
    cells (and squares).
    """

    def __init__(self, polys, geo, width: int, height: int, margin_m: float, metric: bool):
        def to_cells(c):
            u, v = geo.lonlat_to_native(c[:, 0], c[:, 1])
            return np.column_stack(geo.native_to_cellf(u, v))

        self.geo, self.width = geo, width
        self.cellpolys = shapely.transform(polys, to_cells)
        self.metric = None
        self.reach = 0.0
        pad = 0.5
        if metric:
            crs = geo.metric_crs
            self.metric = to_metric(polys, crs)
            if margin_m > 0:
                self.reach = margin_m * scale_factor_max(crs, geo.bbox)
            # Pad the polygon's cell-coordinate bounds by the margin in cells, plus one for
            # the slight skew between a degree grid's plane and UTM.
            pad = self.reach / min(geo.cell_size_m) + 1.0
        owner, piece = _pieces(_cell_windows(self.cellpolys, pad, width, height), BATCH_CELLS)
        order = np.lexsort((piece[:, 0], piece[:, 2]))
        self.owner, self.piece = owner[order], piece[order]
        if self.metric is not None:
            self.env = shapely.bounds(self.metric)
            # For intersects_xy on square corners. intersects and dwithin take the footprint
            # as their second argument, where shapely does not use the preparation.
            shapely.prepare(self.metric)
        #: A degree cell is a lon/lat rectangle; its UTM square joins its corners straight,
        #: but a parallel is curved in UTM: over a 1-degree cell at 60 N the square's edge
        #: runs some 100 m north of it, and a footprint there met no square (it bows by
        #: micrometres over a 1e-4 degree cell). A pair also meets when the footprint, in
        #: cell coordinates, meets the cell's unit square: exact in lon/lat.
        self.cells = None
        if self.metric is not None and geo.kind == "degree":
            self.cells = (self.cellpolys, shapely.bounds(self.cellpolys))

    def batches(self, parts=None, metric=None):
        """``(whose, cx, cy, batch)`` per batch: the footprint and cell of each pair, and
        the pairs' :class:`_Batch` (None without metric footprints).

        ``parts`` (default: every batch) are :func:`_batches` runs; ``metric`` (default:
        the plan's) the prepared metric footprints the predicates run on: a thread of its
        own needs a copy of its own (see :meth:`metric_copy`).
        """
        metric = self.metric if metric is None else metric
        for part in _batches(self.piece, BATCH_CELLS) if parts is None else parts:
            which, cx, cy, corner_x, corner_y, ring = _piece_cells(self.piece[part])
            whose = self.owner[part][which]
            batch = None
            if metric is not None:
                batch = _Batch(
                    self.geo, self.width, metric, self.env, whose, cx, cy,
                    corner_x, corner_y, ring, self.cells,
                )  # fmt: skip
            yield whose, cx, cy, batch

    def metric_copy(self) -> np.ndarray:
        """The metric footprints again, as new prepared geometries: the same coordinates
        (a WKB round trip keeps every double), for a second thread. GEOS builds a prepared
        geometry's indexes on first use, which two threads must not race on."""
        copy = shapely.from_wkb(shapely.to_wkb(self.metric))
        shapely.prepare(copy)
        return copy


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

    metric_needed = rule == "conservative" or margin_m > 0
    plan = _Plan(polys, geo, width, height, margin_m, metric_needed)
    for whose, cx, cy, batch in plan.batches():
        if rule == "centre":
            # A centre on the boundary counts as outside.
            hit = shapely.contains_xy(plan.cellpolys[whose], cx + 0.5, cy + 0.5)
        if batch is not None and rule == "conservative":
            hit = batch.intersects()
        touched[whose[hit]] = True
        cover[cy[hit], cx[hit]] = True
        if within is not None:
            assert batch is not None  # a margin needs the metric footprints
            meets = hit if rule == "conservative" else batch.corner_in
            batch.mark_within(within, plan.reach, meets)
    on_grid = shapely.intersects(plan.cellpolys, shapely.box(0, 0, width, height))
    return Raster(cover, within, touched, np.asarray(on_grid, dtype=bool))


def highest(polygons, values, geo, width: int, height: int, *, margin_m: float) -> np.ndarray:
    """For each cell, the largest value of a polygon that meets its square or lies within
    ``margin_m`` of it; ``-inf`` where none does.

    The rule is :func:`rasterize`'s conservative cover and metric margin (the same pairs,
    predicates and scale factor), with a value per polygon instead of a flag: used for the
    tops of buildings (metres AMSL), so that a cell's value is the highest roof a vehicle
    over any point of the cell would pass within the horizontal margin of.

    Parameters
    ----------
    polygons : sequence of shapely Polygon / MultiPolygon
        Lon/lat degrees, WGS 84.
    values : float array (len(polygons),)
        One value per polygon (``inf`` allowed: a building of unknown height).
    geo : GeoRef
        A ``metric`` or ``degree`` georeference.
    width, height : int
        Grid size, cells.
    margin_m : float
        Metres from the polygon's edge, >= 0.

    Returns
    -------
    float64 (height, width)
    """
    if not (margin_m >= 0 and math.isfinite(margin_m)):
        raise ParameterError(f"margin must be a finite number of metres >= 0, got {margin_m!r}")
    polys = np.asarray(list(polygons), dtype=object)
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(values) != len(polys) or np.isnan(values).any():
        raise ParameterError("highest: one value (not NaN) per polygon is needed")
    best = np.full((height, width), -np.inf)
    if len(polys) == 0:
        return best

    plan = _Plan(polys, geo, width, height, margin_m, True)
    for _, _, _, batch in plan.batches():
        batch.mark_highest(best, values, plan.reach)
    return best


def cover_and_highest(
    polygons, values, geo, width: int, height: int, *, margin_m: float, threads: int = 1
) -> tuple[Raster, np.ndarray]:
    """:func:`rasterize` (the conservative rule, no margin) and :func:`highest` in one pass
    over the (cell, footprint) pairs: both test ``intersects`` on the same pairs, and the
    footprints are put on the grid and in its metric CRS once.

    Parameters
    ----------
    polygons : sequence of shapely Polygon / MultiPolygon
        Lon/lat degrees, WGS 84: every footprint the cover is of.
    values : float array (len(polygons),)
        :func:`highest`'s value per polygon; ``-inf`` for one that counts for the cover only
        (it raises no cell).
    geo : GeoRef
        A ``metric`` or ``degree`` georeference.
    width, height : int
        Grid size, cells.
    margin_m : float
        :func:`highest`'s margin, metres from the polygon's edge, >= 0.
    threads : int
        1 (the default) or 2: the pairs' batches shared between two threads, for the same
        result (on Monaco 5.2 s of shapely work, most of it outside the GIL).

    Returns
    -------
    raster : Raster
        ``rasterize(polygons, geo, width, height, rule="conservative")``, bit for bit:
        ``within`` is None.
    best : float64 (height, width)
        ``highest`` of the polygons whose value is above ``-inf``, bit for bit.

    Notes
    -----
    :func:`highest`'s windows are the cover's padded by the margin's reach, so its pairs
    hold the cover's: a pair that meets counts for the cover when its cell lies in the
    window :func:`rasterize` would have given the footprint (the same bounds, padded by one
    cell), so that the result does not rest on the pad being wide enough.
    """
    if not (margin_m >= 0 and math.isfinite(margin_m)):
        raise ParameterError(f"margin must be a finite number of metres >= 0, got {margin_m!r}")
    polys = np.asarray(list(polygons), dtype=object)
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(values) != len(polys) or np.isnan(values).any():
        raise ParameterError("cover_and_highest: one value (not NaN) per polygon is needed")
    cover = np.zeros((height, width), dtype=bool)
    touched = np.zeros(len(polys), dtype=bool)
    best = np.full((height, width), -np.inf)
    if len(polys) == 0:
        return Raster(cover, None, touched, touched.copy()), best

    plan = _Plan(polys, geo, width, height, margin_m, True)
    # rasterize's windows: its plan's pad without a margin (reach 0)
    win = _cell_windows(plan.cellpolys, 1.0, width, height)

    def run(parts, metric, cover, touched, best):
        for whose, cx, cy, batch in plan.batches(parts, metric):
            hit = batch.mark_highest(best, values, plan.reach)
            w = win[whose]
            hit &= (cx >= w[:, 0]) & (cx < w[:, 1]) & (cy >= w[:, 2]) & (cy < w[:, 3])
            touched[whose[hit]] = True
            cover[cy[hit], cx[hit]] = True

    parts = list(_batches(plan.piece, BATCH_CELLS))
    if threads > 1 and len(parts) > 1:
        # Every batch's pairs go to one of two threads (shapely's predicates release the
        # GIL), each into grids of its own, merged after: a cell's highest value, its cover
        # and a footprint's touch are a max and two ORs over the pairs, whatever their
        # order, so the result is the one pass's bit for bit. A thread skips a pair whose
        # value its own grid already reaches; the other thread's grid may hold more, never
        # less than what is right.
        from ..pool import worker_pool

        other = (np.zeros_like(cover), np.zeros_like(touched), np.full_like(best, -np.inf))
        with worker_pool(1, always=True) as pool:
            done = pool.submit(run, parts[1::2], plan.metric_copy(), *other)
            run(parts[0::2], None, cover, touched, best)
            done.result()
        cover |= other[0]
        touched |= other[1]
        np.maximum(best, other[2], out=best)
    else:
        run(parts, None, cover, touched, best)
    on_grid = shapely.intersects(plan.cellpolys, shapely.box(0, 0, width, height))
    return Raster(cover, None, touched, np.asarray(on_grid, dtype=bool)), best
