"""OpenStreetMap files -> building footprints with their height tags.

Reads ``.osm``, ``.osm.bz2``, ``.osm.gz`` and ``.osm.pbf`` with pyosmium's ``FileProcessor``
and its area assembler. Every form OSM maps a building in is read (a tag ``building`` or
``building:part`` whose value is ``no`` marks nothing):

- a closed ``building=*`` way, or a ``type=multipolygon`` relation with inner rings
  (courtyards) kept as holes; one cut by the extract's edge or left open as the outline of
  its nodes that are present;
- a ``building=*`` node, as a point: a disc of :data:`POINT_RADIUS_DEG` around it, so that
  the grid's rasterization and the mission check, which measure from polygons, keep their
  margin from it (its real extent is unknown);
- a ``building:part=*`` way or multipolygon: a footprint whose top is its own height;
- a ``type=building`` relation: its ``outline`` member (which need not carry a building tag)
  with its ``part`` members, tagged as the relation says when the outline is not.

A building is read once. Its parts, and building nodes, that lie in it are merged into it
(:func:`_merge_pieces` gives the rule for its height); a ``type=building`` relation whose
outline is a building way itself is that way.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import osmium
import shapely
from shapely.geometry import MultiPolygon, Polygon

from ..errors import MapError, ResourceError
from .mapoptions import check_file

__all__ = [
    "Building",
    "OsmData",
    "read_osm",
    "parse_height_m",
    "LEVEL_HEIGHT_M",
    "POINT_RADIUS_DEG",
    "FORMS",
]

#: Metres per storey, used when a building has ``building:levels`` but no ``height``.
LEVEL_HEIGHT_M = 3.0
#: Radius, degrees (about 0.1 m), of the disc that stands for a footprint of no area: a
#: building node, or the known nodes of a building cut by the extract that outline no area.
#: A footprint of zero area would vanish from the grid's rasterization and from
#: ``make_valid``; the disc keeps it, and the margin is measured from its edge.
POINT_RADIUS_DEG = 1e-6
#: :attr:`Building.form` values: a building way, a building multipolygon relation, a
#: building node, a ``building:part`` in no building, a ``type=building`` relation.
FORMS = ("way", "multipolygon", "node", "part", "relation")
#: A building of unknown height takes its parts' height when they leave at most this
#: fraction of its area uncovered (parts are drawn along its walls, to some centimetres).
PARTS_COVER_SLACK = 0.01

_NUMBER = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(m|meters?|metres?)?\s*$", re.IGNORECASE)
_FEET = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(ft|feet|')\s*$", re.IGNORECASE)


@dataclass(frozen=True)
class Building:
    """One building footprint.

    Attributes
    ----------
    polygon : shapely Polygon or MultiPolygon
        Footprint in (lon, lat) degrees, WGS 84; holes are courtyards. A building node is a
        disc of :data:`POINT_RADIUS_DEG` around it.
    height_m : float or None
        Height of its top above the ground, metres: ``height``, else ``building:levels`` x
        ``LEVEL_HEIGHT_M`` plus ``roof:height`` (when given); with parts merged into it,
        the tallest of its own and theirs (see :func:`_merge_pieces`). None when unknown.
        ``min_height`` is not read: a part stands on the ground (what is under an overhang
        is not free).
    levels : float or None
        ``building:levels`` as a number, when present.
    osm_id : str
        ``w123`` for a way, ``r456`` for a relation, ``n789`` for a node.
    form : str
        How OSM maps it, one of :data:`FORMS`.
    merged : tuple of str
        OSM ids of the ``building:part`` footprints and building nodes merged into it.
    """

    polygon: Polygon | MultiPolygon
    height_m: float | None
    levels: float | None
    osm_id: str
    form: str = "way"
    merged: tuple[str, ...] = field(default=())


@dataclass(frozen=True)
class Spot:
    """A spot height of the map: a node with an ``ele`` tag (a peak, a hill, a survey point).

    Attributes
    ----------
    osm_id : str
        ``n123``.
    lon, lat : float
        Degrees, WGS 84.
    ele_m : float
        Its elevation, metres above mean sea level (OSM's ``ele``, as surveyed or read off
        a map).
    name : str
        Its ``name`` (or its ``natural`` kind), or "".
    """

    osm_id: str
    lon: float
    lat: float
    ele_m: float
    name: str = ""


@dataclass(frozen=True)
class OsmData:
    """The buildings of one file, the file's header box ``(W, S, E, N)`` in degrees, and
    its spot heights (:class:`Spot`)."""

    buildings: tuple[Building, ...]
    header_bbox: tuple[float, float, float, float] | None
    spots: tuple[Spot, ...] = ()


def parse_height_m(value: str | None) -> float | None:
    """Parse an OSM ``height`` value into metres.

    Accepts ``"12"``, ``"12 m"``, ``"12.5"``, ``"12,5"`` (decimal comma) and feet
    (``"40 ft"``). Returns None for anything else (``"tall"``, ranges, empty).
    """
    if value is None:
        return None
    m = _NUMBER.match(value)
    if m:
        return float(m.group(1).replace(",", "."))
    m = _FEET.match(value)
    if m:
        return float(m.group(1).replace(",", ".")) * 0.3048
    return None


def _ring(ring) -> list[tuple[float, float]]:
    return [(n.lon, n.lat) for n in ring]


def _polygon_from_rings(outers) -> Polygon | MultiPolygon | None:
    """One footprint from ``(shell, holes)`` coordinate sequences, one pair per outer ring.

    A shell or hole under 4 points (no ring) is dropped; a part that is not valid is
    repaired with ``make_valid`` and only its polygons are kept (:func:`_polygonal`). This is
    the reference rule that the bulk path of :func:`_footprints` must reproduce exactly.
    """
    polys = []
    for shell, holes in outers:
        if len(shell) < 4:
            continue
        poly = Polygon(shell, [h for h in holes if len(h) >= 4])
        if not poly.is_valid:
            # make_valid may give a collection of a MultiPolygon and lines (a spike on a
            # bow-tie): every polygon of it is kept.
            fixed = _polygonal(shapely.make_valid(poly))
            polys.extend(shapely.get_parts(fixed) if fixed is not None else ())
            continue
        polys.append(poly)
    if not polys:
        return None
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def _area_polygon(area) -> Polygon | MultiPolygon | None:
    """The footprint of a pyosmium area, read node by node (slow: for the odd area only)."""
    return _polygon_from_rings(
        (_ring(outer), [_ring(inner) for inner in area.inner_rings(outer)])
        for outer in area.outer_rings()
    )


def _footprints(wkbs: list) -> list[Polygon | MultiPolygon | None]:
    """Footprints from the areas' multipolygon WKB, in bulk, as :func:`_polygon_from_rings`.

    Parsing, validity and ring sizes are vectorised over every area. Reading each node's
    location from Python and building one Polygon per area was most of the time of
    :func:`read_osm`. A WKB entry of None (an area the factory refused) gives None.

    The WKB holds the same coordinates as the area's rings: both are the nodes'
    ``Location.lon()/lat()``, and the factory's dropping of a repeated location never
    applies because the area assembler makes no segment between two nodes at one location.
    """
    multi = shapely.from_wkb(np.asarray(wkbs, dtype=object))
    parts, owner = shapely.get_parts(multi, return_index=True)
    rings, ring_part = shapely.get_rings(parts, return_index=True)
    # A part is plain when it is valid and all its rings have 4 points or more: then it is
    # exactly what Polygon(shell, holes) gives, and needs no repair.
    plain = np.ones(len(parts), dtype=bool)
    plain[ring_part[shapely.get_num_coordinates(rings) < 4]] = False
    plain[plain] = shapely.is_valid(parts[plain])
    n_parts = np.bincount(owner, minlength=len(multi))
    odd = np.bincount(owner[~plain], minlength=len(multi)) > 0
    first = np.cumsum(n_parts) - n_parts
    out = multi.copy()
    single = (n_parts == 1) & ~odd
    out[single] = parts[first[single]]
    # Several plain parts: the multipolygon as read is MultiPolygon(parts) already.
    for i in np.flatnonzero(odd | (n_parts == 0)):
        if multi[i] is None:
            continue
        out[i] = _polygon_from_rings(
            (shapely.get_coordinates(p.exterior), [shapely.get_coordinates(r) for r in p.interiors])
            for p in multi[i].geoms
        )
    return list(out)


def _header_bbox(path: Path) -> tuple[float, float, float, float] | None:
    reader = osmium.io.Reader(str(path), osmium.osm.osm_entity_bits.NOTHING)
    try:
        box = reader.header().box()
    finally:
        reader.close()
    if not box.valid():
        return None
    return (box.bottom_left.lon, box.bottom_left.lat, box.top_right.lon, box.top_right.lat)


#: The coordinate pyosmium gives a location the file does not hold (a node cut by the extract).
_UNDEFINED = osmium.osm.Location().x


def _role(tags) -> str | None:
    """``"building"`` for a ``building`` tag, ``"part"`` for a ``building:part`` tag, else
    None (a value ``no`` marks nothing)."""
    if tags.get("building", "no") != "no":
        return "building"
    if tags.get("building:part", "no") != "no":
        return "part"
    return None


def _heights(tags) -> tuple[float | None, float | None]:
    """``(height_m, levels)`` of a tag list, as :class:`Building` holds them."""
    levels = parse_height_m(tags.get("building:levels"))
    height = parse_height_m(tags.get("height"))
    if height is None and levels is not None:
        # the storeys' walls, and the roof on them when its height is tagged
        height = levels * LEVEL_HEIGHT_M + (parse_height_m(tags.get("roof:height")) or 0.0)
    return height, levels


def _location(loc, what: str, path: Path) -> tuple[float, float] | None:
    """``(lon, lat)`` of a node's location, degrees; None when the file does not hold the
    node (an extract cuts the ways that use it).

    Raises
    ------
    MapError
        The location is outside lon [-180, 180] / lat [-90, 90]: the building cannot be
        placed, and leaving it out would let a mission fly through it.
    """
    if loc.valid():
        return (loc.lon, loc.lat)
    if loc.x == _UNDEFINED or loc.y == _UNDEFINED:
        return None
    raise MapError(
        f"{path.name}: {what} lies at lat {loc.lat_without_check():g}, lon "
        f"{loc.lon_without_check():g}, outside lat [-90, 90] / lon [-180, 180]"
    )


def _way_points(way, path: Path) -> list[tuple[float, float] | None]:
    """The locations of a way's nodes (None where the file lacks one), checked."""
    return [_location(n.location, f"node {n.ref} of w{way.id}", path) for n in way.nodes]


