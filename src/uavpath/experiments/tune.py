"""irace-style automatic configuration of DE or ADE with optuna.

The paper tuned NP, F, CR and the strategy with irace (a budget of 200 experiments). uavpath
does the same kind of racing with optuna: a TPE sampler proposes a configuration, which is
evaluated on the spec's instances (scenario x run seed) one at a time, in one fixed shuffled
order; after each instance it reports a step to ``optuna.pruners.WilcoxonPruner``, which stops
the configuration as soon as a Wilcoxon signed-rank test over the instances seen so far says
it is worse than the best configuration (irace's race, with the best as the incumbent).

The value of an instance is the path cost relative to A*'s optimum on that scenario (1.0 is
optimal); a run without a collision-free path scores ``INFEASIBLE_SCORE``. A configuration's
value is the mean over all instances. Studies live in optuna storage (a SQLite file by
default), so a tuning run resumes where it stopped and several machines can share one study
through a database URL.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError, ResourceError, UavpathError
from ..options import MIN_POP, OPTIONS, STRATEGIES, ADEOptions, make_options, parameters
from ..pareto import knee
from .runner import resolve_scenarios
from .spec import Spec, run_seeds

try:  # a lock against two runs creating one study's tables at once
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "tune",
    "TuneReport",
    "write_tune",
    "read_params",
    "INFEASIBLE_SCORE",
    "PAPER_CONFIG",
    "TUNE_FILES",
    "TUNE_MANIFEST",
]

INFEASIBLE_SCORE = 10.0
#: Seconds added to a run without a collision-free path under the ``time`` objectives, so
#: that failing fast is never the fastest configuration.
INFEASIBLE_SECONDS = 10.0
#: Largest ``budget`` (trials) accepted: irace's paper budget was 200.
MAX_BUDGET = 100_000
#: What ``tune`` minimises (see :func:`tune`).
OBJECTIVES = ("cost", "time", "both")
#: The paper's irace result, tried first unless other initial configurations are given.
PAPER_CONFIG = {"pop": 80, "F": 1.0, "CR": 0.2, "strategy": 1}
#: The files :func:`write_tune` writes into its folder (one set, with :data:`TUNE_MANIFEST`);
#: none has a name of plan's files (``plan`` writes a pareto.png of its own), so that the two
#: can share a folder without either set removing the other's files.
TUNE_FRONT = "tune-pareto.png"
TUNE_FILES = frozenset({"best.toml", "tune-report.txt", TUNE_FRONT})
TUNE_MANIFEST = "tune.json"


@dataclass(frozen=True)
class TuneReport:
    study: str
    storage: str
    algorithm: str
    trials: int
    complete: int
    pruned: int
    best_value: float
    best_params: dict
    instances: int
    objective: str = "cost"
    best_seconds: float | None = None
    #: ``objective="both"``: the Pareto front, ``{"params", "cost", "seconds"}`` by cost.
    front: tuple = ()
    #: Trials failed (a killed run's, once stale) or running (in another run on the storage).
    failed: int = 0

    def _what(self) -> str:
        if self.objective == "time":
            return f"mean time {self.best_value:.4f} s"
        if self.objective == "both":
            return (
                f"the knee of the Pareto front: mean cost {self.best_value:.5f} x the A* "
                f"optimum, mean time {self.best_seconds:.4f} s"
            )
        return f"mean cost {self.best_value:.5f} x the A* optimum"

    def toml(self) -> str:
        """The best configuration as an ``[[algorithms]]`` table for ``plan`` and ``experiment``."""
        lines = [
            f"# best of {self.complete + self.pruned} trials ({self.pruned} pruned) in "
            f"study {self.study}: {self._what()} over {self.instances} instances",
            "[[algorithms]]",
            f'name = "{self.algorithm}"',
        ]
        for k, v in self.best_params.items():
            lines.append(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v!r}")
        return "\n".join(lines) + "\n"

    def text(self) -> str:
        lines = [
            f"study {self.study} ({self.storage}): {self.trials} trials, {self.complete} "
            f"complete, {self.pruned} pruned"
            + (f", {self.failed} failed, interrupted or running elsewhere" if self.failed else ""),
            f"best: {json.dumps(self.best_params)} with {self._what()} over "
            f"{self.instances} instances",
        ]
        if self.front:
            lines.append(f"Pareto front (mean cost x optimum, mean seconds), {len(self.front)}:")
            lines += [
                f"  {p['cost']:.5f}  {p['seconds']:.4f} s  {json.dumps(p['params'])}"
                for p in self.front
            ]
        return "\n".join(lines)


@contextlib.contextmanager
def _optuna_verbosity(level: int) -> Iterator[None]:
    """optuna's log level set to ``level`` for the block, and set back after it: the caller's
    logging is the caller's."""
    import optuna

    before = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(level)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(before)


