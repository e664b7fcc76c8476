"""Mission files, written with the standard library and atomically.

Every format holds the same flight (:meth:`Mission.flight`): takeoff at the start to the
cruise altitude, the waypoints, then the end action (land at the goal, return to launch, or
nothing). One altitude reference in all four files (:attr:`Mission.frame`): metres above
mean sea level (``amsl``, over a terrain: the terrain's datum, stated in the files), or
metres above the takeoff point (``home``; without a terrain, flat ground assumed).
Coordinates are written at full double precision (``repr``).

* QGC WPL 110 (``.waypoints``): tab-separated; row 0 is home (frame 0, its altitude AMSL:
  the ground at home over a terrain, else 0, unknown), then MAV_CMD_NAV_TAKEOFF (22),
  MAV_CMD_DO_CHANGE_SPEED (178) when a speed is set, MAV_CMD_NAV_WAYPOINT (16) per waypoint
  after the start, and MAV_CMD_NAV_LAND (21) at the goal (its altitude: the goal's ground)
  or MAV_CMD_NAV_RETURN_TO_LAUNCH (20); positions in frame 0 (MAV_FRAME_GLOBAL, AMSL) or 3
  (MAV_FRAME_GLOBAL_RELATIVE_ALT).
* QGroundControl ``.plan`` (JSON, mission version 2): the same items as SimpleItems, with
  QGC's altitude mode 2 (absolute) or 1 (relative); ``plannedHomePosition`` is the start,
  at home's AMSL altitude; the geofence holds the grid's outline as an inclusion polygon
  and each no-fly zone as an exclusion polygon.
* GeoJSON (RFC 7946): one LineString of the flown positions ``[lon, lat, alt]``; since RFC
  7946 reads a third coordinate as height above the ellipsoid, the properties say what it
  is here (``altitude_reference``, and ``altitude_datum`` for AMSL).
* KML 2.2: the same LineString, ``altitudeMode`` absolute (AMSL) or relativeToGround (with
  flat ground: above the takeoff point), and the reference in the description.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from xml.sax.saxutils import escape

from ..attribution import OSM
from ..io import atomic_write_text
from ..values import json_value
from .mavlink import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LAND,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_MISSION,
)
from .read import HOME_FROM_SPOTS
from .waypoints import ALTITUDE_AMSL, ALTITUDE_REFERENCE, Mission

__all__ = [
    "write_geojson",
    "write_kml",
    "write_qgc_plan",
    "write_wpl",
    "write_mission_files",
    "mission_items",
    "ATTRIBUTION",
]

ATTRIBUTION = f"Map data {OSM} 1.0"


def mission_items(m: Mission) -> list[tuple[int, int, list]]:
    """``(command, frame, [p1..p7])`` for every item after home, as WPL and .plan write them.

    p5, p6, p7 are latitude, longitude and altitude for the NAV commands; a NaN p4 (yaw)
    means "keep the current heading".
    """
    lat0, lon0 = float(m.lat[0]), float(m.lon[0])
    rel = FRAME_GLOBAL if m.frame == "amsl" else FRAME_GLOBAL_RELATIVE_ALT
    alts = m.altitudes() + m.offset_m
    items = [(CMD_NAV_TAKEOFF, rel, [0.0, 0.0, 0.0, math.nan, lat0, lon0, float(alts[0])])]
    if m.speed_m_s is not None:
        # p1 = 1: ground speed; p3 = -1: leave the throttle as it is.
        items.append((CMD_DO_CHANGE_SPEED, FRAME_MISSION, [1.0, m.speed_m_s, -1.0, 0, 0, 0, 0]))
    for lo, la, a in zip(m.lon[1:], m.lat[1:], alts[1:], strict=True):
        items.append(
            (CMD_NAV_WAYPOINT, rel, [0.0, 0.0, 0.0, math.nan, float(la), float(lo), float(a)])
        )
    if m.end == "land":
        lat1, lon1 = float(m.lat[-1]), float(m.lon[-1])
        ground = m.land_m + m.offset_m
        items.append((CMD_NAV_LAND, rel, [0.0, 0.0, 0.0, math.nan, lat1, lon1, ground]))
    elif m.end == "rtl":
        items.append((CMD_NAV_RETURN_TO_LAUNCH, rel, [0.0] * 7))
    return items


def _reference(m: Mission) -> str:
    return ALTITUDE_AMSL if m.frame == "amsl" else ALTITUDE_REFERENCE


def _props(m: Mission) -> dict:
    out = {
        "name": m.name,
        "altitude_above_home_m": m.alt_m,  # (the coordinates may be AMSL: named so)
        "altitude_reference": _reference(m),
        "length_m": m.length_m,
        "waypoints": len(m.lon),
        "end": m.end,
        "speed_m_s": m.speed_m_s,
        "attribution": ATTRIBUTION,
    }
    if m.home_amsl_m is not None:
        out.update(home_amsl_m=m.home_amsl_m, land_above_home_m=m.land_m, altitude_datum=m.datum)
    elif m.home_assumed_m is not None:
        # no terrain: the home elevation the plan's check took against the map's spot
        # heights, which the readers take as the file's home altitude
        out.update(home_amsl_m=m.home_assumed_m, home_amsl_from=HOME_FROM_SPOTS)
    for k, v in m.properties.items():
        out[k] = json_value(v)
    return out


def _amsl_over_terrain(m: Mission) -> Mission:
    """``m`` in frame ``amsl`` when planned over a terrain. GeoJSON and KML are not flown
    by an autopilot, and their readers (GIS, Google Earth) place a height above the ground
    under each vertex (KML's relativeToGround) or above the ellipsoid, never above a take-off
    point: over a terrain they give AMSL heights, whatever frame the autopilot's files use."""
    from dataclasses import replace

    return m if m.home_amsl_m is None or m.frame == "amsl" else replace(m, frame="amsl")


def write_geojson(path, m: Mission) -> Path:
    m = _amsl_over_terrain(m)
    f = m.flight()
    alt = f.alt + m.offset_m
    coords = [[float(a), float(b), float(c)] for a, b, c in zip(f.lon, f.lat, alt, strict=True)]
    doc = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": _props(m),
                "geometry": {"type": "LineString", "coordinates": coords},
            }
        ],
    }
    return atomic_write_text(path, json.dumps(doc, indent=1) + "\n")


