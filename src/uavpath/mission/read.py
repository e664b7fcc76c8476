"""Mission files -> the 3D polyline the vehicle actually flies.

A safety checker measures each straight leg of a flight against buildings, so it needs the
positions in the order they are flown, including the ones a ground-station file only implies:
the climb from home, the approach and descent of a landing, the way back of a return to
launch. :func:`read_mission` reads a mission file and returns them as a :class:`FlightPath`.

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
    ``.waypoints`` export. Read with the same rules as ``QGC WPL``.
``.geojson``, ``.json``
    A FeatureCollection, Feature or bare geometry holding exactly one LineString of
    ``[lon, lat]`` or ``[lon, lat, alt]`` positions. Other geometries (markers) are ignored.
``.kml``
    KML 2.2 (namespace ``http://www.opengis.net/kml/2.2``, or no namespace): the first
    ``LineString/coordinates``, whitespace-separated ``lon,lat[,alt]`` tuples.

Mission semantics (``.waypoints`` and ``.plan``)
------------------------------------------------
The model is an ArduPilot multicopter. The flight starts at home at altitude 0, then each
mission item, by MAV_CMD number, adds positions (labels in brackets):

16 NAV_WAYPOINT, 17/18/19 loiters, 82 SPLINE_WAYPOINT
    Fly straight to (lon, lat, alt) [``wp N``]. A spline is read as a straight leg and a
    loiter as its centre point (both noted). lat = lon = 0, or both NaN, means "here": the
    current position at the item's altitude (ArduPilot; MAVLink's NaN).
22 NAV_TAKEOFF
    Climb vertically at the current position to alt [``takeoff``]; copters ignore the
    takeoff lat/lon.
21 NAV_LAND
    If a location is given (lat and lon not both 0 or NaN, ArduPilot's test), fly there at
    the current altitude [``to land``]; then descend to 0 [``land``]. Its alt is unused.
20 NAV_RETURN_TO_LAUNCH
    Fly home at the current altitude [``rtl``], then descend to 0 [``land``].
DO_* and CONDITION_* (command >= 112 and not a NAV command)
    No position: skipped (178 DO_CHANGE_SPEED, 206, 115 CONDITION_YAW, ...). Refused, as they
    make the flight something other than one polyline: 177 DO_JUMP and 601 DO_JUMP_TAG
    (loops), 224 DO_SET_MISSION_CURRENT (jumps), 179 DO_SET_HOME (moves the return point and
    the altitude datum), 192 DO_REPOSITION (moves the vehicle), 113 CONDITION_CHANGE_ALT and
    186 DO_CHANGE_ALTITUDE (climbs mid-leg).
Any other NAV command
    (below 112, and the NAV, fence and rally commands numbered above it): refused, naming
    the command number.

Not modelled, so a checker should keep a margin: RTL first climbs to the vehicle's
``RTL_ALT`` parameter when below it; acceptance radii cut corners; loiter circles and
splines bulge off the straight legs. Items after a landing are read as flown (noted), though
ArduCopter usually disarms there.

Altitudes
---------
``FlightPath.alt`` is metres above the home point, flat ground assumed. By MAV_FRAME:
3 GLOBAL_RELATIVE_ALT and 6 (its INT variant) as is; 0 GLOBAL (AMSL) and 5 (its INT variant)
minus the home altitude; 10/11 terrain frames as is, with a note. Other frames are refused
for an item whose position or altitude is used; a skipped item, an RTL or a land without a
location does not depend on its frame. A used altitude must be finite. An altitude of
exactly 0 on a waypoint is read as 0, with a note: ArduCopter would hold the current
altitude instead, so reading 0 is the lower, more cautious path. GeoJSON and KML altitudes
are taken as above home whatever datum the file states (noted, except KML
``relativeToGround``); a vertex without one has NaN.

Errors
------
Every problem with the file raises :class:`~uavpath.errors.MissionError` with one line
``"<path>: <cause>"``: missing file, a directory, not UTF-8 (a BOM is accepted), empty, bad
header, malformed rows / JSON / XML, unsupported items or frames, no position, a latitude
outside [-90, 90] or longitude outside [-180, 180] or a non-finite coordinate, and a home
at exactly (0, 0) in ``.waypoints`` / ``.plan`` (ArduPilot's "not set").
"""

