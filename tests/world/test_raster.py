"""The safety guarantee of the grid, checked on footprints read by an independent code path.

Every point of every free cell must be at least the margin from every footprint, measured
with shapely in metres (UTM) on footprints that ``tests/safety/independent.py`` reads with
pyosmium's classic handler, not with uavpath's reader.
"""

import numpy as np
import pytest
import shapely

from uavpath import load_map, sample_city
from uavpath.world.morphology import inflate_squares
from uavpath.world.raster import cell_squares, scale_factor_max


@pytest.fixture(scope="module")
def footprints_utm(shared_footprints):
    return shared_footprints(sample_city(), "EPSG:32635")


def _hulls(footprints):
    """Footprints with each building cut by the extract's edge (known only as pieces of its
    outline) replaced by the convex hull of those pieces, grown by the 1e-6 deg (< 0.12 m)
    strip that uavpath gives a piece with no area: the most the grid may block."""
    return [
        f.polygon if f.polygon.area > 0 else f.polygon.convex_hull.buffer(0.12) for f in footprints
    ]


@pytest.mark.slow(9)
@pytest.mark.parametrize(
    "kw",
    [
        {},  # the default: 5 m cells, 5 m margin, conservative
        {"cell": "1e-4deg"},  # the paper's degree cells (5.5 m x 11 m) with a metric margin
        {"cell": "2m", "margin": "3m"},
        {"cell": "5m", "margin": "4m"},  # a margin below one cell is not nothing
    ],
)
def test_every_point_of_every_free_cell_keeps_the_margin(kw, footprints_utm):
    grid = load_map(**kw)
    assert grid.georef.metric_crs == "EPSG:32635"
    polygons = [f.polygon for f in footprints_utm]
    tree = shapely.STRtree(polygons)
    # UTM distances are true distances times k <= 1.0004 here; the margin is applied as m*k,
    # so in UTM metres the free cells keep at least m (1 micrometre of float slack).
    reach = grid.margin_m - 1e-6
    free = ~grid.occupied & _near(grid, polygons, reach)
    close = tree.query(_squares(grid, free), predicate="dwithin", distance=reach)
    assert close.shape[1] == 0
    # ... and the grid is tight: margin cells lie within the margin (times k) of a footprint.
    occ = grid.occupied & ~grid.buildings
    k = scale_factor_max(grid.georef.metric_crs, grid.georef.bbox)
    squares = _squares(grid, occ)
    assert len(squares) > 100  # margin cells there are
    wide = shapely.STRtree(_hulls(footprints_utm))
    near = np.zeros(len(squares), dtype=bool)
    near[wide.query(squares, predicate="dwithin", distance=grid.margin_m * k + 1e-6)[0]] = True
    if not near.all():  # say how far the farthest is
        _, dist = wide.query_nearest(squares[~near], return_distance=True, all_matches=False)
        pytest.fail(f"{(~near).sum()} margin cells up to {dist.max()} m from any footprint")


def _squares(grid, mask):
    """The cell squares (metric CRS) of the cells where ``mask`` holds, in row-major order.

    A metric grid's cell ``(y, x)`` is the square from ``origin + (x, y) * cell`` to
    ``origin + (x + 1, y + 1) * cell`` (the corners ``cell_squares`` gives, built only for
    these cells); other grids take them from ``cell_squares``."""
    geo = grid.georef
    if geo.kind != "metric":
        return cell_squares(geo, 0, grid.width, 0, grid.height)[mask]
    y, x = np.nonzero(mask)
    (ox, oy), c = geo.origin, geo.cell
    return shapely.box(ox + x * c, oy + y * c, ox + (x + 1.0) * c, oy + (y + 1.0) * c)


