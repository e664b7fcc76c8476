"""The stages of ``uavpath plan`` as library calls: plan, make checked missions, write.

:func:`run_planners` runs several planners on one :class:`~uavpath.planners.Problem` with
one seed; :func:`make_missions` turns their paths into missions and checks each flown
mission against the map's vector footprints (an unsafe mission is kept out); and
:func:`write_outputs` writes the figures and mission files. :func:`sweep_weights` plans at
several risk weights of a cost layer and picks one. :func:`plan_run` does it all for one
problem; its :class:`PlanRun` gives the JSON and the table ``uavpath plan`` prints (made by
:mod:`uavpath.summary`). The CLI only parses, calls these and prints; nothing here prints.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import MapError, ParameterError
from .options import make_options
from .planners import Problem, plan
from .planners.common import make_rng
from .pool import worker_pool
from .result import PlanResult, PlanStatus
from .summary import grid_line, grid_summary, json_value, pareto_table, plan_table

if TYPE_CHECKING:
    from .mission.check import CheckReport
    from .mission.waypoints import Mission
    from .world.grid import Grid

__all__ = [
    "Notice",
    "PlanRun",
    "plan_run",
    "CheckRun",
    "check_file",
    "writes_report",
    "grid_summary",
    "grid_line",
    "plan_table",
    "run_planners",
    "WeightRun",
    "sweep_weights",
    "pareto_rows",
    "pareto_table",
    "json_value",
    "MissionSet",
    "make_missions",
    "output_names",
    "check_outputs",
    "write_outputs",
]


@dataclass(frozen=True)
class Notice:
    """Something the user of a run should know, that is not an error.

    ``code`` tells the kinds apart (a caller decides by it, never by the words):

    * ``"end_moved"``: a start or goal was moved to the nearest free cell;
    * ``"missions_skipped"``: the map has no georeference, so no mission files are made;
    * ``"not_checked"``: the map holds no vector footprints, so missions are not checked;
    * ``"report_skipped"``: ``report.html`` is not written (see :func:`writes_report`);
    * ``"older_removed"``: files of an older run in the output folder were removed;
    * ``"flat_ground"``: no terrain was given, so the ground is taken as flat at home's height.
    """

    code: str
    message: str

    def __str__(self) -> str:
        return self.message


def run_planners(
    problem: Problem,
    params: Mapping[str, Mapping[str, Any]],
    *,
    seed: int | None = None,
    progress: Callable[[str], Callable[[int, int], None] | None] | None = None,
) -> list[PlanResult]:
    """Run each algorithm of ``params`` (name -> its parameters) on ``problem``, in order.

    Every planner gets the same ``seed`` (drawn when None, and reported in each result), so
    a multi-planner run is repeated by its one seed. Parameters are validated for every
    algorithm before the first one runs. ``progress(algorithm)`` may return a per-generation
    callback for DE and ADE.
    """
    for algo, p in params.items():
        make_options(algo, p)
    if seed is None:
        seed = make_rng(None)[1]
    out = []
    for algo, p in params.items():
        cb = progress(algo) if progress is not None and algo != "astar" else None
        out.append(plan(problem, algo, rng=seed, progress=cb, **p))
    return out


@dataclass(frozen=True)
class WeightRun:
    """The planners' results at one risk weight (see :func:`sweep_weights`).

    ``risk`` holds each result's risk under the layer as loaded (the sweep's weight 1), so
    that the weights compare on one scale (a result's own ``risk`` is under its weight's
    layer); ``risk_weight`` is the weight that layer carries (the grid's
    :attr:`~uavpath.world.grid.Grid.cost_weight`: 1 unless a saved grid says otherwise).
    """

    weight: float
    problem: Problem
    results: list[PlanResult]
    risk: list[float]
    risk_weight: float = 1.0


def sweep_weights(
    problem: Problem,
    params: Mapping[str, Mapping[str, Any]],
    weights: Sequence[float],
    *,
    seed: int | None = None,
    progress: Callable[[str], Callable[[int, int], None] | None] | None = None,
) -> tuple[list[WeightRun], int]:
    """Plan at each risk weight ``w``: the grid's cost layer ``c`` becomes ``1 + w (c - 1)``.

    Every run gets the same seed (drawn when None). Returns the runs, in the order of
    ``weights``, and the index of the chosen one: the knee (:func:`uavpath.pareto.knee`) of
    length in metres against risk (under the unweighted layer) for the first algorithm of
    ``params``, among the weights where it found a path (the first weight when none did);
    of two equally near the ideal, the larger weight. Each run's grid records its weight in
    ``risk_weight`` (times the weight the layer was loaded with).

    Raises
    ------
    ParameterError
        The grid has no cost layer, or a weight is not a finite number >= 0.
    """
    from .pareto import knee
    from .search.lines import path_risk
    from .world.risk import weighted

    grid = problem.grid
    if grid.cost is None:
        raise ParameterError("risk weights need a cost layer: give risk or cost_raster")
    layers = [weighted(grid.cost, w) for w in weights]  # every weight checked first
    if seed is None:
        seed = make_rng(None)[1]
    runs = []
    base_w = grid.cost_weight
    for w, layer in zip(weights, layers, strict=True):
        g = grid.replace(risk_weight=base_w * float(w)).with_cost(layer)  # missions say it
        pb = Problem(g, problem.start, problem.goal, problem.notices)
        results = run_planners(pb, params, seed=seed, progress=progress)
        risk = [path_risk(r.path, grid.cost) if r.path.size else math.inf for r in results]
        runs.append(WeightRun(float(w), pb, results, risk, base_w))
    ok = [i for i, run in enumerate(runs) if run.results[0].path.size]
    if not ok:
        return runs, 0
    # the knee, ties going to the larger weight (the safer path): scanned from the last
    ok = ok[::-1]
    pick = knee([[runs[i].results[0].length_m, runs[i].risk[0]] for i in ok])
    return runs, ok[pick]


def pareto_rows(runs: Sequence[WeightRun], chosen: int) -> list[dict[str, Any]]:
    """One row per weight and algorithm: weight, label, status, cost (under the weight's
    layer), risk (under the layer as loaded, comparable across weights) and ``risk_weight``,
    the weight it is under (the layer's own, 1 unless a saved grid's says otherwise), length,
    steps, seconds, and whether it is the chosen weight's (none is when no weight found a
    path: there is no knee to mark)."""
    rows = []
    found = any(run.results[0].path.size for run in runs)
    for i, run in enumerate(runs):
        for r, risk in zip(run.results, run.risk, strict=True):
            rows.append(
                {
                    "weight": run.weight,
                    "algorithm": r.algorithm,
                    "label": r.label,
                    "status": r.status.value,
                    "cost": r.cost,
                    "risk": risk,
                    "risk_weight": run.risk_weight,
                    "length_m": r.length_m,
                    "steps": r.steps,
                    "seconds": r.seconds,
                    "chosen": found and i == chosen,
                }
            )
    return rows


@dataclass(frozen=True)
class MissionSet:
    """Missions of one run, checked.

    Attributes
    ----------
    results : list of PlanResult
        The planners' results, with ``clearance_m`` set where a mission was checked.
    missions : dict
        Algorithm -> Mission for the safe ones (the ones to write).
    checks : dict
        Algorithm -> CheckReport for every checked mission.
    unsafe : dict
        Algorithm -> CheckReport of the missions refused (clearance below the margin).
    unmapped : dict
        Algorithm -> why its mission was refused for flying beyond the map's data, where
        buildings are unknown (one line, :func:`~uavpath.world.load.check_mapped`).
    smoothed : dict
        Algorithm -> ``{"smoothed_waypoints", "smoothed_length_m"}`` with smoothing.
    notices : list of Notice
        What the user should know (missions not checked, files skipped).
    """

    results: list[PlanResult]
    missions: dict[str, Mission] = field(default_factory=dict)
    checks: dict[str, CheckReport] = field(default_factory=dict)
    unsafe: dict[str, CheckReport] = field(default_factory=dict)
    unmapped: dict[str, str] = field(default_factory=dict)
    smoothed: dict[str, dict[str, float]] = field(default_factory=dict)
    notices: list[Notice] = field(default_factory=list)


def make_missions(
    results: Sequence[PlanResult],
    grid: Grid,
    *,
    altitude_m: float | None = None,
    smooth: bool = False,
    end: str = "land",
    speed_m_s: float | None = None,
    unmapped: str = "unknown",
    frame: str | None = None,
) -> MissionSet:
    """Missions for the collision-free results, each checked against the vector city.

    ``frame``: how the files give altitudes (:data:`uavpath.mission.waypoints.FRAMES`;
    default ``amsl`` over a terrain, ``home`` without).

    A mission whose flown legs come closer than the grid's margin to a footprint or no-fly
    zone is not in ``missions`` (it is in ``unsafe``, with the leg and the building). Nor is
    one that flies beyond the map's data (:attr:`~uavpath.world.grid.Grid.data_bbox`, else
    the grid's box), where buildings are unknown (it is in ``unmapped``, with the position):
    the rule ``check`` applies to a mission file
    (:func:`~uavpath.world.load.check_mapped`), unless ``unmapped="empty"`` says that the
    area beyond the data is known to hold no building. On a grid without a georeference no
    mission is made (a notice says so); with ``smooth`` the smoothed path's figures are
    still reported.

    Raises
    ------
    ParameterError
        ``unmapped`` is not ``"unknown"`` or ``"empty"``.
    """
    from .mission import make_mission, smooth_path
    from .mission.check import check_mission
    from .world.load import UNMAPPED, UnmappedError, check_mapped

    if unmapped not in UNMAPPED:
        raise ParameterError(f"unmapped must be one of {', '.join(UNMAPPED)}, got {unmapped!r}")
    results = list(results)
    # filled here, then frozen together: no MissionSet is changed once made
    missions: dict[str, Mission] = {}
    checks: dict[str, CheckReport] = {}
    unsafe: dict[str, CheckReport] = {}
    unmapped_why: dict[str, str] = {}
    smoothed: dict[str, dict[str, float]] = {}
    notices: list[Notice] = []
    georef = grid.georef.kind != "none"
    data_box = grid.data_bbox or grid.georef.bbox
    source = Path(str(grid.meta.get("source", "the map"))).name
    if not georef:
        notices.append(
            Notice("missions_skipped", "the map has no georeference: mission files skipped")
        )
    elif grid.terrain is None:
        notices.append(
            Notice(
                "flat_ground",
                "the ground is assumed flat at home's height: give the terrain (--terrain "
                "DEM) where it is not"
                + (
                    "; --assume-flat: the map's spot heights are not checked"
                    if grid.options.assume_flat
                    else ""
                ),
            )  # fmt: skip
        )
    for i, r in enumerate(results):
        if r.status is not PlanStatus.EXACT:
            continue
        if not georef:
            if smooth:
                verts, _ = smooth_path(grid.occupied, r.path, grid.cost)
                smoothed[r.algorithm] = {
                    "smoothed_waypoints": len(verts),
                    "smoothed_length_m": grid.georef.polyline_length_m(verts),
                }
            continue
        m = make_mission(
            grid,
            r.path,
            altitude_m=altitude_m,
            altitudes_m=r.altitudes_m if len(r.altitudes_m) else None,
            smooth=smooth,
            name=f"uavpath {r.label}",
            properties={
                "algorithm": r.algorithm,
                "cost_cells": r.cost,
                "seed": r.seed,
                "status": r.status.value,
                # what the cost layer added to the path's cost (cells), and its weight
                **(
                    {"risk_cells": r.risk, "risk_weight": grid.cost_weight}
                    if grid.cost is not None
                    else {}
                ),
            },
            end=end,
            speed_m_s=speed_m_s,
            frame=frame,
        )
        if smooth:
            smoothed[r.algorithm] = {
                "smoothed_waypoints": len(m.lon),
                "smoothed_length_m": m.length_m,
            }
            if grid.cost is not None:  # what is flown is the smoothed polyline: its risk
                from .search.lines import polyline_risk

                r = replace(r, risk=polyline_risk(m.cells, grid.cost))
                results[i] = r
                m = m.with_properties(risk_cells=r.risk)
        rep = check_mission(grid, m)
        if rep is None:
            note = Notice(
                "not_checked", "the map holds no vector footprints: missions are not checked"
            )
            if note not in notices:
                notices.append(note)
        else:
            m = m.with_properties(
                clearance_m=rep.min_clearance_m, margin_m=rep.margin_m, safe=rep.safe
            )
            results[i] = replace(r, clearance_m=rep.min_clearance_m)
            checks[r.algorithm] = rep
            if not rep.safe:
                unsafe[r.algorithm] = rep
        if unmapped == "unknown" and data_box is not None:
            try:
                flight = m.flight()  # type: ignore[no-untyped-call]  # the legs check_mission checks
                check_mapped(flight, data_box, source)
            except UnmappedError as e:
                unmapped_why[r.algorithm] = str(e)
        if r.algorithm not in unsafe and r.algorithm not in unmapped_why:
            missions[r.algorithm] = m
    return MissionSet(results, missions, checks, unsafe, unmapped_why, smoothed, notices)


#: The name of a run's manifest in its output folder (see :func:`write_outputs`).
MANIFEST = "run.json"
#: The files of one algorithm's mission.
MISSION_SUFFIXES = (".geojson", ".kml", ".plan", ".waypoints")
#: The figures of a run, whichever algorithms it ran.
FIGURES = ("paths.png", "convergence.png", "pareto.png", "profile.png", "report.html")


def output_names(algorithms: Sequence[str]) -> list[str]:
    """The names a run of ``algorithms`` may write into its folder (the manifest aside): the
    figures and each algorithm's mission files."""
    return [*FIGURES, *(a + s for a in dict.fromkeys(algorithms) for s in MISSION_SUFFIXES)]


