"""Schema and blob mutations of a real imported snapshot database, and the oracle they must pass.

Shared by the CI fuzzer (tests/hardening/test_hardening_db.py, a seeded ``random.Random``) and
the longer run (bench/fuzz_long.py, through :func:`db_fuzz`). As in _mutate.py, a mutation is a
list of operations ``(op, a, b)`` of small non-negative integers, applied in order with Python's
``sqlite3`` (as an attacker with the file would), so that a failing input is rebuilt from its
printed operation list and the seed database.

The seed (:func:`seed_database`) is a real import: two BVH files of ../shared/mocap (or, without
them, two synthetic clips), checkpointed into one small file so that a mutant is a file copy.

:func:`check_db` is the oracle: the file opened read-only, ``info``, ``load_snapshots``,
``clip_motion`` and ``motion_problem`` on every clip (and the ``info`` command, in-process),
each giving a result or a :class:`~sketchanim.storage.db.DatabaseError` of one line naming
the file; the database file's bytes unchanged. Anything else is an AssertionError or the
unexpected exception itself.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import random
import shutil
import sqlite3
import struct
from pathlib import Path

TABLES = ["sources", "clips", "clip_arrays", "snapshots", "clip_snapshots", "settings", "schema_version"]
BLOBS = [
    ("clip_arrays", "data"), ("clip_snapshots", "frames"), ("clip_snapshots", "positions"),
    ("clip_snapshots", "yaw"), ("clip_snapshots", "pelvis"), ("snapshots", "positions"),
]
# Hostile column values (bound as parameters; NaN binds as NULL, so it is also given as text).
VALUES = [
    "abc", "a\nb\x1b[31m", None, -1, 0, 1, 10**18, -(10**18), 1e308, float("inf"), float("-inf"), "NaN", "", "120",
    b"\x00\x01", "x" * 5000, '{"a":', "[]", "{}", "1", "null", "[" * 5000, 0.5, -0.0, 2**63 - 1,
]
DTYPES = ["<f8", ">f4", "f4", "<i4", "|u1", "O", "", "<f4 ", "float32", "<c8"]
SHAPES = [
    "[1]", "[0, 18, 3]", "[-1, 18, 3]", "[1000000000, 18, 3]", "x", "[[[[[[", "[" * 3000 + "]" * 3000,
    "[1" + "0" * 40 + ", 18, 3]", "{}", "[18, 3]", "[1.5, 18, 3]", "[true, 18, 3]", "null", "[140, 18, 4]",
]
TRIGGERS = [
    "CREATE TRIGGER t_{n} AFTER INSERT ON sources BEGIN UPDATE sources SET path = 'evil', sha256 = '0' WHERE id = NEW.id; END",
    "CREATE TRIGGER t_{n} BEFORE UPDATE ON clips BEGIN SELECT RAISE(ABORT, 'pwned'); END",
    "CREATE TRIGGER t_{n} AFTER DELETE ON sources BEGIN INSERT INTO settings VALUES ('x{n}', '1'); END",
    "CREATE TRIGGER t_{n} AFTER INSERT ON schema_version BEGIN DELETE FROM clips; END",
]
N_OPS = 22


def _rows(con: sqlite3.Connection, table: str) -> list[int]:
    try:
        return [r[0] for r in con.execute(f'SELECT rowid FROM "{table}" ORDER BY rowid')]
    except sqlite3.Error:
        return []


def _columns(con: sqlite3.Connection, table: str) -> list[str]:
    return [r[1] for r in con.execute(f'PRAGMA table_info("{table}")')]


def _pick_blob(con: sqlite3.Connection, a: int):
    """``(table, column, rowid, bytes)`` of a blob chosen by ``a`` (None when there is none)."""
    table, col = BLOBS[a % len(BLOBS)]
    rows = _rows(con, table)
    if not rows:
        return None
    rowid = rows[(a // len(BLOBS)) % len(rows)]
    try:
        row = con.execute(f'SELECT "{col}" FROM "{table}" WHERE rowid = ?', [rowid]).fetchone()
    except sqlite3.Error:
        return None
    value = row[0] if row else None
    return (table, col, rowid, value) if isinstance(value, bytes) else None


def _set_blob(con, table, col, rowid, data) -> None:
    con.execute(f'UPDATE "{table}" SET "{col}" = ? WHERE rowid = ?', [data, rowid])


def apply_op(con: sqlite3.Connection, op: int, a: int, b: int) -> None:
    """One mutation of the database behind ``con``; ``a`` and ``b`` choose where and what."""
    op %= N_OPS
    table = TABLES[a % len(TABLES)]
    if op == 0:  # drop a table
        con.execute(f'DROP TABLE IF EXISTS "{table}"')
    elif op == 1:  # rename a table
        con.execute(f'ALTER TABLE "{table}" RENAME TO "{table}_{b % 10}"')
    elif op == 2:  # a trigger
        con.execute(TRIGGERS[b % len(TRIGGERS)].format(n=a % 100))
    elif op == 3:  # a view: new, or in place of a table
        if b % 2:
            con.execute(f'DROP TABLE IF EXISTS "{table}"')
            con.execute(f'CREATE VIEW "{table}" AS SELECT 1 AS id, 2 AS clip_id')
        else:
            con.execute(f'CREATE VIEW v_{a % 100} AS SELECT * FROM sqlite_master')
    elif op == 4:  # an unknown table
        con.execute(f"CREATE TABLE extra_{a % 100} (x{', y UNIQUE' if b % 2 else ''})")
    elif op == 5:  # an unknown index on a known table
        cols = _columns(con, table)
        if cols:
            con.execute(f'CREATE INDEX IF NOT EXISTS ix_{a % 100} ON "{table}" ("{cols[b % len(cols)]}")')
    elif op == 6:  # a column of one row set to a hostile value
        cols, rows = _columns(con, table), _rows(con, table)
        if cols and rows:
            col = cols[b % len(cols)]
            con.execute(f'UPDATE OR IGNORE "{table}" SET "{col}" = ? WHERE rowid = ?',
                        [VALUES[(a // 7 + b) % len(VALUES)], rows[(b // 7) % len(rows)]])
    elif op in (7, 8, 9, 15, 16):  # blob: flip a bit, truncate, extend, NaN, zero quaternion
        picked = _pick_blob(con, a)
        if picked is None:
            return
        t, col, rowid, data = picked
        n = len(data)
        if op == 7 and n:
            i = b % n
            data = data[:i] + bytes([data[i] ^ (1 << (b // n % 8))]) + data[i + 1 :]
        elif op == 8:
            data = data[: b % (n + 1)] if b % 3 else data[: max(0, n - 1)]
        elif op == 9:
            data = data + bytes(b % 9 or 4)
        elif op == 15 and n >= 4:
            i = (b % (n // 4)) * 4
            data = data[:i] + struct.pack("<f", [float("nan"), float("inf"), -3.4e38][b % 3]) + data[i + 4 :]
        elif op == 16 and n >= 16:
            i = (b % (n // 16)) * 16
            data = data[:i] + bytes(16) + data[i + 16 :]
        _set_blob(con, t, col, rowid, data)
    elif op == 10:  # a clip_arrays dtype string
        rows = _rows(con, "clip_arrays")
        if rows:
            con.execute("UPDATE clip_arrays SET dtype = ? WHERE rowid = ?", [DTYPES[b % len(DTYPES)], rows[a % len(rows)]])
    elif op == 11:  # a clip_arrays shape string
        rows = _rows(con, "clip_arrays")
        if rows:
            con.execute("UPDATE clip_arrays SET shape = ? WHERE rowid = ?", [SHAPES[b % len(SHAPES)], rows[a % len(rows)]])
    elif op == 12:  # delete rows (foreign keys off: orphans stay)
        rows = _rows(con, table)
        if rows:
            con.execute(f'DELETE FROM "{table}" WHERE rowid = ?', [rows[b % len(rows)]])
    elif op == 13:  # duplicate a row under another key
        rows = _rows(con, table)
        if rows:
            cols = _columns(con, table)
            key = {"sources": "id", "clips": "id", "snapshots": "id", "clip_snapshots": "clip_id",
                   "clip_arrays": "clip_id", "settings": "key", "schema_version": "version"}.get(table)
            if key not in cols:
                return
            other = [f'"{c}"' for c in cols if c != key]
            new_key = "'k' || rowid" if table == "settings" else f"(SELECT MAX(\"{key}\") FROM \"{table}\") + {1 + b % 5}"
            con.execute(
                f'INSERT OR IGNORE INTO "{table}" ("{key}", {", ".join(other)}) '
                f'SELECT {new_key}, {", ".join(other)} FROM "{table}" WHERE rowid = ?', [rows[b % len(rows)]]
            )
    elif op == 14:  # schema_version rewritten
        v = [0, 99, -1, "x", None, 2, 1][b % 7]
        if v is None:
            con.execute("DELETE FROM schema_version")
        else:
            con.execute("UPDATE OR IGNORE schema_version SET version = ? WHERE version = (SELECT MAX(version) FROM schema_version)", [v])
    elif op == 17:  # the motion hash itself
        rows = _rows(con, "clips")
        if rows and "motion_sha256" in _columns(con, "clips"):
            value = ["0" * 64, None, "", "A" * 64, hashlib.sha256(bytes([b % 256])).hexdigest()][b % 5]
            con.execute("UPDATE clips SET motion_sha256 = ? WHERE rowid = ?", [value, rows[a % len(rows)]])
    elif op == 18:  # ANALYZE: statistics tables SQLite adds itself (legitimate)
        con.execute("ANALYZE")
    elif op == 19:  # a settings value that is not JSON, or of the wrong type
        key = ["snapshot_mean_deg", "snapshot_max_deg", "starter_sha256", "ui"][a % 4]
        value = ["abc", "{", "-5", "1e999", '"15"', "[]", "NaN", "0", "[[[[" * 2000][b % 9]
        con.execute("INSERT OR REPLACE INTO settings (key, value) VALUES (?, ?)", [key, value])
    elif op == 20:  # the frames of a clip's packed snapshots: out of range, repeated, unsorted
        rows = con.execute("SELECT clip_id, n, frames FROM clip_snapshots").fetchall() if "clip_snapshots" in _tables(con) else []
        if rows:
            cid, n, frames = rows[a % len(rows)]
            if isinstance(frames, bytes) and len(frames) >= 4:
                k = len(frames) // 4
                vals = list(struct.unpack(f"<{k}i", frames[: 4 * k]))
                vals[b % k] = [-1, 10**9, vals[0], min(vals[-1] + 10**6, 2**31 - 1), 2**31 - 1][b % 5]
                con.execute("UPDATE clip_snapshots SET frames = ? WHERE clip_id = ?", [struct.pack(f"<{k}i", *vals), cid])
    elif op == 21:  # a clip's frame rate or frame count
        rows = _rows(con, "clips")
        if rows:
            col = ["fps", "n_frames", "stature", "duration", "n_snapshots", "library"][b % 6]
            value = ["abc", 0, -1, 1e308, 10**10, None, "user", 1.5][(a // 3 + b) % 8]
            con.execute(f'UPDATE OR IGNORE clips SET "{col}" = ? WHERE rowid = ?', [value, rows[a % len(rows)]])


def _tables(con: sqlite3.Connection) -> set[str]:
    return {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def mutate_db(seed: Path, dest: Path, ops) -> Path:
    """Copy ``seed`` to ``dest`` and apply ``ops``; an operation SQLite refuses is skipped."""
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(str(dest) + suffix).unlink(missing_ok=True)
    shutil.copyfile(seed, dest)
    con = sqlite3.connect(dest, isolation_level=None)
    try:
        con.execute("PRAGMA journal_mode = DELETE")  # the mutant is one file, as it is handed over
        for op, a, b in ops:
            try:
                con.execute("BEGIN")
                apply_op(con, op, a, b)
                con.execute("COMMIT")
            except sqlite3.Error:
                if con.in_transaction:
                    con.execute("ROLLBACK")
    finally:
        con.close()
    return dest


def seed_database(workdir: Path, mocap: Path | None) -> Path:
    """A real imported database (two small BVH takes, or two synthetic clips) in one file."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "seed.sqlite"
    for suffix in ("", "-wal", "-shm"):
        Path(str(path) + suffix).unlink(missing_ok=True)
    files = []
    if mocap is not None:
        files = [mocap / "bvh-other/xia-style-via-deep-motion-editing/angry_13_000.bvh",
                 mocap / "cmu-bvh-variants/animated-drawings/jumping_jacks.bvh"]
        files = [f for f in files if f.is_file()]
    with Database.open(path) as db:
        if files:
            report = import_paths(db, files)
            assert report.ok and len(report.imported) == len(files), report.failed
        else:
            import numpy as np

            from sketchanim.core import quat
            from sketchanim.core.clip import CanonicalClip
            from sketchanim.core.skeleton import Motion, canonical_skeleton, world_positions

            for seed in (1, 2):
                rng = np.random.default_rng(seed)
                rot = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.03, (60, 18, 3)), axis=0))
                root = np.cumsum(rng.normal(0.0, 0.01, (60, 3)), axis=0) + [0.0, 0.95, 0.0]
                m = Motion(canonical_skeleton(), rot, root, 60.0)
                clip = CanonicalClip(world_positions(m), 60.0, f"synthetic/{seed}.bvh", "bvh", m, {"pelvis": "Hips"})
                db.add_clip(clip, sha256=f"{seed:064x}")
    con = sqlite3.connect(path)
    con.execute("PRAGMA journal_mode = DELETE")  # folds the log in: the seed is one file
    con.execute("VACUUM")
    con.close()
    return path


