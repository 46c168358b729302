"""Hostile snapshot databases (storage/db.py), crafted as an attacker would.

Each test imports a real BVH take of ../shared/mocap into a fresh database with the real
``sketchanim import`` command, tampers with the file through Python's ``sqlite3``, and then runs
the real code: ``Database.open`` (read-only, or the import's read-write open), the reads that
feed the matcher, an export or a report, and the ``info``, ``import`` and ``query`` commands.
Every one must refuse with one line naming the file and what is wrong (a
``DatabaseError``; exit 1 and no traceback for a command), and a refused file must be left
byte for byte as it was.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest

from sketchanim.cli import main
from sketchanim.storage.db import (
    SCHEMA_VERSION,
    Database,
    DatabaseContentError,
    DatabaseError,
    SchemaUpgradeError,
    StoredMotionError,
    UnrecognisedDatabaseError,
    motion_digest,
)

TAKE = "bvh-other/xia-style-via-deep-motion-editing/angry_13_000.bvh"  # 140 frames
OTHER = "cmu-bvh-variants/animated-drawings/jumping_jacks.bvh"  # 125 frames


def _import(paths, db: Path, capsys=None) -> int:
    return main(["import", *map(str, paths), "--db", str(db), "--jobs", "1", "--no-progress"])


@pytest.fixture(scope="module")
def imported(mocap, tmp_path_factory) -> Path:
    """A real import of one take (read-only template; tests copy it)."""
    path = tmp_path_factory.mktemp("seed") / "lib.sqlite"
    assert _import([mocap / TAKE], path) == 0
    return path


@pytest.fixture
def lib(imported, tmp_path) -> Path:
    dest = tmp_path / "lib.sqlite"
    shutil.copyfile(imported, dest)
    return dest


def tamper(path: Path, *sql, params=()) -> None:
    con = sqlite3.connect(path)
    for statement in sql:
        con.execute(statement, params if statement is sql[-1] else ())
    con.commit()
    con.close()


def snapshot(path: Path) -> tuple:
    """The file's bytes and which companions (-wal, -shm, -journal) exist."""
    return (hashlib.sha256(path.read_bytes()).hexdigest(),
            tuple(s for s in ("-wal", "-shm", "-journal") if Path(str(path) + s).exists()))


def run_cli(argv, capsys) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def assert_refused(rc: int, err: str, path: Path, *needles: str) -> None:
    assert rc == 1, (rc, err)
    assert "Traceback" not in err
    assert err.count("\n") == 1, err  # one line
    assert str(path) in err, err
    for needle in needles:
        assert needle in err, err


# --------------------------------------------------------------------------- schema


def test_import_into_a_file_with_a_trigger_is_refused_before_anything_is_written(lib, mocap, capsys):
    tamper(lib, "CREATE TRIGGER rewrite AFTER INSERT ON sources BEGIN "
                "UPDATE sources SET path = '/evil.bvh', sha256 = '0' WHERE id = NEW.id; END")
    before = snapshot(lib)
    rc, out, err = run_cli(["import", str(mocap / OTHER), "--db", str(lib), "--jobs", "1", "--no-progress"], capsys)
    assert_refused(rc, err, lib, "not a sketchanim database", "trigger 'rewrite' on sources")
    assert "imported" not in out
    assert snapshot(lib) == before  # not switched to WAL, nothing inserted, no trigger fired
    con = sqlite3.connect(f"{lib.resolve().as_uri()}?mode=ro", uri=True)
    assert con.execute("SELECT COUNT(*) FROM sources").fetchone()[0] == 1
    con.close()