def check_outputs(out: str | Path, algorithms: Sequence[str]) -> Path:
    """Refuse, before any work, a folder ``out`` into which :func:`write_outputs` would refuse
    to write a run of ``algorithms``: one that holds, under a name of the run's files
    (:func:`output_names`), a folder or a file that no earlier run's ``run.json`` lists as
    it is (the user's own ``report.html``, a mission edited since), or a file that
    ``run.json`` lists and that has changed since.

    Raises
    ------
    UavpathError, OSError
        As :func:`uavpath.io.check_output_set`: ``FileExistsError`` and
        ``IsADirectoryError`` name the file.
    """
    from .io import check_output_set

    return check_output_set(out, output_names(algorithms), manifest=MANIFEST)


def writes_report(grid: Grid) -> Notice | None:
    """Why :func:`write_outputs` writes no ``report.html`` for ``grid`` (None: it writes one).

    The page draws the map in lon/lat, so it needs a georeferenced grid with a box.
    """
    if grid.georef.kind == "none":
        return Notice("report_skipped", "report.html skipped: the map has no georeference")
    if not grid.georef.bbox:
        return Notice("report_skipped", "report.html skipped: the map's georeference has no box")
    return None


def write_outputs(
    out: str | Path,
    missions: MissionSet,
    problem: Problem,
    *,
    title: str = "",
    pareto: Sequence[Mapping[str, Any]] = (),
    command: str = "",
    notice: Callable[[Notice], None] | None = None,
) -> list[Path]:
    """Write a run's figures, missions and manifest into the folder ``out``, as one set.

    The files are ``paths.png`` (every path found), ``convergence.png`` (DE and ADE runs),
    each safe mission's ``<algorithm>.plan/.waypoints/.geojson/.kml``, ``report.html`` (the
    interactive page, on georeferenced grids) and the manifest ``run.json``. They are
    written into a temporary folder beside ``out`` and moved in
    together at the end (:class:`~uavpath.io.OutputSet`), so that ``out`` never holds a
    mix of two runs:

    * every file of the older run in ``out`` (those its ``run.json`` lists) that this run
      did not write is removed, whatever algorithm wrote it: the folder holds one run's
      missions, never an older run's beside a new report (``notice`` is told which);
    * a file of ``out`` that no earlier run's ``run.json`` lists as it is now (the user's
      own ``report.html``, a mission edited since) is never overwritten nor removed: a run
      that would replace it is refused (``FileExistsError`` naming it, before anything
      moves; :func:`check_outputs` makes the same test before any work). Files of other
      names are left alone;
    * ``run.json`` names the run: uavpath version, seed, start, goal, each algorithm's
      status, the missions written (and, under ``unmapped``, why one was not), and every
      file of the run with its size and SHA-256. It is moved in last and out first, so
      while it is there, the files it lists are this run's, and a file it does not list is
      not;
    * a run that fails or is interrupted (``KeyboardInterrupt``, SIGTERM under the CLI)
      leaves ``out`` as it was, and no temporary file or folder.

    Parameters
    ----------
    out : str or Path
        The folder (made when missing).
    missions : MissionSet
        The run's results and checked missions.
    problem : Problem
        Its grid (the map the run planned on, with the chosen weight's cost layer after a
        sweep), start and goal.
    title : str
        The title of ``paths.png``.
    pareto : rows of :func:`pareto_rows`, optional
        A risk-weight sweep: ``pareto.png`` (length against risk) is written, and the rows go
        into ``run.json``.
    command : str
        The command line shown in ``report.html`` (the interactive page,
        :mod:`uavpath.webreport`), written for every georeferenced grid.
    notice : callable, optional
        Called with a :class:`Notice`: first when no ``report.html`` is written
        (:func:`writes_report`), then when the run removed files of an older run.

    Returns
    -------
    list of Path
        The files written, in ``out``, the manifest last.

    Raises
    ------
    FileExistsError, IsADirectoryError
        A file or folder of ``out`` in the way (see above); ``out`` is left as it was.
    """
    from . import __version__
    from .io import OutputSet
    from .mission import write_mission_files
    from .viz import save_convergence_png, save_paths_png, save_risk_pareto_png

    out = Path(out)
    grid = problem.grid
    skip = writes_report(grid)
    if skip is not None and notice is not None:
        notice(skip)
    results = missions.results
    seeds = sorted({r.seed for r in results if r.seed is not None})
    info: dict[str, Any] = {
        "uavpath": __version__,
        "seed": seeds[0] if len(seeds) == 1 else seeds or None,
        "start": [int(v) for v in problem.start],
        "goal": [int(v) for v in problem.goal],
        "algorithms": {r.algorithm: r.status.value for r in results},
        "missions": list(missions.missions),
    }
    if missions.unmapped:
        info["unmapped"] = dict(missions.unmapped)
    if missions.unsafe:  # why each mission not written for its check was not (one line)
        info["unsafe"] = {a: rep.message() for a, rep in missions.unsafe.items()}
    if grid.cost is not None:
        risk = {k: grid.meta[k] for k in ("risk", "cost_raster") if k in grid.meta}
        if grid.risk_weight is not None:
            risk["risk_weight"] = grid.risk_weight
        risk.update({r.algorithm: json_value(r.risk) for r in results})
        info["risk"] = risk
    if pareto:
        info["pareto"] = [{k: json_value(v) for k, v in row.items()} for row in pareto]
    staged: list[Path] = []
    with worker_pool(1, always=True) as pool, OutputSet(out, manifest=MANIFEST, info=info) as files:
        assert pool is not None  # always=True
        layers = None
        if skip is None:
            from .webreport import map_layers

            # The page's map layers (about 1 s on the dense city, mostly shapely and numpy,
            # which release the GIL) are made while the figures are drawn, with a copy of the
            # georeference: its pyproj transformers are its own, not this thread's.
            layers = pool.submit(map_layers, grid, replace(grid.georef))
        ok = [r for r in results if r.status in (PlanStatus.EXACT, PlanStatus.APPROXIMATE)]
        paths_png = files.path("paths.png")
        save_paths_png(grid, ok, paths_png, start=problem.start, goal=problem.goal, title=title)
        staged.append(paths_png)
        # a history of one value (ADE with D = 1, no generation run) draws no curve
        evolved = [r for r in results if len(r.history) > 1]
        if evolved:
            save_convergence_png(evolved, files.path("convergence.png"))
            staged.append(files.path("convergence.png"))
        if pareto:
            save_risk_pareto_png(pareto, files.path("pareto.png"))
            staged.append(files.path("pareto.png"))
        for algo, m in missions.missions.items():
            staged += [Path(p) for p in write_mission_files(files.path(), algo, m)]
        if grid.terrain is not None and missions.missions:
            from .mission.profile import profile
            from .viz import save_profile_png

            labels = {r.algorithm: r.label for r in results}
            profiles = [(labels[a], profile(grid, m)) for a, m in missions.missions.items()]
            save_profile_png(profiles, files.path("profile.png"))
            staged.append(files.path("profile.png"))
        if skip is None:
            from .io import atomic_write_text
            from .webreport import report_html

            page = report_html(
                problem,
                missions,
                title=title or "uavpath plan",
                files=[p.name for p in staged] + [MANIFEST],
                command=command,
                pareto=pareto,
                layers=layers.result() if layers is not None else None,
            )
            staged.append(Path(atomic_write_text(files.path("report.html"), page)))
    if files.removed and notice is not None:
        notice(
            Notice(
                "older_removed",
                f"removed the older run's {', '.join(files.removed)} from {out}: not written "
                "by this run",
            )
        )
    return [out / p.name for p in staged] + [out / MANIFEST]


