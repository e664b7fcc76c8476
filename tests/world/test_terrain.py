"""Terrain: DEM files -> the bilinear ground surface, its exact maxima and clearances.

Every expected value is computed apart from the module: the SRTM tile is read here with
rasterio, its voids are filled by this file's own loop, the surface is scipy's
``RegularGridInterpolator`` over the samples, points are projected with pyproj, and maxima
and minima come from dense sampling refined by zooming in on every local extreme (see
:func:`_dense`).
"""

from pathlib import Path

import numpy as np
import osmium
import pyproj
import pytest
import rasterio
import shapely
from affine import Affine
from scipy.interpolate import RegularGridInterpolator

from uavpath.errors import MapError, ParameterError
from uavpath.world.envelope import negated
from uavpath.world.georef import GeoRef, make_georef, utm_crs_for
from uavpath.world.terrain import BOUND_M, grid_lonlat_box, read_terrain

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
HGT = SHARED / "dem" / "N43E007.hgt"
OSM = SHARED / "osm" / "monaco.osm.pbf"

pytestmark = pytest.mark.skipif(
    not (HGT.exists() and OSM.exists()), reason="the shared Monaco DEM and OSM extract are absent"
)

#: How close an exact maximum must come to the densely sampled one, metres.
EXACT_M = 1e-6


# --- the reference surface ---------------------------------------------------------------


def _fill_reference(z, void):
    """Voids filled ring by ring, each from the highest of its valid 8-neighbours as they
    were before the ring, by plain loops over the void samples."""
    z = z.copy()
    left = set(zip(*np.nonzero(void), strict=True))
    rows, cols = z.shape
    while left:
        ring = {}
        for r, c in left:
            around = [
                z[rr, cc]
                for rr in (r - 1, r, r + 1)
                for cc in (c - 1, c, c + 1)
                if (rr, cc) != (r, c) and 0 <= rr < rows and 0 <= cc < cols and (rr, cc) not in left
            ]
            if around:
                ring[(r, c)] = max(around)
        assert ring, "a void area with no valid sample around it"
        for (r, c), value in ring.items():
            z[r, c] = value
        left -= ring.keys()
    return z


class Reference:
    """The tile as rasterio reads it, and its bilinear surface between sample centres."""

    def __init__(self, path):
        with rasterio.open(path) as src:
            self.raw = src.read(1).astype(np.float64)
            self.transform = src.transform
            self.nodata = src.nodata
        rows, cols = self.raw.shape
        t = self.transform
        # Pixel centres: on whole multiples of 3 arc-seconds for SRTM (checked in a test).
        self.lon = t.c + t.a * (np.arange(cols) + 0.5)
        self.lat = t.f + t.e * (np.arange(rows) + 0.5)
        self.void = self.raw == self.nodata
        self.filled = _fill_reference(self.raw, self.void)
        self.rgi = RegularGridInterpolator((self.lat[::-1], self.lon), self.filled[::-1])
        # Samples above their four neighbours: where a region's maximum can be a sample
        # inside it rather than a point of its outline.
        z = np.pad(self.filled, 1, constant_values=np.inf)
        mid = z[1:-1, 1:-1]
        self.peak = (
            (mid > z[:-2, 1:-1]) & (mid > z[2:, 1:-1]) & (mid > z[1:-1, :-2]) & (mid > z[1:-1, 2:])
        )

    def __call__(self, lon, lat):
        lon, lat = np.broadcast_arrays(np.asarray(lon, float), np.asarray(lat, float))
        return self.rgi(np.column_stack([lat.ravel(), lon.ravel()])).reshape(lon.shape)

    def nodes(self, box, peaks=False):
        """(lon, lat, height) of the samples inside a lon/lat box (only the peaks)."""
        w, s, e, n = box
        c = np.nonzero((self.lon >= w) & (self.lon <= e))[0]
        r = np.nonzero((self.lat >= s) & (self.lat <= n))[0]
        rr, cc = np.meshgrid(r, c, indexing="ij")
        rr, cc = rr.ravel(), cc.ravel()
        if peaks:
            rr, cc = rr[self.peak[rr, cc]], cc[self.peak[rr, cc]]
        return self.lon[cc], self.lat[rr], self.filled[rr, cc]


def _dense(a, b, value, *, sign=1.0, n=401, keep=0.2, rounds=9):
    """``max`` (``sign=1``) or ``min`` (``sign=-1``) of ``value(seg, t)`` over ``t`` in
    [0, 1] for each segment: ``n`` samples, then every local extreme within ``keep`` of the
    best is zoomed in on (21 samples across the bracket of its neighbours, nine times over:
    a bracket of 1e-11 of the segment at the end). ``a``, ``b`` give only the count."""
    count = len(a)
    t = np.broadcast_to(np.linspace(0.0, 1.0, n), (count, n))
    seg = np.broadcast_to(np.arange(count)[:, None], (count, n))
    v = sign * value(seg, t)
    best = v.max(axis=1)
    pad = np.pad(v, ((0, 0), (1, 1)), constant_values=-np.inf)
    # A local extreme: not below its left neighbour, above its right one (the last sample
    # of a plateau: a flat sea edge gives one candidate, not all of its samples).
    local = (v >= pad[:, :-2]) & (v > pad[:, 2:]) & (v >= best[:, None] - keep)
    si, ki = np.nonzero(local)
    lo = t[si, np.maximum(ki - 1, 0)]
    hi = t[si, np.minimum(ki + 1, n - 1)]
    found = v[si, ki]
    for _ in range(rounds):
        tt = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, 21)
        vv = sign * value(np.broadcast_to(si[:, None], tt.shape), tt)
        k = vv.argmax(axis=1)
        found = np.maximum(found, vv.max(axis=1))
        rows = np.arange(len(si))
        lo, hi = tt[rows, np.maximum(k - 1, 0)], tt[rows, np.minimum(k + 1, 20)]
    np.maximum.at(best, si, found)
    return sign * best


def _header_box(path):
    box = osmium.io.Reader(str(path), osmium.osm.osm_entity_bits.NOTHING).header().box()
    return (box.bottom_left.lon, box.bottom_left.lat, box.top_right.lon, box.top_right.lat)


@pytest.fixture(scope="module")
def ref():
    return Reference(HGT)


@pytest.fixture(scope="module")
def monaco():
    """The Monaco extract's box (its OSM header), a 5 m UTM grid over it, the terrain read
    over that grid, and the grid's cell maxima."""
    box = _header_box(OSM)
    geo, width, height = make_georef(box, 5.0, "m")
    terrain = read_terrain(HGT, bbox=grid_lonlat_box(geo, (height, width)))
    return box, geo, (height, width), terrain, terrain.cell_max(geo, (height, width))


