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

    Cells outside ``allowed`` count as blocked, for corners too.
    """
    h, w = blocked.shape
    ok = ~blocked if allowed is None else (~blocked & allowed)
    rows, cols, vals = [], [], []
    for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        for y in range(h):
            for x in range(w):
                nx, ny = x + dx, y + dy
                if not (0 <= nx < w and 0 <= ny < h) or not ok[y, x] or not ok[ny, nx]:
                    continue
                if dx and dy and (not ok[y, nx] or not ok[ny, x]):
                    continue
                rows.append(y * w + x)
                cols.append(ny * w + nx)
                vals.append(SQRT2 if dx and dy else 1.0)
    n = h * w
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
