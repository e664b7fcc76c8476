"""The third dimension at the command line: the measurement that opened it, and refusals.

The default mission over Monaco flies at 50 m above a take-off on the coast; with the real
terrain (SRTM3, read from ``../shared``) much of it is under the hillside. Without a DEM the
map's own spot heights must stop it; with one the 3D check must.
"""

import json
from pathlib import Path

import pytest

from tests.safety.terrain_reference import Dem, read_wpl_amsl
from uavpath.cli import main

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
OSM = str(SHARED / "data" / "osm" / "monaco.osm.pbf")
DEM = str(SHARED / "data" / "dem" / "N43E007.hgt")
BOX = "7.415,43.728,7.428,43.738"  # a crop of the city: a quick grid

pytestmark = pytest.mark.skipif(not Path(DEM).exists(), reason="../shared/data is not there")


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow(20)
def test_the_flat_default_mission_is_refused_by_the_spot_heights_and_by_the_dem(tmp_path, capsys):
    out = tmp_path / "flat"
    code, _, err = run(["plan", "--map", OSM, "--algorithm", "astar", "--out", str(out)], capsys)
    assert code == 1, err
    assert "spot height" in err and "--assume-flat" in err
    assert not (out / "astar.waypoints").exists()
    code, _, err = run(
        ["plan", "--map", OSM, "--algorithm", "astar", "--assume-flat", "--out", str(out)], capsys
    )
    assert code == 0, err
    # what was flown under the ground: measured with rasterio, not with uavpath's reader
    import shapely

    pts = read_wpl_amsl(out / "astar.waypoints")
    dem = Dem(DEM)
    # over known ground: the check's figures leave out the legs over the DEM's voids
    voids = _void_patches(None)
    deepest = min(
        p[2] - float(dem.ground([p[0]], [p[1]])[0])
        for p in pts
        if not shapely.intersects(voids, shapely.Point(p[0], p[1]))
    )
    assert deepest < -100.0  # a waypoint inside the hill
    # check without the DEM: the spot heights say the same, unless told the ground is flat
    code, text, err = run(["check", str(out / "astar.waypoints"), "--map", OSM], capsys)
    assert code == 1 and "spot height" in text.splitlines()[-1], (text, err)
    code, _, err = run(
        ["check", str(out / "astar.waypoints"), "--map", OSM, "--assume-flat"], capsys
    )
    assert code == 0, err
    code, text, err = run(
        ["check", str(out / "astar.waypoints"), "--map", OSM, "--terrain", DEM, "--json"], capsys
    )
    assert code == 1, err
    assert "no --clearance: legs are checked to stay above the ground" in err
    doc = json.loads(text)
    assert not doc["safe"] and "under the ground" in doc["message"]
    assert doc["vertical"]["min_height_above_ground_m"] < deepest + 1e-6


@pytest.mark.parametrize(
    "args, text",
    [
        (["--agl", "30:120"], "--agl needs a terrain"),
        (["--terrain", DEM, "--altitude", "150"], "above the ceiling of 120 m"),
        (["--terrain", DEM, "--agl", "30:150"], "above the ceiling of 120 m"),
        (["--terrain", DEM, "--agl", "30:120", "--altitude", "60"], "two ways to fly"),
        (["--terrain", DEM, "--agl", "120:30"], "--agl must be MIN:MAX"),
        (["--terrain", "no-such.tif"], "terrain file not found: no-such.tif"),
        (["--terrain", DEM, "--assume-flat"], "--assume-flat does not apply with a terrain"),
        (["--terrain", DEM, "--raster", "centre"], "--raster 'centre' does not apply"),
        (["--terrain", DEM, "--margin", "2"], "--margin in cells does not apply"),
        (["--terrain", DEM, "--agl", "30:120", "--algorithm", "de"], "de plans in 2D only"),
        (["--altitude-frame", "amsl"], "--altitude-frame amsl needs --terrain"),
    ],
)
def test_terrain_flags_are_refused_with_one_line(args, text, capsys, tmp_path):
    base = ["plan", "--map", OSM, "--bbox", BOX, "--out", str(tmp_path / "o")]
    if "--algorithm" not in args:
        base += ["--algorithm", "astar"]
    code, _, err = run(base + args, capsys)
    assert code == 2, err
    assert text in err, err
    assert len(err.strip().splitlines()) == 1, err