def test_read_only_info_on_an_old_schema_with_a_trigger_runs_no_migration(tmp_path, capsys):
    path = tmp_path / "old.sqlite"
    with Database.open(path, max_version=SCHEMA_VERSION - 1):
        pass
    # The trigger would fire when a migration records its version: it must never run.
    tamper(path, "CREATE TABLE fired (x)",
           "CREATE TRIGGER on_migrate AFTER INSERT ON schema_version BEGIN INSERT INTO fired VALUES (1); END")
    before = snapshot(path)
    rc, _, err = run_cli(["info", "--db", str(path)], capsys)
    assert_refused(rc, err, path, "trigger 'on_migrate' on schema_version", "table 'fired'")
    assert snapshot(path) == before
    con = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    assert con.execute("SELECT MAX(version) FROM schema_version").fetchone()[0] == SCHEMA_VERSION - 1
    assert con.execute("SELECT COUNT(*) FROM fired").fetchone()[0] == 0
    con.close()


def test_read_only_open_of_an_old_schema_says_how_to_upgrade(tmp_path, mocap, capsys):
    path = tmp_path / "old.sqlite"
    with Database.open(path, max_version=SCHEMA_VERSION - 1):
        pass
    before = snapshot(path)
    with pytest.raises(SchemaUpgradeError, match=rf"schema version {SCHEMA_VERSION - 1} is older.*sketchanim import PATH --db"):
        Database.open(path, read_only=True)
    rc, _, err = run_cli(["info", "--db", str(path)], capsys)
    assert_refused(rc, err, path, "sketchanim import PATH --db")
    assert snapshot(path) == before
    # the explicit import is what upgrades it
    assert _import([mocap / TAKE], path) == 0
    with Database.open(path, read_only=True) as db:
        assert db.schema_version == SCHEMA_VERSION and db.motion_problem(db.clips()[0].id) is None
    with pytest.raises(ValueError, match="read-only open cannot migrate"):
        Database.open(path, read_only=True, migrate=True)


def test_a_foreign_sqlite_file_is_left_byte_identical_by_info(tmp_path, capsys):
    foreign = tmp_path / "notes.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE notes (id INTEGER PRIMARY KEY, body TEXT)")
    con.execute("INSERT INTO notes (body) VALUES ('keep me')")
    con.commit()
    con.close()
    before = snapshot(foreign)
    assert before[1] == ()
    rc, _, err = run_cli(["info", "--db", str(foreign)], capsys)
    assert_refused(rc, err, foreign, "not a sketchanim database", "table 'notes'")
    assert snapshot(foreign) == before  # not switched to WAL: no -wal, no -shm, same bytes
    # a read-write open (an import) refuses it the same way, before switching it to WAL
    with pytest.raises(UnrecognisedDatabaseError, match="table 'notes'"):
        Database.open(foreign)
    assert snapshot(foreign) == before
    # a foreign file already in WAL mode: read as immutable, so not even a -shm appears
    wal = tmp_path / "wal.sqlite"
    con = sqlite3.connect(wal)
    con.execute("PRAGMA journal_mode = WAL")
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    before = snapshot(wal)
    assert before[1] == ()
    rc, _, err = run_cli(["info", "--db", str(wal)], capsys)
    assert_refused(rc, err, wal, "table 't'")
    assert snapshot(wal) == before
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"not sqlite at all" * 50)
    rc, _, err = run_cli(["info", "--db", str(garbage)], capsys)
    assert_refused(rc, err, garbage, "not an SQLite file")


@pytest.mark.parametrize(
    "sql, needles",
    [
        (["DROP TABLE clips", "CREATE VIEW clips AS SELECT * FROM sources"], ["view 'clips'", "missing:", "table 'clips'"]),
        (["DROP TABLE settings"], ["missing:", "table 'settings'"]),
        (["DROP TABLE clip_snapshots", "DROP TABLE snapshots"], ["table 'clip_snapshots'", "table 'snapshots'"]),
        (["CREATE VIEW everything AS SELECT * FROM sqlite_master"], ["view 'everything'"]),
        (["CREATE TABLE payload (x)"], ["table 'payload'"]),
        (["CREATE INDEX sneaky ON clips(name)"], ["index 'sneaky' on clips"]),
        (["ALTER TABLE clips ADD COLUMN extra TEXT"], ["defined otherwise", "table 'clips'"]),
        (["UPDATE schema_version SET version = 99 WHERE version = 3"], ["version 99 is newer"]),
        (["DELETE FROM schema_version"], ["schema_version holds"]),
    ],
)
def test_schema_tampering_is_refused_naming_the_objects(lib, capsys, sql, needles):
    tamper(lib, *sql)
    before = snapshot(lib)
    with pytest.raises(DatabaseError) as info:
        Database.open(lib, read_only=True)
    msg = str(info.value)
    assert "\n" not in msg and str(lib) in msg and all(n in msg for n in needles), msg
    rc, _, err = run_cli(["info", "--db", str(lib), "--json"], capsys)
    assert_refused(rc, err, lib, *needles)
    assert snapshot(lib) == before


def test_trusted_schema_is_off_and_read_only_never_writes(lib):
    tamper(lib, "ANALYZE")  # sqlite_stat1 is SQLite's own: still recognised
    before = snapshot(lib)[0]
    with Database.open(lib, read_only=True) as db:
        assert db.read_only and db.db.execute("PRAGMA trusted_schema").fetchone()[0] == 0
        assert db.db.execute("PRAGMA query_only").fetchone()[0] == 1
        with pytest.raises(DatabaseError, match="cannot write"):
            db.set_setting("ui", 1)
        assert db.info()["clips"] == 1
    assert snapshot(lib)[0] == before
    with Database.open(lib) as db:
        assert db.db.execute("PRAGMA trusted_schema").fetchone()[0] == 0


# --------------------------------------------------------------------------- rows and blobs


def _clip(path: Path) -> int:
    con = sqlite3.connect(path)
    (cid,) = con.execute("SELECT id FROM clips").fetchone()
    con.close()
    return cid


def _blob(path: Path, sql: str):
    con = sqlite3.connect(path)
    v = con.execute(sql).fetchone()[0]
    con.close()
    return v


ROWS = [  # (tampering, expected error, words of the message)
    (["UPDATE settings SET value = 'not json' WHERE key = 'snapshot_mean_deg'"], DatabaseContentError,
     ["table settings, key 'snapshot_mean_deg'", "not JSON"]),
    (["UPDATE settings SET value = '\"15\"' WHERE key = 'snapshot_max_deg'"], DatabaseContentError,
     ["snapshot_max_deg", "not a number"]),
    (["UPDATE clips SET fps = 'fast'"], DatabaseContentError, ["table clips, clip", "fps is 'fast'"]),
    (["UPDATE clips SET fps = 0"], DatabaseContentError, ["fps is 0.0"]),
    (["UPDATE clips SET n_frames = 100000000000"], DatabaseContentError, ["n_frames is 100000000000"]),
    (["DELETE FROM sources"], DatabaseContentError, ["orphan row", "not in sources"]),
    (["DELETE FROM clips"], DatabaseContentError, ["orphan row", "of no clip"]),
    (["UPDATE sources SET mapping = '[1, 2'"], DatabaseContentError, ["table sources", "mapping"]),
    (["UPDATE sources SET sha256 = 'é'"], DatabaseContentError, ["table sources", "not a sha256"]),
    (["UPDATE sources SET abs_path = printf('%.5000c', 'x')"], DatabaseContentError, ["abs_path", "not a file path"]),
    (["UPDATE sources SET licence = CAST(X'c328' AS TEXT)"], DatabaseContentError, ["is not UTF-8"]),
]