def _cell_edges(geo, xs, ys):
    """The four edges of each cell, as segments in the grid's native plane: (4 n, 2) x 2."""
    ox, oy, c = geo.origin[0], geo.origin[1], geo.cell
    x0, y0 = ox + xs * c, oy + ys * c
    x1, y1 = x0 + c, y0 + c
    a = np.concatenate([np.c_[x0, y0], np.c_[x1, y0], np.c_[x1, y1], np.c_[x0, y1]])
    b = np.concatenate([np.c_[x1, y0], np.c_[x1, y1], np.c_[x0, y1], np.c_[x0, y0]])
    return a, b


def _to_lonlat(geo):
    if geo.kind == "degree":
        return lambda x, y: (x, y)
    tr = pyproj.Transformer.from_crs(geo.crs, "EPSG:4326", always_xy=True)
    return tr.transform


def _cells_dense_max(ref, geo, xs, ys):
    """The highest point of the reference surface over each cell's square: its edges
    (straight in the grid's CRS, every point projected) and the samples inside; and the
    highest over the edges alone."""
    to_lonlat = _to_lonlat(geo)
    a, b = _cell_edges(geo, xs, ys)

    def value(seg, t):
        x = a[seg, 0] + (b[seg, 0] - a[seg, 0]) * t
        y = a[seg, 1] + (b[seg, 1] - a[seg, 1]) * t
        return ref(*to_lonlat(x, y))

    edges = _dense(a, b, value).reshape(4, -1).max(axis=0)
    outline = edges.copy()
    # The samples inside, placed exactly in the grid's plane.
    lon, lat, z = ref.nodes(ref_box(geo, xs, ys))
    if geo.kind == "degree":
        x, y = lon, lat
    else:
        x, y = pyproj.Transformer.from_crs("EPSG:4326", geo.crs, always_xy=True).transform(lon, lat)
    fx = (np.asarray(x) - geo.origin[0]) / geo.cell
    fy = (np.asarray(y) - geo.origin[1]) / geo.cell
    for k, (cx, cy) in enumerate(zip(xs, ys, strict=True)):
        inside = (fx >= cx) & (fx <= cx + 1) & (fy >= cy) & (fy <= cy + 1)
        if inside.any():
            edges[k] = max(edges[k], z[inside].max())
    return edges, outline


def ref_box(geo, xs, ys):
    """A lon/lat box around the cells."""
    return grid_lonlat_box(
        GeoRef(
            geo.kind,
            geo.cell,
            (geo.origin[0] + xs.min() * geo.cell, geo.origin[1] + ys.min() * geo.cell),
            geo.crs,
        ),
        (int(ys.max() - ys.min() + 1), int(xs.max() - xs.min() + 1)),
    )


def _random_points_in_cells(geo, xs, ys, per, rng):
    fx = xs[:, None] + rng.random((len(xs), per))
    fy = ys[:, None] + rng.random((len(ys), per))
    x = geo.origin[0] + fx * geo.cell
    y = geo.origin[1] + fy * geo.cell
    return _to_lonlat(geo)(x, y)


# --- the surface -------------------------------------------------------------------------


def test_srtm_samples_are_on_whole_arc_seconds(ref):
    # GDAL's transform for the .hgt: pixel centres on 7 E ... 8 E and 44 N ... 43 N, every
    # 3 arc-seconds: the samples are points, and the surface passes through them.
    assert ref.raw.shape == (1201, 1201)
    assert np.allclose(ref.lon, 7.0 + np.arange(1201) / 1200, atol=1e-12, rtol=0)
    assert np.allclose(ref.lat, 44.0 - np.arange(1201) / 1200, atol=1e-12, rtol=0)


def test_ground_at_is_the_bilinear_surface(ref, monaco):
    box, _, _, terrain, _ = monaco
    rng = np.random.default_rng(1)
    lon = rng.uniform(box[0], box[2], 20_000)
    lat = rng.uniform(box[1], box[3], 20_000)
    # (To rounding: a sample coordinate carries ~1e-12 of rounding, times slopes of a few
    # hundred metres per sample near the filled voids.)
    assert np.allclose(terrain.ground_at(lon, lat), ref(lon, lat), atol=1e-8, rtol=0)
    # At the samples themselves, the file's heights (not voids: those are filled).
    lon, lat, _ = ref.nodes(box)
    col = np.rint((lon - 7.0) * 1200).astype(int)
    row = np.rint((44.0 - lat) * 1200).astype(int)
    known = ~ref.void[row, col]
    got = terrain.ground_at(7.0 + col[known] / 1200, 44.0 - row[known] / 1200)
    assert np.allclose(got, ref.raw[row[known], col[known]], atol=1e-8, rtol=0)
    # A scalar gives a scalar; shapes broadcast.
    assert np.ndim(terrain.ground_at(7.42, 43.74)) == 0
    assert terrain.ground_at([[7.42], [7.43]], [43.74, 43.75, 43.76]).shape == (2, 3)


def test_heights_are_above_the_geoid_and_never_a_void(monaco):
    box, geo, shape, terrain, cells = monaco
    assert terrain.datum == "EGM96 geoid (SRTM)"
    # Monaco runs from the sea (SRTM reads a few metres below 0 over water) to the hills.
    assert -10 < cells.min() < 5
    assert 1000 < cells.max() < 1200
    assert (cells > -100).all()  # -32768 never read as a height


# --- cell maxima -------------------------------------------------------------------------


def test_cell_max_is_never_below_the_surface_in_the_cell(ref, monaco):
    _, geo, (height, width), _, cells = monaco
    rng = np.random.default_rng(2)
    xs = rng.integers(0, width, 3000)
    ys = rng.integers(0, height, 3000)
    lon, lat = _random_points_in_cells(geo, xs, ys, 8, rng)
    # The square's corners too: where the surface slopes, one of them is above the centre.
    corners = np.array([[0, 0], [1, 0], [0, 1], [1, 1]])
    cx = geo.origin[0] + (xs[:, None] + corners[:, 0]) * geo.cell
    cy = geo.origin[1] + (ys[:, None] + corners[:, 1]) * geo.cell
    clon, clat = _to_lonlat(geo)(cx, cy)
    surface = np.concatenate([ref(lon, lat), ref(clon, clat)], axis=1)
    assert (cells[ys, xs][:, None] >= surface - 1e-9).all()


def test_cell_range_is_the_two_passes_bit_for_bit(ref, monaco):
    # The envelope's one pass for the lowest and the highest ground of each cell gives what
    # the two passes it replaces gave: cell_max, and cell_max of the terrain upside down.
    _, geo, (height, width), terrain, cells = monaco
    low, high = terrain.cell_range(geo, (height, width))
    assert high.dtype == cells.dtype and high.tobytes() == cells.tobytes()
    upside_down = -negated(terrain).cell_max(geo, (height, width))
    assert low.tobytes() == upside_down.tobytes()
    # and it is the lowest ground: never above the surface anywhere in the cell, and
    # below the highest wherever the ground slopes (the sea, a third of the box, is flat)
    rng = np.random.default_rng(12)
    xs, ys = rng.integers(0, width, 3000), rng.integers(0, height, 3000)
    lon, lat = _random_points_in_cells(geo, xs, ys, 8, rng)
    assert (low[ys, xs][:, None] <= ref(lon, lat) + 1e-9).all()
    assert (low < high).mean() > 0.5


