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
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import os
import re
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


class UnrecognisedDatabaseError(DatabaseError):
    """Not a file this program wrote: not SQLite, or a schema that holds objects sketchanim did
    not create (triggers, views, unknown tables or indexes) or lacks or redefines its own. Raised
    before anything in the file is changed; the message names the objects."""


class SchemaUpgradeError(DatabaseError):
    """An older schema, opened where no migration may run (a read-only command): the message
    says how to upgrade it (an import into that file)."""


class DatabaseContentError(DatabaseError):
    """A row or blob this program would not have written; the message names the file, the
    table, the row (clip id, setting key) and what is wrong with it."""


class StoredMotionError(DatabaseContentError):
    """A clip's stored motion (its ``clip_arrays`` rows) is malformed, or no longer hashes to
    the ``motion_sha256`` written when it was imported."""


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


def motion_digest(rows) -> str:
    """sha256 (hex) of a clip's ``clip_arrays`` rows, the binding of its stored motion.

    Parameters
    ----------
    rows : iterable of (name, dtype, shape, data)
        In name order (SQLite's ``ORDER BY name``, which for these ASCII names is Python's
        ``sorted``). Each of the four values is hashed as an 8-byte big-endian length followed
        by its bytes (text as UTF-8), so no two row lists hash alike by shifting a boundary.
    """
    h = hashlib.sha256()
    for row in rows:
        for value in row:
            b = value if isinstance(value, bytes) else str(value).encode("utf-8", "surrogatepass")
            h.update(len(b).to_bytes(8, "big"))
            h.update(b)
    return h.hexdigest()


def prepared_motion_digest(arrays: dict) -> str:
    """:func:`motion_digest` of ``name -> (dtype, shape JSON, bytes)`` (a :class:`PreparedClip`'s)."""
    return motion_digest((name, *arrays[name]) for name in sorted(arrays))


def motion_arrays(clip: CanonicalClip) -> dict[str, tuple[str, str, bytes]]:
    """The ``clip_arrays`` rows an import stores for ``clip``: ``name -> (dtype, shape JSON, bytes)``
    (``positions``; ``rotations``, ``root`` and ``offsets`` when it has a canonical motion)."""
    arrays = {"positions": pack(clip.positions)}
    if clip.motion is not None:
        arrays["rotations"] = pack(clip.motion.rotations)
        arrays["root"] = pack(clip.motion.root_positions)
        arrays["offsets"] = pack(clip.motion.skeleton.offsets)
    return arrays


def clip_motion_digest(clip: CanonicalClip) -> str:
    """The ``motion_sha256`` an import of ``clip`` records (deterministic: the same file read by
    the same reader gives the same digest, which is how a verification re-derives it)."""
    return prepared_motion_digest(motion_arrays(clip))


# --------------------------------------------------------------------------- checks of what is read

#: ``clips.n_frames`` must be below this (and above 0).
MAX_FRAMES = 10**8
#: Longest file path a ``sources`` row may hold (characters; PATH_MAX on Linux).
MAX_PATH_CHARS = 4096
_HEX64 = re.compile(r"[0-9a-f]{64}")
#: Largest frame rate accepted (frames per second).
MAX_FPS = 1e6
#: Largest magnitude of any stored coordinate (metres, or statures in the body frame).
MAX_ABS_VALUE = 1e6
#: A stored rotation quaternion's norm must lie within this of 1.
QUAT_NORM_TOL = 1e-3

# name -> (dtype string, shape with None for the clip's frame count)
ARRAY_SPECS = {
    "offsets": ("<f4", (N_CANONICAL, 3)),
    "positions": ("<f4", (None, N_CANONICAL, 3)),
    "root": ("<f4", (None, 3)),
    "rotations": ("<f4", (None, N_CANONICAL, 4)),
}
_MOTION_NAMES = ("offsets", "root", "rotations")  # stored together or not at all
_HEX64 = re.compile(r"[0-9a-f]{64}")
_MAX_SHAPE_CHARS = 100
_MAX_SETTING_CHARS = 1 << 20


