"""The snapshot database's schema: the migrations that make it, and the recognition of a file as
one this program wrote (:func:`recognise`) before anything can change it."""

from __future__ import annotations

import functools
import json
import re
import sqlite3
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np
import sqlite_utils

from sketchanim.core import snapshots as snap
from sketchanim.core.skeleton import N_CANONICAL

from .db_blobs import _is_int, _show, motion_digest, pack
from .db_errors import DatabaseContentError, SchemaTooNewError, UnrecognisedDatabaseError

# --------------------------------------------------------------------------- schema


def _migrate_1(db: sqlite_utils.Database) -> None:
    """The initial schema."""
    _execute_script(
        db,
        """
        CREATE TABLE settings (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        CREATE TABLE sources (
            id INTEGER PRIMARY KEY,
            path TEXT NOT NULL,
            abs_path TEXT,
            sha256 TEXT NOT NULL UNIQUE,
            format TEXT NOT NULL,
            size_bytes INTEGER,
            asf_path TEXT,
            asf_sha256 TEXT,
            mapping TEXT NOT NULL DEFAULT '{}',
            units TEXT,
            scale_to_m REAL,
            up_axis TEXT,
            fps REAL,
            licence TEXT,
            warnings TEXT NOT NULL DEFAULT '[]',
            imported_at TEXT NOT NULL
        );
        CREATE INDEX sources_path ON sources(path);
        CREATE TABLE clips (
            id INTEGER PRIMARY KEY,
            source_id INTEGER NOT NULL REFERENCES sources(id) ON DELETE CASCADE,
            name TEXT NOT NULL,
            n_frames INTEGER NOT NULL,
            fps REAL NOT NULL,
            duration REAL NOT NULL,
            library TEXT NOT NULL DEFAULT 'user' CHECK (library IN ('starter', 'user')),
            stature REAL NOT NULL,
            n_snapshots INTEGER NOT NULL,
            snapshot_mean_deg REAL,
            snapshot_max_deg REAL
        );
        CREATE INDEX clips_source ON clips(source_id);
        CREATE INDEX clips_library ON clips(library);
        CREATE TABLE clip_arrays (
            clip_id INTEGER NOT NULL REFERENCES clips(id) ON DELETE CASCADE,
            name TEXT NOT NULL,
            dtype TEXT NOT NULL,
            shape TEXT NOT NULL,
            data BLOB NOT NULL,
            PRIMARY KEY (clip_id, name)
        );
        CREATE TABLE snapshots (
            id INTEGER PRIMARY KEY,
            clip_id INTEGER NOT NULL REFERENCES clips(id) ON DELETE CASCADE,
            frame INTEGER NOT NULL,
            yaw REAL NOT NULL,
            pelvis_x REAL NOT NULL,
            pelvis_y REAL NOT NULL,
            pelvis_z REAL NOT NULL,
            positions BLOB NOT NULL
        );
        CREATE UNIQUE INDEX snapshots_clip_frame ON snapshots(clip_id, frame);
        """
    )
    db["settings"].insert_all(
        [
            {"key": "snapshot_mean_deg", "value": json.dumps(snap.DEFAULT_MEAN_DEG)},
            {"key": "snapshot_max_deg", "value": json.dumps(snap.DEFAULT_MAX_DEG)},
        ]
    )


def _execute_script(db: sqlite_utils.Database, script: str) -> None:
    # Not ``executescript``: it COMMITs first, which would split a migration's transaction.
    for statement in script.split(";"):
        if statement.strip():
            db.execute(statement)


def _migrate_2(db: sqlite_utils.Database) -> None:
    """Per-clip packed snapshot blobs (fast bulk load), filled from the per-row table."""
    db.execute(
        """
        CREATE TABLE clip_snapshots (
            clip_id INTEGER PRIMARY KEY REFERENCES clips(id) ON DELETE CASCADE,
            n INTEGER NOT NULL,
            frames BLOB NOT NULL,
            positions BLOB NOT NULL,
            yaw BLOB NOT NULL,
            pelvis BLOB NOT NULL
        )
        """
    )
    for (clip_id,) in db.execute("SELECT id FROM clips ORDER BY id").fetchall():
        rows = db.execute(
            "SELECT frame, yaw, pelvis_x, pelvis_y, pelvis_z, positions FROM snapshots WHERE clip_id = ? ORDER BY frame",
            [clip_id],
        ).fetchall()
        frames = np.array([r[0] for r in rows], dtype=np.int32)
        yaw = np.array([r[1] for r in rows], dtype=np.float32)
        pelvis = np.array([r[2:5] for r in rows], dtype=np.float32).reshape(-1, 3)
        pos = np.frombuffer(b"".join(r[5] for r in rows), dtype="<f4").reshape(-1, N_CANONICAL, 3)
        _write_packed(db, clip_id, frames, pos, yaw, pelvis)


