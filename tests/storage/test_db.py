"""The SQLite snapshot store (storage/db.py) on synthetic clips."""

import sqlite3

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core import snapshots as snap
from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import Motion, canonical_skeleton, world_positions
from sketchanim.storage import db as dbmod
from sketchanim.storage.db import (
    SCHEMA_VERSION,
    AlreadyPresentError,
    Database,
    DatabaseError,
    DatabaseNotFoundError,
    SchemaTooNewError,
)


def synthetic_clip(n_frames=400, seed=0, scale=1.0, source="synthetic/walk.bvh", fps=120.0):
    rng = np.random.default_rng(seed)
    rot = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.03, (n_frames, 18, 3)), axis=0))
    root = np.cumsum(rng.normal(0.0, 0.01, (n_frames, 3)), axis=0) + [0.0, 0.95 * scale, 0.0]
    m = Motion(canonical_skeleton(canonical_skeleton().offsets * scale), rot, root, fps)
    return CanonicalClip(world_positions(m), fps, source, "bvh", m, {"pelvis": "Hips"}, "cm", 0.01, "y", ("w1",))


@pytest.fixture
def db(tmp_path):
    with Database.open(tmp_path / "lib.sqlite") as d:
        yield d


def test_new_database_is_wal_at_the_current_schema(db, tmp_path):
    assert db.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.schema_version == SCHEMA_VERSION == len(dbmod.MIGRATIONS)
    assert db.snapshot_thresholds() == (15.0, 45.0)
    info = db.info()
    assert (info["clips"], info["frames"], info["snapshots"], info["sources"]) == (0, 0, 0, 0)
    empty = db.load_snapshots()
    assert empty.positions.shape == (0, 18, 3) and len(empty) == 0


def test_add_clip_stores_motion_and_snapshots(db):
    clip = synthetic_clip()
    cid = db.add_clip(clip, sha256="a" * 64, library="user")
    frames = snap.select_frames(clip.motion.rotations)
    body, yaw, pelvis = snap.normalise(clip.positions, frames, 1.55)

    s = db.load_snapshots()
    assert s.positions.dtype == np.float32 and s.positions.flags.c_contiguous and s.positions.shape == (len(frames), 18, 3)
    assert s.clip_ids.dtype == np.int32 and s.frames.dtype == np.int32 and s.yaw.dtype == np.float32
    np.testing.assert_array_equal(s.frames, frames)
    np.testing.assert_array_equal(s.clip_ids, cid)
    np.testing.assert_array_equal(s.positions, body)
    np.testing.assert_array_equal(s.yaw, yaw)
    np.testing.assert_array_equal(s.pelvis, pelvis)

    info = db.clip(cid)
    assert (info.n_frames, info.fps, info.library, info.n_snapshots, info.name) == (400, 120.0, "user", len(frames), "walk")
    assert info.duration == pytest.approx(399 / 120.0)
    assert info.stature == pytest.approx(1.55)
    src = db.sources()[0]
    assert src["sha256"] == "a" * 64 and src["mapping"] == {"pelvis": "Hips"} and src["warnings"] == ["w1"]
    assert (src["units"], src["scale_to_m"], src["up_axis"], src["format"]) == ("cm", 0.01, "y", "bvh")

    # The per-row table agrees with the packed blobs.
    rows = db.db.execute("SELECT frame, yaw, pelvis_y, positions FROM snapshots ORDER BY frame").fetchall()
    assert [r[0] for r in rows] == list(frames)
    np.testing.assert_array_equal(np.frombuffer(rows[3][3], "<f4").reshape(18, 3), body[3])
    assert rows[2][2] == pytest.approx(float(pelvis[2, 1]))