def _polygonal(geom) -> Polygon | MultiPolygon | None:
    """The polygons of ``geom`` (a Polygon, or a MultiPolygon of several), None for none.

    Parts are taken two levels down: ``make_valid`` may give a collection that holds a
    MultiPolygon, whose polygons must not be lost with the collection's lines."""
    flat = shapely.get_parts(shapely.get_parts(geom))
    parts = [g for g in flat if isinstance(g, Polygon) and not g.is_empty]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else MultiPolygon(parts)


def _known_footprint(pts: list[tuple[float, float] | None]) -> Polygon | MultiPolygon | None:
    """The footprint of a way from its nodes that are present: the polygon they outline, or
    a thin strip (:data:`POINT_RADIUS_DEG`) around them when they outline no area; None when
    no node is present."""
    known = [p for p in pts if p is not None]
    known = [p for i, p in enumerate(known) if i == 0 or p != known[i - 1]]
    if not known:
        return None
    geom = None
    if len(set(known)) >= 3:
        geom = _polygonal(shapely.make_valid(Polygon(known)))
    if geom is None or geom.is_empty:
        line = shapely.LineString(known) if len(known) > 1 else shapely.Point(known[0])
        geom = line.buffer(POINT_RADIUS_DEG)
    return geom


def _ways_footprint(ways: Iterable[list[tuple[float, float] | None]]):
    """The footprint of a relation from its member ways that are present: the faces their
    lines close (rings made of several ways) joined with each way's own
    :func:`_known_footprint`; None when nothing of them is present. Inner rings are not
    subtracted: a courtyard is blocked, never a wall freed."""
    ways = list(ways)
    lines = []
    for pts in ways:
        run: list[tuple[float, float]] = []
        for p in [*pts, None]:
            if p is not None:
                run.append(p)
            elif len(set(run)) >= 2:
                lines.append(shapely.LineString(run))
                run = []
            else:
                run = []
    geoms = [g for g in (_known_footprint(pts) for pts in ways) if g is not None]
    if lines:
        geoms.extend(shapely.get_parts(shapely.polygonize(lines)))
    if not geoms:
        return None
    return geoms[0] if len(geoms) == 1 else _polygonal(shapely.union_all(geoms))