@dataclass(frozen=True)
class PlanRun:
    """One ``plan``: the problem planned (after a sweep, with the chosen weight's layer), the
    checked missions, and the sweep's rows (:func:`pareto_rows`; empty without a sweep)."""

    problem: Problem
    missions: MissionSet
    pareto: tuple[dict[str, Any], ...] = ()

    @property
    def ok(self) -> bool:
        """True when some planner found an exact path, none found that there is none, and
        no mission failed the vector check (``uavpath plan`` exits 0)."""
        results = self.missions.results
        failed = [r for r in results if r.status is not PlanStatus.EXACT]
        no_path = any(r.status is PlanStatus.NO_PATH for r in results)
        return not (len(failed) == len(results) or no_path or self.missions.unsafe)

    def to_json(self) -> dict[str, Any] | list[dict[str, Any]]:
        """What ``uavpath plan --json`` prints (:func:`uavpath.summary.plan_json`)."""
        from .summary import plan_json

        return plan_json(self.problem, self.missions, self.pareto)

    def table(self, written: Sequence[Path] = ()) -> list[str]:
        """What ``uavpath plan`` prints (:func:`uavpath.summary.plan_table`)."""
        return plan_table(self.problem, self.missions, written, self.pareto)

    def write(self, out: str | Path, **kw: Any) -> list[Path]:
        """:func:`write_outputs` of this run into ``out`` (``kw``: its keywords)."""
        return write_outputs(out, self.missions, self.problem, pareto=self.pareto, **kw)


