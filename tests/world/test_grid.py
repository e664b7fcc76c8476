import math
import warnings

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from uavpath import load_map, sample_city
from uavpath.errors import MapError, ParameterError
from uavpath.units import parse_length
from uavpath.world.georef import GeoRef, make_georef
from uavpath.world.grid import Grid
from uavpath.world.morphology import inflate
from uavpath.world.osm import read_osm


def test_paper_grid_size(city_deg):
    assert (city_deg.width, city_deg.height) == (400, 200)
    assert city_deg.georef.kind == "degree"
    assert city_deg.margin_cells == 1.0


def test_degree_grid_formula():
    geo, w, h = make_georef((26.93, 60.52, 26.97, 60.54), 1e-4, "deg")
    assert (w, h) == (400, 200)
    geo, w, h = make_georef((0.0, 0.0, 0.00105, 0.0001), 1e-4, "deg")
    assert (w, h) == (11, 1)  # ceil, not round
    assert geo.cell_to_lonlat(0, 0) == pytest.approx((0.00005, 0.00005))


def _independent_raster(buildings, geo, w, h):
    """Cell centres inside polygons, by matplotlib's point-in-polygon (not shapely). Only
    the centres within a polygon's bounding box (edges included) are tested against it: a
    point outside the box is outside the polygon."""
    xs, ys = np.meshgrid(np.arange(w), np.arange(h))
    lon, lat = geo.cell_to_lonlat(xs.ravel(), ys.ravel())
    pts = np.column_stack([lon, lat])
    mask = np.zeros(w * h, dtype=bool)
    for b in buildings:
        for poly in getattr(b.polygon, "geoms", [b.polygon]):
            x0, y0, x1, y1 = poly.bounds
            near = np.flatnonzero((lon >= x0) & (lon <= x1) & (lat >= y0) & (lat <= y1))
            inside = MplPath(np.asarray(poly.exterior.coords)).contains_points(pts[near])
            for ring in poly.interiors:
                inside &= ~MplPath(np.asarray(ring.coords)).contains_points(pts[near])
            mask[near] |= inside
    return mask.reshape(h, w)


def test_rasterization_matches_independent_point_in_polygon(city_deg):
    data = read_osm(sample_city())
    ref = _independent_raster(data.buildings, city_deg.georef, city_deg.width, city_deg.height)
    # the two tests may disagree only for a centre lying exactly on a boundary
    assert np.count_nonzero(ref != city_deg.buildings) <= 2
    assert ref.sum() > 5000


def test_metric_grid_rasterization_matches(tmp_path):
    g = load_map(cell="10m", margin=0, raster="centre")
    assert g.georef.kind == "metric" and g.georef.crs == "EPSG:32635"
    data = read_osm(sample_city())
    ref = _independent_raster(data.buildings, g.georef, g.width, g.height)
    assert np.count_nonzero(ref != g.buildings) <= 2
    assert np.array_equal(g.occupied, g.buildings)  # margin 0


def test_courtyard_is_free(data_dir):
    g = load_map(data_dir / "courtyard.osm", cell="1e-4deg", margin=0)
    x, y = g.georef.lonlat_to_cell(10.0007, 50.0007)  # courtyard centre
    assert not g.buildings[y, x]
    x, y = g.georef.lonlat_to_cell(10.00035, 50.00035)  # inside the ring
    assert g.buildings[y, x]
    # three buildings touched the grid
    assert g.n_buildings == 3


def test_margin_radius_is_euclidean():
    b = np.zeros((11, 11), bool)
    b[5, 5] = True
    occ, clr = inflate(b, 1.0)
    assert occ.sum() == 5  # the cell and its 4 orthogonal neighbours
    occ, _ = inflate(b, 1.5)
    assert occ.sum() == 9
    occ, _ = inflate(b, 2.0)
    assert occ.sum() == 13
    ys, xs = np.nonzero(occ)
    assert np.all(np.hypot(xs - 5, ys - 5) <= 2.0)
    assert clr[5, 8] == pytest.approx(3.0)


def test_margin_in_metres(data_dir):
    g0 = load_map(data_dir / "courtyard.osm", cell="1m", margin=0)
    g3 = load_map(data_dir / "courtyard.osm", cell="1m", margin="3m")
    assert g3.margin_cells == pytest.approx(3.0) and g3.margin_m == 3.0
    extra = g3.occupied & ~g0.occupied
    assert extra.any()
    # A cell within 3 m of a footprint edge: its centre is within 3 m + one cell diagonal of
    # the centre of a building cell (the exact rule is tested in test_raster.py).
    assert np.all(g3.clearance[extra] <= 3.0 + math.sqrt(2) + 1e-6)
    assert g3.clearance_unit == "m"


def test_lonlat_cell_round_trip(city_deg, city):
    rng = np.random.default_rng(3)
    for grid in (city_deg, city):
        x = rng.integers(0, grid.width, 200)
        y = rng.integers(0, grid.height, 200)
        lon, lat = grid.georef.cell_to_lonlat(x, y)
        bx, by = grid.georef.lonlat_to_cell(lon, lat)
        assert np.array_equal(bx, x) and np.array_equal(by, y)


def test_metric_cells_are_square_metres(city):
    g = city
    from pyproj import Geod

    lon, lat = g.georef.cell_to_lonlat(np.array([10, 110]), np.array([20, 20]))
    d = Geod(ellps="WGS84").inv(lon[0], lat[0], lon[1], lat[1])[2]
    assert d == pytest.approx(500.0, rel=2e-3)  # UTM scale factor ~0.9996..1.0004


def test_row_zero_is_south(city_deg):
    _, lat0 = city_deg.georef.cell_to_lonlat(0, 0)
    _, lat1 = city_deg.georef.cell_to_lonlat(0, city_deg.height - 1)
    assert lat0 < lat1


def test_altitude_filter(data_dir):
    # heights: 20 m (courtyard), 12.5 m, 12 m (levels)
    all_ = load_map(data_dir / "courtyard.osm", cell="1e-4deg", margin=0)
    high = load_map(data_dir / "courtyard.osm", cell="1e-4deg", margin=0, altitude=15)
    assert high.n_buildings == 1 and all_.n_buildings == 3
    # an obstacle when height >= altitude - clearance: 15 - 3 = 12 keeps all three
    assert (
        load_map(
            data_dir / "courtyard.osm", cell="1e-4deg", margin=0, altitude=15, clearance=3
        ).n_buildings
        == 3
    )
    # threshold 12.25: the 12 m building (4 levels x 3 m) is below it, 12.5 m is not
    assert (
        load_map(
            data_dir / "courtyard.osm", cell="1e-4deg", margin=0, altitude=14, clearance=1.75
        ).n_buildings
        == 2
    )


def test_unknown_heights_stay_obstacles_unless_default():
    # the sample city has no height tags; 10 buildings have building:levels = 1 (3 m)
    from tests.safety.independent import read_footprints

    fps = read_footprints(sample_city(), "EPSG:32635")
    assert sorted(f.height_m for f in fps if f.height_m is not None) == [3.0] * 10
    # The expected counts come from the independent reader, not from uavpath's own output.
    unknown = sum(f.height_m is None for f in fps)
    assert unknown == len(fps) - 10 > 0
    g = load_map(cell="1e-4deg", margin=0, altitude=30)
    assert g.meta["obstacle_buildings"] == unknown  # unknown heights stay, 3 m ones go
    g = load_map(cell="1e-4deg", margin=0, altitude=5, default_height=10)
    assert g.meta["obstacle_buildings"] == unknown  # 10 m default >= 5 m, 3 m is not
    with pytest.warns(UserWarning, match="no building"):
        g = load_map(cell="1e-4deg", margin=0, altitude=30, default_height=10)
    assert g.n_buildings == 0 and not g.occupied.any()


def test_no_fly_zone(tmp_path, data_dir):
    nf = tmp_path / "zone.geojson"
    nf.write_text(
        '{"type":"FeatureCollection","features":[{"type":"Feature","properties":{},'
        '"geometry":{"type":"Polygon","coordinates":[[[10.0014,50.0014],'
        "[10.0018,50.0014],[10.0018,50.0018],[10.0014,50.0018],[10.0014,50.0014]]]}}]}"
    )
    g = load_map(data_dir / "courtyard.osm", cell="1e-4deg", margin=0, no_fly=nf)
    x, y = g.georef.lonlat_to_cell(10.0016, 50.0016)
    assert g.buildings[y, x] and g.occupied[y, x]
    assert g.meta["no_fly_zones"] == 1


