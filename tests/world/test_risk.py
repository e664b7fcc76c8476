"""Cost layers from OSM ground risk: the rules, the features, the layer, the load options."""

import math

import numpy as np
import osmium
import pytest
import shapely

from uavpath import load_map
from uavpath.errors import MapError, ParameterError
from uavpath.world.load import sample_city
from uavpath.world.raster import cell_squares, scale_factor_max, to_metric
from uavpath.world.risk import load_risk, read_features, risk_layer, weighted

BOX = "26.935,60.525,26.955,60.535"  # a corner of the sample city: roads, homes, a school


@pytest.fixture(scope="module")
def small():
    return load_map(bbox=BOX, cell="5m", risk="urban")


def test_the_preset_parses_and_says_it_is_illustrative():
    m = load_risk("urban")
    assert len(m.rules) >= 8 and {"highway", "amenity", "railway"} <= set(m.keys)
    school = next(r for r in m.rules if r.key == "amenity")
    assert school.factor == 20 and school.buffer_m == 10 and "school" in school.values
    from importlib import resources

    text = resources.files("uavpath").joinpath("data", "risk", "urban.toml").read_text()
    assert "NOT A REGULATORY RISK MODEL" in text


@pytest.mark.parametrize(
    "body, text",
    [
        ("rules = 3", "has no [[rules]]"),
        ("[[rules]]\nmatch = 'highway'\n", "factor must be a finite number"),
        ("[[rules]]\nmatch = 'highway'\nfactor = 0.5\n", "factor must be in [1"),
        ("[[rules]]\nmatch = 'highway'\nfactor = 2\nbuffer_m = -1\n", "buffer_m must be in"),
        ("[[rules]]\nmatch = '=x'\nfactor = 2\n", "is not 'key=value'"),
        ("[[rules]]\nmatch = 'a'\nfactor = 2\nfator = 3\n", "unknown key 'fator'"),
        ("[[rules]]\nmatch = 'a'\nfactor = true\n", "factor must be a finite number"),
        ("[rules\n", "is not valid TOML"),
        ("other = 1\n[[rules]]\nmatch = 'a'\nfactor = 2\n", "unknown key 'other'"),
        ("[[rules]]\nmatch = 'highway='\nfactor = 2\n", "is not 'key=value'"),
        ('[[rules]]\nmatch = "highway\\u0000"\nfactor = 2\n', "is not 'key=value'"),
        ("[[rules]]\nmatch = 'a'\nfactor = 2\nbuffer_m = 101\n", "buffer_m must be in"),
    ],
)
def test_bad_risk_files_are_refused_in_one_line(tmp_path, body, text):
    f = tmp_path / "r.toml"
    f.write_text(body)
    with pytest.raises(ParameterError) as e:
        load_risk(f)
    assert text in str(e.value) and "\n" not in str(e.value)


def test_unknown_preset_and_missing_file():
    with pytest.raises(ParameterError, match="not a preset"):
        load_risk("suburban")
    with pytest.raises(ParameterError, match="risk file not found"):
        load_risk("/nonexistent/risk.toml")


def _independent_features(key_values):
    """Ways with the tag (key, value in values), read by a handler of our own (no areas)."""

    class H(osmium.SimpleHandler):
        def __init__(self):
            super().__init__()
            self.lines = []

        def way(self, w):
            v = w.tags.get(key_values[0])
            if v is not None and v in key_values[1]:
                pts = [(n.lon, n.lat) for n in w.nodes if n.location.valid()]
                if len(pts) >= 2:
                    self.lines.append(shapely.LineString(pts))

    h = H()
    h.apply_file(str(sample_city()), locations=True)
    return h.lines


def test_road_features_match_an_independent_reader():
    m = load_risk("urban")
    rule = next(r for r in m.rules if r.key == "highway" and "residential" in r.values)
    ours = read_features(sample_city(), m)[m.rules.index(rule)]
    theirs = _independent_features(("highway", rule.values))
    assert len(ours) == len(theirs) > 50
    assert math.isclose(sum(g.length for g in ours), sum(g.length for g in theirs), rel_tol=1e-12)


