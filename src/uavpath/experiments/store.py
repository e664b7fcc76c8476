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
``claims``: the runs being run now, one row per run with its claimer (an id unique to one
:class:`Store`), that claimer's host and pid, and the time of its last heartbeat. Several
processes, on one machine or on several sharing the file, split a spec's runs by claiming
each before running it; a claim whose claimer is gone is taken over (see :meth:`Store.claim`).

Errors
------
SQLite's own errors are told in the user's words: a file that is not SQLite, or not one of
these databases, and a damaged file raise :class:`~uavpath.errors.UavpathError` (bad input);
a database locked by another process raises :class:`DatabaseBusy`, and a full, read-only or
failing disk an :class:`OSError` with the matching errno (the system failed).
"""

from __future__ import annotations

import errno
import functools
import io
import json
import os
import socket
import sqlite3
import time
import uuid
from collections.abc import Iterable
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from ..errors import DatabaseMismatch, MapError, UavpathError

__all__ = ["Store", "DatabaseMismatch", "DatabaseBusy", "ROW_FIELDS", "STALE_SECONDS"]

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

#: A claim whose claimer has not refreshed it for this long is taken over, whatever host it
#: is on (a claimer on this host that has died is taken over at once). Claimers refresh every
#: few seconds (the runner's heartbeat), so only a dead or hung one gets this old; hosts that
#: share a database need clocks that agree to well within it.
STALE_SECONDS = 120.0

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
CREATE TABLE IF NOT EXISTS claims (
    spec_hash TEXT NOT NULL, config_key TEXT NOT NULL, scenario TEXT NOT NULL,
    run INTEGER NOT NULL, claimer TEXT NOT NULL, host TEXT NOT NULL, pid INTEGER NOT NULL,
    heartbeat REAL NOT NULL,
    PRIMARY KEY (spec_hash, config_key, scenario, run)
);
"""

#: The columns a report reads; a file without them is not a results database.
_NEEDED = {"meta": ("spec_hash", "spec", "labels", "grid", "created"), "runs": ROW_FIELDS}

Key = tuple[str, str, int]  # (config_key, scenario, run)


class DatabaseBusy(OSError):
    """Another process holds a lock on the results database for longer than we wait.

    An :class:`OSError` (``errno.EBUSY``) rather than a :class:`~uavpath.errors.UavpathError`:
    nothing is wrong with the input, and the same command succeeds once the other is done.
    """


def _translate(e: sqlite3.Error, path: Path) -> Exception:
    """The error to raise for SQLite's ``e`` on the database ``path``."""
    name = getattr(e, "sqlite_errorname", "") or ""
    cause = str(e)
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")) or "locked" in cause:
        return DatabaseBusy(
            errno.EBUSY, f"{cause} (another process is using it; try again later)", str(path)
        )
    if name == "SQLITE_READONLY_ROLLBACK":  # a hot journal, and we may not write
        return OSError(
            errno.EROFS,
            "it was left mid-write by a process that died; opening it for writing "
            "(running its experiment again) recovers it",
            str(path),
        )
    if name.startswith("SQLITE_NOTADB"):
        return UavpathError(f"{path} is not a uavpath results database: {cause}")
    if name.startswith("SQLITE_CORRUPT"):
        return UavpathError(f"{path} is damaged: {cause}")
    for prefix, code in (
        ("SQLITE_FULL", errno.ENOSPC),
        ("SQLITE_IOERR", errno.EIO),
        ("SQLITE_READONLY", errno.EROFS),
        ("SQLITE_PERM", errno.EACCES),
        ("SQLITE_CANTOPEN", errno.EACCES),
    ):
        if name.startswith(prefix):
            return OSError(code, cause, str(path))
    return UavpathError(f"{path}: {cause}")


