"""uavpath: offline UAV path planning over real cities.

OpenStreetMap buildings -> a safe occupancy grid -> A*, DE or the ADE hybrid of
Ghambari et al. -> missions a ground station loads.

Everything but the errors is imported on first use (``uavpath.plan`` loads numba, the map
types numpy, scipy, shapely and pyproj), so that importing the package is instant: map-only
work such as ``uavpath grid`` starts quickly, and a Ctrl-C while the CLI loads its modules
meets the CLI's own handler (one line, exit 130) rather than an import's traceback.
"""

from .errors import MapError, ParameterError, UavpathError

__version__ = "0.1.0"

_LAZY = {
    "Grid": "world.grid",
    "GeoRef": "world.georef",
    "load_map": "world.load",
    "MapOptions": "world.mapoptions",
    "sample_city": "world.load",
    "plan": "planners",
    "plan_astar": "planners",
    "plan_de": "planners",
    "plan_ade": "planners",
    "Problem": "planners",
    "AStarOptions": "options",
    "DEOptions": "options",
    "ADEOptions": "options",
    "PlanResult": "result",
    "PlanStatus": "result",
}

__all__ = [
    "Grid",
    "GeoRef",
    "load_map",
    "sample_city",
    *_LAZY,
    "UavpathError",
    "MapError",
    "ParameterError",
    "__version__",
]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'uavpath' has no attribute {name!r}")