def test_save_load_round_trip(tmp_path, city_deg):
    p = tmp_path / "g.npz"
    city_deg.save(p)
    g = Grid.load(p)
    assert np.array_equal(g.occupied, city_deg.occupied)
    assert np.array_equal(g.buildings, city_deg.buildings)
    assert g.georef == city_deg.georef
    g2 = load_map(p)
    assert np.array_equal(g2.occupied, city_deg.occupied)
    # a margin given explicitly is applied to the saved footprint layer
    g3 = load_map(p, margin=0)
    assert np.array_equal(g3.occupied, city_deg.buildings)


def test_save_load_through_a_file_object_keeps_everything(tmp_path, data_dir):
    import io

    g = load_map(data_dir / "courtyard.osm", cell="1m", margin="3m")
    buf = io.BytesIO()
    g.save(buf)
    assert not list(tmp_path.iterdir())  # nothing written beside anything
    back = Grid.load(io.BytesIO(buf.getvalue()))
    for name in ("occupied", "buildings", "clearance"):
        assert np.array_equal(getattr(back, name), getattr(g, name)), name
    assert back.clearance.dtype == np.float32
    assert (back.georef, back.margin_cells, back.margin_m) == (g.georef, 3.0, 3.0)
    assert (back.n_buildings, back.clearance_unit, back.raster) == (3, "m", g.raster)
    assert len(back.obstacles) == len(g.obstacles)


def test_grid_is_read_only(city_deg):
    with pytest.raises(ValueError):
        city_deg.occupied[0, 0] = True


def _bare(occ, bld=None, clr=None):
    bld = occ if bld is None else bld
    clr = np.zeros(np.shape(occ), np.float32) if clr is None else clr
    return Grid(occ, bld, clr, GeoRef("none", 1.0))


def test_grid_copies_and_leaves_the_callers_arrays_alone():
    occ = np.zeros((4, 5), bool)
    occ[1, 2] = True
    bld = occ.copy()
    clr = np.arange(20, dtype=np.float64).reshape(4, 5)
    kept = [a.copy() for a in (occ, bld, clr)]
    g = Grid(occ, bld, clr, GeoRef("none", 1.0))
    mine = (g.occupied, g.buildings, g.clearance)
    for ours, theirs, before in zip(mine, (occ, bld, clr), kept, strict=True):
        assert theirs.flags.writeable  # the caller's array stays writable ...
        assert np.array_equal(theirs, before)  # ... and unchanged
        assert not ours.flags.writeable and not np.shares_memory(ours, theirs)
    # the caller reuses its arrays: the grid does not see it
    occ[:] = True
    clr[:] = -1.0
    assert g.occupied.sum() == 1 and g.clearance[3, 4] == 19.0
    assert g.clearance.dtype == np.float32


def test_grid_accepts_one_array_for_two_layers_and_views():
    # One array as both occupied and buildings (as warm-up and bare grids do), a read-only
    # one, a Fortran-ordered one and a strided view: the caller's flags are untouched and the
    # grid's layers are C-ordered copies.
    base = np.zeros((6, 8), bool)
    base[2, 3] = True
    ro = base.copy()
    ro.setflags(write=False)
    for occ in (base, ro, np.asfortranarray(base), np.zeros((12, 8), bool)[::2]):
        writable = occ.flags.writeable
        g = _bare(occ)
        assert occ.flags.writeable == writable
        assert g.occupied.flags.c_contiguous and np.array_equal(g.occupied, occ)
        assert not g.occupied.flags.writeable


@pytest.mark.parametrize(
    "layers, match",
    [
        ({"occ": np.zeros((3, 4), np.uint8)}, "occupied must be a numpy array of bool, got an"),
        ({"occ": np.zeros((3, 4), int) == 0, "bld": np.zeros((3, 4))}, "buildings must be"),
        ({"clr": np.zeros((3, 4), np.int32)}, "clearance must be a numpy array of floats"),
        ({"occ": [[False, True]]}, "occupied must be a numpy array of bool, got list"),
        ({"occ": np.zeros(4, bool)}, "occupied must be 2-D"),
        ({"occ": np.zeros((2, 3, 4), bool)}, "occupied must be 2-D"),
        (
            {"bld": np.zeros((4, 3), bool)},
            r"buildings has shape \(4, 3\), but occupied has \(3, 4\)",
        ),
        ({"clr": np.zeros((3, 5), np.float32)}, "clearance has shape"),
    ],
)
def test_grid_refuses_layers_of_the_wrong_type_or_shape(layers, match):
    occ = layers.get("occ", np.zeros((3, 4), bool))
    with pytest.raises(ParameterError, match=match):
        _bare(occ, layers.get("bld"), layers.get("clr"))