def test_clip_motion_round_trip(db):
    clip = synthetic_clip(seed=2, scale=1.2)
    cid = db.add_clip(clip, sha256="b" * 64)
    back = db.clip_motion(cid)
    np.testing.assert_allclose(back.positions, clip.positions, atol=1e-5)
    assert back.positions.shape == (400, 18, 3) and back.fps == 120.0 and back.source == "synthetic/walk.bvh"
    np.testing.assert_allclose(world_positions(back.motion), clip.positions, atol=1e-5)
    np.testing.assert_allclose(back.motion.skeleton.offsets, clip.motion.skeleton.offsets, atol=1e-7)
    assert db.clip_positions(cid).dtype == np.float32
    assert db.clip(cid).stature == pytest.approx(1.55 * 1.2)
    assert db.clip_by_source("synthetic/walk.bvh").id == cid
    with pytest.raises(KeyError, match="no clip with id 99"):
        db.clip_motion(99)


def test_taller_actor_same_body_frame_poses(db):
    a = db.add_clip(synthetic_clip(seed=4), sha256="1" * 64)
    b = db.add_clip(synthetic_clip(seed=4, scale=1.3, source="tall.bvh"), sha256="2" * 64)
    s = db.load_snapshots()
    np.testing.assert_allclose(s.positions[s.clip_ids == a], s.positions[s.clip_ids == b], atol=1e-5)


def test_positions_only_clip(db):
    clip = synthetic_clip(seed=6)
    bare = CanonicalClip(clip.positions, 30.0, "bare.bvh", "starter")
    cid = db.add_clip(bare, sha256="c" * 64, library="starter")
    assert db.clip_motion(cid).motion is None
    assert db.info()["clips_starter"] == 1
    assert db.clip(cid).stature == pytest.approx(1.55, abs=1e-6)
    assert db.clip(cid).n_snapshots >= 1


def test_duplicate_content_is_refused_and_nothing_written(db):
    db.add_clip(synthetic_clip(), sha256="d" * 64)
    before = (db.count("clips"), db.count("snapshots"), db.count("clip_arrays"))
    with pytest.raises(AlreadyPresentError, match="already imported"):
        db.add_clip(synthetic_clip(seed=9, source="other.bvh"), sha256="d" * 64)
    assert (db.count("clips"), db.count("snapshots"), db.count("clip_arrays")) == before


def test_library_labels_and_filter(db):
    u = db.add_clip(synthetic_clip(seed=1), sha256="e" * 64)
    s = db.add_clip(synthetic_clip(seed=2, source="starter/wave"), sha256="f" * 64, library="starter")
    assert [c.id for c in db.clips(library="starter")] == [s]
    assert set(np.unique(db.load_snapshots(library="user").clip_ids)) == {u}
    info = db.info()
    assert (info["clips"], info["clips_starter"], info["clips_user"]) == (2, 1, 1)
    assert info["frames"] == 800 and info["hours"] == pytest.approx(800 / 120 / 3600)
    with pytest.raises(ValueError, match="library"):
        db.add_clip(synthetic_clip(), sha256="0" * 64, library="bogus")


def test_thresholds_are_stored_and_rebuild_snapshots(db):
    cid = db.add_clip(synthetic_clip(seed=3), sha256="9" * 64)
    n15 = db.clip(cid).n_snapshots
    total = db.set_snapshot_thresholds(5.0, 20.0)
    assert db.snapshot_thresholds() == (5.0, 20.0)
    expected = snap.select_frames(db.clip_motion(cid).motion.rotations, mean_deg=5.0, max_deg=20.0)
    assert total == db.clip(cid).n_snapshots == len(expected) > n15
    np.testing.assert_array_equal(db.load_snapshots().frames, expected)
    assert db.count("snapshots") == len(expected)


def test_remove_source_cascades(db):
    db.add_clip(synthetic_clip(seed=1), sha256="7" * 64)
    keep = db.add_clip(synthetic_clip(seed=2, source="b.bvh"), sha256="8" * 64)
    db.remove_source(db.sources()[0]["id"])
    assert db.count("clips") == 1 and db.count("clip_arrays") == 4
    assert set(np.unique(db.load_snapshots().clip_ids)) == {keep}
    assert db.count("snapshots") == db.clip(keep).n_snapshots


