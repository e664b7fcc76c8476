"""tune --objective cost|time|both: each its own study; both gives a Pareto front."""

import tomllib

import pytest

from uavpath.cli import main
from uavpath.errors import ParameterError
from uavpath.experiments.spec import parse_spec
from uavpath.experiments.tune import read_params, tune

SPEC = """
name = "obj"
runs = 2
seed = 4
[map]
cell = "1e-4deg"
margin = 1
raster = "centre"
[[algorithms]]
name = "ade"
regions = [2, 6]
iterations = 2
"""


@pytest.fixture(scope="module")
def spec():
    return parse_spec(tomllib.loads(SPEC))


def test_both_objectives_give_a_non_dominated_front_and_its_knee(spec, tmp_path):
    storage = f"sqlite:///{tmp_path / 's.sqlite'}"
    rep = tune(spec, 6, storage=storage, objective="both")
    assert rep.study.endswith("-both") and rep.objective == "both" and rep.front
    pts = [(p["cost"], p["seconds"]) for p in rep.front]
    assert pts == sorted(pts)  # by cost
    for a in pts:  # no member is dominated by another
        assert not any(b != a and b[0] <= a[0] and b[1] <= a[1] for b in pts)
    assert rep.best_params in [p["params"] for p in rep.front]
    assert (rep.best_value, rep.best_seconds) in pts
    assert "Pareto front" in rep.text() and "knee" in rep.toml()


def test_time_objective_minimises_seconds_in_its_own_study(spec, tmp_path, capsys):
    out = tmp_path / "t"
    storage = f"sqlite:///{tmp_path / 's.sqlite'}"
    t = tune(spec, 3, storage=storage, objective="time")
    c = tune(spec, 3, storage=storage, objective="cost")
    assert t.study != c.study and t.study.endswith("-time")
    assert t.best_value == pytest.approx(t.best_seconds)  # the value is the mean time
    assert 0 < t.best_value < 10 and c.best_value >= 1.0 - 1e-12  # seconds; a cost ratio
    frag = out / "best.toml"
    frag.parent.mkdir()
    frag.write_text(t.toml())
    assert read_params(frag)[0] == "ade"
    with pytest.raises(ParameterError, match="objective"):
        tune(spec, 1, storage=storage, objective="speed")


def test_cli_writes_the_front_picture(tmp_path, capsys):
    p = tmp_path / "spec.toml"
    p.write_text(SPEC)
    out = tmp_path / "tuned"
    code = main(["tune", str(p), "--budget", "4", "--objective", "both", "--out", str(out)])
    assert code == 0
    assert (out / "tune-pareto.png").stat().st_size > 1000 and (out / "best.toml").is_file()
    assert "Pareto front" in (out / "tune-report.txt").read_text()


@pytest.mark.slow(17)
def test_tune_writes_its_files_as_one_set(tmp_path, capsys, monkeypatch):
    # like plan's: an interrupt while writing leaves the older set as it was, and a run
    # without a front takes away an older run's front (its storage stays, to resume); plan's
    # files in the same folder are not the set's
    import json

    import uavpath.viz

    p = tmp_path / "spec.toml"
    p.write_text(SPEC)
    out = tmp_path / "tuned"
    assert main(["tune", str(p), "--budget", "3", "--objective", "both", "--out", str(out)]) == 0
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    assert {"best.toml", "tune-report.txt", "tune-pareto.png", "tune.json", "tune.sqlite"} <= set(
        before
    )

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(uavpath.viz, "save_pareto_png", interrupted)
    args = ["tune", str(p), "--budget", "4", "--objective", "both", "--out", str(out)]
    assert main(args) == 130
    after = {f.name: f.read_bytes() for f in out.iterdir() if f.name != "tune.sqlite"}
    assert after == {k: v for k, v in before.items() if k != "tune.sqlite"}
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == []  # no stage left

    monkeypatch.undo()
    assert main(["tune", str(p), "--budget", "5", "--out", str(out)]) == 0  # cost: no front
    names = {f.name for f in out.iterdir()}
    assert "tune-pareto.png" not in names and {"best.toml", "tune.sqlite"} <= names
    manifest = json.loads((out / "tune.json").read_text())
    assert manifest["objective"] == "cost"
    listed = json.dumps(manifest)
    assert "best.toml" in listed and "tune-pareto.png" not in listed
    assert main(["plan", "--algorithm", "astar", "--out", str(out)]) == 0  # plan beside it
    assert main(["tune", str(p), "--budget", "6", "--objective", "both", "--out", str(out)]) == 0
    assert main(["plan", "--algorithm", "astar", "--out", str(out)]) == 0
    tune_set = json.loads((out / "tune.json").read_text())["files"]
    assert set(tune_set) == {"best.toml", "tune-report.txt", "tune-pareto.png"}
    assert all((out / n).is_file() for n in tune_set)  # plan took none of them away


def test_tune_gives_optuna_its_log_level_back(spec, tmp_path):
    # tune quiets optuna while it runs (an interrupted trial must end in one line), and
    # used to leave it quiet: a program that tunes and then runs its own studies lost
    # optuna's messages for good.
    import optuna

    before = optuna.logging.get_verbosity()
    try:
        optuna.logging.set_verbosity(optuna.logging.DEBUG)
        tune(spec, 1, storage=f"sqlite:///{tmp_path / 's.sqlite'}")
        assert optuna.logging.get_verbosity() == optuna.logging.DEBUG
    finally:
        optuna.logging.set_verbosity(before)


def test_a_spec_with_de_and_ade_needs_the_algorithm_to_tune(tmp_path):
    # one study tunes one algorithm: neither entry is dropped without a word
    both = parse_spec(tomllib.loads(SPEC + '[[algorithms]]\nname = "de"\niterations = 2\n'))
    with pytest.raises(Exception, match="--algorithm de or --algorithm ade"):
        tune(both, 1, storage=f"sqlite:///{tmp_path}/a.sqlite", out_dir=tmp_path)
    rep = tune(both, 1, storage=f"sqlite:///{tmp_path}/b.sqlite", out_dir=tmp_path, algorithm="de")
    assert rep.algorithm == "de"
    with pytest.raises(Exception, match="no astar|tunes de or ade"):
        tune(both, 1, storage=f"sqlite:///{tmp_path}/c.sqlite", out_dir=tmp_path, algorithm="astar")
