"""A spec's ``[map]`` values are single values, and the message says so (issue 22: a
``risk_weight = [0, 1, 4]`` was refused as "must be a number (or a list of them)")."""

import pytest

from uavpath.errors import SpecError
from uavpath.experiments.spec import parse_spec


def _spec(mp: dict, algo: dict | None = None) -> dict:
    return {"runs": 1, "map": mp, "algorithms": [algo or {"name": "astar"}]}


def test_a_list_of_weights_in_map_is_refused_in_words_that_match_the_rule():
    with pytest.raises(SpecError) as e:
        parse_spec(_spec({"risk": "urban", "risk_weight": [0, 1, 4]}))
    text = str(e.value)
    assert "or a list of them" not in text  # a list is exactly what [map] does not take
    assert text.startswith("map: risk_weight must be one number, got [0, 1, 4]")
    assert "[map] values are not swept" in text and "--risk-weight 0,1,4" in text


def test_a_list_in_algorithms_is_still_a_sweep_and_says_so():
    spec = parse_spec(_spec({}, {"name": "ade", "regions": [1, 2]}))
    assert [c.params["regions"] for c in spec.configs] == [1, 2]
    with pytest.raises(SpecError, match=r"regions must be an integer \(or a list of them\)"):
        parse_spec(_spec({}, {"name": "ade", "regions": ["a"]}))


def test_a_single_weight_in_map_is_taken(tmp_path):
    spec = parse_spec(_spec({"risk": "urban", "risk_weight": 4}))
    assert spec.map["risk_weight"] == 4.0
    with pytest.raises(SpecError, match=r"^map: cost_scale must be a number, got 'x'$"):
        parse_spec(_spec({"cost_raster": "c.tif", "cost_scale": "x"}))


def test_experiment_says_it_on_the_command_line(tmp_path, capsys):
    from uavpath.cli import main

    spec = tmp_path / "s.toml"
    spec.write_text(
        'runs = 1\n[map]\nrisk = "urban"\nrisk_weight = [0, 1, 4]\n[[algorithms]]\nname = "astar"\n'
    )
    # in this process (main prints every warning to stderr itself): no 2 s of imports
    code = main(["experiment", str(spec), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "[map] values are not swept" in lines[0], err


def test_a_terrain_specs_hash_holds_the_void_rule_it_runs_with():
    # "unknown" became the default for DEM voids: a database of runs on trusted fills must
    # not be resumed as the same experiment (its grids close other cells)
    from pathlib import Path

    shared = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    osm, hgt = shared / "osm" / "monaco.osm.pbf", shared / "dem" / "N43E007.hgt"
    dem = {"path": str(osm), "terrain": str(hgt)}
    plain = parse_spec(_spec(dem)).hash
    assert plain == parse_spec(_spec({**dem, "terrain_voids": "unknown"})).hash
    assert plain != parse_spec(_spec({**dem, "terrain_voids": "fill"})).hash
    # without a terrain nothing changes: experiments/paper.toml's hash is the one its
    # databases were made under
    from uavpath.experiments.spec import load_spec

    paper = Path(__file__).resolve().parents[2] / "experiments" / "paper.toml"
    assert load_spec(paper).hash == "6ae07973f9fadd68"
