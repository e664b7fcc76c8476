"""Mission readers: every command/frame rule, every format, and every bad input.

The files are written by hand in the style of Mission Planner / QGroundControl output.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from uavpath.errors import MissionError
from uavpath.mission.formats import write_mission_files
from uavpath.mission.read import FlightPath, read_mission
from uavpath.mission.waypoints import Mission

HOME_LAT, HOME_LON, HOME_AMSL = 60.53, 26.95, 12.5


# --- helpers -----------------------------------------------------------------------------


def home_row(lat=HOME_LAT, lon=HOME_LON, alt=HOME_AMSL) -> str:
    return f"0\t1\t0\t16\t0\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t{alt:.6f}\t1"


def row(i, cmd, lat=0.0, lon=0.0, alt=0.0, frame=3, p=(0, 0, 0, 0)) -> str:
    """A Mission Planner row: ints, then params and position with fixed decimals."""
    ps = "\t".join(f"{v:.8f}" for v in p)
    return f"{i}\t0\t{frame}\t{cmd}\t{ps}\t{lat:.8f}\t{lon:.8f}\t{alt:.6f}\t1"


def wpl_file(tmp_path, *rows, name="m.waypoints", home=None) -> object:
    path = tmp_path / name
    lines = ["QGC WPL 110", home or home_row(), *rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write(tmp_path, name, content) -> object:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def one_line(path) -> str:
    return " ".join(str(path).splitlines())


def refused(path, *needles) -> str:
    """read_mission(path) raises MissionError: one line, naming the file and the needles."""
    with pytest.raises(MissionError) as info:
        read_mission(path)
    msg = str(info.value)
    assert msg.startswith(f"{one_line(path)}: "), msg
    assert "\n" not in msg and "\r" not in msg
    for n in needles:
        assert n in msg, msg
    return msg


def xyz(fp: FlightPath) -> list[tuple[float, float, float]]:
    return [
        (round(a, 8), round(b, 8), round(c, 6))
        for a, b, c in zip(fp.lon.tolist(), fp.lat.tolist(), fp.alt.tolist(), strict=True)
    ]


def plan_doc(items, home=(HOME_LAT, HOME_LON, HOME_AMSL)) -> dict:
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 3,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": list(home),
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def simple(cmd, params, frame=3, jump=1) -> dict:
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": params[6] if isinstance(params, list) and len(params) > 6 else None,
        # QGC's modes: 1 relative (frame 3), 2 absolute (0), 4 terrain frame (10)
        "AltitudeMode": {0: 2, 5: 2, 10: 4, 11: 4}.get(frame, 1),
        "autoContinue": True,
        "command": cmd,
        "doJumpId": jump,
        "frame": frame,
        "params": params,
        "type": "SimpleItem",
    }


def plan_file(tmp_path, items, name="m.plan", **kw) -> object:
    return write(tmp_path, name, json.dumps(plan_doc(items, **kw), indent=4))


# --- QGC WPL 110 -------------------------------------------------------------------------

MISSION_PLANNER = """\
QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t60.530000\t26.950000\t12.500000\t1
1\t0\t3\t22\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t60.54000000\t26.96000000\t30.000000\t1
2\t0\t3\t16\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t60.53100000\t26.95100000\t40.000000\t1
3\t0\t3\t178\t1.00000000\t8.00000000\t-1.00000000\t0.00000000\t0.00000000\t0.00000000\t0.000000\t1
4\t0\t3\t16\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t60.53200000\t26.95200000\t45.000000\t1
5\t0\t3\t21\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t60.53300000\t26.95300000\t0.000000\t1
"""


def test_wpl_mission_planner_file(tmp_path):
    path = write(tmp_path, "survey.waypoints", MISSION_PLANNER)
    fp = read_mission(path)
    assert fp.format == "waypoints" and fp.source == str(path)
    assert fp.home == (HOME_LON, HOME_LAT)
    # Takeoff climbs over home (its own lat/lon ignored), DO_CHANGE_SPEED adds nothing, the
    # land flies to its point at the current altitude and then descends.
    assert xyz(fp) == [
        (26.95, 60.53, 0.0),
        (26.95, 60.53, 30.0),
        (26.951, 60.531, 40.0),
        (26.952, 60.532, 45.0),
        (26.953, 60.533, 45.0),
        (26.953, 60.533, 0.0),
    ]
    assert fp.labels == ("home", "takeoff", "wp 2", "wp 4", "to land", "land")
    assert fp.notes == ()
    for a in (fp.lon, fp.lat, fp.alt):
        assert a.dtype == np.float64 and a.shape == (6,) and not a.flags.writeable


def test_takeoff_ignores_its_latlon_and_climbs_where_the_vehicle_is(tmp_path):
    path = wpl_file(
        tmp_path,
        row(1, 16, 60.531, 26.951, 20.0),
        row(2, 22, 60.6, 27.0, 50.0),  # second takeoff, elsewhere on paper
    )
    fp = read_mission(path)
    assert xyz(fp)[1:] == [(26.951, 60.531, 20.0), (26.951, 60.531, 50.0)]
    assert fp.labels == ("home", "wp 1", "takeoff")


def test_land_without_location_descends_in_place(tmp_path):
    path = wpl_file(tmp_path, row(1, 22, alt=25.0), row(2, 16, 60.531, 26.951, 25.0), row(3, 21))
    fp = read_mission(path)
    assert xyz(fp)[-2:] == [(26.951, 60.531, 25.0), (26.951, 60.531, 0.0)]
    assert fp.labels[-1] == "land" and "to land" not in fp.labels


def test_land_with_only_one_nonzero_coordinate_is_a_location(tmp_path):
    # ArduPilot flies to a landing point when lat != 0 or lon != 0.
    path = wpl_file(tmp_path, row(1, 22, alt=25.0), row(2, 21, lat=0.0, lon=26.951))
    fp = read_mission(path)
    assert xyz(fp)[-2:] == [(26.951, 0.0, 25.0), (26.951, 0.0, 0.0)]


def test_rtl_flies_home_at_current_altitude_then_lands(tmp_path):
    path = wpl_file(
        tmp_path,
        row(1, 22, alt=30.0),
        row(2, 16, 60.531, 26.951, 35.0),
        row(3, 20, 60.9, 27.9, 99.0, frame=2),  # RTL's own fields mean nothing
    )
    fp = read_mission(path)
    assert xyz(fp)[-3:] == [(26.951, 60.531, 35.0), (26.95, 60.53, 35.0), (26.95, 60.53, 0.0)]
    assert fp.labels[-2:] == ("rtl", "land")


@pytest.mark.parametrize("frame", [0, 5])
def test_amsl_frames_subtract_home_altitude(tmp_path, frame):
    path = wpl_file(
        tmp_path,
        row(1, 22, alt=42.5, frame=frame),
        row(2, 16, 60.531, 26.951, 52.5, frame=frame),
    )
    fp = read_mission(path)
    assert fp.alt.tolist() == [0.0, 30.0, 40.0]
    assert fp.notes == ()


@pytest.mark.parametrize("frame", [3, 6])
def test_relative_frames_are_taken_as_is(tmp_path, frame):
    fp = read_mission(wpl_file(tmp_path, row(1, 16, 60.531, 26.951, 33.0, frame=frame)))
    assert fp.alt.tolist() == [0.0, 33.0] and fp.notes == ()


@pytest.mark.parametrize("frame", [10, 11])
def test_terrain_frames_read_as_relative_with_one_note(tmp_path, frame):
    path = wpl_file(
        tmp_path,
        row(1, 16, 60.531, 26.951, 33.0, frame=frame),
        row(2, 16, 60.532, 26.952, 34.0, frame=frame),
    )
    fp = read_mission(path)
    assert fp.alt.tolist() == [0.0, 33.0, 34.0]
    assert fp.notes == (f"frame {frame} (terrain) read as relative: flat ground assumed",)


@pytest.mark.parametrize(("cmd", "frame"), [(16, 1), (16, 2), (22, 4), (17, 7), (21, 1)])
def test_unsupported_frame_of_a_used_position_is_refused(tmp_path, cmd, frame):
    path = wpl_file(tmp_path, row(1, cmd, 60.531, 26.951, 30.0, frame=frame))
    refused(path, "item 1", f"frame {frame}", "not supported")


def test_do_commands_are_skipped_whatever_their_frame(tmp_path):
    path = wpl_file(
        tmp_path,
        row(1, 178, frame=2, p=(1, 8, -1, 0)),  # DO_CHANGE_SPEED, QGC style frame 2
        row(2, 16, 60.531, 26.951, 30.0),
        row(3, 206, frame=2, p=(25, 0, 1, 0)),  # DO_SET_CAM_TRIGG_DIST
        row(4, 115, frame=99, p=(90, 0, 1, 0)),  # CONDITION_YAW
        row(5, 189, 60.9, 27.9, 0.0, frame=0),  # DO_LAND_START: a marker only
        row(6, 16, 60.532, 26.952, 30.0),
    )
    fp = read_mission(path)
    assert fp.labels == ("home", "wp 2", "wp 6")
    assert fp.lon.tolist() == [26.95, 26.951, 26.952]


def test_zero_latlon_waypoint_holds_position_and_takes_its_altitude(tmp_path):
    path = wpl_file(tmp_path, row(1, 16, 60.531, 26.951, 30.0), row(2, 16, 0.0, 0.0, 55.0))
    fp = read_mission(path)
    assert xyz(fp)[-1] == (26.951, 60.531, 55.0)
    assert fp.labels[-1] == "wp 2"


def test_zero_latlon_first_waypoint_climbs_over_home(tmp_path):
    fp = read_mission(wpl_file(tmp_path, row(1, 16, 0.0, 0.0, 20.0)))
    assert xyz(fp) == [(26.95, 60.53, 0.0), (26.95, 60.53, 20.0)]


def _geodesic_m(lon0, lat0, lon, lat):
    import pyproj

    geod = pyproj.Geod(ellps="WGS84")
    return np.asarray(geod.inv(np.full(len(lon), lon0), np.full(len(lat), lat0), lon, lat)[2])


def test_loiters_are_circles_checked_as_areas(tmp_path):
    path = wpl_file(
        tmp_path,
        row(1, 16, 60.531, 26.951, 30.0),
        row(2, 17, 60.532, 26.952, 31.0, p=(0, 0, 25, 0)),  # LOITER_UNLIM, radius 25
        row(3, 18, 60.533, 26.953, 32.0, p=(2, 0, -15, 0)),  # LOITER_TURNS, ccw radius 15
        row(4, 19, 60.534, 26.954, 33.0, p=(10, 0, 0, 0)),  # LOITER_TIME, no radius: a hover
        row(5, 20),
    )
    fp = read_mission(path)
    assert fp.labels == ("home", "wp 1", "loiter 2", "loiter 3", "loiter 4", "rtl", "land")
    assert fp.alt.tolist() == [0.0, 30.0, 31.0, 32.0, 33.0, 33.0, 0.0] and fp.notes == ()
    a, b = fp.regions
    assert (a.label, a.end, a.alt_m) == ("loiter 2 circle", "loiter 3", (30.0, 32.0))
    assert (b.label, b.end, b.alt_m) == ("loiter 3 circle", "loiter 4", (31.0, 33.0))
    for region, (lon0, lat0), r, nxt in (
        (a, (26.952, 60.532), 25.0, (26.953, 60.533)),
        (b, (26.953, 60.533), 15.0, (26.954, 60.534)),
    ):
        # The last point is the next position; the others a polygon that covers the circle:
        # vertices beyond it, every edge's midpoint at least r from the centre, and none
        # more than 2 cm out (the sagitta bound and the guards).
        assert (region.lon[-1], region.lat[-1]) == nxt
        lon, lat = region.lon[:-1], region.lat[:-1]
        d = _geodesic_m(lon0, lat0, lon, lat)
        assert d.min() >= r and d.max() <= r + 0.02
        mid = _geodesic_m(lon0, lat0, (lon + np.roll(lon, 1)) / 2, (lat + np.roll(lat, 1)) / 2)
        assert mid.min() >= r and len(lon) >= 16
    assert fp.extent_lonlat()[0].shape == (len(fp.lon) + len(a.lon) + len(b.lon),)


def test_loiter_to_alt_climbs_on_its_circle_or_is_skipped(tmp_path):
    path = wpl_file(
        tmp_path,
        row(1, 22, alt=20.0),
        row(2, 31, 60.531, 26.951, 60.0, p=(1, 30, 0, 0)),  # radius 30 m (param 2)
        row(3, 16, 60.532, 26.952, 60.0),
    )
    fp = read_mission(path)
    circle, skipped = fp.regions
    assert (circle.label, circle.end, circle.alt_m) == ("loiter 2 circle", "wp 3", (20.0, 60.0))
    d = _geodesic_m(26.951, 60.531, circle.lon[:-1], circle.lat[:-1])
    assert d.min() >= 30.0 and d.max() <= 30.02
    # ArduCopter has no LOITER_TO_ALT: it flies from the takeoff straight to wp 3.
    assert (skipped.label, skipped.end, skipped.alt_m) == ("item 2 skipped", "wp 3", (20.0, 60.0))
    assert skipped.lon.tolist() == [26.95, 26.952] and skipped.lat.tolist() == [60.53, 60.532]


@pytest.mark.parametrize(
    ("item", "needles"),
    [
        (row(2, 18, 60.531, 26.951, 30.0, p=(1, 0, 0, 0)), ["item 2", "CIRCLE_RADIUS"]),
        (row(2, 18, 60.531, 26.951, 30.0, p=(1, 0, 0.5, 0)), ["radius 0.5 m"]),
        (row(2, 17, 60.531, 26.951, 30.0, p=(0, 0, 10001, 0)), ["above 10000 m"]),
        (row(2, 31, 60.531, 26.951, 30.0, p=(1, 0, 20, 0)), ["WP_LOITER_RAD"]),
        (row(2, 82, 60.531, 26.951, 30.0), ["command 82 (NAV_SPLINE_WAYPOINT)", "curve"]),
    ],
)
def test_loiters_and_splines_whose_flight_is_not_known_are_refused(tmp_path, item, needles):
    refused(wpl_file(tmp_path, row(1, 22, alt=20.0), item), *needles)


@pytest.mark.parametrize(
    "after",
    [row(3, 22, alt=40.0), row(3, 21), row(3, 16, alt=40.0), row(3, 17, alt=40.0)],
    ids=["takeoff", "land-here", "wp-here", "loiter-here"],
)
def test_after_a_circle_an_item_must_fly_to_a_position(tmp_path, after):
    circle = row(2, 18, 60.531, 26.951, 30.0, p=(1, 0, 20, 0))
    refused(wpl_file(tmp_path, row(1, 22, alt=20.0), circle, after), "item 3", "loiter 2 circle")
    # DO items and holds in between change nothing; a position, or an RTL, is accepted.
    for ok in (row(5, 16, 60.532, 26.952, 30.0), row(5, 21, 60.532, 26.952), row(5, 20)):
        rows = [row(1, 22, alt=20.0), circle, row(3, 178, p=(1, 5, -1, 0)), row(4, 93), ok]
        fp = read_mission(wpl_file(tmp_path, *rows))
        (region,) = fp.regions
        assert region.end == fp.labels[fp.labels.index("loiter 2") + 1]


def test_do_jump_is_refused(tmp_path):
    path = wpl_file(tmp_path, row(1, 16, 60.531, 26.951, 30.0), row(2, 177, p=(1, 3, 0, 0)))
    refused(path, "item 2", "command 177 (DO_JUMP) is not supported", "loops")


@pytest.mark.parametrize(
    ("cmd", "name"),
    [(601, "DO_JUMP_TAG"), (179, "DO_SET_HOME"), (192, "DO_REPOSITION"), (224, "DO_SET_MISSION")],
)
def test_do_commands_that_change_the_route_are_refused(tmp_path, cmd, name):
    refused(wpl_file(tmp_path, row(1, cmd)), name, "not supported")


@pytest.mark.parametrize("cmd", [30, 82, 84, 85, 0, 111, 213, 42702])
def test_unlisted_nav_commands_are_refused_by_number(tmp_path, cmd):
    refused(wpl_file(tmp_path, row(1, cmd, 60.531, 26.951, 30.0)), f"command {cmd} (")


def test_altitude_zero_waypoint_is_read_literally_with_a_note(tmp_path):
    path = wpl_file(tmp_path, row(1, 22, alt=30.0), row(2, 16, 60.531, 26.951, 0.0))
    fp = read_mission(path)
    assert fp.alt.tolist() == [0.0, 30.0, 0.0]
    assert fp.notes == ("item 2: altitude 0 read as 0 m (ArduCopter would hold altitude)",)


def test_home_altitude_zero_with_amsl_frame_is_noted(tmp_path):
    path = wpl_file(tmp_path, row(1, 16, 60.531, 26.951, 40.0, frame=0), home=home_row(alt=0.0))
    fp = read_mission(path)
    assert fp.alt.tolist() == [0.0, 40.0]
    assert fp.notes == ("home altitude is 0 m AMSL: AMSL altitudes read as above home",)


def test_flying_on_after_a_landing_is_noted_unless_it_takes_off(tmp_path):
    on = wpl_file(tmp_path, row(1, 22, alt=20.0), row(2, 21), row(3, 16, 60.531, 26.951, 30.0))
    fp = read_mission(on)
    assert fp.labels == ("home", "takeoff", "land", "wp 3")
    assert fp.notes == ("item 3 comes after a landing without a takeoff: read as flown",)
    again = wpl_file(
        tmp_path, row(1, 22, alt=20.0), row(2, 20), row(3, 22, alt=25.0), name="again.waypoints"
    )
    fp = read_mission(again)
    # RTL above home adds no position (the vehicle is there already): one leg down.
    assert fp.labels == ("home", "takeoff", "land", "takeoff")
    assert fp.alt.tolist() == [0.0, 20.0, 0.0, 25.0] and fp.notes == ()


def test_land_as_first_item_adds_no_position(tmp_path):
    fp = read_mission(wpl_file(tmp_path, row(1, 21)))
    assert xyz(fp) == [(26.95, 60.53, 0.0)]


def test_home_only_mission(tmp_path):
    fp = read_mission(wpl_file(tmp_path))
    assert xyz(fp) == [(26.95, 60.53, 0.0)] and fp.labels == ("home",)


def test_wpl_spaces_crlf_bom_blank_lines_and_txt_suffix(tmp_path):
    text = (
        "\ufeffQGC WPL 110\r\n"
        "0 1 0 16 0 0 0 0 60.53 26.95 12.5 1\r\n"
        "\r\n"
        "1  0  3  16  0 0 0 0  60.531 26.951 30 1 \r\n"
    )
    path = write(tmp_path, "MISSION.TXT", text)
    fp = read_mission(path)
    assert fp.format == "waypoints"
    assert xyz(fp) == [(26.95, 60.53, 0.0), (26.951, 60.531, 30.0)]


WPL_BAD = {
    "bad_header": ("QGC WPL 120\n" + home_row(), "bad header"),
    "no_header": (home_row() + "\n", "bad header"),
    "header_only": ("QGC WPL 110\n\n", "no home row"),
    "few_fields": ("QGC WPL 110\n" + home_row() + "\n1\t0\t3\t16\t0\t0\n", "expected 12 fields"),
    "many_fields": ("QGC WPL 110\n" + home_row() + "\t7\n", "found 13"),
    "decimal_comma": ("QGC WPL 110\n" + home_row().replace("60.53", "60,53"), "not a number"),
    "float_index": (
        "QGC WPL 110\n" + home_row() + "\n" + row(1, 16).replace("1", "1.0", 1),
        "index",
    ),
    "float_command": ("QGC WPL 110\n" + home_row().replace("\t16\t", "\t16.0\t"), "command"),
    "underscore": ("QGC WPL 110\n" + home_row().replace("12.5", "1_2.5"), "not a number"),
    "out_of_order": ("QGC WPL 110\n" + home_row() + "\n" + row(2, 16, 1, 1, 5), "expected 1"),
    "lat_range": ("QGC WPL 110\n" + home_row() + "\n" + row(1, 16, 91.0, 26.9, 5), "latitude 91"),
    "lon_range": ("QGC WPL 110\n" + home_row() + "\n" + row(1, 16, 60.5, 181, 5), "longitude 181"),
    "home_lat": ("QGC WPL 110\n" + home_row(lat=-90.5), "latitude -90.5"),
    "home_unset": ("QGC WPL 110\n" + home_row(lat=0.0, lon=0.0), "not set"),
    "home_nan": ("QGC WPL 110\n" + home_row().replace("60.53000000", "nan"), "not finite"),
    "lon_inf": ("QGC WPL 110\n" + home_row() + "\n" + row(1, 16, 60.5, math.inf, 5), "finite"),
    "lat_nan_only": (
        "QGC WPL 110\n" + home_row() + "\n" + row(1, 16, math.nan, 26.9, 5),
        "missing",
    ),
    "alt_inf": ("QGC WPL 110\n" + home_row() + "\n" + row(1, 22, alt=math.inf), "altitude"),
    "alt_nan": ("QGC WPL 110\n" + home_row() + "\n" + row(1, 16, 60.5, 26.9, math.nan), "altitude"),
    "cmd_range": ("QGC WPL 110\n" + home_row() + "\n" + row(1, 70000), "not a MAVLink command"),
    "nul": ("QGC WPL 110\n" + home_row() + "\x00\n", "not an integer"),
    # float() reads other scripts' digits; no ground station writes them
    "fullwidth_alt": ("QGC WPL 110\n" + home_row().replace("12.5", "\uff11\uff12.5"), "field 11"),
    # a dotless i and a dotted capital I: re's IGNORECASE took them for "inf", float() not
    "dotless_inf": ("QGC WPL 110\n" + home_row().replace("12.500000", "\u0131nf"), "field 11"),
    "dotted_inf": ("QGC WPL 110\n" + home_row().replace("12.500000", "\u0130nf"), "field 11"),
    "arabic_frame": ("QGC WPL 110\n" + home_row().replace("\t16\t", "\t\u0661\u0666\t"), "command"),
}


def test_a_bad_row_of_long_numbers_is_refused_at_once(tmp_path):
    # The one-pattern row test backtracked through every split of a run of digits: this row
    # took 36 s to refuse, a row of 20-digit fields would take some 20 minutes.
    import time

    digits = "\t".join(["123456789012"] * 7)
    path = wpl_file(tmp_path, f"1\t0\t3\t16\t{digits}\tx")
    t0 = time.perf_counter()
    refused(path, "autocontinue 'x' is not an integer")
    assert time.perf_counter() - t0 < 5.0


_TOKENS = ["0", "1", "3", "16", "+5", "-3", "007", "1" * 12, "1" * 13, "nan", "NaN", "-inf",
           "+INF", "infinity", "1e5", "1E+05", "1e", ".5", "5.", ".", "-.5e-3", "1_0",
           "\uff11", "\u0661", "\u0131nf", "0x10", "-0", "+-1", "e5", "5e5.1"]  # fmt: skip
_SEPARATORS = ["\t", " ", "  ", " \t", "\u00a0", "\u3000", "\x1f"]


_VALID = ["0", "1", "16", "60.531", "26.951", "-2.25e1", ".5", "5.", "4e1"]
# about one field in ten from the odd tokens: most rows are read, on the fast path
_FIELD = st.sampled_from(_VALID * 32 + _TOKENS)


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(
    # mostly numbers a ground station writes, so that many rows take the fast path
    fields=st.lists(_FIELD, min_size=8, max_size=8),
    extra=st.sampled_from([[]] * 8 + [["0"], ["0", "1"]]),
    seps=st.lists(st.sampled_from(_SEPARATORS), min_size=13, max_size=13),
)
def test_the_row_pattern_reads_what_the_fields_read(tmp_path, monkeypatch, fields, extra, seps):
    # Every row the one-pattern fast path reads is read to the same flight, or refused with
    # the same error, field by field (the fast path switched off).
    import uavpath.mission.read as read

    fields = ["1", "0", "3", "16", *fields, *extra][:13]
    line = "".join(f + s for f, s in zip(fields, seps, strict=False)).rstrip()
    path = wpl_file(tmp_path, line, name="r.waypoints")

    def outcome():
        try:
            fp = read_mission(path)
        except MissionError as e:
            return str(e)
        return (fp.lon.tobytes(), fp.lat.tobytes(), fp.alt.tobytes(), fp.labels, fp.notes)

    fast = outcome()
    event("read" if isinstance(fast, tuple) else "refused")
    with monkeypatch.context() as m:
        m.setattr(read, "_WPL_ROW", re.compile(r"(?!)"))  # matches nothing
        assert outcome() == fast


def test_wpl_rows_split_by_other_white_space_read_field_by_field(tmp_path):
    """A no-break space between fields fails the fast row pattern; the fields still read."""
    nbsp = row(1, 16, 60.531, 26.951, 30).replace("\t", "\u00a0")
    assert xyz(read_mission(wpl_file(tmp_path, nbsp))) == [
        (26.95, 60.53, 0.0),
        (26.951, 60.531, 30.0),
    ]


@pytest.mark.parametrize("case", sorted(WPL_BAD))
def test_bad_waypoints_files_are_refused(tmp_path, case):
    text, needle = WPL_BAD[case]
    refused(write(tmp_path, "bad.waypoints", text), needle)


# --- QGroundControl .plan ----------------------------------------------------------------

QGC_PLAN = """\
{
    "fileType": "Plan",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 3,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            {
                "AMSLAltAboveTerrain": null, "Altitude": 30, "AltitudeMode": 1,
                "autoContinue": true, "command": 22, "doJumpId": 1, "frame": 3,
                "params": [0, 0, 0, null, 60.5305, 26.9505, 30], "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null, "Altitude": 40, "AltitudeMode": 1,
                "autoContinue": true, "command": 16, "doJumpId": 2, "frame": 3,
                "params": [0, 0, 0, null, 60.531, 26.951, 40], "type": "SimpleItem"
            },
            {
                "autoContinue": true, "command": 178, "doJumpId": 3, "frame": 2,
                "params": [1, 8, -1, 0, 0, 0, 0], "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null, "Altitude": 62.5, "AltitudeMode": 2,
                "autoContinue": true, "command": 16, "doJumpId": 4, "frame": 0,
                "params": [0, 0, 0, null, 60.532, 26.952, 62.5], "type": "SimpleItem"
            },
            {
                "autoContinue": true, "command": 20, "doJumpId": 5, "frame": 2,
                "params": [0, 0, 0, 0, 0, 0, 0], "type": "SimpleItem"
            }
        ],
        "plannedHomePosition": [60.53, 26.95, 12.5],
        "vehicleType": 2,
        "version": 2
    },
    "rallyPoints": {"points": [], "version": 2},
    "version": 1
}
"""


def test_plan_qgroundcontrol_file(tmp_path):
    path = write(tmp_path, "flight.plan", QGC_PLAN)
    fp = read_mission(path)
    assert fp.format == "plan" and fp.home == (HOME_LON, HOME_LAT)
    assert xyz(fp) == [
        (26.95, 60.53, 0.0),
        (26.95, 60.53, 30.0),
        (26.951, 60.531, 40.0),
        (26.952, 60.532, 50.0),  # frame 0: 62.5 AMSL - 12.5 home
        (26.95, 60.53, 50.0),
        (26.95, 60.53, 0.0),
    ]
    assert fp.labels == ("home", "takeoff", "wp 2", "wp 4", "rtl", "land")


def test_plan_reads_like_the_same_mission_as_waypoints(tmp_path):
    rows = [
        (22, 0.0, 0.0, 30.0, 3),
        (16, 60.531, 26.951, 40.0, 3),
        (16, 60.532, 26.952, 62.5, 0),
        (16, 0.0, 0.0, 20.0, 10),
        (21, 60.533, 26.953, 0.0, 3),
    ]
    wpl = wpl_file(
        tmp_path, *(row(i, c, la, lo, a, f) for i, (c, la, lo, a, f) in enumerate(rows, 1))
    )
    items = [
        simple(c, [0, 0, 0, None, la, lo, a], f, i) for i, (c, la, lo, a, f) in enumerate(rows, 1)
    ]
    a, b = read_mission(wpl), read_mission(plan_file(tmp_path, items))
    assert xyz(a) == xyz(b) and a.labels == b.labels and a.notes == b.notes and a.home == b.home
    assert len(a.labels) == 7


def test_plan_null_latlon_means_here(tmp_path):
    items = [
        simple(16, [0, 0, 0, None, 60.531, 26.951, 30], jump=1),
        simple(16, [0, 0, 0, None, None, None, 45], jump=2),
        simple(21, [0, 0, 0, None, None, None, None], jump=3),  # land in place, alt unused
    ]
    fp = read_mission(plan_file(tmp_path, items))
    assert xyz(fp)[1:] == [(26.951, 60.531, 30.0), (26.951, 60.531, 45.0), (26.951, 60.531, 0.0)]


@pytest.mark.parametrize(
    ("params", "needle"),
    [
        ([0, 0, 0, None, 60.531, None, 30], "latitude or longitude is missing"),
        ([0, 0, 0, None, 60.531, 26.951, None], "altitude is missing"),
        ([0, 0, 0, None, 60.531, 26.951], "7 values"),
        ([0, 0, 0, None, "60.531", 26.951, 30], "not a number"),
        ([0, 0, 0, None, 60.531, 26.951, True], "not a number"),
        ([0, 0, 0, None, 60.531, 26.951, 1e400], "altitude"),
        ("0,0,0,0,60.5,26.9,30", "7 values"),
    ],
)
def test_plan_bad_params_are_refused(tmp_path, params, needle):
    refused(plan_file(tmp_path, [simple(16, params)]), "item 1", needle)


def test_plan_with_no_items_is_home_only(tmp_path):
    fp = read_mission(plan_file(tmp_path, []))
    assert xyz(fp) == [(26.95, 60.53, 0.0)] and fp.labels == ("home",) and fp.format == "plan"


def test_plan_complex_item_is_refused(tmp_path):
    survey = {
        "TransectStyleComplexItem": {"CameraCalc": {}, "Items": [], "TurnAroundDistance": 10},
        "angle": 0,
        "complexItemType": "survey",
        "polygon": [[60.531, 26.951], [60.532, 26.951], [60.532, 26.952]],
        "type": "ComplexItem",
        "version": 5,
    }
    items = [simple(22, [0, 0, 0, None, 0, 0, 30]), survey]
    refused(plan_file(tmp_path, items), "item 2", "complex items (survey)", ".waypoints")


def test_plan_do_jump_is_refused(tmp_path):
    items = [simple(16, [0, 0, 0, None, 60.531, 26.951, 30]), simple(177, [1, 2, 0, 0, 0, 0, 0])]
    refused(plan_file(tmp_path, items), "item 2", "(DO_JUMP) is not supported")


def _plan_text(**mission) -> str:
    doc = plan_doc([])
    doc["mission"].update(mission)
    return json.dumps(doc)


PLAN_BAD = {
    "not_json": ('{"fileType": "Plan", ', "not valid JSON"),
    "array": ("[1, 2, 3]", '"fileType": "Plan"'),
    "geofence_file": ('{"fileType": "GeoFence"}', '"fileType": "Plan"'),
    "no_mission": ('{"fileType": "Plan", "version": 1}', '"mission"'),
    "home_short": (_plan_text(plannedHomePosition=[60.53, 26.95]), "plannedHomePosition"),
    "home_text": (_plan_text(plannedHomePosition=["60.53", 26.95, 0]), "not a number"),
    "home_unset": (_plan_text(plannedHomePosition=[0, 0, 0]), "not set"),
    "home_lat": (_plan_text(plannedHomePosition=[95, 26.95, 0]), "latitude 95"),
    "home_nan": (
        '{"fileType":"Plan","mission":{"plannedHomePosition":[NaN,1,0],"items":[]}}',
        "finite",
    ),
    "no_items": (_plan_text(items=None), "mission.items"),
    "items_object": (_plan_text(items={"a": 1}), "mission.items"),
    "item_number": (_plan_text(items=[3]), "item 1 is not a JSON object"),
    "item_type": (_plan_text(items=[{"type": "Waypoint"}]), "unsupported item type"),
    "no_command": (_plan_text(items=[{"type": "SimpleItem", "frame": 3}]), "command"),
    "command_text": (_plan_text(items=[dict(simple(16, [0] * 7), command="16")]), "command"),
    "command_bool": (_plan_text(items=[dict(simple(16, [0] * 7), command=True)]), "command"),
    "command_frac": (_plan_text(items=[dict(simple(16, [0] * 7), command=16.5)]), "command"),
    "frame_neg": (_plan_text(items=[dict(simple(16, [0] * 7), frame=-1)]), "frame"),
    "deep": ("[" * 100_000 + "]" * 100_000, "JSON"),
    "huge_int": ('{"fileType": "Plan", "x": ' + "9" * 5000 + "}", "not valid JSON"),
}


@pytest.mark.parametrize("case", sorted(PLAN_BAD))
def test_bad_plan_files_are_refused(tmp_path, case):
    text, needle = PLAN_BAD[case]
    refused(write(tmp_path, "bad.plan", text), needle)


# --- GeoJSON -----------------------------------------------------------------------------


def test_geojson_feature_collection_with_z_and_a_marker(tmp_path):
    doc = {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": {"name": "start"}, "geometry": None},
            {
                "type": "Feature",
                "properties": {"name": "route"},
                "geometry": {
                    "type": "LineString",
                    "coordinates": [
                        [26.95, 60.53, 40],
                        [26.951, 60.531, 41.5],
                        [26.952, 60.53, 40],
                    ],
                },
            },
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Point", "coordinates": [1, 2]},
            },
        ],
    }
    fp = read_mission(write(tmp_path, "route.geojson", json.dumps(doc, indent=1)))
    assert fp.format == "geojson" and fp.home == (26.95, 60.53)
    assert xyz(fp) == [(26.95, 60.53, 40.0), (26.951, 60.531, 41.5), (26.952, 60.53, 40.0)]
    assert fp.labels == ("v 0", "v 1", "v 2")
    assert fp.notes == ("GeoJSON altitudes read as metres above home",)


def test_geojson_feature_without_z_has_nan_altitude(tmp_path):
    doc = {
        "type": "Feature",
        "properties": None,
        "geometry": {"type": "LineString", "coordinates": [[26.95, 60.53], [26.951, 60.531]]},
    }
    fp = read_mission(write(tmp_path, "route.json", json.dumps(doc)))
    assert fp.format == "geojson" and np.isnan(fp.alt).all() and fp.alt.shape == (2,)
    assert fp.lon.tolist() == [26.95, 26.951] and fp.notes == ()


def test_geojson_bare_geometry_with_mixed_dimensions(tmp_path):
    doc = {"type": "LineString", "coordinates": [[26.95, 60.53], [26.951, 60.531, 30]]}
    fp = read_mission(write(tmp_path, "line.geojson", json.dumps(doc)))
    assert np.isnan(fp.alt[0]) and fp.alt[1] == 30.0


def test_geojson_single_vertex_and_geometry_collection(tmp_path):
    doc = {
        "type": "GeometryCollection",
        "geometries": [
            {"type": "Point", "coordinates": [0, 0]},
            {"type": "LineString", "coordinates": [[1, 2]]},
        ],
    }
    fp = read_mission(write(tmp_path, "gc.geojson", json.dumps(doc)))
    assert (fp.lon.tolist(), fp.lat.tolist()) == ([1.0], [2.0]) and np.isnan(fp.alt[0])
    assert fp.labels == ("v 0",) and fp.home == (1.0, 2.0)


LINE = {"type": "LineString", "coordinates": [[26.95, 60.53], [26.951, 60.531]]}


def _fc(*geoms) -> str:
    feats = [{"type": "Feature", "properties": {}, "geometry": g} for g in geoms]
    return json.dumps({"type": "FeatureCollection", "features": feats})


def _line(*coords) -> str:
    return json.dumps({"type": "LineString", "coordinates": list(coords)})


GEOJSON_BAD = {
    "not_json": ("{'type': 'LineString'}", "not valid JSON"),
    "array": ("[[26.95, 60.53]]", "not GeoJSON"),
    "point_only": (_fc({"type": "Point", "coordinates": [26.95, 60.53]}), "0 LineStrings"),
    "no_geometry": (_fc(None), "0 LineStrings"),
    "two_lines": (_fc(LINE, LINE), "2 LineStrings"),
    "multi": (_fc({"type": "MultiLineString", "coordinates": [LINE["coordinates"]]}), "MultiLine"),
    "unknown_type": ('{"type": "Topology"}', "not GeoJSON"),
    "plan": ('{"fileType": "Plan", "mission": {}}', ".plan"),
    "no_features": ('{"type": "FeatureCollection"}', "features"),
    "empty": (_line(), "no coordinates"),
    "coords_text": ('{"type": "LineString", "coordinates": "26.95 60.53"}', "not a list"),
    "one_number": (_line([26.95]), "vertex 0"),
    "four_numbers": (_line([26.95, 60.53, 1, 2]), "vertex 0"),
    "strings": (_line(["26.95", "60.53"]), "not a number"),
    "null_lon": (_line([26.95, 60.53], [None, 60.53]), "v 1"),
    "null_alt": (_line([26.95, 60.53, None]), "altitude"),
    "lat_range": (_line([26.95, 60.53], [26.95, 95.0]), "latitude 95"),
    "lon_range": (_line([-190.0, 60.53]), "longitude -190"),
    "inf": ('{"type": "LineString", "coordinates": [[Infinity, 60.53]]}', "finite"),
}


@pytest.mark.parametrize("case", sorted(GEOJSON_BAD))
def test_bad_geojson_files_are_refused(tmp_path, case):
    text, needle = GEOJSON_BAD[case]
    refused(write(tmp_path, "bad.geojson", text), needle)


# --- KML ---------------------------------------------------------------------------------

KML_NS = """\
<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2">
  <Document>
    <name>route</name>
    <Placemark>
      <name>start</name>
      <Point><coordinates>26.95,60.53,0</coordinates></Point>
    </Placemark>
    <Placemark>
      <name>route</name>
      <LineString>
        <altitudeMode>{mode}</altitudeMode>
        <coordinates>
          26.95,60.53,40 26.951,60.531,41.5
          26.952,60.53,40
        </coordinates>
      </LineString>
    </Placemark>
  </Document>
