"""The plan as a self-contained interactive HTML page: ``report.html``.

One file that works offline and makes no network request: the map library (Leaflet, BSD-2,
vendored in ``uavpath/data/leaflet`` with its licence) and the page's code are inlined, and no
tile server is used, since planning happens offline. The page draws the OSM building
footprints as vector polygons (hover: OSM id and height), the safety margin (its grid cells,
as an image), the no-fly zones,
the cost layer (an image, when the grid has one), start and goal, and for each algorithm its
mission's waypoints (click: index, lon/lat, altitude) or, without a mission, its cell path;
a layer switch per item, a scale bar, a north arrow and the OSM attribution. A side panel
holds the comparison table, the seed and the command line, links to the files beside it, the
risk-weight rows of a sweep and the DE/ADE convergence, drawn from the data. A click on the
map gives the cell (x, y) and lon/lat, ready to paste as ``--start-lonlat``.

Size: footprints are simplified to half a cell (they are drawn, not checked: the safety check
uses the full vectors) and written to 1e-6 degrees (about 0.1 m).
"""

from __future__ import annotations

import base64
import io
import json
import math
import re
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import shapely

from .attribution import OSM
from .errors import UavpathError
from .summary import grid_line, grid_summary, ground_line, ground_summary, json_value
from .values import finite_or_none

__all__ = ["report_html", "report_page", "map_layers", "ATTRIBUTION", "LOOKUP_POINTS"]

#: The attribution every page carries (the footprints are OSM data).
ATTRIBUTION = OSM
#: Lattice points per side of the lon/lat -> cell lookup the page interpolates on a click.
LOOKUP_POINTS = 33
#: The report's images project every this many pixel rows and columns exactly, the rest
#: bilinearly (see ``_pixels``).
PIXEL_LATTICE = 16
#: Metres per degree of latitude (for simplification tolerances in degrees).
_M_PER_DEG = 111_320.0


def _asset(name: str) -> str:
    return resources.files("uavpath").joinpath("data", "leaflet", name).read_text("utf-8")


def _offline_css(css: str) -> str:
    """Leaflet's CSS without its ``url(...)`` images (marker icons, the layer-switch icon):
    the page uses none of them, and a url would be a request outside the file."""
    return re.sub(r"url\([^)]*\)", "none", css)


def _round6(geoms):
    """Coordinates rounded to 1e-6 degrees (about 0.1 m): for drawing, not for checking."""
    return shapely.transform(geoms, lambda c: np.round(c, 6))


def _features(geoms, props: Sequence[Mapping[str, Any]], tolerance_deg: float) -> str:
    """A GeoJSON FeatureCollection of lon/lat geometries, simplified and rounded, as JSON
    text (built from shapely's own GeoJSON, not parsed and dumped again: 25,000 footprints
    stay fast)."""
    g = np.asarray(list(geoms), dtype=object)
    if len(g) == 0:
        return '{"type":"FeatureCollection","features":[]}'
    if tolerance_deg > 0:
        g = shapely.simplify(g, tolerance_deg, preserve_topology=True)
    texts = shapely.to_geojson(_round6(g))
    # one encoder for every feature: json.dumps with separators builds one per call
    encode = json.JSONEncoder(separators=(",", ":")).encode
    feats = [
        '{"type":"Feature","properties":' + encode(dict(p)) + ',"geometry":' + t + "}"
        for t, p in zip(texts, props, strict=True)
        if t is not None and '"coordinates":[]' not in t
    ]
    return '{"type":"FeatureCollection","features":[' + ",".join(feats) + "]}"


def _extent(grid, geo) -> tuple[float, float, float, float]:
    """Lon/lat box holding the whole grid: its box and its four outer corners (a UTM grid's
    edges are not lon/lat lines, so its corners can stick out of the box); ``geo`` is the
    grid's georeference (or a copy of it)."""
    xs = np.array([-0.5, grid.width - 0.5, -0.5, grid.width - 0.5])
    ys = np.array([-0.5, -0.5, grid.height - 0.5, grid.height - 0.5])
    lon, lat = geo.cell_to_lonlat(xs, ys)
    w, s, e, n = geo.bbox
    return (
        min(w, float(np.min(lon))),
        min(s, float(np.min(lat))),
        max(e, float(np.max(lon))),
        max(n, float(np.max(lat))),
    )


def _lookup(grid, geo) -> dict:
    """Continuous cell coordinates on a LOOKUP_POINTS^2 lattice over the box: the page
    interpolates them bilinearly to turn a click into a cell (UTM is smooth over a city;
    the error is far below a cell)."""
    w, s, e, n = _extent(grid, geo)
    lon, lat = np.meshgrid(np.linspace(w, e, LOOKUP_POINTS), np.linspace(s, n, LOOKUP_POINTS))
    fx, fy = geo.native_to_cellf(*geo.lonlat_to_native(lon, lat))
    return {
        "n": LOOKUP_POINTS,
        "lon0": w,
        "lon1": e,
        "lat0": s,
        "lat1": n,
        "x": np.round(np.asarray(fx).ravel(), 4).tolist(),
        "y": np.round(np.asarray(fy).ravel(), 4).tolist(),
    }


class _Pixels(NamedTuple):
    """The cell under each pixel of an image over the grid's lon/lat extent (rows evenly
    spaced in Web Mercator, so Leaflet's stretch of an image overlay puts every pixel where
    it belongs): row ``y`` and column ``x`` (clipped), and whether the pixel is on the grid."""

    y: np.ndarray
    x: np.ndarray
    inside: np.ndarray
    bounds: tuple[float, float, float, float]