def plan_run(
    problem: Problem,
    params: Mapping[str, Mapping[str, Any]],
    *,
    weights: Sequence[float] | None = None,
    seed: int | None = None,
    progress: Callable[[str], Callable[[int, int], None] | None] | None = None,
    notice: Callable[[Notice], None] | None = None,
    **mission: Any,
) -> PlanRun:
    """Plan ``problem`` with each algorithm of ``params`` (:func:`run_planners`), or at each
    of ``weights`` (:func:`sweep_weights`, the chosen weight's run kept), and make its
    checked missions (:func:`make_missions`, with the keywords ``mission``).

    ``notice`` is called with each :class:`Notice` as it is known: after planning, the
    problem's (code ``"end_moved"``: a start or goal moved to a free cell), then, once the
    missions are made, theirs.
    """
    say = notice if notice is not None else (lambda n: None)
    pareto: list[dict[str, Any]] = []
    if weights is None:
        results = run_planners(problem, params, seed=seed, progress=progress)
    else:
        runs, chosen = sweep_weights(problem, params, weights, seed=seed, progress=progress)
        pareto = pareto_rows(runs, chosen)
        problem, results = runs[chosen].problem, runs[chosen].results
    for text in problem.notices:
        say(Notice("end_moved", text))
    missions = make_missions(results, problem.grid, **mission)
    for n in missions.notices:
        say(n)
    return PlanRun(problem, missions, tuple(pareto))