def _migrate_3(db: sqlite_utils.Database) -> None:
    """``clips.motion_sha256``: each clip's stored motion bound to what was imported.

    Clips already stored get the hash of their arrays as they are now (this runs only on an
    explicit import into the file, after its schema was recognised).
    """
    db.execute("ALTER TABLE clips ADD COLUMN motion_sha256 TEXT")
    for (clip_id,) in db.execute("SELECT id FROM clips ORDER BY id").fetchall():
        rows = db.execute(
            "SELECT name, dtype, shape, data FROM clip_arrays WHERE clip_id = ? ORDER BY name", [clip_id]
        ).fetchall()
        db.execute("UPDATE clips SET motion_sha256 = ? WHERE id = ?", [motion_digest(rows), clip_id])


MIGRATIONS: list[Callable[[sqlite_utils.Database], None]] = [_migrate_1, _migrate_2, _migrate_3]
"""``MIGRATIONS[i]`` takes a database from schema version ``i`` to ``i + 1``; only append."""
SCHEMA_VERSION = len(MIGRATIONS)


def _write_packed(db: sqlite_utils.Database, clip_id: int, frames, positions, yaw, pelvis) -> None:
    db.execute(
        "INSERT OR REPLACE INTO clip_snapshots (clip_id, n, frames, positions, yaw, pelvis) VALUES (?, ?, ?, ?, ?, ?)",
        [
            int(clip_id),
            int(len(frames)),
            pack(frames, np.int32)[2],
            pack(positions, np.float32)[2],
            pack(yaw, np.float32)[2],
            pack(pelvis, np.float32)[2],
        ],
    )


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


# --------------------------------------------------------------------------- recognising a file

_SCHEMA_VERSION_SQL = "CREATE TABLE schema_version (version INTEGER PRIMARY KEY, applied_at TEXT NOT NULL)"
_SQLITE_HEADER = b"SQLite format 3\x00"
# Objects SQLite itself may add to a file this program wrote: ANALYZE's statistics tables.
# (sqlite_autoindex_* come with the tables' UNIQUE/PRIMARY KEY constraints and are part of the
# expected schema; sqlite_sequence would need an AUTOINCREMENT table, which this schema has not.)
_SQLITE_OWN = {
    ("table", "sqlite_stat1"): ("sqlite_stat1", "CREATE TABLE sqlite_stat1(tbl,idx,stat)"),
    ("table", "sqlite_stat4"): ("sqlite_stat4", "CREATE TABLE sqlite_stat4(tbl,idx,neq,nlt,ndlt,sample)"),
}


def _norm_sql(sql) -> str | None:
    """A schema statement with whitespace runs collapsed and none beside ``( ) ,``.

    Only SQLite's own whitespace (space, tab, newline, form feed, carriage return) is folded:
    Python's ``\\s`` also matches U+00A0 and other Unicode spaces, which SQLite reads as part of
    a name, so a statement equal after a Unicode-aware fold can declare another table."""
    if sql is None:
        return None
    text = re.sub(r"[ \t\n\f\r]+", " ", str(sql)).strip(" ")
    return re.sub(r" ?([(),]) ?", r"\1", text)


def _schema_of(conn: sqlite3.Connection) -> dict[tuple[str, str], tuple[str, str | None]]:
    """``(type, name) -> (tbl_name, normalised sql)`` of every object in ``sqlite_master``."""
    rows = conn.execute("SELECT type, name, tbl_name, sql FROM sqlite_master").fetchall()
    return {(str(t), str(n)): (str(tb), _norm_sql(q)) for t, n, tb, q in rows}


@functools.lru_cache(maxsize=None)
def expected_schema(version: int) -> dict[tuple[str, str], tuple[str, str | None]]:
    """The schema (as :func:`_schema_of` gives it) that :data:`MIGRATIONS` produce at ``version``,
    built once per version in an in-memory database."""
    conn = sqlite3.connect(":memory:")
    try:
        db = sqlite_utils.Database(conn, recursive_triggers=False, execute_plugins=False)
        db.execute(_SCHEMA_VERSION_SQL)
        for migration in MIGRATIONS[:version]:
            migration(db)
        return _schema_of(conn)
    finally:
        conn.close()


def _describe(key: tuple[str, str], tbl: str) -> str:
    kind, name = key
    return f"{kind} {name!r}" + (f" on {tbl}" if kind in ("trigger", "index") and tbl != name else "")


