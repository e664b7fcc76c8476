import numpy as np
import pytest

from uavpath.errors import ParameterError
from uavpath.options import EvolutionOptions
from uavpath.planners.evolution import STRATEGIES, resolve_strategy, run_de


@pytest.mark.parametrize(
    "name, scipy_name",
    [
        ("DE/rand/1", "rand1bin"),
        ("DE/best/1", "best1bin"),
        ("DE/rand-to-best/1", "currenttobest1bin"),
        ("DE/best/2", "best2bin"),
        ("DE/rand/2", "rand2bin"),
        ("1", "rand1bin"),
        (3, "currenttobest1bin"),
        (5, "rand2bin"),
        ("rand1bin", "rand1bin"),
        ("de/BEST/2", "best2bin"),
    ],
)
def test_strategy_names_map_to_scipy(name, scipy_name):
    assert resolve_strategy(name) == scipy_name


def test_strategy_table_is_the_papers_order():
    assert [STRATEGIES[i][0] for i in range(1, 6)] == [
        "DE/rand/1",
        "DE/best/1",
        "DE/rand-to-best/1",
        "DE/best/2",
        "DE/rand/2",
    ]


def test_unknown_strategy_lists_the_good_ones():
    with pytest.raises(ParameterError, match="DE/rand/1"):
        resolve_strategy("DE/fancy/3")


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"pop": 4}, "NP"),
        ({"pop": 5, "strategy": "DE/rand/2"}, ">= 6"),
        ({"pop": 2.5}, "NP"),
        ({"F": 0}, "F must"),
        ({"F": 2.01}, "F must"),
        ({"F": float("nan")}, "F must"),
        ({"CR": -0.1}, "CR"),
        ({"CR": 1.5}, "CR"),
        ({"iterations": -1}, "iterations"),
    ],
)
def test_parameter_ranges(kw, match):
    with pytest.raises(ParameterError, match=match):
        EvolutionOptions(**kw)


def test_defaults_are_the_papers():
    p = EvolutionOptions()
    assert (p.pop, p.F, p.CR, p.strategy, p.iterations) == (80, 1.0, 0.2, "rand1bin", 100)
    assert EvolutionOptions(F=2.0).F == 2.0  # accepted; run as the largest double below 2


def test_exact_population_and_generations_no_early_stop():
    sizes = []

    def f(X):
        sizes.append(len(X))
        return np.ones(len(X))  # flat: scipy would call this converged at once

    p = EvolutionOptions(pop=7, iterations=13)
    r = run_de(f, 3, 0.0, 1.0, p, np.random.default_rng(0))
    assert r.nit == 13 and len(r.history) == 14
    assert sizes == [7] * 14 and r.nfev == 7 * 14


def test_same_seed_same_run_and_deferred_updating():
    def sphere(X):
        return ((X - 0.3) ** 2).sum(axis=1)

    p = EvolutionOptions(pop=10, iterations=30, F=2.0, CR=0.9, strategy="DE/best/2")
    a = run_de(sphere, 4, -1.0, 1.0, p, np.random.default_rng(42))
    b = run_de(sphere, 4, -1.0, 1.0, p, np.random.default_rng(42))
    assert np.array_equal(a.x, b.x) and a.history == b.history
    assert all(h1 >= h2 for h1, h2 in zip(a.history, a.history[1:], strict=False))  # elitist
    assert a.fun < a.history[0]
    good = EvolutionOptions(pop=20, iterations=80, F=0.6, CR=0.9, strategy="DE/rand-to-best/1")
    r = run_de(sphere, 4, -1.0, 1.0, good, np.random.default_rng(1))
    assert r.fun < 1e-4 and np.allclose(r.x, 0.3, atol=0.02)


def test_progress_reports_each_generation_once_in_order():
    calls = []
    p = EvolutionOptions(pop=6, iterations=9)
    r = run_de(
        lambda X: (X**2).sum(axis=1),
        2,
        -1.0,
        1.0,
        p,
        np.random.default_rng(0),
        lambda gen, total: calls.append((gen, total)),
    )
    assert calls == [(k, 9) for k in range(1, 10)]  # after each generation, ending at total
    assert r.nit == 9