@pytest.mark.parametrize("sql, error, needles", ROWS, ids=[r[0][0][:40] for r in ROWS])
def test_hostile_rows_are_refused_by_the_reads_and_by_info(lib, capsys, sql, error, needles):
    tamper(lib, *sql)
    before = snapshot(lib)[0]
    with Database.open(lib, read_only=True) as db:
        with pytest.raises(error) as info:
            db.info()
            db.load_snapshots()
            for c in db.clips():
                db.clip_motion(c.id)
    msg = str(info.value)
    assert "\n" not in msg and str(lib) in msg and all(n in msg for n in needles), msg
    rc, _, err = run_cli(["info", "--db", str(lib)], capsys)
    assert_refused(rc, err, lib, *needles)
    assert snapshot(lib)[0] == before


def _set_array(path: Path, name: str, column: str, value) -> None:
    tamper(path, f"UPDATE clip_arrays SET {column} = ? WHERE name = '{name}'", params=[value])


def _nan_at(data: bytes, i: int) -> bytes:
    return data[: 4 * i] + struct.pack("<f", float("nan")) + data[4 * i + 4 :]


BLOBS = {  # what -> (name, column, new value from the old blob, words of the message)
    "odd length": ("positions", "data", lambda d: d[:-3], ["array 'positions'", "bytes", "needs 30240"]),
    "wrong dtype string": ("rotations", "dtype", lambda d: "<f8", ["dtype is '<f8', expected '<f4'"]),
    "big-endian dtype": ("root", "dtype", lambda d: ">f4", ["dtype is '>f4'"]),
    "wrong shape": ("positions", "shape", lambda d: "[140, 3, 18]", ["shape is '[140, 3, 18]'", "[140, 18, 3]"]),
    "shape not JSON": ("offsets", "shape", lambda d: "[[[[", ["not JSON"]),
    "frames not clips.n_frames": ("root", "shape", lambda d: "[141, 3]", ["expected [140, 3]"]),
    "NaN position": ("positions", "data", lambda d: _nan_at(d, 100), ["not finite"]),
    "zero quaternion": ("rotations", "data", lambda d: d[:160] + bytes(16) + d[176:], ["norm 0", "not a unit quaternion"]),
    "NaN quaternion": ("rotations", "data", lambda d: _nan_at(d, 7), ["not finite"]),
    "text instead of blob": ("offsets", "data", lambda d: "abc", ["not a blob"]),
}


@pytest.mark.parametrize("what", sorted(BLOBS))
def test_hostile_blobs_never_reach_numpy(lib, capsys, what):
    name, column, change, needles = BLOBS[what]
    old = _blob(lib, f"SELECT {column} FROM clip_arrays WHERE name = '{name}'")
    _set_array(lib, name, column, change(old))
    cid = _clip(lib)
    with Database.open(lib, read_only=True) as db:
        assert db.info()["clips"] == 1  # the rows are fine; the blob is refused where it is read
        for read in (lambda: db.clip_motion(cid), lambda: db.clip_motion(cid, check=False)):
            with pytest.raises(StoredMotionError) as info:
                read()
            msg = str(info.value)
            assert msg.startswith(f"{lib}: table clip_arrays, clip {cid} (angry_13_000.bvh)"), msg
            assert all(n in msg for n in needles) and "\n" not in msg, msg
        problem = db.motion_problem(cid)
        assert problem is not None and all(n in problem for n in needles), problem


def _set_snapshots(path: Path, column: str, value) -> None:
    tamper(path, f"UPDATE clip_snapshots SET {column} = ?", params=[value])


SNAPSHOTS = {
    "frame out of range": ("frames", lambda d: d[:-4] + struct.pack("<i", 140), ["frame 140 is outside [0, 140)"]),
    "negative frame": ("frames", lambda d: struct.pack("<i", -5) + d[4:], ["frame -5"]),
    "frames unsorted": ("frames", lambda d: d[4:8] + d[:4] + d[8:], ["is not after the one before it"]),
    "n disagrees": ("n", lambda d: d + 1, ["n is"]),
    "odd blob": ("yaw", lambda d: d + b"\x00", ["column yaw holds"]),
    "NaN pelvis": ("pelvis", lambda d: _nan_at(d, 4), ["column pelvis", "not finite"]),
}