def test_a_grid_over_a_terrain_is_not_saved(tmp_path, capsys):
    code, _, err = run(
        ["grid", "--map", OSM, "--bbox", BOX, "--terrain", DEM, "--out", str(tmp_path / "g.npz")],
        capsys,
    )
    assert code == 2 and "not saved" in err, err
    assert not (tmp_path / "g.npz").exists()


@pytest.mark.slow(6)
@pytest.mark.parametrize(
    "mode, algorithm",
    [
        (["--altitude", "60"], "astar"),
        (["--agl", "30:120"], "astar"),
        (["--agl", "30:120", "--pop", "16", "--iterations", "8", "--seed", "2"], "ade"),
    ],
)
def test_plan_over_the_terrain_writes_amsl_missions_that_check_passes(
    mode, algorithm, tmp_path, capsys
):
    out = tmp_path / "o"
    args = ["plan", "--map", OSM, "--bbox", BOX, "--terrain", DEM, "--default-height", "15"]
    args += ["--clearance", "10", "--algorithm", algorithm, "--out", str(out), *mode]
    code, _, err = run(args, capsys)
    assert code == 0, err
    text = (out / f"{algorithm}.waypoints").read_text().splitlines()
    assert all(row.split("\t")[2] == "0" for row in text[1:])  # frame 0, AMSL, every item
    if "--agl" in mode:  # the altitude changes along the flight
        assert len({row.split("\t")[10] for row in text[2:-1]}) > 1
    for suffix in ("waypoints", "plan", "geojson", "kml"):
        code, _, err = run(
            ["check", str(out / f"{algorithm}.{suffix}"), "--map", OSM, "--terrain", DEM,
             "--clearance", "10", "--default-height", "15"],
            capsys,
        )  # fmt: skip
        assert code == 0, (suffix, err)


def test_relative_altitudes_over_the_terrain_keep_home_at_its_ground(tmp_path, capsys):
    out = tmp_path / "rel"
    args = ["plan", "--map", OSM, "--bbox", BOX, "--terrain", DEM, "--default-height", "15",
            "--altitude", "60", "--algorithm", "astar", "--altitude-frame", "home",
            "--out", str(out)]  # fmt: skip
    code, _, err = run(args, capsys)
    assert code == 0, err
    rows = [r.split("\t") for r in (out / "astar.waypoints").read_text().splitlines()[1:]]
    home = float(rows[0][10])
    dem = Dem(DEM)
    assert home == pytest.approx(
        float(dem.ground([float(rows[0][9])], [float(rows[0][8])])[0]), abs=1e-6
    )
    assert {r[2] for r in rows[1:]} == {"3"} and float(rows[1][10]) == 60.0
    # the KML and GeoJSON stay AMSL (hostile pass, session 14: the KML said relativeToGround,
    # which its readers place above the ground under each vertex, with "flat ground assumed")
    kml = (out / "astar.kml").read_text()
    assert "<altitudeMode>absolute</altitudeMode>" in kml and "flat ground" not in kml
    gj = json.loads((out / "astar.geojson").read_text())["features"][0]
    assert gj["properties"]["altitude_reference"] == "metres above mean sea level"
    # its heights above home say so by their names (hostile pass 2: "altitude_m" 41.15 and
    # "land_m" -408.84 sat beside "metres above mean sea level")
    assert gj["properties"]["altitude_above_home_m"] == 60.0
    assert "land_above_home_m" in gj["properties"] and "altitude_m" not in gj["properties"]
    assert gj["geometry"]["coordinates"][1][2] == pytest.approx(home + 60.0, abs=1e-6)
    for suffix in ("waypoints", "kml", "geojson"):
        code, _, err = run(["check", str(out / f"astar.{suffix}"), "--map", OSM, "--terrain",
                            DEM, "--default-height", "15"], capsys)  # fmt: skip
        assert code == 0, (suffix, err)


