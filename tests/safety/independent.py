"""An independent reference checker for missions flown over a real vector city.

Nothing here imports ``uavpath``: the footprints are read straight from the OSM file with
pyosmium, the mission straight from the ``.waypoints`` file with pymavlink, and the geometry
is done with shapely in a projected CRS (metres).  Tests use it to judge what uavpath writes.

Units: longitudes/latitudes in degrees (WGS84, EPSG:4326), altitudes in metres relative to
home, every distance, length, clearance and depth in metres of the projected CRS.

The check is two-dimensional: a building is an obstacle of unlimited height, and a vertical
leg (take-off climb, landing descent) is judged as the point it stands on.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import osmium
import shapely
from pymavlink import mavutil, mavwp
from pyproj import Transformer
from shapely.geometry.base import BaseGeometry

__all__ = [
    "DEPTH_STEP_M",
    "LEVEL_HEIGHT_M",
    "Footprint",
    "LegReport",
    "clearances",
    "read_footprints",
    "read_wpl_legs",
    "summary",
    "utm_crs",
]

#: Metres per storey when a building has ``building:levels`` but no usable ``height``.
LEVEL_HEIGHT_M = 3.0
#: Sampling step (m) along the part of a leg inside a footprint when measuring its depth.
DEPTH_STEP_M = 0.25

# MAVLink commands and frames this checker understands.
_CMD_NAV_WAYPOINT = 16
_CMD_NAV_RETURN_TO_LAUNCH = 20
_CMD_NAV_LAND = 21
_CMD_NAV_TAKEOFF = 22
_FRAME_GLOBAL_RELATIVE_ALT = 3


# --------------------------------------------------------------------------- footprints


@dataclass(frozen=True)
class Footprint:
    """One building area.

    osm_id : ``"w<id>"`` for a closed way, ``"r<id>"`` for a multipolygon relation or for a
        ``type=building`` relation whose outline carries no building tag, ``"n<id>"`` for a
        building node.
    polygon : shapely geometry in the projected CRS (metres), holes kept: a Polygon or
        MultiPolygon, a Point for a building node, lines and points for what is known of an
        outline cut by the extract.
    height_m : height in metres (``height`` tag, else ``building:levels`` x 3 m), or None.
    """

    osm_id: str
    polygon: BaseGeometry
    height_m: float | None


_NUMBER_M = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(?:m|metres?|meters?)?\s*$", re.IGNORECASE)


def _number(value: str | None) -> float | None:
    """A plain non-negative number, optionally followed by a metre unit, else None."""
    if value is None:
        return None
    m = _NUMBER_M.match(value)
    if m is None:
        return None
    x = float(m.group(1).replace(",", "."))
    return x if math.isfinite(x) else None


def _height_m(tags: dict[str, str]) -> float | None:
    """Height in metres from the ``height`` tag, else ``building:levels`` x 3 m, else None."""
    h = _number(tags.get("height"))
    if h is not None:
        return h
    levels = _number(tags.get("building:levels"))
    return None if levels is None else levels * LEVEL_HEIGHT_M


def _polygonal(geom: BaseGeometry) -> BaseGeometry | None:
    """Only the polygonal part of ``geom`` (after make_valid), or None when there is none."""
    return _polygonal_part(shapely.make_valid(geom))


def _polygonal_part(geom: BaseGeometry) -> BaseGeometry | None:
    """Only the polygonal part of the valid ``geom``, or None when there is none."""
    if geom.geom_type in ("Polygon", "MultiPolygon"):
        out = geom
    else:
        polys = [p for p in shapely.get_parts(geom) if p.geom_type in ("Polygon", "MultiPolygon")]
        if not polys:
            return None
        out = shapely.union_all(polys)
    if out.is_empty or out.area <= 0.0 or not out.is_valid:
        return None
    if out.geom_type == "MultiPolygon" and len(out.geoms) == 1:
        out = out.geoms[0]
    return out


def _is_building(tags) -> bool:
    """A ``building`` or ``building:part`` tag whose value is not ``no``."""
    return any(tags.get(k) not in (None, "no") for k in ("building", "building:part"))


class _Relations(osmium.SimpleHandler):
    """First pass: the ``type=building`` relations and the building multipolygons."""

    def __init__(self) -> None:
        super().__init__()
        #: type=building relation id -> ([(member type, ref, role)], tags)
        self.buildings: dict[int, tuple[list[tuple[str, int, str]], dict[str, str]]] = {}
        #: building multipolygon relation id -> (member way ids, tags)
        self.multipolygons: dict[int, tuple[list[int], dict[str, str]]] = {}

    def relation(self, r) -> None:
        tags = {t.k: t.v for t in r.tags}
        if tags.get("type") == "building":
            self.buildings[r.id] = ([(m.type, m.ref, m.role) for m in r.members], tags)
        elif tags.get("type") == "multipolygon" and _is_building(tags):
            self.multipolygons[r.id] = ([m.ref for m in r.members if m.type == "w"], tags)


class _BuildingAreas(osmium.SimpleHandler):
    """Collects (osm_id, WKB in lon/lat, tags) for every area tagged ``building`` or
    ``building:part`` != ``no`` and for the areas of ``wanted`` ids (``"w1"``, ``"r2"``: the
    members of ``type=building`` relations); the building nodes; and the node locations of
    building ways and of the ``wanted`` ways."""

    def __init__(self, wanted: set[str]) -> None:
        super().__init__()
        self.wanted = wanted
        self.wkb = osmium.geom.WKBFactory()
        self.found: list[tuple[str, str, dict[str, str]]] = []
        #: building nodes: id -> ((lon, lat), tags)
        self.nodes: dict[str, tuple[tuple[float, float], dict[str, str]]] = {}
        #: ways with the locations of their nodes (None where the extract lacks one)
        self.ways: dict[str, tuple[list[tuple[float, float] | None], dict[str, str]]] = {}

    def node(self, n) -> None:
        if _is_building(n.tags):
            self.nodes[f"n{n.id}"] = (
                (n.location.lon, n.location.lat),
                {t.k: t.v for t in n.tags},
            )

    def way(self, w) -> None:
        if not _is_building(w.tags) and f"w{w.id}" not in self.wanted:
            return
        locs = [(n.location.lon, n.location.lat) if n.location.valid() else None for n in w.nodes]
        self.ways[f"w{w.id}"] = (locs, {t.k: t.v for t in w.tags})

    def area(self, a) -> None:
        kind = "w" if a.from_way() else "r"
        osm_id = f"{kind}{a.orig_id()}"
        if not _is_building(a.tags) and osm_id not in self.wanted:
            return
        try:
            wkb = self.wkb.create_multipolygon(a)
        except RuntimeError:  # broken ring or missing node locations
            return
        self.found.append((osm_id, wkb, {t.k: t.v for t in a.tags}))


def read_footprints(osm_path: str | Path, crs: str) -> list[Footprint]:
    """Building footprints of an ``.osm`` / ``.osm.pbf`` file, projected to ``crs`` (metres).

    Every form is read, each on its own (a part is not merged into its building: the
    check is two-dimensional):

    - areas (closed ways, multipolygon relations) whose ``building`` or ``building:part``
      tag exists and is not ``"no"``; geometries that are empty or not polygonal after
      ``shapely.make_valid`` are skipped;
    - a building node as the Point it is;
    - a ``type=building`` relation: its outline as ``r<id>`` when the outline carries no
      building tag (a tagged outline is read as itself), and its part members;
    - a building way, or a building multipolygon relation, that does not assemble into an
      area (cut by the extract's edge, so some nodes are missing, or left open) as the part of
      its outline that is known: the edges between consecutive nodes that are both present,
      and the lone present nodes, as lines and points. A leg that crosses or comes near those
      crosses or comes near the real building.
    """
    rels = _Relations()
    rels.apply_file(str(osm_path))
    wanted = {f"{t}{ref}" for members, _ in rels.buildings.values() for t, ref, _ in members}
    wanted |= {f"w{w}" for ways, _ in rels.multipolygons.values() for w in ways}
    handler = _BuildingAreas(wanted)
    # Only nodes with a building key reach the handler's Python callback (the location
    # handler, which runs before the filters, still sees every node): the rest of the
    # file's nodes took most of the read.
    nodes = osmium.filter.KeyFilter("building", "building:part")
    nodes.enable_for(osmium.osm.NODE)
    handler.apply_file(str(osm_path), locations=True, filters=[nodes])
    to_crs = Transformer.from_crs("EPSG:4326", crs, always_xy=True)

    def project(xy: np.ndarray) -> np.ndarray:
        x, y = to_crs.transform(xy[:, 0], xy[:, 1])
        return np.column_stack([x, y])

    areas: dict[str, tuple[BaseGeometry, dict[str, str]]] = {}
    # One call each for every area (parsing, projecting, repairing), each geometry on its own.
    geoms = shapely.from_wkb([wkb for _, wkb, _ in handler.found])
    keep = np.flatnonzero(~shapely.is_missing(geoms) & ~shapely.is_empty(geoms))
    valid = shapely.make_valid(shapely.transform(geoms[keep], project))
    for i, geom in zip(keep, valid, strict=True):
        osm_id, _, tags = handler.found[i]
        poly = _polygonal_part(geom)
        if poly is not None:
            areas[osm_id] = (poly, tags)

    out: list[Footprint] = []
    for osm_id, (poly, tags) in areas.items():
        if _is_building(tags):
            out.append(Footprint(osm_id, poly, _height_m(tags)))
    have = {f.osm_id for f in out}

    def known(osm_id: str) -> BaseGeometry | None:
        """What is known of a way's outline, projected, or None."""
        if osm_id not in handler.ways:
            return None
        piece = _known_outline(handler.ways[osm_id][0])
        return None if piece is None else shapely.transform(piece, project)

    def ring(osm_id: str) -> BaseGeometry | None:
        """A way's polygon when it is closed and whole (the area assembler skips untagged
        ways), else what is known of it."""
        locs = handler.ways[osm_id][0] if osm_id in handler.ways else []
        if len(locs) >= 4 and None not in locs and locs[0] == locs[-1]:
            poly = _polygonal(shapely.transform(shapely.Polygon(locs), project))
            if poly is not None:
                return poly
        return known(osm_id)

    for osm_id, (_, tags) in handler.ways.items():
        if osm_id in have or not _is_building(tags):
            continue
        piece = known(osm_id)
        if piece is not None:
            out.append(Footprint(osm_id, piece, _height_m(tags)))
    for rid, (ways, tags) in rels.multipolygons.items():
        if f"r{rid}" in areas:
            continue
        pieces = [g for g in (known(f"w{w}") for w in ways) if g is not None]
        if pieces:
            out.append(Footprint(f"r{rid}", shapely.GeometryCollection(pieces), _height_m(tags)))
    for osm_id, ((lon, lat), tags) in handler.nodes.items():
        x, y = to_crs.transform(lon, lat)
        out.append(Footprint(osm_id, shapely.Point(x, y), _height_m(tags)))
    have = {f.osm_id for f in out}
    for rid, (members, tags) in rels.buildings.items():
        for t, ref, role in members:
            member = f"{t}{ref}"
            if role not in ("outline", "part") or member in have:
                continue
            geom = areas[member][0] if member in areas else ring(member) if t == "w" else None
            if geom is None:
                continue
            # an untagged outline is the relation's building; an untagged part is a part
            osm_id = f"r{rid}" if role == "outline" else member
            h = _height_m(tags) if role == "outline" else None
            if h is None:
                h = _height_m(areas[member][1] if member in areas else handler.ways[member][1])
            out.append(Footprint(osm_id, geom, h))
            have.add(osm_id)
    return out


def _known_outline(locs: list[tuple[float, float] | None]) -> BaseGeometry | None:
    """Lines along runs of consecutive present nodes, points for lone ones (lon/lat)."""
    runs: list[list[tuple[float, float]]] = [[]]
    for p in locs:
        if p is None:
            runs.append([])
        elif not runs[-1] or runs[-1][-1] != p:
            runs[-1].append(p)
    parts = [shapely.LineString(r) if len(r) > 1 else shapely.Point(r[0]) for r in runs if r]
    return shapely.GeometryCollection(parts) if parts else None


def utm_crs(lon: float, lat: float) -> str:
    """The UTM zone CRS of a lon/lat in degrees: ``"EPSG:326NN"`` north, ``"EPSG:327NN"`` south.

    Plain 6-degree zones (the Norway/Svalbard exceptions are not applied).
    """
    zone = int(math.floor((lon + 180.0) / 6.0)) + 1
    zone = min(max(zone, 1), 60)
    return f"EPSG:{326 if lat >= 0 else 327}{zone:02d}"


# --------------------------------------------------------------------------- missions


def _is_do_command(command: int) -> bool:

    entry = mavutil.mavlink.enums["MAV_CMD"].get(command)
    return entry is not None and entry.name.startswith("MAV_CMD_DO_")


def read_wpl_legs(path: str | Path) -> list[tuple[float, float, float]]:
    """The flown 3D polyline of a ``QGC WPL 110`` file as (lon deg, lat deg, alt m) vertices.

    Starts at home (item 0) at altitude 0, then: TAKEOFF climbs vertically to ``z``; WAYPOINT
    flies to (lon, lat, z); LAND flies to (lon, lat) at the current altitude (unless both are
    0) and then descends to 0; RETURN_TO_LAUNCH flies to home at the current altitude and then
    descends to 0.  DO_* commands are skipped; anything else, or a nav item whose frame is not
    3 (relative altitude), raises AssertionError.
    """

    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    assert n >= 1, f"{path}: no home item"
    items = [loader.wp(i) for i in range(n)]

    home = items[0]
    home_lon, home_lat = float(home.y), float(home.x)
    lon, lat, alt = home_lon, home_lat, 0.0
    pts: list[tuple[float, float, float]] = [(lon, lat, alt)]

    for it in items[1:]:
        cmd = int(it.command)
        if _is_do_command(cmd):
            continue
        assert cmd in (
            _CMD_NAV_WAYPOINT,
            _CMD_NAV_RETURN_TO_LAUNCH,
            _CMD_NAV_LAND,
            _CMD_NAV_TAKEOFF,
        ), f"{path}: item {it.seq}: unsupported command {cmd}"
        assert int(it.frame) == _FRAME_GLOBAL_RELATIVE_ALT, (
            f"{path}: item {it.seq}: frame {it.frame}, expected {_FRAME_GLOBAL_RELATIVE_ALT}"
        )
        x, y, z = float(it.x), float(it.y), float(it.z)
        if cmd == _CMD_NAV_TAKEOFF:
            alt = z
            pts.append((lon, lat, alt))
        elif cmd == _CMD_NAV_WAYPOINT:
            lon, lat, alt = y, x, z
            pts.append((lon, lat, alt))
        elif cmd == _CMD_NAV_LAND:
            if x != 0.0 or y != 0.0:
                lon, lat = y, x
                pts.append((lon, lat, alt))
            alt = 0.0
            pts.append((lon, lat, alt))
        else:  # RETURN_TO_LAUNCH
            lon, lat = home_lon, home_lat
            pts.append((lon, lat, alt))
            alt = 0.0
            pts.append((lon, lat, alt))
    return pts


# --------------------------------------------------------------------------- clearances


@dataclass(frozen=True)
class LegReport:
    """What one leg (pair of consecutive positions) passes.

    index : leg number, 0 = from position 0 to position 1.
    length_m : 3D length (horizontal in the projected CRS, vertical from the altitudes).
    clearance_m : horizontal distance to the nearest footprint, 0 if the leg touches or
        crosses one, ``inf`` when there are no footprints.
    nearest_id : osm_id of the nearest footprint (the deepest crossed one when crossing).
    crossed_ids : osm_ids of every footprint the leg intersects (crosses or touches), sorted.
    depth_m : largest distance from a footprint boundary of any point of the leg inside that
        footprint (sampled every 0.25 m, so low by at most 0.125 m); 0 if nothing is crossed.
    """

    index: int
    length_m: float
    clearance_m: float
    nearest_id: str | None
    crossed_ids: tuple[str, ...]
    depth_m: float


def _depth(leg: BaseGeometry, poly: BaseGeometry) -> float:
    """Largest distance (m) from ``poly``'s boundary of a point of ``leg`` inside ``poly``."""
    if poly.area == 0.0:  # a known piece of an outline cut by the extract: no inside to measure
        return 0.0
    inter = leg.intersection(poly)
    if inter.is_empty:
        return 0.0
    boundary = poly.boundary
    samples: list[np.ndarray] = []
    for part in shapely.get_parts(inter):
        for g in shapely.get_parts(part):  # flatten nested collections one more level
            if g.geom_type == "Point":
                samples.append(np.array([g]))
            elif g.geom_type in ("LineString", "LinearRing"):
                n = max(1, math.ceil(g.length / DEPTH_STEP_M))
                d = np.linspace(0.0, g.length, n + 1)
                samples.append(shapely.line_interpolate_point(g, d))
            else:  # polygons cannot come from a line; be safe with anything else
                samples.append(shapely.points(shapely.get_coordinates(g)))
    if not samples:
        return 0.0
    pts = np.concatenate(samples)
    return float(np.max(shapely.distance(pts, boundary)))


def clearances(
    points_lonlat: Sequence[Sequence[float]],
    crs: str,
    footprints: Iterable[Footprint],
) -> list[LegReport]:
    """Report every leg of a (lon deg, lat deg[, alt m]) polyline against ``footprints``.

    Positions are projected to ``crs`` (the footprints' CRS, metres); a leg with no
    horizontal extent (e.g. a vertical climb) is judged as a Point.
    """
    fps = list(footprints)
    to_crs = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    arr = np.asarray([tuple(p) for p in points_lonlat], dtype=float)
    if len(arr) < 2:
        return []
    xs, ys = to_crs.transform(arr[:, 0], arr[:, 1])
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    alts = arr[:, 2] if arr.shape[1] > 2 else np.zeros(len(arr))

    tree = shapely.STRtree([f.polygon for f in fps]) if fps else None
    reports: list[LegReport] = []
    for i in range(len(arr) - 1):
        a, b = (xs[i], ys[i]), (xs[i + 1], ys[i + 1])
        horiz = math.hypot(b[0] - a[0], b[1] - a[1])
        length = math.hypot(horiz, float(alts[i + 1] - alts[i]))
        leg = shapely.Point(a) if horiz == 0.0 else shapely.LineString([a, b])

        if tree is None:
            reports.append(LegReport(i, length, math.inf, None, (), 0.0))
            continue

        hit = tree.query(leg, predicate="intersects")
        if len(hit):
            depths = {fps[j].osm_id: _depth(leg, fps[j].polygon) for j in hit}
            crossed = tuple(sorted(depths))
            deepest = max(crossed, key=lambda k: (depths[k], k))
            reports.append(LegReport(i, length, 0.0, deepest, crossed, max(depths.values())))
            continue

        idx = tree.query_nearest(leg, all_matches=True)
        dist = {fps[j].osm_id: float(shapely.distance(leg, fps[j].polygon)) for j in idx}
        nearest = min(dist, key=lambda k: (dist[k], k))
        reports.append(LegReport(i, length, dist[nearest], nearest, (), 0.0))
    return reports


def summary(reports: Sequence[LegReport]) -> dict[str, float | int]:
    """``min_clearance_m`` (m, inf if no legs), ``crossing_legs`` (count), ``max_depth_m`` (m)."""
    return {
        "min_clearance_m": min((r.clearance_m for r in reports), default=math.inf),
        "crossing_legs": sum(1 for r in reports if r.crossed_ids),
        "max_depth_m": max((r.depth_m for r in reports), default=0.0),
    }
