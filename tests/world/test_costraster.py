"""cost_from_raster: a GeoTIFF in any CRS -> a conservative cost layer on a grid.

Every expected value is computed apart from the function under test: by index arithmetic on
the array written, by rasterio's own ``sample()`` at cell centres, or by intersecting each
cell's footprint (its edges densified and projected with pyproj) with the source pixels in
shapely.
"""

import sys
import warnings

import numpy as np
import pyproj
import pytest
import shapely

rasterio = pytest.importorskip("rasterio")

from rasterio.transform import from_origin  # noqa: E402

from uavpath.errors import MapError, ParameterError  # noqa: E402
from uavpath.world.costraster import cost_from_raster  # noqa: E402
from uavpath.world.georef import GeoRef, make_georef  # noqa: E402

#: A small box in the sample city, for the metric (UTM zone 35) grids.
BOX = (26.94, 60.525, 26.95, 60.53)


def _write(path, data, transform, crs="EPSG:4326", nodata=None, dtype="float64"):
    """A one-band GeoTIFF of ``data`` (row 0 the northern edge, as GeoTIFFs are laid)."""
    data = np.asarray(data)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=data.shape[1],
        height=data.shape[0],
        count=1,
        dtype=dtype,
        crs=crs,
        transform=transform,
        nodata=nodata,
    ) as dst:
        dst.write(data.astype(dtype), 1)
    return path


def _grid_crs(geo):
    return geo.crs if geo.kind == "metric" else "EPSG:4326"


def _centres_native(geo, shape):
    """Native coordinates (u, v) of every cell centre, arrays of ``shape``, from the GeoRef
    convention: cell (x, y) spans [origin + x cell, origin + (x + 1) cell)."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w]
    return geo.origin[0] + (x + 0.5) * geo.cell, geo.origin[1] + (y + 0.5) * geo.cell


def _sample_centres(path, geo, shape):
    """The source pixel under each cell centre, by rasterio's ``sample()``."""
    u, v = _centres_native(geo, shape)
    with rasterio.open(path) as src:
        tr = pyproj.Transformer.from_crs(_grid_crs(geo), src.crs.to_wkt(), always_xy=True)
        sx, sy = tr.transform(u.ravel(), v.ravel())
        vals = np.array([s[0] for s in src.sample(zip(sx, sy, strict=True), indexes=1)])
    return vals.reshape(shape)


def _overlap_max(src_data, src_transform, src_crs, geo, x, y, buffer=0.0):
    """The largest source pixel that cell (x, y) overlaps (by more than 1e-9 pixel²), from
    its footprint: edges densified, projected with pyproj, intersected in shapely with each
    pixel square. ``buffer`` (pixels) grows the footprint first."""
    t = np.linspace(0.0, 1.0, 17)
    fx = np.concatenate([x + t, np.full_like(t, x + 1), x + 1 - t, np.full_like(t, x)])
    fy = np.concatenate([np.full_like(t, y), y + t, np.full_like(t, y + 1), y + 1 - t])
    u, v = geo.origin[0] + fx * geo.cell, geo.origin[1] + fy * geo.cell
    tr = pyproj.Transformer.from_crs(_grid_crs(geo), src_crs, always_xy=True)
    sx, sy = tr.transform(u, v)
    a = ~src_transform
    col, row = a.a * sx + a.b * sy + a.c, a.d * sx + a.e * sy + a.f
    poly = shapely.Polygon(np.column_stack([col, row])).buffer(buffer)
    best = -np.inf
    for r in range(int(np.floor(row.min())) - 1, int(np.ceil(row.max())) + 1):
        for c in range(int(np.floor(col.min())) - 1, int(np.ceil(col.max())) + 1):
            if poly.intersection(shapely.box(c, r, c + 1, r + 1)).area > 1e-9:
                best = max(best, src_data[r, c])
    return best


# 1. Same CRS, aligned: exact values, north-up orientation --------------------------------