</kml>
"""


def test_kml_with_namespace_relative_to_ground(tmp_path):
    fp = read_mission(write(tmp_path, "route.kml", KML_NS.replace("{mode}", "relativeToGround")))
    assert fp.format == "kml" and fp.home == (26.95, 60.53)
    assert xyz(fp) == [(26.95, 60.53, 40.0), (26.951, 60.531, 41.5), (26.952, 60.53, 40.0)]
    assert fp.labels == ("v 0", "v 1", "v 2") and fp.notes == ()


@pytest.mark.parametrize("mode", ["absolute", "clampToGround"])
def test_kml_other_altitude_modes_are_noted(tmp_path, mode):
    fp = read_mission(write(tmp_path, "route.KML", KML_NS.replace("{mode}", mode)))
    assert fp.alt.tolist() == [40.0, 41.5, 40.0]
    assert fp.notes[0].startswith(f"altitudeMode {mode}: altitudes")
    assert fp.altitude_frames == (("amsl",) if mode == "absolute" else ("terrain",))


def test_kml_without_namespace_or_altitude(tmp_path):
    text = (
        "<kml><Placemark><LineString><coordinates>"
        "26.95,60.53 26.951 , 60.531\n\t26.952,60.53"
        "</coordinates></LineString></Placemark></kml>"
    )
    fp = read_mission(write(tmp_path, "plain.kml", text))
    assert fp.lon.tolist() == [26.95, 26.951, 26.952]
    assert fp.lat.tolist() == [60.53, 60.531, 60.53]
    assert np.isnan(fp.alt).all() and fp.notes == ()  # no altitudes: nothing to remark on


@pytest.mark.parametrize("where", ["placemarks", "multigeometry", "gx_track"])
def test_kml_with_more_than_one_path_is_refused(tmp_path, where):
    ls = "<LineString><coordinates>{}</coordinates></LineString>"
    body = {
        "placemarks": f"<Placemark>{ls.format('1,2,3 4,5,6')}</Placemark>"
        f"<Placemark>{ls.format('7,8,9 10,11,12')}</Placemark>",
        "multigeometry": f"<Placemark><MultiGeometry>{ls.format('1,2,3 4,5,6')}"
        f"{ls.format('7,8,9 10,11,12')}</MultiGeometry></Placemark>",
        "gx_track": f"<Placemark>{ls.format('1,2,3 4,5,6')}</Placemark>"
        "<Placemark><gx:Track><gx:coord>7 8 9</gx:coord></gx:Track></Placemark>",
    }[where]
    text = (
        '<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2">'
        f"<Document>{body}</Document></kml>"
    )
    needle = "gx:Track" if where == "gx_track" else "2 LineStrings found (expected exactly one)"
    refused(write(tmp_path, "two.kml", text), needle)


LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE kml [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>
<kml><Placemark><name>&b;</name><LineString><coordinates>1,2</coordinates></LineString>
</Placemark></kml>"""