def _near(grid, polygons, distance):
    """The cells whose square may lie within ``distance`` (m) of a polygon (metric CRS): on
    a metric grid, those meeting some polygon's bounding box grown by ``distance`` and a
    cell (a square outside that is farther than ``distance`` from the polygon); on other
    grids every cell."""
    geo = grid.georef
    if geo.kind != "metric":
        return np.ones(grid.shape, dtype=bool)
    (ox, oy), c = geo.origin, geo.cell
    b = shapely.bounds(np.asarray(polygons, dtype=object))
    x0 = np.clip(np.floor((b[:, 0] - distance - ox) / c).astype(int) - 1, 0, grid.width)
    x1 = np.clip(np.floor((b[:, 2] + distance - ox) / c).astype(int) + 2, 0, grid.width)
    y0 = np.clip(np.floor((b[:, 1] - distance - oy) / c).astype(int) - 1, 0, grid.height)
    y1 = np.clip(np.floor((b[:, 3] + distance - oy) / c).astype(int) + 2, 0, grid.height)
    out = np.zeros(grid.shape, dtype=bool)
    for window in zip(x0, x1, y0, y1, strict=True):
        out[window[2] : window[3], window[0] : window[1]] = True
    return out


def test_metric_margins_differ_where_cell_margins_could_not():
    g4 = load_map(margin="4m")
    g5 = load_map(margin="5m")
    g0 = load_map(margin="0m")
    assert g0.occupied.sum() < g4.occupied.sum() < g5.occupied.sum()
    assert g4.margin_m == 4.0 and g4.margin_cells == pytest.approx(0.8)


def test_conservative_rule_loses_no_footprint_and_centre_rule_does(footprints_utm):
    cons = load_map(margin="0m")
    centre = load_map(margin="0m", raster="centre")
    n = len(footprints_utm)
    assert cons.meta["buildings_on_grid"] == n and cons.meta["footprints_lost"] == 0
    assert centre.meta["footprints_lost"] > 100  # small sheds cover no 5 m cell centre
    assert centre.meta["buildings_on_grid"] + centre.meta["footprints_lost"] == n
    assert np.all(cons.buildings >= centre.buildings)  # the conservative grid is a superset
    # Every cell square a footprint intersects is a building cell, and no other (for a
    # building cut by the extract's edge: at most the squares its known nodes' hull meets).
    squares = cell_squares(cons.georef, 0, cons.width, 0, cons.height).ravel()

    def hit(geoms):
        out = np.zeros(squares.size, dtype=bool)
        out[np.unique(shapely.STRtree(geoms).query(squares, predicate="intersects")[0])] = True
        return out.reshape(cons.shape)

    must = hit([f.polygon for f in footprints_utm])
    may = hit(_hulls(footprints_utm))
    assert np.all(cons.buildings >= must) and np.all(cons.buildings <= may)
    cut = [f for f in footprints_utm if f.polygon.area == 0]
    assert len(cut) > 20  # the sample extract cuts buildings at its edge, all of them kept


def test_courtyard_stays_free_with_the_conservative_rule(data_dir):
    g = load_map(data_dir / "courtyard.osm", cell="1m", margin="0m")
    x, y = g.georef.lonlat_to_cell(10.0007, 50.0007)  # courtyard centre
    assert not g.occupied[y, x]
    g = load_map(data_dir / "courtyard.osm", cell="1m", margin="3m")
    assert not g.occupied[y, x]  # the courtyard is larger than 2 x 3 m


def test_npz_keeps_its_footprints_and_re_rasterizes_exactly(tmp_path, city):
    g = city
    g.save(tmp_path / "g.npz")
    back = load_map(tmp_path / "g.npz")
    assert np.array_equal(back.occupied, g.occupied)
    assert back.obstacles is not None and back.obstacles.ids == g.obstacles.ids
    assert all(
        shapely.equals_exact(a, b, 0)
        for a, b in zip(back.obstacles.geoms, g.obstacles.geoms, strict=True)
    )
    again = load_map(tmp_path / "g.npz", margin="3m")
    assert np.array_equal(again.occupied, load_map(margin="3m").occupied)


def test_square_margin_on_raster_grids():
    b = np.zeros((9, 9), bool)
    b[4, 4] = True
    # 1 m cells, margin 1 m: a square 2 apart is exactly 1 m away, so it stays free.
    occ = inflate_squares(b, 1.0)
    assert occ[4, 3] and occ[3, 3] and not occ[4, 2] and not occ[2, 2]
    occ = inflate_squares(b, 1.5)
    assert occ[4, 2] and occ[2, 2] and not occ[4, 1]  # squares 2 apart diagonally: sqrt(2)
    occ = inflate_squares(b, 1.4)
    assert occ[4, 2] and not occ[2, 2]


# --- The batched rasterization against the per-footprint rule it replaced -------------------


def _reference_footprints(polygons, geo, width, height, rule, margin_m):
    """The per-footprint loop ``rasterize`` used to run, kept as a slow reference: one window
    of cells per footprint, its squares from ``cell_squares``, one predicate call each.

    Returns, for each footprint on its own, the flat indices (into a ``(height, width)``
    grid) of the cells it covers and of those within ``margin_m`` of it (None without a
    margin), each an int64 array, and whether its polygon meets the grid."""
    import math

    from uavpath.world.raster import to_metric

    polys = np.asarray(list(polygons), dtype=object)
    covers = [np.zeros(0, np.int64) for _ in polys]
    withins = [np.zeros(0, np.int64) for _ in polys] if margin_m > 0 else None

    def to_cells(c):
        u, v = geo.lonlat_to_native(c[:, 0], c[:, 1])
        return np.column_stack(geo.native_to_cellf(u, v))

    cellpolys = shapely.transform(polys, to_cells)
    metric, reach, pad = None, 0.0, 0.5
    if rule == "conservative" or margin_m > 0:
        metric = to_metric(polys, geo.metric_crs)
        if margin_m > 0:
            reach = margin_m * scale_factor_max(geo.metric_crs, geo.bbox)
        pad = reach / min(geo.cell_size_m) + 1.0
    for i, cellpoly in enumerate(cellpolys):
        minx, miny, maxx, maxy = cellpoly.bounds
        x0 = max(int(math.floor(minx - pad)), 0)
        x1 = min(int(math.floor(maxx + pad)) + 1, width)
        y0 = max(int(math.floor(miny - pad)), 0)
        y1 = min(int(math.floor(maxy + pad)) + 1, height)
        if x0 >= x1 or y0 >= y1:
            continue
        cells = (np.arange(y0, y1)[:, None] * width + np.arange(x0, x1)[None, :]).astype(np.int64)
        if rule == "centre":
            xs, ys = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
            hit = shapely.contains_xy(cellpoly, xs, ys)
        if metric is not None:
            squares = cell_squares(geo, x0, x1, y0, y1)
        if rule == "conservative":
            hit = shapely.intersects(squares, metric[i])
        covers[i] = cells[hit]
        if withins is not None:
            withins[i] = cells[shapely.dwithin(squares, metric[i], reach)]
    on_grid = shapely.intersects(cellpolys, shapely.box(0, 0, width, height))
    return covers, withins, on_grid


def _reference_rasterize(polygons, geo, width, height, rule, margin_m):
    """The reference's ``cover``, ``within`` (None without a margin), ``touched`` and
    ``on_grid``: the union of every footprint's cells, as ``rasterize`` gives them."""
    cells = _reference_footprints(polygons, geo, width, height, rule, margin_m)
    return _assemble(*cells, width, height)


def _assemble(covers, withins, on_grid, width, height):
    """``cover, within, touched, on_grid`` from each footprint's cells."""
    touched = np.array([len(c) > 0 for c in covers], dtype=bool)
    return _union(covers, width, height), _union(withins, width, height), touched, on_grid


def _union(indices, width, height):
    """The ``(height, width)`` mask of the cells in any of ``indices`` (None for None)."""
    if indices is None:
        return None
    out = np.zeros(height * width, dtype=bool)
    for idx in indices:
        out[idx] = True
    return out.reshape(height, width)


#: A corner of the sample city (about 550 x 450 m): small enough for the slow reference.
_CORNER = "26.945,60.525,26.955,60.529"


