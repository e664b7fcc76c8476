"""Cost layers from OpenStreetMap ground risk: tag rules -> a cost factor per cell.

A risk model is a list of rules, each an OSM tag match, a cost factor (>= 1) and a buffer in
metres. The features of an OSM file that match a rule (ways as lines, closed ways and
multipolygon relations as areas, nodes as points) are put on the grid by the same
conservative rule as the buildings (:func:`uavpath.world.raster.rasterize`): a cell gets a
rule's factor when any point of its square is within the buffer of a matching feature
(:func:`risk_layer`).
Overlapping rules combine by maximum; a cell no rule touches keeps factor 1.

The preset ``urban`` (``uavpath/data/risk/urban.toml``) is illustrative, not a regulatory
risk model: it shows how a SORA-style ground-risk preference (avoid roads, crowds, schools
and hospitals; prefer water and rail corridors) becomes a least-cost path.

File format (TOML)::

    [[rules]]
    match = "highway=primary|secondary"   # "key=value", "key=v1|v2", or "key" (any but "no")
    factor = 10                           # >= 1, at most MAX_FACTOR
    buffer_m = 8                          # >= 0, at most MAX_BUFFER_M; default 0
"""

from __future__ import annotations

import math
import numbers
import tomllib
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import osmium
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon

from ..errors import MapError, ParameterError
from .mapoptions import MAX_WEIGHT
from .raster import rasterize

__all__ = [
    "RiskRule",
    "RiskModel",
    "PRESETS",
    "MAX_FACTOR",
    "MAX_BUFFER_M",
    "load_risk",
    "read_features",
    "risk_layer",
    "weighted",
]

#: Presets shipped in the package (``uavpath/data/risk/NAME.toml``).
PRESETS = ("urban",)
#: Largest cost factor a rule may give (a step then costs at most this many times its length).
MAX_FACTOR = 1e6
#: Largest buffer, metres. Every cell square is tested against every feature edge within
#: the buffer, so the work grows with its square: 500 m took a minute on the sample city.
MAX_BUFFER_M = 100.0
#: Largest risk file read, bytes (a rules file is a few hundred bytes; /dev/zero is not one).
MAX_FILE_BYTES = 1 << 20
#: Keys whose closed ways are still lines (a closed residential street around a block is a
#: loop of road, not an area of road), unless tagged ``area=yes``.
LINEAR_KEYS = frozenset({"highway", "railway", "waterway", "barrier", "power", "aerialway"})


@dataclass(frozen=True)
class RiskRule:
    """One tag rule: features with ``key`` (and one of ``values``, when given) cost ``factor``
    times as much to fly over, within ``buffer_m`` metres of them."""

    key: str
    values: frozenset[str] | None
    factor: float
    buffer_m: float = 0.0

    def matches(self, tags) -> bool:
        v = tags.get(self.key)
        if v is None or v == "no":
            return False
        return self.values is None or v in self.values

    @property
    def label(self) -> str:
        vals = "" if self.values is None else "=" + "|".join(sorted(self.values))
        return f"{self.key}{vals}"