KML_BAD = {
    "entities": (LAUGHS, "DOCTYPE or ENTITY"),
    "entity_only": ('<!ENTITY x "y"><kml/>', "DOCTYPE or ENTITY"),
    "not_xml": ("<kml><LineString><coordinates>1,2</LineString></kml>", "not valid XML"),
    "text": ("lon,lat 26.95,60.53", "not valid XML"),
    "html": ("<html><body>26.95,60.53</body></html>", "not a KML"),
    "other_ns": ('<kml xmlns="http://example.com/kml"><LineString/></kml>', "not a KML"),
    "old_ns_line": (
        '<kml><Document xmlns="http://earth.google.com/kml/2.1"><LineString>'
        "<coordinates>1,2</coordinates></LineString></Document></kml>",
        "no LineString",
    ),
    "no_line": (
        "<kml><Placemark><Point><coordinates>1,2</coordinates></Point></Placemark></kml>",
        "no LineString",
    ),
    "no_coords": (
        "<kml><LineString><tessellate>1</tessellate></LineString></kml>",
        "no <coordinates>",
    ),
    "empty_coords": (
        "<kml><LineString><coordinates>  </coordinates></LineString></kml>",
        "no coordinates",
    ),
    "four": (
        "<kml><LineString><coordinates>1,2,3,4</coordinates></LineString></kml>",
        "coordinate 0",
    ),
    "one": ("<kml><LineString><coordinates>1,2 3</coordinates></LineString></kml>", "coordinate 1"),
    "words": ("<kml><LineString><coordinates>a,b</coordinates></LineString></kml>", "coordinate 0"),
    "lat": (
        "<kml><LineString><coordinates>26.9,91</coordinates></LineString></kml>",
        "latitude 91",
    ),
    "nan": ("<kml><LineString><coordinates>nan,60</coordinates></LineString></kml>", "finite"),
    "inf_alt": (
        "<kml><LineString><coordinates>1,2,inf</coordinates></LineString></kml>",
        "altitude",
    ),
}


@pytest.mark.parametrize("case", sorted(KML_BAD))
def test_bad_kml_files_are_refused(tmp_path, case):
    text, needle = KML_BAD[case]
    refused(write(tmp_path, "bad.kml", text), needle)


# --- files in general --------------------------------------------------------------------


def test_missing_file(tmp_path):
    refused(tmp_path / "nope.waypoints", "file not found")


def test_directory(tmp_path):
    (tmp_path / "dir.plan").mkdir()
    refused(tmp_path / "dir.plan", "is a directory")


@pytest.mark.parametrize("suffix", [".waypoints", ".plan", ".geojson", ".kml"])
def test_not_utf8(tmp_path, suffix):
    path = write(tmp_path, "latin1" + suffix, "QGC WPL 110\n# Järvenpää\n".encode("latin-1"))
    refused(path, "not UTF-8", "offset 15")


@pytest.mark.parametrize("text", ["", "  \n\t\r\n", "\ufeff"])
def test_empty_file(tmp_path, text):
    refused(write(tmp_path, "empty.kml", text), "file is empty")


@pytest.mark.parametrize("name", ["mission.mission", "mission", "mission.kmz", "plan.json.bak"])
def test_unsupported_suffix(tmp_path, name):
    refused(write(tmp_path, name, MISSION_PLANNER), "unsupported file type", ".waypoints")