def test_cell_range_over_two_surfaces_is_the_two_passes(tmp_path, ref):
    # Each surface's minima and maxima from one pass, combined as cell_max combines them.
    r0, r1, c0, c1 = _box_samples(BOX)
    srtm = _srtm_tile(tmp_path, ref, "srtm.tif", r0 - 2, r1 + 2, c0 - 2, c1 + 2)
    utm, _ = _utm_tile(tmp_path, "utm.tif", (7.425, 43.73, 7.445, 43.755), 30.0, _hills)
    terrain = read_terrain([srtm, utm], bbox=BOX)
    assert len(terrain.surfaces) == 2
    geo, w, h = make_georef((7.42, 43.735, 7.44, 43.75), 5.0, "m")
    low, high = terrain.cell_range(geo, (h, w))
    assert high.tobytes() == terrain.cell_max(geo, (h, w)).tobytes()
    assert low.tobytes() == (-negated(terrain).cell_max(geo, (h, w))).tobytes()
    assert (low < high).mean() > 0.9


def _test_cells(ref, geo, shape, rng, count):
    """Cells of three kinds: with a DEM sample inside, crossed by a DEM grid line, any."""
    height, width = shape
    box = grid_lonlat_box(geo, shape)

    def cells_of(lon, lat):
        if geo.kind == "degree":
            x, y = lon, lat
        else:
            tr = pyproj.Transformer.from_crs("EPSG:4326", geo.crs, always_xy=True)
            x, y = tr.transform(lon, lat)
        nx = np.floor((np.asarray(x) - geo.origin[0]) / geo.cell).astype(int)
        ny = np.floor((np.asarray(y) - geo.origin[1]) / geo.cell).astype(int)
        return nx, ny, (nx >= 0) & (nx < width) & (ny >= 0) & (ny < height)

    nx, ny, ok = cells_of(*ref.nodes(box)[:2])
    pick = rng.choice(np.nonzero(ok)[0], count, replace=False)
    # And cells holding a peak: their maximum is that sample, above their outline.
    px, py, inner = cells_of(*ref.nodes(box, peaks=True)[:2])
    peaks = rng.permutation(np.nonzero(inner)[0])[:count]
    with_node = (np.r_[nx[pick], px[peaks]], np.r_[ny[pick], py[peaks]])
    # Crossed by a grid line: the cell's corners fall in different DEM patches.
    xs = rng.integers(0, width, 20 * count)
    ys = rng.integers(0, height, 20 * count)
    cx = geo.origin[0] + (xs + np.array([[0], [1]])) * geo.cell
    cy = geo.origin[1] + (ys + np.array([[0], [1]])) * geo.cell
    clon, clat = _to_lonlat(geo)(cx, cy)
    crossed = (np.floor((clon[0] - 7) * 1200) != np.floor((clon[1] - 7) * 1200)) | (
        np.floor((44 - clat[0]) * 1200) != np.floor((44 - clat[1]) * 1200)
    )
    crossed_cells = (xs[crossed][:count], ys[crossed][:count])
    anywhere = (rng.integers(0, width, count), rng.integers(0, height, count))
    return (
        np.concatenate([with_node[0], crossed_cells[0], anywhere[0]]),
        np.concatenate([with_node[1], crossed_cells[1], anywhere[1]]),
    )


def test_cell_max_is_the_exact_maximum_not_the_centre(ref, monaco):
    _, geo, shape, _, cells = monaco
    rng = np.random.default_rng(3)
    xs, ys = _test_cells(ref, geo, shape, rng, 60)
    expected, outline = _cells_dense_max(ref, geo, xs, ys)
    got = cells[ys, xs]
    assert (got >= expected - 1e-9).all()
    assert np.abs(got - expected).max() <= EXACT_M
    assert (expected > outline + 0.1).sum() >= 5  # cells whose maximum is a sample inside
    # Not the centre (nor an average, which is below the maximum wherever the cell slopes):
    # over these cells the maximum is well above the centre's height.
    centre = ref(*geo.cell_to_lonlat(xs, ys))
    assert np.median(got - centre) > 0.3
    assert (got - centre).max() > 2.0


def test_cell_max_on_a_degree_grid(ref):
    # Cells of 1e-4 degree are squares in the DEM's own CRS: no chord strays at all.
    box = (7.41, 43.73, 7.44, 43.75)
    geo, width, height = make_georef(box, 1e-4, "deg")
    terrain = read_terrain(HGT, bbox=grid_lonlat_box(geo, (height, width)))
    cells = terrain.cell_max(geo, (height, width))
    rng = np.random.default_rng(4)
    xs, ys = _test_cells(ref, geo, (height, width), rng, 40)
    expected, outline = _cells_dense_max(ref, geo, xs, ys)
    assert (expected > outline + 0.1).sum() >= 1  # a cell whose maximum is a sample inside
    assert (cells[ys, xs] >= expected - 1e-9).all()
    assert np.abs(cells[ys, xs] - expected).max() <= EXACT_M


class RotatedDem:
    """A synthetic DEM in UTM zone 32, its lattice turned 30 degrees to the grid's (rows
    and columns not along the axes), random heights: a grid's edges cross its patches
    diagonally, where the surface along an edge bends most (saddles, vertices inside)."""

    def __init__(self, tmp_path):
        rng = np.random.default_rng(11)
        self.z = np.round(rng.uniform(0.0, 300.0, (60, 60)), 1)
        angle, step = np.radians(30.0), 30.0
        self.x0, self.y0 = 367_000.0, 4_842_500.0
        a, b = step * np.cos(angle), -step * np.sin(angle)
        d, e = -step * np.sin(angle), -step * np.cos(angle)
        self.transform = Affine(a, b, self.x0, d, e, self.y0)
        self.path = _write(
            tmp_path / "rotated.tif",
            self.z,
            self.transform,
            crs="EPSG:32632",
            nodata=None,
            dtype="float64",
        )
        # The bilinear surface over (row, col) of the pixel centres, by the inverse affine.
        rows, cols = self.z.shape
        self.rgi = RegularGridInterpolator(
            (np.arange(rows) + 0.5, np.arange(cols) + 0.5), self.z, bounds_error=True
        )
        self.inverse = ~self.transform
        t = self.transform
        cc, rr = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
        self.node_x = t.a * cc + t.b * rr + t.c
        self.node_y = t.d * cc + t.e * rr + t.f

    def at_xy(self, x, y):
        i = self.inverse
        col, row = i.a * x + i.b * y + i.c, i.d * x + i.e * y + i.f
        pts = np.column_stack([np.ravel(row), np.ravel(col)])
        return self.rgi(pts).reshape(np.shape(x))