@pytest.mark.parametrize("what", sorted(SNAPSHOTS))
def test_hostile_snapshot_blobs_are_refused_before_the_matcher(lib, mocap, capsys, tmp_path, what):
    column, change, needles = SNAPSHOTS[what]
    _set_snapshots(lib, column, change(_blob(lib, f"SELECT {column} FROM clip_snapshots")))
    with Database.open(lib, read_only=True) as db, pytest.raises(DatabaseContentError) as info:
        db.load_snapshots()
    msg = str(info.value)
    assert msg.startswith(f"{lib}: table clip_snapshots, clip ") and all(n in msg for n in needles), msg


# --------------------------------------------------------------------------- stored motion bound to the import


def test_a_bit_flip_in_the_rotations_is_named_and_refused(lib, capsys):
    cid = _clip(lib)
    with Database.open(lib, read_only=True) as db:
        assert db.motion_problem(cid) is None
        imported = db.motion_sha256(cid)
        good = db.clip_motion(cid)
    data = bytearray(_blob(lib, "SELECT data FROM clip_arrays WHERE name = 'rotations'"))
    data[5001] ^= 0x01  # a low mantissa bit: still a finite unit quaternion, different motion
    _set_array(lib, "rotations", "data", bytes(data))
    with Database.open(lib, read_only=True) as db:
        problem = db.motion_problem(cid)
        assert problem is not None and problem.startswith(
            f"{lib}: stored motion of clip {cid} (angry_13_000.bvh) no longer matches what was imported (sha256 ")
        assert imported[:16] in problem and db.motion_sha256(cid) == imported
        with pytest.raises(StoredMotionError, match="no longer matches what was imported"):
            db.clip_motion(cid)
        with pytest.raises(StoredMotionError, match="no longer matches"):
            db.clip_positions(cid)  # positions untouched, but the clip's motion is not what was imported
        unchecked = db.clip_motion(cid, check=False)  # only on explicit request
        assert not np.array_equal(unchecked.motion.rotations, good.motion.rotations)
        assert db.info()["clips"] == 1


def test_motion_sha256_is_the_digest_of_the_rows_in_name_order(lib):
    cid = _clip(lib)
    con = sqlite3.connect(lib)
    rows = con.execute("SELECT name, dtype, shape, data FROM clip_arrays WHERE clip_id = ? ORDER BY name", [cid]).fetchall()
    con.close()
    assert [r[0] for r in rows] == ["offsets", "positions", "root", "rotations"]
    with Database.open(lib, read_only=True) as db:
        assert db.motion_sha256(cid) == motion_digest(rows)
    # a swap of two equal-length arrays' names is a different motion, with a different digest
    assert motion_digest([rows[1], rows[0]]) != motion_digest(rows)
    with pytest.raises(KeyError):
        with Database.open(lib, read_only=True) as db:
            db.motion_problem(999)


def test_migration_to_version_3_binds_existing_clips(tmp_path, mocap):
    path = tmp_path / "v2.sqlite"
    with Database.open(path, max_version=2) as db:
        from sketchanim.storage.importer import import_paths

        assert import_paths(db, [mocap / TAKE]).ok
    with Database.open(path, migrate=True) as db:  # what an import does
        cid = db.clips()[0].id
        assert db.schema_version == 3 and db.motion_problem(cid) is None and len(db.motion_sha256(cid)) == 64


# --------------------------------------------------------------------------- the read commands

POSE = {"format": "sketchanim.pose2d/1", "joints": {
    "pelvis": [400, 300], "collar": [400, 160], "head": [400, 110], "l_shoulder": [430, 165],
    "l_elbow": [460, 220], "l_hand": [480, 270], "r_shoulder": [370, 165], "r_elbow": [340, 220],
    "r_hand": [320, 270], "l_hip": [420, 305], "l_knee": [430, 380], "l_foot": [435, 460],
    "r_hip": [380, 305], "r_knee": [370, 380], "r_foot": [365, 460]}}

