"""The snapshot database: one SQLite file (WAL mode) holding imported clips and their snapshots.

Tables
------
``sources``
    One row per imported file: the path as imported, the sha256 of its content (for ASF/AMC,
    of the AMC, with the ASF's path and sha256 beside it), format, skeleton mapping (JSON),
    units, scale to metres, up axis, frame rate, licence note, warnings (JSON), import time.
``clips``
    One row per take: source, name, frames, fps, duration, ``library`` (``"starter"`` for
    the bundled library, ``"user"`` for imports), stature (metres), snapshot count and
    ``motion_sha256`` (:func:`motion_digest` of its ``clip_arrays`` rows, written at import).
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
version ``i`` to ``i + 1``; a read-write open that may migrate (an import into the file) runs the
missing ones (each in its own transaction), a read-only open of an older file is refused with
:class:`SchemaUpgradeError`, and a database newer than this code with :class:`SchemaTooNewError`.

The file is untrusted input. :meth:`Database.open` recognises it before anything can change it:
it reads the schema through a read-only connection (``PRAGMA trusted_schema=OFF`` on every
connection) and refuses, with :class:`UnrecognisedDatabaseError` naming them, any object the
migrations of its version do not create (a trigger, a view, an unknown table or index, a table
defined otherwise, a missing one). Every row and blob is checked before numpy or numba sees it
(:class:`DatabaseContentError`), and a clip's stored motion is checked against the
``motion_sha256`` written at import (:class:`StoredMotionError`, :meth:`Database.motion_problem`).

This module is the entry point (every name below is importable from it); the code lives in
``db_errors`` (errors), ``db_blobs`` (blob codec, motion digest, value checks), ``db_records``
(prepared clips, snapshot arrays, clip rows), ``db_schema`` (migrations, recognising a file),
``db_reads`` and ``db_writes`` (the two halves of :class:`Database`'s methods).
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import sqlite_utils

# The names below are re-exported: ``sketchanim.storage.db`` is the public entry point of the
# snapshot database (other modules, tests and benches import them from here).
from .db_blobs import (  # noqa: F401
    ARRAY_SPECS,
    MAX_ABS_VALUE,
    MAX_FPS,
    MAX_FRAMES,
    MAX_PATH_CHARS,
    QUAT_NORM_TOL,
    check_blob,
    clip_motion_digest,
    motion_arrays,
    motion_digest,
    pack,
    prepared_motion_digest,
    unpack,
)
from .db_errors import (  # noqa: F401
    BUSY_TIMEOUT_S,
    AlreadyPresentError,
    DatabaseContentError,
    DatabaseError,
    DatabaseLockedError,
    DatabaseNotFoundError,
    SchemaTooNewError,
    SchemaUpgradeError,
    StoredMotionError,
    UnrecognisedDatabaseError,
    _is_busy,
)
from .db_reads import DatabaseReads
from .db_records import LIBRARIES, ClipInfo, PreparedClip, SnapshotArrays, compute_snapshots, prepare_clip  # noqa: F401
from .db_schema import (  # noqa: F401
    _SCHEMA_VERSION_SQL,
    _SQLITE_HEADER,
    MIGRATIONS,
    SCHEMA_VERSION,
    _connect,
    _now,
    expected_schema,
    recognise,
)
from .db_writes import DatabaseWrites
from .paths import data_dir

APP_NAME = "sketchanim"
DB_FILENAME = "library.sqlite"


def default_path() -> Path:
    """``$SKETCHANIM_DB`` if set, else ``<data dir>/library.sqlite`` (:func:`paths.data_dir`)."""
    env = os.environ.get("SKETCHANIM_DB")
    if env:
        return Path(env)
    return data_dir() / DB_FILENAME


# --------------------------------------------------------------------------- the database


class Database(DatabaseReads, DatabaseWrites):
    """The snapshot store. Open with :meth:`open`; use as a context manager to close it.

    One connection, used from one thread. Every write method is one transaction, so a process
    killed mid-import leaves the database as it was after the last committed file.
    """

    def __init__(self, path: Path, db: sqlite_utils.Database, timeout: float = BUSY_TIMEOUT_S):
        self.path = Path(path)
        self.db = db
        self.timeout = float(timeout)
        #: Opened with ``read_only`` (or read-only on disk): every write fails.
        self.read_only = False

    # ------------------------------------------------------------------ opening

    @classmethod
    def open(cls, path: str | os.PathLike | None = None, *, create: bool = True, read_only: bool = False,
             migrate: bool | None = None, max_version: int | None = None,
             timeout: float = BUSY_TIMEOUT_S) -> "Database":
        """Open the database at ``path`` (default: :func:`default_path`), recognised first.

        The file is read through a read-only connection and its schema compared with the one
        this program's migrations make for its version (:func:`recognise`) before anything can
        change it; only a recognised file is then opened read-write, switched to WAL and (when
        allowed) migrated. Every connection runs with ``PRAGMA trusted_schema=OFF``.

        Parameters
        ----------
        create : bool
            Create the file (and its folder) when missing; otherwise raise
            :class:`DatabaseNotFoundError`. Ignored with ``read_only`` (nothing is created).
        read_only : bool
            Never write: no WAL switch, no migration, ``PRAGMA query_only``, every write
            method fails with a :class:`DatabaseError`. For the commands that only read
            (info, query, export, report, verify). SQLite's read-only access to a WAL file
            creates its ``-wal``/``-shm`` companions when they are missing (the database file
            itself is not changed); in a folder where they cannot be made it reads the file as
            immutable.
        migrate : bool, optional
            Run the missing migrations (an explicit import into the file). Default: True for a
            read-write open, False (and True refused) with ``read_only``. An older schema that
            may not be migrated is refused with :class:`SchemaUpgradeError`.
        max_version : int, optional
            Migrate only up to this schema version (for tests of migrations).
        timeout : float
            Seconds every write (and the migration at opening) waits for another process's
            write lock before it fails with :class:`DatabaseLockedError`.

        Raises
        ------
        UnrecognisedDatabaseError
            Not SQLite, or not this program's schema (the message names the foreign objects);
            the file is left as it was.
        SchemaUpgradeError
            An older schema opened ``read_only`` (or with ``migrate=False``).
        SchemaTooNewError
            It was written by a newer sketchanim.
        DatabaseLockedError
            A migration (or switching a new file to WAL) needed the write lock, and another
            process held it for ``timeout`` seconds.
        DatabaseError
            Any other reason it cannot be opened (a folder, damaged pages).
        """
        if migrate is None:
            migrate = not read_only
        if read_only and migrate:
            raise ValueError("a read-only open cannot migrate")
        target = SCHEMA_VERSION if max_version is None else int(max_version)
        if not 0 <= target <= SCHEMA_VERSION:
            raise ValueError(f"max_version must be within 0..{SCHEMA_VERSION}, got {max_version}")
        path = Path(default_path() if path is None else path)
        if not path.exists():
            if read_only or not create:
                raise DatabaseNotFoundError(f"{path}: no database here (import motion first: sketchanim import PATH)")
            path.parent.mkdir(parents=True, exist_ok=True)
            version = 0
        elif path.is_dir():
            raise DatabaseError(f"{path}: is a folder, not a database file")
        elif not path.is_file():  # a FIFO or a device: reading it could block or never end
            raise DatabaseError(f"{path}: not a regular file, not a database file")
        else:
            version = cls._recognise_file(path, timeout)
        if version < min(target, SCHEMA_VERSION) and not migrate or read_only and version < SCHEMA_VERSION:
            raise cls._upgrade_needed(path, version)
        if read_only:
            return cls._open_read_only(path, version, timeout)
        if path.exists() and not (os.access(path, os.W_OK) and os.access(path.parent, os.W_OK)):
            # A read-only file or folder (e.g. a library on a read-only share): open for
            # reading; every write then fails with a DatabaseError naming the file.
            if version < SCHEMA_VERSION:
                raise DatabaseError(f"{path}: read-only, and its schema (version {version}) needs an upgrade")
            return cls._open_read_only(path, version, timeout)
        conn = None
        try:
            conn = _connect(path, None, timeout)
            # The same check on the connection that will write (the file may have been replaced
            # since it was recognised, or migrated by another import meanwhile).
            recognise(conn, path)
            db = sqlite_utils.Database(conn, recursive_triggers=False)
            db.execute("PRAGMA foreign_keys = ON")
            if db.execute("PRAGMA journal_mode").fetchone()[0] != "wal":
                db.enable_wal()
            # WAL + NORMAL: a killed process never corrupts the file and loses at most the
            # transaction in flight (only an OS crash can lose recent commits).
            db.execute("PRAGMA synchronous = NORMAL")
            self = cls(path, db, timeout)
            if migrate:
                self._migrate(target)
        except DatabaseError:
            if conn is not None:
                conn.close()
            raise
        except sqlite3.DatabaseError as exc:
            if conn is not None:
                conn.close()
            if _is_busy(exc):
                raise DatabaseLockedError(
                    f"{path}: locked by another process (database is locked: no write lock within "
                    f"{timeout:g} s); it was not opened (its schema could not be checked or upgraded)"
                ) from exc
            raise DatabaseError(f"{path}: not a usable sketchanim database ({exc})") from exc
        return self

    @staticmethod
    def _upgrade_needed(path: Path, version: int) -> DatabaseError:
        if version == 0:
            return SchemaUpgradeError(
                f"{path}: an empty file, not a sketchanim database yet (import motion into it: "
                f"sketchanim import PATH --db {path})"
            )
        return SchemaUpgradeError(
            f"{path}: schema version {version} is older than this sketchanim's ({SCHEMA_VERSION}) and is "
            f"not upgraded by a command that only reads; upgrade it by importing into it: "
            f"sketchanim import PATH --db {path}"
        )

    @staticmethod
    def _recognise_file(path: Path, timeout: float) -> int:
        """:func:`recognise` the file at ``path`` without changing it or creating anything beside it.

        The header is read first (no SQLite for a file that is not SQLite). With no ``-wal`` or
        ``-journal`` beside it the file is all there is, and it is read as ``immutable`` (which
        creates no ``-shm``); otherwise through ``mode=ro``, which sees what the log holds.
        """
        try:
            with open(path, "rb") as fh:
                head = fh.read(len(_SQLITE_HEADER))
        except OSError as exc:
            raise DatabaseError(f"{path}: cannot read ({exc.strerror or exc})") from None
        if not head:
            return 0  # an empty file: SQLite's empty database
        if head != _SQLITE_HEADER:
            raise UnrecognisedDatabaseError(f"{path}: not a sketchanim database (not an SQLite file)")
        logs = any(Path(str(path) + s).exists() for s in ("-wal", "-journal"))
        queries = ["mode=ro"] if logs else ["immutable=1", "mode=ro"]
        last: Exception | None = None
        for query in queries:
            try:
                conn = _connect(path, query, timeout)
            except sqlite3.Error as exc:
                last = exc
                continue
            try:
                return recognise(conn, path)
            except sqlite3.Error as exc:  # damaged, or a writer checkpointing meanwhile: try the next
                last = exc
            finally:
                conn.close()
        if last is not None and _is_busy(last):
            raise DatabaseLockedError(
                f"{path}: locked by another process (database is locked within {timeout:g} s); it was not opened"
            ) from last
        raise UnrecognisedDatabaseError(f"{path}: not a usable sketchanim database ({last})") from last

    @classmethod
    def _open_read_only(cls, path: Path, version: int, timeout: float = BUSY_TIMEOUT_S) -> "Database":
        # mode=ro needs the WAL index beside the file (created when missing); immutable=1 does
        # not, for a folder where nobody may write (nothing else can be writing there either).
        last: Exception | None = None
        for query in ("mode=ro", "immutable=1"):
            try:
                conn = _connect(path, query, timeout)
            except sqlite3.Error as exc:
                last = exc
                continue
            try:
                if recognise(conn, path) < version:  # as above: the file may have been replaced meanwhile
                    raise cls._upgrade_needed(path, 0)
                conn.execute("PRAGMA query_only = ON")
                conn.execute("PRAGMA foreign_keys = ON")
            except sqlite3.Error as exc:
                conn.close()
                last = exc
                continue
            except BaseException:
                conn.close()
                raise
            self = cls(path, sqlite_utils.Database(conn, recursive_triggers=False), timeout)
            self.read_only = True
            return self
        if last is not None and _is_busy(last):
            raise DatabaseLockedError(
                f"{path}: locked by another process (database is locked within {timeout:g} s); it was not opened"
            ) from last
        raise DatabaseError(f"{path}: not a usable sketchanim database ({last})") from last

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
        conn = self.db.conn
        while current < target:
            # IMMEDIATE: two processes opening a new file at once do not both migrate it.
            conn.execute("BEGIN IMMEDIATE")
            try:
                # Recognised again under the write lock: nothing can be added between this
                # check and the migration (which would otherwise fire a planted trigger).
                current = recognise(conn, self.path)
                if current == 0:
                    self.db.execute(_SCHEMA_VERSION_SQL)
                if current < target:
                    MIGRATIONS[current](self.db)
                    current += 1
                    self.db.execute("INSERT INTO schema_version (version, applied_at) VALUES (?, ?)", [current, _now()])
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise
