"""The CLI's words in its errors (issue 22): a spec's keys stay keys, flags are flags, and an
OSError without an errno's text still says what went wrong."""

import errno

import pytest

from uavpath.cli import main
from uavpath.cliargs import os_error

BOX = "26.935,60.525,26.945,60.530"


def run(args, capsys):
    code = main(args)
    return code, capsys.readouterr().err.strip().splitlines()


def test_a_spec_error_names_the_spec_key_not_a_flag(tmp_path, capsys):
    # experiment's options are a spec's keys: an error about risk_weight (raised when the
    # saved grid is loaded, after the spec was parsed) used to say "--risk-weight"
    code, err = run(["grid", "--bbox", BOX, "--out", str(tmp_path / "g.npz")], capsys)
    assert code == 0, err
    spec = tmp_path / "s.toml"
    spec.write_text(
        f'name = "x"\nruns = 1\nseed = 1\n[map]\npath = "{tmp_path / "g.npz"}"\n'
        'risk_weight = 2\n[[algorithms]]\nname = "astar"\n'
    )
    code, err = run(["experiment", str(spec), "--out", str(tmp_path / "o")], capsys)
    assert code == 2, err
    assert "risk_weight needs a cost layer" in err[-1] and "--" not in err[-1], err
    assert "give cost_raster" in err[-1], err


def test_grid_flags_name_every_cost_layer_option(capsys):
    # "give risk or cost_raster" from the map options: both become flags (risk has no
    # underscore, so only its place in the list of options makes it one)
    code, err = run(["grid", "--bbox", BOX, "--risk-weight", "2"], capsys)
    assert code == 2, err
    assert err[-1].endswith("needs a cost layer: give --risk or --cost-raster"), err


class RasterioIOError(OSError):
    """As rasterio raises it: a message, no errno, no strerror."""


@pytest.mark.parametrize(
    "e, text",
    [
        (RasterioIOError("x.tif: not recognized as a supported file format"), "not recognized"),
        (OSError("device went away"), "device went away"),
        (OSError(), "OSError"),  # nothing else to say
        (OSError(errno.ENOENT, "No such file or directory", "a.tif"), "a.tif: No such file"),
    ],
)
def test_an_oserror_without_strerror_says_its_message(e, text):
    code, why = os_error(e)
    assert text in why and code in (2, 3), why
    if e.args and not e.strerror:
        assert why != type(e).__name__


def test_a_mission_that_cannot_be_read_says_why(tmp_path, monkeypatch):
    from pathlib import Path

    from uavpath.errors import UavpathError
    from uavpath.mission.read import read_mission

    p = tmp_path / "m.waypoints"
    p.write_text("QGC WPL 110\n")

    def fail(self):
        raise RasterioIOError("the network share went away")

    monkeypatch.setattr(Path, "read_bytes", fail)
    with pytest.raises(UavpathError, match="the network share went away"):
        read_mission(p)