def _sql(method):
    """Raise SQLite errors of ``method`` as :func:`_translate` says (and so as one line)."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except (sqlite3.ProgrammingError, sqlite3.IntegrityError, sqlite3.InterfaceError):
            raise  # a mistake of this code, not something the file or the system did
        except sqlite3.Error as e:
            raise _translate(e, self.path) from None

    return wrapper


def _alive(pid: int) -> bool:
    """Whether process ``pid`` of this host still runs (a zombie does not)."""
    if os.name != "posix":  # os.kill(pid, 0) would terminate it on Windows: trust heartbeats
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process, so alive
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:  # no /proc: kill(0) is all we know
        return True
    return stat.rsplit(")", 1)[-1].split()[:1] != ["Z"]


def _json(text, what: str):
    try:
        return json.loads(text)
    except (TypeError, ValueError) as e:
        raise UavpathError(f"{what} is not valid JSON: {e}") from None


class Store:
    """A results database file.

    Parameters
    ----------
    path : path
        The SQLite file; created with its tables when missing, unless ``readonly``.
    readonly : bool
        Open an existing file read-only (SQLite ``mode=ro``), as reports do: nothing is
        created or changed, and a file without the tables of a results database is refused.
    timeout : float
        Seconds to wait for another process's lock before :class:`DatabaseBusy`.
    """

    def __init__(self, path, *, readonly: bool = False, timeout: float = 30.0):
        self.path = Path(path)
        self.readonly = readonly
        self.host = socket.gethostname()
        self.pid = os.getpid()
        #: This store's claims carry this id: unique even among stores of one process.
        self.claimer = f"{self.host}:{self.pid}:{uuid.uuid4().hex[:12]}"
        self.conn = self._open(timeout)

    @_sql
    def _open(self, timeout: float) -> sqlite3.Connection:
        if self.readonly:
            if not self.path.is_file():  # SQLite would say only "unable to open"
                raise FileNotFoundError(errno.ENOENT, "no such results database", str(self.path))
            uri = f"{self.path.resolve().as_uri()}?mode=ro"
            conn = sqlite3.connect(uri, uri=True, timeout=timeout, isolation_level=None)
            try:
                self._check_tables(conn)
            except BaseException:
                conn.close()
                raise
            return conn
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Autocommit: every transaction is opened explicitly, see _write.
        conn = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
        try:
            conn.executescript(_SCHEMA)
        except BaseException:
            conn.close()
            raise
        return conn

    def _check_tables(self, conn: sqlite3.Connection) -> None:
        for table, columns in _NEEDED.items():
            have = {r[1] for r in conn.execute(f"PRAGMA table_info({table})")}
            if not have:
                raise UavpathError(
                    f"{self.path} is not a uavpath results database: it has no table {table}"
                )
            missing = [c for c in columns if c not in have]
            if missing:
                raise UavpathError(
                    f"{self.path} is not a uavpath results database: its table {table} "
                    f"lacks {', '.join(missing)}"
                )

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @contextmanager
    def _write(self):
        """One write transaction, its lock taken at once (``BEGIN IMMEDIATE``): a read that
        decides what to write can then not be overtaken by another process between the two,
        and two writers never deadlock on upgrading their read locks."""
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            yield self.conn
            self.conn.execute("COMMIT")
        except BaseException:
            # SQLite may have rolled back itself (a full disk, say): then there is nothing
            # left to roll back, and trying would hide the error that matters
            if self.conn.in_transaction:
                self.conn.execute("ROLLBACK")
            raise

    # --- specs -------------------------------------------------------------------------
    @_sql
    def specs(self) -> list[str]:
        return [r[0] for r in self.conn.execute("SELECT spec_hash FROM meta ORDER BY created")]

    @_sql
    def register(self, spec_hash: str, spec: dict, labels: dict, grid, *, force: bool) -> None:
        """Record the spec and the grid it runs on (once, however many processes do it).

        Raises
        ------
        DatabaseMismatch
            The database holds another spec and ``force`` is false (its ``other`` attribute
            names that spec's hash).
        """
        buf = io.BytesIO()
        if grid is not None:
            if grid.terrain is not None:
                # the report draws on it; runs read the terrain again from its files
                grid = grid.replace(terrain=None, envelope=None, flight=None)
            grid.save(buf)
        with self._write():
            specs = self.specs()
            others = [h for h in specs if h != spec_hash]
            if others and not force:
                raise DatabaseMismatch(self.path, others[-1])
            if spec_hash in specs:
                return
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

    @_sql
    def meta(self, spec_hash: str) -> dict:
        row = self.conn.execute(
            "SELECT spec, labels, grid FROM meta WHERE spec_hash = ?", (spec_hash,)
        ).fetchone()
        if row is None:
            held = ", ".join(self.specs()) or "none"
            raise UavpathError(f"{self.path} has no spec {spec_hash} (it holds: {held})")
        where = f"{self.path}, spec {spec_hash}"
        return {
            "spec": _json(row[0], f"{where}: its column spec"),
            "labels": _json(row[1], f"{where}: its column labels"),
            "grid": row[2],
        }

    def grid(self, spec_hash: str):
        """The grid the spec ran on, read back with :meth:`Grid.load
        <uavpath.world.grid.Grid.load>`."""
        from ..world.grid import Grid

        blob = self.meta(spec_hash)["grid"]
        if not blob:
            raise UavpathError(f"{self.path} stores no grid for spec {spec_hash}")
        where = f"{self.path}, spec {spec_hash}"
        if not isinstance(blob, bytes):
            raise MapError(f"{where}: its grid is {type(blob).__name__}, not a saved grid")
        try:
            return Grid.load(io.BytesIO(blob))
        except MapError as e:
            raise MapError(f"{where}: {e}") from None
        except MemoryError:
            raise
        except Exception as e:  # any failure to decode the blob is a bad file
            # (Grid.load names the errors of a bad file; a damaged deflate stream, say, is
            # raised by zlib itself)
            raise MapError(f"{where}: cannot read grid data: {type(e).__name__}: {e}") from None

    # --- runs --------------------------------------------------------------------------
    @_sql
    def done(self, spec_hash: str) -> set[Key]:
        cur = self.conn.execute(
            "SELECT config_key, scenario, run FROM runs WHERE spec_hash = ?", (spec_hash,)
        )
        return {(a, b, int(c)) for a, b, c in cur}

    @_sql
    def add(self, row: dict) -> bool:
        """Insert one finished run and drop this store's claim on it, in one commit.

        Returns
        -------
        bool
            Whether the row is new: False when another process (which took over a claim it
            thought dead) stored the same run first. That row is kept; the run is
            deterministic, so the two are the same.
        """
        values = [row.get(k) for k in ROW_FIELDS]
        with self._write():
            cur = self.conn.execute(
                f"INSERT OR IGNORE INTO runs ({', '.join(ROW_FIELDS)}) "
                f"VALUES ({', '.join('?' * len(ROW_FIELDS))})",
                values,
            )
            self.conn.execute(
                "DELETE FROM claims WHERE spec_hash = ? AND config_key = ? AND scenario = ? "
                "AND run = ? AND claimer = ?",
                (row["spec_hash"], row["config_key"], row["scenario"], row["run"], self.claimer),
            )
        return cur.rowcount == 1

    @_sql
    def rows(self, spec_hash: str) -> list[dict]:
        cur = self.conn.execute(
            f"SELECT {', '.join(ROW_FIELDS)} FROM runs WHERE spec_hash = ? ORDER BY rowid",
            (spec_hash,),
        )
        return [dict(zip(ROW_FIELDS, r, strict=True)) for r in cur]

    # --- claims ------------------------------------------------------------------------
    def _stale(self, host: str, pid: int, heartbeat: float, now: float) -> bool:
        if host == self.host and not _alive(pid):
            return True
        return now - heartbeat > STALE_SECONDS

    @_sql
    def claim(
        self, spec_hash: str, wanted: Iterable[Key], limit: int
    ) -> tuple[list[Key], set[Key]]:
        """Claim up to ``limit`` of the runs ``wanted`` (in their order) for this store.

        A run is claimable when it is not finished and no live claimer holds it: claims of a
        process of this host that has died, and claims not refreshed for
        :data:`STALE_SECONDS`, are taken over.

        Returns
        -------
        (claimed, finished)
            The runs now claimed, and those of ``wanted`` seen finished on the way (the
            caller need not ask for them again).
        """
        now = time.time()
        claimed: list[Key] = []
        finished: set[Key] = set()
        with self._write():
            held = set()
            cur = self.conn.execute(
                "SELECT config_key, scenario, run, claimer, host, pid, heartbeat FROM claims "
                "WHERE spec_hash = ?",
                (spec_hash,),
            )
            for c, s, r, claimer, host, pid, beat in cur.fetchall():
                key = (c, s, int(r))
                if claimer != self.claimer and self._stale(host, pid, beat, now):
                    self.conn.execute(
                        "DELETE FROM claims WHERE spec_hash = ? AND config_key = ? "
                        "AND scenario = ? AND run = ?",
                        (spec_hash, *key),
                    )
                else:
                    held.add(key)
            for key in wanted:
                if len(claimed) >= limit:
                    break
                if key in held:
                    continue
                if self.conn.execute(
                    "SELECT 1 FROM runs WHERE spec_hash = ? AND config_key = ? AND scenario = ? "
                    "AND run = ?",
                    (spec_hash, *key),
                ).fetchone():
                    finished.add(key)
                    continue
                claimed.append(key)
            self.conn.executemany(
                "INSERT INTO claims VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [(spec_hash, *k, self.claimer, self.host, self.pid, now) for k in claimed],
            )
        return claimed, finished

    @_sql
    def heartbeat(self) -> None:
        """Mark this store's claims as still alive."""
        with self._write():
            self.conn.execute(
                "UPDATE claims SET heartbeat = ? WHERE claimer = ?", (time.time(), self.claimer)
            )

    @_sql
    def release(self) -> None:
        """Drop this store's claims (an interrupted run), so any process may take them."""
        with self._write():
            self.conn.execute("DELETE FROM claims WHERE claimer = ?", (self.claimer,))
