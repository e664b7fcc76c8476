"""What ``uavpath`` prints, built as data and text: grids, plans and mission checks.

The JSON documents and text tables of ``grid``, ``plan`` and ``check`` are made here, so
that the CLI only prints them and a library caller gets the same documents without it
(``json.dumps(plan_json(...))`` is what ``uavpath plan --json`` prints). Both
:mod:`uavpath.pipeline` and :mod:`uavpath.webreport` use these summaries; this module imports
neither of them at run time. Nothing here prints.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .attribution import OSM
from .result import PlanStatus
from .values import json_value

if TYPE_CHECKING:
    from .mission.check import CheckReport
    from .mission.read import FlightPath
    from .pipeline import MissionSet
    from .planners import Problem
    from .world.grid import Grid

__all__ = [
    "grid_summary",
    "grid_line",
    "grid_title",
    "pareto_table",
    "plan_table",
    "plan_json",
    "plan_messages",
    "unmapped_message",
    "check_json",
    "check_lines",
    "json_value",
    "PARETO_HEADING",
    "length_unit",
    "risk_head",
]

#: The line above the risk-weight rows of ``plan``'s table.
PARETO_HEADING = (
    "risk weights (cost under each row's weight, risk under the weight its column names, the "
    "same for every row so that they compare; * chosen, the knee of length against risk):"
)


def _fixed(v: float) -> str:
    """Two decimals, or 4 significant digits past 1e7 (a column stays one column)."""
    return f"{v:.2f}" if abs(v) < 1e7 else f"{v:.4g}"


def grid_summary(grid: Grid) -> dict[str, Any]:
    """A grid's size, cells, box, footprints and margin, as JSON-ready values.

    ``footprints_read`` counts the footprints in the file, ``footprints_obstacles`` those
    that are obstacles at the flight altitude, ``footprints_on_grid`` those that cover a
    cell, ``footprints_lost`` those that cover none under the centre rule (None where the
    grid has no vector footprints). ``cost`` describes the cost layer (None without one):
    its source, weight, and the factors' range and mean over free cells.
    """
    geo = grid.georef
    cost = None
    if grid.cost is not None:
        free = grid.cost[~grid.occupied]
        cost = {
            "risk": grid.meta.get("risk"),
            "cost_raster": grid.meta.get("cost_raster"),
            "risk_weight": grid.risk_weight,
            "min": float(free.min()) if free.size else None,
            "max": float(free.max()) if free.size else None,
            "mean": float(free.mean()) if free.size else None,
        }
    return {
        "width": grid.width,
        "height": grid.height,
        "cell": {"value": geo.cell, "unit": geo.unit if geo.kind != "none" else "cell"},
        "bbox": list(geo.bbox) if geo.bbox else None,
        "data_bbox": list(grid.data_bbox) if grid.data_bbox else None,
        "crs": geo.crs,
        # footprints only: no-fly zones are obstacles too, but no building
        "buildings": grid.meta.get("buildings_on_grid", grid.n_buildings),
        "no_fly_zones": grid.meta.get("no_fly_zones"),
        "footprints_read": grid.meta.get("buildings_in_file"),
        "footprints_obstacles": grid.meta.get("obstacle_buildings"),
        "footprints_on_grid": grid.meta.get("buildings_on_grid"),
        "footprints_lost": grid.meta.get("footprints_lost"),
        "raster": grid.raster,
        "margin_m": grid.margin_m,
        "margin_cells": grid.margin_cells,
        "occupied_fraction": round(grid.occupied_fraction, 6),
        "cost": cost,
        "ground": ground_summary(grid),
    }


def ground_summary(grid: Grid) -> dict[str, Any] | None:
    """What a grid takes the ground to be, as JSON-ready values (None without a
    georeference): the terrain's files, datum, range (metres AMSL, the cells' highest
    ground) and filled voids, the way to fly (``flat``: no terrain, the ground flat at
    home's height; ``altitude``: one altitude above home; ``agl``: between two heights above
    the ground), the vertical limits and, once a flight is set, home's altitude AMSL."""
    if grid.georef.kind == "none":
        return None
    opts = grid.options
    if grid.terrain is None or grid.envelope is None:
        return {"mode": "flat", "assume_flat": bool(opts.assume_flat), "spots": len(grid.spots)}
    env = grid.envelope
    return {
        "mode": "agl" if opts.agl is not None else "altitude",
        "terrain": [Path(p).name for p in grid.terrain.sources],
        "datum": grid.terrain.datum,
        "voids_filled": grid.terrain.voids_filled,
        "ground_min_m": float(env.ground_min.min()),
        "ground_max_m": float(env.ground_max.max()),
        "clearance_m": env.clearance_m,
        "ceiling_m": env.ceiling_m,
        "agl_m": list(opts.agl) if opts.agl is not None else None,
        "altitude_m": opts.altitude if opts.agl is None else None,
        "home_amsl_m": None if grid.flight is None else grid.flight[0],
    }


