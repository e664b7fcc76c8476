"""The results database: one SQLite row per finished run, committed as soon as it finishes.

Tables
------
``meta``: one row per spec ever run into this file: spec hash, the spec as JSON, its labels,
the grid it ran on (the bytes of :meth:`Grid.save <uavpath.world.grid.Grid.save>`, so reports
need nothing but the database), creation time. Databases written before the grid was stored
whole (occupied, buildings and georeference only) still read: :meth:`Grid.load
<uavpath.world.grid.Grid.load>` fills in the missing layers.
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

from ..errors import DatabaseMismatch, MapError, UavpathError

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
        """Record the spec and the grid it runs on.

        Raises
        ------
        DatabaseMismatch
            The database holds another spec and ``force`` is false (its ``other`` attribute
            names that spec's hash).
        """
        others = [h for h in self.specs() if h != spec_hash]
        if others and not force:
            raise DatabaseMismatch(self.path, others[-1])
        if spec_hash in self.specs():
            return
        buf = io.BytesIO()
        if grid is not None:
            grid.save(buf)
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
        """The grid the spec ran on, read back with :meth:`Grid.load
        <uavpath.world.grid.Grid.load>`."""
        from ..world.grid import Grid

        blob = self.meta(spec_hash)["grid"]
        if not blob:
            raise UavpathError(f"{self.path} stores no grid for spec {spec_hash}")
        try:
            return Grid.load(io.BytesIO(blob))
        except MapError as e:
            raise MapError(f"{self.path}, spec {spec_hash}: {e}") from None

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