def test_error_is_one_line_even_for_a_name_with_a_newline(tmp_path):
    refused(tmp_path / "two\nlines.waypoints", "file not found")


def test_path_as_str_is_kept_as_given(tmp_path):
    path = write(tmp_path, "m.waypoints", MISSION_PLANNER)
    fp = read_mission(str(path))
    assert fp.source == str(path) and isinstance(fp.source, str)
    assert isinstance(fp, FlightPath) and fp.home == (26.95, 60.53)


def test_mission_error_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="file not found"):
        read_mission(tmp_path / "nope.kml")


def test_flight_path_rejects_mismatched_lengths():
    with pytest.raises(ValueError, match="same length"):
        FlightPath(np.zeros(2), np.zeros(2), np.zeros(2), (0.0, 0.0), "x", "kml", ("v 0",))


def _horizontal_route(fp: FlightPath) -> list[tuple[float, float]]:
    """(lon, lat) in flying order with consecutive repeats (climbs, descents) merged."""
    out: list[tuple[float, float]] = []
    for p in zip(np.round(fp.lon, 8).tolist(), np.round(fp.lat, 8).tolist(), strict=True):
        if not out or p != out[-1]:
            out.append(p)
    return out


def test_reads_back_the_files_uavpath_writes(tmp_path):
    # Only what holds whatever the writers add around the waypoints (takeoff, land, ...):
    # the same route over the ground, flown at the mission altitude or on the ground.
    lon = np.array([26.95, 26.9512345, 26.953])
    lat = np.array([60.53, 60.5311111, 60.5325])
    m = Mission(
        lon=lon,
        lat=lat,
        alt_m=42.0,
        cells=np.zeros((3, 2), np.int64),
        name="t",
        length_m=1.0,
        properties={},
    )
    files = write_mission_files(tmp_path, "m", m)
    assert {f.suffix for f in files} >= {".waypoints", ".plan", ".geojson", ".kml"}
    for f in files:
        if f.suffix not in (".waypoints", ".plan", ".geojson", ".kml"):
            continue
        fp = read_mission(f)
        assert _horizontal_route(fp) == list(zip(lon.tolist(), lat.tolist(), strict=True)), f
        assert set(fp.alt.tolist()) <= {0.0, 42.0} and 42.0 in fp.alt.tolist(), f
        assert fp.home == (lon[0], lat[0])