def write_kml(path, m: Mission) -> Path:
    m = _amsl_over_terrain(m)
    f = m.flight()
    coords = " ".join(
        f"{float(a)!r},{float(b)!r},{float(c)!r}"
        for a, b, c in zip(f.lon, f.lat, f.alt + m.offset_m, strict=True)
    )
    clearance = m.properties.get("clearance_m")
    shown = f", min clearance {clearance:.2f} m" if isinstance(clearance, float) else ""
    risk = m.properties.get("risk_cells")
    shown += f", risk {risk:.2f} cells" if isinstance(risk, float) else ""
    # every property as ExtendedData, so a reader gets the same fields as from the GeoJSON
    data = "".join(
        f'        <Data name="{escape(str(k))}"><value>{escape(json.dumps(v))}</value></Data>\n'
        for k, v in _props(m).items()
    )
    datum = f" ({m.datum})" if m.frame == "amsl" and m.datum else ""
    alts = m.altitudes()
    at = f"{m.alt_m!r} m" if m.wp_alt_m is None else f"{alts.min():.1f} to {alts.max():.1f} m"
    desc = escape(
        f"{len(m.lon)} waypoints, {m.length_m:.1f} m at {at} above home{shown}, "
        f"end {m.end}. Altitudes: {_reference(m)}{datum}. {ATTRIBUTION}"
    )
    mode = "absolute" if m.frame == "amsl" else "relativeToGround"
    text = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<kml xmlns="http://www.opengis.net/kml/2.2">\n'
        "  <Document>\n"
        f"    <name>{escape(m.name)}</name>\n"
        "    <Placemark>\n"
        f"      <name>{escape(m.name)}</name>\n"
        f"      <description>{desc}</description>\n"
        "      <ExtendedData>\n"
        f"{data}"
        "      </ExtendedData>\n"
        "      <LineString>\n"
        f"        <altitudeMode>{mode}</altitudeMode>\n"
        f"        <coordinates>{coords}</coordinates>\n"
        "      </LineString>\n"
        "    </Placemark>\n"
        "  </Document>\n"
        "</kml>\n"
    )
    return atomic_write_text(path, text)


