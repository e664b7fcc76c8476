"""The vector check: a flown mission measured against the real footprints, in metres.

The grid is only a means; a mission is safe when its flown legs (straight lines between
consecutive positions of a :class:`~uavpath.mission.read.FlightPath`, the vertical takeoff
and landing included) keep the margin from every obstacle polygon. Legs are projected to a
metric CRS (the grid's UTM zone) and measured with shapely against an STRtree of the
footprints and no-fly zones. A leg's clearance is the distance to the nearest obstacle, or,
when it enters one, minus the depth it reaches inside (how far from the boundary its deepest
point is, sampled every 0.25 m), so that "up to 4 m inside" reads as -4.

Besides the legs, a flight's areas (:class:`~uavpath.mission.read.Region`: a loiter circle and
its ways out) are measured the same way, each as the convex hull of its points in the metric
CRS, at the lowest altitude flown in it; their depth inside an obstacle is sampled along the
boundary of the overlap every 0.25 m and at the centre of its pole of inaccessibility (a
lower bound). A ``.plan``'s own geofence is part of the check: an exclusion fence is an
obstacle like a no-fly zone (entering it is unsafe, and the margin is kept from it, as from
the no-fly zones uavpath writes there), and every leg and area must lie inside every
inclusion fence (within the tolerance; no margin: being inside by any distance keeps the
fence, and uavpath's own inclusion fence is the grid's outline, whose edge cells a path may
use). Every inclusion fence, not their union: ArduPilot breaches on leaving any of them by
default (PX4 and ArduPilot's union option accept more), so a flight passed here keeps the
fence under either rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyproj
import shapely

from ..errors import MapError, ParameterError
from ..world.load import NO_FLY_SEGMENT_DEG
from ..world.obstacles import BUILDING, NO_FLY, Obstacles

__all__ = ["LegCheck", "CheckReport", "check_flight", "check_mission", "TOLERANCE_M"]

#: A leg may pass this much closer than the margin (rounding of written coordinates).
TOLERANCE_M = 0.01
_DEPTH_STEP_M = 0.25


@dataclass(frozen=True)
class LegCheck:
    """One straight leg of a flight, or one of its areas.

    Attributes
    ----------
    index : int
        0-based, leg ``i`` joins positions ``i`` and ``i + 1``; the areas come after the legs.
    start, end : str
        Labels of its two positions ("takeoff", "wp 3", "land", ...); for an area its label
        ("loiter 3 circle") and that of the position it leads to ("wp 4", or "").
    length_m : float
        Horizontal length, metres (0 for a vertical leg); for an area, its perimeter.
    alt_m : (float, float)
        Altitudes of its ends, metres above the takeoff point (NaN when unknown); for an
        area the lowest and highest altitude flown in it.
    clearance_m : float
        Distance to the nearest obstacle, metres; negative when the leg enters one (minus
        the depth reached). ``inf`` when there is no obstacle at all.
    nearest : str or None
        Id of the nearest obstacle (OSM id or ``no-fly N``).
    crossed : tuple of str
        Buildings the leg enters or touches.
    no_fly : tuple of str
        No-fly zones the leg enters or touches.
    below_roof : tuple of str
        Buildings within the margin of the leg whose known height is at least the leg's
        lowest altitude: a collision in three dimensions too.
    ok : bool
        ``clearance_m >= margin - tolerance``, the leg enters no obstacle, leaves no
        inclusion fence and goes nowhere below the takeoff point.
    outside : tuple of str
        Inclusion fences of the mission file that the leg leaves.
    kind : str
        ``"leg"`` or ``"area"``.
    """

    index: int
    start: str
    end: str
    length_m: float
    alt_m: tuple[float, float]
    clearance_m: float
    nearest: str | None
    crossed: tuple[str, ...]
    no_fly: tuple[str, ...]
    below_roof: tuple[str, ...]
    ok: bool
    outside: tuple[str, ...] = ()
    kind: str = "leg"

    def to_dict(self) -> dict:
        def num(v):
            return None if not math.isfinite(v) else round(float(v), 4)

        return {
            "index": self.index,
            "kind": self.kind,
            "from": self.start,
            "to": self.end,
            "length_m": num(self.length_m),
            "alt_m": [num(a) for a in self.alt_m],
            "clearance_m": num(self.clearance_m),
            "nearest": self.nearest,
            "crossed": list(self.crossed),
            "no_fly": list(self.no_fly),
            "below_roof": list(self.below_roof),
            "outside": list(self.outside),
            "ok": self.ok,
        }


@dataclass(frozen=True)
class CheckReport:
    """The verdict on one flight.

    Attributes
    ----------
    legs : tuple of LegCheck
    margin_m : float
        The clearance every leg must keep, metres.
    tolerance_m : float
    min_clearance_m : float
        Smallest leg clearance (``inf`` without obstacles or legs).
    worst : int or None
        Index of the leg with the smallest clearance.
    safe : bool
        Every leg keeps the margin (within the tolerance).
    """

    legs: tuple[LegCheck, ...]
    margin_m: float
    tolerance_m: float
    min_clearance_m: float
    worst: int | None
    safe: bool

    @property
    def crossed(self) -> tuple[str, ...]:
        """Buildings entered by any leg, in order of first entry."""
        return tuple(dict.fromkeys(b for leg in self.legs for b in leg.crossed))

    @property
    def no_fly(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(z for leg in self.legs for z in leg.no_fly))

    @property
    def below_roof(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(b for leg in self.legs for b in leg.below_roof))

    @property
    def outside(self) -> tuple[str, ...]:
        """Inclusion fences of the mission file that a leg or area leaves."""
        return tuple(dict.fromkeys(f for leg in self.legs for f in leg.outside))

    def _counts(self) -> str:
        areas = sum(leg.kind == "area" for leg in self.legs)
        n = len(self.legs) - areas
        area = f" and {areas} area" + ("s" if areas > 1 else "") if areas else ""
        return f"{n} legs{area}"

    def message(self) -> str:
        """One line: the verdict and, when unsafe, the worst leg and what it hits."""
        if self.safe:
            c = self.min_clearance_m
            shown = "no obstacle" if not math.isfinite(c) else f"min clearance {c:.2f} m"
            return f"safe: {self._counts()}, {shown} (margin {self.margin_m:g} m)"
        leg = self.legs[self.worst]
        if leg.ok:  # unsafe for another reason than clearance: the first leg that is not ok
            leg = next(x for x in self.legs if not x.ok)
        what = f"{leg.kind} {leg.index} ({leg.start} -> {leg.end or 'end'})"
        bad = sum(not x.ok for x in self.legs)
        low = min(leg.alt_m)
        if low < -self.tolerance_m:
            return (
                f"unsafe: {what} goes {-low:g} m below the takeoff point (flat ground "
                f"assumed); {bad} of {self._counts()} unsafe"
            )
        if leg.crossed or leg.no_fly:
            names = [*leg.no_fly, *(f"building {b}" for b in leg.crossed)]
            # One line stays readable: a loiter's disc can hold hundreds of buildings.
            more = f" and {len(names) - 5} more" if len(names) > 5 else ""
            hit = ", ".join(names[:5]) + more
            verb = f"enters {hit} (up to {max(0.0, -leg.clearance_m):.2f} m inside)"
        elif leg.outside:
            return (
                f"unsafe: {what} leaves {', '.join(leg.outside)}; {bad} of {self._counts()} unsafe"
            )
        else:
            verb = f"passes {leg.clearance_m:.2f} m from {leg.nearest}"
        return (
            f"unsafe: {what} {verb}, below the margin of {self.margin_m:g} m; "
            f"{bad} of {self._counts()} unsafe"
        )

    def table(self) -> list[str]:
        """The report as text lines: one row per leg and area, the lists, the verdict last."""
        width = max([10, *(len(x) + 2 for leg in self.legs for x in (leg.start, leg.end))])
        lines = [
            f"{'leg':>4}  {'from':<{width}}{'to':<{width}}{'length m':>10}{'alt m':>14}"
            f"{'clearance m':>13}  nearest"
        ]
        for leg in self.legs:
            alt = "-".join("?" if a != a else f"{a:g}" for a in leg.alt_m)
            c = "-" if leg.clearance_m == float("inf") else f"{leg.clearance_m:.2f}"
            if leg.ok:
                flag = ""
            elif leg.crossed or leg.no_fly:
                flag = "  ENTERS"
            elif leg.outside:
                flag = "  LEAVES " + ", ".join(leg.outside)
            else:
                flag = "  TOO CLOSE"
            name = f"{leg.index:>4}" if leg.kind == "leg" else f"{'a' + str(leg.index):>4}"
            lines.append(
                f"{name}  {leg.start:<{width}}{leg.end or '-':<{width}}{leg.length_m:>10.1f}"
                f"{alt:>14}"
                f"{c:>13}  {leg.nearest or '-'}{flag}"
            )
        for label, items in (
            ("buildings crossed", self.crossed),
            ("no-fly zones entered", self.no_fly),
            ("inclusion fences left", self.outside),
            ("buildings as high as a leg passing within the margin", self.below_roof),
        ):
            lines.append(f"{label}: {', '.join(items) if items else 'none'}")
        return lines

    def to_dict(self) -> dict:
        c = self.min_clearance_m
        return {
            "safe": self.safe,
            "margin_m": self.margin_m,
            "tolerance_m": self.tolerance_m,
            "min_clearance_m": None if not math.isfinite(c) else round(float(c), 4),
            "worst_leg": self.worst,
            "crossed": list(self.crossed),
            "no_fly": list(self.no_fly),
            "outside": list(self.outside),
            "below_roof": list(self.below_roof),
            "message": self.message(),
            "legs": [leg.to_dict() for leg in self.legs],
        }


def _samples(geom) -> np.ndarray:
    """Points of ``geom``, (K, 2): along its lines every 0.25 m (ends included), its points,
    and for a polygon its boundary and the centre of its largest inscribed circle."""
    from shapely.ops import polylabel

    pts: list[np.ndarray] = []
    for part in shapely.get_parts(geom):
        if part.is_empty:
            continue
        if part.area > 0:
            pts.append(_samples(part.boundary))
            pts.append(shapely.get_coordinates(polylabel(part, tolerance=_DEPTH_STEP_M)))
        elif part.length > 0:
            n = max(3, int(math.ceil(part.length / _DEPTH_STEP_M)) + 1)
            at = shapely.line_interpolate_point(part, np.linspace(0, 1, n), normalized=True)
            pts.append(shapely.get_coordinates(at))
        else:
            pts.append(shapely.get_coordinates(part))
    return np.concatenate(pts).reshape(-1, 2) if pts else np.zeros((0, 2))


def _depth(geom, poly) -> float:
    """How far inside ``poly`` the deepest point of ``geom`` lies, metres (sampled)."""
    inside = shapely.intersection(geom, poly)
    if inside.is_empty:
        return 0.0
    pts = _samples(inside)
    if not len(pts):
        return 0.0
    return float(np.max(shapely.distance(shapely.points(pts), poly.boundary)))


def _fence_obstacles(fences) -> Obstacles:
    """A mission file's exclusion fences as no-fly obstacles (lon/lat, edges densified so
    that they stay straight in lon/lat once projected, as for no-fly zones)."""
    exc = [f for f in fences if not f.inclusion]
    polys = [
        shapely.segmentize(shapely.Polygon(np.column_stack([f.lon, f.lat])), NO_FLY_SEGMENT_DEG)
        for f in exc
    ]
    return Obstacles(
        np.array(polys, dtype=object),
        [f.label for f in exc],
        [NO_FLY] * len(exc),
        [np.nan] * len(exc),
    )


def check_flight(
    flight,
    obstacles: Obstacles,
    crs: str,
    margin_m: float,
    *,
    tolerance_m: float = TOLERANCE_M,
    overfly_clearance_m: float | None = None,
    default_height_m: float | None = None,
) -> CheckReport:
    """Measure every leg and area of ``flight`` against ``obstacles`` and its own geofence.

    Parameters
    ----------
    flight : FlightPath
        Positions in lon/lat with altitudes above the takeoff point; its regions (areas
        checked as a whole) and fences (a ``.plan``'s geofence) are checked too.
    obstacles : Obstacles
        Building footprints and no-fly zones (lon/lat).
    crs : str
        Projected CRS, metres, in which distances are measured (the grid's UTM zone).
    margin_m : float
        Clearance each leg must keep, metres, from every obstacle and exclusion fence.
    tolerance_m : float
        Slack below the margin (rounding of written coordinates), and how far outside an
        inclusion fence a leg may reach.
    overfly_clearance_m : float, optional
        When given, a building whose height (known, else ``default_height_m``) is at least
        this far below a leg's lowest altitude may be overflown by that leg and is left out
        of its check. Without it every building is an obstacle at every altitude, as the
        grid treats them by default. No-fly zones hold at every altitude. A flight whose
        altitudes are not metres above home (``flight.altitude_guesses``) is refused with
        it: such altitudes cannot be compared with building heights.

    Raises
    ------
    ParameterError
        A bad margin, clearance or default height, or a clearance for a flight whose
        altitudes are in another datum (the message starts with ``clearance``).
    MapError
        A position cannot be placed in ``crs``.
    """
    for name, v in (
        ("margin", margin_m),
        ("clearance", overfly_clearance_m),
        ("default_height", default_height_m),
    ):
        if v is not None and not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ParameterError(f"{name} must be a finite number of metres >= 0, got {v!r}")
    guesses = tuple(getattr(flight, "altitude_guesses", ()))
    if overfly_clearance_m is not None and guesses:
        raise ParameterError(
            f"clearance needs altitudes in metres above home, and {flight.source} has "
            f"{guesses[0]}: unverifiable until terrain data is used (without it every "
            "building is an obstacle at every altitude)"
        )
    fences = tuple(getattr(flight, "fences", ()))
    if any(not f.inclusion for f in fences):
        obstacles = Obstacles.concat(obstacles, _fence_obstacles(fences))
    lon = np.asarray(flight.lon, float)
    lat = np.asarray(flight.lat, float)
    alt = np.asarray(flight.alt, float)
    tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)

    def project(lo, la):
        x, y = (np.asarray(v, float) for v in tr.transform(lo, la))
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            k = int(np.argmin(np.isfinite(x) & np.isfinite(y)))
            raise MapError(
                f"position ({lo[k]:g}, {la[k]:g}) cannot be placed in {crs}: the mission "
                "(or the grid's georeference) is not where the map is"
            )
        return x, y

    x, y = project(lon, lat)
    polys = obstacles.metric(crs) if len(obstacles) else np.zeros(0, object)
    kinds = np.array(obstacles.kinds, dtype=object)
    heights = np.asarray(obstacles.heights, float)
    if default_height_m is not None:
        heights = np.where(np.isnan(heights), default_height_m, heights)
    trees: dict[bytes, tuple[shapely.STRtree, np.ndarray]] = {}
    inclusions = []
    for f in fences:
        if f.inclusion:
            ring = shapely.segmentize(
                shapely.Polygon(np.column_stack([f.lon, f.lat])), NO_FLY_SEGMENT_DEG
            )
            metric = shapely.transform(
                ring, lambda c: np.column_stack(tr.transform(c[:, 0], c[:, 1]))
            )
            inclusions.append((f.label, shapely.buffer(metric, tolerance_m)))

    def tree_for(low_alt: float):
        keep = np.ones(len(polys), dtype=bool)
        if overfly_clearance_m is not None and math.isfinite(low_alt):
            # NaN heights compare False: unknown buildings stay obstacles.
            # Overflown when lower than altitude - clearance, the grid's rule.
            over = heights < low_alt - overfly_clearance_m
            keep = ~over | (kinds == NO_FLY)
        key = np.packbits(keep).tobytes()
        if key not in trees:
            idx = np.nonzero(keep)[0]
            trees[key] = (shapely.STRtree(polys[idx]), idx)
        return trees[key]

    def measure(i, kind, start, end, geom, ends) -> LegCheck:
        # An end without altitude may be on the ground (KML's default): take 0 for the
        # overfly rule, never the other end's altitude.
        low = float(np.min(ends)) if np.isfinite(ends).all() else 0.0
        tree, idx = tree_for(low)
        clearance, nearest = math.inf, None
        crossed: list[str] = []
        zones: list[str] = []
        roof: list[str] = []
        if len(idx):
            near, dist = tree.query_nearest(geom, return_distance=True, all_matches=False)
            clearance = float(dist[0])
            nearest = obstacles.ids[idx[near[0]]]
            hit = idx[tree.query(geom, predicate="intersects")]
            depth = 0.0
            for j in sorted(hit, key=lambda j: obstacles.ids[j]):
                (zones if kinds[j] == NO_FLY else crossed).append(obstacles.ids[j])
                depth = max(depth, _depth(geom, polys[j]))
            if len(hit):
                clearance = -depth
            if math.isfinite(low):
                close = idx[tree.query(geom, predicate="dwithin", distance=margin_m)]
                roof = sorted(
                    obstacles.ids[j]
                    for j in close
                    if kinds[j] == BUILDING and heights[j] >= low  # NaN: False
                )
        outside = tuple(label for label, poly in inclusions if not shapely.covered_by(geom, poly))
        return LegCheck(
            index=i,
            start=start,
            end=end,
            length_m=float(geom.length),
            alt_m=(float(ends[0]), float(ends[-1])),
            clearance_m=clearance,
            nearest=nearest,
            crossed=tuple(crossed),
            no_fly=tuple(zones),
            below_roof=tuple(roof),
            # Entering or touching an obstacle is unsafe whatever the margin, and so are
            # leaving a fence and a position below the takeoff point (flat ground:
            # underground).
            ok=clearance >= margin_m - tolerance_m
            and not crossed
            and not zones
            and not outside
            and not (np.nan_to_num(ends, nan=0.0) < -tolerance_m).any(),
            outside=outside,
            kind=kind,
        )

    labels = tuple(flight.labels)
    if len(lon) == 1:  # one position: check it as a point (a degenerate leg)
        alt = np.r_[alt, alt]
        x, y = np.r_[x, x], np.r_[y, y]
        labels = labels * 2
    legs = []
    for i in range(len(x) - 1):
        a, b = (x[i], y[i]), (x[i + 1], y[i + 1])
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        geom = shapely.LineString([a, b]) if length > 1e-9 else shapely.Point(a)
        legs.append(measure(i, "leg", labels[i], labels[i + 1], geom, alt[i : i + 2]))
    for region in getattr(flight, "regions", ()):
        rx, ry = project(region.lon, region.lat)
        hull = shapely.convex_hull(shapely.multipoints(np.column_stack([rx, ry])))
        ends = np.array(region.alt_m, float)
        legs.append(measure(len(legs), "area", region.label, region.end, hull, ends))
    if legs:
        worst = int(np.argmin([leg.clearance_m for leg in legs]))
        min_c = legs[worst].clearance_m
    else:
        worst, min_c = None, math.inf
    safe = all(leg.ok for leg in legs)
    return CheckReport(tuple(legs), float(margin_m), tolerance_m, float(min_c), worst, safe)


def check_mission(grid, mission, *, tolerance_m: float = TOLERANCE_M) -> CheckReport | None:
    """Check a mission planned on ``grid`` against the grid's own vector obstacles.

    The required clearance is the grid's metric margin (0 for a margin in cells: the legs
    must then at least not touch a footprint). With a flight altitude, a leg may overfly the
    buildings the grid left out (lower than its altitude minus the vertical clearance). None
    when the grid holds no vectors (a Moving AI map or an ``.npz`` saved without them).
    """
    if grid.obstacles is None or grid.georef.kind == "none":
        return None
    margin = grid.margin_m if grid.margin_m is not None else 0.0
    overfly = default = None
    if grid.meta.get("altitude_m") is not None:
        # The grid left out buildings below the flight; the check keeps them for the legs
        # that fly lower than their roofs (the climb and the landing).
        overfly = float(grid.meta.get("clearance_m") or 0.0)
        default = grid.meta.get("default_height_m")
    return check_flight(
        mission.flight(),
        grid.obstacles,
        grid.georef.metric_crs,
        margin,
        tolerance_m=tolerance_m,
        overfly_clearance_m=overfly,
        default_height_m=default,
    )