def test_patience_stops_after_generations_without_a_better_best():
    calls = []

    def flat(X):
        return np.ones(len(X))  # nothing ever improves

    p = EvolutionOptions(pop=6, iterations=50, patience=3)
    r = run_de(flat, 2, 0.0, 1.0, p, np.random.default_rng(0), lambda g, n: calls.append((g, n)))
    assert r.nit == 3 and len(r.history) == 4 and r.nfev == 6 * 4
    assert calls[-1] == (50, 50)  # a progress bar is told the run is complete

    def sphere(X):
        return ((X - 0.3) ** 2).sum(axis=1)

    full = run_de(
        sphere, 3, -1.0, 1.0, EvolutionOptions(pop=10, iterations=40), np.random.default_rng(2)
    )
    early = run_de(
        sphere, 3, -1.0, 1.0, EvolutionOptions(pop=10, iterations=40, patience=4),
        np.random.default_rng(2),
    )  # fmt: skip
    # the same run up to the stop: patience changes when it ends, nothing before
    assert early.history == full.history[: len(early.history)]
    stalls = [a <= b for a, b in zip(early.history[-5:-1], early.history[-4:], strict=True)]
    assert early.nit == 40 or all(stalls)  # it stopped on exactly 4 generations without a gain


def test_patience_is_a_spec_key_and_a_flag_and_the_paper_spec_leaves_it_out():
    from pathlib import Path

    from uavpath.experiments.spec import ALGO_PARAMS, load_spec

    assert "patience" in ALGO_PARAMS["ade"] and "patience" in ALGO_PARAMS["de"]
    paper = load_spec(Path(__file__).parents[2] / "experiments" / "paper.toml")
    assert all("patience" not in c.params for c in paper.configs)
    with pytest.raises(ParameterError, match="patience"):
        EvolutionOptions(patience=0)


def _scipy_run(f, n_vars, lower, upper, p, rng, patience=None):
    """The same run by scipy's own solver (the reference the engine must equal)."""
    # No skip: pyproject pins scipy >= 1.17, the first release whose deferred loop draws
    # in the order the engine follows, so this comparison runs on every scipy allowed.
    from scipy.optimize import differential_evolution

    lo = np.broadcast_to(np.asarray(lower, float), (n_vars,))
    hi = np.broadcast_to(np.asarray(upper, float), (n_vars,))
    init = lo + rng.random((p.pop, n_vars)) * (hi - lo)
    history, stale = [], [0]

    def fn(xt):
        v = f(np.ascontiguousarray(np.atleast_2d(xt).T))
        if not history:
            history.append(float(np.min(v)))
        return v

    def callback(intermediate_result):
        fun = float(intermediate_result.fun)
        stale[0] = stale[0] + 1 if fun >= history[-1] else 0
        history.append(fun)
        return patience is not None and stale[0] >= patience

    res = differential_evolution(
        fn, list(zip(lo, hi, strict=True)), strategy=p.strategy, maxiter=p.iterations,
        init=init, mutation=p.F if p.F < 2 else np.nextafter(2.0, 0.0), recombination=p.CR,
        rng=rng, polish=False, tol=-1.0, atol=0.0, updating="deferred", vectorized=True,
        callback=callback,
    )  # fmt: skip
    return res.x, float(res.fun), tuple(history), int(res.nit)