def ground_line(ground: Mapping[str, Any] | None) -> str:
    """One line on the ground from :func:`ground_summary` ("" without a georeference)."""
    if ground is None:
        return ""
    if ground["mode"] == "flat":
        why = (
            "taken as flat (--assume-flat)"
            if ground["assume_flat"]
            else f"assumed flat at home's height (no --terrain; {ground['spots']} spot heights "
            "of the map checked)"
        )
        return f"ground {why}"
    fly = (
        f"flight {ground['agl_m'][0]:g} to {ground['agl_m'][1]:g} m above the ground"
        if ground["mode"] == "agl"
        else f"flight {50.0 if ground['altitude_m'] is None else ground['altitude_m']:g} m "
        "above home"
        + ("" if ground["home_amsl_m"] is None else f" (home {ground['home_amsl_m']:.1f} m AMSL)")
    )
    return (
        f"terrain {', '.join(ground['terrain'])} ({ground['datum']}): ground "
        f"{ground['ground_min_m']:.0f} to {ground['ground_max_m']:.0f} m AMSL, {fly}, clearance "
        f"{ground['clearance_m']:g} m, ceiling {ground['ceiling_m']:g} m"
    )


def grid_line(summary: Mapping[str, Any]) -> str:
    """One line describing a grid from its :func:`grid_summary`."""
    read = summary["footprints_read"]
    if summary["margin_m"] is not None:
        margin = f"margin {summary['margin_m']:g} m from footprint edges"
    else:
        margin = f"margin {summary['margin_cells']:g} cells between centres"
    return (
        f"grid {summary['width']} x {summary['height']} cells of {summary['cell']['value']:g} "
        f"{summary['cell']['unit']}, "
        + (f"{read} footprints read, " if read is not None else "")
        + f"{summary['buildings']} on the grid ({summary['raster']}), "
        f"{100 * summary['occupied_fraction']:.1f}% occupied ({margin})"
        + _cost_words(summary.get("cost"))
    )


def _cost_words(cost: Mapping[str, Any] | None) -> str:
    if not cost or cost["max"] is None:
        return ""
    src = " and ".join(str(cost[k]) for k in ("risk", "cost_raster") if cost.get(k))
    return (
        f", cost layer{' ' + src if src else ''} (weight {cost['risk_weight'] or 1:g}): "
        f"factors {cost['min']:g}-{cost['max']:g}, mean {cost['mean']:.2f}"
    )


def grid_title(grid: Grid) -> str:
    """The title of a grid's pictures: its source file, its size, and the OSM attribution on
    a georeferenced grid."""
    src = Path(grid.meta.get("source", "grid")).name
    note = f" - map data {OSM}" if grid.georef.kind != "none" else ""
    return f"{src}: {grid.width} x {grid.height} cells{note}"


def length_unit(grid: Grid) -> str:
    """The unit of a grid's lengths and clearances: ``"m"``, or ``"cell"`` on a grid
    without a georeference (a Moving AI map: a step is one cell, or sqrt 2 of one)."""
    return "m" if grid.georef.kind != "none" else "cell"


def risk_head(weight: float) -> str:
    """The label of a risk column: the weight of the layer the risk is measured under."""
    return f"risk (w={weight:g})"