def _base_config(spec: Spec, algorithm: str | None = None):
    listed = sorted({c.algorithm for c in spec.configs} & {"ade", "de"})
    if algorithm is not None:
        if algorithm not in ("ade", "de"):
            raise ParameterError(
                f"algorithm {algorithm!r}: tune tunes de or ade", param="algorithm"
            )
        if algorithm not in listed:
            raise UavpathError(f"tune --algorithm {algorithm}: the spec has no {algorithm} entry")
        listed = [algorithm]
    if len(listed) > 1:  # one study tunes one algorithm: the other entry would be dropped
        raise UavpathError(
            "the spec lists both de and ade, and a study tunes one: give --algorithm de or "
            "--algorithm ade"
        )
    for algo in listed[::-1]:
        cs = [c for c in spec.configs if c.algorithm == algo]
        if cs:
            regions = sorted({c.params.get("regions", 4) for c in cs}) if algo == "ade" else []
            return algo, dict(cs[0].params), regions
    raise UavpathError("tune needs a spec with a de or ade algorithm entry")


def _sqlite_file(storage: str) -> Path | None:
    """The file of a ``sqlite:///PATH`` storage URL; None for another storage (a database
    server) or an in-memory SQLite one."""
    prefix = "sqlite:///"
    if not storage.startswith(prefix):
        return None
    path = storage[len(prefix) :].split("?", 1)[0]
    return None if path in ("", ":memory:") else Path(path)


@contextlib.contextmanager
def _creating(db: Path | None) -> Iterator[None]:
    """An exclusive lock on the study's SQLite file ``db`` (made when missing) while optuna
    opens the study.

    optuna creates its tables (and their ``alembic_version`` row) in a fresh storage
    without guarding against a second process doing the same: two ``tune`` runs started
    together into a fresh ``--out`` both inserted that row, and the second died on its
    unique key. ``flock`` on the file is a lock of its own, apart from the POSIX locks
    SQLite takes on it; making the file first also turns a folder that takes no file
    (read-only, no permission) into an ``OSError`` naming it.

    Raises
    ------
    OSError
        When the file cannot be made or opened; it names ``db``.
    """
    if db is None or fcntl is None:
        yield
        return
    fd = os.open(db, os.O_RDWR | os.O_CREAT, 0o666)  # the mode SQLite gives a new file
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _writable(storage: str, *, makes_folder: bool) -> None:
    """Refuse a SQLite study file that cannot be written, or made, where it is.

    A read-only file system, a folder without write permission or one that does not exist
    would otherwise be found only when the study is opened, after the map is loaded.
    ``makes_folder``: the study's folder is made when missing (``tune``'s own ``--out``),
    so the nearest existing folder above it must take it; a storage the user names must
    be in a folder that exists.

    Raises
    ------
    ResourceError
        The file or its folder cannot be written: naming the storage and why, exit 3, as
        when opening the study fails.
    FileNotFoundError
        The folder of a storage the user names does not exist (as opening it would say).
    """
    db = _sqlite_file(storage)
    if db is None:
        return
    db = db.absolute()
    if not makes_folder and not db.parent.is_dir():
        raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), str(db))
    # The folder the file is (or will be) in, or the nearest existing one it will be made
    # in; and the file itself when it exists. SQLite makes its journal beside the file, so
    # a writable file in a folder that is not writable fails too.
    folder = next((p for p in db.parents if os.path.exists(p)), None)
    for where in (folder, db if os.path.exists(db) else None):
        if where is None or os.access(where, os.W_OK):
            continue
        try:
            read_only = bool(os.statvfs(where).f_flag & os.ST_RDONLY)
        except OSError:
            read_only = False
        why = "read-only file system" if read_only else "permission denied"
        raise ResourceError(f"cannot open optuna storage {storage}: {where}: {why}")


