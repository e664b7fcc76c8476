"""Matplotlib figures, for the CLI, :func:`uavpath.pipeline.write_outputs` and the
experiment reports (the planners, the grid and the mission code never import it).

No global state of matplotlib is touched: each figure is a :class:`matplotlib.figure.Figure`
on its own Agg canvas (:func:`new_figure`), not a pyplot figure, so importing this module
neither selects a backend nor registers figures that would have to be closed.

Text that comes from the user (titles with file names, legend labels, parameter values) is
drawn as given: ``parse_math=False``, so a ``$`` in a file name is a dollar sign, not the
start of a mathtext formula that matplotlib would fail to parse. Fixed labels keep it (the
log axes' tick labels are mathtext).
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

# The Agg canvas is loaded with this module rather than by the first figure: a signal that
# arrives while a C extension initialises turns into an ImportError, and the first figure is
# drawn while a run's outputs are being written (see pipeline.write_outputs).
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure

from .io import atomic_write

__all__ = [
    "new_figure",
    "draw_grid",
    "save_grid_png",
    "save_paths_png",
    "save_convergence_png",
    "save_risk_pareto_png",
    "save_pareto_png",
    "save_profile_png",
    "save_figure",
    "legend",
]

_CMAP = ListedColormap(["#ffffff", "#c9c9c9", "#4d4d4d"])
_COLORS = {"astar": "#1f77b4", "de": "#d62728", "ade": "#2ca02c"}


def new_figure(
    figsize: tuple[float, float], dpi: float = 110, **subplots: Any
) -> tuple[Figure, Any]:
    """A figure of ``figsize`` inches on its own Agg canvas, and its axes
    (``Figure.subplots(**subplots)``: one Axes by default, an array for ``nrows, ncols``)."""
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(**subplots)


def save_figure(fig: Figure, path) -> None:
    """Save a figure atomically as PNG, cropped to its artists as ``bbox_inches="tight"``
    crops it, with the same bytes.

    The crop is measured on the figure's own renderer instead: ``"tight"`` first draws the
    whole figure once without output to find it (the map's image resampled, every text
    laid out), which was about a third of a figure's time; the extents need no draw. A
    figure with a layout engine (laid out in that draw) or without an Agg canvas of its
    own (not made by :func:`new_figure`) is saved with ``"tight"`` itself."""
    from matplotlib import rcParams  # read, not set: savefig's own default pad

    bbox: Any = "tight"
    if fig.get_layout_engine() is None and hasattr(fig.canvas, "get_renderer"):
        renderer = fig.canvas.get_renderer()
        bbox = fig.get_tightbbox(renderer).padded(rcParams["savefig.pad_inches"])
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, bbox_inches=bbox)
    atomic_write(path, lambda f: f.write(buf.getvalue()), binary=True)


def legend(ax, **kwargs) -> None:
    """``ax.legend(**kwargs)`` with its labels drawn as given (no mathtext); no legend, and
    no matplotlib warning ("No artists with labels found"), when nothing has a label: a
    chart whose series are all absent (no run of that algorithm, no path) stays empty.
    Every figure of uavpath, the experiment report's too, draws its legend through here."""
    if "handles" not in kwargs and not ax.get_legend_handles_labels()[0]:
        return
    for text in ax.legend(**kwargs).get_texts():
        text.set_parse_math(False)


def _nice(x: float) -> float:
    e = 10 ** math.floor(math.log10(x))
    for m in (1, 2, 5, 10):
        if m * e >= x:
            return m * e
    return 10 * e


#: Cells along a picture's longer side above which :func:`draw_grid` pools cells per pixel.
PICTURE_CELLS = 1000


#: Cells of ``a`` one numpy call of :func:`_pool_max` reduces: a single pass over a grid of
#: 132 M cells took 1.2 s, during which a signal (Ctrl-C, SIGTERM) waits for it to end.
_BAND_CELLS = 1 << 22


