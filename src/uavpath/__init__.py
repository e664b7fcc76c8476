"""uavpath: offline UAV path planning over real cities.

OpenStreetMap buildings -> a safe occupancy grid -> A*, DE or the ADE hybrid of
Ghambari et al. -> missions a ground station loads.

The planners and result types are imported on first use (``uavpath.plan`` loads numba), so
that map-only work such as ``uavpath grid`` starts quickly.
"""

from .errors import MapError, ParameterError, UavpathError
from .world.grid import GeoRef, Grid
from .world.load import load_map, sample_city

__version__ = "0.1.0"

_LAZY = {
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