def _storage_error(storage: str, e: Exception) -> UavpathError:
    """optuna's failure to open ``storage`` as one line: exit 3 (:class:`ResourceError`)
    when the database failed (SQLAlchemy's ``OperationalError``: a file that cannot be
    written, a full disk, a server that does not answer), exit 2 for a bad URL."""
    from sqlalchemy.exc import OperationalError

    why = str(getattr(e, "orig", None) or e).strip().splitlines()
    line = f"cannot open optuna storage {storage}: {why[0] if why else type(e).__name__}"
    return ResourceError(line) if isinstance(e, OperationalError) else UavpathError(line)


#: Seconds between the heartbeats a running trial writes to the storage, and how long after
#: its last one a trial still marked running is taken as dead (its process killed) and
#: marked failed, so that it neither stays "running" in the study nor counts as finished.
#: A live trial of another run on the same storage keeps beating, so it is not failed
#: unless that run is suspended longer; it then finds its trial failed and goes on.
HEARTBEAT_S = 10
GRACE_S = 60


def _open_study(storage: str, name: str, **kw: Any) -> Any:
    """``optuna.create_study(study_name=name, storage=storage, load_if_exists=True, **kw)``
    with trial heartbeats (:data:`HEARTBEAT_S`), safe against another process creating the
    same storage at the same moment (see :func:`_creating`); its failure is one line
    (:func:`_storage_error`). The trials of a killed run are marked failed here, once they
    are :data:`GRACE_S` old, and by optuna before each new trial."""
    import optuna

    with _creating(_sqlite_file(storage)):
        try:
            with warnings.catch_warnings():  # "heartbeat ... is experimental": pinned
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                rdb = optuna.storages.RDBStorage(
                    storage, heartbeat_interval=HEARTBEAT_S, grace_period=GRACE_S
                )
                study = optuna.create_study(study_name=name, storage=rdb, load_if_exists=True, **kw)
                optuna.storages.fail_stale_trials(study)
            return study
        except Exception as e:
            raise _storage_error(storage, e) from None


