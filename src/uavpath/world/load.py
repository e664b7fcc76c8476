"""``load_map``: any supported file -> :class:`~uavpath.world.grid.Grid`."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import shape

from ..errors import MapError, ParameterError
from ..units import parse_length
from .georef import GeoRef, make_georef, pad_deg
from .grid import DeferredClearance, Grid
from .mapoptions import MAX_MARGIN_M, MapOptions, check_file, cost_layers
from .morphology import inflate, inflate_squares
from .movingai import read_map
from .obstacles import BUILDING, NO_FLY, Obstacles
from .osm import read_osm
from .raster import RULES, Raster, rasterize
from .resources import check_memory

if TYPE_CHECKING:
    from .envelope import Envelope
    from .terrain import Terrain

__all__ = [
    "load_map",
    "load_obstacles",
    "blocking_at_altitude",
    "check_map_options",
    "map_kind",
    "sample_city",
    "check_mapped",
    "UnmappedError",
    "UnmappedWarning",
    "UNMAPPED",
    "OSM_SUFFIXES",
    "DEFAULT_MARGIN",
    "DEFAULT_CELL",
]

#: Safety margin of OSM grids when none is given: metres from the footprint edge.
DEFAULT_MARGIN = "5m"
#: A header box whose grid exceeds this many cells while the file's buildings fill less than
#: :data:`SPARSE_FRACTION` of it is refused unless a bbox is given: a 1 KB file whose header
#: says half a degree by one (11,488 x 11,552 cells at 5 m, one building) took 268 s and
#: 6.3 GB to plan by ADE before this rule, over a map that is nearly all empty header box.
SPARSE_CELLS = 10_000_000
#: See :data:`SPARSE_CELLS`: the share of the header box the buildings' own box covers.
SPARSE_FRACTION = 0.01

#: Cell size of OSM grids when none is given: square cells in the box's UTM zone.
DEFAULT_CELL = "5m"

OSM_SUFFIXES = (".osm", ".osm.bz2", ".osm.gz", ".osm.pbf", ".pbf")


#: What the area beyond a map's data holds, as ``plan`` and ``check`` take it: ``unknown``
#: (the default: a mission that flies there is refused) or ``empty`` (the user knows it
#: holds no building).
UNMAPPED = ("unknown", "empty")


class UnmappedError(MapError):
    """A flight leaves the part of the map where buildings are known (see :func:`check_mapped`)."""


class UnmappedWarning(UserWarning):
    """A grid reaches beyond its map's data: its cells there are free for want of data."""


def sample_city() -> Path:
    """Path of the bundled sample city (Karhula, Kotka; (c) OpenStreetMap contributors, ODbL)."""
    return Path(__file__).resolve().parent.parent / "data" / "kotka.osm.pbf"


#: No-fly zone edges are straight in lon/lat (RFC 7946); they are cut into pieces of at most
#: this many degrees (about 11 m of latitude) so that they stay where they are once projected.
NO_FLY_SEGMENT_DEG = 1e-4


def _buildings(buildings) -> Obstacles:
    """OSM :class:`~uavpath.world.osm.Building` records as obstacles (heights NaN: unknown)."""
    return Obstacles(
        np.array([b.polygon for b in buildings], dtype=object),
        [b.osm_id for b in buildings],
        [BUILDING] * len(buildings),
        [np.nan if b.height_m is None else b.height_m for b in buildings],
    )


def _with_zones(obstacles: Obstacles, zones) -> Obstacles:
    """``obstacles`` and then the no-fly ``zones`` of :func:`_read_no_fly`, numbered after the
    zones already there (a saved grid keeps those it was built with)."""
    before = obstacles.count(NO_FLY)
    return Obstacles.concat(
        obstacles,
        Obstacles(
            np.array([z for _, z in zones], dtype=object),
            [f"no-fly {i + before}" for i, _ in zones],
            [NO_FLY] * len(zones),
            [np.nan] * len(zones),
        ),
    )


def _zone_pad_m(margin, geo) -> float:
    """How far off the map (metres) a no-fly zone can still reach a cell: the margin (a
    margin in cells taken at the larger cell side), plus 100 m."""
    value, unit = _margin(margin, geo)
    return (value if unit == "m" else value * max(geo.cell_size_m)) + 100.0


def _json_type(value) -> str:
    """What a parsed JSON value is, in JSON's words (``array``, not ``list``)."""
    if isinstance(value, dict):
        return "object"
    if isinstance(value, list):
        return "array"
    if isinstance(value, str):
        return "string"
    if isinstance(value, bool):
        return "boolean"
    return "null" if value is None else "number"


