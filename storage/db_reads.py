"""The reading half of :class:`~sketchanim.storage.db.Database`: snapshots, clips, stored motion
and sources, every row and blob checked before numpy or numba sees it."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import N_CANONICAL, Motion, canonical_skeleton

from .db_blobs import (
    _HEX64,
    _MAX_SETTING_CHARS,
    _MOTION_NAMES,
    ARRAY_SPECS,
    MAX_ABS_VALUE,
    MAX_FPS,
    MAX_FRAMES,
    MAX_PATH_CHARS,
    _is_int,
    _is_real,
    _printable,
    _show,
    _within,
    check_blob,
    motion_digest,
)
from .db_errors import DatabaseContentError, StoredMotionError
from .db_records import LIBRARIES, ClipInfo, SnapshotArrays


class DatabaseReads:
    """Reads and content checks of :class:`~sketchanim.storage.db.Database` (a mixin: ``self.db``
    is its ``sqlite_utils.Database``, ``self.path`` its file)."""

    # ------------------------------------------------------------------ reading

    def skeleton_units(self) -> dict[str, dict]:
        """The unit recorded for each skeleton imported: signature -> ``{"units", "scale_to_m",
        "stature" (file units), "n_files", "rule"}`` (settings ``skeleton_units:<signature>``).

        Raises
        ------
        DatabaseContentError
            A record that is not what this program writes (one line naming the key and field).
        """
        from .db_writes import SKELETON_UNITS_PREFIX

        return {k[len(SKELETON_UNITS_PREFIX):]: v for k, v in self.settings().items() if k.startswith(SKELETON_UNITS_PREFIX)}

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

    def _read_state(self) -> tuple:
        """What identifies the database state this connection reads: ``PRAGMA data_version``
        (changes when another connection commits), the connection's own ``total_changes`` and
        ``PRAGMA schema_version``, and the file's device, inode, size and modification time (a
        file replaced or written outside SQLite). A few microseconds."""
        conn = self.db.conn
        try:
            st = os.stat(self.path)
            ident = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
        except OSError:
            ident = None
        return (conn.execute("PRAGMA data_version").fetchone()[0], conn.total_changes,
                conn.execute("PRAGMA schema_version").fetchone()[0], ident)

    def _verified_now(self, state: tuple) -> set:
        """The clips whose motion check passed under ``state`` (emptied when it differs from the
        state they were checked under)."""
        memo = getattr(self, "_verified_memo", None)
        if memo is None or memo[0] != state:
            memo = self._verified_memo = (state, set())
        return memo[1]

    def _motion_arrays(self, clip_id: int, names: tuple[str, ...] | None, check: bool) -> tuple[ClipInfo, dict]:
        """A clip's row and its arrays (``names`` only, or all), every one read through
        :func:`check_blob`; with ``check`` every row is hashed and compared with
        ``motion_sha256``, and the clip remembered as checked under the database state read
        before (:meth:`_read_state`)."""
        state = self._read_state() if check else None
        info, arrays = self._motion_arrays_read(clip_id, names, check)
        if check:
            self._verified_now(state).add(info.id)
        return info, arrays

    def _motion_arrays_read(self, clip_id: int, names: tuple[str, ...] | None,
                            check: bool) -> tuple[ClipInfo, dict]:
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
        if check:
            # The motion check hashes every stored array of the clip: done once per clip per
            # database state. A clip checked under the state read before and after this read
            # (no commit of any connection, no change of the file in between) has the same rows.
            before = self._read_state()
            if int(clip_id) in self._verified_now(before):
                got = self._arrays(clip_id, ("positions",), check=False)["positions"]
                if self._read_state() == before:
                    return got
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
