"""uavpath: offline UAV path planning over real cities.

OpenStreetMap buildings -> a safe occupancy grid -> A*, DE or the ADE hybrid of
Ghambari et al. -> missions a ground station loads.
"""

from .errors import MapError, NoPathError, ParameterError, UavpathError
from .world.grid import GeoRef, Grid
from .world.load import load_map, sample_city

__version__ = "0.1.0"

__all__ = [
    "Grid",
    "GeoRef",
    "load_map",
    "sample_city",
    "UavpathError",
    "MapError",
    "ParameterError",
    "NoPathError",
    "__version__",
]
