"""OpenStreetMap files -> building footprints with their height tags.

Reads ``.osm``, ``.osm.bz2``, ``.osm.gz`` and ``.osm.pbf`` with pyosmium's ``FileProcessor``
and its area assembler, so that a footprint comes from a closed ``building=*`` way or from a
``type=multipolygon`` relation, with inner rings (courtyards) kept as holes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import osmium
import shapely
from shapely.geometry import MultiPolygon, Polygon

from ..errors import MapError

__all__ = ["Building", "OsmData", "read_osm", "parse_height_m", "LEVEL_HEIGHT_M"]

#: Metres per storey, used when a building has ``building:levels`` but no ``height``.
LEVEL_HEIGHT_M = 3.0

_NUMBER = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(m|meters?|metres?)?\s*$", re.IGNORECASE)
_FEET = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(ft|feet|')\s*$", re.IGNORECASE)


@dataclass(frozen=True)
class Building:
    """One building footprint.

    Attributes
    ----------
    polygon : shapely Polygon or MultiPolygon
        Footprint in (lon, lat) degrees, WGS 84; holes are courtyards.
    height_m : float or None
        Height in metres from ``height``, else ``building:levels`` x ``LEVEL_HEIGHT_M``;
        None when neither tag is usable.
    levels : float or None
        ``building:levels`` as a number, when present.
    osm_id : str
        ``w123`` for a way, ``r456`` for a relation.
    """

    polygon: Polygon | MultiPolygon
    height_m: float | None
    levels: float | None
    osm_id: str


@dataclass(frozen=True)
class OsmData:
    """The buildings of one file and the file's header box ``(W, S, E, N)`` in degrees."""

    buildings: tuple[Building, ...]
    header_bbox: tuple[float, float, float, float] | None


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
    repaired with ``make_valid`` and only its polygons are kept. This is the reference rule
    that the bulk path of :func:`_footprints` must reproduce exactly.
    """
    polys = []
    for shell, holes in outers:
        if len(shell) < 4:
            continue
        poly = Polygon(shell, [h for h in holes if len(h) >= 4])
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
            parts = [g for g in getattr(poly, "geoms", [poly]) if isinstance(g, Polygon)]
            polys.extend(parts)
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


def _partial_ways(path: Path, assembled: set[str]) -> list[Building]:
    """Building ways the area assembler dropped: cut by the extract's edge (nodes missing) or
    left open. Their nodes that are present still mark where a building stands, so they are
    kept as the polygon those nodes outline (a thin strip around them when they outline no
    area): dropping them would let a mission fly into a real building at the map's edge."""
    out = []
    fp = (
        osmium.FileProcessor(str(path))
        .with_locations()
        .with_filter(osmium.filter.EntityFilter(osmium.osm.WAY))
        .with_filter(osmium.filter.KeyFilter("building"))
    )
    for way in fp:
        osm_id = f"w{way.id}"
        if osm_id in assembled or way.tags.get("building", "no") == "no":
            continue
        pts = [(n.lon, n.lat) for n in way.nodes if n.location.valid()]
        pts = [p for i, p in enumerate(pts) if i == 0 or p != pts[i - 1]]
        if not pts:
            continue
        geom = None
        if len(set(pts)) >= 3:
            geom = shapely.make_valid(Polygon(pts))
            parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon)]
            geom = (parts[0] if len(parts) == 1 else MultiPolygon(parts)) if parts else None
        if geom is None or geom.is_empty:
            line = shapely.LineString(pts) if len(pts) > 1 else shapely.Point(pts[0])
            geom = line.buffer(1e-6)  # about 0.1 m: a footprint of zero area would vanish
        levels = parse_height_m(way.tags.get("building:levels"))
        height = parse_height_m(way.tags.get("height"))
        if height is None and levels is not None:
            height = levels * LEVEL_HEIGHT_M
        out.append(Building(geom, height, levels, osm_id))
    return out


def read_osm(path: str | Path) -> OsmData:
    """Read every building footprint of an OSM file.

    Parameters
    ----------
    path : str or Path
        ``.osm``, ``.osm.bz2``, ``.osm.gz`` or ``.osm.pbf``.

    Returns
    -------
    OsmData
        Buildings in file order (ways, then relations), then the building ways that could
        not be assembled as areas (cut by the extract's edge or open), as the outline of
        their nodes that are present; and the header box, if any.

    Raises
    ------
    MapError
        The file is missing or cannot be parsed.
    """
    path = Path(path)
    if not path.is_file():
        raise MapError(f"map file not found: {path}")
    buildings: list[Building] = []
    try:
        header = _header_bbox(path)
        fp = (
            osmium.FileProcessor(str(path))
            .with_areas(osmium.filter.KeyFilter("building"))
            .with_filter(osmium.filter.EntityFilter(osmium.osm.AREA))
            .with_filter(osmium.filter.KeyFilter("building"))
        )
        factory = osmium.geom.WKBFactory()
        wkbs: list = []
        refused: dict[int, Polygon | MultiPolygon | None] = {}
        fields = []
        for area in fp:
            tags = area.tags
            if tags.get("building", "no") == "no":
                continue
            try:
                # Hex from the factory; GEOS parses bytes about four times faster.
                wkbs.append(bytes.fromhex(factory.create_multipolygon(area)))
            except RuntimeError:
                # An area without rings (its assembly failed): read it node by node, which
                # finds no polygon either, so the way is kept by _partial_ways.
                refused[len(wkbs)] = _area_polygon(area)
                wkbs.append(None)
            levels = parse_height_m(tags.get("building:levels"))
            height = parse_height_m(tags.get("height"))
            if height is None and levels is not None:
                height = levels * LEVEL_HEIGHT_M
            kind = "w" if area.from_way() else "r"
            fields.append((height, levels, f"{kind}{area.orig_id()}"))
        polys = _footprints(wkbs)
        for i, poly in refused.items():
            polys[i] = poly
        buildings.extend(
            Building(poly, *f)
            for poly, f in zip(polys, fields, strict=True)
            if poly is not None and not poly.is_empty
        )
        buildings.extend(_partial_ways(path, {b.osm_id for b in buildings}))
    except MapError:
        raise
    except (RuntimeError, ValueError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MapError(f"cannot read OSM file {path}: {first}") from None
    return OsmData(tuple(buildings), header)