@pytest.mark.slow(16)
def test_aligned_degree_raster_gives_each_cell_its_pixel_north_up(city_deg, tmp_path):
    geo, (h, w) = city_deg.georef, city_deg.shape
    assert geo.kind == "degree" and (h, w) == (200, 400)
    rng = np.random.default_rng(0)
    # Three pixels more to the west and two more to the north than the grid: the window read
    # and the row flip must both be right for the values to line up.
    data = rng.integers(0, 50, size=(h + 4, w + 6)).astype(float)
    data[2, 3] = 1000.0  # the pixel over the grid's north-west cell
    tr = from_origin(
        geo.origin[0] - 3 * geo.cell, geo.origin[1] + (h + 2) * geo.cell, *[geo.cell] * 2
    )
    path = _write(tmp_path / "deg.tif", data, tr)

    cost = cost_from_raster(path, geo, (h, w), scale=0.5)

    assert cost.shape == (h, w) and cost.dtype == np.float64
    # Grid row y counts north from the southern edge; raster row r counts south from the top.
    y, x = np.mgrid[0:h, 0:w]
    assert np.array_equal(cost, 1.0 + 0.5 * data[2 + (h - 1 - y), 3 + x])
    # The north-west cell is (0, h - 1): smallest lon, largest lat of all the centres.
    lon, lat = geo.cell_to_lonlat(np.array([0, w - 1, 0]), np.array([h - 1, 0, 0]))
    assert lon[0] == lon.min() and lat[0] == lat.max()
    assert cost[h - 1, 0] == 501.0
    assert np.count_nonzero(cost == 501.0) == 1
    # And rasterio's own sampling at the cell centres agrees everywhere.
    assert np.array_equal(cost, 1.0 + 0.5 * _sample_centres(path, geo, (h, w)))


