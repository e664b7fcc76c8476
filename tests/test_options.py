"""The one parameter schema (uavpath.options) and everything derived from it."""

import dataclasses
import pydoc

import pytest

from uavpath import load_map
from uavpath.cli import build_parser, main
from uavpath.errors import ParameterError, UavpathError
from uavpath.experiments.spec import ALGO_PARAMS, parse_spec
from uavpath.experiments.tune import read_params
from uavpath.options import (
    OPTIONS,
    ADEOptions,
    AStarOptions,
    DEOptions,
    make_options,
    parameters,
)
from uavpath.planners import Problem, plan


@pytest.mark.parametrize(
    "algorithm, key",
    [("astar", "pop"), ("de", "regions"), ("ade", "waypoints"), ("ade", "F_"), ("de", "cr")],
)
def test_an_unknown_key_names_every_algorithms_keys(algorithm, key):
    with pytest.raises(ParameterError) as e:
        make_options(algorithm, {key: 1})
    msg = str(e.value)
    assert f"{algorithm} takes no parameter {key!r}" in msg
    for algo, cls in OPTIONS.items():  # every algorithm's keys are listed
        names = ", ".join(f.name for f in dataclasses.fields(cls))
        assert f"{algo}: {names}" in msg


@pytest.mark.parametrize(
    "algorithm, key, value",
    [
        ("de", "F", True),  # a boolean is not a number
        ("de", "pop", True),
        ("ade", "regions", False),
        ("ade", "CR", "0.5"),
        ("de", "penalty", float("nan")),
        ("ade", "iterations", 2.0),  # an integer is meant
        ("astar", "search", "dijkstra"),
        ("ade", "prune", 1),  # a flag is not a number either
    ],
)
def test_wrong_types_are_refused(algorithm, key, value):
    with pytest.raises(ParameterError, match=key.split("_")[0]):
        make_options(algorithm, {key: value})


def test_plan_refuses_unknown_keys_for_every_algorithm_with_parameter_error():
    grid = load_map(cell="1e-4deg", margin=1, raster="centre")
    problem = Problem.paper(grid)
    for algo in OPTIONS:
        with pytest.raises(ParameterError, match="parameters are astar: search; de: "):
            plan(problem, algo, rng=1, nonsense=3)


def test_options_are_frozen_and_documented():
    opts = ADEOptions(regions=3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.regions = 4  # type: ignore[misc]
    assert ADEOptions().regions == 4 and DEOptions().waypoints == 4
    assert AStarOptions().search == "jps"
    assert DEOptions(strategy=2).strategy == "best1bin"  # a paper number -> scipy's name
    for cls in OPTIONS.values():
        shown = pydoc.render_doc(cls)  # what help() prints
        for f in dataclasses.fields(cls):
            assert f.metadata["help"], f.name  # a help line for --help
            assert f"{f.name}: " in shown or f"{f.name}=" in shown, (cls.__name__, f.name)


def test_cli_flags_spec_keys_and_params_files_come_from_the_schema(tmp_path):
    flags = set()
    plan_parser = build_parser()._subparsers._group_actions[0].choices["plan"]  # noqa: SLF001
    for action in plan_parser._actions:
        flags.update(o.lstrip("-") for o in action.option_strings)
    for algo in OPTIONS:
        schema = {f.name for f in parameters(algo)}
        assert schema <= flags  # a CLI flag for every parameter
        assert set(ALGO_PARAMS[algo]) == schema  # the spec keys are the schema
    # runtime settings change no result: not spec keys and not flags
    assert "workers" not in ALGO_PARAMS["ade"] and "workers" not in flags
    p = tmp_path / "p.toml"
    p.write_text('[[algorithms]]\nname = "de"\npenalty = 50.0\nwaypoints = 3\n')
    assert read_params(p) == ("de", {"penalty": 50.0, "waypoints": 3})
    p.write_text('[[algorithms]]\nname = "de"\nregions = 3\n')
    with pytest.raises(UavpathError, match="de takes no parameter 'regions'"):
        read_params(p)


def test_a_flag_the_chosen_algorithm_does_not_take_is_refused(capsys):
    code = main(["plan", "--algorithm", "astar", "--pop", "10"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [
        "uavpath: error: --pop is a parameter of de and ade, not of --algorithm astar"
    ]


def test_a_spec_value_is_checked_by_the_schema():
    doc = {"algorithms": [{"name": "ade", "regions": [2, 3], "F": True}]}
    with pytest.raises(UavpathError, match="F must be"):
        parse_spec(doc)


def test_tune_writes_only_what_plan_params_accepts(tmp_path, capsys):
    # A DE spec with `penalty`: the tuned best.toml keeps it, and plan --params takes it
    # (before the one schema, tune wrote a key that plan --params refused).
    import tomllib

    from uavpath.experiments.tune import tune

    spec = parse_spec(
        tomllib.loads(
            'name = "t"\nruns = 2\nseed = 1\n[map]\ncell = "1e-4deg"\nmargin = 1\n'
            'raster = "centre"\n[[algorithms]]\nname = "de"\npenalty = 50.0\niterations = 2\n'
        )
    )
    rep = tune(spec, 1, storage=f"sqlite:///{tmp_path / 's.sqlite'}")
    frag = tmp_path / "best.toml"
    frag.write_text(rep.toml())
    name, params = read_params(frag)
    assert name == "de" and params["penalty"] == 50.0 and params["iterations"] == 2
    assert set(params) <= {f.name for f in parameters("de")}
    code = main(["plan", "--cell", "1e-4deg", "--params", str(frag), "--seed", "1", "--json"])
    doc = __import__("json").loads(capsys.readouterr().out)
    assert doc["params"]["penalty"] == 50.0 and doc["params"]["iterations"] == 2
    # DE in 2 generations may find no collision-free path: then exit 1, never 2 (bad input)
    assert code == (0 if doc["status"] == "exact" else 1)


def test_a_params_file_with_two_entries_is_refused(tmp_path):
    # --params takes one planner's parameters: the second entry is not dropped unsaid
    from uavpath.errors import UavpathError

    p = tmp_path / "two.toml"
    p.write_text('[[algorithms]]\nname = "ade"\nregions = 3\n[[algorithms]]\nname = "de"\n')
    with pytest.raises(UavpathError, match="2 \\[\\[algorithms\\]\\] entries"):
        read_params(p)
    p.write_text('[[algorithms]]\nname = "ade"\nregions = 3\n')
    assert read_params(p) == ("ade", {"regions": 3})
