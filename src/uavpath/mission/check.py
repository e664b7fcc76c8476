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
from ..values import finite_or_none
from ..world.load import NO_FLY_SEGMENT_DEG
from ..world.obstacles import BUILDING, NO_FLY, Obstacles

__all__ = [
    "LegCheck",
    "CheckReport",
    "Vertical",
    "check_flight",
    "check_mission",
    "TOLERANCE_M",
    "SPOT_DISTANCE_M",
]

#: A leg may pass this much closer than the margin (rounding of written coordinates).
TOLERANCE_M = 0.01
_DEPTH_STEP_M = 0.25
#: A leg whose line in latitude and longitude bends further than this from its metric line
#: is checked as the area between the two (see _as_flown): the check's own sampling step,
#: reached by a leg of 2.7 km at 60 N, 3.3 km at 44 N, 4.6 km at 30 N.
_BEND_M = _DEPTH_STEP_M
#: Without a terrain, a spot height of the map this close to a leg (horizontally, metres)
#: and higher than the leg (its altitudes made AMSL by _spot_base) makes the leg unsafe:
#: a spot marks a local top, and within a few hundred metres of a summit the ground is
#: still far above the flat plane assumed. Monaco's SRTM ground on a circle 500 m around
#: the 550 m Tete de Chien (n1092139406) is 128 to 541 m AMSL, 305 m at the median
#: (tests/test_cli_terrain.py measures it), while a spot further off says less of a route.
SPOT_DISTANCE_M = 500.0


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
    ground_m : float
        Over a terrain: the least height above the ground along the leg (or over the
        area), metres; for a ground contact (:attr:`contact`) the height of its upper end.
        NaN without a terrain.
    roof_m : float
        Over a terrain: the least height of the leg above the roofs it passes within the
        horizontal margin of (buildings it overflies), metres; ``inf`` where none.
    agl_max_m : float
        Over a terrain: the greatest height above the ground, metres (the ceiling's test).
    contact : bool
        A vertical takeoff from home or landing: it may touch the ground, not go under it.
    spot : str or None
        Without a terrain: the spot height of the map that shows the ground near the leg
        higher than the leg, said in words (see :func:`check_flight`); None when none does.
    unknown_ground : bool
        Over a terrain: the leg reaches ground the DEM does not know (its voids): its
        heights above the ground (``ground_m``, ``agl_max_m``) are those of its part over
        known ground, by which alone it is judged (NaN when no part is; the flight is then
        unverifiable, unless it is unsafe).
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
    ground_m: float = math.nan
    roof_m: float = math.inf
    agl_max_m: float = math.nan
    contact: bool = False
    spot: str | None = None
    unknown_ground: bool = False

    def to_dict(self) -> dict:
        def num(v):
            return finite_or_none(v, 4)

        vertical = (
            {
                "ground_m": num(self.ground_m),
                "roof_m": num(self.roof_m),
                "agl_max_m": num(self.agl_max_m),
                "ground_contact": self.contact,
            }
            if math.isfinite(self.ground_m)
            else {}
        )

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
            **vertical,
            **({"spot": self.spot} if self.spot else {}),
            **({"unknown_ground": True} if self.unknown_ground else {}),
            "ok": self.ok,
        }