@pytest.fixture(scope="module")
def corner_footprints():
    g = load_map(bbox=_CORNER, margin="0m")
    geoms = list(g.obstacles.geoms)
    # A footprint larger than a batch (split into pieces), one off the grid, one thin strip.
    w, s, e, n = (float(v) for v in _CORNER.split(","))
    geoms.append(shapely.box(w + 0.001, s + 0.0005, e - 0.002, n - 0.001))
    geoms.append(shapely.box(e + 0.01, n + 0.01, e + 0.011, n + 0.011))
    geoms.append(shapely.LineString([(w + 0.003, s + 0.001), (w + 0.006, s + 0.003)]).buffer(1e-6))
    return geoms


@pytest.fixture(scope="module")
def corner_cells(corner_footprints):
    """Each corner footprint's cells by the slow reference, computed once per grid, rule and
    margin in this process: ``(covers, withins, on_grid)`` of ``_reference_footprints``.
    They depend neither on the batch size, which only the code under test sees, nor on the
    values ``highest`` is given. The arrays are read-only."""
    done = {}

    def cells(geo, width, height, rule, margin_m):
        key = (geo, width, height, rule, margin_m)
        if key not in done:
            covers, withins, on_grid = _reference_footprints(corner_footprints, geo, width,
                                                             height, rule, margin_m)  # fmt: skip
            for a in [*covers, *(withins or []), on_grid]:
                a.flags.writeable = False
            done[key] = (covers, withins, on_grid)
        return done[key]

    return cells


@pytest.fixture(scope="module")
def corner_reference(corner_cells):
    """The slow reference on the corner's footprints (``_reference_rasterize``), once per
    grid, rule and margin in this process. Its arrays are read-only."""
    done = {}

    def reference(geo, width, height, rule, margin_m):
        key = (geo, width, height, rule, margin_m)
        if key not in done:
            out = _assemble(*corner_cells(geo, width, height, rule, margin_m), width, height)
            for a in out:
                if a is not None:
                    a.flags.writeable = False
            done[key] = out
        return done[key]

    return reference


@pytest.mark.parametrize(
    "cell, rule, margin_m",
    [
        ("5m", "conservative", 5.0),
        ("2m", "conservative", 3.0),
        ("3m", "conservative", 0.0),
        ("1e-4deg", "conservative", 5.0),  # degree cells: corners mapped to UTM
        ("5m", "centre", 0.0),
        ("2m", "centre", 4.0),
        ("1e-4deg", "centre", 2.0),
        ("2m", "conservative", 1e-4),  # a reach under the shortcuts' slack
    ],
)
@pytest.mark.parametrize("batch", [64, None])  # tiny batches: many pieces and batches
def test_batched_rasterize_equals_the_per_footprint_rule(
    corner_footprints, corner_reference, cell, rule, margin_m, batch, monkeypatch
):
    from uavpath.world import raster

    if batch is not None:
        monkeypatch.setattr(raster, "BATCH_CELLS", batch)
    g = load_map(bbox=_CORNER, cell=cell, margin="0m")
    args = (corner_footprints, g.georef, g.width, g.height)
    got = raster.rasterize(*args, rule=rule, margin_m=margin_m)
    cover, within, touched, on_grid = corner_reference(g.georef, g.width, g.height, rule, margin_m)
    assert np.array_equal(got.cover, cover)
    assert (got.within is None) == (within is None)
    if within is not None:
        assert np.array_equal(got.within, within)
        assert within.sum() > cover.sum() or margin_m < 1
    assert np.array_equal(got.touched, touched)
    assert np.array_equal(got.on_grid, on_grid)
    assert not on_grid[-2] and not touched[-2]  # off the grid
    assert touched[-1] or rule == "centre"  # the thin strip is kept by the safe rule