def _lerp_weights(n: int, knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For positions 0..n-1 between sorted integer ``knots`` (first 0, last n - 1): the knot
    before each and the weight of the one after it."""
    pos = np.arange(n)
    j = np.clip(np.searchsorted(knots, pos, side="right") - 1, 0, len(knots) - 2)
    return j, (pos - knots[j]) / (knots[j + 1] - knots[j])


def _pixels(grid, geo) -> _Pixels:
    """Made once per page and shared by its images.

    The projection is exact on a lattice of every :data:`PIXEL_LATTICE`-th pixel row and
    column and bilinear in between: over such a span (a few hundred metres at most) UTM is
    linear to far below a millimetre, while projecting every pixel took 1.1 s on the dense
    city. A pixel's cell so differs from the exact one only within that distance of a cell's
    edge (a test measures it).
    """
    w, s, e, n = _extent(grid, geo)
    wpx, hpx = min(grid.width, 2048), min(grid.height, 2048)

    def merc(lat):
        return np.log(np.tan(np.pi / 4 + np.radians(lat) / 2))

    ys = merc(n) - (np.arange(hpx) + 0.5) / hpx * (merc(n) - merc(s))
    lat = np.degrees(2 * np.arctan(np.exp(ys)) - np.pi / 2)
    lon = w + (np.arange(wpx) + 0.5) / wpx * (e - w)
    if min(wpx, hpx) <= 2 * PIXEL_LATTICE:  # small: every pixel
        fx, fy = geo.native_to_cellf(*geo.lonlat_to_native(*np.meshgrid(lon, lat)))
    else:
        kx = np.unique(np.r_[np.arange(0, wpx, PIXEL_LATTICE), wpx - 1])
        ky = np.unique(np.r_[np.arange(0, hpx, PIXEL_LATTICE), hpx - 1])
        lx, ly = geo.native_to_cellf(*geo.lonlat_to_native(*np.meshgrid(lon[kx], lat[ky])))
        jx, tx = _lerp_weights(wpx, kx)
        jy, ty = _lerp_weights(hpx, ky)

        def lerp(v):
            rows = v[:, jx] * (1.0 - tx) + v[:, jx + 1] * tx
            return rows[jy] * (1.0 - ty)[:, None] + rows[jy + 1] * ty[:, None]

        fx, fy = lerp(lx), lerp(ly)
    x, y = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    inside = (x >= 0) & (x < grid.width) & (y >= 0) & (y < grid.height)
    xc, yc = np.clip(x, 0, grid.width - 1), np.clip(y, 0, grid.height - 1)
    return _Pixels(yc, xc, inside, (w, s, e, n))


def _png(rgba: np.ndarray, px: _Pixels) -> dict:
    """An RGBA image over ``px`` as a PNG data URI with its lon/lat bounds."""
    from matplotlib.image import imsave

    buf = io.BytesIO()
    imsave(buf, rgba, format="png")
    src = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
    return {"src": src, "bounds": list(px.bounds)}


def _margin_image(grid, px: _Pixels) -> dict:
    """The margin as the planner sees it: its cells (occupied, not footprint), light grey.
    (A vector margin, the union of the buffered footprints, took 1.8 s and 2 MB on the dense
    city; a margin in cells has no vector shape at all.)"""
    ring = (grid.occupied & ~grid.buildings)[px.y, px.x] & px.inside
    rgba = np.zeros(ring.shape + (4,), dtype=np.uint8)  # bytes: no float image to convert
    rgba[..., :3] = 201  # 0.79 grey
    rgba[..., 3] = np.where(ring, 230, 0)  # 0.9 opaque
    return _png(rgba, px)


def _gradient_at(z: np.ndarray, y: np.ndarray, x: np.ndarray, sy: float, sx: float):
    """``np.gradient(z, sy, sx)`` at the cells ``(y, x)`` only, bit for bit: central
    differences inside, one-sided ones on the edges (numpy's ``edge_order=1``), by the same
    arithmetic; the whole grid's took most of the shaded image's time."""
    h, w = z.shape
    if h < 2 or w < 2:  # numpy's own answer (its error)
        gy, gx = np.gradient(z, sy, sx)
        return gy[y, x], gx[y, x]

    def along(i, n, pick, d):
        diff = pick(np.minimum(i + 1, n - 1)) - pick(np.maximum(i - 1, 0))
        return np.where((i > 0) & (i < n - 1), diff / (2.0 * d), diff / d)

    return along(y, h, lambda r: z[r, x], sy), along(x, w, lambda c: z[y, c], sx)


def _terrain_image(grid, px: _Pixels) -> dict:
    """The terrain, shaded: each cell's highest ground (the envelope's), lit from the
    north-west (a hillshade of its slopes in metres per metre) and tinted by height."""
    from matplotlib import colormaps

    z = grid.envelope.ground_max
    sx, sy = grid.georef.cell_size_m
    # every 4th pixel: the DEM's samples are 70-90 m apart, a shade needs no 5 m pixels
    # (Leaflet stretches the image over the same bounds)
    y, x, inside = px.y[::4, ::4], px.x[::4, ::4], px.inside[::4, ::4]
    gy, gx = _gradient_at(z, y, x, sy, sx)  # rows run north on an OSM grid
    # light from the north-west, 45 degrees up: the shade of a surface of these slopes
    shade = (1.0 + gx - gy) / np.sqrt(2.0 * (1.0 + gx * gx + gy * gy))
    shade = np.clip(shade, 0.0, 1.0)
    lo, hi = float(z.min()), float(z.max())
    rgba = colormaps["gist_earth"]((z[y, x] - lo) / max(hi - lo, 1e-9) * 0.7 + 0.25)
    rgba[..., :3] *= (0.55 + 0.45 * shade)[..., None]
    rgba[..., 3] = np.where(inside, 1.0, 0.0)
    return _png(rgba, px)


def _cost_image(grid, px: _Pixels) -> dict:
    """The cost layer: cells occupied or of factor 1 transparent, the rest on a log colour
    scale."""
    from matplotlib import colormaps
    from matplotlib.colors import LogNorm

    c = grid.cost[px.y, px.x]
    rgba = colormaps["YlOrRd"](LogNorm(vmin=1.0, vmax=float(grid.cost.max()))(c))
    rgba[..., 3] = np.where(px.inside & ~grid.occupied[px.y, px.x] & (c > 1.0), 1.0, 0.0)
    return _png(rgba, px)


def map_layers(grid, georef=None) -> dict[str, Any]:
    """The page's layers that depend on the grid alone, the costly part of the page: the
    footprints and no-fly zones (GeoJSON text, simplified to half a cell for drawing), the
    margin, cost and terrain images, and the click lookup.

    :func:`~uavpath.pipeline.write_outputs` makes them in a second thread while it draws the
    figures (shapely and numpy release the GIL for most of it), with ``georef`` a copy of
    the grid's (``dataclasses.replace(grid.georef)``): its pyproj transformers are its own,
    not shared with the other thread. Default: the grid's.
    """
    geo = grid.georef if georef is None else georef
    tol = 0.5 * min(geo.cell_size_m) / _M_PER_DEG
    has_margin = bool((grid.occupied & ~grid.buildings).any())
    has_cost = grid.cost is not None and float(grid.cost.max()) > 1.0
    has_terrain = grid.envelope is not None
    px = _pixels(grid, geo) if has_margin or has_cost or has_terrain else None
    obs = grid.obstacles
    bld, zones = [], []
    if obs is not None:
        from .world.load import blocking_at_altitude

        # only what the grid covers (a --bbox inside a larger file)
        w, s_, e, n = _extent(grid, geo)
        near = shapely.intersects(obs.geoms, shapely.box(w, s_, e, n))
        # with a flight altitude, the buildings below it are flown over: not obstacles
        blocking = blocking_at_altitude(obs, grid.options)
        for i, kind in enumerate(obs.kinds):
            if not near[i]:
                continue
            h = obs.heights[i]
            p = {"id": obs.ids[i], "h": None if not np.isfinite(h) else round(float(h), 1)}
            if kind == "building":
                p["low"] = not bool(blocking[i])
            (bld if kind == "building" else zones).append((obs.geoms[i], p))
    return {
        "buildings": _features([g for g, _ in bld], [p for _, p in bld], tol),
        "no_fly": _features([g for g, _ in zones], [p for _, p in zones], 0.0),
        "margin_image": _margin_image(grid, px) if has_margin else None,
        "cost_image": _cost_image(grid, px) if has_cost else None,
        "terrain_image": _terrain_image(grid, px) if has_terrain else None,
        "lookup": _lookup(grid, geo),
    }


def report_data(
    problem,
    missions,
    *,
    files: Sequence[str] = (),
    command: str = "",
    pareto: Sequence[Mapping[str, Any]] = (),
    layers: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """What the page shows, as JSON-ready data (see :func:`report_html`); the map layers
    ``buildings`` and ``no_fly`` are GeoJSON text. ``layers``: :func:`map_layers` of
    ``problem.grid``, when made already."""
    grid = problem.grid
    geo = grid.georef
    lay = map_layers(grid) if layers is None else layers
    results = []
    for r in missions.results:
        m = missions.missions.get(r.algorithm)
        wps = None
        if m is not None:
            wps = [
                [round(float(a), 7), round(float(b), 7), round(float(m.alt_m), 2)]
                for a, b in zip(m.lon, m.lat, strict=True)
            ]
        path = []
        if m is None and r.path.size:
            lon, lat = geo.cell_to_lonlat(r.path[:, 0], r.path[:, 1])
            path = np.round(np.column_stack([lon, lat]), 7).tolist()
        if r.algorithm in missions.unsafe:
            note = f"mission not written, {missions.unsafe[r.algorithm].message()}"
        elif r.algorithm in missions.unmapped:
            note = f"mission not written: {missions.unmapped[r.algorithm]}"
        elif r.status.value != "exact":
            note = r.message
        else:
            note = ""
        smooth = missions.smoothed.get(r.algorithm, {})
        results.append(
            {
                "algorithm": r.algorithm,
                "label": r.label,
                "note": note,
                "smoothed_m": finite_or_none(smooth.get("smoothed_length_m")),
                "end": m.end if m is not None else None,
                "status": r.status.value,
                "cost": finite_or_none(r.cost),
                "risk": finite_or_none(r.risk),
                "steps": r.steps,
                "length_m": finite_or_none(r.length_m),
                "clearance_m": finite_or_none(r.clearance_m),
                "seconds": r.seconds,
                "history": [finite_or_none(v) for v in r.history],
                "waypoints": wps,
                "path": path,
            }
        )
    seeds = sorted({r.seed for r in missions.results if r.seed is not None})
    ends = []
    for c in (problem.start, problem.goal):
        lon, lat = geo.cell_to_lonlat(c[0], c[1])
        ends.append([float(lon), float(lat), int(c[0]), int(c[1])])
    return {
        "bbox": list(geo.bbox),
        "width": grid.width,
        "height": grid.height,
        "attribution": ATTRIBUTION,
        "buildings": lay["buildings"],
        "altitude_m": grid.options.altitude,
        "no_fly": lay["no_fly"],
        "margin_label": f"{grid.margin_m:g} m" if grid.margin_m else f"{grid.margin_cells:g} cells",
        "margin_image": lay["margin_image"],
        "risk_weight": grid.cost_weight if grid.cost is not None else None,
        "cost_image": lay["cost_image"],
        "terrain_image": lay["terrain_image"],
        "ground_line": ground_line(ground_summary(grid)),
        "profile": "profile.png" in files,
        "has_cost": grid.cost is not None,
        "results": results,
        "start": ends[0],
        "goal": ends[1],
        # as text: a JavaScript number holds 53 bits, a drawn seed 64 (8202277628773327866
        # would show as 8202277628773328000, and give another path)
        "seed": str(seeds[0]) if len(seeds) == 1 else ([str(v) for v in seeds] or None),
        "command": command,
        "grid_line": grid_line(grid_summary(grid)),
        "files": list(files),
        "pareto": [{k: json_value(v) for k, v in row.items()} for row in pareto],
        "lookup": lay["lookup"],
    }


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>{leaflet_css}</style>
<style>
html, body {{ margin: 0; height: 100%; font: 13px/1.35 system-ui, sans-serif; }}
#wrap {{ display: flex; height: 100%; }}
#map {{ flex: 1; background: #ffffff; }}
#panel {{ width: 480px; overflow: auto; padding: 10px 12px; border-left: 1px solid #ccc; }}
h1 {{ font-size: 15px; margin: 0 0 6px; }} h2 {{ font-size: 13px; margin: 12px 0 4px; }}
table {{ border-collapse: collapse; width: 100%; font-size: 12px; }}
td, th {{ border-bottom: 1px solid #e3e3e3; padding: 2px 4px; text-align: left; }}
td.n {{ text-align: right; font-variant-numeric: tabular-nums; }}
code, #command {{ font: 11px ui-monospace, monospace; word-break: break-all; }}
#files a {{ margin-right: 6px; }}
.north-arrow {{ background: #fff; padding: 2px 6px; border-radius: 4px; text-align: center;
  font-weight: bold; box-shadow: 0 1px 4px rgba(0,0,0,.4); line-height: 1.1; }}
.leaflet-control-layers-toggle {{ display: none; }}
@media (max-width: 900px) {{
  #wrap {{ flex-direction: column; }}
  #map {{ flex: none; height: 62vh; }}
  #panel {{ width: auto; border-left: none; border-top: 1px solid #ccc; }}
}}
#notes li {{ color: #a33; }}
</style>
</head>
<body>
<div id="wrap">
<div id="map"></div>
<div id="panel">
<h1>{title}</h1>
<div id="grid"></div>
<p id="ground"></p>
<h2>Results</h2>
<table id="table"></table>
<ul id="notes"></ul>
<p>seed <b id="seed"></b></p>
<h2>Command</h2>
<div id="command"></div>
<h2>Files</h2>
<div id="files"></div>
<div id="profile-box"></div>
{pareto}
<div id="conv-box"><h2>Convergence (best fitness per generation)</h2>
<svg id="convergence" width="100%"></svg></div>
<p style="color:#666">Map data {attribution}. Drawn with Leaflet (BSD-2). Footprints are
simplified to half a cell for drawing; the mission check uses the full vectors.
Click the map for a cell and its lon/lat.</p>
</div>
</div>
<script>{leaflet_js}</script>
<script>window.UAVPATH_DATA = {data};</script>
<script>{app_js}</script>
</body>
</html>
"""


def _pareto_html(rows) -> str:
    if not rows:
        return ""
    risk = f"risk (w={rows[0]['risk_weight']:g})"  # one weight for every row
    head = (
        "<tr><th>weight</th><th>algorithm</th><th>cost (row's w)</th>"
        f"<th>{risk}</th><th>length m</th></tr>"
    )
    body = "".join(
        f"<tr><td>{r['weight']:g}{' *' if r['chosen'] else ''}</td><td>{r['label']}</td>"
        f"<td class='n'>{_fmt(r['cost'], 2)}</td><td class='n'>{_fmt(r['risk'], 2)}</td>"
        f"<td class='n'>{_fmt(r['length_m'], 1)}</td></tr>"
        for r in rows
    )
    return (
        "<h2>Risk weights (cost under each row's weight, risk under one weight for all rows; "
        f"* chosen: the knee)</h2><table id='pareto'>{head}{body}</table>"
    )


def _fmt(v, d) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{d}f}"