@dataclass
class _Scan:
    """What :func:`_scan` finds."""

    #: building and ``building:part`` ways that are no area, as :func:`_known_footprint`
    partial: list[Building] = field(default_factory=list)
    #: building nodes, as :class:`Building` discs
    nodes: list[Building] = field(default_factory=list)
    #: ids of buildings that cannot be placed
    unplaced: list[str] = field(default_factory=list)
    #: ``type=building`` relations: id -> ([(member type "n"/"w"/"r", ref, role)], tags)
    building_rels: dict[int, tuple[list[tuple[str, int, str]], dict[str, str]]] = field(
        default_factory=dict
    )
    #: ``type=multipolygon`` relations: id -> (:func:`_role`, outer way ids, tags)
    multipolygons: dict[int, tuple[str | None, list[int], dict[str, str]]] = field(
        default_factory=dict
    )


def _scan(path: Path, assembled: set[str]) -> _Scan:
    """One pass over the file for what the area pass does not give.

    - Building and ``building:part`` ways that are not in ``assembled`` (osm ids): the
      area assembler dropped them, cut by the extract's edge (nodes missing) or left open.
      Their nodes that are present still mark where a building stands, so they are kept as
      :func:`_known_footprint` of them: dropping them would let a mission fly into a real
      building at the map's edge.
    - Building nodes, ``type=building`` relations and multipolygon relations.
    """
    out = _Scan()
    fp = (
        osmium.FileProcessor(str(path))
        .with_locations()
        .with_filter(osmium.filter.KeyFilter("building", "building:part", "type"))
    )
    for obj in fp:
        kind = obj.type_str()
        if kind == "w":
            osm_id = f"w{obj.id}"
            role = None if osm_id in assembled else _role(obj.tags)
            if role is None:
                continue
            geom = _known_footprint(_way_points(obj, path))
            if geom is not None:
                form = "part" if role == "part" else "way"
                out.partial.append(Building(geom, *_heights(obj.tags), osm_id, form))
        elif kind == "n":
            if _role(obj.tags) is None:
                continue
            osm_id = f"n{obj.id}"
            loc = _location(obj.location, f"building node {osm_id}", path)
            if loc is None:
                out.unplaced.append(osm_id)
                continue
            disc = shapely.Point(loc).buffer(POINT_RADIUS_DEG)
            out.nodes.append(Building(disc, *_heights(obj.tags), osm_id, "node"))
        elif kind == "r":
            tags = {t.k: t.v for t in obj.tags}
            if tags.get("type") == "building":
                members = [(m.type, m.ref, m.role) for m in obj.members]
                out.building_rels[obj.id] = (members, tags)
            elif tags.get("type") == "multipolygon":
                outer = [m.ref for m in obj.members if m.type == "w" and m.role in ("outer", "")]
                out.multipolygons[obj.id] = (_role(tags), outer, tags)
    return out


