"""MapOptions: one schema from which load_map, the CLI's grid flags and the spec's [map]
keys derive. Each test checks the behaviour a user meets, against the schema's metadata."""

import dataclasses
import pickle
import warnings

import numpy as np
import pytest

from uavpath import load_map
from uavpath.cli import build_parser, main
from uavpath.errors import MapError, ParameterError
from uavpath.experiments.spec import MAP_KEYS, parse_spec
from uavpath.units import parse_length
from uavpath.world.mapoptions import MapOptions, map_fields
from uavpath.world.movingai import write_map

# A valid value of each option, for the kind rules (files made by the fixture).
VALUES = {
    "bbox": "10,50,10.001,50.001",
    "cell": "2m",
    "margin": "2m",
    "raster": "centre",
    "altitude": 10.0,
    "clearance": 1.0,
    "default_height": 5.0,
    "risk": "urban",
    "cost_scale": 1.0,
    "cost_nodata": 0.0,
    "risk_weight": 2.0,
    "terrain_voids": "error",
    "ceiling": 100.0,
    "agl": "30:100",
    "level_step": 5.0,
    "climb_cost": 3.0,
    "descent_cost": 1.0,
}


@pytest.fixture(scope="module")
def files(tmp_path_factory, data_dir):
    d = tmp_path_factory.mktemp("opts")
    load_map(data_dir / "courtyard.osm", cell="1m", margin="3m").save(d / "g.npz")
    write_map(d / "m.map", np.zeros((6, 8), bool))
    (d / "z.geojson").write_text('{"type": "FeatureCollection", "features": []}')
    (d / "c.tif").write_bytes(b"not read: refused first")
    return d


def _value(name, files):
    if name == "no_fly":
        return str(files / "z.geojson")
    if name in ("cost_raster", "terrain"):
        return str(files / "c.tif")
    return VALUES[name]


@pytest.mark.parametrize("kind, file", [("npz", "g.npz"), ("map", "m.map")])
def test_every_option_refused_on_a_kind_by_the_schema_is_refused_by_load_map(files, kind, file):
    refused = [f for f in map_fields() if kind in f.metadata.get("refused", {})]
    assert len(refused) >= 5  # the schema does say something
    for f in refused:
        kw = {f.name: _value(f.name, files)}
        if f.metadata.get("needs"):
            kw[f.metadata["needs"]] = _value(f.metadata["needs"], files)
        with pytest.raises(ParameterError) as e:
            load_map(files / file, **kw)
        assert str(e.value).startswith(f"{f.name} does not apply to"), str(e.value)
        assert f.metadata["refused"][kind] in str(e.value)
        assert e.value.param == f.name


def test_the_cli_has_one_grid_flag_per_option_and_the_spec_one_key(files):
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices  # noqa: SLF001 - argparse has no API
    flags = {f"--{f.name.replace('_', '-')}" for f in map_fields()}
    for command in ("grid", "plan"):
        have = {s for a in sub[command]._actions for s in a.option_strings}
        assert flags <= have, flags - have
    assert {"path", *(f.name for f in map_fields())} == MAP_KEYS


def test_a_parameter_error_names_its_option_and_survives_a_process_pool():
    with pytest.raises(ParameterError) as e:
        MapOptions(altitude=-1.0)
    assert e.value.param == "altitude"
    back = pickle.loads(pickle.dumps(e.value))
    assert (str(back), back.param) == (str(e.value), "altitude")


@pytest.mark.parametrize(
    "kw, text",
    [
        ({"cell": "5_0m"}, "cell '5_0m' is not a number"),  # float() would read 50
        ({"cell": "\uff15m"}, "is not a number"),  # a full-width 5
        ({"margin": "\u0665m"}, "is not a number"),  # an Arabic-Indic 5
        ({"cell": True}, "cell must be a number"),
        ({"bbox": [1, 2, 3]}, "bbox must be W,S,E,N"),
        ({"bbox": "1,2,nan,4"}, "bbox must be W,S,E,N"),
        ({"altitude": True}, "altitude must be a finite number"),
        ({"cost_scale": 1.0}, "cost_scale needs a cost raster too"),
        ({"raster": "nearest"}, "raster rule 'nearest'"),
    ],
)
def test_values_are_read_as_written_or_refused(kw, text):
    with pytest.raises(ParameterError, match=text):
        MapOptions(**kw)