@pytest.mark.slow(5)
def test_an_experiment_runs_over_the_terrain(tmp_path, capsys):
    # the spec's [map] takes the terrain keys; its runs plan in 3D; de is refused
    spec = tmp_path / "s.toml"
    text = f"""name = "hills"
runs = 1
seed = 1
[map]
path = "{OSM}"
bbox = "{BOX}"
terrain = ["{DEM}"]
agl = "30:120"
clearance = 10.0
default_height = 15.0
[[algorithms]]
name = "astar"
"""
    spec.write_text(text)
    code, out, err = run(["experiment", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"],
                         capsys)  # fmt: skip
    assert code == 0, err
    assert (tmp_path / "o" / "results.sqlite").exists()
    spec.write_text(text + '[[algorithms]]\nname = "de"\n')
    code, _, err = run(["experiment", str(spec), "--out", str(tmp_path / "p")], capsys)
    assert code == 2 and "de plans in 2D only" in err, err


def test_a_flown_grid_serves_only_its_own_home():
    import warnings

    from uavpath import load_map
    from uavpath.errors import ParameterError
    from uavpath.planners import Problem

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(OSM, bbox=BOX, terrain=DEM, altitude=60.0, default_height=15.0)
    a = Problem.make(grid)
    assert a.grid.flight is not None and grid.flight is None
    home = a.grid.flight[0]
    # a free cell whose ground is another height: the flight of a's home is not its flight
    ground = a.grid.envelope.ground_max
    ys, xs = (~a.grid.occupied & (abs(ground - home) > 5.0)).nonzero()
    with pytest.raises(ParameterError, match="flight is set for a home"):
        Problem(a.grid, (int(xs[0]), int(ys[0])), a.goal)
    b = Problem(grid, (int(xs[0]), int(ys[0])), a.goal)  # from the grid as loaded: its own
    assert abs(b.grid.flight[0] - home) > 1.0


def test_the_spot_distance_is_where_the_ground_is_still_high():
    # check.SPOT_DISTANCE_M: 500 m around a summit the ground is still far above a flight
    # that takes the ground as flat at the coast (the DEM read with rasterio)
    import numpy as np

    from uavpath.mission.check import SPOT_DISTANCE_M
    from uavpath.world.osm import read_osm

    spot = next(s for s in read_osm(OSM).spots if s.osm_id == "n1092139406")
    assert (spot.name, spot.ele_m) == ("Tête de Chien", 550.0)
    a = np.linspace(0.0, 2.0 * np.pi, 36, endpoint=False)
    r = SPOT_DISTANCE_M
    lon = spot.lon + r * np.cos(a) / (111_320.0 * np.cos(np.radians(spot.lat)))
    lat = spot.lat + r * np.sin(a) / 111_320.0
    ground = Dem(DEM).ground(lon, lat)
    assert ground.min() > 120.0 and ground.max() > 500.0 and np.median(ground) > 300.0


def test_a_leg_under_a_summits_spot_height_is_unsafe_over_the_dem_too(tmp_path, capsys):
    # issue 22 (hostile pass, session 14): with --terrain the map's spot heights were
    # dropped, and SRTM3 lies 17 m under Mont Gros' (671 against 688 m AMSL): a level leg at
    # 684 m AMSL across the summit passed, 12.8 m "above the ground"; without the DEM the
    # spot refused it. Measured here with rasterio: the DEM is under the flight there.
    rows = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t43.7657459\t7.4431140\t668.3\t1",
        "1\t0\t0\t22\t0\t0\t0\t0\t0\t0\t684.0\t1",
        "2\t0\t0\t16\t0\t0\t0\t0\t43.7657459\t7.441914\t684.0\t1",
        "3\t0\t0\t21\t0\t0\t0\t0\t43.7657459\t7.441914\t0\t1",
    ]
    path = tmp_path / "mont_gros.waypoints"
    path.write_text("\n".join(rows) + "\n")
    dem = Dem(DEM)
    assert float(dem.ground([7.4431140], [43.7657459])[0]) < 684.0 - 10.0
    code, text, err = run(["check", str(path), "--map", OSM, "--terrain", DEM], capsys)
    assert code == 1, (text, err)
    assert "under the ground" in text.splitlines()[-1], text
    assert "n1080669053 'Mont Gros', 688 m AMSL): the ground around each is raised" in err, err