def test_layer_cells_are_the_largest_factor_within_each_buffer(small):
    # Brute force on sampled cells: the factor of a cell is the largest factor of the rules
    # whose features come within the rule's buffer of the cell's square (shapely distance,
    # metres, the buffer scaled by the projection's largest scale factor as for margins).
    m = load_risk("urban")
    geo = small.georef
    feats = read_features(sample_city(), m)
    k = scale_factor_max(geo.metric_crs, geo.bbox)
    metric = [to_metric(f, geo.metric_crs) if f else np.empty(0, object) for f in feats]
    rng = np.random.default_rng(0)
    ys = rng.integers(0, small.height, 400)
    xs = rng.integers(0, small.width, 400)
    checked = raised = 0
    for x, y in zip(xs, ys, strict=True):
        sq = cell_squares(geo, int(x), int(x) + 1, int(y), int(y) + 1)[0, 0]
        want, edge = 1.0, False
        for rule, geoms in zip(m.rules, metric, strict=True):
            if not len(geoms) or rule.factor <= 1:
                continue
            reach = rule.buffer_m * k
            if reach == 0:
                hit = bool(shapely.intersects(sq, geoms).any())
            else:
                d = shapely.distance(sq, geoms).min()
                edge |= abs(d - reach) < 1e-6
                hit = d <= reach
            if hit:
                want = max(want, rule.factor)
        if edge:
            continue  # on a buffer's edge to rounding: either answer is right
        assert small.cost[y, x] == want, (x, y)
        checked += 1
        raised += want > 1
    assert checked > 350 and raised > 50  # both kinds of cells were checked


def test_the_layer_is_independent_of_the_batches(small, monkeypatch):
    import uavpath.world.raster as raster

    monkeypatch.setattr(raster, "BATCH_CELLS", 64)
    geo = small.georef
    layer = risk_layer(sample_city(), load_risk("urban"), geo, small.width, small.height)
    assert np.array_equal(layer, small.cost)


def test_weights_scale_the_excess():
    c = np.array([[1.0, 3.0], [11.0, 1.0]])
    assert np.array_equal(weighted(c, 0), np.ones((2, 2)))
    assert np.array_equal(weighted(c, 2), np.array([[1.0, 5.0], [21.0, 1.0]]))
    for bad in (-1, math.nan, math.inf, True):
        with pytest.raises(ParameterError):
            weighted(c, bad)


def test_risk_weight_applies_to_the_loaded_layer(small):
    g4 = load_map(bbox=BOX, cell="5m", risk="urban", risk_weight=4)
    assert np.array_equal(g4.cost, 1 + 4 * (small.cost - 1))
    assert g4.meta["risk"] == "urban" and g4.risk_weight == 4.0 and "risk_weight" not in g4.meta
    assert np.array_equal(g4.occupied, small.occupied)  # the cost never moves an obstacle


def test_saved_grids_keep_their_cost_layer(small, tmp_path):
    from uavpath.world.grid import Grid

    f = tmp_path / "g.npz"
    small.save(f)
    back = Grid.load(f)
    assert np.array_equal(back.cost, small.cost)
    remade = load_map(f, margin="8m")  # re-rasterized from the footprints
    assert np.array_equal(remade.cost, small.cost)
    assert remade.occupied.sum() > small.occupied.sum()
    halved = load_map(f, risk_weight=0.5)
    assert np.array_equal(halved.cost, 1 + 0.5 * (small.cost - 1))


@pytest.mark.parametrize(
    "kw, err, text",
    [
        ({"cost_scale": 2.0}, ParameterError, "cost_scale needs a cost raster too"),
        ({"cost_nodata": 0.0}, ParameterError, "cost_nodata needs a cost raster too"),
        ({"risk": "urban", "risk_weight": "1"}, ParameterError, "risk_weight must be"),
        ({"risk": "urban", "risk_weight": 2e6}, ParameterError, "risk_weight must be"),
        ({"cost_raster": 123}, ParameterError, "cost_raster must be a file path"),
        ({"risk_weight": 2.0}, ParameterError, "risk_weight needs a cost layer"),
        ({"risk": "urban", "risk_weight": -1.0}, ParameterError, "risk_weight must be"),
        ({"cost_raster": "/nonexistent.tif"}, MapError, "cost raster not found"),
        ({"risk": "nope.toml"}, ParameterError, "risk file not found"),
    ],
)
def test_cost_options_are_checked_before_any_work(kw, err, text):
    with pytest.raises(err, match=text):
        load_map(cell="5m", **kw)


def test_risk_does_not_apply_to_a_moving_ai_map(tmp_path):
    f = tmp_path / "m.map"
    f.write_text("type octile\nheight 2\nwidth 2\nmap\n..\n..\n")
    with pytest.raises(ParameterError, match="risk does not apply"):
        load_map(f, risk="urban")
    with pytest.raises(ParameterError, match="cost_raster does not apply"):
        load_map(f, cost_raster=str(f))