@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "numpy"])
@pytest.mark.parametrize("strategy", [s for _, s in STRATEGIES.values()])
@pytest.mark.parametrize("case", range(6))
def test_the_engine_makes_scipys_run_bit_for_bit(strategy, case, kernel, monkeypatch):
    # The engine replaces scipy's loop for speed; it must make the very run scipy makes: the
    # same draws from the generator, the same roundings, the same ties (<=) and swaps. Both
    # ways of making the trials: the numba kernel, and numpy's shuffle where numba's draw
    # function cannot be imported.
    import uavpath.planners.evolution as evolution

    if not kernel:
        monkeypatch.setattr(evolution, "_interval", None)
    r = np.random.default_rng(100 + case)
    n_vars = int(r.choice([1, 2, 4, 9]))
    pop = max(int(r.choice([5, 6, 7, 12, 80])), 6 if strategy == "rand2bin" else 5)
    F = float(r.choice([0.3, 1.0, 2.0, r.uniform(0, 2)]))
    CR = float(r.choice([0.0, 0.2, 1.0, r.uniform()]))
    lower = r.uniform(-5, 0, n_vars)
    upper = lower + r.uniform(0.5, 10, n_vars)
    c = r.uniform(lower, upper)
    patience = [None, 4][case % 2]
    p = EvolutionOptions(
        pop=pop, F=F, CR=CR, strategy=strategy, iterations=int(r.integers(1, 40)),
        patience=patience,
    )  # fmt: skip

    def f(X):  # rounded, so that ties (accepted with <=) happen
        return np.round(((X - c) ** 2).sum(axis=1) + np.sin(7 * X).sum(axis=1), 1)

    ours = run_de(f, n_vars, lower, upper, p, np.random.default_rng(case))
    x, fun, history, nit = _scipy_run(
        f, n_vars, lower, upper, p, np.random.default_rng(case), patience
    )
    assert np.array_equal(ours.x, x) and ours.fun == fun
    assert ours.history == history and ours.nit == nit
    assert ours.nfev == pop * (nit + 1)


def test_a_population_of_zeros_stops_as_scipy_stops():
    # scipy's convergence test with tol = -1 passes only for energies all exactly 0
    p = EvolutionOptions(pop=6, iterations=20)
    zero = lambda X: np.zeros(len(X))  # noqa: E731
    ours = run_de(zero, 2, 0.0, 1.0, p, np.random.default_rng(0))
    ref = _scipy_run(zero, 2, 0.0, 1.0, p, np.random.default_rng(0))
    assert ours.nit == ref[3] == 1 and np.array_equal(ours.x, ref[0])


def test_the_convergence_shortcut_is_scipys_test():
    from uavpath.planners.evolution import _converged

    rng = np.random.default_rng(0)
    cases = [np.zeros(6), -np.zeros(6), np.full(6, 0.1), np.full(6, -3.0)]
    cases += [np.r_[0.0, 1e-300], np.r_[0.0, np.inf], np.r_[0.0, np.nan], np.r_[1.0, -1.0]]
    # a mean that rounds to 0 and squared deviations that underflow: scipy calls it converged
    cases += [np.r_[5e-324, 0.0, 0.0], np.r_[1e-170, -1e-170], np.r_[1e-150, -1e-150]]
    cases.append(rng.normal(size=7))
    for e in cases:
        with np.errstate(invalid="ignore"):
            ref = not np.any(np.isinf(e)) and bool(np.std(e) <= -1.0 * np.abs(np.mean(e)))
        assert _converged(e) == ref, e
    assert _converged(np.r_[1e-170, -1e-170]) and not _converged(np.r_[1.0, -1.0])


def test_no_generations_gives_scipys_initial_best():
    # iterations = 0: the initial population's best, as scipy keeps it (mapped into the unit
    # box and back, which may round differently from the drawn vector)
    p = EvolutionOptions(pop=5, iterations=0)
    f = lambda X: (X**2).sum(axis=1)  # noqa: E731
    for seed in range(20):
        ours = run_de(f, 3, -10.0, 7.3, p, np.random.default_rng(seed))
        x, fun, history, nit = _scipy_run(f, 3, -10.0, 7.3, p, np.random.default_rng(seed))
        assert np.array_equal(ours.x, x) and ours.fun == fun
        assert ours.history == history and ours.nit == nit == 0 and ours.nfev == 5