def _ways_by_id(path: Path, ids: set[int]) -> dict[int, tuple[list, dict[str, str]]]:
    """Way id -> (its node locations as :func:`_way_points` gives them, its tags)."""
    if not ids:
        return {}
    fp = (
        osmium.FileProcessor(str(path))
        .with_locations()
        .with_filter(osmium.filter.EntityFilter(osmium.osm.WAY))
        .with_filter(osmium.filter.IdFilter(sorted(ids)))
    )
    return {w.id: (_way_points(w, path), {t.k: t.v for t in w.tags}) for w in fp}


def _covered(polygon, parts) -> bool:
    """Whether ``parts`` leave at most :data:`PARTS_COVER_SLACK` of ``polygon`` uncovered."""
    rest = shapely.difference(polygon, shapely.union_all(parts))
    return bool(rest.area <= PARTS_COVER_SLACK * polygon.area)


def _spot(b: Building):
    """What must lie in a building for ``b`` to be in it: a node (the centre of its disc,
    to a nanometre), else the footprint."""
    return b.polygon.centroid if b.form == "node" else b.polygon


def _merge_pieces(host: Building, pieces: list[Building]) -> tuple[Building, list[Building]]:
    """Merge the parts and building nodes that lie in a building into it.

    The building is one footprint, its outline joined with what of its pieces lies outside
    it, so that it is counted once. Its height is the tallest known of its own and its
    pieces' (a part's top is its own height):

    - when its own height is known (the ``type=building`` relation's, if the outline has
      none), or when it is unknown but every piece's is known and the pieces cover it (to
      :data:`PARTS_COVER_SLACK`): the largest of those heights, every piece merged;
    - else its height stays unknown (an obstacle at every altitude, or the default height),
      and only the pieces of unknown height are merged; a piece of known height stays a
      footprint of its own, so that a tall part keeps its height whatever the default.

    Returns the merged building and the pieces that stay footprints of their own.
    """
    known = [p.height_m for p in pieces if p.height_m is not None]
    height: float | None
    if host.height_m is not None:
        absorb, keep, height = pieces, [], max([host.height_m, *known])
    elif (
        known and len(known) == len(pieces) and _covered(host.polygon, [p.polygon for p in pieces])
    ):
        absorb, keep, height = pieces, [], max(known)
    else:
        absorb = [p for p in pieces if p.height_m is None]
        keep = [p for p in pieces if p.height_m is not None]
        height = None
    polygon = host.polygon
    # A node's disc only stands in for a footprint of no area: in a building, the building
    # covers it when it covers the node.
    outside = [p.polygon for p in absorb if not polygon.covers(_spot(p))]
    if outside:
        polygon = _polygonal(shapely.union_all([polygon, *outside])) or polygon
    merged = host.merged + tuple(p.osm_id for p in absorb)
    return replace(host, polygon=polygon, height_m=height, merged=merged), keep