def _zone_geometries(doc) -> list[dict]:
    """The geometry objects of a GeoJSON document (a FeatureCollection, a Feature or a bare
    geometry), in order; a ValueError saying in GeoJSON's words what is not there."""
    if not isinstance(doc, dict):
        raise ValueError(
            f"the top level is a JSON {_json_type(doc)}: a no-fly file holds one GeoJSON "
            "object (a FeatureCollection, a Feature or a Polygon)"
        )
    if doc.get("type") == "FeatureCollection":
        if "features" not in doc:
            raise ValueError("the FeatureCollection has no features array")
        feats = doc["features"]
        if not isinstance(feats, list):
            raise ValueError(f"its features must be an array, not a JSON {_json_type(feats)}")
    else:
        feats = [doc]
    out = []
    for i, f in enumerate(feats, start=1):
        if not isinstance(f, dict):
            raise ValueError(f"feature {i} is not a JSON object (a JSON {_json_type(f)})")
        if f.get("type") == "Feature":
            f = f.get("geometry")
            if f is None:  # RFC 7946 allows it ("unlocated"), but it is no zone
                raise ValueError(f"feature {i} has no geometry (null)")
            if not isinstance(f, dict):
                raise ValueError(f"feature {i}'s geometry is not a JSON object")
        out.append(f)
    return out


#: How deep a zone's positions are nested: a polygon is rings of positions.
_ZONE_DEPTH = {"Polygon": 2, "MultiPolygon": 3}


def _zone_shape(geometry: dict, i: int):
    """A GeoJSON geometry object as a shapely polygon (feature ``i``, for the message).

    Only Polygon and MultiPolygon are zones; their positions must be arrays of two or three
    JSON numbers (``"26.9"`` or ``true`` is not a coordinate). NaN and out-of-range
    positions are refused by the caller, with their zone.
    """
    kind = geometry.get("type")
    if kind not in _ZONE_DEPTH:
        what = f"is a {kind}" if isinstance(kind, str) else "has no geometry type"
        raise ValueError(f"feature {i} {what}: no-fly zones must be Polygon or MultiPolygon")
    if "coordinates" not in geometry:
        raise ValueError(f"feature {i}: no coordinates (a {kind})")
    _check_positions(geometry["coordinates"], _ZONE_DEPTH[kind], f"feature {i}", kind)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")  # NaN positions: refused later, with their zone
            return shape(geometry)
    except ValueError as e:  # shapely's: a ring of too few positions
        raise ValueError(f"feature {i}: {str(e).strip() or 'not a ' + kind}") from None
    except Exception as e:  # GEOS on nonsense coordinates
        raise ValueError(f"feature {i}: not a valid {kind} ({type(e).__name__})") from None


def _check_positions(value, depth: int, where: str, kind: str) -> None:
    """``value`` is ``depth`` levels of arrays around positions of 2 or 3 JSON numbers."""
    if not isinstance(value, list):
        raise ValueError(
            f"{where}: the coordinates of a {kind} are arrays of [lon, lat] positions, "
            f"found a JSON {_json_type(value)}"
        )
    if depth:
        for v in value:
            _check_positions(v, depth - 1, where, kind)
        return
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not (numbers and len(value) in (2, 3)):
        raise ValueError(
            f"{where}: position {json.dumps(value)[:60]} is not [lon, lat] (or [lon, lat, "
            "height]) in JSON numbers"
        )


def _read_no_fly(path, box=None, pad_m: float = 5000.0) -> list[tuple[int, object]]:
    """No-fly polygons of a GeoJSON file as ``(number in the file from 1, lon/lat polygon)``.

    Each zone is repaired (``make_valid``, polygonal parts kept), cut to the map ``box`` grown
    by ``pad_m`` metres (nothing beyond can reach a cell or a leg on the map; a zone wholly
    beyond is left out with a warning) and densified so that its edges, straight in lon/lat,
    survive projection. Positions must be finite lon [-180, 180] / lat [-90, 90].
    """
    path = Path(path)  # its existence was checked with the options (MapOptions.no_fly)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        why = getattr(e, "strerror", None) or str(e).strip().splitlines()[0][:200]
        raise MapError(f"cannot read no-fly GeoJSON {path}: {why or type(e).__name__}") from None
    try:
        geoms = [_zone_shape(g, i) for i, g in enumerate(_zone_geometries(json.loads(text)), 1)]
    except (ValueError, RecursionError) as e:  # json's (too deep: recursion), and ours
        raise MapError(
            f"cannot read no-fly GeoJSON {path}: {str(e).splitlines()[0][:200]}"
        ) from None
    out = []
    far = []
    clip = None
    if box is not None:
        plon, plat = pad_deg(box, pad_m)
        clip = (box[0] - plon, max(-90.0, box[1] - plat), box[2] + plon, min(90.0, box[3] + plat))
    for i, g in enumerate(geoms, start=1):
        xy = shapely.get_coordinates(g)
        if not len(xy):
            raise MapError(f"{path}: no-fly zone {i} is empty")
        if not (
            np.isfinite(xy).all()
            and (np.abs(xy[:, 0]) <= 180).all()
            and (np.abs(xy[:, 1]) <= 90).all()
        ):
            raise MapError(
                f"{path}: no-fly zone {i} has a position that is not a finite lon in "
                "[-180, 180], lat in [-90, 90] (GeoJSON order is lon, lat)"
            )
        g = shapely.make_valid(g)
        parts = [p for p in shapely.get_parts(g) if p.geom_type in ("Polygon", "MultiPolygon")]
        g = shapely.union_all(parts) if parts else None
        if g is None or g.is_empty or g.area == 0:
            raise MapError(f"{path}: no-fly zone {i} encloses no area")
        if clip is not None:
            g = shapely.clip_by_rect(g, *clip)
            if g.is_empty or g.area == 0:
                far.append(i)
                continue
        out.append((i, shapely.segmentize(g, NO_FLY_SEGMENT_DEG)))
    if far:
        warnings.warn(
            f"no-fly zone{'s' if len(far) > 1 else ''} {', '.join(map(str, far[:5]))} of "
            f"{path.name} lie{'' if len(far) > 1 else 's'} off the map and "
            f"{'are' if len(far) > 1 else 'is'} ignored",
            stacklevel=3,
        )
    return out