def tune(
    spec: Spec,
    budget: int,
    *,
    storage: str | None = None,
    out_dir=".",
    initial: list[dict] | None = None,
    progress=None,
    objective: str = "cost",
    algorithm: str | None = None,
) -> TuneReport:
    """Run trials until the study holds ``budget`` finished (complete or pruned) trials.

    ``objective``: ``cost`` (the paper's irace target: mean cost / A*'s optimum, raced with
    the Wilcoxon pruner), ``time`` (mean seconds per run; a run without a collision-free
    path counts its time plus :data:`INFEASIBLE_SECONDS`; raced too) or ``both`` (the two
    at once with optuna's multi-objective TPE, no racing: the report holds the Pareto front
    and ``best_params`` is its knee, the member nearest the ideal point once each objective
    is scaled to the front's range). Each objective has its own study in the storage.
    ``algorithm``: ``de`` or ``ade``, the spec's entry to tune; needed when it lists both
    (one is never dropped unsaid).
    """
    import optuna

    from ..planners import Problem, plan, warmup
    from ..world.load import load_map

    if isinstance(budget, bool) or not isinstance(budget, int) or not 1 <= budget <= MAX_BUDGET:
        raise ParameterError(f"budget must be an integer in [1, {MAX_BUDGET}], got {budget!r}")
    algo, base, regions = _base_config(spec, algorithm)
    tune_regions = algo == "ade" and len(regions) > 1
    if objective not in OBJECTIVES:
        raise ParameterError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if storage is None:
        storage = f"sqlite:///{Path(out_dir).resolve() / 'tune.sqlite'}"
        made = Path(out_dir)
    else:
        made = None
    _writable(storage, makes_folder=made is not None)  # before the map: seconds on a large one
    grid = load_map(**spec.map_options())
    ends = resolve_scenarios(spec, grid)
    problems = {name: Problem(grid, s, g) for name, (s, g) in ends.items()}
    warmup()
    optimum = {name: plan(p, "astar").cost for name, p in problems.items()}
    seeds = run_seeds(spec.seed, spec.runs)
    instances = [(name, seed) for name in ends for seed in seeds]
    order = np.random.default_rng(spec.seed).permutation(len(instances))
    if made is not None:
        made.mkdir(parents=True, exist_ok=True)
    name = f"{spec.name}-{spec.hash}-{algo}" + ("" if objective == "cost" else f"-{objective}")
    both = objective == "both"
    # ERROR, not WARNING: optuna logs an interrupted trial as a warning with its traceback,
    # and a Ctrl-C must end in one line ("interrupted"), as everywhere else.
    with _optuna_verbosity(optuna.logging.ERROR):
        with warnings.catch_warnings():  # "WilcoxonPruner is experimental": known, and pinned
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            pruner = optuna.pruners.WilcoxonPruner(p_threshold=0.1)
        study = _open_study(
            storage,
            name,
            directions=["minimize", "minimize"] if both else ["minimize"],
            sampler=optuna.samplers.TPESampler(seed=spec.seed),
            pruner=None if both else pruner,
        )

        def finished():
            states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
            return [t for t in study.get_trials(deepcopy=False) if t.state in states]

        if not study.trials:
            for cfg in initial if initial is not None else [dict(PAPER_CONFIG)]:
                study.enqueue_trial(cfg)

        # The search space: the options fields that carry a ``tune`` range (pop, F, CR,
        # strategy), plus ADE's regions over the span the spec lists (when it lists several).
        space = [f for f in parameters(algo) if "tune" in f.metadata]
        if tune_regions:
            space.append(next(f for f in parameters(algo) if f.name == "regions"))

        def suggest(trial, f):
            if f.name == "regions":
                return trial.suggest_int("regions", regions[0], regions[-1])
            spec_range = f.metadata["tune"]
            if f.metadata["kind"] is int:
                return trial.suggest_int(f.name, *spec_range)
            if f.metadata["kind"] is float:
                return trial.suggest_float(f.name, *spec_range)
            return trial.suggest_categorical(f.name, list(spec_range))

        def _public(chosen: dict) -> dict:
            """Only the keys that `plan --params` and a spec accept, the strategy by its paper
            name and floats to 6 decimals (what a person would copy)."""
            out = {}
            for f in parameters(algo):
                if f.name not in chosen:
                    continue
                v = chosen[f.name]
                if f.name == "strategy":
                    v = next(paper for paper, sp in STRATEGIES.values() if sp == v)
                elif isinstance(v, float):
                    v = round(v, 6)
                out[f.name] = v
            return out

        def configuration(values: dict) -> dict:
            """Trial values -> planner parameters (strategy numbers to names, pop raised to the
            strategy's minimum, the spec's other parameters kept)."""
            params = dict(base)
            params.update(values)
            if "strategy" in values:
                params["strategy"] = STRATEGIES[values["strategy"]][1]
                params["pop"] = max(params.get("pop", 80), MIN_POP[params["strategy"]])
            return params

        current: dict[str, int] = {}

        def evaluate(trial):
            current["number"] = trial.number
            params = configuration({f.name: suggest(trial, f) for f in space})
            if algo == "ade":
                params["workers"] = 1
            costs, times = [], []
            for k in order:
                scen, seed = instances[k]
                r = plan(problems[scen], algo, rng=seed, **params)
                ok = r.status.value == "exact"
                costs.append(r.cost / optimum[scen] if ok else INFEASIBLE_SCORE)
                times.append(r.seconds + (0.0 if ok else INFEASIBLE_SECONDS))
                if both:
                    continue  # optuna races single objectives only
                trial.report(costs[-1] if objective == "cost" else times[-1], int(k))
                if trial.should_prune():
                    raise optuna.TrialPruned()
            if both:
                return float(np.mean(costs)), float(np.mean(times))
            trial.set_user_attr("seconds", float(np.mean(times)))
            return float(np.mean(costs if objective == "cost" else times))

        todo = max(0, budget - len(finished()))
        for _ in range(todo):
            try:
                study.optimize(evaluate, n_trials=1, catch=())
            except (ValueError, optuna.exceptions.UpdateFinishedTrialError):
                # Another run on this storage marked this trial failed (its heartbeat was
                # late: this process was suspended), and optuna refuses its report or
                # result. It stays failed, as that run decided; the search goes on.
                mine = [t for t in study.get_trials(deepcopy=False)
                        if t.number == current.get("number")]  # fmt: skip
                if not mine or mine[0].state != optuna.trial.TrialState.FAIL:
                    raise
            if progress is not None:
                progress(len(finished()), budget)
        done = finished()
        complete = [t for t in done if t.state == optuna.trial.TrialState.COMPLETE]
        states = (optuna.trial.TrialState.FAIL, optuna.trial.TrialState.RUNNING)
        failed = sum(t.state in states for t in study.get_trials(deepcopy=False))
        if not complete:
            raise UavpathError("no trial completed: raise the budget")
        front: list = []
        if both:
            pareto = sorted(study.best_trials, key=lambda t: (t.values[0], t.values[1]))
            best = pareto[knee([t.values for t in pareto])]
            front = [
                {"params": _public(configuration(dict(t.params))), "cost": t.values[0],
                 "seconds": t.values[1]}
                for t in pareto
            ]  # fmt: skip
        else:
            best = min(complete, key=lambda t: t.value)
        chosen = configuration(dict(best.params))
        out = _public(chosen)
        if algo == "ade" and "regions" not in out:
            out["regions"] = ADEOptions().regions
        make_options(algo, out)  # what plan --params will be given: it must accept it
        return TuneReport(
            name,
            storage,
            algo,
            len(study.trials),
            len(complete),
            len(done) - len(complete),
            float(best.values[0] if both else best.value),
            out,
            len(instances),
            objective,
            float(best.values[1]) if both else best.user_attrs.get("seconds"),
            tuple(front),
            failed,
        )


