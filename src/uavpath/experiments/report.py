"""Tables and figures from the results database alone (the paper's Table 3, Fig. 7, Fig. 8).

Statistics per configuration and scenario, over its feasible runs (status ``exact``):
best and mean +- SD of steps and of cost, mean +- SD of seconds over all runs; SD is the
sample standard deviation (ddof = 1), shown as "-" with fewer than two values.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UavpathError
from ..io import atomic_write_text
from .store import Store

__all__ = [
    "Stat",
    "table",
    "write_report",
    "report_names",
    "check_rows",
    "LOCK_TIMEOUT",
    "REPORT_MANIFEST",
]

#: The manifest of a report's files in its folder (:class:`uavpath.io.OutputSet`), beside
#: ``plan``'s ``run.json`` and ``tune``'s ``tune.json``: no file name of one set is another's.
REPORT_MANIFEST = "report.json"


def _suffix(scenarios: list[str], scenario: str) -> str:
    """The figures' name suffix of ``scenario``: none when it is the only one; a ``/`` (a
    folder in a file name) as ``_``."""
    return "" if len(scenarios) == 1 else "-" + scenario.replace("/", "_")


def report_names(scenarios) -> list[str]:
    """The files :func:`write_report` writes for rows of ``scenarios`` (names, in order;
    none: only the tables), without the manifest."""
    scenarios = list(dict.fromkeys(scenarios))
    figures = [f"fig{n}{_suffix(scenarios, sc)}.png" for sc in scenarios for n in (7, 8)]
    return ["table3.md", "table3.csv", *figures]


@dataclass(frozen=True)
class Stat:
    scenario: str
    label: str
    algorithm: str
    params: dict
    runs: int
    feasible: int
    best_steps: float
    mean_steps: float
    sd_steps: float
    best_cost: float
    mean_cost: float
    sd_cost: float
    mean_seconds: float
    sd_seconds: float


def _sd(v) -> float:
    return float(np.std(v, ddof=1)) if len(v) >= 2 else math.nan


def _mean(v) -> float:
    return float(np.mean(v)) if len(v) else math.nan


def table(rows: list[dict]) -> list[Stat]:
    """One :class:`Stat` per (scenario, configuration), in first-seen order."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["config_key"]), []).append(r)
    out = []
    for (scenario, _), rs in groups.items():
        # by run index, not by the order runs finished in: a float mean must not depend on
        # which worker was first (two pools give the same table to the last bit)
        rs = sorted(rs, key=lambda r: r["run"])
        ok = [r for r in rs if r["status"] == "exact"]
        steps = [r["steps"] for r in ok]
        cost = [r["cost"] for r in ok]
        secs = [r["seconds"] for r in rs]
        out.append(
            Stat(
                scenario,
                rs[0]["label"],
                rs[0]["algorithm"],
                json.loads(rs[0]["params"]),
                len(rs),
                len(ok),
                float(min(steps)) if steps else math.nan,
                _mean(steps),
                _sd(steps),
                float(min(cost)) if cost else math.nan,
                _mean(cost),
                _sd(cost),
                _mean(secs),
                _sd(secs),
            )
        )
    return out


def _pm(m: float, s: float, fmt: str) -> str:
    if math.isnan(m):
        return "-"
    return f"{m:{fmt}} ± {s:{fmt}}" if not math.isnan(s) else f"{m:{fmt}}"


def _num(v: float, fmt: str) -> str:
    return "-" if math.isnan(v) else f"{v:{fmt}}"


