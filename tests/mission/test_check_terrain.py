"""The check in three dimensions, on a DEM whose surface is known in closed form.

The DEM is a plane rising 1 m per 0.001 degree of longitude (about 80 m) eastwards, written
as a GeoTIFF with rasterio; its bilinear surface is that plane, so every height above the
ground along an east-west leg is known by hand.
"""

import dataclasses
import math
import re

import numpy as np
import pytest
import rasterio
import shapely
from rasterio.transform import from_origin

from uavpath.errors import ParameterError
from uavpath.mission.check import check_flight
from uavpath.mission.read import FlightPath
from uavpath.world.obstacles import BUILDING, Obstacles
from uavpath.world.terrain import read_terrain

W, N, STEP = 7.39, 43.74, 0.001  # the DEM's north-west sample, degrees
CRS = "EPSG:32632"


def ground(lon):
    return 1000.0 * (lon - 7.40)  # metres AMSL


@pytest.fixture(scope="module")
def terrain(tmp_path_factory):
    path = tmp_path_factory.mktemp("dem") / "plane.tif"
    cols, rows = 60, 60
    lon = W + STEP * np.arange(cols)  # sample centres
    z = np.tile(ground(lon), (rows, 1)).astype(np.float32)
    with rasterio.open(
        path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float32",
        crs="EPSG:4326", transform=from_origin(W - STEP / 2, N + STEP / 2, STEP, STEP),
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    return read_terrain(path)


def flight(lon, alt, labels, frames=("amsl",), home_alt=0.0):
    lat = np.full(len(lon), 43.72)
    return FlightPath(
        lon=np.array(lon), lat=lat, alt=np.array(alt), home=(lon[0], 43.72), source="t",
        format="waypoints", labels=tuple(labels), altitude_frames=frames, home_alt=home_alt,
    )  # fmt: skip


NONE = Obstacles(np.zeros(0, object), [], [], [])


def test_a_level_leg_over_rising_ground_is_measured_exactly(terrain):
    f = flight([7.405, 7.425], [40.0, 40.0], ["wp 1", "wp 2"])
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert rep.safe, rep.message()
    assert rep.vertical.min_ground_m == pytest.approx(40.0 - ground(7.425), abs=1e-3)
    assert rep.vertical.max_agl_m == pytest.approx(40.0 - ground(7.405), abs=1e-3)
    strict = check_flight(f, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=20.0)
    assert not strict.safe
    assert "passes 15.00 m above the ground, under the clearance of 20 m" in strict.message()


def test_a_leg_into_the_hillside_and_one_over_the_ceiling_are_unsafe(terrain):
    deep = flight([7.405, 7.445], [20.0, 20.0], ["wp 1", "wp 2"])
    rep = check_flight(deep, NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "25.00 m under the ground" in rep.message()
    high = flight([7.405, 7.425], [140.0, 140.0], ["wp 1", "wp 2"])
    rep = check_flight(high, NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "135.00 m above the ground, over the ceiling of 120 m" in rep.message()
    assert check_flight(high, NONE, CRS, 5.0, terrain=terrain, ceiling_m=150.0).safe


def test_altitudes_above_home_stand_on_the_ground_at_home(terrain):
    # home at 7.405 stands on 5 m AMSL: 35 m above home is 40 m AMSL
    rel = flight(
        [7.405, 7.405, 7.425, 7.425], [0.0, 35.0, 35.0, 20.0],
        ["home", "takeoff", "wp 2", "land"], frames=("home",), home_alt=math.nan,
    )  # fmt: skip
    rep = check_flight(rel, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert rep.safe, rep.message()
    assert rep.vertical.min_ground_m == pytest.approx(15.0, abs=1e-3)
    contacts = [leg for leg in rep.legs if leg.contact]
    assert [(c.start, c.end) for c in contacts] == [("home", "takeoff"), ("wp 2", "land")]
    # the same flight 10 m lower is too low, whatever home's altitude the file states
    low = flight([7.405, 7.405, 7.425], [0.0, 25.0, 25.0], ["home", "takeoff", "wp 2"],
                 frames=("home",), home_alt=500.0)  # fmt: skip
    assert not check_flight(low, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0).safe


def test_a_landing_under_the_ground_is_unsafe(terrain):
    f = flight([7.405, 7.405, 7.425, 7.425], [5.0, 40.0, 40.0, 10.0],
               ["home", "takeoff", "wp 2", "wp 3"])  # fmt: skip
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "under the ground" in rep.message()  # wp 3 is 15 m under


def test_roofs_are_cleared_by_their_top_on_the_ground(terrain):
    # a 10 m building whose east wall stands at 7.416 (ground 16 m): its top is 26 m AMSL
    box = shapely.box(7.4140, 43.7199, 7.4160, 43.7201)
    one = Obstacles(np.array([box], dtype=object), ["w1"], [BUILDING], [10.0])
    f = flight([7.405, 7.425], [40.0, 40.0], ["wp 1", "wp 2"])
    rep = check_flight(f, one, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert rep.safe, rep.message()
    assert rep.vertical.min_roof_m == pytest.approx(40.0 - 26.0, abs=0.01)
    tall = Obstacles(np.array([box], dtype=object), ["w1"], [BUILDING], [20.0])
    rep = check_flight(f, tall, CRS, 5.0, terrain=terrain, overfly_clearance_m=10.0)
    assert not rep.safe and "w1" in rep.crossed  # 36 + 10 > 40: it is in the way


@pytest.mark.parametrize("frames", [("terrain",), ("ellipsoid",)])
def test_altitudes_in_a_datum_a_leg_cannot_be_drawn_in_are_refused(terrain, frames):
    f = flight([7.405, 7.425], [40.0, 40.0], ["wp 1", "wp 2"], frames=frames)
    with pytest.raises(ParameterError, match="terrain"):
        check_flight(f, NONE, CRS, 5.0, terrain=terrain)


def _box_near(lon, lat, dx_m, height, osm_id="w9"):
    """A 10 x 10 m building whose west wall is ``dx_m`` metres east of (lon, lat)."""
    d = 1.0 / (111320.0 * math.cos(math.radians(lat)))  # degrees of longitude a metre
    box = shapely.box(lon + dx_m * d, lat - 5 / 111320, lon + (dx_m + 10) * d, lat + 5 / 111320)
    return Obstacles(np.array([box], dtype=object), [osm_id], [BUILDING], [height])


def test_a_landing_below_home_ends_on_the_ground_there_not_at_homes_height(terrain):
    # issue 22 (hostile pass): a landing point whose ground is lower than home's ended the
    # descent at home's height, so a building beside it (below that height) was overflown.
    # Home stands at 7.425 (25 m AMSL), the landing at 7.405 (5 m): a 10 m building 3 m
    # from the landing point (top 15 m) is passed within the 5 m margin on the way down.
    bld = _box_near(7.405, 43.72, 3.0, 10.0)
    f = flight(
        [7.425, 7.425, 7.405, 7.405], [0.0, 40.0, 40.0, 0.0],
        ["home", "takeoff", "to land", "land"], frames=("home",), home_alt=math.nan,
    )  # fmt: skip
    rep = check_flight(f, bld, CRS, 5.0, terrain=terrain, overfly_clearance_m=5.0)
    assert not rep.safe and "w9" in rep.message()
    last = rep.legs[-1]
    assert last.alt_m[1] == pytest.approx(ground(7.405), abs=1e-6)  # on the ground there
    assert last.clearance_m == pytest.approx(3.0, abs=0.05)


def test_an_amsl_files_home_altitude_does_not_lift_the_takeoff_off_the_ground(terrain):
    # issue 22 (hostile pass): the home row's altitude (48 m, a GPS ellipsoidal height say)
    # was taken as where the climb starts, 23 m above the ground (25 m) the vehicle arms
    # on: a 10 m building 3 m beside home (top 35 m) was overflown.
    bld = _box_near(7.425, 43.72, 3.0, 10.0)
    f = flight([7.425, 7.425, 7.415], [0.0, 100.0 - 48.0, 100.0 - 48.0],
               ["home", "takeoff", "wp 2"], frames=("amsl",), home_alt=48.0)  # fmt: skip
    rep = check_flight(f, bld, CRS, 5.0, terrain=terrain, overfly_clearance_m=5.0)
    assert not rep.safe and "w9" in rep.message()
    assert rep.legs[0].alt_m == pytest.approx((ground(7.425), 100.0), abs=1e-6)
    # the AMSL waypoints themselves keep their altitude: 100 m AMSL
    assert rep.legs[1].alt_m == pytest.approx((100.0, 100.0), abs=1e-6)


def test_an_area_of_two_positions_is_measured_over_the_ground_under_it(terrain):
    # issue 22 (hostile pass): a loiter to altitude's way out is an area of two positions,
    # whose hull is a line: "max_over takes polygons; item 0 is LineString", exit 2
    from uavpath.mission.read import Region

    f = flight([7.405, 7.415], [40.0, 40.0], ["wp 1", "wp 2"])
    way = Region("item 2 skipped", "wp 2", np.array([7.405, 7.415]), np.array([43.72, 43.72]),
                 (40.0, 50.0))  # fmt: skip
    f = FlightPath(**{**{k: getattr(f, k) for k in f.__dataclass_fields__}, "regions": (way,)})
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=5.0)
    (area,) = [leg for leg in rep.legs if leg.kind == "area"]
    # the highest ground under the way is at its east end (15 m), the lowest at its west
    assert area.ground_m == pytest.approx(40.0 - ground(7.415), abs=0.05)
    assert area.agl_max_m == pytest.approx(50.0 - ground(7.405), abs=0.05)


def test_a_flight_that_never_leaves_the_ground_says_so_not_inf(terrain):
    # a GeoJSON of one vertex: its climb and descent stand on the ground, no leg is off it;
    # the line said "min inf m above ground (leg None)"
    one = FlightPath(lon=np.array([7.405]), lat=np.array([43.72]), alt=np.array([40.0]),
                     home=(7.405, 43.72), source="t", format="geojson", labels=("v 0",),
                     altitude_frames=("amsl",), home_alt=0.0)  # fmt: skip
    rep = check_flight(one, NONE, CRS, 5.0, terrain=terrain)
    assert rep.vertical.ground_leg is None
    assert "no leg off the ground" in rep.message() and "inf" not in rep.message()


def test_a_takeoff_to_an_altitude_under_the_ground_is_unsafe(terrain):
    # review: once home stood on the DEM's ground, the climb's "top" was home itself when
    # the takeoff's AMSL altitude was below the ground: 15 m under it passed as 0 m above
    f = flight([7.425, 7.425, 7.415], [0.0, 10.0, 40.0], ["home", "takeoff", "wp 2"],
               frames=("amsl",), home_alt=0.0)  # fmt: skip
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "under the ground" in rep.message(), rep.message()
    assert rep.legs[0].ground_m == pytest.approx(10.0 - ground(7.425), abs=1e-6)


def test_a_geojsons_vertical_first_leg_starts_on_the_ground(terrain):
    # review: a GeoJSON's first vertical leg is a takeoff, but its lower end kept the file's
    # altitude (48 m AMSL over ground at 25 m): the building beside it was overflown
    bld = _box_near(7.425, 43.72, 3.0, 10.0)
    f = FlightPath(lon=np.array([7.425, 7.425, 7.415]), lat=np.full(3, 43.72),
                   alt=np.array([48.0, 100.0, 100.0]), home=(7.425, 43.72), source="t",
                   format="geojson", labels=("v 0", "v 1", "v 2"),
                   altitude_frames=("amsl",), home_alt=0.0)  # fmt: skip
    rep = check_flight(f, bld, CRS, 5.0, terrain=terrain, overfly_clearance_m=5.0)
    assert not rep.safe and "w9" in rep.message(), rep.message()
    assert rep.legs[0].alt_m[0] == pytest.approx(ground(7.425), abs=1e-6)


def test_a_long_legs_height_above_the_ground_is_measured_along_its_lon_lat_line(tmp_path):
    # issue 22 (review of the long-leg fix): a leg ArduPilot flies straight in latitude and
    # longitude was measured above the ground along its UTM chord only. This 36 km leg along
    # 43.72 N bows 24.6 m north of its chord (EPSG:32632, 1.8 degrees west of the zone's
    # meridian); the ground falls 1 m per 1.11 m northwards and rises 300 m to a ridge at
    # mid-leg, whose top the parallel flies 50 m over and the chord 72 m over.
    lon0, lat0, step = 6.99, 43.74, 0.001
    cols, rows = 471, 41
    lon = lon0 + step * np.arange(cols)
    lat = lat0 - step * np.arange(rows)
    ridge = np.clip(300.0 - np.abs(lon - 7.225) * 3000.0, 0.0, 200.0) - 200.0  # 0 on top
    z = (ridge[None, :] + 1e5 * (43.72 - lat)[:, None]).astype(np.float64)
    path = tmp_path / "ridge.tif"
    with rasterio.open(
        path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float64",
        crs="EPSG:4326", transform=from_origin(lon0 - step / 2, lat0 + step / 2, step, step),
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    ridge_dem = read_terrain(path)
    f = flight([7.0, 7.45], [50.0, 50.0], ["wp 1", "wp 2"])
    rep = check_flight(f, NONE, CRS, 5.0, terrain=ridge_dem, ceiling_m=1000.0)
    assert rep.vertical.min_ground_m == pytest.approx(50.0, abs=0.02), rep.message()
    strict = check_flight(
        f, NONE, CRS, 5.0, terrain=ridge_dem, ceiling_m=1000.0, overfly_clearance_m=60.0
    )
    assert not strict.safe and "under the clearance of 60 m" in strict.message()
    # the highest height above the ground is the higher of the two: the chord's, over the
    # ground north of the parallel (lower than the 250 m the parallel flies over off the
    # ridge)
    assert rep.vertical.max_agl_m > 260.0


def test_a_loiter_entered_from_the_ground_is_bounded_by_the_ground_there(terrain, tmp_path):
    # issue 22 (hostile pass): over a terrain, home stands on the DEM's ground whatever the
    # file's home row says, but a loiter area entered from home kept the row's altitude
    # (48 m AMSL where the ground is 5 m) as its lowest: the area under its way in was
    # taken 28 m above the ground.
    from uavpath.mission.read import read_mission

    rows = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t43.72\t7.405\t48\t1",
        "1\t0\t0\t19\t5\t0\t20\t0\t43.72\t7.41\t60\t1",  # LOITER_TIME, 20 m, 60 m AMSL
        "2\t0\t0\t16\t0\t0\t0\t0\t43.72\t7.42\t60\t1",
    ]
    path = tmp_path / "loiter.waypoints"
    path.write_text("\n".join(rows) + "\n")
    f = read_mission(path)
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain)
    (area,) = [leg for leg in rep.legs if leg.kind == "area"]
    assert area.alt_m == pytest.approx((ground(7.405), 60.0), abs=1e-6)
    # the highest ground under the circle and its way out, at 7.42, is 20 m
    assert area.ground_m == pytest.approx(ground(7.405) - ground(7.42), abs=0.05)
    assert not rep.safe and "loiter 1 circle" in rep.message(), rep.message()


def test_a_file_mixing_amsl_and_relative_altitudes_takes_each_positions_own(terrain, tmp_path):
    # issue 22 (hostile pass): a file mixing frames 0 and 3 was refused over a terrain when
    # its home row was more than 1 cm off the DEM's ground. The vehicle arms on the ground
    # (ArduPilot sets home there, whatever the row says): relative altitudes are above it,
    # AMSL ones as they are, and a landing's approach keeps the frame of what it holds.
    from uavpath.mission.read import read_mission

    rows = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t43.72\t7.405\t48\t1",  # the ground there is 5 m
        "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t30\t1",  # 30 m above home: 35 m AMSL
        "2\t0\t0\t16\t0\t0\t0\t0\t43.72\t7.41\t60\t1",  # 60 m AMSL
        "3\t0\t3\t16\t0\t0\t0\t0\t43.72\t7.415\t40\t1",  # 45 m AMSL
        "4\t0\t0\t16\t0\t0\t0\t0\t43.72\t7.42\t70\t1",
        "5\t0\t3\t21\t0\t0\t0\t0\t43.72\t7.425\t0\t1",  # flies there at 70 m AMSL, lands
    ]
    path = tmp_path / "mixed.waypoints"
    path.write_text("\n".join(rows) + "\n")
    f = read_mission(path)
    assert f.altitude_frames == ("amsl", "home")
    rep = check_flight(f, NONE, CRS, 5.0, terrain=terrain)
    legs = np.array([leg.alt_m for leg in rep.legs])
    g = ground(7.405)
    want = [(g, g + 30), (g + 30, 60.0), (60.0, g + 40), (g + 40, 70.0), (70.0, 70.0),
            (70.0, ground(7.425))]  # fmt: skip
    assert np.allclose(legs, want, atol=1e-6), legs
    assert rep.safe, rep.message()
    # relative altitudes start at the ground (5 m), not at the file's home row (48 m): the
    # takeoff's 30 m, taken above the row, cleared 31 m above the ground; it does not
    strict = check_flight(f, NONE, CRS, 5.0, terrain=terrain, overfly_clearance_m=31.0)
    assert not strict.safe and "30.00 m above the ground" in strict.message(), strict.message()


def test_a_geojson_starting_in_the_air_climbs_there_from_the_ground(terrain):
    # hostile pass 2 (session 14): a GeoJSON's vertical first leg stood its first vertex on
    # the ground, whatever its altitude: a flight starting 275 m above the ground (over the
    # 120 m ceiling) and descending to 60 m AMSL passed. Home is now under that vertex, and
    # the climb to it is flown too.
    def gj(first):
        return FlightPath(lon=np.array([7.425, 7.425, 7.43]), lat=np.full(3, 43.72),
                          alt=np.array([first, 60.0, 60.0]), home=(7.425, 43.72), source="t",
                          format="geojson", labels=("v 0", "v 1", "v 2"),
                          altitude_frames=("amsl",), home_alt=0.0)  # fmt: skip

    rep = check_flight(gj(300.0), NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "reaches 275.00 m above the ground" in rep.message(), rep.message()
    assert [(leg.start, leg.end) for leg in rep.legs][:2] == [("home", "v 0"), ("v 0", "v 1")]
    assert rep.legs[0].contact and rep.legs[0].alt_m == pytest.approx((ground(7.425), 300.0))
    # a first vertex on the ground is home itself, as before
    rep = check_flight(gj(ground(7.425)), NONE, CRS, 5.0, terrain=terrain)
    assert rep.safe and rep.legs[0].start == "v 0", rep.message()


def test_a_geojson_of_one_position_in_the_air_is_checked_there(terrain):
    # review (session 14): a GeoJSON of one vertex stood on the ground whatever its altitude
    # (1,000 m AMSL, 332 m over Mont Gros' ground, passed); in the air, it is reached from a
    # home on the ground under it, and checked against the ceiling
    def one(alt):
        return FlightPath(lon=np.array([7.425]), lat=np.array([43.72]), alt=np.array([alt]),
                          home=(7.425, 43.72), source="t", format="geojson", labels=("v 0",),
                          altitude_frames=("amsl",), home_alt=0.0)  # fmt: skip

    rep = check_flight(one(300.0), NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "reaches 275.00 m above the ground" in rep.message(), rep.message()
    assert check_flight(one(ground(7.425)), NONE, CRS, 5.0, terrain=terrain).safe
    # under the ground it is not stood on it (review 4: 116 m under the DEM passed)
    rep = check_flight(one(ground(7.425) - 20.0), NONE, CRS, 5.0, terrain=terrain)
    assert not rep.safe and "20.00 m under the ground" in rep.message(), rep.message()


def test_without_a_terrain_an_amsl_geojsons_climb_is_its_takeoff():
    # review (session 14): without a terrain an AMSL GeoJSON (plan --terrain's own, home on
    # the ground at 13.5 m AMSL) got a home at 0 m put under its first vertex: a leg that is
    # not flown, and a climb no longer standing on the ground
    f = FlightPath(lon=np.array([7.425, 7.425, 7.43]), lat=np.full(3, 43.72),
                   alt=np.array([13.5, 73.5, 73.5]), home=(7.425, 43.72), source="t",
                   format="geojson", labels=("v 0", "v 1", "v 2"), altitude_frames=("amsl",),
                   home_alt=0.0)  # fmt: skip
    rep = check_flight(f, NONE, CRS, 5.0)
    assert [leg.start for leg in rep.legs] == ["v 0", "v 1"], rep.table()


# --- voids: ground the DEM does not know ---------------------------------------------------


def write_lonlat_dem(path, z, west, north, step, nodata=-32768.0):
    """``z`` (rows from the north) as a lon/lat GeoTIFF whose sample (0, 0) is centred on
    (``west``, ``north``), ``step`` degrees apart; ``nodata`` None: no nodata tag."""
    with rasterio.open(
        path, "w", driver="GTiff", width=z.shape[1], height=z.shape[0], count=1,
        dtype=z.dtype, crs="EPSG:4326", nodata=nodata,
        transform=from_origin(west - step / 2, north + step / 2, step, step),
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    return path


VOID_W, VOID_N, VOID_STEP = 7.40, 43.73, 0.001  # a flat 10 m plain, 20 x 20 samples


@pytest.fixture(scope="module")
def void_dem(tmp_path_factory):
    """A 10 m plain whose 3 x 3 samples around (7.41, 43.72) are voids: a summit the DEM
    lost (hostile pass, session 14: a leg 2 m under a summit in a void passed on the
    fill from its highest neighbours, 10 m)."""
    z = np.full((20, 20), 10.0, np.float32)
    z[9:12, 9:12] = -32768.0  # rows 9-11 are 43.721..43.719, cols 9-11 are 7.409..7.411
    path = tmp_path_factory.mktemp("void") / "void.tif"
    return write_lonlat_dem(path, z, VOID_W, VOID_N, VOID_STEP)


def test_the_ground_near_a_dems_voids_is_unknown_and_exactly_their_patches(void_dem):
    unknown = read_terrain(void_dem).unknown
    # the patches touching a void: one sample spacing around the 3 x 3 voids, whose centres
    # are 7.409..7.411, 43.719..43.721 (read back with rasterio, not with uavpath)
    with rasterio.open(void_dem) as src:
        rows, cols = np.nonzero(src.read(1) == src.nodata)
        xs, ys = rasterio.transform.xy(src.transform, rows, cols)
    d = VOID_STEP
    boxes = [shapely.box(x - d, y - d, x + d, y + d) for x, y in zip(xs, ys, strict=True)]
    want = shapely.union_all(boxes)
    assert want.bounds == pytest.approx((7.408, 43.718, 7.412, 43.722), abs=1e-9)
    assert shapely.difference(want, unknown).area == 0.0  # it covers all of them
    assert shapely.difference(unknown, shapely.buffer(want, 1e-5)).area == 0.0  # 0.5 m more
    assert read_terrain(void_dem, voids="fill").unknown.is_empty  # trusted: known


def _level(lon0, lat0, lon1, lat1, alt):
    return FlightPath(
        lon=np.array([lon0, lon1]), lat=np.array([lat0, lat1]), alt=np.array([alt, alt]),
        home=(lon0, lat0), source="void.waypoints", format="waypoints",
        labels=("wp 1", "wp 2"), altitude_frames=("amsl",), home_alt=0.0,
    )  # fmt: skip


def unverified(f, dem):
    rep = check_flight(f, NONE, CRS, 5.0, terrain=read_terrain(dem))
    assert not rep.safe and rep.message() == f"unverifiable: {rep.unverified}"
    assert all(leg.ok for leg in rep.legs)  # nothing is unsafe as far as is known
    return rep.unverified


def test_a_leg_over_a_void_is_unverifiable_unless_its_fill_is_trusted(void_dem):
    over = _level(7.405, 43.72, 7.415, 43.72, 30.0)  # 20 m over the fill, across the voids
    text = unverified(over, void_dem)
    assert "leg 0 (wp 1 -> wp 2) flies over ground the DEM does not know" in text
    assert "(a void of the DEM at 7.40900,43.72000)" in text  # the void nearest the leg
    assert "--terrain-voids fill" in text and "\n" not in text
    # the fill trusted: 20 m above the plain's 10 m, as the DEM has it
    rep = check_flight(over, NONE, CRS, 5.0, terrain=read_terrain(void_dem, voids="fill"))
    assert rep.safe and rep.vertical.min_ground_m == pytest.approx(20.0, abs=1e-6)
    # within a sample spacing of a void the ground still depends on it; beyond, it does not
    near = _level(7.405, 43.719 - 0.00098, 7.415, 43.719 - 0.00098, 30.0)  # 0.98 spacings off
    assert "does not know" in unverified(near, void_dem)
    beside = _level(7.405, 43.719 - 0.00105, 7.415, 43.719 - 0.00105, 30.0)  # 1.05 spacings
    assert check_flight(beside, NONE, CRS, 5.0, terrain=read_terrain(void_dem)).safe


def test_a_flight_unsafe_elsewhere_is_unsafe_whatever_a_void_holds(void_dem):
    # under the plain's ground at its far end and over the voids: exit 1 with its table,
    # not "unverifiable"; and a leg over the voids is not found unsafe by their fill
    f = FlightPath(
        lon=np.array([7.405, 7.415, 7.416, 7.4105, 7.4105]), lat=np.full(5, 43.72),
        alt=np.array([30.0, 30.0, 5.0, 5.0, 30.0]), home=(7.405, 43.72), source="t",
        format="waypoints", labels=("wp 1", "wp 2", "wp 3", "wp 4", "wp 5"),
        altitude_frames=("amsl",), home_alt=0.0,
    )  # fmt: skip
    rep = check_flight(f, NONE, CRS, 5.0, terrain=read_terrain(void_dem))
    assert not rep.safe and rep.unverified is None
    assert "leg 1 (wp 2 -> wp 3) goes" in rep.message() and "under the ground" in rep.message()
    # leg 2 flies at 5 m from over the plain into the voids: judged by its part over the
    # plain, 5 m under it; leg 3 climbs where only the voids are: nothing to judge it by
    assert [leg.ok for leg in rep.legs] == [True, False, False, True]
    assert [leg.unknown_ground for leg in rep.legs] == [True, False, True, True]
    assert rep.legs[2].ground_m == pytest.approx(-5.0) and math.isnan(rep.legs[3].ground_m)
    assert rep.vertical.ground_leg == 1 and rep.vertical.min_ground_m == pytest.approx(-5.0)
    assert "GROUND UNKNOWN" in rep.table()[4] and "GROUND UNKNOWN" not in rep.table()[3]


def test_a_home_or_a_loiter_on_unknown_ground_is_unverifiable(void_dem, tmp_path):
    from uavpath.mission.read import read_mission

    # a relative flight whose home stands in the void's patches: every altitude is above a
    # ground nobody knows
    rows = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t43.7205\t7.4095\t0\t1",
        "1\t0\t3\t22\t0\t0\t0\t0\t43.7205\t7.4095\t40\t1",
        "2\t0\t3\t16\t0\t0\t0\t0\t43.713\t7.4095\t40\t1",
    ]
    path = tmp_path / "home.waypoints"
    path.write_text("\n".join(rows) + "\n")
    text = unverified(read_mission(path), void_dem)
    assert "its home stands on ground the DEM does not know" in text
    assert "its altitudes are above home" in text
    # a home off the positions (as a file's home row may be): its ground is unknown
    away = _level(7.405, 43.715, 7.415, 43.715, 40.0)
    away = dataclasses.replace(away, home=(7.4095, 43.7205), altitude_frames=("home",))
    assert "its home stands on ground the DEM does not know" in unverified(away, void_dem)
    # hostile pass 2: home in the voids, a relative leg 5 m over the plain's ground as the
    # fill puts home (10 m): "5 m under the ground" had come from the fill alone
    low = _level(7.4095, 43.7205, 7.4095, 43.713, -5.0)
    low = dataclasses.replace(low, altitude_frames=("home",))
    rep = check_flight(low, NONE, CRS, 5.0, terrain=read_terrain(void_dem))
    assert not rep.safe and rep.unverified is not None and "its home stands" in rep.unverified
    assert all(math.isnan(leg.ground_m) for leg in rep.legs)  # no height is known
    # a loiter whose circle (250 m radius, centred 0.0025 degree east of the patches)
    # reaches them, while no leg does
    rows = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t43.713\t7.4145\t0\t1",
        "1\t0\t0\t22\t0\t0\t0\t0\t43.713\t7.4145\t40\t1",
        "2\t0\t0\t18\t1\t0\t250\t0\t43.72\t7.4145\t40\t1",
        "3\t0\t0\t16\t0\t0\t0\t0\t43.7125\t7.4145\t40\t1",
    ]
    path.write_text("\n".join(rows) + "\n")
    f = read_mission(path)
    assert not any(shapely.intersects(
        shapely.LineString([(f.lon[k], f.lat[k]), (f.lon[k + 1], f.lat[k + 1])]),
        shapely.box(7.408, 43.718, 7.412, 43.722)) for k in range(len(f.lon) - 1))  # fmt: skip
    assert re.search(r"area \d+ \(loiter 2 circle -> .*\) flies over", unverified(f, void_dem))


def test_a_leg_is_not_found_unsafe_by_the_heights_filled_into_a_void(tmp_path):
    # review, session 15: voids at the foot of a 200 m cliff are filled at 200 m; a leg at
    # 60 m from the 10 m plain into them was "45 m under the ground", exit 1, a verdict
    # drawn from the fill alone. It is judged by its part over the plain: unverifiable.
    z = np.full((20, 20), 10.0, np.float32)
    z[:, 12:] = 200.0  # the plateau, from 7.412 east
    z[9:12, 9:12] = -32768.0  # voids at the cliff's foot, 7.409..7.411
    path = write_lonlat_dem(tmp_path / "cliff.tif", z, VOID_W, VOID_N, VOID_STEP)
    f = _level(7.403, 43.72, 7.4105, 43.72, 60.0)
    assert read_terrain(path, voids="fill").ground_at(7.4105, 43.72) == pytest.approx(200.0)
    text = unverified(f, path)
    assert "leg 0 (wp 1 -> wp 2) flies over ground the DEM does not know" in text
    rep = check_flight(f, NONE, CRS, 5.0, terrain=read_terrain(path))
    # its part over the plain, 7.403 to 7.408 (the patches begin a spacing before the voids)
    assert rep.legs[0].ground_m == pytest.approx(50.0) and rep.legs[0].unknown_ground


@pytest.fixture(scope="module")
def wide_void(tmp_path_factory):
    """A 10 m plain from 7.33 to 7.47 E with one void at 7.40 E, 43.73 N: its patches are
    7.399..7.401 by 43.729..43.731."""
    z = np.full((61, 141), 10.0, np.float32)
    z[30, 70] = -32768.0
    return write_lonlat_dem(tmp_path_factory.mktemp("wide") / "wide.tif", z, 7.33, 43.76, 0.001)


def test_a_long_legs_metric_line_over_a_void_is_found_though_its_lon_lat_chord_misses_it(
    wide_void,
):
    # hostile pass, session 15: a 9.7 km leg along 43.72899 N, 1.1 m south of the patches:
    # its lon/lat chord misses them, but the leg, straight in UTM as the check measures it
    # (and as PX4 and the geodesic fly it), bows 1.9 m north across them
    patches = shapely.box(7.399, 43.729, 7.401, 43.731)
    f = _level(7.34, 43.72899, 7.46, 43.72899, 50.0)
    assert not shapely.intersects(shapely.LineString([(7.34, 43.72899), (7.46, 43.72899)]),
                                  patches)  # fmt: skip
    import pyproj

    fwd = pyproj.Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    inv = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    (x0, x1), (y0, y1) = fwd.transform([7.34, 7.46], [43.72899, 43.72899])
    t = np.linspace(0, 1, 2001)
    utm = shapely.LineString(np.column_stack(inv.transform(x0 + t * (x1 - x0), y0 + t * (y1 - y0))))
    assert shapely.intersects(utm, patches)  # measured outside uavpath
    assert "leg 0 (wp 1 -> wp 2) flies over ground the DEM does not know" in unverified(
        f, wide_void
    )


def test_a_loiters_way_out_over_a_void_in_the_metric_crs_is_found(wide_void, tmp_path):
    # hostile pass, session 15: a loiter of 50 m at 7.34 E and its way out to 7.46 E; the
    # hull of the circle and the next position passes 1.2 m south of the patches in
    # lon/lat, while in UTM (as the building check takes it) its edge bows across them
    import pyproj

    from uavpath.mission.read import read_mission

    rows = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t43.72854\t7.34\t0\t1",
        "1\t0\t0\t22\t0\t0\t0\t0\t43.72854\t7.34\t50\t1",
        "2\t0\t0\t18\t1\t0\t50\t0\t43.72854\t7.34\t50\t1",
        "3\t0\t0\t16\t0\t0\t0\t0\t43.72899\t7.46\t50\t1",
    ]
    path = tmp_path / "way_out.waypoints"
    path.write_text("\n".join(rows) + "\n")
    patches = shapely.box(7.399, 43.729, 7.401, 43.731)
    fwd = pyproj.Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    inv = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    cx, cy = fwd.transform(7.34, 43.72854)
    a = np.linspace(0, 2 * np.pi, 721)
    ring = np.column_stack([cx + 50 * np.cos(a), cy + 50 * np.sin(a)])
    utm = shapely.convex_hull(shapely.MultiPoint([*ring, fwd.transform(7.46, 43.72899)]))
    utm = shapely.segmentize(utm, 10.0)
    back = shapely.transform(utm, lambda c: np.column_stack(inv.transform(c[:, 0], c[:, 1])))
    assert shapely.intersects(back, patches)  # measured outside uavpath
    text = unverified(read_mission(path), wide_void)
    assert "flies over ground the DEM does not know" in text and "loiter 2" in text


def test_a_building_on_unknown_ground_is_as_tall_as_the_sky_and_said_to_be(void_dem):
    # hostile pass, session 15: a 5 m building whose corner meets the void's patches made a
    # leg 60 m up "enter" it, with no word of the void
    from uavpath.world.envelope import building_tops, standing_on_unknown_ground

    terrain = read_terrain(void_dem)
    on = shapely.box(7.405, 43.7215, 7.4085, 43.7225)  # its east end 0.5 spacing in
    off = shapely.box(7.402, 43.7215, 7.405, 43.7225)
    two = Obstacles(np.array([on, off], dtype=object), ["w1", "w2"], [BUILDING] * 2, [5.0, 5.0])
    assert building_tops(terrain, two, None).tolist() == [np.inf, 15.0]
    text = standing_on_unknown_ground(terrain, two)
    assert text.startswith("1 building (w1) stands on ground the DEM does not know")
    assert standing_on_unknown_ground(read_terrain(void_dem, voids="fill"), two) is None
    assert building_tops(read_terrain(void_dem, voids="fill"), two, None).tolist() == [15.0] * 2


def test_the_unknown_ground_is_grown_half_a_metre_every_way_in_metres(void_dem):
    # review, session 15: rounded corners (quad_segs=2) and 111 km a degree grew it by
    # 0.46 to 0.48 m; measured here in UTM, outside uavpath's own arithmetic
    import pyproj

    unknown = read_terrain(void_dem).unknown
    fwd = pyproj.Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    inv = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    patches = shapely.box(7.408, 43.718, 7.412, 43.722)
    metric = shapely.transform(patches, lambda c: np.column_stack(fwd.transform(*c.T)))
    grown = shapely.segmentize(shapely.buffer(metric, 0.5, quad_segs=32), 1.0)
    back = shapely.transform(grown, lambda c: np.column_stack(inv.transform(*c.T)))
    assert shapely.covers(unknown, back)


def test_an_area_of_two_positions_on_a_meridian_over_a_void_is_measured(void_dem):
    # review, session 15: a skipped item's two positions on the check CRS's central
    # meridian make a hull that is a line both ways; its known part crashed max_over
    from uavpath.mission.read import Region

    crs = "+proj=tmerc +lon_0=7.41 +datum=WGS84 +units=m +no_defs"
    skip = Region("item 2 skipped", "wp 3", np.array([7.41, 7.41]), np.array([43.714, 43.725]),
                  (30.0, 30.0), (1, 2))  # fmt: skip
    f = FlightPath(
        lon=np.array([7.41, 7.41, 7.41]), lat=np.array([43.714, 43.714, 43.725]),
        alt=np.array([0.0, 30.0, 30.0]), home=(7.41, 43.714), source="t", format="waypoints",
        labels=("home", "takeoff", "wp 3"), altitude_frames=("amsl",), home_alt=10.0,
        regions=(skip,),
    )  # fmt: skip
    rep = check_flight(f, NONE, crs, 5.0, terrain=read_terrain(void_dem))
    assert not rep.safe and "(and 1 more) flies over ground" in rep.unverified
    area = rep.legs[-1]
    assert area.kind == "area" and area.unknown_ground
    assert area.ground_m == pytest.approx(30.0, abs=1e-6)  # 40 m AMSL over the plain's 10


def test_a_grid_closes_the_cells_a_long_legs_lon_lat_line_may_bow_over(wide_void):
    # review, session 15: a plan's 9.7 km leg, straight in UTM between open cells, was
    # refused by its own check: its lon/lat line (as ArduPilot flies it) bows 1.9 m over
    # the voids' area, and the grid had closed only a metre around it. Here an 11.3 km leg
    # whose metric chord passes north of the area and whose lon/lat line crosses it.
    import pyproj

    terrain = read_terrain(wide_void)
    lat = 43.731 - 1e-5  # 1.1 m inside the patches' northern edge
    f = _level(7.331, lat, 7.469, lat, 50.0)
    fwd = pyproj.Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    inv = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    (x0, x1), (y0, y1) = fwd.transform([7.331, 7.469], [lat, lat])
    t = np.linspace(0, 1, 2001)
    chord = shapely.LineString(
        np.column_stack(inv.transform(x0 + t * (x1 - x0), y0 + t * (y1 - y0)))
    )
    assert not shapely.intersects(chord, terrain.unknown)  # the metric chord misses it
    assert "flies over ground the DEM does not know" in unverified(f, wide_void)  # the line
    length = float(np.hypot(x1 - x0, y1 - y0))
    closed = shapely.union_all(terrain.unknown_cells_area(length))
    assert shapely.intersects(chord, closed)  # a grid would not have let it through


def test_a_void_another_dem_covers_is_known_ground(void_dem, tmp_path):
    # hostile pass 2, session 15: two DEMs, the second (UTM, no void) covering the first's
    # void with a 200 m hill: the leg 100 m under the hill was "unverifiable", exit 2
    import pyproj

    fwd = pyproj.Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    (x0, x1), (y0, y1) = fwd.transform([7.404, 7.416], [43.714, 43.726])
    path = tmp_path / "hill.tif"
    cols, rows = int((x1 - x0) // 20), int((y1 - y0) // 20)
    z = np.full((rows, cols), 10.0, np.float32)
    z[rows // 2 - 3 : rows // 2 + 3, cols // 2 - 3 : cols // 2 + 3] = 200.0  # under the void
    with rasterio.open(
        path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float32",
        crs=CRS, transform=from_origin(x0, y1, 20.0, 20.0),
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    both = read_terrain([void_dem, path], bbox=(7.405, 43.715, 7.415, 43.725))
    assert len(both.surfaces) == 2 and both.unknown.is_empty  # the second knows it all
    f = _level(7.405, 43.72, 7.415, 43.72, 100.0)
    rep = check_flight(f, NONE, CRS, 5.0, terrain=both)
    assert not rep.safe and rep.unverified is None and "under the ground" in rep.message()
    alone = read_terrain(void_dem, bbox=(7.405, 43.715, 7.415, 43.725))
    assert not alone.unknown.is_empty


def test_a_dem_holding_no_ground_value_without_a_nodata_tag_is_refused(tmp_path):
    # hostile pass 2, session 15: an int16 GeoTIFF's -32768 voids without a nodata tag were
    # read as heights: "32813.66 m above the ground, over the ceiling"
    from uavpath.errors import MapError

    z = np.full((20, 20), 10, np.int16)
    z[9, 9] = -32768
    path = write_lonlat_dem(tmp_path / "untagged.tif", z, VOID_W, VOID_N, VOID_STEP, None)
    with pytest.raises(
        MapError, match=r"holds 1 height outside -11500\.\.9000 m \(e\.g\. -32768\)"
    ):
        read_terrain(path)


def test_a_long_leg_near_the_equator_whose_utm_chord_bows_over_a_void_is_found(tmp_path):
    # review, session 15: a formula for the bow (L**2 tan(lat) / 8R) vanishes at the
    # equator, but a transverse Mercator chord 3 degrees off its central meridian bows
    # 10 m off a 100 km meridian there: a leg 6e-5 degree west of the voids' area passed
    import pyproj

    z = np.full((921, 201), 10.0, np.float32)  # 11.95..12.15 E, 0.46 N..0.46 S
    z[460, 100] = -32768.0  # the void at 12.05 E, 0.00 N
    dem = write_lonlat_dem(tmp_path / "equator.tif", z, 11.95, 0.46, 0.001)
    terrain = read_terrain(dem)
    lon = terrain.unknown.bounds[0] - 6e-5
    crs = "EPSG:32633"
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    (x0, x1), (y0, y1) = fwd.transform([lon, lon], [-0.45, 0.45])
    t = np.linspace(0, 1, 4001)
    chord = shapely.LineString(
        np.column_stack(inv.transform(x0 + t * (x1 - x0), y0 + t * (y1 - y0)))
    )
    assert shapely.intersects(chord, terrain.unknown)  # measured outside uavpath
    f = _level(lon, -0.45, lon, 0.45, 50.0)
    rep = check_flight(f, NONE, crs, 5.0, terrain=terrain)
    assert not rep.safe and "does not know" in (rep.unverified or "")
