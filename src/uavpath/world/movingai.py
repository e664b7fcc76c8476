"""Moving AI Lab grid benchmark files: ``.map`` read/write and ``.scen`` read.

Conventions of the format (Sturtevant 2012): ``x`` is the column, ``y`` the row, and row 0 is
the file's first map line (so these grids are not north-up). Passable terrain is ``.``, ``G``
and ``S``; everything else (``@``, ``O``, ``T``, ``W``) is blocked for us. Files use CRLF or LF
line endings and may lack a final newline.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MapError
from ..io import atomic_write_text
from .mapoptions import check_file

__all__ = ["read_map", "write_map", "read_scen", "Scenario", "PASSABLE"]

PASSABLE = frozenset(".GS")


@dataclass(frozen=True)
class Scenario:
    """One ``.scen`` line. Cells are (x, y) with row 0 the map's first line."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal: float


def _lines(path: Path) -> list[str]:
    check_file(path, "map file")
    try:
        text = path.read_text(encoding="ascii")
    except (UnicodeDecodeError, OSError) as e:
        raise MapError(f"cannot read {path}: {e}") from None
    return text.splitlines()  # handles CRLF, LF and a missing final newline


def read_map(path: str | Path) -> np.ndarray:
    """Read a ``.map`` file into a bool array ``blocked[y, x]`` (row 0 = first map line).

    Raises
    ------
    MapError
        Not a Moving AI map, or its rows do not match its ``height`` and ``width``: fewer or
        shorter rows, and also more or longer ones (the file is damaged; it is not cut to
        the header's size).
    """
    path = Path(path)
    lines = _lines(path)
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0].lower()] = parts[1]
        elif parts:
            raise MapError(f"{path}: not a Moving AI map (bad header line {i + 1})")
        i += 1
    try:
        h, w = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise MapError(f"{path}: not a Moving AI map (no height/width header)") from None
    rows = lines[i + 1 : i + 1 + h]
    if i >= len(lines) or len(rows) != h or any(len(r) < w for r in rows):
        raise MapError(f"{path}: expected {h} rows of {w} cells after 'map'")
    # A header smaller than the data is a damaged file, not a smaller map: refuse it rather
    # than cut the map to the header's size. Trailing blanks and empty lines are allowed.
    long = next((k for k, r in enumerate(rows) if len(r.rstrip()) > w), None)
    extra = next((k for k, r in enumerate(lines[i + 1 + h :]) if r.strip()), None)
    if long is not None:
        raise MapError(
            f"{path}: line {i + 2 + long} has more than the header's width {w} cells: "
            "the header does not match the map"
        )
    if extra is not None:
        raise MapError(
            f"{path}: line {i + 2 + h + extra} lies past the header's height {h} rows: "
            "the header does not match the map"
        )
    chars = np.frombuffer("".join(r[:w] for r in rows).encode("ascii"), dtype=np.uint8)
    passable = np.zeros(256, dtype=bool)
    passable[[ord(c) for c in PASSABLE]] = True
    return ~passable[chars].reshape(h, w)


def write_map(path: str | Path, blocked: np.ndarray) -> None:
    """Write ``blocked[y, x]`` as an octile ``.map`` (``@`` blocked, ``.`` free, LF)."""
    blocked = np.asarray(blocked, dtype=bool)
    h, w = blocked.shape
    rows = ["".join("@" if b else "." for b in row) for row in blocked]
    atomic_write_text(path, f"type octile\nheight {h}\nwidth {w}\nmap\n" + "\n".join(rows) + "\n")


def read_scen(path: str | Path) -> list[Scenario]:
    """Read a ``.scen`` file (version 1, tab-separated)."""
    path = Path(path)
    out = []
    for n, line in enumerate(_lines(path)):
        if not line.strip() or line.startswith("version"):
            continue
        f = line.split("\t")
        if len(f) < 9:
            f = line.split()
        try:
            out.append(
                Scenario(
                    int(f[0]),
                    f[1],
                    int(f[2]),
                    int(f[3]),
                    (int(f[4]), int(f[5])),
                    (int(f[6]), int(f[7])),
                    float(f[8]),
                )
            )
        except (IndexError, ValueError):
            raise MapError(f"{path}:{n + 1}: not a scenario line") from None
    return out
