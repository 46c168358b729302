"""The snapshot database: one SQLite file (WAL mode) holding imported clips and their snapshots.

Tables
------
``sources``
    One row per imported file: the path as imported, the sha256 of its content (for ASF/AMC,
    of the AMC, with the ASF's path and sha256 beside it), format, skeleton mapping (JSON),
    units, scale to metres, up axis, frame rate, licence note, warnings (JSON), import time.
``clips``
    One row per take: source, name, frames, fps, duration, ``library`` (``"starter"`` for
    the bundled library, ``"user"`` for imports), stature (metres) and snapshot count.
``clip_arrays``
    Full-rate canonical motion per clip as raw little-endian blobs with their ``dtype`` and
    ``shape`` stored beside them: ``positions`` float32 [F, 18, 3] (world, metres, Y up),
    ``rotations`` float32 [F, 18, 4] (canonical local rotations, w x y z), ``root`` float32
    [F, 3] and ``offsets`` float32 [18, 3].
``snapshots``
    One row per snapshot: clip, frame, positions in the normalised body frame (float32 [18, 3]
    blob), the yaw removed (radians) and the pelvis's world position (metres).
``clip_snapshots``
    The same snapshots packed per clip (one blob of each array), so that
    :meth:`Database.load_snapshots` is a few thousand ``bytes`` joins, not 200k row decodes.
    Written in the same transaction as ``snapshots``; derived data.
``settings``
    Key -> JSON value: the snapshot thresholds ``snapshot_mean_deg`` and ``snapshot_max_deg``.
``schema_version``
    One row per migration applied; the current version is the largest.

Migrations are the functions of :data:`MIGRATIONS`, ``MIGRATIONS[i]`` taking a database from
version ``i`` to ``i + 1``; opening an older database runs the missing ones (each in its own
transaction), and a database newer than this code is refused with :class:`SchemaTooNewError`.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np
import sqlite_utils

from sketchanim.core import snapshots as snap
from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import N_CANONICAL, Motion, canonical_skeleton

APP_NAME = "sketchanim"
DB_FILENAME = "library.sqlite"
LIBRARIES = ("starter", "user")


class DatabaseError(Exception):
    """A database that cannot be used; the message names the file."""


class DatabaseNotFoundError(DatabaseError, FileNotFoundError):
    """No database file where one was expected (and ``create=False``)."""


class SchemaTooNewError(DatabaseError):
    """The file was written by a newer sketchanim than this one."""


class AlreadyPresentError(DatabaseError):
    """A source with this content hash is already in the database."""


class DatabaseLockedError(DatabaseError):
    """Another process held the database's write lock for longer than the busy timeout; the
    message names the file and what was not done (nothing of it was written)."""


#: Seconds a write waits for another process's write lock (SQLite's busy timeout).
BUSY_TIMEOUT_S = 30.0


def _is_busy(exc: BaseException) -> bool:
    """SQLITE_BUSY / SQLITE_LOCKED (any extended code), e.g. "database is locked"."""
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None:
        return code & 0xFF in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED)
    return "locked" in str(exc) or "busy" in str(exc)


def default_path() -> Path:
    """``$SKETCHANIM_DB`` if set, else ``<data dir>/library.sqlite`` (:func:`paths.data_dir`)."""
    env = os.environ.get("SKETCHANIM_DB")
    if env:
        return Path(env)
    from .paths import data_dir

    return data_dir() / DB_FILENAME


# --------------------------------------------------------------------------- blobs


def pack(a: np.ndarray, dtype=np.float32) -> tuple[str, str, bytes]:
    """``(dtype, shape JSON, bytes)`` of ``a`` as little-endian ``dtype``."""
    arr = np.ascontiguousarray(np.asarray(a).astype(np.dtype(dtype).newbyteorder("<"), copy=False))
    return arr.dtype.str, json.dumps(list(arr.shape)), arr.tobytes()


def unpack(dtype: str, shape: str, data: bytes) -> np.ndarray:
    """Inverse of :func:`pack` (a read-only array over ``data``)."""
    return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(json.loads(shape))


# --------------------------------------------------------------------------- prepared clips


@dataclass(frozen=True, eq=False)
class PreparedClip:
    """A clip ready to be written: every array already packed (picklable, made in a worker).

    Attributes
    ----------
    source : dict
        Column values of the ``sources`` row (without ``id`` and ``imported_at``).
    clip : dict
        Column values of the ``clips`` row (without ``id`` and ``source_id``).
    arrays : dict
        ``name -> (dtype, shape JSON, bytes)`` for ``clip_arrays``.
    snap_frames : int32 array [S]
    snap_positions : float32 array [S, 18, 3]
        Body-frame positions (pelvis at the origin, facing +Z, height 1).
    snap_yaw : float32 array [S]
    snap_pelvis : float32 array [S, 3]
    """

    source: dict
    clip: dict
    arrays: dict
    snap_frames: np.ndarray
    snap_positions: np.ndarray
    snap_yaw: np.ndarray
    snap_pelvis: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.clip["n_frames"])

    @property
    def n_snapshots(self) -> int:
        return int(self.snap_frames.shape[0])


def compute_snapshots(
    positions: np.ndarray, rotations: np.ndarray | None, height: float, mean_deg: float, max_deg: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(frames int32 [S], body float32 [S,18,3], yaw float32 [S], pelvis float32 [S,3])``."""
    frames = snap.select_frames(rotations=rotations, positions=positions, mean_deg=mean_deg, max_deg=max_deg)
    body, yaw, pelvis = snap.normalise(positions, frames, height)
    return frames.astype(np.int32), body, yaw, pelvis