@pytest.mark.parametrize(
    "layer, text",
    [
        (np.ones((2, 2)), "shape"),
        ("x", "array of numbers"),
        (None, None),
    ],
)
def test_with_cost_checks_the_layer(small, layer, text):
    if layer is None:
        assert small.with_cost(None).cost is None
        return
    with pytest.raises(ParameterError, match=text):
        small.with_cost(layer)


def test_with_cost_refuses_nan_and_factors_below_one(small):
    c = np.ones(small.shape)
    c[3, 4] = np.nan
    with pytest.raises(ParameterError, match=r"non-finite factors, e.g. at cell \(4, 3\)"):
        small.with_cost(c)
    c[3, 4] = 0.5
    with pytest.raises(ParameterError, match=r"must be >= 1.*0.5 at cell \(4, 3\)"):
        small.with_cost(c)
    c[3, 4] = 2
    g = small.with_cost(c)
    assert g.cost[3, 4] == 2 and not g.cost.flags.writeable
    c[3, 4] = 9  # the grid holds its own copy
    assert g.cost[3, 4] == 2


def test_a_rule_of_the_users_that_matches_nothing_is_warned_about(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text(
        "[[rules]]\nmatch = 'highway=primary'\nfactor = 3\n"
        "[[rules]]\nmatch = 'nosuchkey'\nfactor = 2\n"
    )
    with pytest.warns(UserWarning, match="risk rule nosuchkey matches no feature"):
        load_map(bbox=BOX, cell="5m", risk=str(f))


def test_a_file_that_is_not_rules_is_refused(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2 << 20))
    with pytest.raises(ParameterError, match="over 1048576 bytes"):
        load_risk(big)
    d = tmp_path / "d.toml"
    d.mkdir()
    with pytest.raises(ParameterError, match="not a regular file"):
        load_risk(d)


def test_a_grid_saved_by_an_earlier_version_keeps_its_risk_weight(data_dir, tmp_path):
    # tests/data/courtyard_risk_w2.5.npz was written by uavpath at bf878c3, when the weight was
    # an untyped meta["risk_weight"] (data/SOURCE.md says how)
    import json

    from uavpath.world.grid import Grid

    f = data_dir / "courtyard_risk_w2.5.npz"
    old = Grid.load(f)
    assert old.risk_weight == 2.5 and "risk_weight" not in old.meta
    assert old.options.altitude == 12.0
    fresh = load_map(data_dir / "courtyard.osm", cell="10m", risk="urban", risk_weight=2.5,
                     altitude=12.0)  # fmt: skip
    assert fresh.risk_weight == 2.5 and np.array_equal(old.cost, fresh.cost)
    assert old.cost.max() > 1  # a layer the weight shows in
    again = load_map(f, risk_weight=2)  # 2 over the file's 2.5
    assert again.risk_weight == 5.0 and np.array_equal(again.cost, 1 + 2 * (old.cost - 1))
    out = tmp_path / "again.npz"
    again.save(out)
    with np.load(out) as z:  # where earlier versions read it
        assert json.loads(str(z["info"]))["meta"]["risk_weight"] == 5.0
    assert Grid.load(out).risk_weight == 5.0
    assert Grid.load(out).replace(risk_weight=None).cost_weight == 1.0


def test_a_bad_risk_weight_is_refused_in_code_and_in_a_file(small, tmp_path):
    import io
    import json
    import zipfile

    from uavpath.world.grid import Grid

    for bad in (-1.0, math.nan, "2", True):
        with pytest.raises(ParameterError, match="risk weight must be a finite number >= 0"):
            small.replace(risk_weight=bad)
    buf = io.BytesIO()
    small.save(buf)
    src = zipfile.ZipFile(io.BytesIO(buf.getvalue()))
    f = tmp_path / "bad.npz"
    with zipfile.ZipFile(f, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "info.npy":
                info = json.loads(str(np.load(io.BytesIO(data))))
                info["meta"]["risk_weight"] = "heavy"
                out = io.BytesIO()
                np.save(out, np.array(json.dumps(info)))
                data = out.getvalue()
            dst.writestr(name, data)
    with pytest.raises(MapError, match="risk weight must be a finite number >= 0, got 'heavy'"):
        Grid.load(f)