_HOSTS = ("way", "multipolygon", "relation")


def _assemble(records: list[Building], scan: _Scan, path: Path) -> list[Building]:
    """Every building once: ``records`` (areas, cut ways, nodes) with the ``type=building``
    relations and cut multipolygons added, and the parts and nodes that lie in a building
    merged into it (:func:`_merge_pieces`). Ids that cannot be placed go to
    ``scan.unplaced``."""
    out = list(records)
    index = {b.osm_id: i for i, b in enumerate(out)}
    mps = scan.multipolygons
    cut = [r for r, (role, _, _) in mps.items() if role is not None and f"r{r}" not in index]
    need = {w for r in cut for w in mps[r][1]}
    for members, _ in scan.building_rels.values():
        for t, ref, role in members:
            i = index.get(f"{t}{ref}")
            if role in ("outline", "part") and (i is None or out[i].form not in _HOSTS):
                need.update([ref] if t == "w" else mps[ref][1] if ref in mps else [])
    ways = _ways_by_id(path, need)

    def member(t: str, ref: int):
        """The footprint and tags of a member read from its ways (None when none is here)."""
        if t == "w" and ref in ways:
            return _known_footprint(ways[ref][0]), ways[ref][1]
        if t == "r" and ref in mps:
            return _ways_footprint(ways[w][0] for w in mps[ref][1] if w in ways), mps[ref][2]
        return None, {}

    def add(b: Building) -> int:
        out.append(b)
        index[b.osm_id] = len(out) - 1
        return len(out) - 1

    for r in cut:
        geom, tags = member("r", r)
        if geom is None:
            scan.unplaced.append(f"r{r}")
        else:
            add(
                Building(
                    geom,
                    *_heights(tags),
                    f"r{r}",
                    "part" if mps[r][0] == "part" else "multipolygon",
                )
            )

    pieces: dict[int, list[int]] = {}
    taken: set[int] = set()
    for r, (members, tags) in scan.building_rels.items():
        parts = []
        for t, ref, role in members:
            if role != "part":
                continue
            i = index.get(f"{t}{ref}")
            if i is None:
                geom, ptags = member(t, ref)
                if geom is not None:
                    parts.append(add(Building(geom, *_heights(ptags), f"{t}{ref}", "part")))
            elif out[i].form in ("part", "node") and i not in taken:
                parts.append(i)
        outline = [(t, ref) for t, ref, role in members if role == "outline"]
        host = None
        for t, ref in outline:
            i = index.get(f"{t}{ref}")
            if i is not None and out[i].form in _HOSTS:
                host = i  # the outline is a building read already: the relation is it
                break
        height, levels = _heights(tags)
        if host is not None:
            if out[host].height_m is None and height is not None:
                own = out[host].levels
                out[host] = replace(
                    out[host], height_m=height, levels=levels if own is None else own
                )
        else:
            found = [member(t, ref) for t, ref in outline]
            geoms = [g for g, _ in found if g is not None] or [out[i].polygon for i in parts]
            if not geoms:
                scan.unplaced.append(f"r{r}")
                continue
            if height is None:
                height, levels = next(
                    (_heights(tg) for g, tg in found if g is not None), (None, None)
                )
            geom = geoms[0] if len(geoms) == 1 else _polygonal(shapely.union_all(geoms))
            host = add(Building(geom, height, levels, f"r{r}", "relation"))
        pieces.setdefault(host, []).extend(parts)
        taken.update(parts)

    # Parts and nodes in no relation: in the innermost building whose footprint holds them.
    hosts = np.array([i for i, b in enumerate(out) if b.form in _HOSTS], dtype=np.int64)
    loose = [i for i, b in enumerate(out) if b.form in ("part", "node") and i not in taken]
    if len(hosts) and loose:
        polys = np.array([out[i].polygon for i in hosts], dtype=object)
        tree = shapely.STRtree(polys)
        area = shapely.area(polys)
        inside = np.array([_spot(out[i]).representative_point() for i in loose], dtype=object)
        piece, where = tree.query(inside, predicate="covered_by")
        best: dict[int, int] = {}
        for k, j in zip(piece.tolist(), where.tolist(), strict=True):
            if k not in best or (area[j], j) < (area[best[k]], best[k]):
                best[k] = j
        for k, j in sorted(best.items()):
            pieces.setdefault(int(hosts[j]), []).append(loose[k])

    drop: set[int] = set()
    for host, idx in pieces.items():
        merged, _ = _merge_pieces(out[host], [out[i] for i in idx])
        out[host] = merged
        drop.update(index[m] for m in merged.merged if m in index)
    return [b for i, b in enumerate(out) if i not in drop]