def read_params(path) -> tuple[str, dict]:
    """An ``[[algorithms]]`` fragment (as ``tune`` writes) -> (algorithm, parameters).

    The keys are those of the algorithm's options (:func:`uavpath.options.parameters`),
    validated with them: an unknown key or a bad value is refused with the file's name.
    """
    import tomllib

    p = Path(path)
    if not p.is_file():
        raise UavpathError(f"parameter file not found: {p}")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UavpathError(f"{p}: not valid TOML: {e}") from None
    tables = doc.get("algorithms", [doc])
    if not isinstance(tables, list) or not tables or not isinstance(tables[0], dict):
        raise UavpathError(f"{p}: expected an [[algorithms]] table")
    if len(tables) > 1:  # one planner's parameters: a second entry would be ignored
        raise UavpathError(
            f"{p}: {len(tables)} [[algorithms]] entries; --params takes one (as tune's "
            "best.toml holds): keep the one to plan with"
        )
    t = dict(tables[0])
    name = t.pop("name", None)
    if name not in OPTIONS:
        raise UavpathError(f"{p}: name must be one of {', '.join(OPTIONS)}, got {name!r}")
    allowed = [f.name for f in parameters(name)]
    unknown = sorted(set(t) - set(allowed))
    if unknown:
        raise UavpathError(
            f"{p}: {name} takes no parameter {unknown[0]!r}; its parameters are "
            f"{', '.join(allowed)}"
        )
    try:
        make_options(name, t)
    except ParameterError as e:
        raise UavpathError(f"{p}: {e}") from None
    return name, t


def write_tune(rep: TuneReport, out: str | Path) -> list[Path]:
    """Write a tuning's files into the folder ``out`` as one set: ``best.toml`` (the best
    configuration, for ``plan --params`` and specs), ``tune-report.txt`` (:meth:`TuneReport.text`),
    with a Pareto front ``tune-pareto.png``, and the manifest ``tune.json``.

    As ``plan``'s files (:class:`uavpath.io.OutputSet`): an interrupt leaves the older set
    whole, and a run without a front removes an older run's front. The study's storage is not
    in the set: it outlives runs, so that the next one resumes it. Returns the files written,
    in ``out``, the manifest last.
    """
    from .. import __version__
    from ..io import OutputSet, atomic_write_text

    info = {
        "uavpath": __version__, "study": rep.study, "objective": rep.objective,
        "trials": rep.trials, "complete": rep.complete, "pruned": rep.pruned,
    }  # fmt: skip
    with OutputSet(out, owns=TUNE_FILES.__contains__, manifest=TUNE_MANIFEST, info=info) as f:
        atomic_write_text(f.path("best.toml"), rep.toml())
        atomic_write_text(f.path("tune-report.txt"), rep.text() + "\n")
        if rep.front:
            from ..viz import save_pareto_png

            save_pareto_png(rep.front, rep.best_params, f.path(TUNE_FRONT), title=rep.study)
    return [Path(out) / n for n in f.files]