def test_batched_squares_are_cell_squares_bit_for_bit():
    from uavpath.world.raster import _corner_xy, _piece_cells, _pieces

    for cell in ("5m", "1e-4deg"):
        geo = load_map(bbox=_CORNER, cell=cell, margin="0m").georef
        windows = np.array([[3, 11, 2, 9], [0, 4, 5, 6]])
        owner, piece = _pieces(windows, 16)  # pieces of at most 16 cells
        assert len(piece) > 2 and np.all(
            (piece[:, 1] - piece[:, 0]) * (piece[:, 3] - piece[:, 2]) <= 16
        )
        which, cx, cy, corner_x, corner_y, ring = _piece_cells(piece)
        bx, by = _corner_xy(geo, corner_x, corner_y)
        mine = shapely.polygons(np.stack([bx[ring], by[ring]], axis=-1))
        ref = np.concatenate(
            [
                cell_squares(geo, *w)[cy[owner[which] == i] - w[2], cx[owner[which] == i] - w[0]]
                for i, w in enumerate(windows)
            ]
        )
        order = np.argsort(owner[which], kind="stable")
        assert shapely.to_wkb(mine[order]).tolist() == shapely.to_wkb(ref).tolist()
        # every cell of every window exactly once
        assert sorted(zip(owner[which], cy, cx, strict=True)) == sorted(
            (i, y, x)
            for i, (x0, x1, y0, y1) in enumerate(windows)
            for y in range(y0, y1)
            for x in range(x0, x1)
        )


@pytest.fixture(scope="module")
def highest_reference(corner_cells):
    """The per-footprint reference of ``highest`` on the corner's footprints: each cell the
    largest value of the footprints that cover it or lie within the margin of it (the
    conservative rule), -inf where none does. The footprints' cells come from
    ``corner_cells`` (once per grid and margin), the values are laid on them here."""

    def reference(values, geo, width, height, margin_m):
        covers, withins, _ = corner_cells(geo, width, height, "conservative", margin_m)
        masks = covers
        if withins is not None:
            masks = [np.union1d(c, w) for c, w in zip(covers, withins, strict=True)]
        want = np.full(height * width, -np.inf)
        owner = np.repeat(np.arange(len(masks)), [len(m) for m in masks])
        np.maximum.at(want, np.concatenate(masks), np.asarray(values, dtype=float)[owner])
        want = want.reshape(height, width)
        want.flags.writeable = False
        return want

    return reference


@pytest.mark.slow(6)
@pytest.mark.parametrize(
    "cell, margin_m", [("5m", 5.0), ("2m", 3.0), ("3m", 0.0), ("1e-4deg", 4.0)]
)
@pytest.mark.parametrize("batch", [64, None])
def test_highest_is_the_largest_value_within_the_margin_of_each_square(
    corner_footprints, highest_reference, cell, margin_m, batch, monkeypatch
):
    """Against the per-footprint reference: a cell's value is the largest value of every
    footprint whose square it meets or lies within the margin of, -inf where none does."""
    from uavpath.world import raster

    if batch is not None:
        monkeypatch.setattr(raster, "BATCH_CELLS", batch)
    g = load_map(bbox=_CORNER, cell=cell, margin="0m")
    rng = np.random.default_rng(7)
    values = rng.uniform(0, 100, len(corner_footprints)).round(1)
    values[::17] = np.inf  # buildings of unknown height
    got = raster.highest(corner_footprints, values, g.georef, g.width, g.height, margin_m=margin_m)
    want = highest_reference(values, g.georef, g.width, g.height, margin_m)
    assert np.array_equal(got, want)
    assert np.isfinite(got).sum() > 0 and np.isinf(got[got > 0]).any()
    # the cells holding a value are those rasterize blocks with the same margin
    r = raster.rasterize(corner_footprints, g.georef, g.width, g.height, margin_m=margin_m)
    blocked = r.cover if r.within is None else (r.cover | r.within)
    assert np.array_equal(got > -np.inf, blocked)