# --- fuzz: MissionError or a well-formed FlightPath, nothing else ------------------------

FUZZ = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
SUFFIXES = [".waypoints", ".plan", ".geojson", ".kml"]


def outcome(path) -> FlightPath | None:
    """Read ``path``; None for a MissionError; any other exception fails the test."""
    try:
        fp = read_mission(path)
    except MissionError as e:
        assert "\n" not in str(e) and str(e).startswith(f"{one_line(path)}: ")
        return None
    n = len(fp.labels)
    assert n >= 1 and fp.lon.shape == fp.lat.shape == fp.alt.shape == (n,)
    assert np.all(np.abs(fp.lat) <= 90) and np.all(np.abs(fp.lon) <= 180)
    assert (float(fp.lon[0]), float(fp.lat[0])) == fp.home
    return fp


@FUZZ
@given(data=st.binary(max_size=300), suffix=st.sampled_from(SUFFIXES))
def test_fuzz_random_bytes(tmp_path, data, suffix):
    outcome(write(tmp_path, "fuzz" + suffix, data))


@FUZZ
@given(lines=st.lists(st.text(max_size=60), max_size=6))
def test_fuzz_garbage_lines_after_a_wpl_header(tmp_path, lines):
    outcome(write(tmp_path, "fuzz.waypoints", "\n".join(["QGC WPL 110", home_row(), *lines])))


coord = st.one_of(
    st.sampled_from([0.0, 60.53, 26.95, -90.0, 180.0, 91.0, -181.0]),
    st.floats(allow_nan=True, allow_infinity=True),
)
mav_item = st.tuples(
    st.sampled_from([16, 17, 18, 19, 20, 21, 22, 82, 178, 206, 115, 177, 179, 31, 84, 5000]),
    st.sampled_from([0, 1, 2, 3, 5, 6, 10, 11, 99]),
    coord,
    coord,
    st.one_of(st.sampled_from([0.0, 30.0, 50.0]), st.floats()),
)


@FUZZ
@given(items=st.lists(mav_item, max_size=8))
def test_fuzz_mission_rows(tmp_path, items):
    rows = [row(i, c, la, lo, a, f) for i, (c, f, la, lo, a) in enumerate(items, 1)]
    fp = outcome(wpl_file(tmp_path, *rows))
    if fp is not None:
        assert fp.labels[0] == "home" and fp.alt[0] == 0.0 and np.isfinite(fp.alt).all()
        assert all(c not in (177, 179, 31, 84, 5000) for c, *_ in items)


json_value = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)


@FUZZ
@given(value=json_value, suffix=st.sampled_from([".plan", ".geojson"]))
def test_fuzz_random_json(tmp_path, value, suffix):
    outcome(write(tmp_path, "fuzz" + suffix, json.dumps(value)))


@FUZZ
@given(
    items=st.lists(
        st.one_of(
            st.builds(
                lambda c, f, ps: {"type": "SimpleItem", "command": c, "frame": f, "params": ps},
                st.sampled_from([16, 20, 21, 22, 178, 177, "16", None, 16.5]),
                st.sampled_from([0, 2, 3, 10, 1, None]),
                st.lists(st.one_of(st.none(), coord, st.just("x")), min_size=6, max_size=8),
            ),
            json_value,
        ),
        max_size=5,
    ),
    home=st.lists(st.one_of(st.none(), coord), min_size=2, max_size=4),
)
def test_fuzz_plan_items(tmp_path, items, home):
    outcome(plan_file(tmp_path, items, home=home))


@FUZZ
@given(
    value=st.lists(
        st.lists(st.one_of(coord, st.none(), st.text(max_size=3)), max_size=4), max_size=5
    ),
    kind=st.sampled_from(["LineString", "MultiLineString", "Point"]),
)
def test_fuzz_geojson_coordinates(tmp_path, value, kind):
    outcome(write(tmp_path, "fuzz.geojson", json.dumps({"type": kind, "coordinates": value})))


@FUZZ
@given(body=st.text(alphabet=st.sampled_from(list("0123456789.,-+eE naif\t\n<>&;/")), max_size=80))
def test_fuzz_kml_coordinates(tmp_path, body):
    text = f'<kml xmlns="http://www.opengis.net/kml/2.2"><LineString><coordinates>{body}</coordinates></LineString></kml>'
    outcome(write(tmp_path, "fuzz.kml", text))


@FUZZ
@given(text=st.text(max_size=120))
def test_fuzz_kml_text(tmp_path, text):
    outcome(write(tmp_path, "fuzz.kml", "<kml>" + text))


# --- every MAV_CMD: flown, skipped as passive, or refused by name --------------------------

#: What the module docstring promises, written out again here (not imported).
FLOWN = {16, 17, 18, 19, 20, 21, 22, 31, 93}
PASSIVE = {112, 114, 115, 178, 181, 182, 183, 184, 187, 189, 193, 195, 196, 197, 198, 200}
PASSIVE |= {201, 202, 203, 204, 205, 206, 207, 211, 214, 215, 216, 220, 530, 531, 532, 600}
PASSIVE |= {1000, 1001, 2000, 2001, 2003, 2500, 2501, 4501, 10001, 42600}


def _mav_cmds() -> dict[int, str]:
    from pymavlink.dialects.v20 import ardupilotmega

    return {k: e.name.removeprefix("MAV_CMD_") for k, e in ardupilotmega.enums["MAV_CMD"].items()}