def test_cell_max_on_a_dem_turned_to_the_grid(tmp_path):
    dem = RotatedDem(tmp_path)
    geo = GeoRef("metric", 20.0, (367_030.0, 4_840_970.0), "EPSG:32632", None)  # inside it
    height, width = 30, 30
    terrain = read_terrain(dem.path, bbox=grid_lonlat_box(geo, (height, width)))
    cells = terrain.cell_max(geo, (height, width))
    ys, xs = np.mgrid[0:height, 0:width]
    xs, ys = xs.ravel(), ys.ravel()
    a, b = _cell_edges(geo, xs, ys)

    def value(seg, t):
        return dem.at_xy(
            a[seg, 0] + (b[seg, 0] - a[seg, 0]) * t, a[seg, 1] + (b[seg, 1] - a[seg, 1]) * t
        )

    outline = _dense(a, b, value).reshape(4, -1).max(axis=0)
    fx = (dem.node_x.ravel() - geo.origin[0]) / geo.cell
    fy = (dem.node_y.ravel() - geo.origin[1]) / geo.cell
    expected = outline.copy()
    for k, (cx, cy) in enumerate(zip(xs, ys, strict=True)):
        inside = (fx >= cx) & (fx <= cx + 1) & (fy >= cy) & (fy <= cy + 1)
        if inside.any():
            expected[k] = max(expected[k], dem.z.ravel()[inside].max())
    got = cells[ys, xs]
    assert (got >= expected - 1e-9).all()
    assert np.abs(got - expected).max() <= EXACT_M
    # Edges whose highest point is inside them, not at a corner: the parabolas' vertices.
    corners = np.maximum(
        value(np.arange(len(a)), np.zeros(len(a))), value(np.arange(len(a)), np.ones(len(a)))
    )
    assert (_dense(a, b, value) > corners + 0.01).sum() >= 20
    # And legs over it, against dense sampling (the same CRS: straight legs stay straight).
    rng = np.random.default_rng(12)
    lon, lat = _to_lonlat(geo)(
        geo.origin[0] + rng.uniform(0, width * 20.0, (2, 60)),
        geo.origin[1] + rng.uniform(0, height * 20.0, (2, 60)),
    )
    alt = rng.uniform(0, 300, (2, 60))
    legs = terrain.min_clearance_along(
        lon[0], lat[0], alt[0], lon[1], lat[1], alt[1], crs="EPSG:32632"
    )
    fwd = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    pa = np.column_stack(fwd.transform(lon[0], lat[0]))
    pb = np.column_stack(fwd.transform(lon[1], lat[1]))

    def clearance(seg, t):
        x = pa[seg, 0] + (pb[seg, 0] - pa[seg, 0]) * t
        y = pa[seg, 1] + (pb[seg, 1] - pa[seg, 1]) * t
        return alt[0][seg] + (alt[1] - alt[0])[seg] * t - dem.at_xy(x, y)

    expected = _dense(pa, pb, clearance, sign=-1.0, n=2001)
    assert np.abs(legs.clearance - expected).max() <= EXACT_M


def test_cell_max_refuses_cells_outside_the_terrain(monaco):
    box, geo, (height, width), _, _ = monaco
    small = read_terrain(HGT, bbox=box)  # the header's box: the grid's corners stick out
    with pytest.raises(MapError, match=r"does not cover [\d,]+ grid cells, e.g. cell") as e:
        small.cell_max(geo, (height, width))
    assert "\n" not in str(e.value)
    with pytest.raises(ParameterError, match="georeferenced"):
        small.cell_max(GeoRef("none", 1.0), (3, 3))


# --- footprints --------------------------------------------------------------------------


def _random_polygons(rng, box, count):
    """Star-shaped polygons of 3 to 12 vertices, 2 m to 300 m across, some with a hole,
    and two multipolygons."""
    out = []
    w, s, e, n = box
    for k in range(count):
        lon0, lat0 = rng.uniform(w + 0.005, e - 0.005), rng.uniform(s + 0.005, n - 0.005)
        m = rng.integers(3, 13)
        angle = np.sort(rng.uniform(0, 2 * np.pi, m))
        radius = rng.uniform(1, 150) * rng.uniform(0.3, 1.0, m)
        ring = np.c_[
            lon0 + radius * np.cos(angle) / 80_000, lat0 + radius * np.sin(angle) / 111_000
        ]
        poly = shapely.Polygon(ring)
        if k % 5 == 0:
            poly = poly.difference(shapely.Point(lon0, lat0).buffer(radius.min() / 300_000))
        if not poly.is_valid or poly.is_empty:
            poly = poly.convex_hull
        out.append(poly)
    out.append(shapely.union_all([out[0].buffer(1e-4), shapely.box(7.42, 43.74, 7.4205, 43.7404)]))
    out.append(
        shapely.MultiPolygon(
            [shapely.box(7.43, 43.75, 7.4301, 43.7501), shapely.box(7.44, 43.745, 7.4402, 43.7451)]
        )
    )
    return out


def test_max_over_footprints_is_exact(ref, monaco):
    box, _, _, terrain, _ = monaco
    rng = np.random.default_rng(5)
    polys = _random_polygons(rng, box, 120)
    # And footprints around peaks (a sample above its four neighbours): there the highest
    # ground is that sample, inside the footprint, above all of its outline.
    plon, plat, _ = ref.nodes(
        (box[0] + 0.003, box[1] + 0.003, box[2] - 0.003, box[3] - 0.003), True
    )
    for k in rng.permutation(len(plon))[:20]:
        angle = np.sort(rng.uniform(0, 2 * np.pi, 6))
        radius = rng.uniform(4, 25, 6)
        polys.append(
            shapely.convex_hull(
                shapely.MultiPoint(
                    np.c_[
                        plon[k] + radius * np.cos(angle) / 80_000,
                        plat[k] + radius * np.sin(angle) / 111_000,
                    ]
                )
            )
        )
    got = terrain.max_over(polys)
    rings = [r for p in polys for r in _rings(p)]
    owner = np.array([i for i, p in enumerate(polys) for _ in _rings(p)])
    a = np.concatenate([np.asarray(r.coords)[:-1] for r in rings])
    b = np.concatenate([np.asarray(r.coords)[1:] for r in rings])
    edge_owner = np.concatenate([np.full(len(r.coords) - 1, owner[k]) for k, r in enumerate(rings)])

    def value(seg, t):  # edges straight in lon/lat
        return ref(a[seg, 0] + (b[seg, 0] - a[seg, 0]) * t, a[seg, 1] + (b[seg, 1] - a[seg, 1]) * t)

    edge_max = _dense(a, b, value)
    expected = np.full(len(polys), -np.inf)
    np.maximum.at(expected, edge_owner, edge_max)
    outline = expected.copy()
    lon, lat, z = ref.nodes(box)
    for i, p in enumerate(polys):
        inside = shapely.intersects_xy(p, lon, lat)
        if inside.any():
            expected[i] = max(expected[i], z[inside].max())
        # And nothing inside is higher: random points in the polygon.
        pts = shapely.points(rng.uniform(*p.bounds[::2], 400), rng.uniform(*p.bounds[1::2], 400))
        pts = pts[shapely.contains(p, pts)]
        if len(pts):
            xy = shapely.get_coordinates(pts)
            assert (ref(xy[:, 0], xy[:, 1]) <= got[i] + 1e-9).all()
    assert (got >= expected - 1e-9).all()
    assert np.abs(got - expected).max() <= EXACT_M
    # Some polygons hold DEM samples, and for some a sample is the highest point.
    assert sum(shapely.intersects_xy(p, lon, lat).any() for p in polys) >= 20
    assert (expected > outline + 0.1).sum() >= 5