def test_a_flight_that_stays_on_the_ground_in_a_raised_patch_is_safe(tmp_path, capsys):
    # review (session 14): a vertical leg whose ends both stand on the (DEM's) ground was
    # measured against the ground raised to a spot height: "goes 34.28 m under the ground"
    dem = Dem(DEM)
    lon, lat = 7.4431140, 43.7657459  # Mont Gros' spot, 688 m, the DEM 671 m
    ground = float(dem.ground([lon], [lat])[0])
    doc = {"type": "Feature", "properties": {"altitude_reference": "metres above mean sea level"},
           "geometry": {"type": "LineString", "coordinates": [[lon, lat, ground]]}}  # fmt: skip
    path = tmp_path / "one.geojson"
    path.write_text(json.dumps(doc))
    code, text, err = run(["check", str(path), "--map", OSM, "--terrain", DEM], capsys)
    assert code == 0, (text, err)
    assert "no leg off the ground" in text.splitlines()[-1], text


def test_a_geojson_landing_on_a_summit_at_its_spot_height_lands(tmp_path, capsys):
    # hostile pass 2 (session 14): a GeoJSON descending to Mont Gros' spot height (688 m,
    # the ground raised there) was "0.00 m under the ground": the landing test took the
    # DEM's 671 m, the check the raised 688 m
    lon, lat = 7.4431140, 43.7657459
    coords = [[lon, lat + 0.002, 760.0], [lon, lat, 760.0], [lon, lat, 688.0]]
    doc = {"type": "Feature", "properties": {"altitude_reference": "metres above mean sea level"},
           "geometry": {"type": "LineString", "coordinates": coords}}  # fmt: skip
    path = tmp_path / "summit.geojson"
    path.write_text(json.dumps(doc))
    args = ["check", str(path), "--map", OSM, "--terrain", DEM, "--clearance", "10"]
    code, text, err = run([*args, "--ceiling", "200"], capsys)
    assert code == 0, (text, err)


VOID = (7.4025, 43.73)  # an SRTM void under the map, on the slope below Tete de Chien
VOID_BOX = "7.395,43.725,7.41,43.735"


def _void_patches(near=VOID):
    """The patches whose ground depends on the tile's voids near ``near`` (None: all of
    them), read with rasterio: one sample spacing around each void sample (pixel
    centres)."""
    import numpy as np
    import rasterio
    import shapely

    with rasterio.open(DEM) as src:
        rows, cols = (src.read(1) == src.nodata).nonzero()
        xs, ys = (np.array(v) for v in rasterio.transform.xy(src.transform, rows, cols))
        d = abs(src.transform.a)
    keep = np.ones(len(xs), bool)
    if near is not None:
        keep = (abs(xs - near[0]) < 0.01) & (abs(ys - near[1]) < 0.01)
    pts = zip(xs[keep], ys[keep], strict=True)
    boxes = [shapely.box(x - d, y - d, x + d, y + d) for x, y in pts]
    return shapely.union_all(boxes)


@pytest.mark.slow(8)
def test_a_route_keeps_off_the_ground_the_dem_does_not_know(tmp_path, capsys):
    # Session 14's hostile pass: voids are filled from their highest neighbours, which bound
    # nothing (a summit in a void passed 2 m under it). By default the ground near a void is
    # unknown: plan keeps off it, check refuses a flight over it (exit 2), and
    # --terrain-voids fill trusts the fill, as before.
    import shapely

    patches = _void_patches()
    assert shapely.intersects(patches, shapely.Point(VOID))
    common = ["--map", OSM, "--terrain", DEM, "--clearance", "10", "--default-height", "15"]
    plan = ["plan", *common, "--bbox", VOID_BOX, "--agl", "30:120", "--algorithm", "astar",
            "--start-lonlat", "7.397,43.73", "--goal-lonlat", "7.408,43.73"]  # fmt: skip
    routes = {}
    for voids in ("unknown", "fill"):
        out = tmp_path / voids
        code, _, err = run([*plan, "--terrain-voids", voids, "--out", str(out)], capsys)
        assert code == 0, err
        pts = read_wpl_amsl(out / "astar.waypoints")
        routes[voids] = shapely.LineString([(p[0], p[1]) for p in pts])
        if voids == "unknown":
            assert "the ground there is unknown, and the 1,092 cells over it are closed" in err
    assert not shapely.intersects(routes["unknown"], patches)
    assert shapely.intersects(routes["fill"], patches)  # the straight way, over the void
    for voids, want in (("unknown", 0), ("fill", 2)):
        code, _, err = run(["check", str(tmp_path / voids / "astar.waypoints"), *common], capsys)
        assert code == want, err
    assert "flies over ground the DEM does not know (a void of the DEM at 7.40250,43.73000)" in err
    assert err.count("error") == 1 and "--terrain-voids fill" in err
    trusted = ["check", str(tmp_path / "fill" / "astar.waypoints"), *common]
    code, _, err = run([*trusted, "--terrain-voids", "fill"], capsys)
    assert code == 0 and "filled from the highest valid neighbours and trusted" in err, err
    # a take-off on unknown ground: no height to take off from
    code, _, err = run([*plan[:-4], "--start-lonlat", "7.4025,43.73", "--goal-lonlat",
                        "7.408,43.73", "--out", str(tmp_path / "in")], capsys)  # fmt: skip
    assert code == 2 and "start (122, 113) is over ground the DEM does not know" in err, err