def test_lengths_are_plain_decimals():
    assert parse_length("5m", what="cell", allow=("deg", "m")) == (5.0, "m")
    assert parse_length(" 1e-4 deg", what="cell", allow=("deg", "m")) == (1e-4, "deg")
    assert parse_length("2", what="margin", allow=("m", "cells")) == (2.0, "cells")


def test_a_margin_in_metres_on_a_moving_ai_map_is_refused(files):
    # it used to become 5 cells, reported as margin_m 5.0
    with pytest.raises(ParameterError, match="margin '5m' is in metres") as e:
        load_map(files / "m.map", margin="5m")
    assert e.value.param == "margin"
    assert load_map(files / "m.map", margin=1).margin_m is None


def test_options_as_an_object_or_keywords_not_both(files, data_dir):
    opts = MapOptions(cell="2m", margin="3m")
    a = load_map(data_dir / "courtyard.osm", opts)
    b = load_map(data_dir / "courtyard.osm", cell="2m", margin="3m")
    assert np.array_equal(a.occupied, b.occupied)
    with pytest.raises(ParameterError, match="not both"):
        load_map(data_dir / "courtyard.osm", opts, cell="2m")
    with pytest.raises(ParameterError, match="no map option 'celll'"):
        load_map(data_dir / "courtyard.osm", celll="2m")


def test_the_risk_file_is_read_once(monkeypatch, data_dir):
    from uavpath.world import risk

    calls = []
    real = risk.load_risk

    def counting(spec):
        calls.append(spec)
        return real(spec)

    monkeypatch.setattr(risk, "load_risk", counting)  # load.py takes it from risk at the call
    load_map(data_dir / "courtyard.osm", cell="2m", risk="urban")
    assert calls == ["urban"]  # it was read twice: once to check, once to use


def test_the_cli_names_the_flag_and_takes_negative_numbers_without_equals(capsys, files):
    assert main(["grid", "--map", str(files / "m.map"), "--margin", "5m"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavpath: error: --margin '5m' is in metres")
    # a western box: "-74.0,..." once needed --bbox=-74.0,...; the data of the sample city
    # is elsewhere, so it is refused for that reason, not as an argparse error
    assert main(["grid", "--bbox", "-74.0,40.7,-73.9,40.8"]) == 2
    err = capsys.readouterr().err
    assert "lies outside the data" in err and "expected one argument" not in err
    assert main(["grid", "--cell", "5_0m"]) == 2
    assert "--cell '5_0m' is not a number" in capsys.readouterr().err


def test_spec_map_keys_are_checked_by_the_schema(tmp_path):
    with pytest.raises(Exception, match="map: altitude must be a finite number"):
        parse_spec({"map": {"altitude": -3.0}}, tmp_path)
    with pytest.raises(Exception, match="map: no-fly file not found"):
        parse_spec({"map": {"no_fly": "missing.geojson"}}, tmp_path)


def test_clearance_without_altitude_warns_once(data_dir):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        load_map(data_dir / "courtyard.osm", cell="2m", clearance=3.0)
    said = [str(x.message) for x in w if "no effect" in str(x.message)]
    assert len(said) == 1, said


def test_every_field_has_help_and_a_kind():
    for f in dataclasses.fields(MapOptions):
        assert f.default is None
        assert f.metadata["help"] and f.metadata["kind"] in (
            "float",
            "choice",
            "length",
            "bbox",
            "file",
            "files",
            "band",
            "flag",
            "text",
        )


def test_a_missing_cost_raster_is_a_map_error(data_dir):
    with pytest.raises(MapError, match="cost raster not found"):
        load_map(data_dir / "courtyard.osm", cost_raster="/nonexistent.tif")