def _rings(p):
    parts = p.geoms if isinstance(p, shapely.MultiPolygon) else [p]
    return [r for q in parts for r in (q.exterior, *q.interiors)]


def test_max_over_refuses_what_is_not_a_polygon(monaco):
    terrain = monaco[3]
    assert terrain.max_over([]).shape == (0,)
    with pytest.raises(ParameterError, match="polygons; item 1 is LineString"):
        terrain.max_over(
            [shapely.box(7.42, 43.74, 7.43, 43.75), shapely.LineString([(7, 43), (7.1, 43)])]
        )
    with pytest.raises(MapError, match="does not cover 1 of the polygons"):
        terrain.max_over([shapely.box(7.6, 43.74, 7.61, 43.75)])


# --- legs --------------------------------------------------------------------------------


def test_min_clearance_along_legs_is_exact(ref, monaco):
    box, _, _, terrain, _ = monaco
    rng = np.random.default_rng(6)
    n = 80
    lon0 = rng.uniform(box[0] + 0.01, box[2] - 0.01, n)
    lat0 = rng.uniform(box[1] + 0.005, box[3] - 0.005, n)
    length = np.exp(rng.uniform(np.log(1.0), np.log(3000.0), n))
    bearing = rng.uniform(0, 2 * np.pi, n)
    lon1 = np.clip(lon0 + length * np.sin(bearing) / 80_500, box[0], box[2])
    lat1 = np.clip(lat0 + length * np.cos(bearing) / 111_100, box[1], box[3])
    alt0 = rng.uniform(0, 700, n)
    alt1 = rng.uniform(0, 700, n)
    got = terrain.min_clearance_along(lon0, lat0, alt0, lon1, lat1, alt1)
    # Legs are straight in the UTM zone of the box (the default), altitude linear along.
    crs = utm_crs_for(0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])).to_string()
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    back = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    a = np.column_stack(fwd.transform(lon0, lat0))
    b = np.column_stack(fwd.transform(lon1, lat1))

    def ground(seg, t):
        return ref(
            *back.transform(
                a[seg, 0] + (b[seg, 0] - a[seg, 0]) * t, a[seg, 1] + (b[seg, 1] - a[seg, 1]) * t
            )
        )

    def clearance(seg, t):
        return alt0[seg] + (alt1 - alt0)[seg] * t - ground(seg, t)

    expected = _dense(a, b, clearance, sign=-1.0, n=2001)
    assert (got.clearance <= expected + 1e-9).all()
    assert np.abs(got.clearance - expected).max() <= EXACT_M
    high = _dense(a, b, ground, n=2001)
    assert (got.ground_max >= high - 1e-9).all()
    assert np.abs(got.ground_max - high).max() <= EXACT_M
    # ``t`` is where the minimum is: the clearance there is the minimum.
    at = clearance(np.arange(n)[:, None], got.t[:, None])[:, 0]
    assert np.abs(at - got.clearance).max() <= EXACT_M
    assert (got.clearance < 0).any() and (got.clearance > 0).any()  # under and over ground


def test_vertical_legs_and_broadcasting(monaco):
    terrain = monaco[3]
    g = terrain.ground_at(7.425, 43.745)
    up = terrain.min_clearance_along(7.425, 43.745, g + 5, 7.425, 43.745, g + 80)
    assert up.clearance == pytest.approx(5.0, abs=1e-9)
    assert up.t == 0.0 and up.ground_max == pytest.approx(g, abs=1e-9)
    down = terrain.min_clearance_along(7.425, 43.745, g + 80, 7.425, 43.745, g - 1)
    assert down.clearance == pytest.approx(-1.0, abs=1e-9) and down.t == 1.0
    many = terrain.min_clearance_along(7.42, 43.74, [100.0, 200.0, 300.0], 7.43, 43.75, 300.0)
    assert many.clearance.shape == (3,)
    assert np.all(np.diff(many.clearance) > 0)
    with pytest.raises(ParameterError, match="finite"):
        terrain.min_clearance_along(7.42, 43.74, np.nan, 7.43, 43.75, 100)
    with pytest.raises(MapError, match="does not cover all of leg 0"):
        terrain.min_clearance_along(7.42, 43.74, 100, 7.62, 43.75, 100)


# --- voids -------------------------------------------------------------------------------


def _box_samples(box):
    """(row, col) ranges of the samples whose patches reach a lon/lat box (N43E007)."""
    w, s, e, n = box
    c0, c1 = int(np.floor((w - 7) * 1200)), int(np.ceil((e - 7) * 1200))
    r0, r1 = int(np.floor((44 - n) * 1200)), int(np.ceil((44 - s) * 1200))
    return r0, r1, c0, c1


def test_voids_are_filled_from_their_highest_neighbours(ref):
    box = _header_box(OSM)
    terrain = read_terrain(HGT, bbox=box)
    r0, r1, c0, c1 = _box_samples(box)
    rows, cols = np.nonzero(ref.void[r0 : r1 + 1, c0 : c1 + 1])
    rows, cols = rows + r0, cols + c0
    assert terrain.voids_filled == len(rows) == 15
    inside = (
        (ref.lon[cols] >= box[0])
        & (ref.lon[cols] <= box[2])
        & (ref.lat[rows] >= box[1])
        & (ref.lat[rows] <= box[3])
    )
    assert inside.sum() == 14  # SOURCE.md's count: voids with their centre in the box
    assert sorted(map(tuple, np.round(terrain.void_lonlat, 9))) == sorted(
        zip(np.round(ref.lon[cols], 9), np.round(ref.lat[rows], 9), strict=True)
    )
    got = terrain.ground_at(ref.lon[cols], ref.lat[rows])
    assert np.allclose(got, ref.filled[rows, cols], atol=1e-8, rtol=0)
    # An isolated void takes the highest of its eight neighbours.
    isolated = 0
    for r, c, value in zip(rows, cols, got, strict=True):
        around = ref.void[r - 1 : r + 2, c - 1 : c + 2]
        if around.sum() == 1:
            isolated += 1
            assert value == pytest.approx(
                ref.raw[r - 1 : r + 2, c - 1 : c + 2][~around].max(), abs=1e-8
            )
    assert isolated == 3
    # The area's inner voids are not filled from their void neighbours' -32768s.
    assert got.min() > 0


