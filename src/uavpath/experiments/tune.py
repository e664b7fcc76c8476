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

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError, UavpathError
from ..options import MIN_POP, OPTIONS, STRATEGIES, ADEOptions, make_options, parameters
from .runner import resolve_scenarios
from .spec import Spec, run_seeds

__all__ = ["tune", "TuneReport", "INFEASIBLE_SCORE", "PAPER_CONFIG"]

INFEASIBLE_SCORE = 10.0
#: The paper's irace result, tried first unless other initial configurations are given.
PAPER_CONFIG = {"pop": 80, "F": 1.0, "CR": 0.2, "strategy": 1}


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

    def toml(self) -> str:
        """The best configuration as an ``[[algorithms]]`` table for ``plan`` and ``experiment``."""
        lines = [
            f"# best of {self.complete + self.pruned} trials ({self.pruned} pruned) in "
            f"study {self.study}: mean cost {self.best_value:.5f} x the A* optimum over "
            f"{self.instances} instances",
            "[[algorithms]]",
            f'name = "{self.algorithm}"',
        ]
        for k, v in self.best_params.items():
            lines.append(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v!r}")
        return "\n".join(lines) + "\n"

    def text(self) -> str:
        return (
            f"study {self.study} ({self.storage}): {self.trials} trials, {self.complete} "
            f"complete, {self.pruned} pruned\nbest: {json.dumps(self.best_params)} with mean "
            f"{self.best_value:.5f} x optimum over {self.instances} instances"
        )


def _base_config(spec: Spec):
    for algo in ("ade", "de"):
        cs = [c for c in spec.configs if c.algorithm == algo]
        if cs:
            regions = sorted({c.params.get("regions", 4) for c in cs}) if algo == "ade" else []
            return algo, dict(cs[0].params), regions
    raise UavpathError("tune needs a spec with a de or ade algorithm entry")


def tune(
    spec: Spec,
    budget: int,
    *,
    storage: str | None = None,
    out_dir=".",
    initial: list[dict] | None = None,
    progress=None,
) -> TuneReport:
    """Run trials until the study holds ``budget`` finished (complete or pruned) trials."""
    import optuna

    from ..planners import Problem, plan, warmup
    from ..world.load import load_map

    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ParameterError(f"budget must be an integer >= 1, got {budget!r}")
    algo, base, regions = _base_config(spec)
    tune_regions = algo == "ade" and len(regions) > 1
    grid = load_map(**spec.map_options())
    ends = resolve_scenarios(spec, grid)
    problems = {name: Problem(grid, s, g) for name, (s, g) in ends.items()}
    warmup()
    optimum = {name: plan(p, "astar").cost for name, p in problems.items()}
    seeds = run_seeds(spec.seed, spec.runs)
    instances = [(name, seed) for name in ends for seed in seeds]
    order = np.random.default_rng(spec.seed).permutation(len(instances))
    if storage is None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        storage = f"sqlite:///{Path(out_dir).resolve() / 'tune.sqlite'}"
    name = f"{spec.name}-{spec.hash}-{algo}"
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():  # "WilcoxonPruner is experimental": known, and pinned
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        pruner = optuna.pruners.WilcoxonPruner(p_threshold=0.1)
    try:
        study = optuna.create_study(
            study_name=name,
            storage=storage,
            direction="minimize",
            load_if_exists=True,
            sampler=optuna.samplers.TPESampler(seed=spec.seed),
            pruner=pruner,
        )
    except Exception as e:  # a bad URL or an unreachable database server
        raise UavpathError(f"cannot open optuna storage {storage}: {e}") from None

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

    def configuration(values: dict) -> dict:
        """Trial values -> planner parameters (strategy numbers to names, pop raised to the
        strategy's minimum, the spec's other parameters kept)."""
        params = dict(base)
        params.update(values)
        if "strategy" in values:
            params["strategy"] = STRATEGIES[values["strategy"]][1]
            params["pop"] = max(params.get("pop", 80), MIN_POP[params["strategy"]])
        return params

    def objective(trial):
        params = configuration({f.name: suggest(trial, f) for f in space})
        if algo == "ade":
            params["workers"] = 1
        scores = []
        for k in order:
            scen, seed = instances[k]
            r = plan(problems[scen], algo, rng=seed, **params)
            score = r.cost / optimum[scen] if r.status.value == "exact" else INFEASIBLE_SCORE
            scores.append(score)
            trial.report(score, int(k))
            if trial.should_prune():
                raise optuna.TrialPruned()
        return float(np.mean(scores))

    todo = max(0, budget - len(finished()))
    for _ in range(todo):
        study.optimize(objective, n_trials=1, catch=())
        if progress is not None:
            progress(len(finished()), budget)
    done = finished()
    complete = [t for t in done if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise UavpathError("no trial completed: raise the budget")
    best = min(complete, key=lambda t: t.value)
    chosen = configuration(dict(best.params))
    # Only the keys that `plan --params` and a spec accept, with the strategy by its paper
    # name and floats to 6 decimals (what a person would copy).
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
        float(best.value),
        out,
        len(instances),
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