def markdown(stats: list[Stat]) -> str:
    parts = []
    for scenario in dict.fromkeys(s.scenario for s in stats):
        lines = [
            f"Scenario `{scenario}`",
            "",
            "| Algorithm | Best steps | Steps mean ± SD | Best cost | Cost mean ± SD "
            "| Time (s) mean ± SD | Feasible |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for s in (x for x in stats if x.scenario == scenario):
            steps = _pm(s.mean_steps, s.sd_steps, ".2f")
            cost = _pm(s.mean_cost, s.sd_cost, ".2f")
            secs = _pm(s.mean_seconds, s.sd_seconds, ".4f")
            lines.append(
                f"| {s.label} | {_num(s.best_steps, '.0f')} | {steps} | "
                f"{_num(s.best_cost, '.2f')} | {cost} | {secs} | {s.feasible}/{s.runs} |"
            )
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def csv_text(stats: list[Stat]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "scenario",
            "algorithm",
            "label",
            "params",
            "runs",
            "feasible",
            "best_steps",
            "mean_steps",
            "sd_steps",
            "best_cost",
            "mean_cost",
            "sd_cost",
            "mean_seconds",
            "sd_seconds",
        ]
    )
    for s in stats:
        w.writerow(
            [
                s.scenario,
                s.algorithm,
                s.label,
                json.dumps(s.params, sort_keys=True),
                s.runs,
                s.feasible,
            ]
            + [
                f"{v:.10g}"
                for v in (
                    s.best_steps,
                    s.mean_steps,
                    s.sd_steps,
                    s.best_cost,
                    s.mean_cost,
                    s.sd_cost,
                    s.mean_seconds,
                    s.sd_seconds,
                )
            ]
        )
    return buf.getvalue()


#: Seconds ``report`` waits for an experiment that holds the database locked.
LOCK_TIMEOUT = 10.0


def write_report(store: Store, out_dir, spec_hash: str | None = None) -> list[Path]:
    """Write table3.md, table3.csv, fig7.png and fig8.png (per scenario when several), and
    their manifest :data:`REPORT_MANIFEST`, into ``out_dir`` as one set.

    Everything is read and checked before the first file is written: an unknown spec or a
    bad row raises :class:`~uavpath.errors.UavpathError` and leaves ``out_dir`` as it was.
    The files go in as ``plan``'s do (:class:`uavpath.io.OutputSet`, ``owns=None``): all
    together, replacing an older report's files as its manifest lists them and removing
    those this one does not write; a file of one of these names that no report wrote (or
    one changed since) is refused (``FileExistsError`` naming it); a report cut short by
    SIGKILL is put back by the next one.

    Returns
    -------
    list of Path
        The files written, the manifest last.
    """
    from .. import __version__
    from ..io import OutputSet

    spec_hash = spec_hash or store.latest_spec()
    store.meta(spec_hash)  # an unknown spec is an error, not an empty table
    where = f"{store.path}, spec {spec_hash}"
    rows = store.rows(spec_hash)
    check_rows(rows, where)
    stats = table(rows)
    texts = {"table3.md": markdown(stats), "table3.csv": csv_text(stats)}
    grid = store.grid(spec_hash) if rows else None
    info = {"uavpath": __version__, "spec_hash": spec_hash, "database": str(store.path)}
    with OutputSet(out_dir, manifest=REPORT_MANIFEST, info=info) as files:
        for name, text in texts.items():
            atomic_write_text(files.path(name), text)
        scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
        for sc in scenarios:
            _figures(
                grid,
                [r for r in rows if r["scenario"] == sc],
                [s for s in stats if s.scenario == sc],
                files.path(),
                _suffix(scenarios, sc),
            )
    return [Path(out_dir) / n for n in files.files]