@pytest.mark.slow(5)
@pytest.mark.parametrize("cell, margin_m", [("5m", 5.0), ("2m", 3.0), ("1e-4deg", 4.0)])
@pytest.mark.parametrize("batch, threads", [(64, 1), (64, 2), (None, 1)])
def test_cover_and_highest_are_rasterize_and_highest_bit_for_bit(
    corner_footprints, corner_reference, highest_reference, cell, margin_m, batch, threads,
    monkeypatch,
):  # fmt: skip
    """The one pass the envelope takes gives the conservative cover of every footprint and
    the highest of those with a value, as the per-footprint references give them; the
    footprints of value -inf (those not near the grid, over a terrain) count for the cover
    only."""
    from uavpath.world import raster

    if batch is not None:
        monkeypatch.setattr(raster, "BATCH_CELLS", batch)
    g = load_map(bbox=_CORNER, cell=cell, margin="0m")
    rng = np.random.default_rng(11)
    values = rng.uniform(0, 100, len(corner_footprints)).round(1)
    values[::17] = np.inf
    values[3::5] = -np.inf  # for the cover only
    r, best = raster.cover_and_highest(
        corner_footprints, values, g.georef, g.width, g.height, margin_m=margin_m,
        threads=threads,  # two threads, each its batches into grids of its own, merged
    )  # fmt: skip
    cover, within, touched, on_grid = corner_reference(
        g.georef, g.width, g.height, "conservative", 0.0
    )
    assert within is None and r.within is None
    assert np.array_equal(r.cover, cover)
    assert np.array_equal(r.touched, touched)
    assert np.array_equal(r.on_grid, on_grid)
    want = highest_reference(values, g.georef, g.width, g.height, margin_m)
    assert np.array_equal(best, want)
    # the -inf footprints do cover cells that no valued footprint comes near
    valued = highest_reference(np.where(values > -np.inf, 0.0, -np.inf), g.georef, g.width,
                               g.height, margin_m)  # fmt: skip
    assert (cover & (valued == -np.inf)).any()
    assert (best > -np.inf).sum() > cover.sum()  # the margin reaches beyond the cover


@pytest.mark.slow(7)
def test_cover_and_highest_on_monaco_are_the_two_passes_bit_for_bit():
    """On a real map (a crop of the Monaco extract, its footprints as ``load_obstacles``
    reads them, values as a terrain's tops are: some inf, those off a box -inf):
    the one pass gives exactly what ``rasterize`` of every footprint and ``highest`` of the
    valued ones gave as two passes."""
    from pathlib import Path

    from uavpath.world.georef import make_georef
    from uavpath.world.load import load_obstacles
    from uavpath.world.raster import cover_and_highest, highest, rasterize

    osm = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "osm" / "monaco.osm.pbf"
    if not osm.exists():
        pytest.skip("the shared Monaco extract is absent")
    obstacles, _, _ = load_obstacles(osm)
    box = (7.405, 43.728, 7.425, 43.743)
    geo, width, height = make_georef(box, 5.0, "m")
    geoms = obstacles.geoms
    centre = shapely.centroid(geoms)
    x, y = shapely.get_x(centre), shapely.get_y(centre)
    # the valued ones: a box inside the crop (as near_box is a box around a grid)
    near = (x > box[0] + 0.003) & (x < box[2] - 0.003) & (y > box[1] + 0.002) & (y < box[3] - 0.002)
    rng = np.random.default_rng(5)
    values = np.where(near, rng.uniform(0, 300, len(geoms)), -np.inf)
    values[near & (rng.random(len(geoms)) < 0.05)] = np.inf
    r, best = cover_and_highest(geoms, values, geo, width, height, margin_m=5.0, threads=2)
    two = rasterize(geoms, geo, width, height, rule="conservative")
    assert two.within is None and r.within is None
    for got, want in zip(r[::2] + r[3:], two[::2] + two[3:], strict=True):
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
    alone = highest(geoms[near], values[near], geo, width, height, margin_m=5.0)
    assert best.tobytes() == alone.tobytes()
    assert two.cover.sum() > 20_000 and np.isinf(best[best > 0]).any()
    # footprints beyond the valued ones: their cells are in the cover, not among the roofs
    assert (two.cover & (best == -np.inf)).sum() > 100