def test_every_mav_cmd_is_flown_skipped_or_refused_by_name(tmp_path):
    names = _mav_cmds()
    assert len(names) > 150
    seen = set()
    for cmd, name in sorted(names.items()):
        if name.endswith("ENUM_END"):
            continue
        # A position, a radius in params 2 and 3, as a loiter would have, then a waypoint.
        item = row(2, cmd, 60.531, 26.951, 30.0, p=(1, 20, 20, 0))
        after = row(3, 16, 60.532, 26.952, 30.0)
        path = wpl_file(tmp_path, row(1, 22, alt=20.0), item, after, name=f"c{cmd}.waypoints")
        try:
            fp = read_mission(path)
        except MissionError as e:
            msg = str(e)
            assert "item 2" in msg and f"command {cmd}" in msg, (cmd, msg)
            assert cmd not in PASSIVE and cmd not in FLOWN - {31}, (cmd, msg)
            named = re.search(rf"command {cmd} \(([A-Z0-9_]+)\)", msg)
            if named:  # the name given is pymavlink's
                assert named.group(1) == name, (cmd, msg)
            continue
        seen.add(cmd)
        assert cmd in PASSIVE | FLOWN, (cmd, name)
        if cmd in PASSIVE:  # no position of its own
            assert fp.labels == ("home", "takeoff", "wp 3") and fp.regions == (), cmd
    assert seen == (PASSIVE | FLOWN) & set(names)


# --- .plan geofence and rally points -------------------------------------------------------


def _fenced(tmp_path, polygons=(), circles=(), rally=(), items=None, **extra):
    doc = plan_doc(items or [simple(22, [0, 0, 0, None, 0, 0, 30])])
    doc["geoFence"] = {"circles": list(circles), "polygons": list(polygons), "version": 2}
    doc["geoFence"].update(extra)
    doc["rallyPoints"]["points"] = list(rally)
    return write(tmp_path, "f.plan", json.dumps(doc))


SQUARE = [[60.52, 26.94], [60.52, 26.96], [60.54, 26.96], [60.54, 26.94]]


def test_plan_fences_are_read(tmp_path):
    path = _fenced(
        tmp_path,
        polygons=[
            {"inclusion": True, "polygon": SQUARE, "version": 1},
            {"inclusion": False, "polygon": SQUARE[:3], "version": 1},
        ],
        circles=[
            {"circle": {"center": [60.53, 26.95], "radius": 50}, "inclusion": True, "version": 1},
            {"circle": {"center": [60.53, 26.95], "radius": 5}, "inclusion": False, "version": 1},
        ],
    )
    fp = read_mission(path)
    labels = [(f.label, f.inclusion) for f in fp.fences]
    assert labels == [
        ("inclusion fence 1", True),
        ("exclusion fence 2", False),
        ("inclusion circle 1", True),
        ("exclusion circle 2", False),
    ]
    poly = fp.fences[0]
    assert poly.lon.tolist() == [26.94, 26.96, 26.96, 26.94]
    assert poly.lat.tolist() == [60.52, 60.52, 60.54, 60.54]
    # Circles err on the safe side: an inclusion lies inside its circle (vertices and so
    # every edge), an exclusion covers it (edge midpoints outside).
    inc, exc = fp.fences[2], fp.fences[3]
    d = _geodesic_m(26.95, 60.53, inc.lon, inc.lat)
    assert d.max() <= 50.0 and d.min() >= 49.98
    mid = _geodesic_m(
        26.95, 60.53, (exc.lon + np.roll(exc.lon, 1)) / 2, (exc.lat + np.roll(exc.lat, 1)) / 2
    )
    assert mid.min() >= 5.0 and _geodesic_m(26.95, 60.53, exc.lon, exc.lat).max() <= 5.02


FENCE_BAD = {
    "not_object": ({"polygons": ["x"]}, "not a JSON object"),
    "no_inclusion": ({"polygons": [{"polygon": SQUARE}]}, '"inclusion"'),
    "two_points": ({"polygons": [{"inclusion": True, "polygon": SQUARE[:2]}]}, "at least 3"),
    "bowtie": (
        {
            "polygons": [
                {"inclusion": False, "polygon": [SQUARE[0], SQUARE[2], SQUARE[1], SQUARE[3]]}
            ]
        },
        "not a simple polygon",
    ),
    "band": (
        {"polygons": [{"inclusion": True, "polygon": SQUARE, "altitudeBandEnabled": True}]},
        "altitude bands",
    ),
    "home_circle": (
        {
            "circles": [
                {
                    "inclusion": True,
                    "homeCentered": True,
                    "circle": {"center": [60.53, 26.95], "radius": 9},
                }
            ]
        },
        "home-centred",
    ),
    "radius": (
        {"circles": [{"inclusion": False, "circle": {"center": [60.53, 26.95], "radius": -1}}]},
        "radius -1",
    ),
    "center": (
        {"circles": [{"inclusion": False, "circle": {"center": [95, 26.95], "radius": 9}}]},
        "latitude 95",
    ),
    "version": ({"version": 1}, "geoFence version 1"),
}


@pytest.mark.parametrize("case", sorted(FENCE_BAD))
def test_bad_plan_fences_are_refused(tmp_path, case):
    extra, needle = FENCE_BAD[case]
    refused(_fenced(tmp_path, **extra), needle)


def test_rtl_with_rally_points_is_refused(tmp_path):
    items = [simple(22, [0, 0, 0, None, 0, 0, 30]), simple(20, [0] * 7)]
    refused(_fenced(tmp_path, rally=[[60.531, 26.951, 20]], items=items), "item 2", "rally point")
    assert read_mission(_fenced(tmp_path, rally=[[60.531, 26.951, 20]])).labels[-1] == "takeoff"


# --- altitudes in another datum ------------------------------------------------------------


@pytest.mark.parametrize(
    ("frame", "name"),
    [(0, "GLOBAL, AMSL"), (5, "GLOBAL_INT, AMSL"), (10, "GLOBAL_TERRAIN_ALT"), (11, "_INT")],
)
def test_altitudes_in_another_frame_are_listed_as_guesses(tmp_path, frame, name):
    path = wpl_file(tmp_path, row(1, 22, alt=30.0), row(2, 16, 60.531, 26.951, 40.0, frame=frame))
    fp = read_mission(path)
    (guess,) = fp.altitude_guesses
    assert guess.startswith(f"item 2: frame {frame} (") and name in guess
    # frames 3 and 6, and items whose altitude is unused, are no guess
    path = wpl_file(tmp_path, row(1, 22, alt=30.0), row(2, 21, frame=0), row(3, 20, frame=10))
    assert read_mission(path).altitude_guesses == ()


def test_geojson_and_kml_altitudes_are_guesses_unless_the_file_says_above_home(tmp_path):
    from uavpath.mission.waypoints import ALTITUDE_REFERENCE

    line = {"type": "LineString", "coordinates": [[26.95, 60.53, 40], [26.951, 60.531, 41]]}
    bare = read_mission(write(tmp_path, "a.geojson", json.dumps(line)))
    assert bare.altitude_guesses and "RFC 7946" in bare.altitude_guesses[0]
    feat = {"type": "Feature", "properties": {"altitude_reference": ALTITUDE_REFERENCE}}
    ours = read_mission(write(tmp_path, "b.geojson", json.dumps({**feat, "geometry": line})))
    assert ours.altitude_guesses == ()
    other = {**feat, "properties": {"altitude_reference": "ellipsoid"}, "geometry": line}
    assert read_mission(write(tmp_path, "c.geojson", json.dumps(other))).altitude_guesses
    flat = {"type": "LineString", "coordinates": [[26.95, 60.53], [26.951, 60.531]]}
    assert read_mission(write(tmp_path, "d.geojson", json.dumps(flat))).altitude_guesses == ()
    for mode in ("absolute", "clampToGround", "relativeToGround"):
        fp = read_mission(write(tmp_path, f"{mode}.kml", KML_NS.replace("{mode}", mode)))
        (guess,) = fp.altitude_guesses
        assert guess.startswith(f"KML altitudeMode {mode}")


def test_the_files_uavpath_writes_have_no_guesses_and_their_fence(tmp_path):
    lon = np.array([26.95, 26.9512345, 26.953])
    lat = np.array([60.53, 60.5311111, 60.5325])
    fence = ((26.94, 60.52), (26.96, 60.52), (26.96, 60.54), (26.94, 60.54))
    zone = shapely.box(26.951, 60.535, 26.952, 60.536)
    m = Mission(
        lon=lon, lat=lat, alt_m=42.0, cells=np.zeros((3, 2), np.int64), name="t",
        length_m=1.0, properties={}, fence=fence, no_fly=(zone,),
    )  # fmt: skip
    for f in write_mission_files(tmp_path, "m", m):
        fp = read_mission(f)
        assert fp.altitude_guesses == (), f
        if f.suffix == ".plan":
            assert [(x.label, x.inclusion) for x in fp.fences] == [
                ("inclusion fence 1", True),
                ("exclusion fence 2", False),
            ]
            assert fp.fences[0].lon.tolist() == [p[0] for p in fence]
            assert shapely.Polygon(np.column_stack([fp.fences[1].lon, fp.fences[1].lat])).equals(
                zone
            )