def pareto_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The rows of :func:`uavpath.pipeline.pareto_rows` as text lines (the chosen weight
    marked ``*``; the risk column named by the weight its risks are under)."""
    head = risk_head(rows[0]["risk_weight"]) if rows else "risk"
    rw = max(10, len(head) + 1)
    lines = [
        f"{'weight':>8}  {'algorithm':<12}{'status':<13}{'cost':>10}{head:>{rw}}"
        f"{'length m':>11}{'steps':>7}"
    ]
    for r in rows:
        ok = r["steps"] > 0 or r["status"] == "exact"
        cost = _fixed(r["cost"]) if ok else "-"
        risk = _fixed(r["risk"]) if ok else "-"
        length = f"{r['length_m']:.1f}" if ok else "-"
        mark = "*" if r["chosen"] else " "
        lines.append(
            f"{r['weight']:>7.4g}{mark}  {r['label']:<12}{r['status']:<13}{cost:>10}{risk:>{rw}}"
            f"{length:>11}{r['steps']:>7}"
        )
    return lines


def plan_table(
    problem: Problem,
    missions: MissionSet,
    written: Sequence[Path] = (),
    pareto: Sequence[Mapping[str, Any]] = (),
) -> list[str]:
    """The results of a run as text lines, as ``uavpath plan`` prints them: one row per
    planner, the seed, the rows of a risk-weight sweep (``pareto``, :func:`pareto_table`)
    and the files ``written``."""
    grid = problem.grid
    smooth = bool(missions.smoothed)
    risky = grid.cost is not None
    head = risk_head(grid.cost_weight)  # the chosen weight's after a sweep
    rw = max(10, len(head) + 1)
    u = "m" if length_unit(grid) == "m" else "cells"
    lw, cw, sw = max(11, len(u) + 9), max(13, len(u) + 12), max(12, len(u) + 11)
    ground = ground_line(ground_summary(grid))
    lines = [
        f"{grid.width} x {grid.height} grid, start {problem.start} -> goal {problem.goal}",
        f"{'algorithm':<12}{'status':<13}{'cost':>10}"
        + (f"{head:>{rw}}" if risky else "")
        + f"{'steps':>7}{'length ' + u:>{lw}}{'clearance ' + u:>{cw}}{'seconds':>10}"
        + (f"{'smoothed ' + u:>{sw}}" if smooth else ""),
    ]
    for r in missions.results:
        cost = _fixed(r.cost) if r.path.size else "-"
        risk = (_fixed(r.risk) if r.path.size else "-") if risky else ""
        length = f"{r.length_m:.1f}" if r.path.size else "-"
        clr = "-" if r.clearance_m is None else f"{r.clearance_m:.2f}"
        sm = missions.smoothed.get(r.algorithm, {}).get("smoothed_length_m")
        lines.append(
            f"{r.label:<12}{r.status.value:<13}{cost:>10}"
            + (f"{risk:>{rw}}" if risky else "")
            + f"{r.steps:>7}{length:>{lw}}{clr:>{cw}}{r.seconds:>10.3f}"
            + (f"{sm:>{sw}.1f}" if sm is not None else "")
        )
    seeds = {r.seed for r in missions.results if r.algorithm != "astar" and r.seed is not None}
    if ground:
        lines.append(ground)
    if seeds:
        lines.append(f"seed {', '.join(str(s) for s in sorted(seeds))}")
    if pareto:
        lines += [PARETO_HEADING, *pareto_table(pareto)]
    return lines + [f"  wrote {w}" for w in written]


def plan_json(
    problem: Problem, missions: MissionSet, pareto: Sequence[Mapping[str, Any]] = ()
) -> dict[str, Any] | list[dict[str, Any]]:
    """The results of a run as JSON-ready data, as ``uavpath plan --json`` prints them: one
    object per planner (a list of them for several, the object itself for one).

    Each is the result's :meth:`~uavpath.result.PlanResult.to_dict` with the start and goal
    cells, ``length_unit`` (:func:`length_unit`: ``"cell"`` where ``length_m`` and the other
    ``_m`` figures are in cells, on a grid without a georeference), the smoothed path's
    figures (with smoothing), ``mission_check`` (the vector check of its mission, without
    the legs) and ``mission_unmapped`` (why its mission was refused for flying beyond the
    map's data) where they apply; on a grid with a cost layer, ``risk_weight``, the weight
    its ``risk`` is under (the chosen one after a sweep); after a risk-weight sweep
    (``pareto``), this planner's row at each weight (each with the ``risk_weight`` its own
    ``risk`` is under).
    """
    docs = []
    for r in missions.results:
        d = r.to_dict()
        d.update(missions.smoothed.get(r.algorithm, {}))
        d["start"], d["goal"] = list(problem.start), list(problem.goal)
        d["length_unit"] = length_unit(problem.grid)  # of length_m, clearance_m, smoothed
        if r.algorithm in missions.checks:
            rep = missions.checks[r.algorithm].to_dict()
            d["mission_check"] = {k: v for k, v in rep.items() if k != "legs"}
        if r.algorithm in missions.unmapped:
            d["mission_unmapped"] = missions.unmapped[r.algorithm]
        if problem.grid.cost is not None:  # the weight ``risk`` is under (the chosen one)
            d["risk_weight"] = problem.grid.cost_weight
        if pareto:
            d["pareto"] = [
                {k: json_value(v) for k, v in row.items() if k not in ("algorithm", "label")}
                for row in pareto
                if row["algorithm"] == r.algorithm
            ]
        docs.append(d)
    return docs if len(docs) > 1 else docs[0]


def plan_messages(missions: MissionSet) -> list[str]:
    """What went wrong in a run, one line each: every planner that found no exact path (its
    message), then every mission not written, unsafe or flying beyond the map's data."""
    results = missions.results
    lines = [f"{r.label}: {r.message}" for r in results if r.status is not PlanStatus.EXACT]
    lines += [
        f"{r.label}: mission not written, {missions.unsafe[r.algorithm].message()}"
        for r in results
        if r.algorithm in missions.unsafe
    ]
    lines += [
        f"{r.label}: mission not written, {missions.unmapped[r.algorithm]}"
        for r in results
        if r.algorithm in missions.unmapped
    ]
    return lines