def _real(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def check_rows(rows: list[dict], where: str) -> None:
    """Refuse rows the tables and figures cannot be made of (a damaged or foreign file).

    Raises
    ------
    UavpathError
        Naming ``where`` (the database and spec), the run and what is wrong with it.
    """
    from ..result import PlanStatus

    statuses = {s.value for s in PlanStatus}
    for r in rows:
        run = f"{where}: run {r.get('run')} of {r.get('label')} in scenario {r.get('scenario')}"
        for k in ("config_key", "label", "algorithm", "scenario", "status"):
            if not isinstance(r[k], str):
                raise UavpathError(f"{run}: {k} is {r[k]!r}, not text")
        if not isinstance(r["run"], int):
            raise UavpathError(f"{run}: run is {r['run']!r}, not an integer")
        if r["status"] not in statuses:
            raise UavpathError(f"{run}: status {r['status']!r} is not one of {sorted(statuses)}")
        try:
            params = json.loads(r["params"])
        except (TypeError, ValueError) as e:
            raise UavpathError(f"{run}: params is not valid JSON: {e}") from None
        if not isinstance(params, dict):
            raise UavpathError(f"{run}: params is {params!r}, not a JSON object")
        if not _real(r["seconds"]):
            raise UavpathError(f"{run}: seconds is {r['seconds']!r}, not a number")
        # what no run can have measured: a negative time, length, cost or count
        for k in ("seconds", "cost", "length_m", "steps", "evaluations", "generations"):
            v = r.get(k)
            if v is None:
                continue
            if not _real(v):
                raise UavpathError(f"{run}: {k} is {v!r}, not a number")
            if v < 0:
                raise UavpathError(f"{run}: {k} is {v!r}, below 0: no run measures that")
            if k in ("steps", "evaluations", "generations") and v != int(v):
                raise UavpathError(f"{run}: {k} is {v!r}, not a whole number")
        if r["status"] != "exact":
            continue
        for k in ("cost", "steps"):  # a feasible run has both
            if not _real(r[k]):
                what = "NULL" if r[k] is None else repr(r[k])
                raise UavpathError(f"{run}: {k} is {what} in a feasible run, not a number")
        try:
            path = json.loads(r["path"])
        except (TypeError, ValueError) as e:
            raise UavpathError(f"{run}: path is not valid JSON: {e}") from None
        ok = isinstance(path, list) and len(path) > 0
        ok = ok and all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(c, int) for c in p) for p in path
        )
        if not ok:
            raise UavpathError(f"{run}: path is not a non-empty list of [x, y] cells")


class _Best:
    """The fields viz.save_paths_png reads, for a stored run."""

    def __init__(self, r: dict, label: str):
        from ..result import PlanStatus

        self.path = np.asarray(json.loads(r["path"]), dtype=np.int64).reshape(-1, 2)
        self.algorithm, self.label = r["algorithm"], label
        self.cost, self.seconds = r["cost"], r["seconds"]
        self.status = PlanStatus(r["status"])


def _figures(grid, rows, stats, out: Path, suffix: str) -> list[Path]:
    from ..viz import legend, new_figure, save_figure, save_paths_png

    written = []
    ade = sorted(
        (s for s in stats if s.algorithm == "ade" and "regions" in s.params),
        key=lambda s: s.params["regions"],
    )
    fig, (a1, a2) = new_figure((10, 4), nrows=1, ncols=2)
    if ade:
        d = [s.params["regions"] for s in ade]
        a1.errorbar(
            d,
            [s.mean_cost for s in ade],
            yerr=[np.nan_to_num(s.sd_cost) for s in ade],
            fmt="o-",
            capsize=3,
            label="ADE",
        )
        a2.errorbar(
            d,
            [s.mean_seconds for s in ade],
            yerr=[np.nan_to_num(s.sd_seconds) for s in ade],
            fmt="o-",
            capsize=3,
            label="ADE",
        )
    for s in stats:
        if s.algorithm == "astar":
            a1.axhline(s.mean_cost, color="black", ls="--", lw=1, label="A* (optimum)")
            a2.axhline(s.mean_seconds, color="black", ls="--", lw=1, label="A*")
    a1.set_xlabel("number of regions D")
    a1.set_ylabel("path cost, cells (mean ± SD)")
    a2.set_xlabel("number of regions D")
    a2.set_ylabel("time, s (mean ± SD)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        legend(a, fontsize=8)
    fig.suptitle("Effect of the number of regions (cf. the paper's Fig. 7)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, out / f"fig7{suffix}.png")
    written.append(out / f"fig7{suffix}.png")
    best = {}
    for r in rows:
        if r["status"] != "exact":
            continue
        cur = best.get(r["algorithm"])
        if cur is None or r["cost"] < cur["cost"]:
            best[r["algorithm"]] = r
    shown = [_Best(r, f"{r['label']} best") for r in best.values()]
    first = next(iter(best.values()), None)
    start = goal = None
    if first is not None:
        path = json.loads(first["path"])
        start, goal = path[0], path[-1]
    save_paths_png(
        grid,
        shown,
        out / f"fig8{suffix}.png",
        start=start,
        goal=goal,
        title="Best path of each algorithm (cf. the paper's Fig. 8)",
    )
    written.append(out / f"fig8{suffix}.png")
    return written
