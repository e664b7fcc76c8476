"""Every option that makes a grid, once: its default, its range, its help and where it applies.

:class:`MapOptions` is to the map what :mod:`uavpath.options` is to the planners. Everything
that builds a grid derives from its fields: :func:`~uavpath.world.load.load_map`'s keywords
(and their validation), the grid flags of ``uavpath grid`` and ``uavpath plan``, the keys of
an experiment spec's ``[map]`` table, and the rules that refuse an option on a kind of map
file it cannot apply to. Every field defaults to None, "not given"; what that resolves to is
said in its help (the default of an OSM grid, or a saved grid's own setting).

A field's ``metadata`` holds:

``help``
    One line for ``--help`` (and the docstring).
``kind``
    ``float``, ``choice``, ``length`` (a number with a unit, :func:`parse_length`),
    ``bbox``, ``file`` (a path that must exist), ``files`` (one or more, comma-separated),
    ``band`` (``MIN:MAX`` metres), ``flag`` (True or False), ``text`` (a preset name or a
    path).
``lo``, ``hi``, ``lo_open``
    The range of a ``float``; ``metres``: True when it is a length in metres (the error
    says so).
``choices``
    The allowed values of a ``choice``.
``refused``
    ``{map kind: why}``: the kinds of file (``"npz"``, a saved grid; ``"map"``, a Moving AI
    map) that cannot take the option, and why; the message of the refusal says it.
``flag``
    False for an option that is not a grid flag of its own (``risk_weight``: ``plan`` takes a
    list of weights); default True.
``needs``
    The option this one needs (``cost_scale`` needs ``cost_raster``).
``layer``
    True for an option that makes a cost layer (``risk``, ``cost_raster``): what
    ``risk_weight`` needs one of.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import MapError, ParameterError
from ..units import parse_length
from .raster import RULES

__all__ = [
    "MapOptions",
    "map_fields",
    "check_file",
    "cost_layers",
    "parse_bbox",
    "MAX_ALTITUDE_M",
    "MAX_CLEARANCE_M",
    "MAX_DEFAULT_HEIGHT_M",
    "MAX_MARGIN_M",
    "MAX_MARGIN_CELLS",
    "MAX_WEIGHT",
    "DEFAULT_CEILING_M",
    "DEFAULT_LEVEL_STEP_M",
    "DEFAULT_CLIMB_COST",
    "DEFAULT_DESCENT_COST",
]

#: Largest flight altitude, clearance and default building height accepted, metres: beyond
#: these a value is a typo (or a unit slip), not a flight.
MAX_ALTITUDE_M = 10_000.0
MAX_CLEARANCE_M = 1_000.0
MAX_DEFAULT_HEIGHT_M = 1_000.0
#: Largest margins accepted: beyond these no street is left in a city, and the dilation
#: (whose cost grows with the margin's area) would run for minutes.
MAX_MARGIN_M = 500.0
MAX_MARGIN_CELLS = 100.0
#: Largest risk weight (with cost factors up to 1e6, a weighted factor stays below 1e12).
MAX_WEIGHT = 1e6

#: Highest flight above the ground with a terrain when none is given, metres: the usual
#: limit of open-category drones (EU 2019/947: 120 m from the closest point of the ground).
DEFAULT_CEILING_M = 120.0

#: The altitude levels of ``agl`` when no step is given, metres apart.
DEFAULT_LEVEL_STEP_M = 10.0
#: What a metre up and a metre down cost, in metres flown level, when not given: PX4's global
#: planner's weights (5 and 1). Climbing draws several times the power of level flight;
#: descending costs about what flying level does.
DEFAULT_CLIMB_COST = 5.0
DEFAULT_DESCENT_COST = 1.0

#: How an error names the option another one needs.
_NEEDS = {
    "cost_raster": "a cost raster",
    "terrain": "a terrain (--terrain DEM files)",
    "agl": "an altitude band (--agl MIN:MAX)",
}

_CELLS_FIXED = "its cells were laid when it was built"
_NO_GEOREF = "it has no georeference, only its own cells"
_DECIDED = "which buildings are obstacles was decided when it was built"
_BLOCKED = "it has blocked cells, not buildings"


def _opt(help: str, kind: str, **meta: Any) -> Any:
    return field(default=None, metadata={"help": help, "kind": kind, **meta})


def parse_bbox(bbox: Any) -> tuple[float, float, float, float]:
    """``"W,S,E,N"`` or four numbers -> the lon/lat box (degrees), checked.

    Raises
    ------
    ParameterError
        Not four finite numbers, outside lon [-180, 180] / lat [-90, 90], or inverted.
    """
    parts = bbox.split(",") if isinstance(bbox, str) else bbox
    try:
        if isinstance(parts, str | bytes) or len(parts) != 4:
            raise TypeError
        if any(isinstance(p, bool) for p in parts):
            raise TypeError
        w, s, e, n = (float(p) for p in parts)
    except (TypeError, ValueError):
        raise ParameterError(
            f"bbox must be W,S,E,N in degrees, got {bbox!r}", param="bbox"
        ) from None
    if not all(math.isfinite(v) for v in (w, s, e, n)):
        raise ParameterError(f"bbox must be W,S,E,N in degrees, got {bbox!r}", param="bbox")
    if not (-180 <= w <= 180 and -180 <= e <= 180 and -90 <= s <= 90 and -90 <= n <= 90):
        raise ParameterError(
            f"bbox {bbox!r} is outside lon [-180, 180] / lat [-90, 90]", param="bbox"
        )
    if not (w < e and s < n):
        raise ParameterError(
            f"bbox {bbox!r} is inverted or empty: need W < E and S < N", param="bbox"
        )
    return w, s, e, n


@dataclass(frozen=True)
class MapOptions:
    """How a map file becomes a grid. None everywhere means "not given".

    Construction validates every value (types, ranges, units); :meth:`check` then refuses
    what cannot apply to a kind of map file, and files that are not there. Lengths are
    metres unless a unit says otherwise; lon/lat are degrees WGS 84; heights are metres
    above the ground.
    """

    bbox: tuple[float, float, float, float] | None = _opt(
        "W,S,E,N in degrees (default: the file's header box)",
        "bbox",
        refused={"npz": _CELLS_FIXED, "map": _NO_GEOREF},
    )
    cell: str | float | None = _opt(
        "cell size: 5m (UTM, default) or 1e-4deg",
        "length",
        allow=("deg", "m"),
        refused={"npz": _CELLS_FIXED, "map": _NO_GEOREF},
    )
    margin: str | float | None = _opt(
        "from footprint edges: 5m (default for OSM), or N cells (the paper's)",
        "length",
        allow=("m", "cells"),
    )
    raster: str | None = _opt(
        "conservative (default, safe) or centre (the paper's rule)",
        "choice",
        choices=RULES,
        refused={"map": "it has no footprints"},
    )
    altitude: float | None = _opt(
        "flight altitude, metres above home (the ground at the start with --terrain, else "
        "flat ground): lower buildings are no obstacle",
        "float",
        lo=0.0,
        hi=MAX_ALTITUDE_M,
        lo_open=True,
        metres=True,
        refused={"npz": _DECIDED, "map": _BLOCKED},
    )
    clearance: float | None = _opt(
        "vertical clearance above roofs (and the ground with --terrain), metres (default 0)",
        "float",
        lo=0.0,
        hi=MAX_CLEARANCE_M,
        metres=True,
        refused={"npz": _DECIDED, "map": _BLOCKED},
    )
    default_height: float | None = _opt(
        "height, metres, of buildings with no height tag",
        "float",
        lo=0.0,
        hi=MAX_DEFAULT_HEIGHT_M,
        metres=True,
        refused={"npz": _DECIDED, "map": _BLOCKED},
    )
    no_fly: str | None = _opt(
        "GeoJSON file of no-fly polygons (lon/lat)",
        "file",
        what="no-fly file",
        refused={"map": "it has no georeference"},
    )
    risk: str | None = _opt(
        "ground-risk cost layer from OSM tags: urban (illustrative) or FILE.toml",
        "text",
        refused={
            "npz": "its tags are read from an OSM file",
            "map": "its tags are read from an OSM file",
        },
        layer=True,
    )
    cost_raster: str | None = _opt(
        "cost layer from a GeoTIFF (any CRS): c = 1 + scale * value",
        "file",
        what="cost raster",
        refused={"map": "it has no georeference"},
        layer=True,
    )
    cost_scale: float | None = _opt(
        "factor per raster unit (default 1)", "float", lo=0.0, needs="cost_raster"
    )
    cost_nodata: float | None = _opt(
        "value that the raster's nodata stands for", "float", needs="cost_raster"
    )
    terrain: tuple[str, ...] | None = _opt(
        "DEM files (GeoTIFF, SRTM .hgt, any CRS), comma-separated: the ground's height AMSL",
        "files",
        what="terrain file",
        refused={
            "npz": "its terrain is read when the grid is built from the OSM file",
            "map": _NO_GEOREF,
        },
    )
    terrain_voids: str | None = _opt(
        "DEM voids: unknown (the ground there is unknown: routes keep off it and a check "
        "refuses a flight over it; default), fill (trust heights filled from the highest "
        "valid neighbours) or error",
        "choice",
        choices=("unknown", "fill", "error"),
        needs="terrain",
    )
    ceiling: float | None = _opt(
        f"highest flight above the ground, metres (default {DEFAULT_CEILING_M:g} with a terrain)",
        "float",
        lo=0.0,
        hi=MAX_ALTITUDE_M,
        lo_open=True,
        metres=True,
        needs="terrain",
    )
    agl: tuple[float, float] | None = _opt(
        "MIN:MAX metres above the ground: fly at altitudes that vary between them, climbing "
        "over what is cheaper to climb (needs --terrain)",
        "band",
        lo=0.0,
        hi=MAX_ALTITUDE_M,
        needs="terrain",
    )
    level_step: float | None = _opt(
        f"metres between the altitude levels of --agl (default {DEFAULT_LEVEL_STEP_M:g})",
        "float",
        lo=0.0,
        hi=MAX_CLEARANCE_M,
        lo_open=True,
        metres=True,
        needs="agl",
    )
    climb_cost: float | None = _opt(
        f"cost of a metre up, in metres flown level (default {DEFAULT_CLIMB_COST:g})",
        "float",
        lo=0.0,
        hi=MAX_WEIGHT,
        needs="agl",
    )
    descent_cost: float | None = _opt(
        f"cost of a metre down, in metres flown level (default {DEFAULT_DESCENT_COST:g})",
        "float",
        lo=0.0,
        hi=MAX_WEIGHT,
        needs="agl",
    )
    assume_flat: bool | None = _opt(
        "without --terrain: fly although the map's spot heights show ground near the route "
        "higher than the flight (the ground taken as flat at home's height)",
        "flag",
    )
    risk_weight: float | None = _opt(
        "scale the cost layer's excess: 1 + W (c - 1)",
        "float",
        lo=0.0,
        hi=MAX_WEIGHT,
        flag=False,
        refused={"map": "it has no georeference, so no cost layer to weight"},
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is not None:
                object.__setattr__(self, f.name, _checked(f.name, value, f.metadata))
        for f in dataclasses.fields(self):
            need = f.metadata.get("needs")
            if need and getattr(self, f.name) is not None and getattr(self, need) is None:
                raise ParameterError(f"{f.name} needs {_NEEDS[need]} too", param=f.name)
        if self.terrain is not None and self.assume_flat:
            raise ParameterError(
                "assume_flat does not apply with a terrain: the ground is the DEM's",
                param="assume_flat",
            )
        if self.terrain is not None:
            if (
                self.margin is not None
                and parse_length(self.margin, what="margin", allow=("m", "cells"))[1] == "cells"
            ):
                raise ParameterError(
                    "margin in cells does not apply over a terrain: the roofs a flight must "
                    "clear are those within a distance in metres (give it in metres, e.g. 5m)",
                    param="margin",
                )
            if self.raster == "centre":
                raise ParameterError(
                    "raster 'centre' does not apply over a terrain: the flight envelope "
                    "takes every footprint that meets a cell or its margin (conservative)",
                    param="raster",
                )
            ceiling = self.ceiling_m
            if self.altitude is not None and self.agl is not None:
                raise ParameterError(
                    "agl and altitude are two ways to fly over the terrain: give one",
                    param="agl",
                )
            if self.agl is not None and self.agl[1] > ceiling:
                raise ParameterError(
                    f"agl {self.agl[0]:g}:{self.agl[1]:g} reaches above the ceiling of "
                    f"{ceiling:g} m over the ground",
                    param="agl",
                )
            if self.altitude is not None and self.altitude > ceiling:
                raise ParameterError(
                    f"altitude {self.altitude:g} m is above the ceiling of {ceiling:g} m over "
                    "the ground (give a higher ceiling, if the rules let you fly there)",
                    param="altitude",
                )

    @property
    def level_step_m(self) -> float:
        """Metres between the levels of ``agl`` (:data:`DEFAULT_LEVEL_STEP_M` if not given)."""
        return DEFAULT_LEVEL_STEP_M if self.level_step is None else self.level_step

    @property
    def climb_descent(self) -> tuple[float, float]:
        """The costs of a metre up and down (the defaults where not given)."""
        return (
            DEFAULT_CLIMB_COST if self.climb_cost is None else self.climb_cost,
            DEFAULT_DESCENT_COST if self.descent_cost is None else self.descent_cost,
        )

    @property
    def ceiling_m(self) -> float:
        """The ceiling above the ground, metres (:data:`DEFAULT_CEILING_M` when not given)."""
        return DEFAULT_CEILING_M if self.ceiling is None else self.ceiling

    def check_files(self) -> None:
        """Refuse a file option (``no_fly``, ``cost_raster``, ``terrain``) whose file is missing
        or not a regular file: a :class:`~uavpath.errors.MapError` naming it."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None or f.metadata["kind"] not in ("file", "files"):
                continue
            for one in (value,) if f.metadata["kind"] == "file" else value:
                check_file(one, f.metadata["what"])

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> MapOptions:
        """Options from a mapping (a spec's ``[map]`` table, keywords); unknown keys refused."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ParameterError(
                f"no map option {unknown[0]!r}; options are {', '.join(names)}",
                param=unknown[0],
            )
        return cls(**dict(values))

    def given(self) -> dict[str, Any]:
        """The options that were given (not None), as keywords."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) is not None
        }

    def replace(self, **changes: Any) -> MapOptions:
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)

    def check(self, kind: str, name: str) -> None:
        """Refuse the options that cannot apply to a map file of ``kind``.

        Parameters
        ----------
        kind : {"osm", "npz", "map"}
            An OSM file, a saved grid, a Moving AI map.
        name : str
            The file's name, for the message.

        Raises
        ------
        ParameterError
            An option refused on ``kind`` (the message says why), a margin in metres on a
            Moving AI map (it has no metres), a risk weight without a cost layer; ``param``
            names the option.
        MapError
            A file option (``no_fly``, ``cost_raster``) that is missing or not a file.
        """
        what = f"a saved grid ({name})" if kind == "npz" else f"a Moving AI map ({name})"
        for f in dataclasses.fields(self):
            why = f.metadata.get("refused", {}).get(kind)
            if why is not None and getattr(self, f.name) is not None:
                # the options only an OSM file takes: a saved grid was built from one
                hint = "; give it when building the grid from the OSM file" * (
                    kind == "npz" and f.metadata["refused"].get("npz") in (_CELLS_FIXED, _DECIDED)
                )
                raise ParameterError(
                    f"{f.name} does not apply to {what}: {why}{hint}", param=f.name
                )
        self.check_files()  # (once the kind takes them)
        if kind == "map" and self.margin is not None:
            if parse_length(self.margin, what="margin", allow=("m", "cells"))[1] == "m":
                raise ParameterError(
                    f"margin {self.margin!r} is in metres, but {what} has no georeference: "
                    "give the margin in cells (a bare number)",
                    param="margin",
                )
        if self.risk_weight is not None and kind == "osm":
            if all(getattr(self, name) is None for name in cost_layers(kind)):
                raise ParameterError(
                    f"risk_weight needs a cost layer: give {' or '.join(cost_layers(kind))}",
                    param="risk_weight",
                )
        if self.altitude is None and self.terrain is None:
            idle = [k for k in ("clearance", "default_height") if getattr(self, k) is not None]
            if idle:
                warnings.warn(
                    f"{' and '.join(idle)} without an altitude "
                    f"{'have' if len(idle) > 1 else 'has'} no effect: every building is an "
                    "obstacle at every height",
                    stacklevel=3,
                )