def test_voids_can_be_refused(ref):
    box = _header_box(OSM)
    with pytest.raises(
        MapError,
        match=r"N43E007.hgt has 15 voids \(no data\) under the box, e.g. at lon 7\.\d+, "
        r"lat 43\.\d+",
    ) as e:
        read_terrain(HGT, bbox=box, voids="error")
    assert "\n" not in str(e.value)
    # A box with no void in reach reads as it is.
    clean = read_terrain(HGT, bbox=(7.44, 43.72, 7.45, 43.73), voids="error")
    assert clean.voids_filled == 0
    with pytest.raises(ParameterError, match="voids must be one of unknown, fill, error"):
        read_terrain(HGT, bbox=box, voids="zero")


# --- mosaics -----------------------------------------------------------------------------


def from_origin(west, north, xsize, ysize):
    """rasterio's ``from_origin``, written out (affine's ``*`` it uses is deprecated)."""
    return Affine(xsize, 0.0, west, 0.0, -ysize, north)


def _write(path, data, transform, crs="EPSG:4326", nodata=-32768.0, dtype="int16", **kw):
    data = np.asarray(data)
    count = 1 if data.ndim == 2 else data.shape[0]
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=data.shape[-1],
        height=data.shape[-2],
        count=count,
        dtype=dtype,
        crs=crs,
        transform=transform,
        nodata=nodata,
        **kw,
    ) as dst:
        dst.write(data.astype(dtype).reshape(count, *data.shape[-2:]))
    return str(path)


def _srtm_tile(tmp_path, ref, name, r0, r1, c0, c1):
    """Rows r0..r1 and columns c0..c1 (ends included) of the .hgt as a GeoTIFF."""
    t = ref.transform
    transform = from_origin(t.c + c0 * t.a, t.f + r0 * t.e, t.a, -t.e)
    return _write(tmp_path / name, ref.raw[r0 : r1 + 1, c0 : c1 + 1], transform)


BOX = (7.40, 43.725, 7.45, 43.76)  # voids inside, as the tile cuts below cross


def test_tiles_on_one_lattice_mosaic_to_the_whole(tmp_path, ref):
    r0, r1, c0, c1 = _box_samples(BOX)
    rm, cm = (r0 + r1) // 2, (c0 + c1) // 2
    # Two tiles sharing their edge row (as SRTM tiles do), the lower one cut in two
    # without a shared column, and some margin around: the box straddles both cuts.
    tiles = [
        _srtm_tile(tmp_path, ref, "north.tif", r0 - 3, rm, c0 - 3, c1 + 3),
        _srtm_tile(tmp_path, ref, "south_west.tif", rm, r1 + 3, c0 - 3, cm),
        _srtm_tile(tmp_path, ref, "south_east.tif", rm, r1 + 3, cm + 1, c1 + 3),
    ]
    whole = read_terrain(HGT, bbox=BOX)
    mosaic = read_terrain(tiles, bbox=BOX)
    assert len(mosaic.surfaces) == 1 and mosaic.voids_filled == whole.voids_filled > 0
    assert mosaic.datum == "not stated by the file (taken as mean sea level)"
    # a vertical CRS is named with what it is, the words the mission readers take for
    # heights above mean sea level (review, session 14: "EGM96" alone was refused)
    egm = _write(tmp_path / "egm.tif", ref.raw[r0 : r1 + 1, c0 : c1 + 1],
                 rasterio.open(tiles[0]).transform, crs="EPSG:4326+5773")  # fmt: skip
    assert read_terrain(egm).datum == "EGM96 height (mean sea level)"
    # depths (positive down, review 5) are not heights: refused
    depth = _write(tmp_path / "depth.tif", -ref.raw[r0 : r1 + 1, c0 : c1 + 1],
                   rasterio.open(tiles[0]).transform, crs="EPSG:4326+5715")  # fmt: skip
    with pytest.raises(MapError, match=r"vertical CRS \(MSL depth\) gives depths"):
        read_terrain(depth)
    rng = np.random.default_rng(7)
    lon, lat = rng.uniform(BOX[0], BOX[2], 5000), rng.uniform(BOX[1], BOX[3], 5000)
    # The same surface, to rounding: the tiles' origin is the .hgt's to an ulp.
    same = {"atol": 1e-8, "rtol": 0}  # (an origin one ulp apart: 1e-11 sample)
    assert np.allclose(mosaic.ground_at(lon, lat), whole.ground_at(lon, lat), **same)
    geo, w, h = make_georef((7.41, 43.735, 7.44, 43.75), 5.0, "m")
    assert np.allclose(mosaic.cell_max(geo, (h, w)), whole.cell_max(geo, (h, w)), **same)
    legs = (lon[:50], lat[:50], 300.0, lon[50:100], lat[50:100], 400.0)
    assert np.allclose(
        mosaic.min_clearance_along(*legs).clearance,
        whole.min_clearance_along(*legs).clearance,
        **same,
    )
    # A tile missing: the box is not covered, and the part missing is named.
    with pytest.raises(MapError, match=r"nothing covers 7\.4\d*,43\.72\d*,7\.45\d*,43\.74\d*"):
        read_terrain(tiles[:2], bbox=BOX)


def _utm_tile(tmp_path, name, box, spacing, height_fn):
    """A GeoTIFF in UTM zone 32 covering a lon/lat box, heights from ``height_fn(x, y)``
    at its sample points (float32, metres), and its bilinear surface (-inf outside)."""
    tr = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    x, y = tr.transform([box[0], box[2], box[0], box[2]], [box[1], box[1], box[3], box[3]])
    x0, x1 = min(x) - spacing, max(x) + spacing
    y0, y1 = min(y) - spacing, max(y) + spacing
    cols, rows = int((x1 - x0) / spacing) + 1, int((y1 - y0) / spacing) + 1
    cx = x0 + (np.arange(cols) + 0.5) * spacing
    cy = y1 - (np.arange(rows) + 0.5) * spacing
    z = height_fn(*np.meshgrid(cx, cy))
    path = _write(
        tmp_path / name,
        z,
        from_origin(x0, y1, spacing, spacing),
        crs="EPSG:32632",
        nodata=None,
        dtype="float32",
    )
    rgi = RegularGridInterpolator(
        (cy[::-1], cx),
        z.astype(np.float32).astype(float)[::-1],
        bounds_error=False,
        fill_value=-np.inf,
    )

    def surface(lon, lat):
        ex, ey = tr.transform(lon, lat)
        return rgi(np.column_stack([np.ravel(ey), np.ravel(ex)])).reshape(np.shape(lon))

    return path, surface


def _hills(x, y):
    return 150.0 + 120.0 * np.sin(x / 230.0) * np.cos(y / 410.0)


