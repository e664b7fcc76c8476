"""An error names an option as its user gave it: the keyword to a library user, the spec key
to a spec's user, the flag on the command line (issue 22, section 4: API names in CLI
errors). The names come from the MapOptions schema."""

import json

import numpy as np
import pytest

from uavpath import load_map
from uavpath.cli import main
from uavpath.errors import ParameterError, SpecError
from uavpath.experiments.spec import parse_spec
from uavpath.world.mapoptions import MapOptions, map_fields
from uavpath.world.movingai import write_map

DEM = "../shared/data/dem/N43E007.hgt"
MONACO = "../shared/data/osm/monaco.osm.pbf"
FLAGS = ["--" + f.name.replace("_", "-") for f in map_fields()]


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavpath: error: "), err
    return err[0]


def _spec(mp: dict) -> dict:
    return {"runs": 1, "map": mp, "algorithms": [{"name": "astar"}]}


def test_a_margin_in_cells_over_a_terrain_is_refused_in_each_users_words(tmp_path, capsys):
    with pytest.raises(ParameterError) as e:
        MapOptions(terrain=DEM, altitude=30.0, margin=1)
    assert e.value.param == "margin" and str(e.value).startswith("margin in cells")
    assert not any(flag in str(e.value) for flag in FLAGS), e.value
    # the spec's user meets it when the spec is read (it was at the first run, as --margin)
    with pytest.raises(SpecError) as e:
        parse_spec(_spec({"path": MONACO, "terrain": DEM, "altitude": 30, "margin": 1}))
    assert str(e.value).startswith("map: margin in cells does not apply over a terrain")
    assert "--" not in str(e.value), e.value
    code = main(["grid", "--map", MONACO, "--terrain", DEM, "--altitude", "30", "--margin", "1"])
    assert code == 2
    assert _err(capsys).startswith("uavpath: error: --margin in cells does not apply")


def test_a_needed_option_is_named_as_a_spec_key_in_a_spec():
    with pytest.raises(SpecError) as e:
        parse_spec(_spec({"ceiling": 50}))
    assert str(e.value) == "map: ceiling needs a terrain (terrain DEM files) too", e.value


@pytest.fixture(scope="module")
def grids(tmp_path_factory, data_dir):
    d = tmp_path_factory.mktemp("names")
    load_map(data_dir / "courtyard.osm", cell="1m").save(d / "g.npz")
    write_map(d / "m.map", np.zeros((6, 8), bool))
    return d


def test_a_weight_without_a_cost_layer_names_only_the_options_that_apply(grids, capsys):
    # A saved grid cannot take risk (its tags are in the OSM file): only a cost raster.
    with pytest.raises(ParameterError) as e:
        load_map(grids / "g.npz", risk_weight=2.0)
    assert e.value.param == "risk_weight"
    assert str(e.value) == ("risk_weight needs a cost layer: g.npz has none (give cost_raster)"), (
        e.value
    )
    # A Moving AI map has no georeference: no cost layer at all.
    with pytest.raises(ParameterError) as e:
        load_map(grids / "m.map", risk_weight=2.0)
    assert e.value.param == "risk_weight"
    assert "does not apply to a Moving AI map" in str(e.value)
    assert "risk or cost_raster" not in str(e.value)
    with pytest.raises(SpecError, match="map: risk_weight does not apply to a Moving AI map"):
        parse_spec(_spec({"path": str(grids / "m.map"), "risk_weight": 2}))


def test_raster_on_a_grid_without_footprints_names_the_flag(tmp_path, grids, capsys):
    raster_only = tmp_path / "r.npz"
    load_map(grids / "m.map").save(raster_only)
    with pytest.raises(ParameterError) as e:
        load_map(raster_only, raster="centre")
    assert e.value.param == "raster"
    nf = tmp_path / "z.geojson"
    nf.write_text(
        json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]})
    )
    with pytest.raises(ParameterError) as e:
        load_map(raster_only, no_fly=nf)
    assert e.value.param == "no_fly"
    assert main(["grid", "--map", str(raster_only), "--raster", "centre"]) == 2
    assert _err(capsys).startswith("uavpath: error: --raster does not apply to r.npz")