def _fence(m: Mission) -> dict:
    polygons = []
    if m.fence:
        ring = [[float(la), float(lo)] for lo, la in m.fence]
        polygons.append({"inclusion": True, "polygon": ring, "version": 1})
    for zone in m.no_fly:
        for part in getattr(zone, "geoms", [zone]):
            # QGC fences are simple polygons: the exterior ring, not closed, as [lat, lon].
            ring = [[float(la), float(lo)] for lo, la in list(part.exterior.coords)[:-1]]
            polygons.append({"inclusion": False, "polygon": ring, "version": 1})
    return {"circles": [], "polygons": polygons, "version": 2}


def _home(m: Mission):
    """Home's altitude AMSL as the files give it: the ground at home, or the one assumed
    over spot heights (:attr:`~uavpath.mission.waypoints.Mission.home_alt_m`), else 0
    (unknown, as ground stations write it)."""
    return 0 if m.home_alt_m is None else m.home_alt_m


def write_qgc_plan(
    path, m: Mission, *, cruise_speed: float = 15.0, hover_speed: float = 5.0
) -> Path:
    items = []
    for i, (cmd, frame, params) in enumerate(mission_items(m)):
        item = {
            "autoContinue": True,
            "command": cmd,
            "doJumpId": i + 1,
            "frame": frame,
            "params": [json_value(float(p)) for p in params],
            "type": "SimpleItem",
        }
        if frame in (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL) and cmd != CMD_DO_CHANGE_SPEED:
            # QGC's altitude modes: 1 relative (frame 3), 2 absolute (frame 0)
            mode = 2 if frame == FRAME_GLOBAL else 1
            item.update({"AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": mode})
        items.append(item)
    speed = m.speed_m_s if m.speed_m_s is not None else cruise_speed
    doc = {
        "fileType": "Plan",
        "geoFence": _fence(m),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": speed,
            "firmwareType": 12,
            "globalPlanAltitudeMode": 2 if m.frame == "amsl" else 1,
            "hoverSpeed": min(hover_speed, speed),
            "items": items,
            "plannedHomePosition": [float(m.lat[0]), float(m.lon[0]), _home(m)],
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return atomic_write_text(path, json.dumps(doc, indent=4) + "\n")


def write_wpl(path, m: Mission) -> Path:
    def row(i, current, frame, cmd, params):
        ps = [0.0 if not math.isfinite(float(p)) else float(p) for p in params]
        return "\t".join([str(i), str(current), str(frame), str(cmd), *map(repr, ps), "1"])

    lines = ["QGC WPL 110"]
    home = [0.0, 0.0, 0.0, 0.0, float(m.lat[0]), float(m.lon[0]), float(_home(m))]
    lines.append(row(0, 1, FRAME_GLOBAL, CMD_NAV_WAYPOINT, home))
    for i, (cmd, frame, params) in enumerate(mission_items(m), start=1):
        lines.append(row(i, 0, frame, cmd, params))
    return atomic_write_text(path, "\n".join(lines) + "\n")


def write_mission_files(directory, stem: str, m: Mission) -> list[Path]:
    """Write ``stem.geojson``, ``stem.kml``, ``stem.plan`` and ``stem.waypoints``."""
    d = Path(directory)
    return [
        write_geojson(d / f"{stem}.geojson", m),
        write_kml(d / f"{stem}.kml", m),
        write_qgc_plan(d / f"{stem}.plan", m),
        write_wpl(d / f"{stem}.waypoints", m),
    ]
