"""Small OSM XML files written by hand for tests, and a city of every building form.

Coordinates are lon/lat degrees (WGS 84), written to 7 decimals as OSM stores them.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

__all__ = ["FORMS_BOUNDS", "FORMS_CRS", "FORMS_SPOTS", "write_osm", "forms_city"]


def _tags(tags: dict[str, str]) -> str:
    return "".join(f"<tag k={quoteattr(k)} v={quoteattr(v)}/>" for k, v in tags.items())


def write_osm(
    path: Path,
    nodes: dict[int, tuple[float, float] | tuple[float, float, dict[str, str]]],
    ways: dict[int, tuple[list[int], dict[str, str]]] = {},  # noqa: B006 (read only)
    relations: dict[int, tuple[list[tuple[str, int, str]], dict[str, str]]] = {},  # noqa: B006
    bounds: tuple[float, float, float, float] | None = None,
) -> Path:
    """Write an ``.osm`` file.

    ``nodes``: id -> (lon, lat[, tags]); ``ways``: id -> (node ids, tags); ``relations``:
    id -> ([(member type "node"/"way"/"relation", ref, role), ...], tags); ``bounds``:
    (W, S, E, N) degrees for the header box, none when None.
    """
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="test">']
    if bounds is not None:
        w, s, e, n = bounds
        lines.append(f'  <bounds minlat="{s}" minlon="{w}" maxlat="{n}" maxlon="{e}"/>')
    for nid, (lon, lat, *rest) in nodes.items():
        tags = _tags(rest[0]) if rest else ""
        lines.append(
            f'  <node id="{nid}" lat="{lat:.7f}" lon="{lon:.7f}" version="1">{tags}</node>'
        )
    for wid, (refs, tags) in ways.items():
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        lines.append(f'  <way id="{wid}" version="1">{nds}{_tags(tags)}</way>')
    for rid, (members, tags) in relations.items():
        ms = "".join(
            f"<member type={quoteattr(t)} ref={quoteattr(str(r))} role={quoteattr(role)}/>"
            for t, r, role in members
        )
        lines.append(f'  <relation id="{rid}" version="1">{ms}{_tags(tags)}</relation>')
    lines.append("</osm>")
    path.write_text("\n".join(lines) + "\n")
    return path


#: Header box of :func:`forms_city` (W, S, E, N), degrees; its UTM zone.
FORMS_BOUNDS = (10.0, 50.0, 10.012, 50.004)
FORMS_CRS = "EPSG:32632"

#: A point (lon, lat) inside each building of :func:`forms_city`, away from any other
#: building of the city by more than 50 m east-west, and the id it is read under.
FORMS_SPOTS = {
    "node": ((10.0010, 50.0010), "n900"),
    "part": ((10.0031, 50.0010), "w20"),
    "relation": ((10.00535, 50.00115), "r50"),  # in the outline, outside its part
    "tower": ((10.00715, 50.00095), "w40"),  # the 30 m part of the 10 m building w40
    "relation tagged outline": ((10.0091, 50.0009), "w50"),
    "untagged with a tall part": ((10.0013, 50.0031), "w70"),
    "covered by parts": ((10.0051, 50.0030), "w80"),
}


def forms_city(path: Path) -> Path:
    """A city of every building form but the plain way, in lon 10.000..10.012, lat 50.000..50.004.

    - ``n900``: a ``building=yes`` node (no height).
    - ``w20``: a ``building:part`` way of 12 m, in no building.
    - ``r50``: a ``type=building`` relation (``building=yes``, ``height=15``) whose outline
      ``w30`` carries no tag, with the 40 m part ``w31``.
    - ``w40``: a 10 m building way holding the 30 m part ``w41`` and the building node ``n901``.
    - ``r60``: a ``type=building`` relation (``height=18``) whose outline ``w50`` is a
      building way itself (no height), with the 20 m part ``w51``.
    - ``w70``: a building way of unknown height with the 50 m part ``w71``, which does not
      cover it.
    - ``w80``: a building way of unknown height covered by its parts ``w81`` (6 m, the west
      half) and ``w82`` (9 m, the east half).
    """
    nodes: dict = {}
    ways: dict = {}
    nid = iter(range(1, 10_000))

    def square(wid, w, s, e, n, tags):
        ids = []
        for lon, lat in ((w, s), (e, s), (e, n), (w, n)):
            k = next(nid)
            nodes[k] = (lon, lat)
            ids.append(k)
        ways[wid] = ([*ids, ids[0]], tags)

    nodes[900] = (10.0010, 50.0010, {"building": "yes"})
    square(20, 10.0030, 50.0009, 10.0032, 50.0011, {"building:part": "yes", "height": "12"})
    square(30, 10.0050, 50.0008, 10.0054, 50.0012, {})
    square(31, 10.0051, 50.0009, 10.0052, 50.0010, {"building:part": "yes", "height": "40"})
    square(40, 10.0070, 50.0008, 10.0074, 50.0012, {"building": "yes", "height": "10"})
    square(41, 10.0071, 50.0009, 10.0072, 50.0010, {"building:part": "yes", "height": "30"})
    nodes[901] = (10.0073, 50.0011, {"building": "yes"})
    square(50, 10.0090, 50.0008, 10.0094, 50.0012, {"building": "yes"})
    square(51, 10.0092, 50.0010, 10.0093, 50.0011, {"building:part": "yes", "height": "20"})
    square(70, 10.0010, 50.0028, 10.0014, 50.0032, {"building": "yes"})
    square(71, 10.0011, 50.0029, 10.0012, 50.0030, {"building:part": "yes", "height": "50"})
    square(80, 10.0050, 50.0028, 10.0054, 50.0032, {"building": "yes"})
    square(81, 10.0050, 50.0028, 10.0052, 50.0032, {"building:part": "yes", "height": "6"})
    square(82, 10.0052, 50.0028, 10.0054, 50.0032, {"building:part": "yes", "height": "9"})
    relations = {
        50: (
            [("way", 30, "outline"), ("way", 31, "part")],
            {"type": "building", "building": "yes", "height": "15"},
        ),
        60: ([("way", 50, "outline"), ("way", 51, "part")], {"type": "building", "height": "18"}),
    }
    return write_osm(path, nodes, ways, relations, FORMS_BOUNDS)
