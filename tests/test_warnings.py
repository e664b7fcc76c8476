"""Ordinary runs leave no matplotlib or numpy warning on stderr (issue 22): each case that
printed one, run through the CLI."""

from uavpath.cli import main

NOISE = ("No artists with labels", "encountered in cast", "invalid value encountered")

DE_ONLY = """name = "de-only"
runs = 1
seed = 5
[map]
path = "{map}"
[[algorithms]]
name = "de"
pop = 6
iterations = 2
"""


def quiet(err: str) -> bool:
    return not any(n in err for n in NOISE)


def test_an_experiment_without_astar_or_ade_draws_fig7_without_a_legend_warning(tmp_path, capsys):
    # fig7 plots ADE against the number of regions and A* as a line: a spec of DE alone
    # left both axes without a labelled artist, and each legend() call warned.
    from pathlib import Path

    spec = tmp_path / "s.toml"
    spec.write_text(DE_ONLY.format(map=Path("tests/data/Berlin_1_256.map").resolve()))
    out = tmp_path / "o"
    code = main(["experiment", str(spec), "--out", str(out), "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 0 and (out / "fig7.png").exists(), err
    code = main(["report", "--db", str(out / "results.sqlite"), "--out", str(tmp_path / "r")])
    err += capsys.readouterr().err
    assert code == 0, err
    assert quiet(err), err