def prepare_clip(
    clip: CanonicalClip,
    *,
    sha256: str,
    path: str | None = None,
    name: str | None = None,
    library: str = "user",
    size_bytes: int | None = None,
    asf_path: str | None = None,
    asf_sha256: str | None = None,
    licence: str | None = None,
    mean_deg: float = snap.DEFAULT_MEAN_DEG,
    max_deg: float = snap.DEFAULT_MAX_DEG,
) -> PreparedClip:
    """Snapshots, stature and packed arrays of ``clip`` (pure numpy; no database needed)."""
    if library not in LIBRARIES:
        raise ValueError(f"library must be one of {LIBRARIES}, got {library!r}")
    path = clip.source if path is None else str(path)
    motion = clip.motion
    if motion is not None and motion.skeleton.n_joints != N_CANONICAL:
        raise ValueError(f"{path}: clip motion is not on the canonical skeleton")
    try:
        height = snap.stature(offsets=motion.skeleton.offsets if motion is not None else None, positions=clip.positions)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    rotations = motion.rotations if motion is not None else None
    frames, body, yaw, pelvis = compute_snapshots(clip.positions, rotations, height, mean_deg, max_deg)
    arrays = {"positions": pack(clip.positions)}
    if motion is not None:
        arrays["rotations"] = pack(motion.rotations)
        arrays["root"] = pack(motion.root_positions)
        arrays["offsets"] = pack(motion.skeleton.offsets)
    source = {
        "path": path,
        "abs_path": os.path.abspath(path),
        "sha256": sha256,
        "format": clip.kind,
        "size_bytes": size_bytes,
        "asf_path": asf_path,
        "asf_sha256": asf_sha256,
        "mapping": json.dumps(dict(clip.mapping)),
        "units": clip.units,
        "scale_to_m": float(clip.scale_to_m),
        "up_axis": clip.up_axis,
        "fps": clip.fps,
        "licence": licence,
        "warnings": json.dumps(list(clip.warnings)),
    }
    row = {
        "name": name if name is not None else Path(path).stem,
        "n_frames": clip.n_frames,
        "fps": clip.fps,
        "duration": clip.duration,
        "library": library,
        "stature": height,
        "n_snapshots": int(frames.shape[0]),
        "snapshot_mean_deg": float(mean_deg),
        "snapshot_max_deg": float(max_deg),
    }
    return PreparedClip(source, row, arrays, frames, body, yaw, pelvis)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class SnapshotArrays:
    """Every snapshot of a database, as contiguous arrays (row ``i`` is one snapshot).

    Attributes
    ----------
    positions : float32 array [N, 18, 3]
        Body-frame joint positions: pelvis at the origin, facing +Z, height 1 (divided by the
        clip's stature), canonical joint order.
    clip_ids : int32 array [N]
        ``clips.id`` of each snapshot (non-decreasing).
    frames : int32 array [N]
        0-based frame in the source file (its own frame rate).
    yaw : float32 array [N]
        Heading removed (radians about +Y): world = ``R_y(yaw) @ p * stature + pelvis``.
    pelvis : float32 array [N, 3]
        World pelvis position (metres).
    """

    positions: np.ndarray
    clip_ids: np.ndarray
    frames: np.ndarray
    yaw: np.ndarray
    pelvis: np.ndarray

    def __len__(self) -> int:
        return int(self.clip_ids.shape[0])