from __future__ import annotations

import json
import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MissionError

__all__ = ["FlightPath", "read_mission"]


@dataclass(frozen=True)
class FlightPath:
    """The positions a vehicle flies through, in order; consecutive pairs are straight legs.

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
        3), ``"to land"`` (approach above a landing point), ``"land"``, ``"rtl"`` (above
        home before descending); ``"v 0"``... for GeoJSON/KML vertices.
    notes : tuple of str
        One-line remarks on how the file was read (assumptions a checker should know).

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

    def __post_init__(self):
        # Frozen means immutable: give the dataclass its own read-only float64 copies.
        for name in ("lon", "lat", "alt"):
            a = np.array(getattr(self, name), dtype=np.float64).reshape(-1)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "labels", tuple(self.labels))
        object.__setattr__(self, "notes", tuple(self.notes))
        n = len(self.labels)
        if not (len(self.lon) == len(self.lat) == len(self.alt) == n):
            raise ValueError("FlightPath: lon, lat, alt and labels must have the same length")


# --- MAVLink numbers ---------------------------------------------------------------------

_WAYPOINT = 16
_LOITERS = (17, 18, 19)  # LOITER_UNLIM, LOITER_TURNS, LOITER_TIME
_RTL = 20
_LAND = 21
_TAKEOFF = 22
_SPLINE = 82
_WAYPOINT_LIKE = (_WAYPOINT, *_LOITERS, _SPLINE)

#: MAV_CMD ids below this are NAV commands (they move the vehicle); CONDITION_* and DO_*
#: commands start here.
_FIRST_NON_NAV = 112

#: Commands above 112 that are NAV commands all the same (they move the vehicle or are not
#: mission items at all): NAV_SET_YAW_SPEED, fence and rally items, NAV_SCRIPT_TIME,
#: NAV_ATTITUDE_TIME.
_NAV_ABOVE = {213, 5000, 5001, 5002, 5003, 5004, 5100, 42702, 42703}

#: DO/CONDITION commands that make the flight something other than one polyline.
_REFUSED = {
    177: "DO_JUMP is not supported (loops cannot be checked as a polyline)",
    601: "DO_JUMP_TAG is not supported (loops cannot be checked as a polyline)",
    224: "DO_SET_MISSION_CURRENT is not supported (jumps cannot be checked as a polyline)",
    179: "DO_SET_HOME is not supported (it moves the return point and the altitude datum)",
    192: "DO_REPOSITION is not supported (it moves the vehicle off the mission)",
    113: "CONDITION_CHANGE_ALT is not supported (it changes altitude mid-leg)",
    186: "DO_CHANGE_ALTITUDE is not supported (it changes altitude mid-leg)",
}

#: Names for the error message of NAV commands the reader does not fly.
_NAV_NAMES = {
    30: "NAV_CONTINUE_AND_CHANGE_ALT",
    31: "NAV_LOITER_TO_ALT",
    80: "NAV_ROI",
    81: "NAV_PATHPLANNING",
    83: "NAV_ALTITUDE_WAIT",
    84: "NAV_VTOL_TAKEOFF",
    85: "NAV_VTOL_LAND",
    92: "NAV_GUIDED_ENABLE",
    93: "NAV_DELAY",
    94: "NAV_PAYLOAD_PLACE",
    213: "NAV_SET_YAW_SPEED",
    5100: "NAV_RALLY_POINT",
    42702: "NAV_SCRIPT_TIME",
    42703: "NAV_ATTITUDE_TIME",
}

_FRAMES_RELATIVE = (3, 6)  # GLOBAL_RELATIVE_ALT(_INT): above home already
_FRAMES_AMSL = (0, 5)  # GLOBAL(_INT): above mean sea level
_FRAMES_TERRAIN = (10, 11)  # GLOBAL_TERRAIN_ALT(_INT): above the ground below the vehicle

_KML_NS = "http://www.opengis.net/kml/2.2"

# Numbers in the text formats: plain decimals (and nan/inf, refused later where used).
# Python's float() also takes "1_000" and non-ASCII digits; no ground station writes those,
# so refuse them rather than guess.
_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf)", re.IGNORECASE)
_INT = re.compile(r"[+-]?\d{1,12}")


class _Bad(Exception):
    """A problem with the file's content; :func:`read_mission` adds the path."""


@dataclass(frozen=True)
class _Item:
    """One mission item with the fields the reader uses (NaN where the file has null)."""

    seq: int  # mission index, home = 0
    frame: int
    command: int
    radius: float  # param 3: loiter radius, metres
    lat: float
    lon: float
    alt: float


class _Track:
    """The positions read so far, with their labels and the notes."""

    def __init__(self):
        self.lon: list[float] = []
        self.lat: list[float] = []
        self.alt: list[float] = []
        self.labels: list[str] = []
        self.notes: list[str] = []

    def add(self, lon: float, lat: float, alt: float, label: str) -> None:
        _check_lonlat(lon, lat, label)
        if self.lon and (self.lon[-1], self.lat[-1], self.alt[-1]) == (lon, lat, alt):
            # Flying to where the vehicle already is adds no leg (a landing item at the last
            # waypoint's position): keep one position, so every format reads as one flight.
            return
        self.lon.append(lon)
        self.lat.append(lat)
        self.alt.append(alt)
        self.labels.append(label)

    def note(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)


def _check_lonlat(lon: float, lat: float, where: str) -> None:
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise _Bad(f"{where}: position is not finite (lon {lon!r}, lat {lat!r})")
    if not -90.0 <= lat <= 90.0:
        raise _Bad(f"{where}: latitude {lat:g} is outside [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        raise _Bad(f"{where}: longitude {lon:g} is outside [-180, 180]")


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
        return it.alt
    if it.frame in _FRAMES_AMSL:
        if not math.isfinite(home_alt):
            raise _Bad(f"item {it.seq}: AMSL altitude (frame {it.frame}) but no home altitude")
        if home_alt == 0.0:
            # Ground stations write 0 when they do not know the home elevation; the result
            # would then be the AMSL figure itself, too high by the ground's elevation.
            track.note("home altitude is 0 m AMSL: AMSL altitudes read as above home")
        return it.alt - home_alt
    # A terrain frame: above the ground under the vehicle; with flat ground, above home.
    track.note(f"frame {it.frame} (terrain) read as relative: flat ground assumed")
    return it.alt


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


def _fly(home: tuple[float, float, float], items: list[_Item]) -> _Track:
    """Positions flown from home through ``items``; ``home`` = (lon, lat, alt AMSL)."""
    hlon, hlat, halt = home
    _check_home(hlon, hlat)
    t = _Track()
    t.add(hlon, hlat, 0.0, "home")
    landed = False  # on the ground after a LAND/RTL
    for it in items:
        cmd = it.command
        if not 0 <= cmd <= 65535:  # MAV_CMD is a uint16
            raise _Bad(f"item {it.seq}: command {cmd} is not a MAVLink command")
        if cmd in _REFUSED:
            raise _Bad(f"item {it.seq}: {_REFUSED[cmd]}")
        if cmd >= _FIRST_NON_NAV and cmd not in _NAV_ABOVE:
            continue  # DO_* / CONDITION_*: no position of its own
        if cmd not in (*_WAYPOINT_LIKE, _TAKEOFF, _LAND, _RTL):
            name = _NAV_NAMES.get(cmd, "NAV command")
            raise _Bad(f"item {it.seq}: command {cmd} ({name}) is not supported")
        if landed and cmd != _TAKEOFF:
            # ArduCopter normally disarms after landing; flying on is read literally.
            t.note(f"item {it.seq} comes after a landing without a takeoff: read as flown")
        landed = False
        here_lon, here_lat, here_alt = t.lon[-1], t.lat[-1], t.alt[-1]
        if cmd == _TAKEOFF:
            # Copters climb straight up where they are and ignore the takeoff lat/lon.
            t.add(here_lon, here_lat, _altitude(it, halt, t), "takeoff")
        elif cmd in _WAYPOINT_LIKE:
            alt = _altitude(it, halt, t)
            if it.alt == 0.0:
                t.note(f"item {it.seq}: altitude 0 read as 0 m (ArduCopter would hold altitude)")
            if cmd == _SPLINE:
                t.note("spline waypoints read as straight legs")
            if cmd in _LOITERS and math.isfinite(it.radius) and it.radius != 0.0:
                t.note(f"item {it.seq}: loiter radius {abs(it.radius):g} m not modelled")
            if _given(it):
                t.add(it.lon, it.lat, alt, f"wp {it.seq}")
            else:
                t.add(here_lon, here_lat, alt, f"wp {it.seq}")
        elif cmd == _LAND:
            # ArduCopter flies to a given landing point at the current altitude, then descends;
            # the item's own altitude is not used.
            if _given(it):
                _check_frame(it)
                t.add(it.lon, it.lat, here_alt, "to land")
            t.add(t.lon[-1], t.lat[-1], 0.0, "land")
            landed = True
        else:  # RTL: home at the current altitude, then down
            t.add(hlon, hlat, here_alt, "rtl")
            t.add(hlon, hlat, 0.0, "land")
            landed = True
    return t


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
        index = _wpl_int(f[0], "index", n)
        if index != seq:
            raise _Bad(f"line {n}: index {index}, expected {seq} (rows must be in order)")
        _wpl_int(f[1], "current", n)
        frame = _wpl_int(f[2], "frame", n)
        command = _wpl_int(f[3], "command", n)
        p = [_wpl_float(s, f"field {k + 5}", n) for k, s in enumerate(f[4:11])]
        _wpl_int(f[11], "autocontinue", n)
        if seq == 0:
            home = (p[5], p[4], p[6])  # lon, lat, alt AMSL; its command/frame do not matter
        else:
            items.append(_Item(seq, frame, command, p[2], p[4], p[5], p[6]))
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
        items.append(_Item(seq, frame, command, p[2], p[4], p[5], p[6]))
    return _fly((hlon, hlat, halt), items), (hlon, hlat)


# --- GeoJSON -----------------------------------------------------------------------------

_GEOMETRIES = {"Point", "MultiPoint", "Polygon", "MultiPolygon"}  # ignored beside the line


def _line_strings(obj, out: list) -> None:
    """Append the coordinates of every LineString in a GeoJSON object to ``out``."""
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
            _line_strings(obj["geometry"], out)
    elif kind == "GeometryCollection":
        geometries = obj.get("geometries")
        if not isinstance(geometries, list):
            raise _Bad('GeometryCollection has no "geometries" list')
        for g in geometries:
            _line_strings(g, out)
    elif kind == "LineString":
        out.append(obj.get("coordinates"))
    elif kind == "MultiLineString":
        raise _Bad("MultiLineString is not supported (expected one LineString)")
    elif kind not in _GEOMETRIES:
        hint = " (a QGroundControl plan? name it .plan)" if obj.get("fileType") == "Plan" else ""
        raise _Bad(f"not GeoJSON (type {str(kind)[:30]!r}){hint}")


def _vertices(coords: list[tuple[float, float, float]], track: _Track) -> None:
    """Add (lon, lat, alt) vertices labelled ``v 0``, ``v 1``...; at least one is needed."""
    if not coords:
        raise _Bad("the LineString has no coordinates: the mission has no position")
    for i, (lon, lat, alt) in enumerate(coords):
        track.add(lon, lat, alt, f"v {i}")


def _read_geojson(text: str) -> tuple[_Track, tuple[float, float]]:
    lines: list = []
    _line_strings(_json(text), lines)
    if len(lines) != 1:
        raise _Bad(f"{len(lines)} LineStrings found (expected exactly one)")
    raw = lines[0]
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
    if any(not math.isnan(c[2]) for c in coords):
        # RFC 7946 altitudes are ellipsoidal heights; mission files (ours included) put the
        # flight altitude above home there.
        t.note("GeoJSON altitudes read as metres above home")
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
    strings = [el for el in root.iter() if _kml_name(el.tag) == "LineString"]
    if not strings:
        raise _Bad("no LineString found")
    line = strings[0]
    t = _Track()
    if len(strings) > 1:
        t.note(f"{len(strings)} LineStrings in the file: only the first is read")
    found = [c for c in line if _kml_name(c.tag) == "coordinates"]
    if not found:
        raise _Bad("the first LineString has no <coordinates>")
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
    if mode != "relativeToGround" and any(not math.isnan(c[2]) for c in coords):
        t.note(f"altitudeMode {mode[:30]}: altitudes taken as relative (flat ground)")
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
        raise _Bad(f"cannot read the file ({e.strerror or type(e).__name__})") from None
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
    )