def test_altitudes_beyond_any_flight_and_an_infinite_radius_are_refused(tmp_path):
    # issue 22 (hostile pass): an altitude of 1e308 was read, checked and printed as a
    # 309-digit figure; a loiter radius of inf was read as a hover while 1e6 was refused
    take = row(1, 22, alt=20.0)
    refused(wpl_file(tmp_path, take, row(2, 16, 60.531, 26.951, 1e308)), "wp 2", "1e+308 m")
    refused(wpl_file(tmp_path, take, row(2, 16, 60.531, 26.951, -2e5)), "beyond any flight")
    refused(wpl_file(tmp_path, take, home=home_row(alt=1e300)), "home", "1e+300 m")
    gj = {"type": "LineString", "coordinates": [[26.95, 60.53, 0], [26.951, 60.531, 1e306]]}
    refused(write(tmp_path, "m.geojson", json.dumps(gj)), "v 1", "beyond any flight")
    for r in (math.inf, -math.inf):
        item = f"2\t0\t3\t19\t5\t0\t{r}\t0\t60.531\t26.951\t30\t1"
        refused(wpl_file(tmp_path, take, item), "item 2", "is not a radius")
    # 100 km is still read (and an unset radius, NaN in a .plan, is none: a hover)
    fp = read_mission(wpl_file(tmp_path, take, row(2, 16, 60.531, 26.951, 1e5)))
    assert fp.alt.max() == 1e5


def test_amsl_items_need_no_home_altitude(tmp_path):
    # issue 22 (hostile pass): a .plan with AMSL items (frame 0) and a null planned home
    # altitude was refused ("AMSL altitude but no home altitude"), though AMSL altitudes
    # need no home: they are read as they are, above a home taken at 0 m AMSL
    items = [simple(22, [0, 0, 0, None, 0, 0, 120.0], frame=0),
             simple(16, [0, 0, 0, None, 60.531, 26.951, 130.0], frame=0, jump=2)]  # fmt: skip
    fp = read_mission(plan_file(tmp_path, items, home=(HOME_LAT, HOME_LON, None)))
    assert fp.home_alt == 0.0 and fp.altitude_frames == ("amsl",)
    assert fp.alt.tolist() == [0.0, 120.0, 130.0]
    assert "no home altitude: AMSL altitudes read as they are" in fp.notes


@pytest.mark.parametrize(
    "mode, altitude, frame, needle",
    [
        (3, 2.0, 0, "AltitudeMode 3 (calculated above terrain)"),
        (1, 40.0, 0, "AltitudeMode 1 (relative) at Altitude 40 m disagrees with its frame 0"),
        (2, 40.0, 3, "AltitudeMode 2 (absolute)"),
        (1, 10.0, 3, "param 7 (40 m)"),
        (7, 40.0, 3, "AltitudeMode 7 is not one of QGroundControl's"),
    ],
)
def test_a_plan_items_qgc_altitude_must_be_the_one_read(tmp_path, mode, altitude, frame, needle):
    # issue 22 (hostile pass, session 14): QGroundControl loads an item's altitude from its
    # AltitudeMode and Altitude when present (and recomputes mode 3's from its own terrain
    # data), but only frame and param 7 were read: an item at Altitude 2 m above QGC's
    # terrain, param 7 700 m AMSL, passed a check at 700 m.
    item = simple(16, [0, 0, 0, None, 60.531, 26.951, 40.0], frame=frame, jump=2)
    item.update(AltitudeMode=mode, Altitude=altitude)
    items = [simple(22, [0, 0, 0, None, 0, 0, 30.0]), item]
    refused(plan_file(tmp_path, items), "item 2", needle)
    # a null mode or altitude (hostile pass 2: QGC reads a null mode as 0, and an Altitude
    # it cannot compare), is not known to be what is read
    for extra, words in (({"AltitudeMode": None, "Altitude": 30.0}, "AltitudeMode is missing"),
                         ({"AltitudeMode": 1, "Altitude": None}, "at Altitude nan m")):  # fmt: skip
        bad = {k: v for k, v in item.items() if k not in ("AltitudeMode", "Altitude")}
        bad.update(frame=3, **extra)
        refused(plan_file(tmp_path, [items[0], bad]), "item 2", words)
    # agreeing keys, or none at all, read as before
    for extra in ({"AltitudeMode": 1, "Altitude": 40.0}, {}):
        ok = {k: v for k, v in item.items() if k not in ("AltitudeMode", "Altitude")}
        ok.update(frame=3, **extra)
        fp = read_mission(plan_file(tmp_path, [items[0], ok]))
        assert fp.alt.tolist() == [0.0, 30.0, 40.0]


def test_amsl_geojson_stating_an_ellipsoidal_datum_is_read_as_ellipsoidal(tmp_path):
    # issue 22 (hostile pass, session 14): uavpath's GeoJSON states its AMSL datum in
    # `altitude_datum`; a file stating the WGS 84 ellipsoid there (GPS heights, ~49 m above
    # EGM96 at Monaco) was read as AMSL all the same
    from uavpath.mission.read import ALTITUDE_AMSL

    def doc(datum):
        props = {"altitude_reference": ALTITUDE_AMSL, "altitude_datum": datum}
        line = {"type": "LineString", "coordinates": [[7.42, 43.73, 60.0], [7.43, 43.73, 60.0]]}
        return {"type": "Feature", "properties": props, "geometry": line}

    # (hostile pass 2: "HAE (WGS 84)" and "EPSG:4979" name no ellipsoid and were AMSL)
    for datum in ("WGS 84 ellipsoid (GPS heights, not EGM96)", "EPSG:4979 ELLIPSOIDAL",
                  "HAE (WGS 84)", "EPSG:4979", "WGS 84", "GPS height", "WGS 84 height",
                  "EPSG:4979 height", "WGS 84 (not EGM96)", "height above ground",
                  # (review: ESRI's vertical CRSs of these names are ellipsoidal heights)
                  "WGS_1984", "ITRF2014", "ETRS_1989",
                  # (review 5: denials, and depths, positive down)
                  "WGS 84 (not mean sea level)", "geoid separation not applied",
                  "MSL depth"):  # fmt: skip
        fp = read_mission(write(tmp_path, "e.geojson", json.dumps(doc(datum))))
        assert fp.altitude_frames == ("ellipsoid",), datum
    for datum in ("EGM96 geoid (SRTM)", "EGM2008 height", "not stated by the file (taken as "
                  "mean sea level)", "NAVD88 height; EGM96 geoid (SRTM)", "ODN height",
                  "mean sea level", "EGM96", "EGM2008", "MSL", "NAVD88",
                  "EGM96 height (mean sea level)", "unknown (mean sea level)",
                  "St Michael harbour datum (mean sea level)",
                  "Genova 1942; tide gauge (mean sea level)"):  # fmt: skip
        fp = read_mission(write(tmp_path, "g.geojson", json.dumps(doc(datum))))
        assert fp.altitude_frames == ("amsl",), datum
    kml = (
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><ExtendedData>'
        '<Data name="altitude_datum"><value>"WGS 84 ellipsoid"</value></Data></ExtendedData>'
        "<LineString><altitudeMode>absolute</altitudeMode><coordinates>7.42,43.73,60 "
        "7.43,43.73,60</coordinates></LineString></Placemark></kml>"
    )
    assert read_mission(write(tmp_path, "e.kml", kml)).altitude_frames == ("ellipsoid",)


def test_positions_of_two_frames_that_read_alike_are_both_kept(tmp_path):
    # review (session 14): a relative 50 m and an AMSL 100 m at one point, home row 50 m,
    # read alike (50 above home); the second was dropped as "where the vehicle already is",
    # and a check over a DEM, which takes each frame's own base, never saw it
    home = home_row(alt=50.0)
    rows = [row(1, 22, alt=30.0), row(2, 16, 60.531, 26.951, 100.0, frame=0),
            row(3, 16, 60.531, 26.951, 50.0, frame=3)]  # fmt: skip
    fp = read_mission(wpl_file(tmp_path, *rows, home=home))
    assert fp.labels == ("home", "takeoff", "wp 2", "wp 3")
    assert fp.amsl_at == (False, False, True, False)
    assert fp.alt.tolist() == [0.0, 30.0, 50.0, 50.0]


def test_a_huge_stated_home_is_refused_in_one_line(tmp_path):
    # review (session 14): a home_amsl_m of 10**400 (a JSON integer) raised OverflowError
    from uavpath.mission.read import ALTITUDE_REFERENCE

    props = {"altitude_reference": ALTITUDE_REFERENCE, "home_amsl_m": 10**400}
    line = {"type": "LineString", "coordinates": [[26.95, 60.53, 0], [26.951, 60.531, 30]]}
    text = json.dumps({"type": "Feature", "properties": props, "geometry": line})
    refused(write(tmp_path, "h.geojson", text), "home_amsl_m is out of range")
    props["home_amsl_m"] = 2e5
    text = json.dumps({"type": "Feature", "properties": props, "geometry": line})
    refused(write(tmp_path, "h.geojson", text), "home_amsl_m", "beyond any flight")
