"""The conservative rule keeps every footprint on a grid of large degree cells (issue 22:
``grid --cell 1deg`` of the sample city lost three sheds near 60.520006 N, and blamed the
centre rule). A degree cell is a lon/lat rectangle; its UTM image has curved parallels,
which the four-corner square of a 1-degree cell misses by tens of metres."""

import warnings

import numpy as np
import shapely

from tests.osmxml import write_osm
from uavpath import load_map

# A shed 1 m north of the box's southern edge, halfway along a 1-degree cell (where the
# parallel bows farthest from the chord between the cell's corners), and another one far
# to the east in the same row of cells.
S, W = 60.52, 26.0
SHED = [(26.5, S + 1e-5), (26.5001, S + 1e-5), (26.5001, S + 3e-5), (26.5, S + 3e-5)]


def _city(tmp_path):
    nodes = {i + 1: p for i, p in enumerate(SHED)}
    ways = {1: ([1, 2, 3, 4, 1], {"building": "shed"})}
    return write_osm(tmp_path / "shed.osm", nodes, ways, bounds=(W, S, W + 2.0, S + 1.0))


def test_a_shed_at_the_edge_of_a_one_degree_cell_is_on_the_conservative_grid(tmp_path):
    path = _city(tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = load_map(path, cell="1deg", margin=0)
    assert not [w for w in caught if "cell centre" in str(w.message)], caught
    assert g.meta["footprints_lost"] == 0 and g.meta["buildings_on_grid"] == 1
    # the shed's lon/lat rectangle lies in cell (0, 0): x from lon 26 to 27, y from lat S
    shed = shapely.Polygon(SHED)
    assert shapely.intersects(shed, shapely.box(W, S, W + 1.0, S + 1.0))
    assert g.occupied[0, 0] and not g.occupied[0, 1]


def test_the_sample_city_keeps_every_footprint_on_a_one_degree_grid(tmp_path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = load_map("../shared/data/osm/kotka.osm.pbf", cell="1deg")
    assert not [w for w in caught if "cell centre" in str(w.message)], caught
    assert g.meta["footprints_lost"] == 0
    assert g.n_buildings == g.meta["buildings_in_file"]
    assert np.all(g.occupied)