def _data_box(data) -> tuple[float, float, float, float] | None:
    """Where an OSM file has data: its header box, else the extent of its buildings (W, S, E,
    N degrees); None when it has neither."""
    if data.header_bbox is not None:
        return tuple(float(v) for v in data.header_bbox)
    if data.buildings:
        return tuple(float(v) for v in shapely.total_bounds([b.polygon for b in data.buildings]))
    return None


def _refuse_sparse(path: Path, box, data, width: int, height: int) -> None:
    """Refuse a header box of more than :data:`SPARSE_CELLS` cells that the file's buildings
    fill less than :data:`SPARSE_FRACTION` of: the grid would be mostly a box nobody meant
    (a planner's start and goal sit at the paper's positions in it), and slow to build and
    search. The user names the part to plan over with a bbox."""
    if width * height <= SPARSE_CELLS:
        return
    area = (box[2] - box[0]) * (box[3] - box[1])
    if data.buildings:
        w, s, e, n = (float(v) for v in shapely.total_bounds([b.polygon for b in data.buildings]))
        filled = max(e - w, 0.0) * max(n - s, 0.0)
        one = len(data.buildings) == 1
        where = (
            f"its {len(data.buildings)} building{'' if one else 's'} lie{'s' if one else ''} "
            f"in {w:.5f},{s:.5f},{e:.5f},{n:.5f}"
        )
    else:
        filled, where = 0.0, "it holds no building"
    if filled >= SPARSE_FRACTION * area:
        return
    raise MapError(
        f"the header box of {path.name} ({','.join(f'{v:g}' for v in box)}) makes a grid of "
        f"{width} x {height} cells, but {where}, under {SPARSE_FRACTION:.0%} of it: give a "
        "bbox (W,S,E,N) of the part to plan over"
    )


def check_mapped(flight, box, source: str) -> None:
    """Refuse a flight that leaves the part of the map where buildings are known.

    Beyond the box of the map's data buildings are unknown, not absent: a clearance measured
    there would pass for want of data. Every flown position must lie inside ``box`` (legs
    between positions inside it stay inside: the box is convex). ``plan`` (before a mission
    is written) and ``check`` apply this one rule.

    A leg inside the box keeps the margin from every building the file holds; within the
    margin of the box's edge, a building wholly beyond it is not in the file (an extract
    holds the buildings that reach into its box, as osmium's default strategy and Overpass
    give them, but none wholly outside).

    Parameters
    ----------
    flight : FlightPath
        The positions flown (lon/lat degrees, WGS 84), as :func:`uavpath.mission.read.read_mission`
        or :meth:`uavpath.mission.waypoints.Mission.flight` give them.
    box : (W, S, E, N)
        Where the map has data, degrees (:attr:`~uavpath.world.grid.Grid.data_bbox`).
    source : str
        The map's name, for the message.

    Raises
    ------
    UnmappedError
        Naming the first position outside, its label, how many are outside, and the box.
    """
    lon, lat = np.asarray(flight.lon, float), np.asarray(flight.lat, float)
    w, s, e, n = box
    out = ~((lon >= w) & (lon <= e) & (lat >= s) & (lat <= n))
    if not out.any():
        return
    k = int(np.argmax(out))
    labels = getattr(flight, "labels", None) or ()
    label = f" ({labels[k]})" if k < len(labels) and labels[k] else ""
    others = int(out.sum()) - 1
    raise UnmappedError(
        f"position {k}{label} at {lon[k]:.6f},{lat[k]:.6f}"
        + (f" and {others} more" if others else "")
        + f" of the mission lie{'' if others else 's'} outside the map box "
        f"{','.join(f'{v:.5f}' for v in box)} of {source}: buildings there are unknown"
    )