#: Elevations a spot height may have, metres AMSL (the Dead Sea's shore, -430 m; Everest,
#: 8,849 m): an ``ele`` beyond them is a mapping error, not ground.
SPOT_RANGE_M = (-500.0, 9000.0)


def _spot_height(obj, absurd: list[str]) -> Spot | None:
    """The node's spot height, if its ``ele`` tag is one in metres (``"550"``, ``"568.18"``,
    ``"712 m"``, ``"-4"``) within :data:`SPOT_RANGE_M`; one beyond it goes to ``absurd``."""
    if obj.type_str() != "n" or "ele" not in obj.tags:
        return None
    text = (obj.tags.get("ele") or "").strip()
    # below sea level (a polder, the Dead Sea) is ground too: parse_height_m reads heights
    sign = -1.0 if text.startswith("-") else 1.0
    ele = parse_height_m(text[1:] if sign < 0 else text)
    if ele is None or not obj.location.valid():
        return None
    ele *= sign
    if not SPOT_RANGE_M[0] <= ele <= SPOT_RANGE_M[1]:
        absurd.append(f"n{obj.id} ({ele:.6g} m)")
        return None
    loc = obj.location
    name = obj.tags.get("name") or obj.tags.get("natural") or ""
    return Spot(f"n{obj.id}", float(loc.lon), float(loc.lat), float(ele), str(name))