def test_a_tile_in_another_crs_is_a_surface_of_its_own(tmp_path, ref):
    # Tiles in other CRSs are not resampled: each is its own bilinear surface, and where
    # two cover a point the ground is the higher (exactly: no tolerance to state).
    r0, r1, c0, c1 = _box_samples(BOX)
    srtm = _srtm_tile(tmp_path, ref, "srtm.tif", r0 - 2, r1 + 2, c0 - 2, c1 + 2)
    east = (7.425, 43.73, 7.445, 43.755)
    utm, utm_surface = _utm_tile(tmp_path, "utm.tif", east, 30.0, _hills)
    terrain = read_terrain([srtm, utm], bbox=BOX)
    assert len(terrain.surfaces) == 2
    rng = np.random.default_rng(8)
    lon, lat = rng.uniform(east[0], east[2], 3000), rng.uniform(east[1], east[3], 3000)
    expected = np.maximum(ref(lon, lat), utm_surface(lon, lat))
    assert np.allclose(terrain.ground_at(lon, lat), expected, atol=1e-6, rtol=0)
    assert (utm_surface(lon, lat) > ref(lon, lat)).mean() > 0.1  # both surfaces matter
    assert (utm_surface(lon, lat) < ref(lon, lat)).mean() > 0.1
    # Cells inside both: the higher of each surface's exact maximum, each checked alone.
    geo, w, h = make_georef((7.43, 43.735, 7.44, 43.75), 5.0, "m")
    both = terrain.cell_max(geo, (h, w))
    alone = read_terrain(srtm, bbox=BOX).cell_max(geo, (h, w))
    utm_alone = read_terrain(utm, bbox=east).cell_max(geo, (h, w))
    assert np.allclose(both, np.maximum(alone, utm_alone), atol=1e-9, rtol=0)
    xs, ys = rng.integers(0, w, 500), rng.integers(0, h, 500)
    plon, plat = _random_points_in_cells(geo, xs, ys, 6, rng)
    highest = np.maximum(ref(plon, plat), utm_surface(plon, plat))
    assert (both[ys, xs][:, None] >= highest - 1e-6).all()


def test_tiles_in_two_crss_cover_a_box_together(tmp_path, ref):
    # The SRTM tile covers the west of the box, the UTM tile the east, overlapping: the box
    # is covered by the two together, as are the cells and legs across the seam.
    box = (7.41, 43.735, 7.44, 43.75)
    r0, r1, c0, c1 = _box_samples((7.40, 43.73, 7.426, 43.755))
    srtm = _srtm_tile(tmp_path, ref, "west.tif", r0, r1, c0, c1)
    utm, utm_surface = _utm_tile(tmp_path, "east.tif", (7.424, 43.73, 7.445, 43.755), 30.0, _hills)
    terrain = read_terrain([srtm, utm], bbox=box)
    geo, w, h = make_georef(box, 5.0, "m")
    cells = terrain.cell_max(geo, (h, w))
    assert np.isfinite(cells).all()
    rng = np.random.default_rng(9)
    lon0, lat0 = rng.uniform(7.41, 7.42, 40), rng.uniform(43.737, 43.748, 40)
    lon1, lat1 = rng.uniform(7.43, 7.44, 40), rng.uniform(43.737, 43.748, 40)
    alt0, alt1 = rng.uniform(0, 700, 40), rng.uniform(0, 700, 40)
    got = terrain.min_clearance_along(lon0, lat0, alt0, lon1, lat1, alt1)
    # Against the higher of the two where each is defined (the west tile's samples run
    # from column c0 to c1), along legs straight in UTM as the module's are.
    fwd = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    back = pyproj.Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    a = np.column_stack(fwd.transform(lon0, lat0))
    b = np.column_stack(fwd.transform(lon1, lat1))

    def ground(seg, t):
        lon, lat = back.transform(
            a[seg, 0] + (b[seg, 0] - a[seg, 0]) * t, a[seg, 1] + (b[seg, 1] - a[seg, 1]) * t
        )
        west = (lon >= ref.lon[c0]) & (lon <= ref.lon[c1])
        srtm_part = np.where(west, ref(np.clip(lon, ref.lon[c0], ref.lon[c1]), lat), -np.inf)
        return np.maximum(srtm_part, utm_surface(lon, lat))

    def clearance(seg, t):
        return alt0[seg] + (alt1 - alt0)[seg] * t - ground(seg, t)

    assert np.isfinite(ground(np.arange(40)[:, None], np.linspace(0, 1, 101)[None, :])).all()
    high = _dense(a, b, ground, n=2001)
    assert np.abs(got.ground_max - high).max() <= EXACT_M
    low = _dense(a, b, clearance, sign=-1.0, n=2001)
    assert np.abs(got.clearance - low).max() <= EXACT_M
    # With a gap between the two instead, the gap is named.
    r0, r1, c0, c1 = _box_samples((7.40, 43.73, 7.42, 43.755))
    short = _srtm_tile(tmp_path, ref, "short.tif", r0, r1, c0, c1)
    with pytest.raises(MapError, match=r"nothing covers 7\.42\d*,43\.735,7\.42\d*,43\.75"):
        read_terrain([short, utm], bbox=box)


# --- bad input ---------------------------------------------------------------------------


def test_a_box_outside_the_tile_is_refused_with_the_part_uncovered():
    with pytest.raises(
        MapError,
        match=r"does not cover all of the box 7\.9,43\.5,8\.1,43\.6: "
        r"nothing covers 8,43\.5,8\.1,43\.6",
    ):
        read_terrain(HGT, bbox=(7.9, 43.5, 8.1, 43.6))
    with pytest.raises(MapError, match=r"does not cover the box 9,43\.5,9\.1,43\.6 at all"):
        read_terrain(HGT, bbox=(9.0, 43.5, 9.1, 43.6))
    for bad in [(7.5, 43.5, 7.4, 43.6), (7.4, 43.5, 7.5), (7.4, 43.5, 7.5, 91), "7,43,8,44"]:
        with pytest.raises(ParameterError, match="bbox"):
            read_terrain(HGT, bbox=bad)
    with pytest.raises(ParameterError, match="at least one"):
        read_terrain([])


def _lonlat_tile(tmp_path, name, data, **kw):
    return _write(tmp_path / name, data, from_origin(7.0, 44.0, 0.01, 0.01), **kw)


def test_bad_files_give_one_line_naming_the_file(tmp_path):
    text = tmp_path / "notes.tif"
    text.write_text("not a raster\n")
    truncated = tmp_path / "N43E007.hgt"
    truncated.write_bytes(HGT.read_bytes()[:100_000])
    hills = np.full((20, 20), 100)
    no_crs = _lonlat_tile(tmp_path, "nocrs.tif", hills, crs=None)
    feet = _lonlat_tile(tmp_path, "feet.tif", hills)
    with rasterio.open(feet, "r+") as dst:
        dst.units = ["ft"]
    ellipsoid = _lonlat_tile(tmp_path, "ellipsoid.tif", hills, crs="EPSG:4979")
    empty = _lonlat_tile(tmp_path, "void.tif", np.full((20, 20), -32768))
    cases = [
        (tmp_path / "missing.hgt", "no such file"),
        (tmp_path, "is a directory"),
        (text, "cannot read terrain"),
        (truncated, "cannot read terrain"),
        (no_crs, "has no CRS"),
        (feet, "heights in 'ft': they must be metres"),
        (ellipsoid, "above the ellipsoid"),
        (empty, "voids with no valid sample"),
    ]
    for path, message in cases:
        with pytest.raises(MapError, match=message) as e:
            read_terrain(path, bbox=(7.02, 43.85, 7.1, 43.9))
        assert "\n" not in str(e.value)
        assert Path(path).name in str(e.value)