@dataclass(frozen=True)
class Vertical:
    """What a check over a terrain found in the vertical (every height in metres).

    Attributes
    ----------
    clearance_m, ceiling_m : float
        The vertical clearance required above the ground and roofs, and the ceiling above
        the ground.
    min_ground_m, min_roof_m, max_agl_m : float
        The least height above the ground (ground contacts left out), above the roofs
        overflown within the margin (``inf``: none), and the greatest above the ground.
    ground_leg, roof_leg, agl_leg : int or None
        The legs (indices into :attr:`CheckReport.legs`) that set them.
    datum : str
        What the terrain's heights, and the flight's AMSL altitudes, are above.
    """

    clearance_m: float
    ceiling_m: float
    min_ground_m: float
    ground_leg: int | None
    min_roof_m: float
    roof_leg: int | None
    max_agl_m: float
    agl_leg: int | None
    datum: str

    def to_dict(self) -> dict:
        def num(v):
            return finite_or_none(v, 4)

        return {
            "vertical_clearance_m": self.clearance_m,
            "ceiling_m": self.ceiling_m,
            "min_height_above_ground_m": num(self.min_ground_m),
            "min_height_above_ground_leg": self.ground_leg,
            "min_height_above_roofs_m": num(self.min_roof_m),
            "min_height_above_roofs_leg": self.roof_leg,
            "max_height_above_ground_m": num(self.max_agl_m),
            "max_height_above_ground_leg": self.agl_leg,
            "datum": self.datum,
        }

    def line(self) -> str:
        roof = "no roof overflown" if not math.isfinite(self.min_roof_m) else (
            f"{self.min_roof_m:.2f} m above roofs (leg {self.roof_leg})"
        )  # fmt: skip
        low = (
            "no leg off the ground"
            if self.ground_leg is None
            else (f"min {self.min_ground_m:.2f} m above ground (leg {self.ground_leg})")
        )  # fmt: skip  (a takeoff and landing only: they stand on the ground)
        return (
            f"{low}, {roof}, "
            f"max {self.max_agl_m + 0.0:.2f} m above ground (leg {self.agl_leg}; clearance "
            f"{self.clearance_m:g} m, ceiling {self.ceiling_m:g} m)"
        )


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
        Every leg keeps the margin (within the tolerance), and the flight is verified.
    vertical : Vertical or None
        Over a terrain, the heights above the ground and roofs; None without one.
    unverified : str or None
        Why a flight whose every leg is ok as far as is known is not safe all the same: it
        flies over ground the DEM does not know (its voids, :attr:`Terrain.unknown
        <uavpath.world.terrain.Terrain.unknown>`), one line; None otherwise (a flight with
        an unsafe leg is unsafe, whatever the voids hold).
    """

    legs: tuple[LegCheck, ...]
    margin_m: float
    tolerance_m: float
    min_clearance_m: float
    worst: int | None
    safe: bool
    vertical: Vertical | None = None
    unverified: str | None = None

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
        return f"{n} leg{'' if n == 1 else 's'}{area}"

    def message(self) -> str:
        """One line: the verdict and, when unsafe, the worst leg and what it hits."""
        if self.unverified is not None:
            return f"unverifiable: {self.unverified}"
        if self.safe:
            c = self.min_clearance_m
            shown = "no obstacle" if not math.isfinite(c) else f"min clearance {c:.2f} m"
            v = "" if self.vertical is None else "; " + self.vertical.line()
            return f"safe: {self._counts()}, {shown} (margin {self.margin_m:g} m){v}"
        leg = self.legs[self.worst]
        if leg.ok:  # unsafe for another reason than clearance: the first leg that is not ok
            leg = next(x for x in self.legs if not x.ok)
        what = f"{leg.kind} {leg.index} ({leg.start} -> {leg.end or 'end'})"
        bad = sum(not x.ok for x in self.legs)
        low = min(leg.alt_m)
        v = self.vertical
        if v is not None and not _vertical_ok(leg, v, self.tolerance_m):
            # the leg that goes deepest under the clearance (or highest over the ceiling)
            bad_v = [x for x in self.legs if not _vertical_ok(x, v, self.tolerance_m)]
            low_v = [x for x in bad_v if x.agl_max_m <= v.ceiling_m + self.tolerance_m]
            leg = (
                min(low_v, key=lambda x: x.ground_m)
                if low_v
                else max(bad_v, key=lambda x: x.agl_max_m)
            )
            what = f"{leg.kind} {leg.index} ({leg.start} -> {leg.end or 'end'})"
            if leg.agl_max_m > v.ceiling_m + self.tolerance_m:
                why = (
                    f"reaches {leg.agl_max_m:.2f} m above the ground, over the ceiling of "
                    f"{v.ceiling_m:g} m"
                )
            elif leg.contact or leg.ground_m < -self.tolerance_m:
                why = f"goes {max(0.0, -leg.ground_m):.2f} m under the ground"
            else:
                why = (
                    f"passes {leg.ground_m:.2f} m above the ground, under the clearance of "
                    f"{v.clearance_m:g} m"
                )
            return f"unsafe: {what} {why}; {bad} of {self._counts()} unsafe"
        spotted = [x for x in self.legs if x.spot]
        if spotted and (leg.ok or leg.spot):
            leg = spotted[0]
            what = f"{leg.kind} {leg.index} ({leg.start} -> {leg.end or 'end'})"
            return f"unsafe: {what} {leg.spot}; {bad} of {self._counts()} unsafe"
        if v is None and low < -self.tolerance_m:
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
            f"{'leg':>4}  {'from':<{width}}{'to':<{width}}{'length m':>10}{'alt m':>17}"
            f"{'clearance m':>13}  nearest"
        ]
        for leg in self.legs:
            # to a decimetre, " to " between (a "-" ran into a negative altitude, and %g
            # printed 1.13606e-24 for a takeoff's rounding)
            alt = " to ".join("?" if a != a else f"{a + 0.0:.1f}" for a in leg.alt_m)
            c = "-" if leg.clearance_m == float("inf") else f"{leg.clearance_m:.2f}"
            if leg.ok:
                flag = "  GROUND UNKNOWN" if leg.unknown_ground else ""
            elif leg.crossed or leg.no_fly:
                flag = "  ENTERS"
            elif leg.outside:
                flag = "  LEAVES " + ", ".join(leg.outside)
            elif leg.spot:
                flag = "  SPOT HEIGHT"
            elif self.vertical is not None and not _vertical_ok(leg, self.vertical, 0.0):
                flag = "  LOW" if leg.agl_max_m <= self.vertical.ceiling_m else "  HIGH"
            else:
                flag = "  TOO CLOSE"
            if not leg.ok and leg.unknown_ground:
                flag += " (ground partly unknown)"
            name = f"{leg.index:>4}" if leg.kind == "leg" else f"{'a' + str(leg.index):>4}"
            lines.append(
                f"{name}  {leg.start:<{width}}{leg.end or '-':<{width}}{leg.length_m:>10.1f}"
                f" {alt:>16}"
                f"{c:>13}  {leg.nearest or '-'}{flag}"
            )
        for label, items in (
            ("buildings crossed", self.crossed),
            ("no-fly zones entered", self.no_fly),
            ("inclusion fences left", self.outside),
            ("buildings as high as a leg passing within the margin", self.below_roof),
        ):
            lines.append(f"{label}: {', '.join(items) if items else 'none'}")
        if self.vertical is not None:
            lines.append(f"over the terrain ({self.vertical.datum}): {self.vertical.line()}")
        return lines

    def to_dict(self) -> dict:
        c = self.min_clearance_m
        return {
            "safe": self.safe,
            "unverified": self.unverified,
            "margin_m": self.margin_m,
            "tolerance_m": self.tolerance_m,
            "min_clearance_m": None if not math.isfinite(c) else round(float(c), 4),
            "worst_leg": self.worst,
            "crossed": list(self.crossed),
            "no_fly": list(self.no_fly),
            "outside": list(self.outside),
            "below_roof": list(self.below_roof),
            **({} if self.vertical is None else {"vertical": self.vertical.to_dict()}),
            "message": self.message(),
            "legs": [leg.to_dict() for leg in self.legs],
        }


def _vertical_ok(leg: LegCheck, v: Vertical, tolerance_m: float) -> bool:
    """The leg keeps the vertical clearance above the ground (a ground contact: is never
    under it) and stays under the ceiling; a leg over unknown ground is not judged by
    heights nobody knows (:attr:`LegCheck.unknown_ground`)."""
    if leg.unknown_ground and not math.isfinite(leg.ground_m):
        return True  # no part of it over known ground: nothing to judge it by
    if not math.isfinite(leg.ground_m):
        return False
    need = -tolerance_m if leg.contact else v.clearance_m - tolerance_m
    return leg.ground_m >= need and leg.agl_max_m <= v.ceiling_m + tolerance_m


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
    terrain=None,
    ceiling_m: float | None = None,
    spots=(),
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
    terrain : Terrain, optional
        The ground (:func:`~uavpath.world.terrain.read_terrain`, covering the flight and the
        margin around it): every leg is then a 3D segment in metres AMSL. Altitudes above
        home are taken above the ground at home (the DEM's, where the vehicle arms), AMSL
        ones as they are. A leg is safe when, along its whole length, it stays at least
        ``overfly_clearance_m`` (default 0) above the terrain (exactly, for the DEM's
        surface) and under ``ceiling_m`` above it; a vertical takeoff from home or landing
        may touch the ground. A building's top is the highest ground under its footprint
        plus its height; a leg may overfly it when the top plus the clearance is below the
        leg's lowest altitude, else it is an obstacle with the margin, as above.
    ceiling_m : float, optional
        With ``terrain``: the highest a leg may be above the ground, metres (default
        :data:`~uavpath.world.mapoptions.DEFAULT_CEILING_M`).
    spots : sequence of Spot, optional
        Without ``terrain``: the map's spot heights (:class:`~uavpath.world.osm.Spot`). The
        ground is taken as flat at home's height, and relative altitudes made AMSL with home
        at the lowest of them or the file's lower home altitude (:func:`_spot_base`; the
        cautious choice: the flight is then lowest); a leg (other than the climb from home
        and the landing) with a spot within :data:`SPOT_DISTANCE_M` whose elevation plus
        ``overfly_clearance_m`` (default 0) reaches the leg's lowest altitude is unsafe: the
        spot shows ground there as high as the flight, and nothing else would tell.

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
    if ceiling_m is not None and not (math.isfinite(ceiling_m) and ceiling_m > 0):
        raise ParameterError(f"ceiling must be a finite number of metres > 0, got {ceiling_m!r}")
    if terrain is None and ceiling_m is not None:
        raise ParameterError("ceiling needs a terrain: it is a height above the ground")
    if terrain is None and overfly_clearance_m is not None and guesses:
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
    offset: float | np.ndarray = 0.0
    if terrain is not None:
        offset = _amsl_offset(flight, terrain, tolerance_m)
        alt = alt + offset
    # Where the vehicle stands (home before the takeoff, the end of a landing): over a
    # terrain on the ground the DEM gives, whatever altitude the file states there: a
    # landing descends until it touches down (its item's altitude is unused), and an AMSL
    # file's home altitude may be another datum's (a GPS ellipsoidal height). Taken from the
    # file, a landing below home ended at home's height, and a home row above the ground
    # lifted the climb: buildings beside them were overflown.
    labels = tuple(flight.labels)
    lon, lat, alt, labels = _from_the_ground(flight, lon, lat, alt, labels, terrain, tolerance_m)
    grounded = _grounded(flight, lon, lat, alt, labels, terrain, tolerance_m)
    if terrain is not None:
        from ..world.mapoptions import DEFAULT_CEILING_M

        if grounded.any():
            alt = alt.copy()
            alt[grounded] = np.asarray(terrain.stand_at(lon[grounded], lat[grounded]), float)
        overfly_clearance_m = 0.0 if overfly_clearance_m is None else overfly_clearance_m
        ceiling_m = DEFAULT_CEILING_M if ceiling_m is None else ceiling_m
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
    if terrain is not None:  # tops, metres AMSL (inf: unknown height, or a no-fly zone)
        heights = _tops_near(terrain, obstacles, flight, margin_m, default_height_m)

        roofs = np.flatnonzero((kinds == BUILDING) & np.isfinite(heights))
        roof_tree = shapely.STRtree(polys[roofs]) if len(roofs) else None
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

    # The overfly rule keeps a building when it is not below the leg's lowest altitude less
    # the clearance: which ones are kept depends only on how many known heights lie below
    # that (the leg's rank), so a leg's obstacles are a suffix ``order[rank:]`` of the
    # ranking. Over a terrain nearly every leg has a rank of its own (tops are AMSL), and a
    # tree per rank rebuilt the whole set ~900 times for 30 missions (8.4 s of 15.6); a
    # suffix is instead the union of at most ~2 log2(n) aligned blocks of the ranking, each
    # with a tree built once.
    overfly = overfly_clearance_m is not None
    # no-fly zones and unknown (NaN) heights are never overflown: they sort last
    key = np.where(kinds == NO_FLY, np.inf, np.nan_to_num(heights, nan=np.inf))
    order = np.argsort(key, kind="stable")
    ranked = key[order]
    n_obstacles = len(order)
    trees: dict[tuple[int, int], tuple[shapely.STRtree, np.ndarray]] = {}

    def blocks(rank: int) -> list[tuple[int, int]]:
        """``order[rank:]`` as blocks ``[a, b)`` of the ranking: the whole ranking for rank
        0, else blocks whose size is the largest power of two dividing ``a`` that fits."""
        if rank == 0:
            return [(0, n_obstacles)] if n_obstacles else []
        out, a = [], rank
        while a < n_obstacles:
            size = a & -a
            while a + size > n_obstacles:
                size //= 2
            out.append((a, a + size))
            a += size
        return out

    def tree_of(block: tuple[int, int]):
        """The obstacles of a block (their indices, ascending) and their tree."""
        if block not in trees:
            idx = np.sort(order[block[0] : block[1]])
            trees[block] = (shapely.STRtree(polys[idx]), idx)
        return trees[block]

    def measure(items) -> list[LegCheck]:
        """Every leg or area ``(index, kind, start, end, geom, ends)``, in vectorised calls
        per group of legs sharing a tree (10,000 legs one call at a time took 21.5 s)."""
        n = len(items)
        if not n:
            return []
        geoms = np.array([it[4] for it in items], dtype=object)
        # the two altitudes of each leg (an area's lowest and highest), metres
        ends = np.array([np.asarray(it[5], float)[[0, -1]] for it in items]).reshape(n, 2)
        # An end without altitude may be on the ground (KML's default): take 0 for the
        # overfly rule, never the other end's altitude. So every leg has a finite low.
        low = np.where(np.isfinite(ends).all(axis=1), ends.min(axis=1), 0.0)
        under = (np.nan_to_num(ends, nan=0.0) < -tolerance_m).any(axis=1)
        rank = np.zeros(n, dtype=np.int64)
        if overfly:
            # Overflown when lower than altitude - clearance, the grid's rule.
            rank = np.searchsorted(ranked, low - overfly_clearance_m, side="left")
        clearance = np.full(n, math.inf)
        nearest: list[str | None] = [None] * n
        crossed: list[list[str]] = [[] for _ in range(n)]
        zones: list[list[str]] = [[] for _ in range(n)]
        roof: list[list[str]] = [[] for _ in range(n)]
        by_block: dict[tuple[int, int], list[int]] = {}
        for r in np.unique(rank):
            legs_r = np.flatnonzero(rank == r).tolist()
            for block in blocks(int(r)):
                by_block.setdefault(block, []).extend(legs_r)
        near_leg, near_obs, near_d, hits, closes = [], [], [], [], []
        for block, members in by_block.items():
            tree, idx = tree_of(block)
            legs_b = np.array(members, dtype=np.int64)
            g = geoms[legs_b]
            near, dist = tree.query_nearest(g, return_distance=True, all_matches=True)
            near_leg.append(legs_b[near[0]])
            near_obs.append(idx[near[1]])
            near_d.append(dist)
            hit = tree.query(g, predicate="intersects")
            hits.append(np.stack([legs_b[hit[0]], idx[hit[1]]]))
            close = tree.query(g, predicate="dwithin", distance=margin_m)
            closes.append(np.stack([legs_b[close[0]], idx[close[1]]]))
        if by_block:
            # The nearest over a leg's blocks; among equally near ones the first obstacle.
            leg_i, obs_i, d = (np.concatenate(a) for a in (near_leg, near_obs, near_d))
            first = np.lexsort((obs_i, d, leg_i))
            leg_i, obs_i, d = leg_i[first], obs_i[first], d[first]
            lead = np.ones(len(leg_i), dtype=bool)  # each leg's first (none: all empty)
            lead[1:] = leg_i[1:] != leg_i[:-1]
            clearance[leg_i[lead]] = d[lead]
            for k, j in zip(leg_i[lead], obs_i[lead], strict=True):
                nearest[k] = obstacles.ids[j]
            hit_pairs = np.concatenate(hits, axis=1)
            close_pairs = np.concatenate(closes, axis=1)
        else:
            hit_pairs = close_pairs = np.zeros((2, 0), dtype=np.int64)
        depth: dict[int, float] = {}
        pairs = sorted(zip(hit_pairs[0].tolist(), hit_pairs[1].tolist(), strict=True),
                       key=lambda p: (p[0], obstacles.ids[p[1]]))  # fmt: skip
        for leg, j in pairs:
            (zones if kinds[j] == NO_FLY else crossed)[leg].append(obstacles.ids[j])
            depth[leg] = max(depth.get(leg, 0.0), _depth(geoms[leg], polys[j]))
        for leg, d_in in depth.items():
            clearance[leg] = -d_in
        for leg, j in zip(close_pairs[0].tolist(), close_pairs[1].tolist(), strict=True):
            if kinds[j] == BUILDING and heights[j] >= low[leg]:  # NaN: False
                roof[leg].append(obstacles.ids[j])
        outside: list[tuple[str, ...]] = [()] * n
        if inclusions:
            inside = [shapely.covered_by(geoms, poly) for _, poly in inclusions]
            outside = [
                tuple(label for (label, _), c in zip(inclusions, inside, strict=True) if not c[k])
                for k in range(n)
            ]
        roof_m = np.full(n, math.inf)
        if terrain is not None and roof_tree is not None:
            pairs = roof_tree.query(geoms, predicate="dwithin", distance=margin_m)
            top = np.full(n, -np.inf)
            np.maximum.at(top, pairs[0], heights[roofs[pairs[1]]])
            held = np.isfinite(top)
            roof_m[held] = low[held] - top[held]
        lengths = shapely.length(np.array([chords.get(it[0], it[4]) for it in items], object))
        out = []
        for k, (i, kind, start, end, _, _) in enumerate(items):
            c = float(clearance[k])
            out.append(
                LegCheck(
                    index=i,
                    start=start,
                    end=end,
                    length_m=float(lengths[k]),
                    alt_m=(float(ends[k][0]), float(ends[k][-1])),
                    clearance_m=c,
                    nearest=nearest[k],
                    crossed=tuple(crossed[k]),
                    no_fly=tuple(zones[k]),
                    below_roof=tuple(sorted(roof[k])),
                    # Entering or touching an obstacle is unsafe whatever the margin, and so
                    # are leaving a fence and, on flat ground (no terrain), a position below
                    # the takeoff point: underground (over a terrain the ground is measured
                    # below).
                    ok=c >= margin_m - tolerance_m
                    and not crossed[k]
                    and not zones[k]
                    and not outside[k]
                    and (terrain is not None or not under[k]),
                    outside=outside[k],
                    kind=kind,
                    roof_m=float(roof_m[k]),
                )
            )
        return out

    if len(lon) == 1:  # one position: check it as a point (a degenerate leg)
        alt = np.r_[alt, alt]
        x, y = np.r_[x, x], np.r_[y, y]
        labels = labels * 2
    items = []
    chords: dict[int, object] = {}
    bends: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # a bent leg's lon/lat line
    if len(x) > 1:
        length = np.hypot(np.diff(x), np.diff(y))
        coords = np.stack([np.column_stack([x[:-1], y[:-1]]), np.column_stack([x[1:], y[1:]])], 1)
        segs = shapely.linestrings(coords)
        points = shapely.points(x[:-1], y[:-1])
        legs_geom = np.where(length > 1e-9, segs, points)
        bent, hulls, bows = _as_flown(lon, lat, project, segs, length)
        legs_geom[bent] = hulls
        bends.update((int(k), bow) for k, bow in zip(bent, bows, strict=True))
        chords.update((int(k), segs[k]) for k in bent)  # a hull's leg is as long as its line
        items = [
            (i, "leg", labels[i], labels[i + 1], legs_geom[i], alt[i : i + 2])
            for i in range(len(x) - 1)
        ]
    for region in getattr(flight, "regions", ()):
        rx, ry = project(region.lon, region.lat)
        hull = shapely.convex_hull(shapely.multipoints(np.column_stack([rx, ry])))
        if region.at:
            # bounded by its positions as the check takes them: one on the ground (home
            # before the takeoff, a landing) at the DEM's ground, not the file's altitude
            bound = alt[list(region.at)]
            ends = np.array([bound.min(), bound.max()])
        else:  # (a mixed flight's area without its positions: at its lowest offset)
            ends = np.array(region.alt_m, float) + np.min(offset)
        items.append((len(items), "area", region.label, region.end, hull, ends))
    legs = measure(items)
    geoms = [it[4] for it in items]
    if terrain is None and len(spots):
        base, why = _spot_base(flight, spots)
        clearance = overfly_clearance_m or 0.0
        legs = _against_spots(legs, geoms, grounded, spots, project, clearance, base, why)
    vertical, unverified = None, None
    if terrain is not None:
        assert overfly_clearance_m is not None and ceiling_m is not None
        legs, vertical, unverified = _over_terrain(
            legs, flight, lon, lat, alt, grounded, terrain, crs,
            overfly_clearance_m, ceiling_m, tolerance_m, bends,
        )  # fmt: skip
    if legs:
        worst = int(np.argmin([leg.clearance_m for leg in legs]))
        min_c = legs[worst].clearance_m
    else:
        worst, min_c = None, math.inf
    safe = all(leg.ok for leg in legs) and unverified is None
    return CheckReport(
        tuple(legs), float(margin_m), tolerance_m, float(min_c), worst, safe, vertical,
        unverified,
    )  # fmt: skip


def _as_flown(lon, lat, project, segs, length):
    """The legs to check as the area between two ways of flying them: ``(indices, hulls,
    lines)``, ``lines`` each leg's line in latitude and longitude as ``(lon, lat)`` points
    (the hull's; the chord between two of them is within a centimetre of it).

    A leg is a straight line in the metric CRS the check measures in, while an autopilot
    flies it straight in its own frame: ArduPilot in latitude and longitude (its NE offsets
    scale longitude by a constant cosine), PX4 in a plane tangent at home. Over a few
    hundred metres they coincide; a 10 km leg across a city's box bends 2.5 m off the
    metric line, a 104 km one 376 m (the bow grows as ``L**2 tan(lat) / 8R``). Each leg
    whose line in latitude and longitude (densified every 1e-4 degree, as the no-fly
    zones' edges) strays from the metric line by more than :data:`_BEND_M` is checked as the
    convex hull of that line, which holds the metric one and every way between.
    """
    from ..world.load import NO_FLY_SEGMENT_DEG

    moving = np.flatnonzero(length > 1e-9)
    if not len(moving):
        return moving, np.zeros(0, object), []
    lo0, la0 = lon[:-1][moving], lat[:-1][moving]
    lo1 = _unwrapped(lon[1:][moving], lo0)
    la1 = lat[1:][moving]
    lines = shapely.segmentize(
        shapely.linestrings(
            np.stack([np.column_stack([lo0, la0]), np.column_stack([lo1, la1])], 1)
        ),
        NO_FLY_SEGMENT_DEG,
    )
    flown = shapely.transform(lines, lambda c: np.column_stack(project(c[:, 0], c[:, 1])))
    off = shapely.hausdorff_distance(flown, segs[moving])
    far = np.flatnonzero(off > _BEND_M)
    hulls = np.empty(len(far), dtype=object)
    bows = []
    for h, k in enumerate(far):
        # The hull of n evenly spaced points of the bow falls short of it by at most
        # bow / (n - 1)**2: a centimetre, with n - 1 >= sqrt(bow / 1 cm). A point every
        # 1e-4 degree made a hull of thousands of vertices, which every query then paid.
        n = int(min(1024, math.ceil(math.sqrt(off[k] / 0.01)) + 1))
        t = np.linspace(0.0, 1.0, n + 1)
        bow = (lo0[k] + t * (lo1[k] - lo0[k]), la0[k] + t * (la1[k] - la0[k]))
        px, py = project(*bow)
        hulls[h] = shapely.convex_hull(shapely.multipoints(np.column_stack([px, py])))
        bows.append(bow)
    return moving[far], hulls, bows


def _datum_words(frames) -> str:
    """How a flight's terrain-following or ellipsoidal altitudes are measured, in words."""
    if "terrain" in frames:
        return "above the ground under the vehicle (terrain following)"
    return "above the WGS 84 ellipsoid (or a datum not known as mean sea level)"


def _spot_base(flight, spots) -> tuple[float, str]:
    """What turns ``flight.alt`` (above home) into metres AMSL to compare with the map's
    spot heights, without a terrain, taken low (the flight is then at its lowest), and how
    it was chosen.

    AMSL altitudes are ``alt + home_alt`` exactly. Relative ones are above the ground at
    home, which no map tells: home is taken at the lowest of the map's spot heights, or at
    the file's home altitude when that is lower (home may lie below every spot, as on a
    coast), at sea level when the file states none. A home altitude of 0, which ground
    stations write when they do not know it, is taken as it is: taken as unknown (the
    lowest spot), a flight from a coast below every spot was lifted by that spot's height
    and passed over Mont Gros 13 m under its spot height. uavpath's own files state the
    home elevation their plan assumed (:attr:`~uavpath.mission.waypoints.Mission.
    home_assumed_m`: sea level, or the lowest spot below it), so ``check`` takes what
    ``plan`` took. Altitudes above the terrain under the vehicle or above the ellipsoid
    cannot be set against spot heights AMSL: refused.
    """
    frames = set(getattr(flight, "altitude_frames", ()))
    if frames & {"terrain", "ellipsoid"}:
        what = _datum_words(frames)
        raise ParameterError(
            f"{flight.source} has altitudes {what}, which cannot be compared with the map's "
            "spot heights (metres AMSL): give the terrain (--terrain DEM), or --assume-flat"
        )
    home_alt = float(getattr(flight, "home_alt", math.nan))
    if frames == {"amsl"}:
        return home_alt, "the file's altitudes AMSL"
    low = float(min(p.ele_m for p in spots))
    if not math.isfinite(home_alt):
        if low > 0.0:
            return 0.0, "home taken at sea level: the file states no home altitude"
    elif home_alt < low:
        return home_alt, f"home taken at the file's home altitude, {home_alt:g} m"
    return low, f"home taken at the map's lowest spot height, {low:g} m"


def _floor(terrain, lon: float, lat: float) -> float:
    """The ground a descent must reach to be a landing there: home's height on flat ground,
    else the terrain's surface (raised to a spot height: a landing on the summit lands)."""
    return 0.0 if terrain is None else float(terrain.ground_at(lon, lat))


def _on_the_ground(terrain, lon: float, lat: float, alt: float, tolerance_m: float) -> bool:
    """Whether ``alt`` is on the ground there: at most :func:`_floor`, and not under the
    ground a vehicle stands on (the DEM's, :meth:`~uavpath.world.terrain.Terrain.stand_at`;
    home's height on flat ground): a position under it is checked as flown (unsafe)."""
    low = 0.0 if terrain is None else float(terrain.stand_at(lon, lat))
    a = float(np.nan_to_num(alt, nan=low))  # no altitude (KML): on the ground
    return low - tolerance_m <= a <= _floor(terrain, lon, lat) + tolerance_m


def _ground_unknown(flight, terrain) -> bool:
    """Whether no ground is known for ``flight``'s heights: AMSL (or other) ones without a
    terrain, where heights above home stand on home's height."""
    return terrain is None and set(flight.altitude_frames) != {"home"}


def _from_the_ground(flight, lon, lat, alt, labels, terrain, tolerance_m: float):
    """A GeoJSON's or KML's flight starting with a vertical leg (a takeoff: their vertices
    say nothing of one) from a first vertex in the air, with home put on the ground under
    that vertex before it: the climb to that vertex is flown too. Taken as on the ground,
    a first vertex at 1,500 m (671 m over the ceiling) was never checked."""
    if flight.format not in ("geojson", "kml"):
        return lon, lat, alt, labels
    if len(lon) > 1 and not (lon[0] == lon[1] and lat[0] == lat[1]):
        return lon, lat, alt, labels  # no takeoff: the flight starts as flown
    first = np.nan_to_num(alt[0], nan=0.0)
    if first <= _floor(terrain, lon[0], lat[0]) + tolerance_m:
        return lon, lat, alt, labels  # on the ground already, or under it (_grounded)
    if _ground_unknown(flight, terrain) and len(lon) > 1 and first <= alt[1]:
        # no ground known for AMSL heights: a first leg that climbs is the takeoff from the
        # first vertex, on the ground (as plan --terrain writes its home)
        return lon, lat, alt, labels
    home = 0.0 if terrain is None else float(terrain.stand_at(lon[0], lat[0]))
    return np.r_[lon[0], lon], np.r_[lat[0], lat], np.r_[home, alt], ("home", *labels)


def _grounded(flight, lon, lat, alt, labels, terrain, tolerance_m: float) -> np.ndarray:
    """Which positions the vehicle stands on the ground at (bool, one each): those labelled
    :data:`_ON_GROUND` (home before the takeoff, the end of a landing), and a GeoJSON's or
    KML's first and last vertices when a vertical first or last leg reaches the ground from
    them (:func:`_floor`; their vertices say nothing of a takeoff or landing, and
    :func:`_from_the_ground` put a home under a first one in the air): a descent ending in
    the air is no landing, and its end is checked as flown."""
    grounded = np.isin(np.array(labels, dtype=object), _ON_GROUND)
    if flight.format not in ("geojson", "kml"):
        return grounded
    unknown = _ground_unknown(flight, terrain)
    if len(lon) == 1:  # alone (in the air, _from_the_ground put home under it)
        grounded[0] = unknown or _on_the_ground(terrain, lon[0], lat[0], alt[0], tolerance_m)
        return grounded
    for a, b in ((0, 1), (-1, -2)):
        if lon[a] == lon[b] and lat[a] == lat[b] and not grounded[a]:
            if a == 0 and unknown:  # no ground known: a climb is a takeoff from it
                on = np.nan_to_num(alt[a], nan=0.0) <= alt[b]
            else:
                on = _on_the_ground(terrain, lon[a], lat[a], alt[a], tolerance_m)
            grounded[a] = bool(on)
    return grounded


def _touches_ground(leg: LegCheck, k: int, grounded: np.ndarray) -> bool:
    """Whether leg ``k`` is a vertical takeoff or landing, which may touch the ground: to
    or from a position the vehicle stands on (:func:`_grounded`)."""
    if leg.kind != "leg" or leg.length_m > 1e-9:
        return False
    last = len(grounded) - 1
    return bool(grounded[min(k, last)] or grounded[min(k + 1, last)])


def _against_spots(
    legs, geoms, grounded, spots, project, clearance_m: float, base: float, base_why: str
) -> list[LegCheck]:
    """The legs with a spot height of the map higher than them nearby marked unsafe, the
    flight taken ``base`` metres AMSL above its altitudes (``base_why`` says why)."""
    import dataclasses

    sx, sy = project(np.array([p.lon for p in spots]), np.array([p.lat for p in spots]))
    points = shapely.points(sx, sy)
    ele = np.array([p.ele_m for p in spots], float)
    out = []
    for k, (leg, geom) in enumerate(zip(legs, geoms, strict=True)):
        ends = np.nan_to_num(np.array(leg.alt_m, float), nan=0.0)
        if _touches_ground(leg, k, grounded):
            out.append(leg)  # the climb from home and the landing stand on the ground
            continue
        flown = base + float(ends.min())
        dist = shapely.distance(points, geom)
        high = np.flatnonzero((dist <= SPOT_DISTANCE_M) & (ele + clearance_m >= flown))
        if not len(high):
            out.append(leg)
            continue
        k = int(high[np.argmax(ele[high])])
        p = spots[k]
        name = f" {p.name!r}" if p.name else ""
        why = (
            f"passes {float(dist[k]):.0f} m from spot height {p.osm_id}{name} ({p.ele_m:g} m "
            f"AMSL), above the flight at {flown:.1f} m AMSL ({base_why}): the "
            "ground is not flat there; give the terrain "
            "(--terrain DEM), or --assume-flat"
        )
        out.append(dataclasses.replace(leg, spot=why, ok=False))
    return out


def _tops_near(terrain, obstacles, flight, margin_m, default_height_m):
    """Building tops (metres AMSL) of the obstacles within reach of the flight (its lon/lat
    extent grown by the margin and a metre, :func:`~uavpath.world.envelope.near_box`);
    ``inf`` (an obstacle at every height, as a no-fly zone) for those beyond, which no leg
    comes within the margin of, so that the terrain need only cover the flight and the
    footprints near it (:func:`~uavpath.world.envelope.reach`)."""
    from ..world.envelope import building_tops, near_box

    lon, lat = flight.extent_lonlat()
    box = (float(np.min(lon)), float(np.min(lat)), float(np.max(lon)), float(np.max(lat)))
    near = near_box(obstacles, box, margin_m + 1.0)
    return building_tops(terrain, obstacles, default_height_m, near)


#: Labels of the positions a vehicle stands on the ground at (home before the takeoff, the
#: end of a landing): a vertical leg to or from one may touch the ground.
_ON_GROUND = ("home", "land")


def _amsl_offset(flight, terrain, tolerance_m: float) -> float | np.ndarray:
    """What turns ``flight.alt`` (above home) into metres AMSL over ``terrain``: one offset,
    or one per position for a file mixing frames.

    Altitudes relative to home are above the ground at home (the DEM's; the vehicle arms
    there, and ArduPilot sets home where it arms, whatever the file's home row says), AMSL
    ones are ``alt + home_alt`` (the file's home altitude, by which they were turned into
    heights above home). A file mixing the two takes each position's own
    (:attr:`~uavpath.mission.read.FlightPath.amsl_at`). Terrain-following and ellipsoidal
    altitudes are refused, and so is a mix whose positions' frames are not known.
    """
    frames = set(getattr(flight, "altitude_frames", ()))
    src = flight.source
    if not frames or np.isnan(np.asarray(flight.alt, float)).any():
        raise ParameterError(
            f"terrain: {src} gives no altitude for every position (a 3D check needs them)"
        )
    if frames & {"terrain", "ellipsoid"}:
        what = _datum_words(frames)
        raise ParameterError(
            f"terrain: {src} has altitudes {what}, which are not checked as straight legs; "
            "write them in AMSL or above home"
        )  # fmt: skip
    home_ground = float(terrain.stand_at(*flight.home))
    if frames == {"home"}:
        return home_ground
    home_alt = float(getattr(flight, "home_alt", math.nan))
    if not math.isfinite(home_alt):
        raise ParameterError(f"terrain: {src} has AMSL altitudes but no home altitude")
    if "home" not in frames:
        return home_alt
    at = np.asarray(getattr(flight, "amsl_at", ()), bool)
    if len(at) != len(flight.alt):
        if abs(home_alt - home_ground) <= tolerance_m:
            return home_alt
        raise ParameterError(
            f"terrain: {src} mixes AMSL and relative altitudes, its home altitude "
            f"{home_alt:.2f} m is not the ground at home ({home_ground:.2f} m by the "
            "terrain), and which position is in which frame is not known"
        )
    return np.where(at, home_alt, home_ground)


#: Longest part a leg is cut into where it comes near unknown ground, metres: its chord in
#: the metric CRS (straight there, as the check measures it) is followed in lon/lat by
#: parts this long, which stray from it by well under a millimetre.
_DENSE_M = 50.0


def _unwrapped(lon, ref):
    """``lon`` moved by whole turns to within 180 degrees of ``ref`` (the short way round
    across the antimeridian, as the metric chord goes)."""
    return ref + (np.mod(np.asarray(lon, float) - ref + 180.0, 360.0) - 180.0)


def _metric_parts(pieces, crs: str):
    """Each piece cut into parts of at most :data:`_DENSE_M` metres along its chord in
    ``crs``: lon/lat ends (longitudes unwrapped from the piece's start), altitudes linear
    along the chord, each part's leg and its piece (an index into ``pieces``), in order
    along each piece."""
    lo0, la0, lo1, la1, b0, b1, of = (np.asarray(v) for v in pieces)
    if not len(lo0):
        empty = (lo0, la0, lo1, la1, b0, b1, of, np.zeros(0, np.int64))
        return tuple(np.zeros(0, v.dtype) for v in empty)
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    x0, y0 = (np.asarray(v, float) for v in fwd.transform(lo0, la0))
    x1, y1 = (np.asarray(v, float) for v in fwd.transform(lo1, la1))
    cuts = np.maximum(1, np.ceil(np.hypot(x1 - x0, y1 - y0) / _DENSE_M)).astype(np.int64)
    idx = np.repeat(np.arange(len(lo0)), cuts)
    step = np.arange(len(idx)) - np.repeat(np.cumsum(cuts) - cuts, cuts)
    t0, t1 = step / cuts[idx], (step + 1) / cuts[idx]
    dx, dy, db = x1 - x0, y1 - y0, b1 - b0
    a_lon, a_lat = inv.transform(x0[idx] + t0 * dx[idx], y0[idx] + t0 * dy[idx])
    e_lon, e_lat = inv.transform(x0[idx] + t1 * dx[idx], y0[idx] + t1 * dy[idx])
    # the pieces' own ends exactly (a point stays a point)
    first, last = step == 0, step == cuts[idx] - 1
    a_lon, a_lat = np.where(first, lo0[idx], a_lon), np.where(first, la0[idx], a_lat)
    e_lon, e_lat = np.where(last, lo1[idx], e_lon), np.where(last, la1[idx], e_lat)
    a_lon, e_lon = _unwrapped(a_lon, lo0[idx]), _unwrapped(e_lon, lo0[idx])
    z0, z1 = b0[idx] + t0 * db[idx], b0[idx] + t1 * db[idx]
    return (a_lon, a_lat, e_lon, e_lat, z0, z1, of[idx], idx)


def _segments(lo0, la0, lo1, la1) -> np.ndarray:
    """Lon/lat segments as shapely geometries (a point where both ends are one); the end's
    longitude unwrapped from the start's."""
    lo1 = _unwrapped(lo1, np.asarray(lo0, float))
    start, end = np.column_stack([lo0, la0]), np.column_stack([lo1, la1])
    same = (start == end).all(axis=1)
    geoms = np.empty(len(start), dtype=object)
    geoms[same] = shapely.points(start[same])
    geoms[~same] = shapely.linestrings(np.stack([start[~same], end[~same]], axis=1))
    return geoms


def _near_unknown(pieces, area, crs: str) -> np.ndarray:
    """Which pieces may reach ``area`` (bool), so that only those are cut along their
    metric chords: their lon/lat chord comes within 1.5 times the largest offset of their
    chord in ``crs`` from it (measured at a quarter, half and three quarters of the way),
    plus a metre. A formula for that bow (``L**2 tan(lat) / 8R``) missed a transverse
    Mercator chord's own curvature, which does not vanish at the equator: 10 m on a
    100 km leg there, against 2.6 m."""
    lo0, la0, lo1, la1 = (np.asarray(v, float) for v in pieces[:4])
    lo1 = _unwrapped(lo1, lo0)
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    x0, y0 = (np.asarray(v, float) for v in fwd.transform(lo0, la0))
    x1, y1 = (np.asarray(v, float) for v in fwd.transform(lo1, la1))
    off = np.zeros(len(lo0))
    for t in (0.25, 0.5, 0.75):
        lon, lat = inv.transform(x0 + t * (x1 - x0), y0 + t * (y1 - y0))
        lon = _unwrapped(lon, lo0)
        off = np.maximum(
            off, np.hypot(lon - (lo0 + t * (lo1 - lo0)), lat - (la0 + t * (la1 - la0)))
        )
    cos = np.cos(np.radians(np.minimum(89.0, np.maximum(np.abs(la0), np.abs(la1)))))
    reach = 1.5 * np.nan_to_num(off, nan=np.inf) + 1.0 / (110_574.0 * cos)
    near: np.ndarray = shapely.dwithin(_segments(lo0, la0, lo1, la1), area, reach)
    return near


def _region_lonlat(region, crs: str) -> shapely.Geometry:
    """The area a region may be flown in, lon/lat: the convex hull of its positions taken
    in lon/lat (as ArduPilot flies) and in ``crs`` (as the building check takes it, edges
    followed every :data:`_DENSE_M`), together."""
    pts = np.column_stack([region.lon, region.lat])
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    metric = shapely.convex_hull(shapely.multipoints(np.column_stack(fwd.transform(*pts.T))))
    metric = shapely.segmentize(metric, _DENSE_M)
    back = shapely.transform(metric, lambda c: np.column_stack(inv.transform(c[:, 0], c[:, 1])))
    return shapely.convex_hull(shapely.union(back, shapely.multipoints(pts)))


def _polygonal(geom: shapely.Geometry) -> shapely.Geometry:
    """``geom``'s polygons (a line or point, as a two-position area's hull may be, thinned
    to the polygon 1e-7 degree around it, as the terrain reads them), or an empty polygon."""
    if geom.is_empty:
        return shapely.Polygon()
    if not isinstance(geom, shapely.Polygon | shapely.MultiPolygon):
        polys = [g for g in shapely.get_parts(geom) if isinstance(g, shapely.Polygon)]
        rest = [g for g in shapely.get_parts(geom) if not isinstance(g, shapely.Polygon)]
        if rest:
            polys.append(shapely.buffer(shapely.union_all(rest), 1e-7))
        geom = shapely.union_all(polys) if polys else shapely.Polygon()
    return geom


def _nearest_void(terrain, geom) -> str:
    """`` (a void of the DEM at LON,LAT)``: the void sample nearest ``geom``, or "" when the
    terrain lists none."""
    voids = np.asarray(terrain.void_lonlat, float).reshape(-1, 2)
    if not len(voids):
        return ""
    lon, lat = voids[int(np.argmin(shapely.distance(shapely.points(voids), geom)))]
    return f" (a void of the DEM at {lon:.5f},{lat:.5f})"


def _home_unknown(flight, terrain) -> str:
    """Why a relative flight whose home stands on unknown ground is unverifiable."""
    near = _nearest_void(terrain, shapely.points(*flight.home))
    return (
        f"terrain: {flight.source}: its home stands on ground the DEM does not know{near}, "
        "and its altitudes are above home: no height of it can be verified; take off "
        "elsewhere, or --terrain-voids fill trusts the heights filled from the voids' "
        "highest valid neighbours"
    )


def _over_unknown_ground(legs, flight, pieces, terrain, crs, bent):
    """The legs and areas that reach ground the DEM does not know (:attr:`Terrain.unknown
    <uavpath.world.terrain.Terrain.unknown>`), an index into ``legs`` to the geometry that
    does (an area's: its hulls both ways, :func:`_region_lonlat`); why the flight cannot
    be verified, in one line (None when nothing reaches it); and the pieces of the legs that
    come near it, cut along their metric chords (:func:`_metric_parts`), with the cut parts
    as lon/lat segments and whether each meets it (None when there is no unknown ground).

    A leg reaches it when its chord in ``crs`` (as it is measured) or one of its pieces
    does, or, for a ``bent`` leg (flown somewhere between its lon/lat line and its metric
    chord), the hull of the two; an area when its hull in lon/lat or in ``crs`` does; a home
    when it stands in it (relative altitudes are above a ground nobody knows). The heights
    there are filled from the voids' highest valid neighbours, which bound nothing: a summit
    in a void passed 2 m under the real ground."""
    area = terrain.unknown
    if area.is_empty:
        return {}, None, None
    of_pieces = np.asarray(pieces[6])
    near_legs = np.unique(of_pieces[_near_unknown(pieces, area, crs)])
    mine = np.isin(of_pieces, near_legs)
    dense = _metric_parts(tuple(np.asarray(v)[mine] for v in pieces), crs)
    dense = (*dense[:7], np.flatnonzero(mine)[dense[7]])  # pieces' indices into ``pieces``
    geoms = _segments(*dense[:4])
    of = np.asarray(dense[6])
    on = shapely.intersects(geoms, area) if len(geoms) else np.zeros(0, bool)
    hit = {int(k): geoms[i] for i, k in reversed(list(enumerate(of))) if on[i]}
    ends = np.concatenate([np.column_stack(dense[0:2]), np.column_stack(dense[2:4])])
    ends_of = np.concatenate([of, of])
    for k in sorted(set(int(b) for b in bent) & set(near_legs.tolist()) - set(hit)):
        hull = shapely.convex_hull(shapely.multipoints(ends[ends_of == k]))
        if shapely.intersects(hull, area):
            hit[k] = hull
    n = len(legs) - len(flight.regions)
    for k, region in enumerate(flight.regions):
        hull = _region_lonlat(region, crs)
        if shapely.intersects(hull, area):
            hit[n + k] = hull
    home = shapely.points(*flight.home)
    if hit:
        first = min(hit)
        leg, geom = legs[first], hit[first]
        more = f" (and {len(hit) - 1} more)" if len(hit) > 1 else ""
        where = f"{leg.kind} {leg.index} ({leg.start} -> {leg.end or 'end'}){more} flies"
    elif shapely.intersects(home, area):
        where, geom = "its home stands", home
    else:
        return {}, None, (*dense, geoms, on)
    near = _nearest_void(terrain, geom)
    return (
        hit,
        (
            f"terrain: {flight.source}: {where} over ground the DEM does not know{near}, which "
            "no check can verify: keep the flight off it, or --terrain-voids fill trusts the "
            "heights filled from the voids' highest valid neighbours"
        ),
        (*dense, geoms, on),
    )


def _over_terrain(legs, flight, lon, lat, alt, grounded, terrain, crs, c, ceiling, tol, bends=None):
    """The legs with their heights above the ground and ``ok`` updated; the summary; why
    the flight is unverifiable (:attr:`CheckReport.unverified`), or None.

    A bent leg (``bends``: its index to its line in latitude and longitude, from
    :func:`_as_flown`) is measured along that line too, its altitude linear along it, and
    keeps the lower height above the ground and the higher one of the two: the ground under
    a 36 km leg's lon/lat line was 6.5 m nearer than under its metric chord."""
    import dataclasses

    from ..world.envelope import negated

    n = len(lon) - 1 if len(lon) > 1 else 1
    i = np.arange(n)
    j = np.minimum(i + 1, len(lon) - 1)
    a0, a1 = alt[i], alt[j]
    upside_down = negated(terrain)  # its maxima are the minima of the ground, negated
    # every leg's chord, then the pieces of every bent leg's lon/lat line: one call each
    lo0, la0, lo1, la1, b0, b1, of = [lon[i]], [lat[i]], [lon[j]], [lat[j]], [a0], [a1], [i]
    for k, (blo, bla) in (bends or {}).items():
        t = np.linspace(0.0, 1.0, len(blo))
        z = a0[k] + t * (a1[k] - a0[k])
        lo0.append(blo[:-1])
        la0.append(bla[:-1])
        lo1.append(blo[1:])
        la1.append(bla[1:])
        b0.append(z[:-1])
        b1.append(z[1:])
        of.append(np.full(len(blo) - 1, k))
    lo0, la0, lo1, la1, b0, b1, of = (np.concatenate(v) for v in (lo0, la0, lo1, la1, b0, b1, of))
    pieces = (lo0, la0, lo1, la1, b0, b1, of)
    over_voids, unverified, dense = _over_unknown_ground(
        legs, flight, pieces, terrain, crs, set(bends or ())
    )
    # A relative flight whose home stands on unknown ground: every altitude is above a
    # ground nobody knows (a fill of 541 m made a leg "9 m under the ground"), so nothing
    # vertical is judged, and it is unverifiable unless a leg fails the horizontal check
    # (a mixed file's AMSL legs too: cautious, they are not judged apart).
    relative = "home" in set(getattr(flight, "altitude_frames", ()))
    homeless = relative and shapely.intersects(shapely.points(*flight.home), terrain.unknown)
    if homeless:
        over_voids = dict.fromkeys(range(len(legs)), None)
        unverified = _home_unknown(flight, terrain)
    elif over_voids:  # the legs over the voids are measured over their known parts only
        lo0, la0, lo1, la1, b0, b1, of = _known_parts(pieces, dense, over_voids, terrain.unknown)
    flat = terrain.min_clearance_along(lo0, la0, b0, lo1, la1, b1, crs=crs)
    high = upside_down.min_clearance_along(lo0, la0, -b0, lo1, la1, -b1, crs=crs)
    ground = np.full(n, np.inf)
    np.minimum.at(ground, of, np.atleast_1d(np.asarray(flat.clearance, float)))
    agl = np.full(n, -np.inf)
    np.maximum.at(agl, of, -np.atleast_1d(np.asarray(high.clearance, float)))
    out = []
    for k, leg in enumerate(legs):
        if leg.kind == "leg":
            contact = _touches_ground(leg, k, grounded)
            g = float(ground[k])
            if contact and k not in over_voids:
                at = float(terrain.ground_at(lon[k], lat[k]))
                # from home or to a landing: its grounded end is on the ground (check_flight
                # put it there), so its airborne end counts, which may be under the ground (a
                # takeoff to an AMSL altitude below the hill)
                ends = ((a0[k], grounded[i[k]]), (a1[k], grounded[j[k]]))
                up = [a for a, on in ends if not on]
                if not up:  # both ends stand on the ground: the DEM's, not a raised patch's
                    at = float(terrain.stand_at(lon[k], lat[k]))
                g = float((min(up) if up else max(a0[k], a1[k])) - at)
            g_max = float(agl[k])
            if k in over_voids and not math.isfinite(g):  # no part of it over known ground
                g, g_max = math.nan, math.nan
            leg = dataclasses.replace(leg, ground_m=g, agl_max_m=g_max, contact=contact)
        else:
            region = flight.regions[k - n]
            hull = shapely.convex_hull(
                shapely.multipoints(np.column_stack([region.lon, region.lat]))
            )
            if not isinstance(hull, shapely.Polygon):
                # a region of two positions (a loiter to altitude's way in and out) or of
                # one: its hull is a line or a point, which the terrain reads as the
                # polygon it thins to (1e-7 degree, about a centimetre, around it)
                hull = shapely.buffer(hull, 1e-7)
            lo, hi = min(leg.alt_m), max(leg.alt_m)  # as measured above (check_flight)
            if k in over_voids:  # over its known part only (of its hulls both ways)
                whole = over_voids[k]
                if whole is None:  # (a homeless flight's: not measured by reaching it)
                    whole = _region_lonlat(region, crs)
                hull = _polygonal(shapely.difference(_polygonal(whole), terrain.unknown))
            if hull.is_empty:
                leg = dataclasses.replace(leg, ground_m=math.nan, agl_max_m=math.nan)
            else:
                top = float(terrain.max_over([hull])[0])
                bottom = -float(upside_down.max_over([hull])[0])
                leg = dataclasses.replace(leg, ground_m=lo - top, agl_max_m=hi - bottom)
        out.append(leg)
    probe = Vertical(c, ceiling, 0, None, 0, None, 0, None, terrain.datum)
    # A leg over the voids is judged by its known part only (the heights filled in the
    # voids bound nothing, either way), and its figures are those of that part: unsafe
    # there, the flight is unsafe; else it is "unverifiable" when nothing else is unsafe.
    out = [dataclasses.replace(x, unknown_ground=k in over_voids) for k, x in enumerate(out)]
    if homeless:
        nan = math.nan
        out = [dataclasses.replace(x, ground_m=nan, agl_max_m=nan, roof_m=nan) for x in out]
    out = [dataclasses.replace(x, ok=x.ok and _vertical_ok(x, probe, tol)) for x in out]
    if unverified is not None and not all(x.ok for x in out):
        unverified = None  # unsafe, whatever the voids hold: its table says where

    def arg(values, pick):
        v = np.array(values, float)
        if not len(v) or not np.isfinite(v).any():
            return math.inf if pick is np.argmin else -math.inf, None
        k = int(pick(np.where(np.isfinite(v), v, np.inf if pick is np.argmin else -np.inf)))
        return float(v[k]), k

    free = [x for x in out if not x.contact]
    g, gk = arg([x.ground_m for x in free], np.argmin)
    r, rk = arg([x.roof_m for x in out], np.argmin)
    m, mk = arg([x.agl_max_m for x in out], np.argmax)
    summary = Vertical(
        c, ceiling, g, None if gk is None else free[gk].index, r, rk, m, mk, terrain.datum
    )
    return out, summary, unverified


def _known_parts(pieces, dense, legs_hit, area):
    """``pieces`` (lon/lat ends, altitudes at them and the leg of each, as
    :func:`_over_terrain` builds them) with those of the legs ``legs_hit`` replaced by the
    parts of their cut pieces (``dense``, from :func:`_over_unknown_ground`) outside
    ``area`` (none where a part lies wholly inside, or is a point in it), altitudes
    interpolated along them. Consecutive parts of one piece wholly outside are joined
    again: one piece of its metric chord, as the cut parts are."""
    hit_legs = np.array(sorted(legs_hit), dtype=np.int64)
    keep = ~np.isin(np.asarray(pieces[6]), hit_legs)
    out = [[np.asarray(v)[keep]] for v in pieces]
    mine = np.flatnonzero(np.isin(np.asarray(dense[6]), hit_legs))
    parts = [np.asarray(v)[mine] for v in dense[:8]]
    lines, inside = dense[8][mine], np.asarray(dense[9], bool)[mine]
    # runs of parts of one piece, all outside or all inside; the outside runs joined
    piece = parts[7]
    first = np.ones(len(piece), bool)
    first[1:] = (piece[1:] != piece[:-1]) | (inside[1:] != inside[:-1])
    starts = np.flatnonzero(first)
    ends = np.r_[starts[1:], len(piece)] - 1
    known = ~inside[starts]
    a, e = starts[known], ends[known]
    joined = (parts[0][a], parts[1][a], parts[2][e], parts[3][e], parts[4][a], parts[5][e])
    for dst, v in zip(out, (*joined, parts[6][a]), strict=True):
        dst.append(v)
    # the parts that meet it: what of each lies outside (a point in it: nothing)
    cut = np.flatnonzero(inside & (shapely.get_type_id(lines) == 1))
    rest = shapely.line_merge(shapely.difference(lines[cut], area))
    bits, which = shapely.get_parts(rest, return_index=True)
    line = (shapely.get_type_id(bits) == 1) & ~shapely.is_empty(bits)
    bits, m = bits[line], cut[which[line]]
    if len(bits):
        p0, p1 = shapely.get_point(bits, 0), shapely.get_point(bits, -1)
        t0 = shapely.line_locate_point(lines[m], p0, normalized=True)
        t1 = shapely.line_locate_point(lines[m], p1, normalized=True)
        (x0, y0), (x1, y1) = shapely.get_coordinates(p0).T, shapely.get_coordinates(p1).T
        z0 = parts[4][m] + t0 * (parts[5][m] - parts[4][m])
        z1 = parts[4][m] + t1 * (parts[5][m] - parts[4][m])
        for dst, v in zip(out, (x0, y0, x1, y1, z0, z1, parts[6][m]), strict=True):
            dst.append(v)
    return tuple(np.concatenate(v) for v in out)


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
    overfly = default = ceiling = None
    opts = grid.options
    if opts.altitude is not None or grid.terrain is not None:
        # The grid left out buildings below the flight; the check keeps them for the legs
        # that fly lower than their roofs (the climb and the landing).
        overfly = float(opts.clearance or 0.0)
        default = opts.default_height
    if grid.terrain is not None:
        ceiling = opts.ceiling_m
    spots = () if grid.terrain is not None or opts.assume_flat else grid.spots
    return check_flight(
        mission.flight(),
        grid.obstacles,
        grid.georef.metric_crs,
        margin,
        tolerance_m=tolerance_m,
        overfly_clearance_m=overfly,
        default_height_m=default,
        terrain=grid.terrain,
        ceiling_m=ceiling,
        spots=spots,
    )