def load_map(path: str | Path | None = None, options: MapOptions | None = None, **kw) -> Grid:
    """Load a map file as a safe occupancy grid.

    Every option is a field of :class:`~uavpath.world.mapoptions.MapOptions` (its docstring
    says what each does), given as ``options`` or as keywords, not both. Every option
    defaults to None, "not given", and is resolved for the kind of file: an option that
    cannot apply to it is refused (a ``ParameterError`` naming the option), never dropped.

    Parameters
    ----------
    path : str or Path, optional
        ``.osm``, ``.osm.bz2``, ``.osm.gz``, ``.osm.pbf``, a Moving AI ``.map``, or a grid saved
        as ``.npz``. Default: the bundled sample city.
    options : MapOptions, optional
    **kw
        The fields of :class:`~uavpath.world.mapoptions.MapOptions`: ``bbox``, ``cell``,
        ``margin``, ``raster``, ``altitude``, ``clearance``, ``default_height``, ``no_fly``,
        ``risk``, ``cost_raster``, ``cost_scale``, ``cost_nodata``, ``risk_weight``.

    Returns
    -------
    Grid

    Raises
    ------
    MapError, ParameterError
        Missing or corrupt file, a box outside the data, bad sizes, an option that does not
        apply to the file.
    ResourceError
        A grid that would not fit in the memory available.
    """
    opts = _options(options, kw)
    path = Path(path) if path is not None else sample_city()
    check_file(path, "map file")
    kind, costs = _resolve(path, opts)
    if kind == "map":
        size = path.stat().st_size  # a .map holds at least one byte per cell
        check_memory(size, f"the grid of {path.name} (up to {size:,} cells)", "use a smaller map")
        grid = _from_array(read_map(path), GeoRef("none", 1.0), opts.margin, {"source": str(path)})
    elif kind == "npz":
        grid = _from_npz(path, opts.margin, opts.no_fly, opts.raster)
    else:
        grid = _from_osm(path, opts)
    return _with_costs(grid, path, **costs) if costs else grid


def _options(options: MapOptions | None, kw: dict) -> MapOptions:
    if options is not None and kw:
        raise ParameterError(
            f"give the map options as options or as keywords, not both ({', '.join(kw)})",
            param=next(iter(kw)),
        )
    if options is not None:
        if not isinstance(options, MapOptions):
            raise ParameterError(
                f"options must be MapOptions, got {type(options).__name__}", param="options"
            )
        return options
    return MapOptions.from_mapping(kw)


def _resolve(path: Path | None, opts: MapOptions) -> tuple[str, dict]:
    """The kind of map and its cost inputs (a risk file read once), ``opts`` checked for it."""
    from .risk import load_risk

    kind = map_kind(path)
    opts.check(kind, path.name if path is not None else "the sample city")
    out: dict = {}
    if opts.risk is not None:
        try:  # a bad preset or file is refused before any work
            out["risk"] = load_risk(opts.risk)
        except ParameterError as e:
            raise ParameterError(str(e), param="risk") from None
    if opts.cost_raster is not None:
        out["cost_raster"] = (opts.cost_raster, opts.cost_scale, opts.cost_nodata)
    if opts.risk_weight is not None:
        out["risk_weight"] = opts.risk_weight
    return kind, out


def _with_costs(grid: Grid, path, risk=None, cost_raster=None, risk_weight=None) -> Grid:
    """``grid`` with the cost layer of ``risk`` and ``cost_raster`` (combined by maximum),
    weighted by ``risk_weight``."""
    from .risk import risk_layer, weighted

    if (risk is not None or cost_raster is not None) and grid.georef.kind == "none":
        raise ParameterError("a cost layer needs a georeferenced grid")
    meta = dict(grid.meta)
    layers = []
    if risk is not None:
        layers.append(risk_layer(path, risk, grid.georef, grid.width, grid.height))
        meta["risk"] = risk.name
    if cost_raster is not None:
        from .costraster import cost_from_raster

        src, scale, nodata = cost_raster
        scale = 1.0 if scale is None else float(scale)
        layers.append(cost_from_raster(src, grid.georef, grid.shape, scale=scale, nodata=nodata))
        meta["cost_raster"], meta["cost_scale"] = str(src), scale
    if layers and grid.cost is not None:  # a saved grid's layer: combined, as the others
        layers.insert(0, grid.cost)
    base = np.maximum.reduce(layers) if layers else grid.cost
    if base is None:
        give = " or ".join(cost_layers(map_kind(path)))
        raise ParameterError(
            f"risk_weight needs a cost layer: {Path(path).name} has none (give {give})",
            param="risk_weight",
        )
    weight = 1.0 if risk_weight is None else risk_weight
    total = grid.cost_weight * weight if not layers else weight
    cost = weighted(base, weight)
    return grid.replace(meta=meta, risk_weight=total).with_cost(cost)


def map_kind(path: str | Path | None) -> str:
    """``"osm"``, ``"map"`` (Moving AI) or ``"npz"`` (a saved grid), from the file name.

    Raises
    ------
    MapError
        Any other suffix.
    """
    name = Path(path).name.lower() if path is not None else ".osm.pbf"
    if name.endswith(".map"):
        return "map"
    if name.endswith(".npz"):
        return "npz"
    if name.endswith(OSM_SUFFIXES):
        return "osm"
    raise MapError(
        f"unsupported map file {path}: use .osm, .osm.bz2, .osm.gz, .osm.pbf, .map or .npz"
    )