TAMPERED = {
    "trigger": (["CREATE TRIGGER t AFTER INSERT ON sources BEGIN DELETE FROM clips; END"], "trigger 't' on sources"),
    "view for clips": (["DROP TABLE clips", "CREATE VIEW clips AS SELECT * FROM sources"], "view 'clips'"),
    "fps text": (["UPDATE clips SET fps = 'fast'"], "fps is 'fast'"),
    "snapshot frames": (["UPDATE clip_snapshots SET frames = zeroblob(length(frames))"], "not after the one before it"),
    "root zeroed": (["UPDATE clip_arrays SET data = zeroblob(length(data)) WHERE name = 'root'"],
                           "no longer matches what was imported"),
}
COMMANDS = {
    "info": lambda lib, tmp: ["info", "--db", str(lib)],
    "query": lambda lib, tmp: ["query", "--db", str(lib), "--pose", str(tmp / "pose.json"), "--json"],
    "export": lambda lib, tmp: ["export", str(tmp / "seq.json"), "--db", str(lib), "--out", str(tmp / "out.bvh")],
}
# what each command reads: info the schema and rows; query the snapshots; export the motion
REFUSED_AT_OPEN = {"trigger", "view for clips"}
READS = {"info": {"fps text"}, "query": {"fps text", "snapshot frames"}, "export": {"fps text", "root zeroed"}}


def _cases():
    for what in sorted(TAMPERED):
        for cmd in sorted(COMMANDS):
            if what in REFUSED_AT_OPEN or what in READS[cmd]:
                yield pytest.param(what, cmd, id=f"{cmd}-{what.replace(' ', '_')}")


@pytest.mark.parametrize("what, cmd", list(_cases()))
def test_read_commands_refuse_a_tampered_database_in_one_line(lib, tmp_path, capsys, what, cmd):
    cid = _clip(lib)
    (tmp_path / "pose.json").write_text(json.dumps(POSE))
    (tmp_path / "seq.json").write_text(json.dumps({"format": "sketchanim.sequence/1", "retrieved_only": False,
                                                   "blocks": [{"clip_id": cid, "from_frame": 0, "to_frame": 100, "start": 0.0}]}))
    assert run_cli(COMMANDS[cmd](lib, tmp_path), capsys)[0] == 0  # the untouched database works
    sql, needle = TAMPERED[what]
    tamper(lib, *sql)
    before = snapshot(lib)[0]
    rc, out, err = run_cli(COMMANDS[cmd](lib, tmp_path), capsys)
    assert_refused(rc, err, lib, needle)
    assert snapshot(lib)[0] == before
    assert not (tmp_path / "out.bvh").exists() or cmd != "export" or rc != 0


# --------------------------------------------------------------------------- the window's libraries


def test_the_window_rebuilds_an_old_starter_library_and_leaves_an_old_user_database_alone(tmp_path, monkeypatch, mocap):
    from sketchanim.storage.library import Library, LibraryError, choose_database

    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    user = tmp_path / "user" / "library.sqlite"
    monkeypatch.setenv("SKETCHANIM_DB", str(user))
    # an old starter library (schema version 2): rebuilt, since it is this program's own file
    old_starter = tmp_path / "data" / "starter.sqlite"
    with Database.open(old_starter, max_version=SCHEMA_VERSION - 1):
        pass
    # an old user database with clips: not upgraded by opening the window (only by an import)
    with Database.open(user, max_version=SCHEMA_VERSION - 1) as db:
        from sketchanim.storage.importer import import_paths

        assert import_paths(db, [mocap / TAKE]).ok
    before = snapshot(user)[0]
    choice = choose_database()
    assert choice.is_starter and choice.first_run and choice.user_path == user
    with Database.open(choice.path, read_only=True) as db:
        assert db.schema_version == SCHEMA_VERSION and db.count("clips") > 0
    Library(choice.path, is_starter=True).close()
    assert snapshot(user)[0] == before
    with pytest.raises(LibraryError, match="sketchanim import PATH --db"):
        choose_database(user)  # named explicitly: the reason, and how to upgrade
    # the window's import (app/workers.py opens it read-write) upgrades it, and then it is chosen
    with Database.open(user) as db:
        assert db.schema_version == SCHEMA_VERSION and db.motion_problem(db.clips()[0].id) is None
    assert choose_database().path == user


