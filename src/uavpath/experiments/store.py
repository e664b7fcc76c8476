"""The results database: one SQLite row per finished run, committed as soon as it finishes.

Tables
------
``meta``: one row per spec ever run into this file: spec hash, the spec as JSON, its labels,
the grid it ran on (``.npz`` bytes, so reports need nothing but the database), creation time.
``runs``: spec hash, configuration key and label, algorithm, params (JSON), scenario, run
index, seed, status, cost, steps, length_m, seconds, evaluations, generations, the path (JSON
list of [x, y]), package version, host, finished (UTC ISO time). ``(spec_hash, config_key,
scenario, run)`` is unique, so a resumed experiment can never write a run twice.
"""

from __future__ import annotations

import io
import json
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

from ..errors import UavpathError

__all__ = ["Store", "DatabaseMismatch", "ROW_FIELDS"]

ROW_FIELDS = (
    "spec_hash",
    "config_key",
    "label",
    "algorithm",
    "params",
    "scenario",
    "run",
    "seed",
    "status",
    "cost",
    "steps",
    "length_m",
    "seconds",
    "evaluations",
    "generations",
    "path",
    "version",
    "host",
    "finished",
)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    spec_hash TEXT PRIMARY KEY, spec TEXT NOT NULL, labels TEXT NOT NULL, grid BLOB,
    created TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    spec_hash TEXT NOT NULL, config_key TEXT NOT NULL, label TEXT NOT NULL,
    algorithm TEXT NOT NULL, params TEXT NOT NULL, scenario TEXT NOT NULL, run INTEGER NOT NULL,
    seed INTEGER NOT NULL, status TEXT NOT NULL, cost REAL, steps INTEGER, length_m REAL,
    seconds REAL NOT NULL, evaluations INTEGER, generations INTEGER, path TEXT,
    version TEXT, host TEXT, finished TEXT NOT NULL,
    UNIQUE (spec_hash, config_key, scenario, run)
);
"""


class DatabaseMismatch(UavpathError):
    """The database holds another spec's runs (pass ``force=True`` to add to it anyway)."""


class Store:
    """A results database file (created when missing)."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.conn = sqlite3.connect(self.path, timeout=30)
            self.conn.executescript(_SCHEMA)
        except sqlite3.DatabaseError as e:
            raise UavpathError(f"{self.path} is not a uavpath results database: {e}") from None

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- specs -------------------------------------------------------------------------
    def specs(self) -> list[str]:
        return [r[0] for r in self.conn.execute("SELECT spec_hash FROM meta ORDER BY created")]

    def register(self, spec_hash: str, spec: dict, labels: dict, grid, *, force: bool) -> None:
        """Record the spec; refuse a database that holds another spec unless ``force``."""
        others = [h for h in self.specs() if h != spec_hash]
        if others and not force:
            raise DatabaseMismatch(
                f"{self.path} holds runs of another spec ({others[-1]}); use another --db "
                "or pass --force to add this spec's runs to it"
            )
        if spec_hash in self.specs():
            return
        buf = io.BytesIO()
        if grid is not None:
            import numpy as np

            np.savez_compressed(
                buf,
                occupied=grid.occupied,
                buildings=grid.buildings,
                georef=np.array(json.dumps(grid.georef.to_dict())),
            )
        with self.conn:
            self.conn.execute(
                "INSERT INTO meta VALUES (?, ?, ?, ?, ?)",
                (
                    spec_hash,
                    json.dumps(spec, default=str),
                    json.dumps(labels),
                    buf.getvalue(),
                    datetime.now(UTC).isoformat(),
                ),
            )

    def latest_spec(self) -> str:
        specs = self.specs()
        if not specs:
            raise UavpathError(f"{self.path} holds no experiment")
        return specs[-1]

    def meta(self, spec_hash: str) -> dict:
        row = self.conn.execute(
            "SELECT spec, labels, grid FROM meta WHERE spec_hash = ?", (spec_hash,)
        ).fetchone()
        if row is None:
            raise UavpathError(f"{self.path} has no spec {spec_hash}")
        return {"spec": json.loads(row[0]), "labels": json.loads(row[1]), "grid": row[2]}

    def grid(self, spec_hash: str):
        """The grid the spec ran on, rebuilt from the stored bytes."""
        import numpy as np

        from ..world.grid import GeoRef, Grid

        blob = self.meta(spec_hash)["grid"]
        with np.load(io.BytesIO(blob), allow_pickle=False) as z:
            occ, bld = z["occupied"], z["buildings"]
            geo = GeoRef.from_dict(json.loads(str(z["georef"])))
        return Grid(occ, bld, np.zeros(occ.shape, np.float32), geo)

    # --- runs --------------------------------------------------------------------------
    def done(self, spec_hash: str) -> set[tuple[str, str, int]]:
        cur = self.conn.execute(
            "SELECT config_key, scenario, run FROM runs WHERE spec_hash = ?", (spec_hash,)
        )
        return {(a, b, int(c)) for a, b, c in cur}

    def add(self, row: dict) -> None:
        """Insert one finished run and commit at once (a duplicate is ignored)."""
        values = [row.get(k) for k in ROW_FIELDS]
        with self.conn:
            self.conn.execute(
                f"INSERT OR IGNORE INTO runs ({', '.join(ROW_FIELDS)}) "
                f"VALUES ({', '.join('?' * len(ROW_FIELDS))})",
                values,
            )

    def rows(self, spec_hash: str) -> list[dict]:
        cur = self.conn.execute(
            f"SELECT {', '.join(ROW_FIELDS)} FROM runs WHERE spec_hash = ? ORDER BY rowid",
            (spec_hash,),
        )
        return [dict(zip(ROW_FIELDS, r, strict=True)) for r in cur]