def _show(value, n: int = 40) -> str:
    """A short repr of a stored value for a message (long text and blobs cut)."""
    if isinstance(value, bytes):
        return f"a {len(value)}-byte blob"
    r = repr(value)
    return r if len(r) <= n else r[: n - 3] + "..."


def _printable(text: str, n: int = 80) -> str:
    """``text`` for a one-line message: control characters escaped, cut to ``n`` characters."""
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return out if len(out) <= n else out[: n - 3] + "..."


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v) -> bool:
    """A finite number as SQLite returns it (REAL columns may hold integers)."""
    return (isinstance(v, float) or _is_int(v)) and math.isfinite(v)


def _within(a: np.ndarray, bound: float) -> bool:
    """Every value finite and within ``[-bound, bound]`` (NaN propagates through min and max)."""
    return a.size == 0 or bool(a.min() >= -bound and a.max() <= bound)


def check_blob(where: str, name: str, dtype, shape, data, n_frames: int) -> np.ndarray:
    """One ``clip_arrays`` row checked and viewed as an array (read-only, over ``data``).

    Parameters
    ----------
    where : str
        Prefix of the message (file, table, clip).
    name, dtype, shape, data
        The row's columns as stored: the dtype string must be exactly the expected one
        (``'<f4'``), ``shape`` JSON of exactly the expected shape (see :data:`ARRAY_SPECS`,
        the frame count being ``n_frames``), ``data`` a blob of exactly that many bytes, every
        value finite and within :data:`MAX_ABS_VALUE`, every rotation quaternion of norm
        1 +- :data:`QUAT_NORM_TOL`.

    Raises
    ------
    StoredMotionError
        Naming ``where``, the array and what is wrong; nothing was allocated for the values.
    """
    def bad(what: str) -> StoredMotionError:
        return StoredMotionError(f"{where}: array {name!r}: {what}")

    if not isinstance(name, str) or name not in ARRAY_SPECS:
        raise StoredMotionError(f"{where}: an array this program does not write ({_show(name)})")
    want_dtype, spec = ARRAY_SPECS[name]
    want = tuple(n_frames if d is None else d for d in spec)
    if dtype != want_dtype:
        raise bad(f"dtype is {_show(dtype)}, expected {want_dtype!r}")
    if not isinstance(shape, str) or len(shape) > _MAX_SHAPE_CHARS:
        raise bad(f"shape is {_show(shape)}, expected {json.dumps(list(want))}")
    try:
        got = json.loads(shape)
    except (ValueError, RecursionError):
        raise bad(f"shape {_show(shape)} is not JSON") from None
    if not (isinstance(got, list) and all(_is_int(d) for d in got) and tuple(got) == want):
        raise bad(f"shape is {_show(shape)}, expected {json.dumps(list(want))} (clips.n_frames {n_frames})")
    if not isinstance(data, bytes):
        raise bad(f"data is {_show(data)}, not a blob")
    size = 4 * math.prod(want)
    if len(data) != size:
        raise bad(f"data holds {len(data)} bytes, shape {list(want)} of {want_dtype} needs {size}")
    a = np.frombuffer(data, dtype=want_dtype).reshape(want)
    if not _within(a, MAX_ABS_VALUE):
        finite = np.isfinite(a)
        if not finite.all():
            i = np.argwhere(~finite)[0]
            raise bad(f"a value that is not finite ({a[tuple(i)]}) at index {i.tolist()}")
        raise bad(f"a value beyond +-{MAX_ABS_VALUE:g}")
    if name == "rotations" and a.size:
        norm = np.sqrt(np.einsum("...i,...i->...", a, a))  # float32: ample for a 1e-3 tolerance
        off = np.abs(norm - 1.0) > QUAT_NORM_TOL
        if off.any():
            f, j = np.argwhere(off)[0]
            raise bad(f"frame {f}, joint {j}: a rotation quaternion of norm {norm[f, j]:.6g} (not a unit quaternion)")
    return a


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
    arrays = motion_arrays(clip)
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
        "motion_sha256": prepared_motion_digest(arrays),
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

    # ------------------------------------------------------------------ settings

    def settings(self) -> dict:
        """All settings, ``key -> value`` (JSON-decoded).

        Raises
        ------
        DatabaseContentError
            A value that is not JSON text, or a known setting of the wrong type: the snapshot
            thresholds must be numbers within (0, 180] degrees, ``starter_sha256`` text.
        """
        out = {}
        for k, v in self.db.execute("SELECT key, value FROM settings").fetchall():
            where = f"{self.path}: table settings, key {_show(k)}"
            if not isinstance(k, str):
                raise DatabaseContentError(f"{where}: the key is not text")
            if not isinstance(v, str) or len(v) > _MAX_SETTING_CHARS:
                raise DatabaseContentError(f"{where}: the value is {_show(v)}, not JSON text")
            try:
                value = json.loads(v)
            except (ValueError, RecursionError):
                raise DatabaseContentError(f"{where}: the value {_show(v)} is not JSON") from None
            if k in ("snapshot_mean_deg", "snapshot_max_deg") and not (_is_real(value) and 0 < value <= 180):
                raise DatabaseContentError(f"{where}: the value is {_show(v)}, not a number of degrees in (0, 180]")
            if k == "starter_sha256" and not isinstance(value, str):
                raise DatabaseContentError(f"{where}: the value is {_show(v)}, not text")
            out[k] = value
        return out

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
        """sha256 of every imported source (DatabaseContentError for one that is not a sha256)."""
        out = set()
        for sid, sha in self.db.execute("SELECT id, sha256 FROM sources").fetchall():
            if not (isinstance(sha, str) and _HEX64.fullmatch(sha)):
                raise DatabaseContentError(f"{self.path}: table sources, source {_show(sid)}: sha256 is {_show(sha)}, "
                                           "not a sha256 (64 hex digits)")
            out.add(sha)
        return out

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
            row = dict(prepared.clip, source_id=source_id)
            if self._has_motion_hash():
                row.setdefault("motion_sha256", prepared_motion_digest(prepared.arrays))
            else:  # a file kept at an older schema (max_version, tests of migrations)
                row.pop("motion_sha256", None)
            clip_id = self.db["clips"].insert(row).last_pk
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

        No per-snapshot Python work: one row per clip, whose packed blobs are checked, joined and
        viewed with ``np.frombuffer``.

        Raises
        ------
        DatabaseContentError
            A ``clip_snapshots`` row that is not what this program writes: an orphan (no clip,
            or a clip without a source), ``n`` not the clip's ``n_snapshots``, a blob of another
            length than ``n`` snapshots need, frames unsorted, repeated or outside
            ``[0, n_frames)``, values not finite or beyond :data:`MAX_ABS_VALUE`. The message
            names the file, the table and the clip.
        """
        sql = (
            "SELECT cs.clip_id, cs.n, cs.frames, cs.positions, cs.yaw, cs.pelvis, c.id, c.n_frames, c.n_snapshots, s.id "
            "FROM clip_snapshots cs LEFT JOIN clips c ON c.id = cs.clip_id LEFT JOIN sources s ON s.id = c.source_id"
        )
        params: list = []
        if library is not None:
            sql += " WHERE c.library = ? OR c.id IS NULL"  # an orphan belongs to no library: reported
            params.append(library)
        rows = self.db.execute(sql + " ORDER BY cs.clip_id", params).fetchall()
        per_snapshot = (("frames", 4), ("positions", 4 * N_CANONICAL * 3), ("yaw", 4), ("pelvis", 12))
        for cid, n, *blobs, c_id, n_frames, n_snaps, s_id in rows:
            where = f"{self.path}: table clip_snapshots, clip {_show(cid)}"
            if c_id is None:
                raise DatabaseContentError(f"{where}: an orphan row (no clip with this id)")
            if s_id is None:
                raise DatabaseContentError(f"{self.path}: table clips, clip {cid}: an orphan row (its source is not in sources)")
            if not (_is_int(n_frames) and 0 < n_frames < MAX_FRAMES):
                raise DatabaseContentError(f"{self.path}: table clips, clip {cid}: n_frames is {_show(n_frames)}")
            if not (_is_int(n) and 0 <= n <= n_frames):
                raise DatabaseContentError(f"{where}: n is {_show(n)} (the clip has {n_frames} frames)")
            if n_snaps != n:
                raise DatabaseContentError(f"{where}: n is {n} but clips.n_snapshots is {_show(n_snaps)}")
            for (name, size), blob in zip(per_snapshot, blobs):
                if not isinstance(blob, bytes):
                    raise DatabaseContentError(f"{where}: column {name} is {_show(blob)}, not a blob")
                if len(blob) != n * size:
                    raise DatabaseContentError(
                        f"{where}: column {name} holds {len(blob)} bytes, {n} snapshots need {n * size}"
                    )
        ids = np.fromiter((r[0] for r in rows), dtype=np.int32, count=len(rows))
        counts = np.fromiter((r[1] for r in rows), dtype=np.int64, count=len(rows))

        def cat(i: int, dtype: str, tail: tuple) -> np.ndarray:
            return np.frombuffer(b"".join(r[i] for r in rows), dtype=dtype).reshape((-1,) + tail)

        out = SnapshotArrays(
            positions=cat(3, "<f4", (N_CANONICAL, 3)),
            clip_ids=np.repeat(ids, counts),
            frames=cat(2, "<i4", ()),
            yaw=cat(4, "<f4", ()),
            pelvis=cat(5, "<f4", (3,)),
        )
        self._check_snapshots(out, np.repeat(np.fromiter((r[7] for r in rows), np.int64, len(rows)), counts))
        return out

    def _check_snapshots(self, s: SnapshotArrays, n_frames: np.ndarray) -> None:
        """Frames sorted, unique and in range per clip; values finite and bounded (vectorised)."""
        outside = (s.frames < 0) | (s.frames >= n_frames)
        repeated = np.zeros(len(s), bool)
        if len(s) > 1:
            repeated[1:] = (s.clip_ids[1:] == s.clip_ids[:-1]) & (s.frames[1:] <= s.frames[:-1])
        for bad, what in ((outside, "is outside [0, {n})"), (repeated, "is not after the one before it ({p})")):
            if bad.any():
                i = int(np.argmax(bad))
                what = what.format(n=int(n_frames[i]), p=int(s.frames[i - 1]) if i else None)
                raise DatabaseContentError(
                    f"{self.path}: table clip_snapshots, clip {int(s.clip_ids[i])}: snapshot frame {int(s.frames[i])} {what}"
                )
        for name, a in (("positions", s.positions), ("yaw", s.yaw), ("pelvis", s.pelvis)):
            if not _within(a, MAX_ABS_VALUE):
                rows = ~np.isfinite(a).reshape(len(s), -1).all(axis=1) | (np.abs(a).reshape(len(s), -1) > MAX_ABS_VALUE).any(axis=1)
                i = int(np.argmax(rows))
                raise DatabaseContentError(
                    f"{self.path}: table clip_snapshots, clip {int(s.clip_ids[i])}: column {name} holds a value that "
                    f"is not finite or beyond +-{MAX_ABS_VALUE:g} (snapshot at frame {int(s.frames[i])})"
                )

    _CLIP_SQL = (
        "SELECT c.id, c.source_id, s.path, s.sha256, s.format, c.name, c.n_frames, c.fps, c.duration, "
        "c.library, c.stature, c.n_snapshots, s.id FROM clips c LEFT JOIN sources s ON s.id = c.source_id"
    )

    def _clip_info(self, r: tuple) -> ClipInfo:
        """A :data:`_CLIP_SQL` row checked (DatabaseContentError naming the clip and column)."""
        cid = r[0]
        where = f"{self.path}: table clips, clip {_show(cid)}"
        if not _is_int(cid):
            raise DatabaseContentError(f"{where}: the id is not an integer")
        if r[12] is None:
            raise DatabaseContentError(f"{where}: an orphan row (its source {_show(r[1])} is not in sources)")
        checks = (
            (2, "sources.path", lambda v: isinstance(v, str), "text"),
            (3, "sources.sha256", lambda v: isinstance(v, str), "text"),
            (4, "sources.format", lambda v: isinstance(v, str), "text"),
            (5, "name", lambda v: isinstance(v, str), "text"),
            (6, "n_frames", lambda v: _is_int(v) and 0 < v < MAX_FRAMES, f"an integer in [1, {MAX_FRAMES})"),
            (7, "fps", lambda v: _is_real(v) and 0 < v <= MAX_FPS, "a finite frame rate > 0"),
            (8, "duration", lambda v: _is_real(v) and v >= 0, "a finite number of seconds"),
            (9, "library", lambda v: v in LIBRARIES, f"one of {LIBRARIES}"),
            (10, "stature", lambda v: _is_real(v) and 0 < v <= MAX_ABS_VALUE, "a finite height in metres > 0"),
            (11, "n_snapshots", lambda v: _is_int(v) and 0 <= v <= r[6], "an integer within [0, n_frames]"),
        )
        for i, column, ok, what in checks:
            if not ok(r[i]):
                raise DatabaseContentError(f"{where}: {column} is {_show(r[i])}, not {what}")
        return ClipInfo(*r[:12])

    def clips(self, library: str | None = None) -> list[ClipInfo]:
        """Every clip (optionally of one ``library``), by id (DatabaseContentError for a bad row)."""
        sql, params = self._CLIP_SQL, []
        if library is not None:
            sql += " WHERE c.library = ?"
            params.append(library)
        return [self._clip_info(r) for r in self.db.execute(sql + " ORDER BY c.id", params).fetchall()]

    def clip(self, clip_id: int) -> ClipInfo:
        """One clip's row (KeyError naming it when absent)."""
        r = self.db.execute(self._CLIP_SQL + " WHERE c.id = ?", [int(clip_id)]).fetchone()
        if r is None:
            raise KeyError(f"{self.path}: no clip with id {clip_id}")
        return self._clip_info(r)

    def clip_by_source(self, path: str) -> ClipInfo:
        """The clip imported from ``path`` (the path as imported; KeyError when absent)."""
        r = self.db.execute(self._CLIP_SQL + " WHERE s.path = ? ORDER BY c.id LIMIT 1", [str(path)]).fetchone()
        if r is None:
            raise KeyError(f"{self.path}: no clip imported from {path!r}")
        # The lookup went through the index sources_path, and SQLite may take s.path from the
        # index itself: an index edited to point at another row would hand back another take
        # under this name. The row's own path, read by its id from the table, must be the one asked for.
        own = self.db.execute("SELECT path FROM sources WHERE id = ?", [r[1]]).fetchone()
        if own is None or own[0] != str(path):
            raise DatabaseContentError(f"{self.path}: index sources_path gives the row of "
                                       f"{_show(own[0] if own else None)} for {_show(str(path))}: the index does "
                                       "not match its table")
        return self._clip_info(r)

    # ------------------------------------------------------------------ stored motion

    def _has_motion_hash(self) -> bool:
        cols = {r[1] for r in self.db.execute("PRAGMA table_info(clips)").fetchall()}
        return "motion_sha256" in cols

    def _clip_label(self, info: ClipInfo) -> str:
        return f"clip {info.id} ({_printable(Path(info.source).name)})"

    def motion_sha256(self, clip_id: int) -> str:
        """The ``motion_sha256`` written when the clip was imported (hex, 64 characters).

        Raises
        ------
        KeyError
            No clip with this id.
        StoredMotionError
            The clip has no such hash (a file below schema version 3) or not a hex digest.
        """
        return self._stored_motion_sha256(self.clip(clip_id))

    def _stored_motion_sha256(self, info: ClipInfo) -> str:
        where = f"{self.path}: stored motion of {self._clip_label(info)}"
        if not self._has_motion_hash():
            raise StoredMotionError(f"{where}: no motion_sha256 (schema version {self.schema_version}; "
                                    f"upgrade it by importing into it: sketchanim import PATH --db {self.path})")
        stored = self.db.execute("SELECT motion_sha256 FROM clips WHERE id = ?", [info.id]).fetchone()[0]
        if not (isinstance(stored, str) and _HEX64.fullmatch(stored)):
            raise StoredMotionError(f"{where}: clips.motion_sha256 is {_show(stored)}, not the sha256 written at import")
        return stored

    def _motion_arrays(self, clip_id: int, names: tuple[str, ...] | None, check: bool) -> tuple[ClipInfo, dict]:
        """A clip's row and its arrays (``names`` only, or all), every one read through
        :func:`check_blob`; with ``check`` every row is hashed and compared with
        ``motion_sha256``."""
        info = self.clip(clip_id)
        label = self._clip_label(info)
        sql = "SELECT rowid, name, dtype, shape, data FROM clip_arrays WHERE clip_id = ?"
        params: list = [info.id]
        if names is not None and not check:
            sql += f" AND name IN ({', '.join('?' * len(names))})"
            params += list(names)
        where = f"{self.path}: table clip_arrays, {label}"
        rows = []
        for row in self.db.execute(sql + " ORDER BY name", params).fetchall():
            # Found through the primary key's index, from which SQLite may also take the key
            # columns: an index edited to point at another clip's rows would hand back that
            # clip's motion. The row's own clip id, read by rowid from the table, must be this one.
            own = self.db.execute("SELECT clip_id, name FROM clip_arrays WHERE rowid = ?", [row[0]]).fetchone()
            if own is None or own[0] != info.id or own[1] != row[1]:
                raise StoredMotionError(f"{where}: the index of clip_arrays gives a row of "
                                        f"{'no clip' if own is None else f'clip {_show(own[0])}'}")
            rows.append(row[1:])
        arrays = {}
        for name, dtype, shape, data in rows:
            if names is None or name in names:
                arrays[name] = check_blob(where, name, dtype, shape, data, info.n_frames)
        if names is None or check:
            present = {r[0] for r in rows}
            if "positions" not in present:
                raise StoredMotionError(f"{where}: no 'positions' array")
            motion = present & set(_MOTION_NAMES)
            if motion and motion != set(_MOTION_NAMES):
                raise StoredMotionError(f"{where}: arrays {sorted(motion)} without {sorted(set(_MOTION_NAMES) - motion)}")
            unknown = present - set(ARRAY_SPECS)
            if unknown:
                raise StoredMotionError(f"{where}: an array this program does not write ({_show(sorted(map(str, unknown)))})")
        elif set(names) - set(arrays):
            raise StoredMotionError(f"{where}: no {sorted(set(names) - set(arrays))} array")
        if check:
            stored = self._stored_motion_sha256(info)
            now = motion_digest(rows)
            if now != stored:
                raise StoredMotionError(
                    f"{self.path}: stored motion of {label} no longer matches what was imported "
                    f"(sha256 {now[:16]}..., imported {stored[:16]}...)"
                )
        return info, arrays

    def motion_problem(self, clip_id: int) -> str | None:
        """None when the clip's stored arrays are well formed and hash to the ``motion_sha256``
        written at import; else one line naming the file and the clip, e.g.
        ``"<db>: stored motion of clip 3 (walk.bvh) no longer matches what was imported (sha256 ...)"``.

        Raises KeyError when there is no clip with this id.
        """
        try:
            self._motion_arrays(clip_id, None, True)
        except DatabaseContentError as exc:
            return str(exc)
        return None

    def _arrays(self, clip_id: int, names: tuple[str, ...] | None = None, *, check: bool = False) -> dict[str, np.ndarray]:
        return self._motion_arrays(clip_id, names, check)[1]

    def clip_positions(self, clip_id: int, *, check: bool = True) -> np.ndarray:
        """World positions ``float32 [F, 18, 3]`` (metres, Y up) of every frame of a clip.

        Parameters
        ----------
        check : bool
            Also hash every stored array of the clip and compare with ``motion_sha256``
            (otherwise only the positions blob is read and checked for dtype, shape, length and
            finite values).

        Raises
        ------
        KeyError
            No clip with this id.
        StoredMotionError
            A malformed blob, or (``check``) motion that no longer matches what was imported.
        """
        return self._arrays(clip_id, ("positions",), check=check)["positions"]

    def clip_motion(self, clip_id: int, *, check: bool = True) -> CanonicalClip:
        """A stored clip back as a :class:`CanonicalClip` (float64; ``motion`` when stored).

        ``motion`` is the canonical Motion (rotations, root, this clip's offsets); its forward
        kinematics reproduces ``positions`` up to float32 rounding. With ``check`` (the default:
        what feeds an export or a report) the stored arrays must hash to the ``motion_sha256``
        written at import.

        Raises
        ------
        KeyError
            No clip with this id.
        StoredMotionError
            A malformed blob, or (``check``) motion that no longer matches what was imported.
        DatabaseContentError
            The clip's ``sources`` row is malformed.
        """
        info, a = self._motion_arrays(clip_id, None, check)
        src = self._source_row(info.source_id)
        motion = None
        if "rotations" in a:
            motion = Motion(canonical_skeleton(a["offsets"]), a["rotations"], a["root"], info.fps)
        return CanonicalClip(
            positions=a["positions"],
            fps=info.fps,
            source=info.source,
            kind=info.format,
            motion=motion,
            mapping=src["mapping"],
            units=src["units"],
            scale_to_m=src["scale_to_m"] if src["scale_to_m"] is not None else 1.0,
            up_axis=src["up_axis"],
            warnings=tuple(src["warnings"]),
        )

    # ------------------------------------------------------------------ sources

    def _check_source(self, row: dict) -> dict:
        """A ``sources`` row (as a dict) checked, ``mapping`` and ``warnings`` JSON-decoded."""
        where = f"{self.path}: table sources, source {_show(row.get('id'))}"
        for col in ("path", "sha256", "format"):
            if not isinstance(row.get(col), str):
                raise DatabaseContentError(f"{where}: {col} is {_show(row.get(col))}, not text")
        for col in ("abs_path", "asf_path", "asf_sha256", "units", "up_axis", "licence", "imported_at"):
            if row.get(col) is not None and not isinstance(row[col], str):
                raise DatabaseContentError(f"{where}: {col} is {_show(row[col])}, not text")
        for col in ("sha256", "asf_sha256"):
            v = row.get(col)
            if v is not None and not _HEX64.fullmatch(v):
                raise DatabaseContentError(f"{where}: {col} is {_show(v)}, not a sha256 (64 hex digits)")
        for col in ("path", "abs_path", "asf_path"):
            v = row.get(col)
            if v is not None and (len(v) > MAX_PATH_CHARS or "\0" in v):
                raise DatabaseContentError(f"{where}: {col} is {_show(v)}, not a file path")
        for col, most in (("scale_to_m", MAX_ABS_VALUE), ("fps", MAX_FPS)):
            v = row.get(col)
            if v is not None and not (_is_real(v) and 0 < v <= most):
                raise DatabaseContentError(f"{where}: {col} is {_show(v)}, not a finite number > 0")
        if row.get("size_bytes") is not None and not (_is_int(row["size_bytes"]) and row["size_bytes"] >= 0):
            raise DatabaseContentError(f"{where}: size_bytes is {_show(row['size_bytes'])}")
        out = dict(row)
        for col, kind in (("mapping", dict), ("warnings", list)):
            v = row.get(col)
            try:
                value = json.loads(v) if isinstance(v, str) and len(v) <= _MAX_SETTING_CHARS else None
            except (ValueError, RecursionError):
                value = None
            if kind is dict:
                ok = isinstance(value, dict) and all(isinstance(x, str) for x in value.values())
            else:
                ok = isinstance(value, list) and all(isinstance(x, str) for x in value)
            if not ok:
                raise DatabaseContentError(f"{where}: {col} is {_show(v)}, not a JSON {'object of text' if kind is dict else 'list of text'}")
            out[col] = value
        return out

    def _source_row(self, source_id: int) -> dict:
        row = next(iter(self.db["sources"].rows_where("id = ?", [source_id])), None)
        if row is None:
            raise DatabaseContentError(f"{self.path}: table sources: no source {source_id}")
        return self._check_source(row)

    def sources(self) -> list[dict]:
        """Every ``sources`` row as a dict (``mapping`` and ``warnings`` JSON-decoded; a row that
        is not what this program writes raises :class:`DatabaseContentError`)."""
        return [self._check_source(row) for row in self.db["sources"].rows_where(order_by="id")]

    # ------------------------------------------------------------------ checking every row

    def content_problems(self, limit: int = 20) -> list[str]:
        """What in the rows (not the blobs) is not what this program writes, one line each.

        Settings that are not JSON or of the wrong type, ``clips`` and ``sources`` rows of the
        wrong types or out of range, and orphan rows: clips without a source, arrays, snapshots
        or packed snapshots without a clip, clips without positions or packed snapshots. At
        most ``limit`` lines; empty when all is well. The blobs are checked where they are read
        (:meth:`load_snapshots`, :meth:`clip_motion`, :meth:`motion_problem`).
        """
        problems: list[str] = []

        def attempt(fn) -> None:
            try:
                fn()
            except DatabaseContentError as exc:
                problems.append(str(exc))

        attempt(self.settings)
        for r in self.db.execute(self._CLIP_SQL + " ORDER BY c.id").fetchall():
            if len(problems) >= limit:
                return problems
            attempt(lambda r=r: self._clip_info(r))
        for row in self.db["sources"].rows_where(order_by="id"):
            if len(problems) >= limit:
                return problems
            attempt(lambda row=row: self._check_source(row))
        q = self.db.execute
        orphans = (
            ("clip_arrays", "SELECT DISTINCT clip_id FROM clip_arrays WHERE clip_id NOT IN (SELECT id FROM clips)",
             "arrays of no clip (clip id {})"),
            ("snapshots", "SELECT DISTINCT clip_id FROM snapshots WHERE clip_id NOT IN (SELECT id FROM clips)",
             "snapshots of no clip (clip id {})"),
            ("clip_snapshots", "SELECT clip_id FROM clip_snapshots WHERE clip_id NOT IN (SELECT id FROM clips)",
             "packed snapshots of no clip (clip id {})"),
            ("clips", "SELECT id FROM clips WHERE id NOT IN (SELECT clip_id FROM clip_arrays WHERE name = 'positions')",
             "clip {} has no stored positions"),
            ("clips", "SELECT id FROM clips WHERE id NOT IN (SELECT clip_id FROM clip_snapshots)",
             "clip {} has no packed snapshots"),
        )
        for table, sql, what in orphans:
            for (cid,) in q(sql + f" LIMIT {int(limit)}").fetchall():
                if len(problems) >= limit:
                    return problems
                problems.append(f"{self.path}: table {table}: an orphan row: {what.format(_show(cid))}")
        return problems

    def check_content(self) -> None:
        """Raise :class:`DatabaseContentError` with the first of :meth:`content_problems` (and
        how many more there are), on one line."""
        problems = self.content_problems()
        if problems:
            more = f" (and {len(problems) - 1} more problem{'s' if len(problems) > 2 else ''})" if len(problems) > 1 else ""
            raise DatabaseContentError(problems[0] + more)

    def file_size(self) -> int:
        """Bytes on disk: the database file plus its write-ahead log."""
        total = 0
        for suffix in ("", "-wal"):
            p = Path(str(self.path) + suffix)
            if p.exists():
                total += p.stat().st_size
        return total

    def info(self) -> dict:
        """Summary counts (what ``sketchanim info --json`` prints), once :meth:`check_content`
        found every row well formed (DatabaseContentError otherwise)."""
        self.check_content()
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