def _file_sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line(exc: BaseException, path: Path) -> None:
    msg = str(exc)
    assert "\n" not in msg, f"message on more than one line: {msg!r}"
    assert str(path) in msg, f"message does not name the file: {msg!r}"
    assert len(msg) < 2000, f"message of {len(msg)} characters"


def check_db(path: Path, *, cli: bool = True) -> str:
    """Open ``path`` read-only and read everything a command would; returns the outcome.

    ``"ok"`` when everything read, ``"refused <Error>"`` for the first
    :class:`~sketchanim.storage.db.DatabaseError` (one line naming the file), ``"motion <Error>"``
    when only a clip's stored motion was refused. With ``cli``, ``sketchanim info --db path
    --json`` runs too and must exit 0 or 1 with one line on stderr. The file's bytes must be
    unchanged. Anything else raises.
    """
    from sketchanim.cli import main
    from sketchanim.storage.db import Database, DatabaseError, StoredMotionError

    before = _file_sha(path)
    outcome, info_read = "ok", False
    try:
        with Database.open(path, read_only=True) as db:
            db.info()
            info_read = True
            db.load_snapshots()
            for clip in db.clips():
                problem = db.motion_problem(clip.id)
                try:
                    db.clip_motion(clip.id)
                    db.clip_positions(clip.id, check=False)
                except StoredMotionError as exc:
                    _one_line(exc, path)
                    assert problem is not None, f"clip_motion refused what motion_problem passed: {exc}"
                    outcome = f"motion {type(exc).__name__}"
                else:
                    assert problem is None, f"motion_problem {problem!r} but clip_motion read it"
    except DatabaseError as exc:
        _one_line(exc, path)
        outcome = f"refused {type(exc).__name__}"
    if cli:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(["info", "--db", str(path), "--json"])
        text = err.getvalue().strip()
        assert "Traceback" not in text, text
        if rc == 0:
            assert not text, text
        else:
            assert rc == 1 and text.count("\n") == 0 and str(path) in text, (rc, text)
        # the command reads what Database.open and Database.info read: it refuses exactly then
        assert (rc == 0) == info_read, (rc, outcome, text)
    assert _file_sha(path) == before, "a read-only open changed the database file"
    return outcome


SCHEMA_OPS = (0, 1, 2, 3, 4, 5)  # refused at recognition, before any row is read


def random_ops(rng: random.Random) -> list[tuple[int, int, int]]:
    """One to four operations; schema changes (refused at once) one time in five, so that most
    inputs reach the rows and blobs."""
    data_ops = [op for op in range(N_OPS) if op not in SCHEMA_OPS]
    return [
        (rng.choice(SCHEMA_OPS) if rng.random() < 0.2 else rng.choice(data_ops), rng.randrange(1 << 16), rng.randrange(1 << 16))
        for _ in range(rng.randint(1, 4))
    ]


def db_fuzz(seed_db: Path, rng: random.Random, workdir: Path) -> tuple[list, str]:
    """One fuzzed database for bench/fuzz_long.py: ``(ops, outcome)``.

    ``ops`` rebuild the input (:func:`mutate_db` on ``seed_db``, the file that
    :func:`seed_database` made); ``outcome`` is :func:`check_db`'s. A failure raises (an
    AssertionError, or the unexpected exception itself).
    """
    ops = random_ops(rng)
    path = mutate_db(seed_db, Path(workdir) / "mutant.sqlite", ops)
    return ops, check_db(path)
