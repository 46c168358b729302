"""The writing half of :class:`~sketchanim.storage.db.Database`: its settings, imports and
removals, each one transaction."""

from __future__ import annotations

import contextlib
import json
import sqlite3

import numpy as np

from sketchanim.core import snapshots as snap
from sketchanim.core.clip import CanonicalClip

from .db_blobs import _HEX64, _MAX_SETTING_CHARS, _is_real, _show, prepared_motion_digest
from .db_errors import AlreadyPresentError, DatabaseContentError, DatabaseError, DatabaseLockedError, _is_busy
from .db_records import LIBRARIES, PreparedClip, compute_snapshots, prepare_clip
from .db_schema import _now, _write_packed


#: Settings key prefix of the unit decided for a skeleton: ``skeleton_units:<signature>``.
SKELETON_UNITS_PREFIX = "skeleton_units:"
SKELETON_UNIT_RULES = ("file", "import", "stored", "override")


def _check_skeleton_units(where: str, key: str, value) -> None:
    """Raise :class:`DatabaseContentError` (one line naming ``where`` and the field) unless
    ``value`` is a skeleton unit record as :meth:`DatabaseWrites.record_skeleton_units` writes."""
    from .mapping_figure import scale_of

    if not _HEX64.fullmatch(key[len(SKELETON_UNITS_PREFIX):]):
        raise DatabaseContentError(f"{where}: the key does not end in a skeleton signature (64 hex digits)")
    if not isinstance(value, dict):
        raise DatabaseContentError(f"{where}: the value is {_show(value)}, not a skeleton unit record (a JSON object)")
    units = value.get("units")
    try:
        scale = scale_of(units) if isinstance(units, str) else None
    except ValueError:
        scale = None
    if scale is None:
        raise DatabaseContentError(f"{where}: field 'units' is {_show(units)}, not a unit name")
    sc = value.get("scale_to_m")
    if not (_is_real(sc) and abs(sc - scale) <= 1e-9 * scale):
        raise DatabaseContentError(f"{where}: field 'scale_to_m' is {_show(sc)}, not {scale:g} (metres per {units})")
    st = value.get("stature")
    if not (_is_real(st) and 0 < st < 1e12):
        raise DatabaseContentError(f"{where}: field 'stature' is {_show(st)}, not a positive number of file units")
    n = value.get("n_files")
    if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n < 1 << 53):
        raise DatabaseContentError(f"{where}: field 'n_files' is {_show(n)}, not a positive integer")
    if value.get("rule") not in SKELETON_UNIT_RULES:
        raise DatabaseContentError(f"{where}: field 'rule' is {_show(value.get('rule'))}, not one of "
                                   f"{', '.join(SKELETON_UNIT_RULES)}")


class DatabaseWrites:
    """Settings and writes of :class:`~sketchanim.storage.db.Database` (a mixin: ``self.db`` is
    its ``sqlite_utils.Database``, ``self.path`` its file, ``self.timeout`` the busy timeout)."""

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
            if k.startswith(SKELETON_UNITS_PREFIX):
                _check_skeleton_units(where, k, value)
            out[k] = value
        return out

    def set_setting(self, key: str, value) -> None:
        with self._write_transaction(f"setting {key!r} was not changed"):
            self.db["settings"].upsert({"key": key, "value": json.dumps(value)}, pk="key")

    def record_skeleton_units(self, signature: str, units: str, stature: float, rule: str, added: int = 1) -> dict:
        """Record (one transaction) that ``added`` more files of the skeleton ``signature`` were
        imported in ``units``; the first record of a signature keeps its ``stature`` (file
        units) and ``rule`` (``"file"``, ``"import"`` or ``"override"``), later ones add to
        ``n_files``, and an ``"override"`` replaces the unit. Returns the record written.

        Raises
        ------
        ValueError
            ``units`` is not a unit name, ``signature`` not 64 hex digits.
        DatabaseContentError
            The stored record for ``signature`` is malformed.
        """
        from .mapping_figure import scale_of

        key = SKELETON_UNITS_PREFIX + str(signature)
        if not _HEX64.fullmatch(str(signature)):
            raise ValueError(f"not a skeleton signature: {signature!r}")
        scale = scale_of(units)
        old = self.settings().get(key)
        if old is None or rule == "override":
            rec = {"units": units, "scale_to_m": scale, "stature": float(stature), "rule": rule,
                   "n_files": int(added) + (old["n_files"] if old else 0)}
        else:
            rec = {**old, "n_files": old["n_files"] + int(added)}
        _check_skeleton_units(f"{self.path}: table settings, key {key!r}", key, rec)
        self.set_setting(key, rec)
        return rec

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