@dataclass(frozen=True)
class CheckRun:
    """One ``check``: the mission read, its report, and the map it was checked against
    (``source``, its ``crs``, the count of its ``obstacles``)."""

    mission: str
    flight: Any
    report: CheckReport
    obstacles: int
    crs: str
    source: str

    def to_json(self) -> dict[str, Any]:
        """What ``uavpath check --json`` prints (:func:`uavpath.summary.check_json`)."""
        from .summary import check_json

        return check_json(self.mission, self.source, self.crs, self.flight, self.report)

    def lines(self) -> list[str]:
        """What ``uavpath check`` prints (:func:`uavpath.summary.check_lines`)."""
        from .summary import check_lines

        return check_lines(self.mission, self.source, self.obstacles, self.flight, self.report)


def _terrain_under(opts: Any, flight: Any, obstacles: Any, margin_m: float, spots: Any = ()) -> Any:
    """The terrain of ``opts`` under ``flight``, its margin and the footprints within it,
    raised to the map's ``spots`` that stand above it."""
    import warnings

    from .world.envelope import reach, standing_on_unknown_ground
    from .world.terrain import read_terrain, spots_raised_message

    lon, lat = flight.extent_lonlat()
    box = reach(obstacles, (lon.min(), lat.min(), lon.max(), lat.max()), margin_m + 1.0)
    pad = 2.0 / 110_000.0  # 2 m of latitude: the flight's own extent, rounded outwards
    box = (box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad)
    terrain = read_terrain(opts.terrain, bbox=box, voids=opts.terrain_voids or "unknown")
    # Without "fill" a flight over a void is refused (check_flight), and one beside it
    # does not depend on it: only trusted fills are worth a warning, and the buildings that
    # the unknown ground makes as tall as the sky (a leg near one is unsafe, and would not
    # say why).
    n = terrain.voids_filled
    if n and opts.terrain_voids == "fill":
        warnings.warn(
            f"{n} void sample{'' if n == 1 else 's'} of the terrain near the flight filled "
            "from the highest valid neighbours and trusted (--terrain-voids fill)",
            stacklevel=3,
        )
    on_voids = standing_on_unknown_ground(terrain, obstacles)
    if on_voids:
        warnings.warn(on_voids, stacklevel=3)
    terrain = terrain.with_spots(spots)
    if terrain.raised_by:
        warnings.warn(spots_raised_message(terrain, "the flight"), stacklevel=3)
    return terrain


