"""Mission files -> everything the vehicle flies, as straight legs and checked areas.

A safety checker measures each straight leg of a flight against buildings, so it needs the
positions in the order they are flown, including the ones a ground-station file only implies:
the climb from home, the approach and descent of a landing, the way back of a return to
launch. Where a command flies something other than a straight leg (a loiter circle), the
reader gives the area the vehicle may be anywhere in, to be checked as a whole; a command
whose flight it cannot bound is refused. :func:`read_mission` returns a :class:`FlightPath`.

Formats
-------
Chosen by the file suffix (case-insensitive):

``.waypoints``, ``.txt``
    ``QGC WPL 110`` (Mission Planner, QGroundControl export). First line ``QGC WPL 110``,
    then one row per mission item, fields separated by tabs or any whitespace::

        index current frame command p1 p2 p3 p4 lat lon alt autocontinue

    The indices must be 0, 1, 2, ... in file order (the vehicle flies by index, so rows out
    of order would give a wrong path). Row 0 is home: its lat/lon is where the flight starts,
    its alt is the home altitude above mean sea level (AMSL).
``.plan``
    QGroundControl plan (JSON, ``"fileType": "Plan"``). ``mission.plannedHomePosition`` is
    ``[lat, lon, alt AMSL]``; each ``SimpleItem`` of ``mission.items`` has ``command``,
    ``frame`` and ``params`` (``params[4:7]`` = lat, lon, alt; QGroundControl writes NaN as
    ``null``). Item *i* of the list is mission item *i* + 1 (home is item 0), as in the
    ``.waypoints`` export. Read with the same rules as ``QGC WPL``, plus its geofence and
    rally points (below).
``.geojson``, ``.json``
    A FeatureCollection, Feature or bare geometry holding exactly one LineString of
    ``[lon, lat]`` or ``[lon, lat, alt]`` positions. Other geometries (markers) are ignored;
    a second LineString or a MultiLineString is refused (which line is flown, and how the
    vehicle gets from one to the next, is not in the file).
``.kml``
    KML 2.2 (namespace ``http://www.opengis.net/kml/2.2``, or no namespace): exactly one
    ``LineString`` (whitespace-separated ``lon,lat[,alt]`` tuples), anywhere in the document.
    A second LineString (another Placemark, or a MultiGeometry) is refused, as in GeoJSON,
    and so is a ``gx:Track`` / ``gx:MultiTrack``: an operator who draws two lines expects both
    flown, but neither their order nor the transit between them is in the file, so checking
    each line alone would pass a flight whose legs were never measured.

Mission semantics (``.waypoints`` and ``.plan``)
------------------------------------------------
The model is an ArduPilot multicopter (ArduCopter 4.x). The flight starts at home at
altitude 0, then each mission item, by MAV_CMD number, adds positions (labels in brackets)
and areas. "Here" is the current position: lat = lon = 0, or both NaN, on an item that
takes a location (ArduPilot tests ``lat != 0 || lng != 0``; MAVLink and QGroundControl use
NaN).

16 NAV_WAYPOINT
    Fly straight to (lon, lat, alt), or to "here" at alt [``wp N``].
17 NAV_LOITER_UNLIM, 18 NAV_LOITER_TURNS, 19 NAV_LOITER_TIME (radius r: abs(param 3), metres)
    Fly straight to the centre (or "here") at alt [``loiter N``]. With a radius, the
    vehicle flies out to the circle at a bearing the file does not give, around it, and
    leaves it from a point the file does not give (ArduCopter: where it joined the circle
    after whole turns; a plane: where its course meets the next waypoint). So the area
    checked [``loiter N circle``] is the convex hull of the disc and the next position: it
    holds every radial, the circle and every straight way out. The disc is a polygon
    circumscribed about the geodesic circle (edges tangent to it; its vertices reach
    ``r (1 / cos(pi / n) - 1)`` <= 1 cm beyond the circle), grown by 1 cm and by
    ``3e-8 r^2`` m for the change of the projection's scale across it (UTM: at most
    1.25e-8 per metre off the central meridian), so that the area covers the circle in the
    metric CRS it is measured in. At the altitudes of the item, the previous and the next
    position. The item after must fly to a position of its own (a waypoint or land with a
    location, another loiter with a centre, an RTL): a takeoff, a land or a waypoint "here"
    would start from the unknown point on the circle, and is refused. 17 and 19 with radius
    0 (or null) are a hover at the centre (a copter ignores their radius; a plane would
    circle at its WP_LOITER_RAD). 18 with a radius below 1 m is refused: ArduCopter stores
    whole metres, and 0 means its CIRCLE_RADIUS parameter, which is not in the file.
    Radii above 10 km are refused.
31 NAV_LOITER_TO_ALT (radius r: abs(param 2), metres)
    As a loiter: to the centre [``loiter N``], the climbing or descending circle between the
    previous and the item's altitude, and the way out, as one area [``loiter N circle``].
    ArduCopter has no LOITER_TO_ALT and skips it, flying from the previous position straight
    to the next: that leg is checked too, as an area [``item N skipped``] (the segment).
    Radius 0 is refused (a plane's WP_LOITER_RAD).
22 NAV_TAKEOFF
    Climb vertically at the current position to alt [``takeoff``]; copters ignore the
    takeoff lat/lon.
21 NAV_LAND
    If a location is given, fly there at the current altitude [``to land``]; then descend
    to 0 [``land``]. Its alt is unused.
20 NAV_RETURN_TO_LAUNCH
    Fly home at the current altitude [``rtl``], then descend to 0 [``land``]. ArduCopter
    first climbs to its RTL_ALT parameter when below it: that flight is higher, so the
    current altitude is the cautious one against buildings (their heights are below it);
    it is not the cautious one against an altitude ceiling, which is not checked. A
    ``.plan`` with rally points and an RTL is refused: the vehicle returns to the nearest
    rally point, or home (RALLY_INCL_HOME), a choice the file does not make.
93 NAV_DELAY
    Holds the current position: no position of its own.
82 NAV_SPLINE_WAYPOINT
    Refused: the curve between spline waypoints depends on the firmware's tangents and
    speeds and can bulge far outside the straight legs; no bound on it follows from the file.
Any other NAV command
    (below 112, and the NAV, fence and rally commands numbered above it): refused, naming
    the command.
DO_* and CONDITION_* (112 and above, not a NAV command)
    Skipped only when known to leave the path unchanged (no position, no change of route,
    mode, altitude or parameters): 112 CONDITION_DELAY, 114 CONDITION_DISTANCE,
    115 CONDITION_YAW, 178 DO_CHANGE_SPEED, 181-184 relays and servos, 187 DO_SET_ACTUATOR,
    189 DO_LAND_START (a marker), 193 DO_PAUSE_CONTINUE, 195-198 and 201 regions of
    interest, 200 and 202-206 camera and mount, 207 DO_FENCE_ENABLE, 211 DO_GRIPPER,
    214 DO_SET_CAM_TRIGG_INTERVAL, 215 DO_SET_RESUME_REPEAT_DIST, 216 DO_SPRAYER,
    220 DO_MOUNT_CONTROL_QUAT, 530-532 camera settings, 600 JUMP_TAG (a marker), 1000 and
    1001 gimbal manager, 2000, 2001, 2003, 2500, 2501 capture, 4501 CONDITION_GATE,
    10001 DO_ADSB_OUT_IDENT, 42600 DO_WINCH. Every other one is refused, naming it: loops
    and jumps (177 DO_JUMP, 601 DO_JUMP_TAG, 224 DO_SET_MISSION_CURRENT), 179 DO_SET_HOME,
    192 DO_REPOSITION, altitude changes mid-leg (113, 186), mode, parameter and function
    changes (176, 180, 218), flight termination and parachute (185, 208), landing sequences
    (188, 190, 191), 212 DO_AUTOTUNE_ENABLE, scripts (217), 3000 DO_VTOL_TRANSITION,
    400 COMPONENT_ARM_DISARM, and any number not listed here.

Not modelled, so a checker should keep a margin: acceptance radii and ArduCopter's S-curves
round the corners of straight legs. Items after a landing are read as flown (noted), though
ArduCopter usually disarms there.

Geofence (``.plan``)
--------------------
``geoFence`` (version 2) holds ``polygons`` (``{"inclusion": bool, "polygon": [[lat, lon],
...]}``, edges straight in lon/lat as ArduPilot's fence test reads them) and ``circles``
(``{"inclusion": bool, "circle": {"center": [lat, lon], "radius": m}}``): uavpath's writer
puts the grid's outline there as an inclusion polygon and each no-fly zone as an exclusion
polygon. They become :class:`Fence` objects (labels ``inclusion fence 1``, ``exclusion
circle 2``: the kind and the number in its list from 1). An exclusion circle is the polygon
circumscribed about it (grown as a loiter's), an inclusion circle the polygon inscribed in
it less 1 cm and the scale term, so that both err on the safe side. A fence that is not a
simple polygon, a home-centred circle or one with an altitude band is refused.

Altitudes
---------
``FlightPath.alt`` is metres above the home point, flat ground assumed. By MAV_FRAME:
3 GLOBAL_RELATIVE_ALT and 6 (its INT variant) as is; 0 GLOBAL (AMSL) and 5 (its INT variant)
minus the home altitude; 10/11 terrain frames as is, with a note. Other frames are refused
for an item whose position or altitude is used; a skipped item, an RTL or a land without a
location does not depend on its frame. A used altitude must be finite. An altitude of
exactly 0 on a waypoint is read as 0, with a note: ArduCopter would hold the current
altitude instead, so reading 0 is the lower, more cautious path. GeoJSON and KML altitudes
are read as above home whatever datum the file states (noted); a vertex without one has NaN.

Every altitude read in another datum than "metres above home" is listed in
``FlightPath.altitude_guesses``: frames 0, 5 (AMSL), 10, 11 (above the terrain); KML
altitudes unless the file is uavpath's own (``altitudeMode`` relativeToGround with the
``altitude_reference`` ExtendedData of :data:`ALTITUDE_REFERENCE`:
plain relativeToGround means above the ground under each vertex, i.e. terrain following);
GeoJSON altitudes unless the LineString's Feature has that ``altitude_reference`` property
(RFC 7946 defines them as heights above the WGS 84 ellipsoid). A check that compares
altitudes with building heights (an overfly clearance) refuses such a flight until terrain
data is used; without one, the altitudes only serve the test for legs below the takeoff
point, and are read as said above.

Errors
------
Every problem with the file raises :class:`~uavpath.errors.MissionError` with one line
``"<path>: <cause>"``: missing file, a directory, not UTF-8 (a BOM is accepted), empty, bad
header, malformed rows / JSON / XML, unsupported items, frames or fences, no position, a
latitude outside [-90, 90] or longitude outside [-180, 180] or a non-finite coordinate, and a
home at exactly (0, 0) in ``.waypoints`` / ``.plan`` (ArduPilot's "not set").
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyproj
import shapely

from ..errors import MissionError
from .mavlink import CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT

#: How every mission file uavpath writes states its altitudes (the writers put it in the
#: GeoJSON properties and the KML description; the readers recognise their own files by it).
ALTITUDE_REFERENCE = "metres above the takeoff point (flat ground assumed)"
#: How uavpath's mission files flown over a terrain state their altitudes (GeoJSON property,
#: KML ExtendedData ``altitude_reference``); the terrain's datum follows in ``altitude_datum``.
ALTITUDE_AMSL = "metres above mean sea level"
#: How uavpath's mission files planned without a terrain over a map with spot heights say
#: where their ``home_amsl_m`` property (GeoJSON, KML ExtendedData) comes from: the home
#: elevation the plan's check assumed (no map tells it: the lowest it may be), which the
#: readers take as the file's home altitude.
HOME_FROM_SPOTS = "assumed: sea level, or the map's lowest spot height below it (no terrain)"

#: What a position's altitude is measured from (:attr:`FlightPath.altitude_frames`): ``home``
#: the home point, ``amsl`` mean sea level (with :attr:`FlightPath.home_alt` for reading it
#: against home), ``terrain`` the ground under the vehicle (followed between waypoints),
#: ``ellipsoid`` the WGS 84 ellipsoid (RFC 7946 GeoJSON).
ALTITUDE_FRAMES = ("home", "amsl", "terrain", "ellipsoid")

__all__ = [
    "Fence",
    "FlightPath",
    "Region",
    "read_mission",
    "MAX_LOITER_RADIUS_M",
    "ALTITUDE_AMSL",
    "ALTITUDE_FRAMES",
    "HOME_FROM_SPOTS",
]


def _ro(values) -> np.ndarray:
    a = np.array(values, dtype=np.float64).reshape(-1)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Region:
    """An area the vehicle may be anywhere in, at some altitude between two bounds.

    A loiter circle and every straight way out of it, or the leg a multicopter flies when
    it skips an item: checked as a whole, not as legs.

    Attributes
    ----------
    label : str
        What it is: ``"loiter 3 circle"`` (mission item 3), ``"item 4 skipped"``.
    end : str
        Label of the position the area leads to (``"wp 4"``), or ``""`` when none follows.
    lon, lat : float64 (K,), read-only
        Degrees, WGS 84: the area is the convex hull of these points, taken in the metric CRS
        it is measured in (K = 1 a point, 2 a segment).
    alt_m : (float, float)
        Lowest and highest altitude flown in it, metres above home.
    at : tuple of int
        The flight's positions whose altitudes bound it (:attr:`alt_m` is their lowest and
        highest), so that a check taking a position elsewhere than the file's altitude (one
        on the ground, over a terrain) bounds the area with it too; empty when not known.
    """

    label: str
    end: str
    lon: np.ndarray
    lat: np.ndarray
    alt_m: tuple[float, float]
    at: tuple[int, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "lon", _ro(self.lon))
        object.__setattr__(self, "lat", _ro(self.lat))
        object.__setattr__(self, "alt_m", (float(self.alt_m[0]), float(self.alt_m[1])))
        if len(self.lon) != len(self.lat) or len(self.lon) == 0:
            raise ValueError("Region: lon and lat must have the same, nonzero length")


@dataclass(frozen=True)
class Fence:
    """One geofence of a ``.plan``: a polygon the vehicle must stay in, or out of.

    Attributes
    ----------
    label : str
        ``"inclusion fence 1"``, ``"exclusion circle 2"``: the kind and its number (from 1)
        in the file's list of polygons or of circles.
    inclusion : bool
        True: every leg must stay inside; False: no leg may enter (an obstacle).
    lon, lat : float64 (K,), read-only
        Degrees, WGS 84: the ring (not closed), edges straight in lon/lat. A circle is given
        as the polygon that errs on the safe side (inscribed for inclusion, circumscribed for
        exclusion).
    """

    label: str
    inclusion: bool
    lon: np.ndarray
    lat: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "lon", _ro(self.lon))
        object.__setattr__(self, "lat", _ro(self.lat))
        if len(self.lon) != len(self.lat) or len(self.lon) < 3:
            raise ValueError("Fence: lon and lat must have the same length, at least 3")


@dataclass(frozen=True)
class FlightPath:
    """What a vehicle flies: positions in order (consecutive pairs are straight legs), the
    areas it may be anywhere in, and the file's own geofence.

    Attributes
    ----------
    lon, lat : float64 (N,), read-only
        Degrees, WGS 84.
    alt : float64 (N,), read-only
        Metres above the takeoff/home point (flat ground assumed); NaN when the file gives
        no altitude (GeoJSON/KML without a third coordinate).
    home : (float, float)
        (lon, lat) of the home / takeoff point, degrees.
    source : str
        The file path as given to :func:`read_mission`.
    format : str
        ``"waypoints"``, ``"plan"``, ``"geojson"`` or ``"kml"``.
    labels : tuple of str, length N
        One short label per position: ``"home"``, ``"takeoff"``, ``"wp 3"`` (mission item
        3), ``"loiter 4"`` (a loiter's centre), ``"to land"`` (approach above a landing
        point), ``"land"``, ``"rtl"`` (above home before descending); ``"v 0"``... for
        GeoJSON/KML vertices.
    notes : tuple of str
        One-line remarks on how the file was read (assumptions a checker should know).
    regions : tuple of Region
        Areas flown as a whole (loiter circles and their ways out), checked besides the legs.
    fences : tuple of Fence
        The ``.plan``'s geofence (empty for the other formats).
    altitude_guesses : tuple of str
        Where altitudes were read in another datum than metres above home (``"item 3:
        frame 0 (GLOBAL, AMSL)"``, ``"KML altitudeMode absolute"``): such altitudes cannot
        be compared with building heights.
    altitude_frames : tuple of str
        What the file's altitudes are measured from, each of :data:`ALTITUDE_FRAMES` used
        (sorted; empty when no altitude is given). ``alt`` is above home in every case
        (AMSL altitudes less :attr:`home_alt`; terrain and ellipsoid ones as given): a check
        over a terrain takes an ``amsl`` altitude as ``alt + home_alt``, a ``home`` one as
        ``alt`` plus the ground at home.
    home_alt : float
        The home altitude the file states, metres AMSL (a ``.waypoints`` home row, a
        ``.plan``'s ``plannedHomePosition``, the ``home_amsl_m`` property of uavpath's
        relative GeoJSON and KML; else 0 for GeoJSON and KML, whose AMSL altitudes are read
        as they are); NaN when it states none.
    amsl_at : tuple of bool
        Per position, whether its altitude is AMSL (``alt + home_alt``) rather than above
        home: a file may mix the two frames (positions that keep the altitude they reach,
        a landing's approach or an RTL's leg, take its frame too). Empty: one frame for
        all, as :attr:`altitude_frames` says.

    Consecutive positions may coincide (a zero-length leg), e.g. a land right after an RTL.
    """

    lon: np.ndarray
    lat: np.ndarray
    alt: np.ndarray
    home: tuple[float, float]
    source: str
    format: str
    labels: tuple[str, ...]
    notes: tuple[str, ...] = field(default=())
    regions: tuple[Region, ...] = field(default=())
    fences: tuple[Fence, ...] = field(default=())
    altitude_guesses: tuple[str, ...] = field(default=())
    altitude_frames: tuple[str, ...] = field(default=())
    home_alt: float = math.nan
    amsl_at: tuple[bool, ...] = field(default=())

    def __post_init__(self):
        # Frozen means immutable: give the dataclass its own read-only float64 copies.
        for name in ("lon", "lat", "alt"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        for name in ("labels", "notes", "regions", "fences", "altitude_guesses", "amsl_at"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(self, "altitude_frames", tuple(sorted(set(self.altitude_frames))))
        object.__setattr__(self, "home_alt", float(self.home_alt))
        n = len(self.labels)
        if not (len(self.lon) == len(self.lat) == len(self.alt) == n):
            raise ValueError("FlightPath: lon, lat, alt and labels must have the same length")
        if self.amsl_at and len(self.amsl_at) != n:
            raise ValueError("FlightPath: amsl_at must have one flag per position, or none")

    def extent_lonlat(self) -> tuple[np.ndarray, np.ndarray]:
        """Every point the flight reaches or bounds: its positions and the vertices of its
        regions, (lon, lat) degrees; the map must know the buildings around all of them."""
        lon = [self.lon, *(r.lon for r in self.regions)]
        lat = [self.lat, *(r.lat for r in self.regions)]
        return np.concatenate(lon), np.concatenate(lat)


# --- MAVLink numbers ---------------------------------------------------------------------

_WAYPOINT = CMD_NAV_WAYPOINT
_LOITER_UNLIM, _LOITER_TURNS, _LOITER_TIME = 17, 18, 19
_LOITERS = (_LOITER_UNLIM, _LOITER_TURNS, _LOITER_TIME)
_RTL = CMD_NAV_RETURN_TO_LAUNCH
_LAND = CMD_NAV_LAND
_TAKEOFF = CMD_NAV_TAKEOFF
_LOITER_TO_ALT = 31
_NAV_DELAY = 93
_FLOWN = (_WAYPOINT, *_LOITERS, _RTL, _LAND, _TAKEOFF, _LOITER_TO_ALT, _NAV_DELAY)

#: MAV_CMD ids below this are NAV commands (they move the vehicle); CONDITION_* and DO_*
#: commands start here.
_FIRST_NON_NAV = 112

#: Commands above 112 that are NAV commands all the same (they move the vehicle or are not
#: mission items at all): NAV_SET_YAW_SPEED, fence and rally items, NAV_SCRIPT_TIME,
#: NAV_ATTITUDE_TIME.
_NAV_ABOVE = {213, 5000, 5001, 5002, 5003, 5004, 5100, 42702, 42703}

#: DO/CONDITION commands that leave the flown path as it is: no position, no change of
#: route, mode, altitude or parameters. Every other one is refused.
_PASSIVE = {
    112: "CONDITION_DELAY",
    114: "CONDITION_DISTANCE",
    115: "CONDITION_YAW",
    178: "DO_CHANGE_SPEED",
    181: "DO_SET_RELAY",
    182: "DO_REPEAT_RELAY",
    183: "DO_SET_SERVO",
    184: "DO_REPEAT_SERVO",
    187: "DO_SET_ACTUATOR",
    189: "DO_LAND_START",
    193: "DO_PAUSE_CONTINUE",
    195: "DO_SET_ROI_LOCATION",
    196: "DO_SET_ROI_WPNEXT_OFFSET",
    197: "DO_SET_ROI_NONE",
    198: "DO_SET_ROI_SYSID",
    200: "DO_CONTROL_VIDEO",
    201: "DO_SET_ROI",
    202: "DO_DIGICAM_CONFIGURE",
    203: "DO_DIGICAM_CONTROL",
    204: "DO_MOUNT_CONFIGURE",
    205: "DO_MOUNT_CONTROL",
    206: "DO_SET_CAM_TRIGG_DIST",
    207: "DO_FENCE_ENABLE",
    211: "DO_GRIPPER",
    214: "DO_SET_CAM_TRIGG_INTERVAL",
    215: "DO_SET_RESUME_REPEAT_DIST",
    216: "DO_SPRAYER",
    220: "DO_MOUNT_CONTROL_QUAT",
    530: "SET_CAMERA_MODE",
    531: "SET_CAMERA_ZOOM",
    532: "SET_CAMERA_FOCUS",
    600: "JUMP_TAG",
    1000: "DO_GIMBAL_MANAGER_PITCHYAW",
    1001: "DO_GIMBAL_MANAGER_CONFIGURE",
    2000: "IMAGE_START_CAPTURE",
    2001: "IMAGE_STOP_CAPTURE",
    2003: "DO_TRIGGER_CONTROL",
    2500: "VIDEO_START_CAPTURE",
    2501: "VIDEO_STOP_CAPTURE",
    4501: "CONDITION_GATE",
    10001: "DO_ADSB_OUT_IDENT",
    42600: "DO_WINCH",
}

#: Why the known route-changing commands are refused: (name, reason).
_REFUSED = {
    82: ("NAV_SPLINE_WAYPOINT", "its curve is set by the firmware and has no bound here"),
    177: ("DO_JUMP", "loops cannot be checked as a polyline"),
    601: ("DO_JUMP_TAG", "loops cannot be checked as a polyline"),
    224: ("DO_SET_MISSION_CURRENT", "jumps cannot be checked as a polyline"),
    179: ("DO_SET_HOME", "it moves the return point and the altitude datum"),
    192: ("DO_REPOSITION", "it moves the vehicle off the mission"),
    113: ("CONDITION_CHANGE_ALT", "it changes altitude mid-leg"),
    186: ("DO_CHANGE_ALTITUDE", "it changes altitude mid-leg"),
    176: ("DO_SET_MODE", "another mode flies another path"),
    180: ("DO_SET_PARAMETER", "a parameter can change how the vehicle flies"),
    218: ("DO_AUX_FUNCTION", "an auxiliary function can change the mode or the route"),
    185: ("DO_FLIGHTTERMINATION", "the vehicle falls where it is"),
    208: ("DO_PARACHUTE", "the vehicle falls where it is"),
    188: ("DO_RETURN_PATH_START", "it starts a landing sequence"),
    190: ("DO_RALLY_LAND", "it lands at a rally point"),
    191: ("DO_GO_AROUND", "it aborts a landing"),
    212: ("DO_AUTOTUNE_ENABLE", "autotune moves the vehicle about"),
    217: ("DO_SEND_SCRIPT_MESSAGE", "a script decides what the vehicle does"),
    3000: ("DO_VTOL_TRANSITION", "it changes how the vehicle flies"),
    400: ("COMPONENT_ARM_DISARM", "disarming in flight drops the vehicle"),
}

#: Names for the error message of the other NAV commands, which the reader does not fly.
_NAV_NAMES = {
    23: "NAV_LAND_LOCAL",
    24: "NAV_TAKEOFF_LOCAL",
    25: "NAV_FOLLOW",
    30: "NAV_CONTINUE_AND_CHANGE_ALT",
    32: "DO_FOLLOW",
    33: "DO_FOLLOW_REPOSITION",
    34: "DO_ORBIT",
    35: "DO_FIGURE_EIGHT",
    36: "NAV_ARC_WAYPOINT",
    80: "NAV_ROI",
    81: "NAV_PATHPLANNING",
    83: "NAV_ALTITUDE_WAIT",
    84: "NAV_VTOL_TAKEOFF",
    85: "NAV_VTOL_LAND",
    92: "NAV_GUIDED_ENABLE",
    94: "NAV_PAYLOAD_PLACE",
    213: "NAV_SET_YAW_SPEED",
    5000: "NAV_FENCE_RETURN_POINT",
    5001: "NAV_FENCE_POLYGON_VERTEX_INCLUSION",
    5002: "NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    5003: "NAV_FENCE_CIRCLE_INCLUSION",
    5004: "NAV_FENCE_CIRCLE_EXCLUSION",
    5100: "NAV_RALLY_POINT",
    42702: "NAV_SCRIPT_TIME",
    42703: "NAV_ATTITUDE_TIME",
}

_FRAMES_RELATIVE = (3, 6)  # GLOBAL_RELATIVE_ALT(_INT): above home already
_FRAMES_AMSL = (0, 5)  # GLOBAL(_INT): above mean sea level
_FRAMES_TERRAIN = (10, 11)  # GLOBAL_TERRAIN_ALT(_INT): above the ground below the vehicle
_FRAME_NAMES = {
    0: "GLOBAL, AMSL",
    5: "GLOBAL_INT, AMSL",
    10: "GLOBAL_TERRAIN_ALT, above the terrain",
    11: "GLOBAL_TERRAIN_ALT_INT, above the terrain",
}

_KML_NS = "http://www.opengis.net/kml/2.2"
_GX_NS = "http://www.google.com/kml/ext/2.2"

# --- circles -------------------------------------------------------------------------------

#: Largest loiter or fence circle radius accepted, metres.
MAX_LOITER_RADIUS_M = 10_000.0
#: Largest altitude (above home, or a home altitude AMSL) read, metres: 100 km, beyond any
#: flight; 1e308 was checked and printed as a 309-digit figure.
MAX_FILE_ALTITUDE_M = 100_000.0
#: How far a circle's polygon may stray from the circle before the guard terms, metres.
_SAGITTA_M = 0.01
_MAX_SIDES = 4096
_GEOD = pyproj.Geod(ellps="WGS84")


def _circle(lon: float, lat: float, radius_m: float, *, cover: bool):
    """A polygon for the geodesic circle of ``radius_m`` about (lon, lat): (lon, lat) rings.

    ``cover``: circumscribed (it holds the circle) and grown by 1 cm plus ``3e-8 r^2`` m, the
    most the scale of a UTM projection changes the radius across the circle (its scale
    varies by at most 1.25e-8 per metre within 500 km of the central meridian); else
    inscribed and shrunk by the same guard, so it lies inside the circle.
    """
    r = float(radius_m)
    # n sides: the polygon's edges come within r (1 - cos(pi/n)) <= 1 cm of the circle.
    n = 16 if r <= _SAGITTA_M else math.ceil(math.pi / math.acos(1.0 - _SAGITTA_M / r))
    n = min(max(n, 16), _MAX_SIDES)
    guard = _SAGITTA_M + 3e-8 * r * r
    d = r / math.cos(math.pi / n) + guard if cover else max(r - guard, 0.0)
    az = np.arange(n) * (360.0 / n)
    lo, la, _ = _GEOD.fwd(np.full(n, lon), np.full(n, lat), az, np.full(n, d))
    return np.asarray(lo, float), np.asarray(la, float)


# Numbers in the text formats: plain decimals (and nan/inf, refused later where used).
# Python's float() also takes "1_000" and non-ASCII digits; no ground station writes those,
# so refuse them rather than guess.
# One way only to match a number: "\d+\.?\d*" could split a run of digits anywhere, and a
# row pattern of seven such fields then backtracked through every split (36 s for one bad
# row of 12-digit fields).
_FLOAT_RE = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf)"
_INT_RE = r"[+-]?\d{1,12}"
_FLOAT = re.compile(_FLOAT_RE, re.IGNORECASE | re.ASCII)
_INT = re.compile(_INT_RE, re.ASCII)
# A whole well-formed row: 4 integers, 7 numbers, 1 integer. One match per row instead of
# twelve; a row it refuses (a bad field, or fields split by non-ASCII white space) is parsed
# field by field, which names the bad field.
_WPL_ROW = re.compile(
    r"\s*"
    + r"\s+".join([f"(?:{_INT_RE})"] * 4 + [f"(?:{_FLOAT_RE})"] * 7 + [f"(?:{_INT_RE})"])
    + r"\s*",
    re.IGNORECASE | re.ASCII,
)


class _Bad(Exception):
    """A problem with the file's content; :func:`read_mission` adds the path."""


@dataclass(frozen=True)
class _Item:
    """One mission item with the fields the reader uses (NaN where the file has null)."""

    seq: int  # mission index, home = 0
    frame: int
    command: int
    p2: float  # param 2: LOITER_TO_ALT's radius, metres
    p3: float  # param 3: the other loiters' radius, metres
    lat: float
    lon: float
    alt: float


@dataclass
class _Loiter:
    """A loiter circle waiting for the position after it (which bounds its way out)."""

    label: str
    centre: int  # index of its centre in the track
    before: int  # index of the position before it
    radius_m: float
    skipped: bool  # a multicopter skips the item: the leg before -> after is flown instead


class _Track:
    """The positions read so far, with their labels, the notes and the guesses."""

    def __init__(self):
        self.lon: list[float] = []
        self.lat: list[float] = []
        self.alt: list[float] = []
        self.labels: list[str] = []
        self.notes: list[str] = []
        self.guesses: list[str] = []
        self.regions: list[Region] = []
        self.fences: list[Fence] = []
        self.frames: set[str] = set()
        self.amsl: list[bool] = []  # per position: its altitude is AMSL (less home_alt)
        self.home_alt = math.nan

    def add(self, lon: float, lat: float, alt: float, label: str, amsl: bool = False) -> None:
        _check_lonlat(lon, lat, label)
        _check_altitude(alt, label)
        # (with the frame: a relative and an AMSL altitude may read the same, not be it)
        here = (lon, lat, alt, amsl)
        if self.lon and (self.lon[-1], self.lat[-1], self.alt[-1], self.amsl[-1]) == here:
            # Flying to where the vehicle already is adds no leg (a landing item at the last
            # waypoint's position): keep one position, so every format reads as one flight.
            return
        self.lon.append(lon)
        self.lat.append(lat)
        self.alt.append(alt)
        self.labels.append(label)
        self.amsl.append(amsl)

    def note(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)

    def guess(self, text: str) -> None:
        if text not in self.guesses:
            self.guesses.append(text)


def _check_lonlat(lon: float, lat: float, where: str) -> None:
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise _Bad(f"{where}: position is not finite (lon {lon!r}, lat {lat!r})")
    if not -90.0 <= lat <= 90.0:
        raise _Bad(f"{where}: latitude {lat:g} is outside [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        raise _Bad(f"{where}: longitude {lon:g} is outside [-180, 180]")


def _check_altitude(alt: float, where: str) -> None:
    if abs(alt) > MAX_FILE_ALTITUDE_M:  # NaN (no altitude given) passes
        raise _Bad(
            f"{where}: altitude {alt:.6g} m is beyond any flight (more than "
            f"{MAX_FILE_ALTITUDE_M / 1000:g} km)"
        )


def _check_home(lon: float, lat: float) -> None:
    _check_lonlat(lon, lat, "home")
    # ArduPilot and the ground stations use (0, 0) for "no location"; a flight would not start
    # there, and reading it literally would add a leg across half the globe.
    if lon == 0.0 and lat == 0.0:
        raise _Bad("home position is 0, 0 (not set)")


# --- the flight model (QGC WPL and .plan) ------------------------------------------------


def _altitude(it: _Item, home_alt: float, track: _Track) -> float:
    """The item's altitude above home, metres, by its MAV_FRAME."""
    if not math.isfinite(it.alt):
        raise _Bad(f"item {it.seq}: altitude is missing or not finite")
    _check_frame(it)
    if it.frame in _FRAMES_RELATIVE:
        track.frames.add("home")
        return it.alt
    track.guess(f"item {it.seq}: frame {it.frame} ({_FRAME_NAMES[it.frame]})")
    track.frames.add("amsl" if it.frame in _FRAMES_AMSL else "terrain")
    if it.frame in _FRAMES_AMSL:
        if not math.isfinite(home_alt):
            # (a .plan's null planned home) AMSL altitudes need no home: read as they are,
            # above a home taken at 0 m AMSL, which a check over a terrain adds back
            track.note("no home altitude: AMSL altitudes read as they are")
            track.home_alt = 0.0
            return it.alt
        if home_alt == 0.0:
            # Ground stations write 0 when they do not know the home elevation; the result
            # would then be the AMSL figure itself, too high by the ground's elevation.
            track.note("home altitude is 0 m AMSL: AMSL altitudes read as above home")
        return it.alt - home_alt
    # A terrain frame: above the ground under the vehicle; with flat ground, above home.
    track.note(f"frame {it.frame} (terrain) read as relative: flat ground assumed")
    return it.alt


def _amsl(it: _Item) -> bool:
    """Whether the item's altitude is AMSL (read less the home altitude)."""
    return it.frame in _FRAMES_AMSL


def _check_frame(it: _Item) -> None:
    """Refuse frames whose lat/lon are not WGS 84 degrees (local frames, MISSION)."""
    if it.frame not in _FRAMES_RELATIVE + _FRAMES_AMSL + _FRAMES_TERRAIN:
        raise _Bad(f"item {it.seq} (command {it.command}): frame {it.frame} is not supported")


def _given(it: _Item) -> bool:
    """True when the item gives a position; lat = lon = 0 (or both NaN) means "here".

    ArduPilot tests ``lat != 0 || lng != 0``; MAVLink (and QGroundControl, as null) uses NaN.
    """
    lat_nan, lon_nan = math.isnan(it.lat), math.isnan(it.lon)
    if lat_nan and lon_nan:
        return False
    if lat_nan or lon_nan:
        raise _Bad(f"item {it.seq}: latitude or longitude is missing")
    return not (it.lat == 0.0 and it.lon == 0.0)


def _refuse_unflown(it: _Item) -> None:
    """Raise for every command the model neither flies nor knows to be harmless."""
    cmd = it.command
    if not 0 <= cmd <= 65535:  # MAV_CMD is a uint16
        raise _Bad(f"item {it.seq}: command {cmd} is not a MAVLink command")
    if cmd in _REFUSED:
        name, why = _REFUSED[cmd]
        raise _Bad(f"item {it.seq}: command {cmd} ({name}) is not supported: {why}")
    if cmd < _FIRST_NON_NAV or cmd in _NAV_ABOVE:
        if cmd not in _FLOWN:
            name = _NAV_NAMES.get(cmd, "NAV command")
            raise _Bad(f"item {it.seq}: command {cmd} ({name}) is not supported")
    elif cmd not in _PASSIVE:
        raise _Bad(
            f"item {it.seq}: command {cmd} is not supported: not known to leave the flight "
            "path unchanged"
        )


def _loiter_radius(it: _Item) -> float:
    """The circle's radius, metres (0: a hover at the centre); raises where it is unknown."""
    if it.command == _LOITER_TO_ALT:
        r = abs(it.p2)
        if not (math.isfinite(r) and r > 0.0):
            raise _Bad(
                f"item {it.seq}: LOITER_TO_ALT without a radius (param 2) circles at the "
                "vehicle's WP_LOITER_RAD, which is not in the file"
            )
    else:
        if math.isinf(it.p3):
            raise _Bad(f"item {it.seq}: loiter radius {it.p3:g} m is not a radius")
        r = abs(it.p3) if math.isfinite(it.p3) else 0.0  # NaN (unset): none, a hover
        if it.command == _LOITER_TURNS and r < 1.0:
            raise _Bad(
                f"item {it.seq}: LOITER_TURNS radius {r:g} m: ArduCopter stores whole metres "
                "and circles at its CIRCLE_RADIUS parameter for 0, which is not in the file"
            )
    if r > MAX_LOITER_RADIUS_M:
        raise _Bad(f"item {it.seq}: loiter radius {r:g} m is above {MAX_LOITER_RADIUS_M:g} m")
    return r


def _fly(home: tuple[float, float, float], items: list[_Item], rally_points: int = 0) -> _Track:
    """Positions flown from home through ``items``; ``home`` = (lon, lat, alt AMSL)."""
    hlon, hlat, halt = home
    _check_home(hlon, hlat)
    _check_altitude(halt, "home")
    t = _Track()
    t.home_alt = halt
    t.add(hlon, hlat, 0.0, "home")
    landed = False  # on the ground after a LAND/RTL
    loiters: list[_Loiter] = []
    circling = ""  # label of the loiter circle the vehicle leaves from an unknown point
    for it in items:
        _refuse_unflown(it)
        cmd = it.command
        if cmd not in _FLOWN or cmd == _NAV_DELAY:
            continue  # no position of its own: a passive DO/CONDITION, or a hold
        if landed and cmd != _TAKEOFF:
            # ArduCopter normally disarms after landing; flying on is read literally.
            t.note(f"item {it.seq} comes after a landing without a takeoff: read as flown")
        landed = False
        here_lon, here_lat, here_alt = t.lon[-1], t.lat[-1], t.alt[-1]
        to_position = cmd == _RTL or (cmd != _TAKEOFF and _given(it))
        if circling and not to_position:
            raise _Bad(
                f"item {it.seq} (command {cmd}) flies from where the {circling} ends, a "
                "point the file does not give: follow a loiter circle with a position"
            )
        circling = ""
        if cmd == _TAKEOFF:
            # Copters climb straight up where they are and ignore the takeoff lat/lon.
            t.add(here_lon, here_lat, _altitude(it, halt, t), "takeoff", _amsl(it))
        elif cmd in (_WAYPOINT, *_LOITERS, _LOITER_TO_ALT):
            alt = _altitude(it, halt, t)
            if it.alt == 0.0:
                t.note(f"item {it.seq}: altitude 0 read as 0 m (ArduCopter would hold altitude)")
            loiter = cmd != _WAYPOINT
            radius = _loiter_radius(it) if loiter else 0.0
            label = f"loiter {it.seq}" if loiter else f"wp {it.seq}"
            before = len(t.lon) - 1
            if _given(it):
                t.add(it.lon, it.lat, alt, label, _amsl(it))
            else:
                t.add(here_lon, here_lat, alt, label, _amsl(it))
            if radius > 0.0:
                loiters.append(
                    _Loiter(label, len(t.lon) - 1, before, radius, cmd == _LOITER_TO_ALT)
                )
                circling = f"{label} circle"
        elif cmd == _LAND:
            # ArduCopter flies to a given landing point at the current altitude, then descends;
            # the item's own altitude is not used.
            if _given(it):
                _check_frame(it)
                t.add(it.lon, it.lat, here_alt, "to land", t.amsl[-1])
            t.add(t.lon[-1], t.lat[-1], 0.0, "land")
            landed = True
        else:  # RTL: home at the current altitude, then down
            if rally_points:
                raise _Bad(
                    f"item {it.seq}: RTL with {rally_points} rally points in the file: the "
                    "vehicle returns to the nearest rally point or home (RALLY_INCL_HOME), "
                    "which the file does not decide"
                )
            t.add(hlon, hlat, here_alt, "rtl", t.amsl[-1])
            t.add(hlon, hlat, 0.0, "land")
            landed = True
    for lo in loiters:
        t.regions.extend(_loiter_regions(t, lo))
    return t


def _loiter_regions(t: _Track, lo: _Loiter) -> list[Region]:
    """The area of a loiter circle and its ways out (and the leg of a skipped item)."""
    k, nxt = lo.centre, lo.centre + 1
    cx, cy = _circle(t.lon[k], t.lat[k], lo.radius_m, cover=True)
    at = [lo.before, k]
    end = ""
    if nxt < len(t.lon):
        # Every straight way out from a point of the circle to the next position lies in the
        # hull of the disc and that position.
        cx, cy = np.r_[cx, t.lon[nxt]], np.r_[cy, t.lat[nxt]]
        at.append(nxt)
        end = t.labels[nxt]
    alts = [t.alt[i] for i in at]
    out = [Region(f"{lo.label} circle", end, cx, cy, (min(alts), max(alts)), tuple(at))]
    if lo.skipped and nxt < len(t.lon):
        a, b = lo.before, nxt
        seq = lo.label.split()[-1]
        out.append(
            Region(
                f"item {seq} skipped",
                t.labels[b],
                [t.lon[a], t.lon[b]],
                [t.lat[a], t.lat[b]],
                (min(t.alt[a], t.alt[b]), max(t.alt[a], t.alt[b])),
                (a, b),
            )
        )
    return out


# --- QGC WPL 110 -------------------------------------------------------------------------


def _wpl_float(s: str, what: str, line: int) -> float:
    if not _FLOAT.fullmatch(s):
        raise _Bad(f"line {line}: {what} {s[:20]!r} is not a number")
    return float(s)


def _wpl_int(s: str, what: str, line: int) -> int:
    if not _INT.fullmatch(s):
        raise _Bad(f"line {line}: {what} {s[:20]!r} is not an integer")
    return int(s)


def _read_wpl(text: str) -> tuple[_Track, tuple[float, float]]:
    lines = text.splitlines()
    header = lines[0].strip()
    if header.split() != ["QGC", "WPL", "110"]:
        raise _Bad(f"bad header {header[:40]!r} (expected 'QGC WPL 110')")
    rows: list[tuple[int, list[str]]] = [
        (n, ln.split()) for n, ln in enumerate(lines[1:], start=2) if ln.strip()
    ]
    if not rows:
        raise _Bad("no home row (row 0): the mission has no position")
    items = []
    home = (math.nan, math.nan, math.nan)
    for seq, (n, f) in enumerate(rows):
        if len(f) != 12:
            raise _Bad(f"line {n}: expected 12 fields, found {len(f)}")
        if _WPL_ROW.fullmatch(lines[n - 1]):
            index, frame, command = int(f[0]), int(f[2]), int(f[3])
            p = [float(s) for s in f[4:11]]
        else:
            index = _wpl_int(f[0], "index", n)
            _wpl_int(f[1], "current", n)
            frame = _wpl_int(f[2], "frame", n)
            command = _wpl_int(f[3], "command", n)
            p = [_wpl_float(s, f"field {k + 5}", n) for k, s in enumerate(f[4:11])]
            _wpl_int(f[11], "autocontinue", n)
        if index != seq:
            raise _Bad(f"line {n}: index {index}, expected {seq} (rows must be in order)")
        if seq == 0:
            home = (p[5], p[4], p[6])  # lon, lat, alt AMSL; its command/frame do not matter
        else:
            items.append(_Item(seq, frame, command, p[1], p[2], p[4], p[5], p[6]))
    return _fly(home, items), (home[0], home[1])


# --- QGroundControl .plan ----------------------------------------------------------------


def _json(text: str):
    try:
        return json.loads(text)
    except RecursionError:
        raise _Bad("JSON nested too deeply") from None
    except ValueError as e:  # JSONDecodeError, and over-long integers
        raise _Bad(f"not valid JSON ({e})") from None


def _number(v, what: str) -> float:
    """A JSON number as float; null -> NaN (QGroundControl writes NaN as null)."""
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _Bad(f"{what} is not a number: {str(v)[:30]!r}")
    try:
        return float(v)
    except OverflowError:
        raise _Bad(f"{what} is out of range") from None


def _integer(v, what: str) -> int:
    x = _number(v, what)
    if not (math.isfinite(x) and x.is_integer() and 0 <= x < 2**32):
        raise _Bad(f"{what} is not a valid integer: {str(v)[:30]!r}")
    return int(x)


def _latlon(v, what: str) -> tuple[float, float]:
    """A QGroundControl ``[lat, lon]`` (or ``[lat, lon, alt]``) as checked (lon, lat)."""
    if not isinstance(v, list) or len(v) not in (2, 3):
        raise _Bad(f"{what} is not [lat, lon]")
    lat, lon = _number(v[0], what), _number(v[1], what)
    _check_lonlat(lon, lat, what)
    return lon, lat


def _fence_list(fence: dict, key: str) -> list:
    v = fence.get(key, [])
    if not isinstance(v, list):
        raise _Bad(f"geoFence.{key} is not a list")
    return v


def _inclusion(f, what: str) -> bool:
    if not isinstance(f, dict):
        raise _Bad(f"{what} is not a JSON object")
    inc = f.get("inclusion")
    if not isinstance(inc, bool):
        raise _Bad(f'{what} has no "inclusion": true or false')
    if f.get("altitudeBandEnabled") or f.get("homeCentered"):
        # A fence that holds only between two altitudes, or around wherever home will be.
        raise _Bad(f"{what}: altitude bands and home-centred fences are not supported")
    return inc


def _read_fences(doc: dict) -> list[Fence]:
    """The ``geoFence`` of a plan (QGroundControl version 2) as :class:`Fence` objects."""
    fence = doc.get("geoFence")
    if fence is None:
        return []
    if not isinstance(fence, dict):
        raise _Bad("geoFence is not a JSON object")
    if fence.get("version", 2) != 2:
        raise _Bad(f"geoFence version {str(fence.get('version'))[:10]} is not supported (2 is)")
    out = []
    for k, f in enumerate(_fence_list(fence, "polygons"), start=1):
        inc = _inclusion(f, f"geoFence polygon {k}")
        label = f"{'inclusion' if inc else 'exclusion'} fence {k}"
        ring = f.get("polygon")
        if not isinstance(ring, list) or len(ring) < 3:
            raise _Bad(f"{label}: polygon is not a list of at least 3 [lat, lon]")
        pts = [_latlon(v, f"{label} vertex {i}") for i, v in enumerate(ring)]
        lon, lat = [p[0] for p in pts], [p[1] for p in pts]
        poly = shapely.Polygon(pts)
        if not (poly.is_valid and poly.area > 0):
            # ArduPilot and PX4 refuse self-intersecting fences; which side is "in" is moot.
            raise _Bad(f"{label} is not a simple polygon (it crosses itself or has no area)")
        out.append(Fence(label, inc, lon, lat))
    for k, f in enumerate(_fence_list(fence, "circles"), start=1):
        inc = _inclusion(f, f"geoFence circle {k}")
        label = f"{'inclusion' if inc else 'exclusion'} circle {k}"
        c = f.get("circle")
        if not isinstance(c, dict):
            raise _Bad(f'{label} has no "circle" object')
        lon0, lat0 = _latlon(c.get("center"), f"{label} center")
        r = _number(c.get("radius"), f"{label} radius")
        if not (math.isfinite(r) and 0.0 < r <= MAX_LOITER_RADIUS_M):
            raise _Bad(f"{label}: radius {r:g} m is not in (0, {MAX_LOITER_RADIUS_M:g}]")
        # Err on the safe side: an inclusion inside the circle, an exclusion around it.
        lon, lat = _circle(lon0, lat0, r, cover=not inc)
        out.append(Fence(label, inc, lon, lat))
    return out


def _rally_count(doc: dict) -> int:
    rally = doc.get("rallyPoints")
    if rally is None:
        return 0
    points = rally.get("points", []) if isinstance(rally, dict) else None
    if not isinstance(points, list):
        raise _Bad("rallyPoints.points is not a list")
    return len(points)


def _read_plan(text: str) -> tuple[_Track, tuple[float, float]]:
    doc = _json(text)
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise _Bad('not a QGroundControl plan (no "fileType": "Plan")')
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise _Bad('no "mission" object')
    hp = mission.get("plannedHomePosition")
    if not isinstance(hp, list) or len(hp) != 3:
        raise _Bad("mission.plannedHomePosition is not [lat, lon, alt]")
    hlat, hlon, halt = (_number(v, "mission.plannedHomePosition") for v in hp)
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise _Bad('"mission.items" is not a list')
    items = []
    for seq, raw in enumerate(raw_items, start=1):
        if not isinstance(raw, dict):
            raise _Bad(f"item {seq} is not a JSON object")
        kind = raw.get("type")
        if kind == "ComplexItem":
            what = str(raw.get("complexItemType", "?"))[:30]
            raise _Bad(
                f"item {seq}: complex items ({what}) are not supported; "
                "export the mission as .waypoints"
            )
        if kind != "SimpleItem":
            raise _Bad(f"item {seq}: unsupported item type {str(kind)[:30]!r}")
        command = _integer(raw.get("command"), f"item {seq} command")
        frame = _integer(raw.get("frame"), f"item {seq} frame")
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise _Bad(f"item {seq}: params is not a list of 7 values")
        p = [_number(v, f"item {seq} params[{k}]") for k, v in enumerate(params)]
        _check_altitude_mode(raw, seq, frame, p[6])
        items.append(_Item(seq, frame, command, p[1], p[2], p[4], p[5], p[6]))
    fences = _read_fences(doc)
    track = _fly((hlon, hlat, halt), items, rally_points=_rally_count(doc))
    track.fences.extend(fences)
    return track, (hlon, hlat)


#: QGroundControl's altitude modes of a SimpleItem (``AltitudeMode``) and the MAV_FRAME each
#: is uploaded in; 3, "calculated above terrain", is refused (see _check_altitude_mode).
_QGC_MODES = {1: ("relative", (3, 6)), 2: ("absolute", (0, 5)), 4: ("terrain frame", (10, 11))}


def _check_altitude_mode(raw: dict, seq: int, frame: int, param7: float) -> None:
    """Refuse a SimpleItem whose QGroundControl altitude (``AltitudeMode``, ``Altitude``)
    is not the frame and param 7 read: QGC loads an item's altitude from those keys when
    present, and uploads what they give, so the two must agree for the check to hold."""
    if not any(k in raw for k in ("AltitudeMode", "Altitude")):
        return
    mode = _number(raw.get("AltitudeMode"), f"item {seq} AltitudeMode")
    if math.isnan(mode):
        raise _Bad(
            f"item {seq}: AltitudeMode is missing or null: how QGroundControl takes the "
            "item's altitude is not known"
        )
    if mode == 3:
        raise _Bad(
            f"item {seq}: AltitudeMode 3 (calculated above terrain): QGroundControl sets its "
            "AMSL altitude from its own terrain data plus Altitude, which the file does not "
            "fix; write it as absolute (AMSL) or relative"
        )
    if mode not in _QGC_MODES:
        raise _Bad(f"item {seq}: AltitudeMode {mode:g} is not one of QGroundControl's")
    name, want = _QGC_MODES[int(mode)]
    alt = _number(raw.get("Altitude"), f"item {seq} Altitude")
    same = alt == param7 or (math.isnan(alt) and math.isnan(param7))  # both null: unused
    if frame not in want or not same:  # (a null Altitude is not a param 7 of 30 m)
        raise _Bad(
            f"item {seq}: AltitudeMode {int(mode)} ({name}) at Altitude {alt:g} m disagrees "
            f"with its frame {frame} and param 7 ({param7:g} m), and QGroundControl flies "
            "its AltitudeMode and Altitude"
        )


# --- GeoJSON -----------------------------------------------------------------------------

_GEOMETRIES = {"Point", "MultiPoint", "Polygon", "MultiPolygon"}  # ignored beside the line


def _line_strings(obj, out: list, props=None) -> None:
    """Append ``(coordinates, properties of its Feature)`` for every LineString to ``out``."""
    if not isinstance(obj, dict):
        raise _Bad('not GeoJSON (an object with a "type" was expected)')
    kind = obj.get("type")
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise _Bad('FeatureCollection has no "features" list')
        for f in features:
            _line_strings(f, out)
    elif kind == "Feature":
        if obj.get("geometry") is not None:
            _line_strings(obj["geometry"], out, obj.get("properties"))
    elif kind == "GeometryCollection":
        geometries = obj.get("geometries")
        if not isinstance(geometries, list):
            raise _Bad('GeometryCollection has no "geometries" list')
        for g in geometries:
            _line_strings(g, out, props)
    elif kind == "LineString":
        out.append((obj.get("coordinates"), props))
    elif kind == "MultiLineString":
        raise _Bad("MultiLineString is not supported (expected one LineString)")
    elif kind not in _GEOMETRIES:
        hint = " (a QGroundControl plan? name it .plan)" if obj.get("fileType") == "Plan" else ""
        raise _Bad(f"not GeoJSON (type {str(kind)[:30]!r}){hint}")


def _vertices(coords: list[tuple[float, float, float]], track: _Track) -> None:
    """Add (lon, lat, alt) vertices labelled ``v 0``, ``v 1``...; at least one is needed."""
    if not coords:
        raise _Bad("the LineString has no coordinates: the mission has no position")
    amsl = track.frames == {"amsl"}  # one frame for every vertex
    for i, (lon, lat, alt) in enumerate(coords):
        track.add(lon, lat, alt, f"v {i}", amsl)


def _read_geojson(text: str) -> tuple[_Track, tuple[float, float]]:
    lines: list = []
    _line_strings(_json(text), lines)
    if len(lines) != 1:
        raise _Bad(f"{len(lines)} LineStrings found (expected exactly one)")
    raw, props = lines[0]
    if not isinstance(raw, list):
        raise _Bad("LineString coordinates is not a list")
    coords = []
    for i, pos in enumerate(raw):
        if not isinstance(pos, list) or len(pos) not in (2, 3):
            raise _Bad(f"vertex {i} is not [lon, lat] or [lon, lat, alt]")
        lon, lat, *z = (_number(v, f"vertex {i}") for v in pos)
        if z and not math.isfinite(z[0]):
            raise _Bad(f"vertex {i} has a null or non-finite altitude")
        coords.append((lon, lat, z[0] if z else math.nan))
    t = _Track()
    t.home_alt = 0.0
    if any(not math.isnan(c[2]) for c in coords):
        # RFC 7946 altitudes are ellipsoidal heights; mission files (ours included) put the
        # flight altitude above home there, ours saying so in a property.
        ref = props.get("altitude_reference") if isinstance(props, dict) else None
        if ref == ALTITUDE_AMSL:
            t.frames.add(_amsl_or_ellipsoid(props.get("altitude_datum"), t))
            t.note("GeoJSON altitudes read as metres AMSL (its altitude_reference)")
            t.guess("GeoJSON altitudes AMSL")
        else:
            t.note("GeoJSON altitudes read as metres above home")
            t.frames.add("home" if ref == ALTITUDE_REFERENCE else "ellipsoid")
            if ref == ALTITUDE_REFERENCE:
                t.home_alt = _stated_home(props.get("home_amsl_m"), t.home_alt)
        if ref not in (ALTITUDE_REFERENCE, ALTITUDE_AMSL):
            t.guess(
                "GeoJSON altitudes without altitude_reference (RFC 7946: metres above the "
                "WGS 84 ellipsoid)"
            )
    _vertices(coords, t)
    return t, (t.lon[0], t.lat[0])


# --- KML ---------------------------------------------------------------------------------


def _kml_name(tag) -> str | None:
    """Local name of a KML 2.2 (or namespace-less) element, else None."""
    if not isinstance(tag, str):
        return None  # comments and processing instructions
    if tag.startswith("{"):
        ns, _, local = tag[1:].partition("}")
        return local if ns == _KML_NS else None
    return tag


@functools.cache
def _heights_above_sea_level() -> frozenset[str]:
    """The names (lower case) of PROJ's vertical CRSs of heights, up, gravity-related:
    "egm2008 height", "navd88 height". Not ESRI's "WGS_1984" or "ITRF2014" (ellipsoidal
    heights), nor a depth ("MSL depth", down). Built once, the database read whole."""
    import pyproj
    from pyproj.database import query_crs_info
    from pyproj.enums import PJType

    out = set()
    for info in query_crs_info(pj_types=PJType.VERTICAL_CRS):
        axes = pyproj.CRS.from_authority(info.auth_name, info.code).axis_info
        if not axes or axes[0].direction.lower() != "up":
            continue
        if "ellipsoidal" in axes[0].name.lower() or "depth" in info.name.lower():
            continue
        out.add(info.name.lower())
    return frozenset(out)


#: Words that deny an ``altitude_datum`` is mean sea level (whole words).
_NOT_SEA_LEVEL = re.compile(r"\b(ellipsoid\w*|hae|gps|gnss|not|no|without|none|depth)\b")


def _sea_level(part: str) -> bool:
    """Whether one datum name is a height above mean sea level: uavpath's own terrain words
    (:attr:`~uavpath.world.terrain.Terrain.datum`: "EGM96 geoid (SRTM)", "NAME (mean sea
    level)", "not stated by the file (taken as mean sea level)"); else words naming a geoid
    or mean sea level and none denying it (:data:`_NOT_SEA_LEVEL`); else a gravity-related
    height of PROJ's ("EGM2008 height", or "NAVD88" as a DEM names it). "GPS height",
    "WGS_1984", "HAE", "not mean sea level" are not. (Gravity-related datums differ from
    one another by up to a few metres, tidal ones more: not told apart.)"""
    text = " ".join(part.strip().lower().split())
    if text == "egm96 geoid (srtm)" or text.endswith(
        ("(mean sea level)", "(taken as mean sea level)")
    ):
        return True
    if not text or _NOT_SEA_LEVEL.search(text):
        return False
    if "geoid" in text or "mean sea level" in text or text in ("msl", "amsl"):
        return True
    names = _heights_above_sea_level()
    return text in names or f"{text} height" in names


def _amsl_or_ellipsoid(datum, t: _Track) -> str:
    """The frame of AMSL altitudes whose file states ``datum`` (uavpath's ``altitude_datum``
    property, several joined by "; "): ``amsl`` when none is stated or every one names mean
    sea level (:func:`_sea_level`), else ``ellipsoid``, which is not compared with the
    terrain: an ellipsoid (GPS heights, "HAE", EPSG:4979) is some 50 m off the geoid in
    places, and a datum not known to be mean sea level is not taken for it."""
    if datum is None:
        return "amsl"
    # uavpath joins a mosaic's datums with "; ", each ending with ")"; a name may hold ";"
    if all(_sea_level(p) for p in re.split(r"(?<=\));\s*", str(datum))):
        return "amsl"
    t.note(f"altitude_datum {str(datum)[:40]!r} is not known as mean sea level: not AMSL")
    return "ellipsoid"


def _stated_home(value, default: float) -> float:
    """A relative flight's home altitude, metres AMSL, from uavpath's ``home_amsl_m``
    property (GeoJSON, KML): the home elevation its plan assumed; ``default`` without it."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        try:
            v = float(value)
        except OverflowError:
            raise _Bad("home_amsl_m is out of range") from None
        if math.isfinite(v):
            _check_altitude(v, "home_amsl_m")
            return v
    return default


def _kml_data(root, line, name: str = "altitude_reference") -> object:
    """The ExtendedData ``name`` of the Placemark holding ``line`` (uavpath's writer puts
    its properties there, JSON-encoded), or None."""
    for pm in root.iter():
        if _kml_name(pm.tag) != "Placemark" or not any(el is line for el in pm.iter()):
            continue
        for data in pm.iter():
            if _kml_name(data.tag) == "Data" and data.get("name") == name:
                value = "".join(
                    "".join(v.itertext()) for v in data if _kml_name(v.tag) == "value"
                ).strip()
                try:
                    return json.loads(value)
                except ValueError:
                    return value
    return None


def _read_kml(text: str) -> tuple[_Track, tuple[float, float]]:
    # ElementTree expands internal entities (and would try external ones); no mission file
    # needs a DTD, so refuse one outright rather than risk an entity-expansion bomb.
    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, re.IGNORECASE):
        raise _Bad("XML with a DOCTYPE or ENTITY declaration is not accepted")
    try:
        root = ET.fromstring(text)
    except (ET.ParseError, ValueError, LookupError) as e:
        raise _Bad(f"not valid XML ({e})") from None
    if _kml_name(root.tag) != "kml":
        raise _Bad(f"not a KML 2.2 document (root element {str(root.tag)[:60]!r})")
    tracks = [
        el for el in root.iter() if isinstance(el.tag, str) and el.tag.startswith(f"{{{_GX_NS}}}")
    ]
    if any(el.tag.rpartition("}")[2] in ("Track", "MultiTrack") for el in tracks):
        raise _Bad("gx:Track paths are not supported (expected one LineString)")
    strings = [el for el in root.iter() if _kml_name(el.tag) == "LineString"]
    if not strings:
        raise _Bad("no LineString found")
    if len(strings) > 1:
        # Which line is flown first, and how the vehicle gets from one to the next, is not in
        # the file: refuse, as the GeoJSON reader does, rather than check a part of it.
        raise _Bad(f"{len(strings)} LineStrings found (expected exactly one)")
    line = strings[0]
    t = _Track()
    found = [c for c in line if _kml_name(c.tag) == "coordinates"]
    if not found:
        raise _Bad("the LineString has no <coordinates>")
    # Some writers put spaces after the commas; tuples are separated by whitespace only.
    body = re.sub(r"\s*,\s*", ",", "".join(found[0].itertext()).strip())
    coords = []
    for i, tup in enumerate(body.split()):
        parts = tup.split(",")
        if len(parts) not in (2, 3) or not all(_FLOAT.fullmatch(s) for s in parts):
            raise _Bad(f"coordinate {i} {tup[:30]!r} is not lon,lat[,alt]")
        lon, lat, *z = (float(s) for s in parts)
        if z and not math.isfinite(z[0]):
            raise _Bad(f"coordinate {i} has a non-finite altitude")
        coords.append((lon, lat, z[0] if z else math.nan))
    modes = [
        "".join(c.itertext()).strip()
        for c in line
        if isinstance(c.tag, str) and c.tag.rpartition("}")[2] == "altitudeMode"
    ]
    mode = modes[0] if modes else "clampToGround"  # the KML default
    t.home_alt = 0.0
    if any(not math.isnan(c[2]) for c in coords):
        if mode != "relativeToGround":
            t.note(
                f"altitudeMode {mode[:30]}: altitudes taken as relative (flat ground) unless "
                "checked over a terrain"
                if mode != "absolute"
                else "altitudeMode absolute: altitudes AMSL (above home without a terrain)"
            )
            t.guess(f"KML altitudeMode {mode[:30]}")
            # absolute: above sea level; clampToGround and the rest: on the ground below
            if mode == "absolute":
                t.frames.add(_amsl_or_ellipsoid(_kml_data(root, line, "altitude_datum"), t))
            else:
                t.frames.add("terrain")
        elif _kml_data(root, line) != ALTITUDE_REFERENCE:
            # relativeToGround is above the ground under each vertex (terrain following);
            # above home only where a file says so (uavpath's own).
            t.guess("KML altitudeMode relativeToGround (above the ground under each vertex)")
            t.frames.add("terrain")
        else:
            t.frames.add("home")
            t.home_alt = _stated_home(_kml_data(root, line, "home_amsl_m"), t.home_alt)
    _vertices(coords, t)
    return t, (t.lon[0], t.lat[0])


# --- entry point -------------------------------------------------------------------------

_READERS = {
    ".waypoints": ("waypoints", _read_wpl),
    ".txt": ("waypoints", _read_wpl),
    ".plan": ("plan", _read_plan),
    ".geojson": ("geojson", _read_geojson),
    ".json": ("geojson", _read_geojson),
    ".kml": ("kml", _read_kml),
}


def _read_text(p: Path) -> str:
    try:
        if p.is_dir():
            raise _Bad("is a directory")
        if p.exists() and not p.is_file():
            raise _Bad("is not a regular file")
        data = p.read_bytes()
    except FileNotFoundError:
        raise _Bad("file not found") from None
    except PermissionError:
        raise _Bad("permission denied") from None
    except ValueError:  # e.g. a NUL in the name
        raise _Bad("invalid file name") from None
    except OSError as e:
        raise _Bad(f"cannot read the file ({e.strerror or str(e) or type(e).__name__})") from None
    try:
        text = data.decode("utf-8-sig")  # Windows editors may add a BOM
    except UnicodeDecodeError as e:
        raise _Bad(f"not UTF-8 text (invalid byte at offset {e.start})") from None
    if not text.strip():
        raise _Bad("file is empty")
    return text


def _one_line(text: str) -> str:
    return " ".join(text.splitlines())


def read_mission(path) -> FlightPath:
    """Read a mission file as the positions the vehicle flies through.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.waypoints`` / ``.txt`` (QGC WPL 110), ``.plan`` (QGroundControl), ``.geojson`` /
        ``.json`` or ``.kml`` file; the suffix picks the reader (case-insensitive).

    Returns
    -------
    FlightPath
        Positions in flying order (degrees WGS 84; altitude in metres above home), one label
        each, and notes on assumptions. See the module docstring for the rules.

    Raises
    ------
    MissionError
        One line ``"<path>: <cause>"`` for any problem with the file.
    TypeError
        When ``path`` is not a path at all.
    """
    p = Path(path)
    source = os.fsdecode(os.fspath(path))
    suffix = p.suffix.lower()
    if suffix not in _READERS:
        kinds = ", ".join(_READERS)
        raise MissionError(
            _one_line(f"{source}: unsupported file type {suffix or '(no suffix)'!r} ({kinds})")
        )
    fmt, reader = _READERS[suffix]
    try:
        track, home = reader(_read_text(p))
    except _Bad as e:
        raise MissionError(_one_line(f"{source}: {e}")) from None
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, RecursionError) as e:
        # Safety net: the readers check what they use, but a file must never surface as a raw
        # exception; keep the cause chained for debugging.
        raise MissionError(_one_line(f"{source}: malformed {fmt} file ({e!r})")) from e
    return FlightPath(
        lon=np.array(track.lon),
        lat=np.array(track.lat),
        alt=np.array(track.alt),
        home=(float(home[0]), float(home[1])),
        source=source,
        format=fmt,
        labels=tuple(track.labels),
        notes=tuple(track.notes),
        regions=tuple(track.regions),
        fences=tuple(track.fences),
        altitude_guesses=tuple(track.guesses),
        amsl_at=tuple(track.amsl),
        altitude_frames=tuple(track.frames),
        home_alt=track.home_alt,
    )