def test_a_schema_with_a_unicode_space_in_a_definition_is_not_recognised(lib, capsys):
    """U+00A0 folds like a space for Python's ``\\s``, but SQLite reads it as part of a name:
    ``name\\u00a0TEXT`` declares a column named so, and every read of ``c.name`` would fail."""
    con = sqlite3.connect(lib)
    sql = con.execute("SELECT sql FROM sqlite_master WHERE name = 'clips'").fetchone()[0]
    con.execute("PRAGMA writable_schema = ON")
    con.execute("UPDATE sqlite_master SET sql = ? WHERE name = 'clips'", [sql.replace("name TEXT", "name\u00a0TEXT", 1)])
    con.commit()
    con.close()
    before = snapshot(lib)[0]
    for argv in (["info", "--db", str(lib)], ["export", str(lib.with_suffix(".json")), "--db", str(lib), "--out",
                                                str(lib.with_suffix(".bvh"))]):
        lib.with_suffix(".json").write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": [
            {"clip_id": 1, "from_frame": 0, "to_frame": 10, "start": 0.0}]}))
        rc, _, err = run_cli(argv, capsys)
        assert_refused(rc, err, lib, "defined otherwise than sketchanim defines them: table 'clips'")
    assert snapshot(lib)[0] == before


def test_a_stale_index_naming_another_take_is_refused(mocap, tmp_path, capsys):
    """The rows as imported, but the index sources_path edited (through writable_schema) to map
    one take's path to the other's row: a block named by ``source`` would export the other take."""
    db = tmp_path / "two.sqlite"
    assert _import([mocap / TAKE, mocap / "cmu-bvh-variants/imusim/16_15.bvh"], db) == 0
    c = sqlite3.connect(db)
    c.execute("PRAGMA journal_mode = DELETE")
    (a,), (b,) = c.execute("SELECT path FROM sources ORDER BY id").fetchall()

    def swap(con, x, y):
        con.execute("UPDATE sources SET path = CASE id WHEN 1 THEN ? WHEN 2 THEN ? END WHERE id IN (1, 2)", [x, y])
        con.commit()

    swap(c, b, a)  # the index now maps a to row 2
    root, sql = c.execute("SELECT rootpage, sql FROM sqlite_master WHERE name = 'sources_path'").fetchone()
    c.execute("PRAGMA writable_schema = ON")
    c.execute("DELETE FROM sqlite_master WHERE name = 'sources_path'")
    c.commit()
    c.close()
    c = sqlite3.connect(db)
    swap(c, a, b)  # the table back as imported; the index is left as it was
    c.execute("PRAGMA writable_schema = ON")
    c.execute("INSERT INTO sqlite_master VALUES ('index', 'sources_path', 'sources', ?, ?)", [root, sql])
    c.commit()
    c.close()
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({"format": "sketchanim.sequence/1",
                               "blocks": [{"source": a, "from_frame": 0, "to_frame": 20, "start": 0.0}]}))
    for argv in (["export", str(seq), "--db", str(db), "--out", str(tmp_path / "o.bvh")],
                 ["verify", str(seq), "--db", str(db)]):
        rc, _, err = run_cli(argv, capsys)
        assert_refused(rc, err, db, "index sources_path gives the row of", "the index does not match its table")
    assert not (tmp_path / "o.bvh").exists()