def check_map_options(
    path: str | Path | None = None, options: MapOptions | None = None, **kw
) -> str:
    """Check :func:`load_map`'s options against the kind of map, without reading the map.

    Parameters are those of :func:`load_map`. Refused: any value out of its range (see
    :class:`~uavpath.world.mapoptions.MapOptions`), an option that cannot apply to the file
    (``bbox``, ``cell``, ``altitude``, ``clearance``, ``default_height`` on a ``.npz`` or
    ``.map``; ``no_fly``, ``raster`` and ``cost_raster`` on a ``.map``; ``risk`` on either),
    a risk file whose rules are bad. Warned about (a ``UserWarning``): a clearance or default
    height without an altitude, which has no effect.

    Returns
    -------
    str
        The kind of map (:func:`map_kind`).

    Raises
    ------
    ParameterError
        The message starts with the option's name, and ``param`` is it.
    """
    return _resolve(Path(path) if path is not None else None, _options(options, kw))[0]


def _saved_margin(g: Grid):
    """The margin ``g`` was built with, as :func:`load_map` takes it (``"5.0m"``, or a bare
    number of cells), so that re-rasterizing its footprints gives the same occupancy."""
    if g.clearance_unit == "m" and g.margin_m is not None:
        return f"{g.margin_m!r}m"
    return float(g.margin_cells)


def _from_npz(path: Path, margin, no_fly, raster) -> Grid:
    """A saved grid, re-rasterized from its footprints when a margin, a raster rule or
    no-fly zones are given (with its own margin unless another is given). Its cost layer,
    if any, is kept (the cells stay the same)."""
    g = Grid.load(path)
    if margin is None and no_fly is None and (raster is None or raster == g.raster):
        return g
    new = _rebuilt_npz(g, path, margin, no_fly, raster)
    given = {"margin": margin, "no_fly": no_fly, "raster": raster}
    new = new.replace(
        options=g.options.replace(**{k: v for k, v in given.items() if v}), spots=g.spots
    )
    return new if g.cost is None else new.with_cost(g.cost)


def _rebuilt_npz(g: Grid, path: Path, margin, no_fly, raster) -> Grid:
    vectors = g.obstacles is not None and g.georef.kind != "none"
    if not vectors:
        if no_fly is not None:
            why = "it has no georeference" if g.georef.kind == "none" else "no footprints"
            raise ParameterError(
                f"no_fly cannot be added to {path.name}: {why} (it is a raster grid); build "
                "the grid from the OSM file with the no-fly zones",
                param="no_fly",
            )
        if raster is not None:
            raise ParameterError(
                f"raster does not apply to {path.name}: it holds no footprints", param="raster"
            )
        return _from_array(g.buildings, g.georef, margin, g.meta, g.data_bbox, g.options)
    check_memory(
        g.width * g.height,
        f"re-rasterizing the {g.width} x {g.height} grid of {path.name}",
        "use a smaller grid",
    )
    rule = raster or (g.raster if g.raster in RULES else RULES[0])
    margin = _saved_margin(g) if margin is None else margin
    obstacles, meta = g.obstacles, dict(g.meta)
    if no_fly is not None:
        zones = _read_no_fly(no_fly, g.georef.bbox, pad_m=_zone_pad_m(margin, g.georef))
        obstacles = _with_zones(obstacles, zones)
        meta["no_fly_zones"] = int(meta.get("no_fly_zones", 0)) + len(zones)
    return _from_vectors(
        obstacles, g.georef, g.width, g.height, margin, rule, meta, g.data_bbox, g.options
    )


def _margin(margin, geo: GeoRef) -> tuple[float, str]:
    """Margin -> (value, unit) with unit "m" (from the footprint edge) or "cells"; its range
    was checked with the options (:class:`MapOptions`), or it is a saved grid's own."""
    return parse_length(margin, what="margin", allow=("m", "cells"))


def _from_array(
    blocked: np.ndarray, geo: GeoRef, margin, meta, data_bbox=None, options=None
) -> Grid:
    """A raster obstacle layer with a margin (no vectors: cells count as whole squares)."""
    value, unit = _margin(0 if margin is None else margin, geo)
    options = MapOptions() if options is None else options
    if unit == "cells":
        occ, clr = inflate(blocked, value)
        n = int(blocked.any())
        return Grid(
            occ, blocked, clr, geo, value, n, "cells", dict(meta), data_bbox=data_bbox,
            options=options,
        )  # fmt: skip
    sampling = geo.sampling_m
    occ = blocked | inflate_squares(blocked, value, sampling)
    clr = DeferredClearance(sampling)
    return Grid(
        occ,
        blocked,  # Grid keeps its own copy
        clr,
        geo,
        value / min(sampling),
        int(blocked.any()),
        "m",
        dict(meta),
        margin_m=value,
        data_bbox=data_bbox,
        options=options,
    )