@dataclass(frozen=True)
class RiskModel:
    """The rules of a preset or file, in file order."""

    name: str
    rules: tuple[RiskRule, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(sorted({r.key for r in self.rules}))


def _number(entry: dict, key: str, default, lo: float, hi: float, where: str) -> float:
    v = entry.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ParameterError(f"{where}: {key} must be a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise ParameterError(f"{where}: {key} must be in [{lo:g}, {hi:g}], got {v!r}")
    return float(v)


def _rule(entry, where: str) -> RiskRule:
    if not isinstance(entry, dict):
        raise ParameterError(f"{where}: a rule must be a table with match and factor")
    unknown = set(entry) - {"match", "factor", "buffer_m"}
    if unknown:
        raise ParameterError(
            f"{where}: unknown key {sorted(unknown)[0]!r} (a rule has match, factor, buffer_m)"
        )
    match = entry.get("match")
    if not isinstance(match, str) or not match.strip():
        raise ParameterError(f"{where}: match must be 'key=value', 'key=v1|v2' or 'key'")
    key, eq, vals = match.strip().partition("=")
    key = key.strip()
    values = None
    if eq and vals.strip() != "*":
        values = frozenset(v.strip() for v in vals.split("|"))
    bad = not key or any(c in key for c in "|= ") or not key.isprintable()
    if bad or (values is not None and (not values or "" in values)):
        raise ParameterError(
            f"{where}: match {match!r} is not 'key=value', 'key=v1|v2', 'key=*' or 'key'"
        )
    factor = _number(entry, "factor", None, 1.0, MAX_FACTOR, where)
    buffer_m = _number(entry, "buffer_m", 0.0, 0.0, MAX_BUFFER_M, where)
    return RiskRule(key, values, factor, buffer_m)


def load_risk(spec: str | Path) -> RiskModel:
    """A risk model: a preset name (``urban``) or the path of a TOML file of rules.

    Raises
    ------
    ParameterError
        An unknown preset, a missing or malformed file, or a bad rule; one line naming it.
    """
    text = str(spec)
    if text in PRESETS:
        src = resources.files("uavpath").joinpath("data", "risk", f"{text}.toml")
        name, data = text, src.read_text(encoding="utf-8")
    else:
        path = Path(text)
        if not text.strip():
            raise ParameterError("risk is empty: give a preset name or a .toml file")
        if path.suffix.lower() != ".toml" and not path.exists():
            raise ParameterError(
                f"risk {text!r}: not a preset ({', '.join(PRESETS)}) nor a .toml file"
            )
        if path.exists() and not path.is_file():
            raise ParameterError(f"risk file is not a regular file: {path}")
        if path.is_file() and path.stat().st_size > MAX_FILE_BYTES:
            raise ParameterError(f"risk file {path} is over {MAX_FILE_BYTES} bytes: not rules")
        try:
            data = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ParameterError(f"risk file not found: {path}") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ParameterError(f"cannot read risk file {path}: {e}") from None
        name = str(path)
    try:
        doc = tomllib.loads(data)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"risk file {name} is not valid TOML: {e}") from None
    rules = doc.get("rules")
    unknown = set(doc) - {"rules"}
    if unknown:
        raise ParameterError(f"risk file {name}: unknown key {sorted(unknown)[0]!r}")
    if not isinstance(rules, list) or not rules:
        raise ParameterError(f"risk file {name} has no [[rules]]")
    return RiskModel(
        name, tuple(_rule(r, f"risk file {name}, rule {i + 1}") for i, r in enumerate(rules))
    )


def _area_geometry(area) -> Polygon | MultiPolygon | None:
    polys = []
    for outer in area.outer_rings():
        shell = [(n.lon, n.lat) for n in outer]
        holes = [[(n.lon, n.lat) for n in inner] for inner in area.inner_rings(outer)]
        p = Polygon(shell, holes)
        if not p.is_valid:
            p = shapely.make_valid(p)
        polys += [g for g in getattr(p, "geoms", [p]) if isinstance(g, Polygon) and not g.is_empty]
    if not polys:
        return None
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def _linear(tags) -> bool:
    """A way of :data:`LINEAR_KEYS` without ``area=yes``: a line even when closed."""
    return any(k in tags for k in LINEAR_KEYS) and tags.get("area") != "yes"


def read_features(path: str | Path, model: RiskModel) -> list[list]:
    """The features of an OSM file matching each rule of ``model``, lon/lat geometries.

    Returns one list per rule (in rule order). Ways are lines, closed ways and multipolygon
    relations areas (except closed ways of :data:`LINEAR_KEYS` without ``area=yes``, which
    stay lines), nodes points. Only objects with a rule key are read (filtered in pyosmium).

    Raises
    ------
    MapError
        The file cannot be read as OSM data.
    """
    out: list[list] = [[] for _ in model.rules]

    def add(tags, geom):
        for i, rule in enumerate(model.rules):
            if rule.matches(tags):
                out[i].append(geom)

    try:
        fp = (
            osmium.FileProcessor(str(path))
            .with_locations()
            .with_areas(osmium.filter.KeyFilter(*model.keys))
            .with_filter(osmium.filter.KeyFilter(*model.keys))
        )
        for obj in fp:
            tags = obj.tags
            if obj.is_node():
                if obj.location.valid():
                    add(tags, Point(obj.location.lon, obj.location.lat))
            elif obj.is_way():
                pts = [(n.lon, n.lat) for n in obj.nodes if n.location.valid()]
                if len(pts) < 2:
                    continue
                closed = obj.is_closed() and len(pts) >= 4
                if closed and not _linear(tags):
                    continue  # its area comes from the assembler
                add(tags, LineString(pts))
            elif obj.is_area():
                if obj.from_way() and _linear(tags):
                    continue  # kept as a line above
                geom = _area_geometry(obj)
                if geom is not None:
                    add(tags, geom)
    except RuntimeError as e:
        raise MapError(f"cannot read the risk features of {path}: {e}") from None
    return out


def risk_layer(path: str | Path, model: RiskModel, geo, width: int, height: int) -> np.ndarray:
    """The cost layer of ``model`` on a grid: float64 (height, width), 1 where no rule
    applies, else the largest factor of the rules whose buffered features touch the cell.

    The buildings' conservative rule with the buffer as margin
    (:func:`uavpath.world.raster.rasterize`, the same code): a cell gets a rule's factor
    when any point of its square lies within ``buffer_m`` of a matching feature (measured
    exactly in the grid's metric CRS, the buffer scaled up by the projection's largest scale
    factor over the box). Features are cut into their polygonal parts and their edges
    (:func:`_pieces`) first: a road crosses the map, and the rasterizer tests the cells of
    each piece's box, so a long line would make it test a large part of the grid. (An STR
    tree of the pieces queried with every cell square gave the same layer in twice the
    time: 20 s against 9 s on the dense city.)
    """
    cost = np.ones((height, width), dtype=np.float64)
    for rule, geoms in zip(model.rules, read_features(path, model), strict=True):
        if not geoms and rule.factor > 1.0 and model.name not in PRESETS:
            warnings.warn(
                f"risk rule {rule.label} matches no feature of {Path(path).name}",
                stacklevel=3,
            )
        if not geoms or rule.factor <= 1.0:
            continue
        areas, edges = _pieces(np.asarray(geoms, dtype=object))
        # a square is within the buffer of a feature when it meets one of its areas or is
        # within the buffer of one of its edges
        for part, buffer_m in ((areas, 0.0), (edges, rule.buffer_m)):
            if len(part):
                r = rasterize(part, geo, width, height, rule="conservative", margin_m=buffer_m)
                mask = r.cover if r.within is None else (r.cover | r.within)
                np.maximum(cost, np.where(mask, rule.factor, 1.0), out=cost)
    return cost


def _pieces(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Features as (polygons, segments): the polygonal parts, and every edge of every line
    and polygon boundary as its own 2-point line (a point as itself)."""
    parts = shapely.get_parts(geoms)
    kind = shapely.get_type_id(parts)
    areas = parts[kind == shapely.GeometryType.POLYGON]
    points = parts[kind == shapely.GeometryType.POINT]
    lines = np.concatenate(
        [parts[kind == shapely.GeometryType.LINESTRING], shapely.get_rings(areas)]
    )
    coords, index = shapely.get_coordinates(lines, return_index=True)
    same = index[1:] == index[:-1]  # consecutive vertices of one line make a segment
    seg = np.stack([coords[:-1][same], coords[1:][same]], axis=1)
    edges = shapely.linestrings(seg) if len(seg) else np.empty(0, dtype=object)
    return areas, np.concatenate([edges, points])


def weighted(cost: np.ndarray, weight: float) -> np.ndarray:
    """``1 + weight (cost - 1)``: the trade-off between length (``weight`` 0: every factor
    1, the shortest path) and risk (large ``weight``)."""
    if (
        isinstance(weight, bool)
        or not isinstance(weight, numbers.Real)
        or not (math.isfinite(weight) and 0 <= weight <= MAX_WEIGHT)
    ):
        raise ParameterError(
            f"risk_weight must be a finite number in [0, {MAX_WEIGHT:g}], got {weight!r}"
        )
    return 1.0 + float(weight) * (np.asarray(cost, dtype=np.float64) - 1.0)