def test_the_cells_over_unknown_ground_are_those_whose_square_meets_it():
    # every cell whose UTM square reaches the void's patches, found with pyproj and shapely
    # from the cells' corners, is closed at every height, and no other cell is
    import warnings

    import numpy as np
    import pyproj
    import shapely

    from uavpath.world.load import load_map

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(OSM, bbox=VOID_BOX, terrain=DEM, agl=(30.0, 120.0))
    geo, env = grid.georef, grid.envelope
    to_lonlat = pyproj.Transformer.from_crs(geo.crs, "EPSG:4326", always_xy=True)
    patches = _void_patches()
    ys, xs = np.mgrid[0 : grid.height, 0 : grid.width]
    t = np.linspace(0.0, 1.0, 5)[:-1]  # each edge followed by 4 points
    u = np.concatenate([t, np.ones_like(t), 1 - t, np.zeros_like(t)])
    v = np.concatenate([np.zeros_like(t), t, np.ones_like(t), 1 - t])
    ex = geo.origin[0] + (xs.reshape(-1, 1) + u) * geo.cell
    ey = geo.origin[1] + (ys.reshape(-1, 1) + v) * geo.cell
    lon, lat = to_lonlat.transform(ex, ey)
    squares = shapely.polygons(np.stack([lon, lat], axis=-1))
    meets = shapely.intersects(squares, patches).reshape(grid.height, grid.width)
    d = shapely.distance(squares, patches).reshape(grid.height, grid.width) * 80_000  # ~m
    assert env.unknown.sum() == 1092 and meets.sum() > 1000
    assert env.unknown[meets].all()  # every cell that meets them is closed
    assert (d[env.unknown & ~meets] < 1.6).all()  # others only within the metre grown (mitred)
    assert np.isinf(env.lowest()[env.unknown]).all() and grid.occupied[env.unknown].all()


def test_a_plans_return_over_unknown_ground_is_not_written_but_the_rest_is(tmp_path, capsys):
    # review, session 15: the return to home (--end rtl) is a leg the search never saw; it
    # crossed the void's patches, and check's refusal aborted the whole run (exit 2, no
    # folder). It is a mission not written, as an unsafe one is, and the run's files stay.
    out = tmp_path / "rtl"
    args = ["plan", "--map", OSM, "--terrain", DEM, "--clearance", "10", "--default-height",
            "15", "--bbox", VOID_BOX, "--altitude", "300", "--ceiling", "800", "--algorithm",
            "astar", "--start-lonlat", "7.397,43.73", "--goal-lonlat", "7.408,43.73",
            "--end", "rtl", "--out", str(out)]  # fmt: skip
    code, text, err = run(args, capsys)
    assert code == 1, err
    assert "A*: mission not written, unverifiable: terrain: uavpath A*: leg 5 (wp 5 -> rtl)" in err
    assert sorted(p.name for p in out.iterdir()) == ["paths.png", "report.html", "run.json"]
    doc = json.loads((out / "run.json").read_text())
    assert "astar.waypoints" not in json.dumps(doc) and doc["missions"] == []
    assert doc["unsafe"]["astar"].startswith("unverifiable: terrain: uavpath A*: leg 5")
