from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


@pytest.fixture(scope="session")
def city():
    """The sample city at the default grid options (5 m UTM cells, a 5 m conservative margin),
    as ``uavpath plan`` builds it; once per test process (a Grid is read-only)."""
    from uavpath import load_map

    return load_map()


@pytest.fixture(scope="session")
def city_deg():
    """The sample city on the paper's grid: 1e-4 degree cells, centre rule, margin 1 (400 x 200)."""
    from uavpath import load_map

    return load_map(cell="1e-4deg", bbox="26.93,60.52,26.97,60.54", margin=1, raster="centre")


@pytest.fixture(scope="session")
def city_endpoints(city_deg):
    """The paper's relative start/goal on the sample city, snapped to free cells."""
    s = city_deg.nearest_free(73, 28)
    g = city_deg.nearest_free(335, 177)
    return s, g