def check_file(path: str | os.PathLike[str], what: str) -> None:
    """Refuse ``path`` unless it is a regular file (a link to one is): a
    :class:`~uavpath.errors.MapError` "``what`` not found: path" or "``what`` is not a
    regular file (a folder): path". A FIFO, socket or device is refused too: reading one
    would block until another process writes to it, or never end.
    """
    import stat

    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise MapError(f"{what} not found: {path}") from None
    except OSError as e:  # a loop of links, a name too long, a path through a file
        raise MapError(f"{what} cannot be opened: {path} ({e.strerror or e})") from None
    if stat.S_ISREG(mode):
        return
    kind = (
        "a folder"
        if stat.S_ISDIR(mode)
        else "a FIFO"
        if stat.S_ISFIFO(mode)
        else "a socket"
        if stat.S_ISSOCK(mode)
        else "a device"
    )
    raise MapError(f"{what} is not a regular file ({kind}): {path}")


def cost_layers(kind: str) -> list[str]:
    """The options that make a cost layer on a map file of ``kind`` (``"osm"``, ``"npz"``):
    what a risk weight needs one of, in the schema's order."""
    return [
        f.name
        for f in dataclasses.fields(MapOptions)
        if f.metadata.get("layer") and kind not in f.metadata.get("refused", {})
    ]


def map_fields() -> tuple[dataclasses.Field[Any], ...]:
    """The fields of :class:`MapOptions`: the spec's ``[map]`` keys (beside ``path``)."""
    return dataclasses.fields(MapOptions)


def _checked(name: str, value: Any, meta: Mapping[str, Any]) -> Any:
    """``value`` validated against its field's metadata, in its canonical type."""
    kind = meta["kind"]
    if kind == "float":
        number = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
            value, bool | np.bool_
        )
        lo, hi, lo_open = meta.get("lo"), meta.get("hi"), meta.get("lo_open", False)
        ok = number and math.isfinite(value)
        if ok and lo is not None:
            ok = value > lo if lo_open else value >= lo
        if ok and hi is not None:
            ok = value <= hi
        if not ok:
            unit = " of metres" if meta.get("metres") else ""
            if lo is not None and hi is not None:
                span = f" in {'(' if lo_open else '['}{lo:g}, {hi:,.0f}]"
            elif lo is not None:
                span = f" >= {lo:g}"
            else:
                span = ""
            raise ParameterError(
                f"{name} must be a finite number{unit}{span}, got {value!r}", param=name
            )
        return float(value)
    if kind == "choice":
        if not isinstance(value, str) or value not in meta["choices"]:
            raise ParameterError(
                f"{name} rule {value!r}: use one of {', '.join(meta['choices'])}", param=name
            )
        return value
    if kind == "length":
        v, unit = parse_length(value, what=name, allow=meta["allow"])
        if name == "cell" and not v > 0:
            raise ParameterError(f"cell size must be > 0, got {value!r}", param=name)
        if name == "margin":
            top = MAX_MARGIN_M if unit == "m" else MAX_MARGIN_CELLS
            if not 0 <= v <= top:
                shown = f"{top:g} m" if unit == "m" else f"{top:g} cells"
                raise ParameterError(
                    f"margin must be between 0 and {shown}, got {value!r}", param=name
                )
        return value if isinstance(value, str) else float(value)
    if kind == "bbox":
        return parse_bbox(value)
    if kind == "flag":
        if not isinstance(value, bool | np.bool_):
            raise ParameterError(f"{name} must be true or false, got {value!r}", param=name)
        return bool(value)
    if kind == "band":  # "MIN:MAX" or two numbers
        parts = value.split(":") if isinstance(value, str) else value
        try:
            if (
                isinstance(parts, bytes)
                or len(parts) != 2
                or any(isinstance(p, bool) for p in parts)
            ):
                raise TypeError
            lo, hi = (float(p) for p in parts)
        except (TypeError, ValueError):
            lo = hi = math.nan
        if not (math.isfinite(lo) and math.isfinite(hi) and meta["lo"] <= lo < hi <= meta["hi"]):
            raise ParameterError(
                f"{name} must be MIN:MAX metres above the ground with 0 <= MIN < MAX <= "
                f"{meta['hi']:,.0f}, got {value!r}",
                param=name,
            )
        return (lo, hi)
    if kind == "files":  # "a.hgt,b.tif" or a sequence of paths
        items = value.split(",") if isinstance(value, str) else value
        if isinstance(items, os.PathLike):
            items = [items]
        try:
            paths = tuple(os.fspath(v) for v in items)
        except TypeError:
            paths = ()
        if not paths or any(not p.strip() for p in paths):
            raise ParameterError(
                f"{name} must be one or more file paths, comma-separated, got {value!r}",
                param=name,
            )
        return tuple(p.strip() for p in paths)
    # file / text: a non-empty path or name
    if not isinstance(value, str | os.PathLike) or not str(value).strip():
        what = "a preset name or a file path" if kind == "text" else "a file path"
        raise ParameterError(f"{name} must be {what}, got {value!r}", param=name)
    return os.fspath(value)