def _spread(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.zeros(len(mask), dtype=bool)
    out[mask] = values
    return out


def blocking_at_altitude(obstacles: Obstacles, options: MapOptions) -> np.ndarray:
    """Which obstacles block the grid: every no-fly zone; a building unless a flight altitude
    over flat ground is set and its height (known, or the default height) is below
    altitude - clearance.

    ``options`` are the grid's (:attr:`~uavpath.world.grid.Grid.options`). Over a terrain
    every building is on the grid: which ones a flight clears depends on the ground under it
    and on its start (:func:`~uavpath.world.envelope.fly_at`). Returns a bool array, one per
    obstacle."""
    keep = np.ones(len(obstacles), dtype=bool)
    altitude = options.altitude
    if altitude is None or options.terrain is not None:
        return keep
    h = np.asarray(obstacles.heights, float)
    if options.default_height is not None:
        h = np.where(np.isnan(h), options.default_height, h)
    low = h < altitude - (options.clearance or 0.0)  # NaN: False, an obstacle
    is_building = np.array([k == BUILDING for k in obstacles.kinds], dtype=bool)
    return keep & ~(low & is_building)


def _from_vectors(
    obstacles: Obstacles,
    geo,
    width,
    height,
    margin,
    rule,
    meta,
    data_bbox=None,
    options=None,
    *,
    within: bool = True,
    raster: Raster | None = None,
) -> Grid:
    """Vector obstacles -> a grid, with the margin in metres or in cells; ``data_bbox`` is
    where the map has data (:attr:`~uavpath.world.grid.Grid.data_bbox`).

    ``obstacles`` holds every footprint; those below the flight altitude (``options``) are
    kept for the mission check (a takeoff climbs past them) but are not put on the grid.
    With ``within=False`` the margin is not rasterized: the occupancy is the footprints'
    cells only, for a caller that lays the margin itself (over a terrain, the envelope's
    roofs within the margin give it, by the same rule). ``raster``: the footprints' cells
    found already (:func:`~uavpath.world.envelope.envelope_and_cover`, from the roofs'
    pass), what ``rasterize`` of the blocking obstacles would give.
    """
    options = MapOptions() if options is None else options
    value, unit = _margin(DEFAULT_MARGIN if margin is None else margin, geo)
    metric = unit == "m"
    blocking = blocking_at_altitude(obstacles, options)
    if raster is not None and blocking.all():  # a cover of every obstacle
        r = raster
    else:
        r = rasterize(
            obstacles.geoms[blocking],
            geo,
            width,
            height,
            rule=rule,
            margin_m=value if metric and within else 0,
        )
    r = r._replace(touched=_spread(r.touched, blocking), on_grid=_spread(r.on_grid, blocking))
    sampling = geo.sampling_m
    meta = dict(meta)
    is_building = np.array([k == BUILDING for k in obstacles.kinds], dtype=bool)
    meta["raster"] = rule
    meta["buildings_on_grid"] = int((r.touched & is_building).sum())
    lost = np.nonzero(r.on_grid & ~r.touched & is_building)[0]
    meta["footprints_lost"] = int(len(lost))
    if metric:
        occ = r.cover if r.within is None else (r.cover | r.within)
        clr = DeferredClearance(sampling)  # of r.cover, the grid's buildings
        mcells, margin_m = value / min(sampling), value
    else:
        occ, clr = inflate(r.cover, value)
        mcells, margin_m = value, None
    grid = Grid(
        occ,
        r.cover,
        clr,
        geo,
        mcells,
        int(r.touched.sum()),
        unit,
        meta,
        margin_m=margin_m,
        raster=rule,
        obstacles=obstacles,
        data_bbox=data_bbox,
        options=options,
    )
    if len(lost):
        ids = ", ".join(obstacles.ids[i] for i in lost[:3])
        warnings.warn(
            f"{len(lost)} footprints on the map cover no cell centre and are not on the grid "
            f"(raster rule 'centre'), e.g. {ids}; the 'conservative' rule keeps every footprint"
            if rule == "centre"
            else f"{len(lost)} footprints on the map meet no cell under the raster rule "
            f"{rule!r} and are not on the grid, e.g. {ids}",
            stacklevel=3,
        )
    return grid


def _from_osm(path: Path, opts: MapOptions) -> Grid:
    # the values were checked when opts was made
    margin, no_fly, altitude = opts.margin, opts.no_fly, opts.altitude
    rule = opts.raster or RULES[0]
    clearance = 0.0 if opts.clearance is None else opts.clearance
    cell = DEFAULT_CELL if opts.cell is None else opts.cell
    cell_value, cell_unit = parse_length(cell, what="cell", allow=("deg", "m"))
    data = read_osm(path)
    kept = list(data.buildings)
    data_box = _data_box(data)
    if opts.bbox is not None:
        box = opts.bbox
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
        if data_box is not None and (
            # 1e-6 deg (0.1 m) of slack: header boxes are stored to 1e-7 deg
            min(box[0] - data_box[0], box[1] - data_box[1]) < -1e-6
            or max(box[2] - data_box[2], box[3] - data_box[3]) > 1e-6
        ):
            warnings.warn(
                f"bbox {','.join(f'{v:g}' for v in box)} reaches beyond the data of {path.name} "
                f"({','.join(f'{v:.5f}' for v in data_box)}): buildings there are unknown and "
                "that part of the grid is free",
                UnmappedWarning,
                stacklevel=3,
            )
    elif data_box is not None:
        box = data_box
    else:
        raise MapError(f"{path.name} has no header box and no buildings: give a bbox")
    geo, width, height = make_georef(box, cell_value, cell_unit)
    if opts.bbox is None and data.header_bbox is not None:
        _refuse_sparse(path, box, data, width, height)
    check_memory(
        width * height,
        f"a grid of {width} x {height} cells",
        "use a larger cell or a smaller box",
    )
    pad_m = _zone_pad_m(DEFAULT_MARGIN if margin is None else margin, geo)
    zones = _read_no_fly(no_fly, box, pad_m=pad_m) if no_fly else []
    obstacles = _with_zones(_buildings(kept), zones)
    meta = {
        "source": str(path),
        "buildings_in_file": len(data.buildings),
        "no_fly_zones": len(zones),
        "altitude_m": altitude,
        "clearance_m": clearance,
        "default_height_m": opts.default_height,
    }
    if opts.terrain is not None:
        meta["ceiling_m"] = opts.ceiling_m
    meta["obstacle_buildings"] = int(
        (
            blocking_at_altitude(obstacles, opts)
            & np.array([k == BUILDING for k in obstacles.kinds], dtype=bool)
        ).sum()
    )
    over = None
    if opts.terrain is not None:
        over = _terrain_for(obstacles, geo, (height, width), margin, opts, data.spots)
    grid = _from_vectors(
        obstacles, geo, width, height, margin, rule, meta, data_box, opts,
        within=opts.terrain is None,  # over a terrain the envelope lays the margin
        # the conservative cover of every obstacle (over a terrain all of them block) comes
        # with the roofs, from the same pairs
        raster=over[2] if over is not None and rule == "conservative" else None,
    )  # fmt: skip
    if data.spots:
        grid = grid.replace(spots=data.spots)
    if over is not None:
        grid = _over_terrain(grid, opts, over[0], over[1])
    if grid.n_buildings == 0:
        why = (
            f" is an obstacle at {altitude:g} m" if altitude is not None and data.buildings else ""
        )
        box_s = ",".join(f"{v:.6f}" for v in box)
        warnings.warn(f"no building in the box {box_s}{why}: the grid is all free", stacklevel=2)
    return grid


def _terrain_for(
    obstacles: Obstacles,
    geo: GeoRef,
    shape: tuple[int, int],
    margin,
    opts: MapOptions,
    spots=(),
) -> tuple[Terrain, Envelope, Raster]:
    """The terrain of ``opts`` read under every cell of the grid ``geo``, ``shape`` and the
    footprints within the margin of them (raised to the map's ``spots`` that stand above it,
    :meth:`~uavpath.world.terrain.Terrain.with_spots`), the grid's flight envelope, and the cover of
    every obstacle (see :func:`~uavpath.world.envelope.envelope_and_cover`); the terrain's
    filled voids are told of by :func:`_over_terrain`, after the grid's own warnings."""
    from .envelope import envelope_and_cover, reach
    from .terrain import grid_lonlat_box, read_terrain

    # metres: MapOptions refuses a margin in cells over a terrain
    value = _margin(DEFAULT_MARGIN if margin is None else margin, geo)[0]
    terrain = read_terrain(
        opts.terrain,
        bbox=reach(obstacles, grid_lonlat_box(geo, shape), value),
        voids=opts.terrain_voids or "unknown",
    ).with_spots(spots)
    envelope, cover = envelope_and_cover(
        terrain,
        obstacles,
        geo,
        shape,
        margin_m=value,
        clearance_m=opts.clearance or 0.0,
        ceiling_m=opts.ceiling_m,
        default_height_m=opts.default_height,
    )
    return terrain, envelope, cover


def _over_terrain(grid: Grid, opts: MapOptions, terrain: Terrain, envelope: Envelope) -> Grid:
    """``grid`` with its terrain and flight envelope (:func:`_terrain_for`)."""
    if terrain.voids_filled:
        lon, lat = terrain.void_lonlat[0]
        what = (
            f"{terrain.voids_filled} void sample{'s' if terrain.voids_filled > 1 else ''} of "
            f"the terrain under the map (e.g. at {lon:.5f},{lat:.5f})"
        )
        if opts.terrain_voids == "fill":
            why = f"{what} filled from the highest valid neighbours and trusted"
        else:  # unknown ground: the cells over it closed (none when only a building's is)
            cells = int(envelope.unknown.sum())
            why = (
                f"{what}: the ground there is unknown, and the {cells:,} "
                f"cell{'' if cells == 1 else 's'} over it {'is' if cells == 1 else 'are'} "
                "closed; --terrain-voids fill trusts heights filled from the highest valid "
                "neighbours"
            )
        warnings.warn(why, stacklevel=3)
    if opts.terrain_voids != "fill" and grid.obstacles is not None:
        from .envelope import standing_on_unknown_ground

        if on_voids := standing_on_unknown_ground(terrain, grid.obstacles):
            warnings.warn(on_voids, stacklevel=3)
    if terrain.raised_by:
        from .terrain import spots_raised_message

        warnings.warn(spots_raised_message(terrain, "the grid"), stacklevel=3)
    meta = dict(grid.meta, terrain=list(terrain.sources), terrain_datum=terrain.datum)
    meta["terrain_voids_filled"] = terrain.voids_filled
    meta["terrain_voids"] = opts.terrain_voids or "unknown"
    meta["terrain_unknown_cells"] = int(envelope.unknown.sum())
    meta["terrain_spots_raised"] = len(terrain.raised_by)
    # every cell within the margin of a footprint or zone (the conservative rule's
    # occupancy: raster.highest's pairs are rasterize's) or over unknown ground, until a
    # flight's own (fly_at, fly_band)
    occupied = envelope.closed_to_ground()
    grid = grid.replace(terrain=terrain, envelope=envelope, meta=meta, occupied=occupied)
    if opts.agl is not None:
        from .envelope import fly_band

        grid = fly_band(grid)
    return grid


def load_obstacles(
    path=None, *, no_fly=None, near=None, unmapped: str = "unknown", spots: list | None = None
) -> tuple[Obstacles, str, str]:
    """Every building footprint of a map (and no-fly zones) for checking a mission.

    Parameters
    ----------
    path : str or Path, optional
        An OSM file or an ``.npz`` grid saved with its footprints (default: the bundled
        sample city).
    no_fly : path, optional
        GeoJSON no-fly polygons added to the obstacles.
    near : FlightPath, optional
        The flight to check: the CRS is the UTM zone of its centre, and a flight that leaves
        the map's data is refused (:func:`check_mapped`: buildings beyond it are unknown, so
        a check there would pass for want of data).
    unmapped : {"unknown", "empty"}
        ``empty``: the area beyond the data is known to hold no building, and a flight may
        leave the data.
    spots : list, optional
        Filled with the map's spot heights (:class:`~uavpath.world.osm.Spot`), read with
        its footprints.

    Returns
    -------
    obstacles, crs, source
        Every building (heights as tagged, whatever the altitude), then the no-fly zones; the
        metric CRS for measuring; the map's file name.

    Raises
    ------
    UnmappedError
        The flight leaves the data (``unmapped="unknown"``).
    MapError
        A missing or unreadable map, one without footprints.
    """
    from .georef import utm_crs_for

    if unmapped not in UNMAPPED:
        raise ParameterError(f"unmapped must be one of {', '.join(UNMAPPED)}, got {unmapped!r}")
    path = Path(path) if path is not None else sample_city()
    name = path.name.lower()
    check_file(path, "map file")
    if name.endswith(".npz"):
        g = Grid.load(path)
        if g.obstacles is None:
            raise MapError(
                f"{path} holds no footprints (a raster grid): check against the OSM file"
            )
        # Its footprints and the no-fly zones it was built with; where its file had data
        # (a grid saved by an older uavpath: its own box).
        buildings = g.obstacles
        box = g.data_bbox or g.georef.bbox
        found = g.spots
    elif name.endswith(OSM_SUFFIXES):
        data = read_osm(path)
        buildings = _buildings(data.buildings)
        box = _data_box(data)
        found = data.spots
    else:
        raise MapError(f"cannot check against {path}: use an OSM file or a saved .npz grid")
    if box is None or buildings.count(BUILDING) == 0:
        raise MapError(f"{path} holds no building footprint: nothing to check the mission against")
    if spots is not None:
        spots.extend(found)
    # The check's margin is at most MAX_MARGIN_M: zones further off the map cannot matter.
    if no_fly is not None:
        MapOptions(no_fly=no_fly).check("osm", path.name)  # the file exists, is a file
    zones = _read_no_fly(no_fly, box, pad_m=MAX_MARGIN_M + 100.0) if no_fly else []
    obstacles = _with_zones(buildings, zones)
    if near is not None and len(near.lon):
        if unmapped == "unknown":
            check_mapped(near, box, path.name)
        lon, lat = np.asarray(near.lon, float), np.asarray(near.lat, float)
        crs = utm_crs_for(float(np.mean(lon)), float(np.mean(lat))).to_string()
    else:
        w, s, e, n = box
        crs = utm_crs_for(0.5 * (w + e), 0.5 * (s + n)).to_string()
    return obstacles, crs, path.name
