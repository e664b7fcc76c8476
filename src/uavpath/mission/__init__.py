"""Path -> mission: waypoints (lon, lat, alt) and the files ground stations load."""

from .formats import write_geojson, write_kml, write_mission_files, write_qgc_plan, write_wpl
from .waypoints import DEFAULT_ALTITUDE_M, Mission, make_mission, smooth_path, turn_points

__all__ = [
    "Mission",
    "make_mission",
    "smooth_path",
    "turn_points",
    "DEFAULT_ALTITUDE_M",
    "write_geojson",
    "write_kml",
    "write_qgc_plan",
    "write_wpl",
    "write_mission_files",
]