def test_aligned_metric_raster_with_coarser_pixels(tmp_path):
    geo, w, h = make_georef(BOX, 5.0, "m")
    assert geo.kind == "metric" and geo.crs == "EPSG:32635"
    rng = np.random.default_rng(1)
    # 10 m pixels on the grid's own UTM lines: each 5 m cell lies in exactly one pixel.
    ph, pw = (h + 1) // 2 + 2, (w + 1) // 2 + 2
    data = rng.random((ph, pw)) * 100
    top = geo.origin[1] + 2 * (ph - 1) * 5.0  # one pixel of margin south and west
    tr = from_origin(geo.origin[0] - 10.0, top, 10.0, 10.0)
    data[0, 0] = 1e4  # north-west: not under the grid (margin)
    path = _write(tmp_path / "utm.tif", data, tr, crs="EPSG:32635")

    cost = cost_from_raster(path, geo, (h, w), scale=2.0)

    assert np.array_equal(cost, 1.0 + 2.0 * _sample_centres(path, geo, (h, w)))
    # Index arithmetic: cell (x, y) spans metres [5x, 5x + 5) east of the origin, that is
    # pixel column 1 + x // 2; northing [5y, 5y + 5) is pixel row ph - 2 - y // 2.
    y, x = np.mgrid[0:h, 0:w]
    assert np.array_equal(cost, 1.0 + 2.0 * data[ph - 2 - y // 2, 1 + x // 2])
    assert cost.max() < 1 + 2e4


def test_large_grids_are_done_in_row_chunks_with_the_same_result(tmp_path, monkeypatch):
    import uavpath.world.costraster as costraster

    geo = GeoRef("metric", 5.0, (500000.0, 6700000.0), "EPSG:32635")
    h, w = 23, 7
    data = np.arange(h * w, dtype=float).reshape(h, w)
    tr = from_origin(500000.0, 6700000.0 + 5.0 * h, 5.0, 5.0)
    path = _write(tmp_path / "rows.tif", data, tr, crs="EPSG:32635")
    monkeypatch.setattr(costraster, "_CHUNK_CELLS", 10)  # one row of 7 cells per chunk
    assert np.array_equal(cost_from_raster(path, geo, (h, w)), 1.0 + data[::-1])


# 2. Another CRS: conservative, and the exact overlap maximum -----------------------------


@pytest.mark.slow(6)
def test_lonlat_raster_under_utm_grid_is_conservative(tmp_path):
    geo, w, h = make_georef(BOX, 5.0, "m")
    rng = np.random.default_rng(2)
    res = 2e-5  # about 1.1 m of lon by 2.2 m of lat: several pixels per 5 m cell
    west, north = BOX[0] - 0.002, BOX[3] + 0.002
    nx, ny = int(0.014 / res), int(0.009 / res)
    data = rng.random((ny, nx)) * 100
    tr = from_origin(west, north, res, res)
    path = _write(tmp_path / "lonlat.tif", data, tr)

    cost = cost_from_raster(path, geo, (h, w), scale=1.0)

    # Never below the pixel under the cell centre (rasterio's sample) ...
    centre = 1.0 + _sample_centres(path, geo, (h, w))
    assert np.all(cost >= centre)
    assert np.mean(cost > centre) > 0.5  # ... and usually above: a cell spans many pixels
    # ... and on sampled cells, the largest pixel the footprint overlaps: never less, and
    # no more than the largest one a footprint grown by 1 % of a pixel overlaps (the UTM
    # grid is rotated 0.04 degree against lon/lat here, so a bounding box pokes out by
    # 0.003 pixel at most).
    picks = rng.integers(0, [w, h], size=(150, 2))
    for x, y in picks:
        exact = 1.0 + _overlap_max(data, tr, "EPSG:4326", geo, x, y)
        grown = 1.0 + _overlap_max(data, tr, "EPSG:4326", geo, x, y, buffer=0.01)
        assert exact <= cost[y, x] <= grown, (x, y)


def test_mercator_grid_over_lonlat_raster_takes_the_overlap_maximum(tmp_path):
    # Web Mercator and lon/lat are both north-up with x proportional to lon and y depending
    # on lat only, so each cell's footprint in the raster is an exact axis-aligned rectangle:
    # the maximum over the pixels it overlaps is exact, with no slack.
    ox, oy = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True).transform(
        26.9412345, 60.5256789
    )
    geo = GeoRef("metric", 37.0, (ox, oy), "EPSG:3857")
    h, w = 18, 25
    rng = np.random.default_rng(3)
    res = 1e-4
    tr = from_origin(26.938, 60.531, res, res)
    data = rng.random((70, 130)) * 10
    path = _write(tmp_path / "merc.tif", data, tr)

    cost = cost_from_raster(path, geo, (h, w), scale=3.0)

    expect = np.array(
        [
            [1.0 + 3.0 * _overlap_max(data, tr, "EPSG:4326", geo, x, y) for x in range(w)]
            for y in range(h)
        ]
    )
    np.testing.assert_array_equal(cost, expect)
    assert np.all(cost >= 1.0 + 3.0 * _sample_centres(path, geo, (h, w)))


# 3. Nodata ------------------------------------------------------------------------------


def _aligned_deg(geo, shape):
    """A raster over a degree grid, one pixel per cell, row 0 north (fill 2)."""
    h, w = shape
    tr = from_origin(geo.origin[0], geo.origin[1] + h * geo.cell, geo.cell, geo.cell)
    return np.full((h, w), 2.0), tr


def test_nodata_inside_the_grid_is_an_error_unless_given(city_deg, tmp_path):
    geo, (h, w) = city_deg.georef, city_deg.shape
    data, tr = _aligned_deg(geo, (h, w))
    data[0, 5] = -9999.0  # north edge: cell (5, h - 1)
    data[h - 1, w - 1] = -9999.0  # south-east: cell (w - 1, 0)
    path = _write(tmp_path / "nd.tif", data, tr, nodata=-9999.0)

    with pytest.raises(ParameterError) as e:
        cost_from_raster(path, geo, (h, w))
    msg = str(e.value)
    assert "\n" not in msg and "nd.tif" in msg
    assert "2 grid cells" in msg and "pass cost_nodata=V to say what nodata means" in msg
    assert f"({w - 1}, 0)" in msg  # the first missing cell, from the south

    cost = cost_from_raster(path, geo, (h, w), scale=2.0, nodata=7.5)
    assert cost[h - 1, 5] == 16.0 and cost[0, w - 1] == 16.0
    rest = np.ones((h, w), bool)
    rest[h - 1, 5] = rest[0, w - 1] = False
    assert np.all(cost[rest] == 5.0)  # 1 + 2 * 2


def test_nan_is_nodata_and_counts_at_most_its_value_where_it_shares_a_cell(tmp_path):
    # 10 m cells over 5 m pixels: each cell covers 2 x 2 pixels.
    geo = GeoRef("metric", 10.0, (500000.0, 6700000.0), "EPSG:32635")
    h, w = 4, 5
    data = np.ones((2 * h, 2 * w))
    data[0, 0] = np.nan  # in the north-west cell (0, 3), beside pixels of 1 ...
    data[0, 1] = 40.0  # ... and one of 40
    data[7, 9] = np.nan  # in the south-east cell (4, 0), beside pixels of 1
    tr = from_origin(500000.0, 6700000.0 + 10.0 * h, 5.0, 5.0)
    path = _write(tmp_path / "nan.tif", data, tr, crs="EPSG:32635")  # no nodata value

    with pytest.raises(ParameterError, match=r"no data on 2 grid cells"):
        cost_from_raster(path, geo, (h, w))
    cost = cost_from_raster(path, geo, (h, w), scale=1.0, nodata=3.0)
    assert cost[3, 0] == 41.0  # the larger of the valid 40 and nodata's 3
    assert cost[0, 4] == 4.0  # nodata's 3 beats the valid 1
    assert np.count_nonzero(cost == 2.0) == h * w - 2


# 4. Coverage ----------------------------------------------------------------------------


def test_a_raster_covering_part_of_the_grid(tmp_path):
    geo = GeoRef("metric", 10.0, (500000.0, 6700000.0), "EPSG:32635")
    h, w = 6, 8
    # Covers columns 0..4.5 of the grid (45 m from the west edge), all rows, 5 m pixels.
    data = np.full((2 * h, 9), 4.0)
    tr = from_origin(500000.0, 6700000.0 + 10.0 * h, 5.0, 5.0)
    path = _write(tmp_path / "half.tif", data, tr, crs="EPSG:32635")

    # Cells 0..3 lie inside; cell 4 reaches 5 m past the raster's edge, 5..7 are outside.
    with pytest.raises(ParameterError) as e:
        cost_from_raster(path, geo, (h, w))
    assert f"no data on {4 * h} grid cells" in str(e.value)
    assert "e.g. cell (4, 0)" in str(e.value)
    cost = cost_from_raster(path, geo, (h, w), scale=0.5, nodata=10.0)
    assert np.all(cost[:, :4] == 3.0)
    assert np.all(cost[:, 4] == 6.0)  # partly covered: max(4, nodata 10)
    assert np.all(cost[:, 5:] == 6.0)


@pytest.mark.parametrize(
    "west, north",
    [
        (400000.0, 6600000.0),  # 100 km south-west: neither rows nor columns overlap
        (500000.0, 6700100.0),  # due north, over the same columns
        (500100.0, 6700030.0),  # due east, over the same rows
    ],
)
def test_a_raster_beside_the_grid_is_refused_even_with_nodata(tmp_path, west, north):
    # It used to give every cell nodata's value: with nodata 0 an all-1 layer, silently.
    geo = GeoRef("metric", 10.0, (500000.0, 6700000.0), "EPSG:32635")  # 40 m x 30 m
    tr = from_origin(west, north, 5.0, 5.0)
    path = _write(tmp_path / "away.tif", np.full((8, 8), 9.0), tr, crs="EPSG:32635")
    for nodata in (None, 0.0, 0.25):
        with pytest.raises(ParameterError) as e:
            cost_from_raster(path, geo, (3, 4), scale=2.0, nodata=nodata)
        msg = str(e.value)
        assert "does not cover any cell of the grid" in msg and "EPSG:32635" in msg
        assert f"{west:.6g}, {north - 40.0:.6g}, {west + 40.0:.6g}, {north:.6g}" in msg
        assert "\n" not in msg


def test_a_lonlat_raster_of_another_place_is_refused_naming_the_map_box(city_deg, tmp_path):
    # A raster of another city (or with lat/lon swapped): no cell of the grid under it.
    data = np.full((10, 10), 3.0)
    path = _write(tmp_path / "elsewhere.tif", data, from_origin(2.3, 48.9, 0.01, 0.01))
    with pytest.raises(ParameterError, match=r"does not cover any cell .* miss the map \(26\.93"):
        cost_from_raster(path, city_deg.georef, city_deg.shape, nodata=0.0)


def test_a_raster_of_nodata_only_under_the_grid_warns(tmp_path):
    geo = GeoRef("metric", 10.0, (500000.0, 6700000.0), "EPSG:32635")  # 40 m x 30 m
    data = np.full((8, 12), -9999.0)
    data[0, -1] = 5.0  # valid, but beyond the grid's cells
    tr = from_origin(500000.0, 6700000.0 + 40.0, 5.0, 5.0)
    path = _write(tmp_path / "empty.tif", data, tr, crs="EPSG:32635", nodata=-9999.0)
    with pytest.warns(UserWarning, match=r"no valid value under the grid .* nodata value 0\.5"):
        cost = cost_from_raster(path, geo, (3, 4), scale=2.0, nodata=0.5)
    assert np.all(cost == 2.0)
    data[7, 0] = 1.0  # one valid pixel under cell (0, 0): no warning
    path = _write(tmp_path / "one.tif", data, tr, crs="EPSG:32635", nodata=-9999.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cost = cost_from_raster(path, geo, (3, 4), scale=2.0, nodata=0.5)
    assert cost[0, 0] == 3.0 and np.count_nonzero(cost == 2.0) == 11


# 5. Parameters and values ---------------------------------------------------------------


@pytest.fixture
def small(tmp_path):
    geo = GeoRef("metric", 10.0, (500000.0, 6700000.0), "EPSG:32635")
    tr = from_origin(500000.0, 6700000.0 + 30.0, 10.0, 10.0)
    data = np.array([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0], [5.0, 6.0, 7.0, 8.0]])
    return geo, (3, 4), data, tr


@pytest.mark.parametrize("scale", [-1.0, float("nan"), float("inf"), True, "2"])
def test_scale_must_be_finite_and_not_negative(small, tmp_path, scale):
    geo, shape, data, tr = small
    path = _write(tmp_path / "s.tif", data, tr, crs="EPSG:32635")
    with pytest.raises(ParameterError, match="cost_scale must be a finite number >= 0") as e:
        cost_from_raster(path, geo, shape, scale=scale)
    assert repr(scale) in str(e.value) and "\n" not in str(e.value)


def test_scale_zero_gives_ones_and_nodata_must_be_valid(small, tmp_path):
    geo, shape, data, tr = small
    path = _write(tmp_path / "s.tif", data, tr, crs="EPSG:32635")
    assert np.array_equal(cost_from_raster(path, geo, shape, scale=0.0), np.ones(shape))
    with pytest.raises(ParameterError, match=r"cost_nodata must be a finite number >= 0"):
        cost_from_raster(path, geo, shape, nodata=-1.0)
    with pytest.raises(ParameterError, match=r"cost_nodata .*nan"):
        cost_from_raster(path, geo, shape, nodata=float("nan"))


def test_negative_values_are_refused_even_beside_a_larger_one(small, tmp_path):
    geo, shape, data, tr = small
    path = _write(tmp_path / "ok.tif", data, tr, crs="EPSG:32635")
    assert np.array_equal(cost_from_raster(path, geo, shape), 1.0 + data[::-1])
    data = data.copy()
    data[1, 2] = -0.5  # row 1 of 3 from the north: grid row 1, cell (2, 1)
    path = _write(tmp_path / "neg.tif", data, tr, crs="EPSG:32635")
    with pytest.raises(
        ParameterError, match=r"negative values on 1 grid cells, e\.g\. cell \(2, 1\)"
    ):
        cost_from_raster(path, geo, shape)
    # A 20 m cell over that pixel and a 3 and a 4: their maximum alone would hide it.
    coarse = GeoRef("metric", 20.0, (500000.0, 6700000.0 + 10.0), "EPSG:32635")
    with pytest.raises(ParameterError, match="negative values"):
        cost_from_raster(path, coarse, (1, 2))


def test_values_giving_a_non_finite_cost_are_refused(small, tmp_path):
    geo, shape, data, tr = small
    data = data.copy()
    data[0, 0] = np.inf
    path = _write(tmp_path / "inf.tif", data, tr, crs="EPSG:32635")
    with pytest.raises(ParameterError, match=r"non-finite cost .*cell \(0, 2\)"):
        cost_from_raster(path, geo, shape)
    data[0, 0] = 1e308
    path = _write(tmp_path / "big.tif", data, tr, crs="EPSG:32635")
    assert cost_from_raster(path, geo, shape, scale=1.0)[2, 0] == 1e308
    with pytest.raises(ParameterError, match="non-finite cost"):
        cost_from_raster(path, geo, shape, scale=10.0)


# 6. Files -------------------------------------------------------------------------------


def _one_line_naming(e, name):
    msg = str(e.value)
    assert name in msg and "\n" not in msg, msg
    assert "Traceback" not in msg


def test_missing_file_is_a_map_error(small, tmp_path):
    geo, shape, _, _ = small
    with pytest.raises(MapError) as e:
        cost_from_raster(tmp_path / "nowhere.tif", geo, shape)
    _one_line_naming(e, "nowhere.tif")
    with pytest.raises(MapError) as e:
        cost_from_raster(tmp_path, geo, shape)
    _one_line_naming(e, str(tmp_path))


def test_a_text_file_named_tif_is_a_map_error(small, tmp_path):
    geo, shape, _, _ = small
    path = tmp_path / "notes.tif"
    path.write_text("population: lots\n")
    with pytest.raises(MapError) as e:
        cost_from_raster(path, geo, shape)
    _one_line_naming(e, "notes.tif")
    geo_tr = from_origin(500000.0, 6700030.0, 10.0, 10.0)  # over the grid
    good = _write(tmp_path / "good.tif", np.ones((300, 300)), geo_tr, crs="EPSG:32635")
    cut = tmp_path / "cut.tif"
    cut.write_bytes(good.read_bytes()[:2000])  # a GeoTIFF header, its pixels cut off
    with pytest.raises(MapError) as e:
        cost_from_raster(cut, geo, shape)
    _one_line_naming(e, "cut.tif")
    assert "see previous exception" not in str(e.value).lower()  # GDAL's reason instead
    empty = tmp_path / "empty.tif"
    empty.write_bytes(b"")
    with pytest.raises(MapError) as e:
        cost_from_raster(empty, geo, shape)
    _one_line_naming(e, "empty.tif")


def test_a_geotiff_without_crs_is_a_map_error(small, tmp_path):
    geo, shape, data, tr = small
    path = _write(tmp_path / "nocrs.tif", data, tr, crs=None)
    with rasterio.open(path) as src:
        assert src.crs is None  # the file really has none
    with pytest.raises(MapError, match="has no CRS") as e:
        cost_from_raster(path, geo, shape)
    _one_line_naming(e, "nocrs.tif")


def test_without_rasterio_the_error_says_how_to_install_it(small, tmp_path, monkeypatch):
    geo, shape, data, tr = small
    path = _write(tmp_path / "s.tif", data, tr, crs="EPSG:32635")
    monkeypatch.setitem(sys.modules, "rasterio", None)  # import rasterio -> ImportError
    with pytest.raises(ParameterError) as e:
        cost_from_raster(path, geo, shape)
    assert str(e.value) == "reading a cost raster needs rasterio: pip install 'uavpath[risk]'"


def test_a_grid_without_georeference_is_refused(small, tmp_path):
    _, shape, data, tr = small
    path = _write(tmp_path / "s.tif", data, tr, crs="EPSG:32635")
    with pytest.raises(ParameterError, match="georeferenced grid"):
        cost_from_raster(path, GeoRef("none", 1.0), shape)


def test_a_raster_of_several_bands_uses_band_1_and_says_so(small, tmp_path):
    geo, shape, data, tr = small
    path = tmp_path / "two.tif"
    with rasterio.open(
        path, "w", driver="GTiff", width=4, height=3, count=2, dtype="float64",
        crs="EPSG:32635", transform=tr,
    ) as dst:  # fmt: skip
        dst.write(data, 1)
        dst.write(data + 100.0, 2)
    with pytest.warns(UserWarning, match="has 2 bands; band 1 is the cost"):
        got = cost_from_raster(path, geo, shape)
    assert np.array_equal(got, 1.0 + data[::-1])  # band 1's values, not band 2's
    one = _write(tmp_path / "one.tif", data, tr, crs="EPSG:32635")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one band: no warning
        cost_from_raster(one, geo, shape)