def _pool_max(a: np.ndarray, k: int) -> np.ndarray:
    """The maximum of each k x k block of ``a`` (blocks at the far edges padded with 0),
    band of block rows by band of about :data:`_BAND_CELLS` cells."""
    h, w = a.shape
    ww = -(-w // k) * k
    out = np.zeros((-(-h // k), ww // k), dtype=a.dtype)
    rows = max(1, _BAND_CELLS // max(1, k * ww))  # block rows per band
    for r0 in range(0, out.shape[0], rows):
        r1 = min(out.shape[0], r0 + rows)
        part = a[r0 * k : r1 * k]
        band = np.zeros(((r1 - r0) * k, ww), dtype=a.dtype)
        band[: part.shape[0], :w] = part
        out[r0:r1] = band.reshape(r1 - r0, k, ww // k, k).max(axis=(1, 3))
    return out


def draw_grid(ax, grid, *, title: str | None = None) -> None:
    """Draw footprints (dark) and margin (light) on ``ax``, north up, with a scale bar; the
    cost layer, when the grid has one, shaded under them (log scale, with a colour bar)."""
    layer = grid.occupied.astype(np.uint8) + grid.buildings.astype(np.uint8)
    layer[grid.buildings] = 2
    north_up = grid.georef.kind != "none"

    def box(w, h):  # the image's extent over w x h cells: y up when north is up, else down
        return (-0.5, w - 0.5, -0.5, h - 0.5) if north_up else (-0.5, w - 0.5, h - 0.5, -0.5)

    extent = box(grid.width, grid.height)
    origin = "lower" if north_up else "upper"
    # A grid wider than the figure's pixels is drawn a block of k x k cells a pixel, each
    # block as its most occupied cell (footprint over margin over free), so that no
    # footprint vanishes from the picture; it also spares matplotlib the colouring and
    # resampling of every cell (0.5 s on the dense city).
    k = max(1, int(max(grid.width, grid.height) // PICTURE_CELLS))
    if k > 1:
        layer = _pool_max(layer, k)
    h, w = layer.shape
    ax.imshow(
        layer,
        cmap=_CMAP,
        vmin=0,
        vmax=2,
        origin=origin,
        interpolation="nearest",
        extent=box(w * k, h * k),  # padded blocks may reach past the grid: limits below
    )
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    if getattr(grid, "cost", None) is not None and float(grid.cost.max()) > 1.0:
        from matplotlib.colors import LogNorm

        shade = np.ma.masked_where(grid.occupied | (grid.cost <= 1.0), grid.cost)
        im = ax.imshow(
            shade,
            cmap="YlOrRd",
            norm=LogNorm(vmin=1.0, vmax=float(grid.cost.max())),
            origin=origin,
            interpolation="nearest",
            extent=extent,
            alpha=0.55,
        )
        ax.figure.colorbar(im, ax=ax, fraction=0.03, pad=0.01, label="cost factor")
    ax.set_xlabel("x (cell column)")
    ax.set_ylabel("y (cell row" + (", 0 = south)" if north_up else ", 0 = first map line)"))
    if title:
        ax.set_title(title, fontsize=9, parse_math=False)
    sx, _ = grid.georef.cell_size_m
    if grid.georef.kind != "none":
        target_m = _nice(grid.width * sx / 5)
        cells = target_m / sx
        x0 = grid.width * 0.04
        y0 = grid.height * 0.04 if north_up else grid.height * 0.96
        ax.plot([x0, x0 + cells], [y0, y0], color="black", lw=3, solid_capstyle="butt")
        label = f"{target_m / 1000:g} km" if target_m >= 1000 else f"{target_m:g} m"
        dy = grid.height * 0.02 * (1 if north_up else -1)
        ax.text(
            x0 + cells / 2,
            y0 + dy,
            label,
            ha="center",
            va="bottom",
            fontsize=8,
            bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1},
        )
        ax.annotate(
            "N",
            xy=(0.96, 0.93),
            xytext=(0.96, 0.80),
            xycoords="axes fraction",
            ha="center",
            fontsize=9,
            arrowprops={"arrowstyle": "-|>", "color": "black"},
        )


def _figure_for(grid, scale: float = 9.0):
    aspect = grid.height / max(grid.width, 1)
    sx, sy = grid.georef.cell_size_m
    aspect *= sy / sx if grid.georef.kind == "degree" else 1.0
    return new_figure((scale, max(3.0, min(scale * aspect, 14.0)) + 0.8))


def _set_aspect(ax, grid) -> None:
    sx, sy = grid.georef.cell_size_m
    ax.set_aspect(sy / sx if grid.georef.kind == "degree" else 1.0)


def save_grid_png(grid, path, *, title: str | None = None) -> None:
    """The occupancy picture: footprints and margin in two shades, north up, with a scale."""
    from matplotlib.patches import Patch

    fig, ax = _figure_for(grid)
    draw_grid(ax, grid, title=title)
    _set_aspect(ax, grid)
    legend(
        ax,
        handles=[
            Patch(color="#4d4d4d", label="building"),
            Patch(color="#c9c9c9", label="safety margin"),
        ],
        loc="upper left",
        fontsize=8,
    )
    save_figure(fig, path)


def save_paths_png(grid, results, path, *, start=None, goal=None, title=None) -> None:
    """Fig. 8 of the paper: the map, the margin, start, goal and each planner's path."""
    fig, ax = _figure_for(grid)
    draw_grid(ax, grid, title=title)
    _set_aspect(ax, grid)
    for i, r in enumerate(results):
        if r.path is None or len(r.path) == 0:
            continue
        color = _COLORS.get(r.algorithm, f"C{i}")
        label = f"{r.label}: cost {r.cost:.2f}, {r.seconds * 1000:.1f} ms"
        risk = getattr(r, "risk", None)  # an experiment's stored runs carry none
        if getattr(grid, "cost", None) is not None and risk is not None:
            label += f", risk {risk:.1f} (w={grid.cost_weight:g})"  # the weight it is under
        if r.status.value != "exact":
            label += " (not collision-free)"
        ax.plot(r.path[:, 0], r.path[:, 1], color=color, lw=1.6, label=label, alpha=0.9)
    if start is not None:
        ax.plot(*start, marker="o", color="black", ms=8, mfc="#ffd700", ls="none", label="start")
    if goal is not None:
        ax.plot(*goal, marker="*", color="black", ms=13, mfc="#ff4500", ls="none", label="goal")
    legend(ax, loc="upper left", fontsize=8, framealpha=0.9)
    save_figure(fig, path)


def _finish_chart(fig, ax, path, xlabel: str, ylabel: str, title: str) -> None:
    """The axes' labels, title, grid and legend of a line chart, then the file."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9, parse_math=False)
    ax.grid(alpha=0.3)
    legend(ax, fontsize=8)
    save_figure(fig, path)


def save_convergence_png(results, path, *, title="Convergence") -> None:
    """Best fitness per generation for each DE/ADE result with a history."""
    fig, ax = new_figure((7, 4))
    for i, r in enumerate(results):
        if r.history is None or len(r.history) == 0:
            continue
        h = np.asarray(r.history, float)
        ax.plot(np.arange(len(h)), h, color=_COLORS.get(r.algorithm, f"C{i}"), label=r.label)
    ax.set_yscale("log")
    _finish_chart(
        fig, ax, path, "generation", "best fitness (path cost, cells; penalties for DE)", title
    )


def save_risk_pareto_png(rows, path, *, title="Length against risk") -> None:
    """One point per risk weight and algorithm: the path's length (metres) against its risk
    (cost minus length, cells, under the layer of weight ``risk_weight``, one for all rows);
    ``rows`` are ``{"weight", "label", "status", "length_m", "risk", "risk_weight",
    "chosen"}``; only collision-free (``exact``) paths are drawn, and the chosen weight's
    points are circled."""
    fig, ax = new_figure((6, 4))
    under = f"risk (w={rows[0]['risk_weight']:g})" if rows else "risk"
    rows = [r for r in rows if r["status"] == "exact"]
    labels = list(dict.fromkeys(r["label"] for r in rows))
    for i, label in enumerate(labels):
        mine = sorted((r for r in rows if r["label"] == label), key=lambda r: r["weight"])
        xs = [r["length_m"] for r in mine]
        ys = [r["risk"] for r in mine]
        ax.plot(xs, ys, "o-", color=f"C{i}", label=label)
        for r in mine:
            ax.annotate(
                f"w={r['weight']:g}",
                (r["length_m"], r["risk"]),
                fontsize=7,
                xytext=(4, 3),
                textcoords="offset points",
                parse_math=False,
            )
            if r["chosen"]:
                ax.plot(r["length_m"], r["risk"], "o", ms=14, mfc="none", color="C3")
    if any(r["chosen"] for r in rows):  # drawn only: no knee is marked on a failed run
        ax.plot([], [], "o", ms=10, mfc="none", color="C3", label="chosen (knee)")
    if not rows:
        ax.text(
            0.5,
            0.5,
            "no weight gave a collision-free path",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
    _finish_chart(fig, ax, path, "path length, m", f"{under}: cost above length, cells", title)


def save_pareto_png(front, chosen, path, *, title="Pareto front") -> None:
    """Mean cost / A* against mean seconds for each member of a tuning's Pareto front
    (``[{"params", "cost", "seconds"}]``); ``chosen`` (its params) is circled."""
    fig, ax = new_figure((6, 4))
    cost = [p["cost"] for p in front]
    secs = [p["seconds"] for p in front]
    ax.plot(secs, cost, "o-", color="C0", label="Pareto front")
    for p in front:
        if p["params"] == chosen:
            ax.plot(p["seconds"], p["cost"], "o", ms=14, mfc="none", color="C3", label="best.toml")
        ax.annotate(
            ", ".join(f"{k}={v}" for k, v in p["params"].items() if k in ("pop", "regions")),
            (p["seconds"], p["cost"]),
            fontsize=6,
            xytext=(3, 3),
            textcoords="offset points",
            parse_math=False,
        )
    _finish_chart(fig, ax, path, "mean seconds per run", "mean cost / A* optimum", title)


def save_profile_png(profiles, path, *, title="Altitude profile") -> None:
    """The altitude profiles of missions over a terrain (:func:`uavpath.mission.profile.
    profile`), one panel each: the ground (filled), the roofs within the margin (grey), the
    lowest altitude the clearance allows (dotted), the ceiling (dashed) and the flight.

    Parameters
    ----------
    profiles : sequence of (label, Profile)
    path : str or Path
        The PNG written (atomically).
    """
    profiles = list(profiles)
    fig, axes = new_figure((9, 2.6 * max(1, len(profiles))), nrows=max(1, len(profiles)))
    axes = np.atleast_1d(axes)
    for ax, (label, p) in zip(axes, profiles, strict=False):
        d = p.distance_m
        base = float(np.nanmin(p.ground_m)) - 10.0
        ax.fill_between(d, base, p.ground_m, color="#b08d57", alpha=0.6, lw=0, label="ground")
        roofs = np.where(np.isfinite(p.roof_m), p.roof_m, np.nan)
        ax.fill_between(d, p.ground_m, roofs, where=np.isfinite(roofs), color="#7f7f7f",
                        alpha=0.7, lw=0, step="mid", label="roofs within the margin")  # fmt: skip
        ax.plot(d, np.where(np.isfinite(p.lowest_m), p.lowest_m, np.nan), ":", color="#8c564b",
                lw=1, label=f"ground or roof + clearance {p.clearance:g} m")  # fmt: skip
        ax.plot(d, p.ceiling_m, "--", color="#d62728", lw=1, label=f"ceiling {p.ceiling:g} m")
        ax.plot(d, p.flight_m, color=_COLORS["astar"], lw=1.6, label=f"flight ({label})")
        ax.set_ylim(base, float(np.nanmax(np.r_[p.ceiling_m, p.flight_m])) + 10.0)
        ax.set_xlim(0.0, float(d[-1]) if len(d) else 1.0)
        ax.set_ylabel(f"metres AMSL ({p.datum})", fontsize=8, parse_math=False)
        ax.grid(alpha=0.3)
        legend(ax, fontsize=7, loc="upper right")
    axes[-1].set_xlabel("distance along the route, m")
    axes[0].set_title(title, fontsize=9, parse_math=False)
    save_figure(fig, path)
