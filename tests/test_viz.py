"""Figures: what the pictures show, read back from matplotlib's artists."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib import pyplot as plt

from uavpath import viz
from uavpath.world.georef import GeoRef
from uavpath.world.grid import Grid


@pytest.mark.parametrize("shape,k", [((7, 9), 2), ((12, 12), 3), ((5, 4), 5), ((3, 8), 1)])
@pytest.mark.parametrize("band", [None, 1, 40])  # the default (one band here), many bands
def test_pooling_keeps_the_most_occupied_cell_of_each_block(shape, k, band, monkeypatch):
    if band is not None:
        monkeypatch.setattr(viz, "_BAND_CELLS", band)
    rng = np.random.default_rng(sum(shape) + k)
    a = rng.integers(0, 3, shape).astype(np.uint8)
    got = viz._pool_max(a, k)
    h, w = shape
    ref = np.array(
        [[a[i : i + k, j : j + k].max() for j in range(0, w, k)] for i in range(0, h, k)]
    )
    assert np.array_equal(got, ref)


def test_a_wide_grid_is_drawn_pooled_without_losing_a_footprint(monkeypatch):
    # One isolated footprint cell per 3 x 3 block would vanish from a nearest-neighbour
    # picture 3 times coarser; pooled by the block maximum every one stays, and the axes
    # still span the grid's cells exactly.
    monkeypatch.setattr(viz, "PICTURE_CELLS", 10)
    h, w = 31, 40  # k = 4
    buildings = np.zeros((h, w), bool)
    buildings[1::7, 2::9] = True
    occupied = buildings.copy()
    occupied[0, :] = True  # a margin row
    grid = Grid(occupied, buildings, np.zeros((h, w), np.float32), GeoRef("none", 1.0))
    fig, ax = plt.subplots()
    viz.draw_grid(ax, grid)
    img = ax.images[0].get_array()
    assert img.shape == (8, 10)
    ys, xs = np.nonzero(buildings)
    assert np.all(img[ys // 4, xs // 4] == 2)  # every footprint cell's block shows it
    assert np.count_nonzero(img == 2) == len(set(zip(ys // 4, xs // 4, strict=True)))
    assert np.all(img[0][img[0] != 2] == 1)  # the margin row
    assert ax.get_xlim() == (-0.5, w - 0.5)
    assert ax.get_ylim() == (h - 0.5, -0.5)  # no georeference: first map line on top
    plt.close(fig)


def test_importing_and_drawing_changes_no_global_state_of_matplotlib(tmp_path):
    # viz once called matplotlib.use("Agg") on import: a program that had chosen another
    # backend lost it by importing uavpath. Now no backend is chosen, and pyplot (whose
    # figure manager keeps every figure until it is closed) is not even imported.
    import os
    import subprocess
    import sys

    code = f"""