#: What the map may hold that a UAV can hit and uavpath does not read as an obstacle:
#: ``(key, values or None for any, OSM types, (one, many))``, the words for their count.
_HAZARDS = (
    ("power", ("tower", "pole", "portal"), "n", ("power tower or pole", "power towers and poles")),
    ("power", ("line", "minor_line", "cable"), "w", ("power line", "power lines")),
    ("man_made", ("mast", "tower", "chimney", "crane", "communications_tower"), "nw",
     ("mast, tower, chimney or crane", "masts, towers, chimneys and cranes")),
    ("aerialway", None, "w", ("aerial ropeway", "aerial ropeways")),
    ("power", ("generator",), "nw", ("wind turbine", "wind turbines")),
)  # fmt: skip


class HazardWarning(UserWarning):
    """The map holds what a UAV can hit and is not read as an obstacle (:data:`_HAZARDS`)."""


def _hazard(obj) -> tuple[str, str] | None:
    """The kind of :data:`_HAZARDS` the object is (its words), if any."""
    kind = obj.type_str()
    for key, values, types, words in _HAZARDS:
        value = obj.tags.get(key)
        if value is None or kind not in types:
            continue
        if (values is None and value not in ("station", "pylon")) or (
            values is not None and value in values
        ):
            if key == "man_made" and obj.tags.get("building"):
                continue  # a building already: read as one
            if value == "generator" and obj.tags.get("generator:source") != "wind":
                continue  # a generator of another kind is on the ground
            return words
    return None


def _marks(path: Path) -> tuple[tuple[Spot, ...], list[str]]:
    """The file's spot heights (:func:`_spot_height`; those beyond :data:`SPOT_RANGE_M`
    named in a warning), and how many of each kind of :data:`_HAZARDS` it maps, in words
    ("4 power lines"; the kinds it maps only): one pass over the file for both."""
    spots: list[Spot] = []
    absurd: list[str] = []
    counts: dict[tuple[str, str], int] = {}
    keys = sorted({"ele", *(h[0] for h in _HAZARDS)})
    for obj in osmium.FileProcessor(str(path)).with_filter(osmium.filter.KeyFilter(*keys)):
        spot = _spot_height(obj, absurd)
        if spot is not None:
            spots.append(spot)
        words = _hazard(obj)
        if words is not None:
            counts[words] = counts.get(words, 0) + 1
    if absurd:
        more = ", ..." if len(absurd) > 3 else ""
        warnings.warn(
            f"{len(absurd)} spot height{'s' if len(absurd) > 1 else ''} of {path.name} beyond "
            f"{SPOT_RANGE_M[0]:g} to {SPOT_RANGE_M[1]:g} m AMSL not read: "
            f"{', '.join(absurd[:3])}{more}",
            stacklevel=3,
        )
    said = [f"{counts[w]} {w[0] if counts[w] == 1 else w[1]}" for *_, w in _HAZARDS if w in counts]
    return tuple(spots), said


def _out_of_memory(exc: BaseException) -> bool:
    """Whether a reader's error is the machine running out of memory or threads (libosmium
    reports ``std::bad_alloc``, a thread it cannot start as ``Resource temporarily
    unavailable``), rather than something wrong with the file."""
    import errno

    if isinstance(exc, OSError) and exc.errno in (errno.ENOMEM, errno.EAGAIN):
        return True
    text = str(exc).lower()
    return any(
        m in text for m in ("bad_alloc", "resource temporarily unavailable", "cannot allocate")
    )