def report_html(problem, missions, *, title: str = "uavpath plan", **kw) -> str:
    """The page, one string: Leaflet and the page's script inlined, the data as JSON.

    ``problem`` holds the grid planned on, its start and goal; ``missions`` is the run's
    :class:`~uavpath.pipeline.MissionSet`. ``kw``: ``files`` (names beside the page, linked),
    ``command`` (the command line shown), ``pareto`` (rows of
    :func:`uavpath.pipeline.pareto_rows`), ``layers`` (:func:`map_layers` of the grid, when
    made already).
    """
    from html import escape

    grid = problem.grid
    if grid.georef.kind == "none" or not grid.georef.bbox:
        raise ValueError("an HTML report needs a georeferenced grid")
    data = dict(report_data(problem, missions, **kw))
    raw = {k: data[k] for k in ("buildings", "no_fly") if data[k] is not None}
    for k in raw:
        data[k] = f"@@{k}@@"
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    for k, v in raw.items():  # the layers are JSON text already
        text = text.replace(f'"@@{k}@@"', v)
    # no "<" at all in the data ("</script>" would end it, "<!--<script>" would swallow the
    # next script): JSON has "<" only inside strings, where \u003c means the same
    text = text.replace("<", "\\u003c")
    return _PAGE.format(
        title=escape(title),
        leaflet_css=_offline_css(_asset("leaflet.css")),
        leaflet_js=_asset("leaflet.js"),
        app_js=_asset("report.js"),
        data=text,
        attribution=escape(ATTRIBUTION),
        pareto=_pareto_html(kw.get("pareto", ())),
    )


def report_page(target: str | Path) -> Path:
    """The report page of ``target``: a plan's ``--out`` folder (its ``report.html``) or a
    page itself (``.html``, ``.htm``).

    Raises
    ------
    UavpathError
        ``target`` is missing, a folder without a ``report.html``, or a file that is no page.
    """
    target = Path(target)
    if target.is_dir():
        page = target / "report.html"
        if not page.is_file():
            raise UavpathError(
                f"no report.html in {target}: uavpath plan ... --out {target} writes one "
                "(on a map with a georeference; a Moving AI .map has none)"
            )
    elif target.is_file():
        if target.suffix.lower() not in (".html", ".htm"):
            raise UavpathError(f"{target} is not a report: give a plan's --out folder or its .html")
        page = target
    else:
        raise UavpathError(f"not found: {target}")
    return page