def unmapped_message(problem: Problem, missions: MissionSet) -> str | None:
    """The one line that says which missions were not written for flying beyond the data of
    the map (None when none was)."""
    beyond = [r.label for r in missions.results if r.algorithm in missions.unmapped]
    if not beyond:
        return None
    grid = problem.grid
    box = ",".join(f"{v:.5f}" for v in grid.data_bbox or grid.georef.bbox or ())
    many = len(beyond) > 1
    return (
        f"the mission{'s' * many} of {', '.join(beyond)} not written: "
        f"{'they fly' if many else 'it flies'} beyond the data of "
        f"{Path(grid.meta.get('source', 'the map')).name} (W,S,E,N {box}), where "
        "buildings are unknown"
    )


def check_json(
    mission: str | Path, source: str, crs: str | None, flight: FlightPath, report: CheckReport
) -> dict[str, Any]:
    """A mission check as JSON-ready data, as ``uavpath check --json`` prints it: the file,
    the map (``source``) and its CRS, the report, the reader's notes and altitude guesses."""
    doc = {"mission": str(mission), "map": source, "crs": crs, **report.to_dict()}
    doc["notes"] = list(flight.notes)
    doc["altitude_guesses"] = list(flight.altitude_guesses)
    return doc


def check_lines(
    mission: str | Path, source: str, obstacles: int, flight: FlightPath, report: CheckReport
) -> list[str]:
    """A mission check as text lines, as ``uavpath check`` prints it: the legs against the
    ``obstacles`` (their count) of ``source``, the reader's notes and the verdict."""
    n = len(report.legs)
    head = f"{mission}: {n} leg{'' if n == 1 else 's'} against {obstacles} obstacles of {source}"
    return [head, *report.table(), *(f"note: {n}" for n in flight.notes), report.message()]