import sys
import matplotlib
import numpy as np
from uavpath import viz
from uavpath.world.georef import GeoRef
from uavpath.world.grid import Grid
b = np.zeros((6, 8), bool)
b[2, 3] = True
grid = Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0))
viz.save_grid_png(grid, {str(tmp_path / "g.png")!r})
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
"""
    env = {**os.environ, "MPLBACKEND": "svg"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"


def _bare_grid():
    b = np.zeros((6, 8), bool)
    b[2, 3] = True
    return Grid(b, b, np.zeros(b.shape, np.float32), GeoRef("none", 1.0))


def _path_result(label):
    from types import SimpleNamespace

    from uavpath.result import PlanStatus

    return SimpleNamespace(
        path=np.array([[0, 0], [1, 1], [2, 1]]),
        algorithm="astar",
        label=label,
        cost=2.41,
        seconds=0.001,
        risk=None,
        status=PlanStatus.EXACT,
    )


def test_dollar_signs_in_titles_and_labels_are_drawn_as_given(tmp_path):
    # A map file named "city $\frac$.osm" made every figure fail inside matplotlib's
    # mathtext parser (an internal error, exit 3): the title was read as a formula.
    name = r"city $\frac$ 5$.osm"
    viz.save_grid_png(_bare_grid(), tmp_path / "g.png", title=name)
    viz.save_paths_png(_bare_grid(), [_path_result(name)], tmp_path / "p.png", title=name)
    rows = [
        {"weight": 1.0, "label": name, "status": "exact", "length_m": 10.0, "risk": 1.0,
         "risk_weight": 1.0, "chosen": True},
        {"weight": 2.0, "label": name, "status": "exact", "length_m": 12.0, "risk": 0.5,
         "risk_weight": 1.0, "chosen": False},
    ]  # fmt: skip
    viz.save_risk_pareto_png(rows, tmp_path / "r.png", title=name)
    front = [{"params": {"pop": "$\\x$", "regions": 2}, "cost": 1.1, "seconds": 0.2}]
    viz.save_pareto_png(front, front[0]["params"], tmp_path / "f.png", title=name)
    for f in ("g", "p", "r", "f"):
        assert (tmp_path / f"{f}.png").read_bytes()[:4] == b"\x89PNG"


def test_a_title_that_is_valid_mathtext_is_still_shown_as_its_characters():
    # "$\alpha$" as mathtext is one glyph; as given it is eight characters, wider than the
    # six of "\alpha" (no dollar sign, so plain text either way).
    widths = {}
    for title in ("$\\alpha$", "\\alpha"):
        fig, ax = viz.new_figure((4, 3))
        viz.draw_grid(ax, _bare_grid(), title=title)
        fig.canvas.draw()
        widths[title] = ax.title.get_window_extent().width
        assert ax.title.get_text() == title
    assert widths["$\\alpha$"] > widths["\\alpha"]


def test_the_knee_is_marked_only_where_a_path_was_found(tmp_path, monkeypatch):
    # No weight found a path: the chart used to carry a "chosen (knee)" legend entry (and the
    # table a knee on a no_path row) with nothing chosen.
    drawn = {}
    monkeypatch.setattr(viz, "save_figure", lambda fig, path: drawn.update(fig=fig))
    failed = [
        {"weight": w, "label": "A*", "status": "no_path", "length_m": float("inf"),
         "risk": float("inf"), "risk_weight": 1.0, "chosen": w == 0.0}
        for w in (0.0, 1.0)
    ]  # fmt: skip
    viz.save_risk_pareto_png(failed, tmp_path / "r.png")
    ax = drawn["fig"].axes[0]
    assert ax.get_legend() is None
    assert [t.get_text() for t in ax.texts] == ["no weight gave a collision-free path"]
    ok = [{**failed[1], "status": "exact", "length_m": 5.0, "risk": 1.0, "chosen": True}]
    viz.save_risk_pareto_png(failed[:1] + ok, tmp_path / "r.png")
    labels = [t.get_text() for t in drawn["fig"].axes[0].get_legend().get_texts()]
    assert labels == ["A*", "chosen (knee)"]


def test_a_legend_of_nothing_labelled_is_no_legend_and_no_warning():
    import warnings

    fig, ax = viz.new_figure((3, 2))
    ax.plot([0, 1], [0, 1])  # no label
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        viz.legend(ax, fontsize=8)
    assert ax.get_legend() is None and not caught, [str(w.message) for w in caught]
    ax.plot([0, 1], [1, 0], label="$x$ city")
    viz.legend(ax, fontsize=8)
    (text,) = ax.get_legend().get_texts()
    assert text.get_text() == "$x$ city" and not text.get_parse_math()


def test_the_risk_in_the_figures_says_its_weight(tmp_path, monkeypatch):
    # paths.png's legend gives the risk under the grid's weight, pareto.png's axis under the
    # rows' one (the sweep's weight 1): the two differ for one path (issue 22)
    drawn = []
    monkeypatch.setattr(viz, "save_figure", lambda fig, path: drawn.append(fig))
    g = _bare_grid()
    g = g.with_cost(np.where(g.occupied, 1.0, 3.0)).replace(risk_weight=4.0)
    r = _path_result("A*")
    r.risk = 8.0
    viz.save_paths_png(g, [r], tmp_path / "p.png")
    labels = [t.get_text() for t in drawn[0].axes[0].get_legend().get_texts()]
    assert labels[0].endswith("risk 8.0 (w=4)"), labels
    rows = [{"weight": 4.0, "label": "A*", "status": "exact", "length_m": 5.0, "risk": 2.0,
             "risk_weight": 1.0, "chosen": True}]  # fmt: skip
    viz.save_risk_pareto_png(rows, tmp_path / "r.png")
    assert drawn[1].axes[0].get_ylabel().startswith("risk (w=1)")


def test_a_saved_figure_has_the_bytes_a_tight_savefig_gives(tmp_path, monkeypatch):
    # save_figure measures the crop without matplotlib's dry draw; the file must be what
    # bbox_inches="tight" writes, for a map with a legend, a log axis and annotated points
    import io

    from uavpath.world.load import load_map, sample_city

    real, drawn = viz.save_figure, []

    def save(fig, path):
        real(fig, path)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=fig.dpi, bbox_inches="tight")
        drawn.append((path.name, path.read_bytes(), buf.getvalue()))

    monkeypatch.setattr(viz, "save_figure", save)
    g = load_map(sample_city(), cell="10m")
    r = _path_result("A* $x$")
    r.path, r.history = np.array([[5, 5], [60, 40], [150, 90]]), [9.0, 3.0, 1.0, 1.0]
    viz.save_grid_png(g, tmp_path / "grid.png", title="kotka.osm.pbf")
    viz.save_paths_png(g, [r], tmp_path / "paths.png", start=(5, 5), goal=(150, 90))
    viz.save_convergence_png([r], tmp_path / "conv.png")
    rows = [{"weight": w, "label": "A*", "status": "exact", "length_m": 10.0 - w,
             "risk": 2.0 * w, "risk_weight": 1.0, "chosen": w == 1.0}
            for w in (0.0, 1.0, 4.0)]  # fmt: skip
    viz.save_risk_pareto_png(rows, tmp_path / "risk.png")
    front = [{"params": {"pop": p, "regions": 3}, "cost": 1.0 + 1 / p, "seconds": p / 10}
             for p in (5, 10, 20)]  # fmt: skip
    viz.save_pareto_png(front, front[1]["params"], tmp_path / "pareto.png")
    names = ["grid.png", "paths.png", "conv.png", "risk.png", "pareto.png"]
    assert [name for name, *_ in drawn] == names
    for name, mine, tight in drawn:
        assert mine[:8] == b"\x89PNG\r\n\x1a\n" and mine == tight, name
    # a figure laid out by an engine, or on no Agg canvas of its own, is "tight" itself
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    laid_out = Figure(figsize=(4, 3), layout="constrained")
    FigureCanvasAgg(laid_out)
    for fig in (laid_out, Figure(figsize=(4, 3))):
        ax = fig.subplots()
        ax.plot([0, 1], [0, 1])
        ax.set_ylabel("a long label of the y axis")
        save(fig, tmp_path / "other.png")
        assert drawn[-1][1] == drawn[-1][2]