def test_grid_file_with_a_bad_layer_is_a_map_error(tmp_path):
    good = tmp_path / "g.npz"
    _bare(np.zeros((3, 4), bool)).save(good)
    with np.load(good) as z:
        layers = dict(z)
    layers["clearance"] = np.zeros((3, 5), np.float32)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **layers)
    with pytest.raises(MapError, match="bad.npz is not a valid grid: Grid.clearance has shape"):
        Grid.load(bad)


def test_nearest_free_is_nearest():
    b = np.ones((20, 20), bool)
    b[3, 17] = False
    b[15, 2] = False
    g = _bare(b)
    assert g.nearest_free(16, 5) == (17, 3)
    assert g.nearest_free(0, 19) == (2, 15)


# ---- bad input -------------------------------------------------------------------------


def test_missing_file(tmp_path):
    with pytest.raises(MapError, match="not found"):
        load_map(tmp_path / "x.osm")


def test_unsupported_suffix(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("hello")
    with pytest.raises(MapError, match="unsupported"):
        load_map(p)


def test_empty_box_gives_empty_grid_and_warning():
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        g = load_map(bbox="26.9301,60.5301,26.9302,60.5302", cell="1m")
    assert g.n_buildings == 0 and not g.occupied.any()
    assert any("no building" in str(x.message) for x in w)


@pytest.mark.parametrize(
    "bbox, match",
    [
        ("26.97,60.52,26.93,60.54", "inverted"),
        ("26.93,60.54,26.97,60.52", "inverted"),
        ("10,10,11,11", "outside the data"),
        ("1,2,3", "W,S,E,N"),
        ("a,b,c,d", "W,S,E,N"),
        ("0,0,200,1", "outside lon"),
    ],
)
def test_bad_bbox(bbox, match):
    with pytest.raises((MapError, ParameterError), match=match):
        load_map(bbox=bbox)


@pytest.mark.parametrize("cell", ["0m", "-5m", "0deg", "abc", "5km"])
def test_bad_cell(cell):
    with pytest.raises(ParameterError):
        load_map(cell=cell)


def test_too_many_cells():
    with pytest.raises(ParameterError, match="exceeds the limit"):
        load_map(cell="0.05m")


def test_negative_margin():
    with pytest.raises(ParameterError, match="margin"):
        load_map(margin=-1)


def test_parse_length():
    assert parse_length("5m", what="c", allow=("deg", "m")) == (5.0, "m")
    assert parse_length("1e-4deg", what="c", allow=("deg", "m")) == (1e-4, "deg")
    assert parse_length("2", what="m", allow=("m", "cells")) == (2.0, "cells")
    with pytest.raises(ParameterError):
        parse_length("inf", what="c", allow=("m",))


def test_bare_georef_has_no_lonlat():
    with pytest.raises(MapError):
        GeoRef("none", 1.0).cell_to_lonlat(0, 0)
    assert math.isclose(GeoRef("none", 2.0).polyline_length_m(np.array([[0, 0], [3, 4]])), 10.0)


@pytest.mark.slow(12)
def test_a_deferred_clearance_is_computed_on_first_read_and_kept_deferred_when_copied(tmp_path):
    # load_map defers the clearance layer (a distance transform nothing in a plan reads):
    # it must be the layer scipy gives when read, read-only, computed once, and survive
    # replace, with_cost, pickling and save / load unchanged.
    import io
    import pickle

    from scipy import ndimage

    from uavpath.world.grid import DeferredClearance

    grid = load_map(cell="5m")
    assert "clearance" not in grid.__dict__  # not computed by loading
    sx, sy = grid.georef.cell_size_m
    copy = grid.replace(meta={**grid.meta, "x": 1}).with_cost(np.ones(grid.shape))
    assert "clearance" not in copy.__dict__
    ref = ndimage.distance_transform_edt(~grid.buildings, sampling=(sy, sx)).astype(np.float32)
    c = grid.clearance
    assert np.array_equal(c, ref) and c.dtype == np.float32 and not c.flags.writeable
    assert grid.clearance is c  # computed once
    assert np.array_equal(copy.clearance, ref)
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
        back = pickle.loads(pickle.dumps(load_map(cell="5m"), protocol=protocol))
        assert np.array_equal(back.clearance, ref)
    # read or not, a deferred layer follows the buildings of a replaced grid
    none = np.zeros(grid.shape, bool)
    assert np.all(np.isinf(grid.replace(buildings=none, occupied=none).clearance))
    # two threads reading it first get one layer
    from concurrent.futures import ThreadPoolExecutor

    fresh = load_map(cell="5m")
    with ThreadPoolExecutor(2) as ex:
        a, b = ex.map(lambda _: fresh.clearance, range(2))
    assert a is b is fresh.clearance
    buf = io.BytesIO()
    load_map(cell="5m").save(buf)
    buf.seek(0)
    assert np.array_equal(Grid.load(buf).clearance, ref)
    # given by hand, too; and the layer follows the grid's buildings, not the caller's array
    b = np.zeros((5, 6), bool)
    b[2, 3] = True
    g = Grid(b, b, DeferredClearance((2.0, 1.0)), GeoRef("none", 1.0))
    b[:] = True
    assert g.clearance[2, 3] == 0 and g.clearance[0, 3] == 4.0 and g.clearance[2, 0] == 3.0
    with pytest.raises(AttributeError):
        _ = g.no_such_layer


def test_a_saved_grid_keeps_a_deferred_clearance_deferred_and_gives_the_same_layer(tmp_path):
    # issue 22: `grid --out` computed the clearance layer to save it: one distance transform
    # a SIGTERM waited for (tens of seconds on a 132 M-cell box) and 4 incompressible bytes
    # a cell (413 MB of a 413 MB file). A deferred layer is saved as an empty one; read back
    # it is the distance transform of the loaded buildings, in the unit it was saved in.
    from scipy import ndimage

    from uavpath.world.grid import DeferredClearance

    for cell in ("5m", "1e-4deg"):
        grid = load_map(cell=cell)
        sx, sy = grid.georef.cell_size_m
        path = tmp_path / f"{cell}.npz"
        grid.save(path)
        assert "clearance" not in grid.__dict__  # saving did not compute it
        with np.load(path) as z:
            assert z["clearance"].shape == (0, 0)
            # a reader of before this format builds a Grid of the layers it finds: refused,
            # not a layer rebuilt in cells under the file's unit of metres
            with pytest.raises(ParameterError, match="clearance has shape"):
                Grid(z["occupied"], z["buildings"], z["clearance"], grid.georef)
        back = Grid.load(path)
        assert "clearance" not in back.__dict__
        ref = ndimage.distance_transform_edt(~grid.buildings, sampling=(sy, sx))
        assert np.array_equal(back.clearance, ref.astype(np.float32)), cell
        assert back.clearance_unit == grid.clearance_unit == "m"
        _ = grid.clearance  # read before saving: still saved deferred, the same layer
        grid.save(path)
        assert np.array_equal(Grid.load(path).clearance, grid.clearance)
    # a layer given as an array is written as it is (it need not be a distance transform)
    b = np.zeros((5, 6), bool)
    b[2, 3] = True
    mine = np.full(b.shape, 7.0, np.float32)
    Grid(b, b, mine, GeoRef("none", 1.0)).save(tmp_path / "mine.npz")
    assert np.array_equal(Grid.load(tmp_path / "mine.npz").clearance, mine)
    # and so is a deferred one whose sampling the file's georeference and unit do not give
    g = Grid(b, b, DeferredClearance((2.0, 1.0)), GeoRef("none", 1.0))
    g.save(tmp_path / "d.npz")
    with np.load(tmp_path / "d.npz") as z:
        assert z["clearance"].shape == b.shape
    assert Grid.load(tmp_path / "d.npz").clearance[0, 3] == 4.0