def test_remove_library(db):
    db.add_clip(synthetic_clip(seed=1), sha256="3" * 64)
    db.add_clip(synthetic_clip(seed=2, source="starter/wave"), sha256="4" * 64, library="starter")
    db.add_clip(synthetic_clip(seed=3, source="starter/walk"), sha256="6" * 64, library="starter")
    assert db.remove_library("starter") == 2
    assert [c.library for c in db.clips()] == ["user"] and db.count("sources") == 1
    assert db.count("snapshots") == db.clips()[0].n_snapshots


def test_old_version_migrates(tmp_path):
    path = tmp_path / "old.sqlite"
    clip = synthetic_clip(seed=5)
    # A version-1 database: no packed snapshot table yet, snapshots only as rows.
    with Database.open(path, max_version=1) as old:
        assert old.schema_version == 1 and not old.db["clip_snapshots"].exists()
        prepared = dbmod.prepare_clip(clip, sha256="5" * 64)
        with old.db.atomic():
            sid = old.db["sources"].insert(dict(prepared.source, imported_at="2020-01-01T00:00:00+00:00")).last_pk
            row = {k: v for k, v in prepared.clip.items() if k != "motion_sha256"}  # a version-3 column
            cid = old.db["clips"].insert(dict(row, source_id=sid)).last_pk
            old.db["clip_arrays"].insert_all(
                {"clip_id": cid, "name": k, "dtype": d, "shape": sh, "data": b} for k, (d, sh, b) in prepared.arrays.items()
            )
            for f, y, p, b in zip(prepared.snap_frames, prepared.snap_yaw, prepared.snap_pelvis, prepared.snap_positions):
                old.db["snapshots"].insert(
                    {"clip_id": cid, "frame": int(f), "yaw": float(y), "pelvis_x": float(p[0]), "pelvis_y": float(p[1]),
                     "pelvis_z": float(p[2]), "positions": b.tobytes()}
                )
    with Database.open(path) as new:
        assert new.schema_version == SCHEMA_VERSION
        versions = [r[0] for r in new.db.execute("SELECT version FROM schema_version ORDER BY version")]
        assert versions == list(range(1, SCHEMA_VERSION + 1))
        s = new.load_snapshots()
        np.testing.assert_array_equal(s.frames, prepared.snap_frames)
        np.testing.assert_array_equal(s.positions, prepared.snap_positions)
        np.testing.assert_array_equal(s.yaw, prepared.snap_yaw)
        np.testing.assert_allclose(s.pelvis, prepared.snap_pelvis)
        # version 3 bound the stored motion to what was imported
        assert new.motion_sha256(cid) == prepared.clip["motion_sha256"] and new.motion_problem(cid) is None


def test_newer_version_is_refused(tmp_path):
    path = tmp_path / "new.sqlite"
    Database.open(path).close()
    con = sqlite3.connect(path)
    con.execute("INSERT INTO schema_version (version, applied_at) VALUES (?, 'future')", [SCHEMA_VERSION + 5])
    con.commit()
    con.close()
    with pytest.raises(SchemaTooNewError, match=rf"new\.sqlite.*version {SCHEMA_VERSION + 5} is newer.*upgrade"):
        Database.open(path)


def test_bad_files_are_clear_errors(tmp_path):
    with pytest.raises(DatabaseNotFoundError, match="no database here"):
        Database.open(tmp_path / "missing.sqlite", create=False)
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(DatabaseError, match="garbage.sqlite"):
        Database.open(garbage)
    foreign = tmp_path / "foreign.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    with pytest.raises(DatabaseError, match="not a sketchanim database"):
        Database.open(foreign)
    with pytest.raises(DatabaseError, match="is a folder"):
        Database.open(tmp_path)


def test_default_path_honours_env(monkeypatch, tmp_path):
    monkeypatch.setenv("SKETCHANIM_DB", str(tmp_path / "x.sqlite"))
    assert dbmod.default_path() == tmp_path / "x.sqlite"
    monkeypatch.delenv("SKETCHANIM_DB")
    p = dbmod.default_path()
    assert p.name == "library.sqlite" and "sketchanim" in str(p)