def check_file(
    mission: str | Path,
    flight: Any,
    map_path: str | Path | None,
    margin_m: float,
    *,
    no_fly: str | Path | None = None,
    unmapped: str = "unknown",
    terrain: Any = None,
    assume_flat: bool = False,
    **check: Any,
) -> CheckRun:
    """Check ``flight`` (the mission file ``mission``, as
    :func:`~uavpath.mission.read.read_mission` read it) against the footprints and no-fly
    zones of ``map_path`` (None: the sample city) with the clearance ``margin_m`` (metres).

    The map must know the buildings around every point flown, loiter circles included
    (:func:`~uavpath.world.load.load_obstacles` refuses one beyond its data unless
    ``unmapped="empty"``). ``check``: keywords of :func:`~uavpath.mission.check.check_flight`.

    ``terrain``: a :class:`~uavpath.world.mapoptions.MapOptions` whose ``terrain`` (DEM
    files), ``terrain_voids`` and ``ceiling`` are those of the check; with DEM files every
    leg is checked in 3D (the terrain read under the flight and the footprints within its
    margin, :func:`~uavpath.world.envelope.reach`; filled voids are warned about). Without
    them the map's spot heights are checked (a leg near a spot higher than it is unsafe:
    the ground is not flat there), unless ``assume_flat``.
    """
    from types import SimpleNamespace

    from .mission.check import check_flight
    from .world.load import load_obstacles

    # the regions' points come after the positions, labelled with their region
    lon, lat = flight.extent_lonlat()
    labels = [*flight.labels, *(r.label for r in flight.regions for _ in r.lon)]
    near = SimpleNamespace(lon=lon, lat=lat, labels=labels)
    spots: list[Any] = []
    obstacles, crs, source = load_obstacles(
        map_path, no_fly=no_fly, near=near, unmapped=unmapped, spots=spots
    )
    if terrain is not None and terrain.terrain is not None:
        check["terrain"] = _terrain_under(terrain, flight, obstacles, margin_m, spots)
        check["ceiling_m"] = terrain.ceiling_m
    elif not assume_flat:
        check["spots"] = tuple(spots)
    report = check_flight(flight, obstacles, crs, margin_m, **check)
    if report.unverified is not None:
        # not a verdict on the flight but on what is known of its world: one line, exit 2
        raise MapError(report.unverified)
    return CheckRun(str(mission), flight, report, len(obstacles), crs, source)
