"""Mission files, written with the standard library and atomically.

* GeoJSON: a FeatureCollection with one LineString of [lon, lat, alt] (RFC 7946 order).
* KML 2.2: a Placemark LineString, ``altitudeMode`` relativeToGround, "lon,lat,alt" tuples.
* QGroundControl ``.plan`` (JSON, mission version 2): one SimpleItem per waypoint with
  MAV_CMD_NAV_WAYPOINT (16), frame MAV_FRAME_GLOBAL_RELATIVE_ALT (3), params
  [0, 0, 0, null, lat, lon, alt]; ``plannedHomePosition`` is the start at altitude 0.
* ``QGC WPL 110`` (``.waypoints``): tab-separated; line 0 is home (frame 0, current 1), then
  the waypoints with frame 3 and command 16.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from xml.sax.saxutils import escape

from ..io import atomic_write_text
from .waypoints import Mission

__all__ = [
    "write_geojson",
    "write_kml",
    "write_qgc_plan",
    "write_wpl",
    "write_mission_files",
    "ATTRIBUTION",
]

ATTRIBUTION = "Map data (c) OpenStreetMap contributors, ODbL 1.0"
CMD_NAV_WAYPOINT = 16
FRAME_GLOBAL = 0
FRAME_GLOBAL_RELATIVE_ALT = 3


def _props(m: Mission) -> dict:
    out = {
        "name": m.name,
        "altitude_m": m.alt_m,
        "length_m": m.length_m,
        "waypoints": len(m.lon),
        "attribution": ATTRIBUTION,
    }
    for k, v in m.properties.items():
        out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
    return out


def write_geojson(path, m: Mission) -> Path:
    coords = [[float(lo), float(la), m.alt_m] for lo, la in zip(m.lon, m.lat, strict=True)]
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
    coords = " ".join(f"{lo:.8f},{la:.8f},{m.alt_m:g}" for lo, la in zip(m.lon, m.lat, strict=True))
    desc = escape(f"{len(m.lon)} waypoints, {m.length_m:.1f} m at {m.alt_m:g} m. {ATTRIBUTION}")
    text = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<kml xmlns="http://www.opengis.net/kml/2.2">\n'
        "  <Document>\n"
        f"    <name>{escape(m.name)}</name>\n"
        "    <Placemark>\n"
        f"      <name>{escape(m.name)}</name>\n"
        f"      <description>{desc}</description>\n"
        "      <LineString>\n"
        "        <altitudeMode>relativeToGround</altitudeMode>\n"
        f"        <coordinates>{coords}</coordinates>\n"
        "      </LineString>\n"
        "    </Placemark>\n"
        "  </Document>\n"
        "</kml>\n"
    )
    return atomic_write_text(path, text)


def write_qgc_plan(
    path, m: Mission, *, cruise_speed: float = 15.0, hover_speed: float = 5.0
) -> Path:
    items = []
    for i, (lo, la) in enumerate(zip(m.lon, m.lat, strict=True)):
        items.append(
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": m.alt_m,
                "AltitudeMode": 1,
                "autoContinue": True,
                "command": CMD_NAV_WAYPOINT,
                "doJumpId": i + 1,
                "frame": FRAME_GLOBAL_RELATIVE_ALT,
                "params": [0, 0, 0, None, float(la), float(lo), m.alt_m],
                "type": "SimpleItem",
            }
        )
    doc = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": cruise_speed,
            "firmwareType": 12,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": hover_speed,
            "items": items,
            "plannedHomePosition": [float(m.lat[0]), float(m.lon[0]), 0],
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return atomic_write_text(path, json.dumps(doc, indent=4) + "\n")


def write_wpl(path, m: Mission) -> Path:
    lines = ["QGC WPL 110"]
    row = "{}\t{}\t{}\t{}\t0\t0\t0\t0\t{:.8f}\t{:.8f}\t{:.3f}\t1"
    lines.append(row.format(0, 1, FRAME_GLOBAL, CMD_NAV_WAYPOINT, m.lat[0], m.lon[0], 0.0))
    for i, (lo, la) in enumerate(zip(m.lon, m.lat, strict=True)):
        lines.append(
            row.format(i + 1, 0, FRAME_GLOBAL_RELATIVE_ALT, CMD_NAV_WAYPOINT, la, lo, m.alt_m)
        )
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