def _schema_problems(actual: dict, expected: dict) -> list[str]:
    """What differs between two schemas, worded for the refusal (empty when they agree)."""
    foreign_tables = {k[1] for k in actual if k[0] == "table" and k not in expected}
    foreign, differs, missing = [], [], []
    for key, (tbl, sql) in sorted(actual.items()):
        if key in expected:
            if expected[key] != (tbl, sql):
                differs.append(_describe(key, tbl))
        elif _SQLITE_OWN.get(key, (None, None)) == (tbl, sql):
            continue
        elif key[1].startswith("sqlite_autoindex_") and tbl in foreign_tables:
            continue  # comes with a foreign table, which is named already
        else:
            foreign.append(_describe(key, tbl))
    missing = [_describe(key, tbl) for key, (tbl, _) in sorted(expected.items()) if key not in actual]
    parts = []
    if foreign:
        parts.append(f"it holds objects sketchanim did not create ({', '.join(foreign)})")
    if differs:
        parts.append(f"defined otherwise than sketchanim defines them: {', '.join(differs)}")
    if missing:
        parts.append(f"missing: {', '.join(missing)}")
    return parts


def recognise(conn: sqlite3.Connection, path: Path) -> int:
    """The schema version of the database behind ``conn``, once it is recognised as this
    program's; reads only (``sqlite_master`` and ``schema_version``).

    Returns 0 for an empty database (no objects at all).

    Raises
    ------
    UnrecognisedDatabaseError
        Its schema is not exactly the one :data:`MIGRATIONS` produce for its version; the
        message names every foreign, redefined and missing object.
    SchemaTooNewError
        Its version is newer than this program's (its schema is not compared then).
    """
    try:
        actual = _schema_of(conn)
        if not actual:
            return 0
        latest = expected_schema(SCHEMA_VERSION)
        key = ("table", "schema_version")
        versions = None
        if actual.get(key) == latest[key]:
            versions = [r[0] for r in conn.execute("SELECT version FROM schema_version").fetchall()]
    except RecursionError:  # a schema statement nested past the parser's stack
        raise UnrecognisedDatabaseError(f"{path}: not a sketchanim database (its schema cannot be read)") from None
    if versions is None:
        parts = [part for part in _schema_problems(actual, latest) if not part.startswith("missing")]
        raise UnrecognisedDatabaseError(
            f"{path}: not a sketchanim database (no schema_version table)" + (": " + "; ".join(parts) if parts else "")
        )
    if not versions or not all(_is_int(v) for v in versions):
        raise UnrecognisedDatabaseError(
            f"{path}: not a sketchanim database: table schema_version holds {_show(sorted(map(str, versions)))}, "
            "not the versions of its migrations"
        )
    version = max(versions)
    if version > SCHEMA_VERSION:
        raise SchemaTooNewError(
            f"{path}: database schema version {version} is newer than this sketchanim "
            f"understands (version {SCHEMA_VERSION}); upgrade sketchanim to open it"
        )
    if sorted(versions) != list(range(1, version + 1)):
        raise UnrecognisedDatabaseError(
            f"{path}: not a sketchanim database: table schema_version holds versions {_show(sorted(versions))}, "
            f"not 1 to {version}"
        )
    parts = _schema_problems(actual, expected_schema(version))
    if parts:
        raise UnrecognisedDatabaseError(f"{path}: not a sketchanim database (schema version {version}): " + "; ".join(parts))
    return version


def _connect(path: Path, query: str | None, timeout: float) -> sqlite3.Connection:
    """A connection with ``trusted_schema`` off before anything reads the schema: read-write
    (``query`` None) or through a URI (``mode=ro``, ``immutable=1``)."""
    if query is None:
        conn = sqlite3.connect(str(path), timeout=timeout)
    else:
        conn = sqlite3.connect(f"{path.resolve().as_uri()}?{query}", uri=True, timeout=timeout)
    try:
        # No function with side effects and no virtual table may run from a view or trigger
        # stored in the file (none is expected: this is defence in depth behind recognise()).
        conn.execute("PRAGMA trusted_schema = OFF")
    except BaseException:
        conn.close()
        raise
    conn.text_factory = _strict_text(path)
    return conn


def _strict_text(path: Path):
    """sqlite3 ``text_factory``: UTF-8 text, or a :class:`DatabaseContentError` naming the file
    (sqlite3's own decoding error names neither the file nor the value, and escapes as a bare
    ``OperationalError``)."""
    def decode(data: bytes) -> str:
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DatabaseContentError(f"{path}: a text value is not UTF-8 (byte {exc.start} of "
                                       f"{_show(data[:40])}): not written by this program") from None

    return decode