@dataclass(frozen=True)
class ClipInfo:
    """One row of :meth:`Database.clips`."""

    id: int
    source_id: int
    source: str
    sha256: str
    format: str
    name: str
    n_frames: int
    fps: float
    duration: float
    library: str
    stature: float
    n_snapshots: int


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


MIGRATIONS: list[Callable[[sqlite_utils.Database], None]] = [_migrate_1, _migrate_2]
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


# --------------------------------------------------------------------------- the database


class Database:
    """The snapshot store. Open with :meth:`open`; use as a context manager to close it.

    One connection, used from one thread. Every write method is one transaction, so a process
    killed mid-import leaves the database as it was after the last committed file.
    """

    def __init__(self, path: Path, db: sqlite_utils.Database, timeout: float = BUSY_TIMEOUT_S):
        self.path = Path(path)
        self.db = db
        self.timeout = float(timeout)

    # ------------------------------------------------------------------ opening

    @classmethod
    def open(cls, path: str | os.PathLike | None = None, *, create: bool = True, max_version: int | None = None,
             timeout: float = BUSY_TIMEOUT_S) -> "Database":
        """Open (and migrate) the database at ``path`` (default: :func:`default_path`).

        Parameters
        ----------
        create : bool
            Create the file (and its folder) when missing; otherwise raise
            :class:`DatabaseNotFoundError`.
        max_version : int, optional
            Migrate only up to this schema version (for tests of migrations).
        timeout : float
            Seconds every write (and the migration at opening) waits for another process's
            write lock before it fails with :class:`DatabaseLockedError`.

        Raises
        ------
        DatabaseError
            The file is not a sketchanim database (or not SQLite at all).
        SchemaTooNewError
            It was written by a newer sketchanim.
        DatabaseLockedError
            A migration (or switching a new file to WAL) needed the write lock, and another
            process held it for ``timeout`` seconds.
        """
        path = Path(default_path() if path is None else path)
        if not path.exists():
            if not create:
                raise DatabaseNotFoundError(f"{path}: no database here (import motion first: sketchanim import PATH)")
            path.parent.mkdir(parents=True, exist_ok=True)
        elif path.is_dir():
            raise DatabaseError(f"{path}: is a folder, not a database file")
        try:
            conn = sqlite3.connect(str(path), timeout=timeout)
            db = sqlite_utils.Database(conn)
            db.execute("PRAGMA foreign_keys = ON")
            db.enable_wal()
            # WAL + NORMAL: a killed process never corrupts the file and loses at most the
            # transaction in flight (only an OS crash can lose recent commits).
            db.execute("PRAGMA synchronous = NORMAL")
            self = cls(path, db, timeout)
            self._migrate(SCHEMA_VERSION if max_version is None else max_version)
        except sqlite3.DatabaseError as exc:
            if _is_busy(exc):
                conn.close()
                raise DatabaseLockedError(
                    f"{path}: locked by another process (database is locked: no write lock within "
                    f"{timeout:g} s); it was not opened (its schema could not be checked or upgraded)"
                ) from exc
            if path.exists() and not (os.access(path, os.W_OK) and os.access(path.parent, os.W_OK)):
                # A read-only file or folder (e.g. a library on a read-only share): open for
                # reading; every write then fails with a DatabaseError naming the file.
                return cls._open_read_only(path, exc, timeout)
            raise DatabaseError(f"{path}: not a usable sketchanim database ({exc})") from exc
        return self

    @classmethod
    def _open_read_only(cls, path: Path, first: Exception, timeout: float = BUSY_TIMEOUT_S) -> "Database":
        # mode=ro still needs to create the WAL index next to the file; immutable=1 does not
        # (nothing else can be writing where nobody may write).
        for query in ("mode=ro", "immutable=1"):
            try:
                conn = sqlite3.connect(f"{path.resolve().as_uri()}?{query}", uri=True)
                self = cls(path, sqlite_utils.Database(conn), timeout)
                version = self.schema_version
            except sqlite3.DatabaseError:
                continue
            if version > SCHEMA_VERSION:
                self.close()
                raise SchemaTooNewError(
                    f"{path}: database schema version {version} is newer than this sketchanim "
                    f"understands (version {SCHEMA_VERSION}); upgrade sketchanim to open it"
                )
            if version < SCHEMA_VERSION:
                self.close()
                raise DatabaseError(f"{path}: read-only, and its schema (version {version}) needs an upgrade")
            return self
        raise DatabaseError(f"{path}: not a usable sketchanim database ({first})") from first

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> "Database":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        if not self.db["schema_version"].exists():
            return 0
        v = self.db.execute("SELECT MAX(version) FROM schema_version").fetchone()[0]
        return int(v or 0)

    def _migrate(self, target: int) -> None:
        current = self.schema_version
        if current > SCHEMA_VERSION:
            raise SchemaTooNewError(
                f"{self.path}: database schema version {current} is newer than this sketchanim "
                f"understands (version {SCHEMA_VERSION}); upgrade sketchanim to open it"
            )
        if current == 0 and self.db.table_names():
            raise DatabaseError(f"{self.path}: an SQLite file, but not a sketchanim database (no schema_version table)")
        conn = self.db.conn
        while current < target:
            # IMMEDIATE: two processes opening a new file at once do not both migrate it.
            conn.execute("BEGIN IMMEDIATE")
            try:
                if not self.db["schema_version"].exists():
                    self.db.execute("CREATE TABLE schema_version (version INTEGER PRIMARY KEY, applied_at TEXT NOT NULL)")
                current = self.schema_version
                if current < target:
                    MIGRATIONS[current](self.db)
                    current += 1
                    self.db.execute("INSERT INTO schema_version (version, applied_at) VALUES (?, ?)", [current, _now()])
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise

    # ------------------------------------------------------------------ settings

    def settings(self) -> dict:
        """All settings, ``key -> value`` (JSON-decoded)."""
        return {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM settings").fetchall()}

    def set_setting(self, key: str, value) -> None:
        with self._write_transaction(f"setting {key!r} was not changed"):
            self.db["settings"].upsert({"key": key, "value": json.dumps(value)}, pk="key")

    def snapshot_thresholds(self) -> tuple[float, float]:
        """``(mean_deg, max_deg)`` used for new imports."""
        s = self.settings()
        return float(s.get("snapshot_mean_deg", snap.DEFAULT_MEAN_DEG)), float(s.get("snapshot_max_deg", snap.DEFAULT_MAX_DEG))

    def set_snapshot_thresholds(self, mean_deg: float, max_deg: float, *, rebuild: bool = True) -> int:
        """Store new thresholds and (by default) recompute every clip's snapshots with them.

        Returns the new total number of snapshots. One transaction (``BEGIN IMMEDIATE``).

        Raises
        ------
        DatabaseLockedError
            Another process held the write lock for the busy timeout: nothing changed.
        """
        if not (mean_deg > 0 and max_deg > 0):
            raise ValueError(f"thresholds must be positive, got mean {mean_deg}, max {max_deg}")
        with self._write_transaction("the snapshot thresholds were not changed and no snapshot was rebuilt"):
            self.set_setting("snapshot_mean_deg", float(mean_deg))
            self.set_setting("snapshot_max_deg", float(max_deg))
            if rebuild:
                for (clip_id,) in self.db.execute("SELECT id FROM clips ORDER BY id").fetchall():
                    arrays = self._arrays(clip_id)
                    height = self.db.execute("SELECT stature FROM clips WHERE id = ?", [clip_id]).fetchone()[0]
                    frames, body, yaw, pelvis = compute_snapshots(
                        arrays["positions"], arrays.get("rotations"), height, mean_deg, max_deg
                    )
                    self.db.execute("DELETE FROM snapshots WHERE clip_id = ?", [clip_id])
                    self._write_snapshots(clip_id, frames, body, yaw, pelvis)
                    self.db.execute(
                        "UPDATE clips SET n_snapshots = ?, snapshot_mean_deg = ?, snapshot_max_deg = ? WHERE id = ?",
                        [len(frames), float(mean_deg), float(max_deg), clip_id],
                    )
        return self.count("snapshots")

    # ------------------------------------------------------------------ writing

    def has_source(self, sha256: str) -> bool:
        return self.db.execute("SELECT 1 FROM sources WHERE sha256 = ?", [sha256]).fetchone() is not None

    def source_hashes(self) -> set[str]:
        """sha256 of every imported source."""
        return {r[0] for r in self.db.execute("SELECT sha256 FROM sources").fetchall()}

    def add_prepared(self, prepared: PreparedClip) -> int:
        """Write one prepared clip (source, clip, arrays, snapshots) in one transaction.

        Returns the new clip id; raises :class:`AlreadyPresentError` when a source with the
        same sha256 is already stored (nothing is written then).
        """
        sha = prepared.source["sha256"]
        # disk full, read-only, locked past the timeout: a DatabaseError (DatabaseLockedError)
        with self._write_transaction("the database is as it was before this file"):
            if self.has_source(sha):
                raise AlreadyPresentError(f"{prepared.source['path']}: already imported (sha256 {sha[:12]}...)")
            source_id = self.db["sources"].insert(dict(prepared.source, imported_at=_now())).last_pk
            clip_id = self.db["clips"].insert(dict(prepared.clip, source_id=source_id)).last_pk
            self.db["clip_arrays"].insert_all(
                {"clip_id": clip_id, "name": k, "dtype": d, "shape": s, "data": b} for k, (d, s, b) in prepared.arrays.items()
            )
            self._write_snapshots(
                clip_id, prepared.snap_frames, prepared.snap_positions, prepared.snap_yaw, prepared.snap_pelvis
            )
        return int(clip_id)

    @contextlib.contextmanager
    def _write_transaction(self, not_done: str):
        """``BEGIN IMMEDIATE`` ... ``COMMIT``: the write lock is taken first, waiting up to the
        busy timeout for another process's transaction. (A deferred ``BEGIN`` that reads first
        and then writes fails at once with "database is locked" while another process holds the
        lock, or as soon as that process commits: SQLite cannot wait there without risking a
        deadlock, and the reader's snapshot is stale.) Every write method goes through here.

        SQLite's operational errors become a :class:`DatabaseError` naming the file and
        ``not_done`` (what the rolled-back transaction did not do): :class:`DatabaseLockedError`
        for a lock held past the timeout, plain :class:`DatabaseError` for disk full, read-only
        and the like.
        """
        conn = self.db.conn
        if conn.in_transaction:  # nested in a caller's transaction: a savepoint (the caller maps errors)
            with self.db.atomic():
                yield
            return
        try:
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise
            try:
                conn.execute("COMMIT")
            except BaseException:  # e.g. disk full while committing
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise
        except sqlite3.OperationalError as exc:
            raise self._write_error(exc, not_done) from exc

    def _write_error(self, exc: sqlite3.OperationalError, not_done: str) -> DatabaseError:
        if _is_busy(exc):
            return DatabaseLockedError(
                f"{self.path}: locked by another process (database is locked: no write lock within "
                f"{self.timeout:g} s); {not_done}"
            )
        return DatabaseError(f"{self.path}: cannot write ({exc}); {not_done}")

    def add_clip(self, clip: CanonicalClip, *, sha256: str, **kwargs) -> int:
        """Prepare (see :func:`prepare_clip`, with this database's thresholds) and write ``clip``."""
        mean_deg, max_deg = self.snapshot_thresholds()
        kwargs.setdefault("mean_deg", mean_deg)
        kwargs.setdefault("max_deg", max_deg)
        return self.add_prepared(prepare_clip(clip, sha256=sha256, **kwargs))

    def _write_snapshots(self, clip_id: int, frames, body, yaw, pelvis) -> None:
        body = np.ascontiguousarray(body, dtype="<f4")
        pel = np.asarray(pelvis, dtype=np.float64)
        self.db.conn.executemany(
            "INSERT INTO snapshots (clip_id, frame, yaw, pelvis_x, pelvis_y, pelvis_z, positions) VALUES (?, ?, ?, ?, ?, ?, ?)",
            (
                (int(clip_id), int(f), float(y), float(p[0]), float(p[1]), float(p[2]), b.tobytes())
                for f, y, p, b in zip(frames, yaw, pel, body)
            ),
        )
        _write_packed(self.db, clip_id, frames, body, yaw, pelvis)

    def remove_source(self, source_id: int) -> None:
        """Delete a source with its clips, arrays and snapshots (one transaction).

        Raises :class:`DatabaseLockedError` (nothing deleted) when another process holds the
        write lock past the busy timeout."""
        with self._write_transaction(f"source {int(source_id)} was not removed"):
            self.db.execute("DELETE FROM sources WHERE id = ?", [int(source_id)])

    def remove_library(self, library: str) -> int:
        """Delete every source whose clips are all in ``library`` (e.g. to reinstall the starter
        library after its sampler changed); returns how many sources went. One transaction.

        Raises :class:`DatabaseLockedError` (nothing deleted) when another process holds the
        write lock past the busy timeout."""
        if library not in LIBRARIES:
            raise ValueError(f"library must be one of {LIBRARIES}, got {library!r}")
        with self._write_transaction(f"the {library!r} library was not removed"):
            ids = [
                r[0]
                for r in self.db.execute(
                    "SELECT source_id FROM clips GROUP BY source_id HAVING SUM(library != ?) = 0", [library]
                ).fetchall()
            ]
            self.db.conn.executemany("DELETE FROM sources WHERE id = ?", [(i,) for i in ids])
        return len(ids)

    # ------------------------------------------------------------------ reading

    def count(self, table: str) -> int:
        if table not in ("sources", "clips", "snapshots", "clip_arrays", "clip_snapshots"):
            raise ValueError(f"unknown table {table!r}")
        return int(self.db.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])

    def load_snapshots(self, library: str | None = None) -> SnapshotArrays:
        """All snapshots (optionally of one ``library``) as contiguous arrays, in clip order.

        No per-snapshot Python work: one row per clip, whose packed blobs are joined and viewed
        with ``np.frombuffer``.
        """
        sql = "SELECT cs.clip_id, cs.n, cs.frames, cs.positions, cs.yaw, cs.pelvis FROM clip_snapshots cs"
        params: list = []
        if library is not None:
            sql += " JOIN clips c ON c.id = cs.clip_id WHERE c.library = ?"
            params.append(library)
        rows = self.db.execute(sql + " ORDER BY cs.clip_id", params).fetchall()
        ids = np.fromiter((r[0] for r in rows), dtype=np.int32, count=len(rows))
        counts = np.fromiter((r[1] for r in rows), dtype=np.int64, count=len(rows))

        def cat(i: int, dtype: str, tail: tuple) -> np.ndarray:
            return np.frombuffer(b"".join(r[i] for r in rows), dtype=dtype).reshape((-1,) + tail)

        return SnapshotArrays(
            positions=cat(3, "<f4", (N_CANONICAL, 3)),
            clip_ids=np.repeat(ids, counts),
            frames=cat(2, "<i4", ()),
            yaw=cat(4, "<f4", ()),
            pelvis=cat(5, "<f4", (3,)),
        )

    _CLIP_SQL = (
        "SELECT c.id, c.source_id, s.path, s.sha256, s.format, c.name, c.n_frames, c.fps, c.duration, "
        "c.library, c.stature, c.n_snapshots FROM clips c JOIN sources s ON s.id = c.source_id"
    )

    def clips(self, library: str | None = None) -> list[ClipInfo]:
        """Every clip (optionally of one ``library``), by id."""
        sql, params = self._CLIP_SQL, []
        if library is not None:
            sql += " WHERE c.library = ?"
            params.append(library)
        return [ClipInfo(*r) for r in self.db.execute(sql + " ORDER BY c.id", params).fetchall()]

    def clip(self, clip_id: int) -> ClipInfo:
        """One clip's row (KeyError naming it when absent)."""
        r = self.db.execute(self._CLIP_SQL + " WHERE c.id = ?", [int(clip_id)]).fetchone()
        if r is None:
            raise KeyError(f"{self.path}: no clip with id {clip_id}")
        return ClipInfo(*r)

    def clip_by_source(self, path: str) -> ClipInfo:
        """The clip imported from ``path`` (the path as imported; KeyError when absent)."""
        r = self.db.execute(self._CLIP_SQL + " WHERE s.path = ? ORDER BY c.id LIMIT 1", [str(path)]).fetchone()
        if r is None:
            raise KeyError(f"{self.path}: no clip imported from {path!r}")
        return ClipInfo(*r)

    def _arrays(self, clip_id: int, names: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        sql = "SELECT name, dtype, shape, data FROM clip_arrays WHERE clip_id = ?"
        rows = self.db.execute(sql, [int(clip_id)]).fetchall()
        if not rows:
            raise KeyError(f"{self.path}: no clip with id {clip_id}")
        return {n: unpack(d, s, b) for n, d, s, b in rows if names is None or n in names}

    def clip_positions(self, clip_id: int) -> np.ndarray:
        """World positions ``float32 [F, 18, 3]`` (metres, Y up) of every frame of a clip."""
        return self._arrays(clip_id, ("positions",))["positions"]

    def clip_motion(self, clip_id: int) -> CanonicalClip:
        """A stored clip back as a :class:`CanonicalClip` (float64; ``motion`` when stored).

        ``motion`` is the canonical Motion (rotations, root, this clip's offsets); its forward
        kinematics reproduces ``positions`` up to float32 rounding.
        """
        info = self.clip(clip_id)
        a = self._arrays(clip_id)
        src = self.db.execute(
            "SELECT mapping, units, scale_to_m, up_axis, warnings FROM sources WHERE id = ?", [info.source_id]
        ).fetchone()
        motion = None
        if "rotations" in a:
            motion = Motion(canonical_skeleton(a["offsets"]), a["rotations"], a["root"], info.fps)
        return CanonicalClip(
            positions=a["positions"],
            fps=info.fps,
            source=info.source,
            kind=info.format,
            motion=motion,
            mapping=json.loads(src[0]),
            units=src[1],
            scale_to_m=src[2] if src[2] is not None else 1.0,
            up_axis=src[3],
            warnings=tuple(json.loads(src[4])),
        )

    def sources(self) -> list[dict]:
        """Every ``sources`` row as a dict (``mapping`` and ``warnings`` JSON-decoded)."""
        out = []
        for row in self.db["sources"].rows_where(order_by="id"):
            row["mapping"] = json.loads(row["mapping"])
            row["warnings"] = json.loads(row["warnings"])
            out.append(row)
        return out

    def file_size(self) -> int:
        """Bytes on disk: the database file plus its write-ahead log."""
        total = 0
        for suffix in ("", "-wal"):
            p = Path(str(self.path) + suffix)
            if p.exists():
                total += p.stat().st_size
        return total

    def info(self) -> dict:
        """Summary counts (what ``sketchanim info --json`` prints)."""
        q = self.db.execute
        frames, seconds = q("SELECT COALESCE(SUM(n_frames), 0), COALESCE(SUM(n_frames / fps), 0.0) FROM clips").fetchone()
        by_lib = dict(q("SELECT library, COUNT(*) FROM clips GROUP BY library").fetchall())
        snaps = int(q("SELECT COALESCE(SUM(n_snapshots), 0) FROM clips").fetchone()[0])
        mean_deg, max_deg = self.snapshot_thresholds()
        formats = dict(q("SELECT format, COUNT(*) FROM sources GROUP BY format").fetchall())
        licensed = int(q("SELECT COUNT(*) FROM sources WHERE licence IS NOT NULL").fetchone()[0])
        # CMU's terms ask for an acknowledgement; other notes (the starter library's) do not.
        cmu = int(q("SELECT COUNT(*) FROM sources WHERE licence LIKE 'CMU%'").fetchone()[0])
        return {
            "format": "sketchanim.info/1",
            "path": str(self.path),
            "schema_version": self.schema_version,
            "sources": self.count("sources"),
            "source_formats": {str(k): int(v) for k, v in formats.items()},
            "sources_with_licence_note": licensed,
            "sources_cmu": cmu,
            "clips": self.count("clips"),
            "clips_starter": int(by_lib.get("starter", 0)),
            "clips_user": int(by_lib.get("user", 0)),
            "frames": int(frames),
            "snapshots": snaps,
            "frames_per_snapshot": (float(frames) / snaps) if snaps else None,
            "hours": float(seconds) / 3600.0,
            "size_bytes": self.file_size(),
            "snapshot_mean_deg": mean_deg,
            "snapshot_max_deg": max_deg,
        }
