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
    ``bbox``, ``file`` (a path that must exist), ``text`` (a preset name or a path).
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
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MapError, ParameterError
from ..units import parse_length
from .raster import RULES

__all__ = [
    "MapOptions",
    "map_fields",
    "parse_bbox",
    "MAX_ALTITUDE_M",
    "MAX_CLEARANCE_M",
    "MAX_DEFAULT_HEIGHT_M",
    "MAX_MARGIN_M",
    "MAX_MARGIN_CELLS",
    "MAX_WEIGHT",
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

#: How an error names the option another one needs.
_NEEDS = {"cost_raster": "a cost raster"}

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
        "flight altitude, metres: lower buildings are no obstacle",
        "float",
        lo=0.0,
        hi=MAX_ALTITUDE_M,
        lo_open=True,
        metres=True,
        refused={"npz": _DECIDED, "map": _BLOCKED},
    )
    clearance: float | None = _opt(
        "vertical clearance above roofs, metres (default 0)",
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
    )
    cost_raster: str | None = _opt(
        "cost layer from a GeoTIFF (any CRS): c = 1 + scale * value",
        "file",
        what="cost raster",
        refused={"map": "it has no georeference"},
    )
    cost_scale: float | None = _opt(
        "factor per raster unit (default 1)", "float", lo=0.0, needs="cost_raster"
    )
    cost_nodata: float | None = _opt(
        "value that the raster's nodata stands for", "float", needs="cost_raster"
    )
    risk_weight: float | None = _opt(
        "scale the cost layer's excess: 1 + W (c - 1)",
        "float",
        lo=0.0,
        hi=MAX_WEIGHT,
        flag=False,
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
        for f in dataclasses.fields(self):  # the files given exist (once the kind takes them)
            value = getattr(self, f.name)
            if f.metadata["kind"] == "file" and value is not None and not Path(value).is_file():
                state = "is not a regular file" if Path(value).exists() else "not found"
                raise MapError(f"{f.metadata['what']} {state}: {value}")
        if kind == "map" and self.margin is not None:
            if parse_length(self.margin, what="margin", allow=("m", "cells"))[1] == "m":
                raise ParameterError(
                    f"margin {self.margin!r} is in metres, but {what} has no georeference: "
                    "give the margin in cells (a bare number)",
                    param="margin",
                )
        if self.risk_weight is not None and kind == "osm":
            if self.risk is None and self.cost_raster is None:
                raise ParameterError(
                    "risk_weight needs a cost layer: give risk or cost_raster",
                    param="risk_weight",
                )
        if self.altitude is None:
            idle = [k for k in ("clearance", "default_height") if getattr(self, k) is not None]
            if idle:
                warnings.warn(
                    f"{' and '.join(idle)} without an altitude "
                    f"{'have' if len(idle) > 1 else 'has'} no effect: every building is an "
                    "obstacle at every height",
                    stacklevel=3,
                )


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
    # file / text: a non-empty path or name
    if not isinstance(value, str | os.PathLike) or not str(value).strip():
        what = "a preset name or a file path" if kind == "text" else "a file path"
        raise ParameterError(f"{name} must be {what}, got {value!r}", param=name)
    return os.fspath(value)