def read_osm(path: str | Path) -> OsmData:
    """Read every building of an OSM file, in each form OSM maps one (module docstring).

    Parameters
    ----------
    path : str or Path
        ``.osm``, ``.osm.bz2``, ``.osm.gz`` or ``.osm.pbf``.

    Returns
    -------
    OsmData
        Buildings in file order (ways, then relations, among them the ``building:part``
        footprints in no building), then the building ways that could not be assembled as
        areas (cut by the extract's edge or open) as the outline of their nodes that are
        present, the building nodes, the multipolygons cut by the extract and the
        ``type=building`` relations whose outline is no building way; each once, with the
        parts and nodes that lie in it merged into it. And the header box, if any.

    Raises
    ------
    MapError
        The file is missing or cannot be parsed, or a building's node lies outside
        lon [-180, 180] / lat [-90, 90].

    Warns
    -----
    UserWarning
        With their count and ids, the buildings that cannot be placed: a building node
        without a location, a relation none of whose members is in the file.
    """
    path = Path(path)
    check_file(path, "map file")
    buildings: list[Building] = []
    try:
        header = _header_bbox(path)
        fp = (
            osmium.FileProcessor(str(path))
            .with_areas(osmium.filter.KeyFilter("building", "building:part"))
            .with_filter(osmium.filter.EntityFilter(osmium.osm.AREA))
            .with_filter(osmium.filter.KeyFilter("building", "building:part"))
        )
        factory = osmium.geom.WKBFactory()
        wkbs: list = []
        refused: dict[int, Polygon | MultiPolygon | None] = {}
        fields = []
        for area in fp:
            tags = area.tags
            role = _role(tags)
            if role is None:
                continue
            try:
                # Hex from the factory; GEOS parses bytes about four times faster.
                wkbs.append(bytes.fromhex(factory.create_multipolygon(area)))
            except RuntimeError:
                # An area without rings (its assembly failed): read it node by node, which
                # finds no polygon either, so the way is kept by _scan.
                refused[len(wkbs)] = _area_polygon(area)
                wkbs.append(None)
            kind = "w" if area.from_way() else "r"
            form = "part" if role == "part" else "way" if kind == "w" else "multipolygon"
            fields.append((*_heights(tags), f"{kind}{area.orig_id()}", form))
        polys = _footprints(wkbs)
        for i, poly in refused.items():
            polys[i] = poly
        buildings.extend(
            Building(poly, *f)
            for poly, f in zip(polys, fields, strict=True)
            if poly is not None and not poly.is_empty
        )
        scan = _scan(path, {b.osm_id for b in buildings})
        buildings = _assemble([*buildings, *scan.partial, *scan.nodes], scan, path)
        spots, hazards = _marks(path)
    except MapError:
        raise
    except (RuntimeError, ValueError, OSError, osmium.InvalidLocationError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if _out_of_memory(exc):  # the machine failed, not the file: exit 3, not 2
            raise ResourceError(f"out of memory reading OSM file {path}: {first}") from None
        raise MapError(f"cannot read OSM file {path}: {first}") from None
    if scan.unplaced:
        n = len(scan.unplaced)
        ids = ", ".join(scan.unplaced[:5]) + (", ..." if n > 5 else "")
        warnings.warn(
            f"{n} building{'s' if n > 1 else ''} of {path.name} cannot be placed (no position "
            f"or member of {'them' if n > 1 else 'it'} is in the file) and "
            f"{'are' if n > 1 else 'is'} not read: {ids}",
            stacklevel=2,
        )
    if hazards:
        what = ", ".join(hazards[:-1]) + (" and " if len(hazards) > 1 else "") + hazards[-1]
        warnings.warn(
            f"{path.name} maps {what}, which are not obstacles (only buildings are): keep "
            "the route clear of them",
            HazardWarning,
            stacklevel=2,
        )
    return OsmData(tuple(buildings), header, spots)