def test_band_1_of_several_and_scale_offset(tmp_path):
    layers = np.stack([np.full((20, 20), 100), np.full((20, 20), 7)])
    bands = _lonlat_tile(tmp_path, "rgb.tif", layers, dtype="int16")
    with pytest.warns(UserWarning, match="rgb.tif has 2 bands; band 1 holds the heights"):
        terrain = read_terrain(bands, bbox=(7.02, 43.85, 7.1, 43.9))
    assert terrain.ground_at(7.05, 43.87) == 100
    # Decimetres stored as integers, with GDAL's scale and offset: read as metres.
    dm = _lonlat_tile(tmp_path, "dm.tif", np.full((20, 20), 1234))
    with rasterio.open(dm, "r+") as dst:
        dst.scales, dst.offsets = [0.1], [-3.0]
    assert read_terrain(dm, bbox=(7.02, 43.85, 7.1, 43.9)).ground_at(7.05, 43.87) == pytest.approx(
        120.4
    )


def test_the_bound_is_stated_and_small():
    # The chords' bound is part of every maximum; it is far below SRTM's metres of error.
    assert 0 < BOUND_M <= 1e-6


def test_without_a_box_every_tile_is_read_whole(tmp_path):
    path = _lonlat_tile(tmp_path, "small.tif", np.arange(400).reshape(20, 20))
    terrain = read_terrain(path)
    # The surface spans the samples, the pixels' centres: half a pixel inside the file's
    # bounds on every side.
    assert terrain.bbox == pytest.approx((7.005, 43.805, 7.195, 43.995), abs=1e-9)
    assert terrain.ground_at(7.005, 43.995) == pytest.approx(0.0, abs=1e-9)
    assert terrain.ground_at(7.015, 43.985) == pytest.approx(21.0, abs=1e-9)
    assert terrain.ground_at(7.01, 43.99) == pytest.approx(10.5, abs=1e-9)
    with pytest.raises(MapError, match="does not cover 1 of the points"):
        terrain.ground_at(7.001, 43.999)


def test_spot_heights_above_the_dem_raise_the_patch_they_stand_in(ref, monaco):
    # issue 22 (hostile pass, session 14): with --terrain the map's spot heights were
    # dropped, and SRTM3 is 17 m under Mont Gros' (671 against 688 m): a leg at 684 m AMSL
    # over the summit passed. The four samples around a spot above the surface are raised to
    # its elevation; the reference is the rasterio-read tile so raised, interpolated.
    from uavpath.world.osm import Spot

    _, _, _, terrain, _ = monaco
    gros = Spot("n1080669053", 7.4431140, 43.7657459, 688.0, "Mont Gros")
    low = Spot("n2", 7.42, 43.74, -50.0, "under the DEM")
    raised = terrain.with_spots([gros, low])
    assert [(p.osm_id, round(lift, 3)) for p, lift in raised.raised_by] == [
        ("n1080669053", round(688.0 - float(ref(gros.lon, gros.lat)), 3))
    ]
    z = ref.filled.copy()
    c = int((gros.lon - ref.lon[0]) * 1200)
    r = int((ref.lat[0] - gros.lat) * 1200)
    z[r : r + 2, c : c + 2] = np.maximum(z[r : r + 2, c : c + 2], 688.0)
    want = RegularGridInterpolator((ref.lat[::-1], ref.lon), z[::-1])
    rng = np.random.default_rng(3)
    lon = rng.uniform(gros.lon - 0.003, gros.lon + 0.003, 5000)
    lat = rng.uniform(gros.lat - 0.003, gros.lat + 0.003, 5000)
    got = raised.ground_at(lon, lat)
    assert np.allclose(got, want(np.column_stack([lat, lon])), atol=1e-8, rtol=0)
    # over the whole patch at least the spot's height; beyond it the DEM as it was
    inside = (np.floor((lon - ref.lon[0]) * 1200) == c) & (np.floor((ref.lat[0] - lat) * 1200) == r)
    assert inside.any() and (got[inside] >= 688.0 - 1e-9).all()
    far = np.hypot(lon - gros.lon, lat - gros.lat) > 0.0025  # beyond the patches around
    assert np.allclose(got[far], ref(lon[far], lat[far]), atol=1e-8, rtol=0)
    # where a vehicle stands it is the DEM's ground; the maxima follow the raised surface
    assert np.allclose(raised.stand_at(lon, lat), ref(lon, lat), atol=1e-8, rtol=0)
    leg = raised.min_clearance_along(gros.lon - 0.002, gros.lat, 684.0, gros.lon + 0.002,
                                     gros.lat, 684.0)  # fmt: skip
    assert float(leg.clearance) == pytest.approx(684.0 - 688.0, abs=BOUND_M + 1e-6)
    # a grid's cells: the highest ground is the raised one, the lowest the DEM's (a ceiling
    # over the raised patch would let a flight climb higher above the real ground)
    geo, width, height = make_georef((7.440, 43.763, 7.446, 43.768), 5.0, "m")
    low_ground, high_ground = raised.cell_range(geo, (height, width))
    assert np.array_equal(low_ground, terrain.cell_range(geo, (height, width))[0])
    assert np.array_equal(high_ground, raised.cell_max(geo, (height, width)))
    assert high_ground.max() >= 688.0 > terrain.cell_max(geo, (height, width)).max()
    assert np.array_equal(-negated(raised).cell_max(geo, (height, width)), low_ground)
    # a spot under the surface, or none, leaves the terrain as it is
    assert terrain.with_spots([low]) is terrain and terrain.with_spots([]) is terrain
    assert raised.for_thread().stand_at(gros.lon, gros.lat) == terrain.ground_at(gros.lon, gros.lat)


def test_a_spot_on_a_line_of_samples_raises_the_same_ground_whatever_the_window():
    # review (session 14): a spot on a meridian of samples (7.445 E: sample 534 of the tile)
    # fell in the patch east of it in one window and west of it in another (its sample
    # column read 7.0000000000000275 or 174.9999999999996), so a grid and a flight's check
    # raised different ground. Both patches are raised now, in every window.
    from uavpath.world.osm import Spot

    spot = Spot("n9", 7.445, 43.7505, 900.0, "on the line")
    got = []
    for box in ((7.440, 43.745, 7.446, 43.755), (7.3, 43.7, 7.5, 43.8)):
        t = read_terrain(HGT, bbox=box).with_spots([spot])
        got.append(t.ground_at([7.4445, 7.4455, 7.445], [43.7505] * 3))
    assert np.array_equal(got[0], got[1])
    assert (got[0] >= 900.0 - 1e-9).all()
