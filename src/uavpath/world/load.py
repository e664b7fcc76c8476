"""``load_map``: any supported file -> :class:`~uavpath.world.grid.Grid`."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import shape

from ..errors import MapError, ParameterError
from .grid import GeoRef, Grid, inflate, make_georef, parse_length, rasterize
from .movingai import read_map
from .osm import read_osm

__all__ = ["load_map", "sample_city", "OSM_SUFFIXES"]

OSM_SUFFIXES = (".osm", ".osm.bz2", ".osm.gz", ".osm.pbf", ".pbf")


def sample_city() -> Path:
    """Path of the bundled sample city (Karhula, Kotka; (c) OpenStreetMap contributors, ODbL)."""
    return Path(__file__).resolve().parent.parent / "data" / "kotka.osm.pbf"


def _parse_bbox(bbox) -> tuple[float, float, float, float]:
    if isinstance(bbox, str):
        parts = bbox.split(",")
    else:
        parts = list(bbox)
    try:
        w, s, e, n = (float(p) for p in parts)
    except (TypeError, ValueError):
        raise ParameterError(f"bbox must be W,S,E,N in degrees, got {bbox!r}") from None
    if not (-180 <= w <= 180 and -180 <= e <= 180 and -90 <= s <= 90 and -90 <= n <= 90):
        raise ParameterError(f"bbox {bbox!r} is outside lon [-180, 180] / lat [-90, 90]")
    if not (w < e and s < n):
        raise ParameterError(f"bbox {bbox!r} is inverted or empty: need W < E and S < N")
    return w, s, e, n


def _read_no_fly(path) -> list:
    path = Path(path)
    if not path.is_file():
        raise MapError(f"no-fly file not found: {path}")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        feats = doc["features"] if doc.get("type") == "FeatureCollection" else [doc]
        geoms = [shape(f["geometry"] if f.get("type") == "Feature" else f) for f in feats]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise MapError(f"cannot read no-fly GeoJSON {path}: {e}") from None
    polys = [g for g in geoms if g.geom_type in ("Polygon", "MultiPolygon")]
    if len(polys) != len(geoms):
        raise MapError(f"{path}: no-fly zones must be Polygon or MultiPolygon features")
    return polys


def load_map(
    path: str | Path | None = None,
    *,
    bbox=None,
    cell="5m",
    margin=None,
    altitude: float | None = None,
    clearance: float = 0.0,
    default_height: float | None = None,
    no_fly=None,
) -> Grid:
    """Load a map file as a safe occupancy grid.

    Parameters
    ----------
    path : str or Path, optional
        ``.osm``, ``.osm.bz2``, ``.osm.gz``, ``.osm.pbf``, a Moving AI ``.map``, or a grid saved
        as ``.npz``. Default: the bundled sample city.
    bbox : "W,S,E,N" or 4 floats, optional
        Lon/lat box (degrees) for OSM files. Default: the file's header box, else the extent
        of its buildings.
    cell : str or float
        OSM files only. ``"5m"`` (square cells in the UTM zone of the box centre) or
        ``"1e-4deg"`` (the paper's degree grid). A bare number means metres.
    margin : str or float, optional
        Safety margin, Euclidean: ``"1"`` or ``1`` cells, ``"5m"`` metres. Default 1 cell for
        OSM files (the paper's 1 unit), 0 for ``.map`` and ``.npz`` (their occupancy is taken
        as it is; a margin given explicitly is applied to their obstacle layer).
    altitude : float, optional
        Flight altitude, metres. With it, a building is an obstacle only when its known height
        is >= ``altitude - clearance``; a building of unknown height stays an obstacle unless
        ``default_height`` is given, which then stands in for its height.
    clearance : float
        Vertical clearance over roofs, metres (with ``altitude``).
    default_height : float, optional
        Height assumed for buildings without ``height`` or ``building:levels`` tags, metres.
    no_fly : path, optional
        GeoJSON (lon/lat) Polygon/MultiPolygon features added as obstacles (with the margin).

    Returns
    -------
    Grid

    Raises
    ------
    MapError, ParameterError
        Missing or corrupt file, a box outside the data, bad sizes.
    """
    path = Path(path) if path is not None else sample_city()
    name = path.name.lower()
    if not path.exists():
        raise MapError(f"map file not found: {path}")
    if name.endswith(".map"):
        return _from_array(read_map(path), GeoRef("none", 1.0), margin, {"source": str(path)})
    if name.endswith(".npz"):
        g = Grid.load(path)
        if margin is None:
            return g
        return _from_array(g.buildings, g.georef, margin, g.meta)
    if not name.endswith(OSM_SUFFIXES):
        raise MapError(f"unsupported map file {path}: use .osm, .osm.bz2, .osm.pbf, .map or .npz")
    return _from_osm(path, bbox, cell, margin, altitude, clearance, default_height, no_fly)


def _margin_cells(margin, geo: GeoRef) -> tuple[float, tuple[float, float], str]:
    """Margin -> (value, EDT sampling (row, col), unit of the clearance field)."""
    value, unit = parse_length(1 if margin is None else margin, what="margin", allow=("m", "cells"))
    if value < 0:
        raise ParameterError(f"margin must be >= 0, got {margin!r}")
    if unit == "cells":
        return value, (1.0, 1.0), "cells"
    sx, sy = geo.cell_size_m
    return value, (sy, sx), "m"


def _from_array(blocked: np.ndarray, geo: GeoRef, margin, meta) -> Grid:
    value, sampling, unit = _margin_cells(0 if margin is None else margin, geo)
    occ, clr = inflate(blocked, value, sampling)
    mcells = value if unit == "cells" else value / min(sampling)
    return Grid(occ, blocked.copy(), clr, geo, mcells, int(blocked.any()), unit, dict(meta))


def _from_osm(path, bbox, cell, margin, altitude, clearance, default_height, no_fly) -> Grid:
    data = read_osm(path)
    cell_value, cell_unit = parse_length(cell, what="cell", allow=("deg", "m"))
    if not cell_value > 0:
        raise ParameterError(f"cell size must be > 0, got {cell!r}")
    polys = []
    for b in data.buildings:
        if altitude is not None:
            h = b.height_m if b.height_m is not None else default_height
            if h is not None and h < altitude - clearance:
                continue
        polys.append(b.polygon)
    extent = None
    if data.buildings:
        extent = tuple(shapely.total_bounds([b.polygon for b in data.buildings]))
    data_box = data.header_bbox or extent
    if bbox is not None:
        box = _parse_bbox(bbox)
        if data_box is not None and (
            box[0] >= data_box[2]
            or box[2] <= data_box[0]
            or box[1] >= data_box[3]
            or box[3] <= data_box[1]
        ):
            raise MapError(
                f"bbox {','.join(f'{v:g}' for v in box)} lies outside the data of {path.name} "
                f"({','.join(f'{v:.5f}' for v in data_box)})"
            )
    elif data_box is not None:
        box = data_box
    else:
        raise MapError(f"{path.name} has no header box and no buildings: give --bbox")
    if altitude is not None and not math.isfinite(altitude):
        raise ParameterError("altitude must be a finite number of metres")
    geo, width, height = make_georef(box, cell_value, cell_unit)
    nofly_polys = _read_no_fly(no_fly) if no_fly else []
    footprint, touched = rasterize(polys + nofly_polys, geo, width, height)
    value, sampling, unit = _margin_cells(margin, geo)
    occ, clr = inflate(footprint, value, sampling)
    mcells = value if unit == "cells" else value / min(sampling)
    meta = {
        "source": str(path),
        "buildings_in_file": len(data.buildings),
        "obstacle_buildings": len(polys),
        "no_fly_zones": len(nofly_polys),
        "altitude_m": altitude,
    }
    grid = Grid(occ, footprint, clr, geo, mcells, touched, unit, meta)
    if touched == 0:
        why = (
            f" is an obstacle at {altitude:g} m" if altitude is not None and data.buildings else ""
        )
        box_s = ",".join(f"{v:.6f}" for v in box)
        warnings.warn(f"no building in the box {box_s}{why}: the grid is all free", stacklevel=2)
    return grid
