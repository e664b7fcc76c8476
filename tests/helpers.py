"""Helpers shared by test modules (so no test module imports another one)."""

import math
import os
import stat

import numpy as np
from scipy.sparse import coo_matrix

# Written out here rather than imported from uavpath: the reference graph must not depend on
# the code under test.
SQRT2 = math.sqrt(2.0)


def grid_graph(blocked: np.ndarray, allowed: np.ndarray | None = None):
    """The octile movement graph, built independently of the kernel (no corner cutting).

    Cells outside ``allowed`` count as blocked, for corners too. Each edge joins a cell to its
    east, south, south-east or south-west neighbour when both (and, for a diagonal, the two
    cells beside it) are free; whole arrays at a time, so that a 400 x 200 map takes
    milliseconds rather than the seconds of a loop over cells.
    """
    h, w = blocked.shape
    ok = ~blocked if allowed is None else (~blocked & allowed)
    ys, xs = np.mgrid[0:h, 0:w]
    rows, cols, vals = [], [], []
    for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        ny, nx = ys + dy, xs + dx
        inside = (nx >= 0) & (nx < w) & (ny < h)
        y, x, ny, nx = ys[inside], xs[inside], ny[inside], nx[inside]
        keep = ok[y, x] & ok[ny, nx]
        if dx and dy:
            keep &= ok[y, nx] & ok[ny, x]
        rows.append(y[keep] * w + x[keep])
        cols.append(ny[keep] * w + nx[keep])
        vals.append(np.full(int(keep.sum()), SQRT2 if dx and dy else 1.0))
    n = h * w
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    return coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()


def assert_valid_path(blocked, path, start, goal, allowed=None):
    """``path`` runs from start to goal in 8-neighbour steps through free (and allowed) cells,
    cutting no corner."""
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    d = np.diff(path, axis=0)
    assert np.all(np.abs(d) <= 1) and np.all(np.abs(d).sum(axis=1) >= 1)  # 8-neighbour steps
    assert not blocked[path[:, 1], path[:, 0]].any()
    if allowed is not None:
        assert allowed[path[:, 1], path[:, 0]].all()
    for (x, y), (dx, dy) in zip(path[:-1], d, strict=True):
        if dx and dy:  # no corner cutting
            assert not blocked[y, x + dx] and not blocked[y + dy, x]


def snapshot(folder):
    """Every entry below ``folder``: name -> (bytes, permission bits) for a file, ("link",
    target) for a symlink, None for a folder. Two snapshots are equal when nothing changed."""
    out = {}
    for dirpath, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = os.path.join(dirpath, name)
            rel = os.path.relpath(p, folder)
            if os.path.islink(p):
                out[rel] = ("link", os.readlink(p))
            elif os.path.isdir(p):
                out[rel] = None
            else:
                with open(p, "rb") as f:
                    out[rel] = (f.read(), stat.S_IMODE(os.stat(p).st_mode))
    return out
