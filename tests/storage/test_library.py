"""The library service: which database opens, the starter build, queries and clip data (no Qt)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from sketchanim.core.match import MatchError
from sketchanim.core.sketchgen import Camera, figure_height
from sketchanim.core.skeleton import CANONICAL_NAMES
from sketchanim.storage import starter
from sketchanim.storage.db import Database
from sketchanim.storage.library import (
    STARTER_TITLE,
    Library,
    LibraryError,
    build_starter_database,
    choose_database,
    data_dir,
)


@pytest.fixture
def dirs(tmp_path, monkeypatch):
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("SKETCHANIM_DB", str(tmp_path / "user" / "library.sqlite"))
    return tmp_path


def projected_pose(world: np.ndarray, az_deg: float, el_deg: float = 5.0) -> dict:
    """Joints {name: (x, y)} of a world pose [18, 3] seen by an orthographic camera (pixels)."""
    cam = Camera(az_deg, el_deg, 500.0 / figure_height(world), (600.0, 450.0))
    xy = cam.project(world)
    return {n: tuple(map(float, xy[i])) for i, n in enumerate(CANONICAL_NAMES)}


def test_data_dir_follows_the_environment(dirs):
    assert data_dir() == dirs / "data"


def test_no_user_database_opens_the_starter_library(dirs):
    choice = choose_database()
    assert choice.is_starter and choice.first_run
    assert choice.path == dirs / "data" / "starter.sqlite"
    assert choice.user_path == dirs / "user" / "library.sqlite"
    assert not choice.user_path.exists()  # nothing is created for the user before an import
    with Database.open(choice.path, create=False) as db:
        assert db.count("clips") == len(starter.starter_names())
        assert {c.library for c in db.clips()} == {"starter"}
        assert db.settings()["starter_sha256"] == starter.starter_sha256()
    lib = Library(choice.path, is_starter=True)
    assert lib.title == STARTER_TITLE and lib.n_clips == len(starter.starter_names())
    lib.close()


def test_starter_build_is_kept_when_current_and_rebuilt_when_stale(dirs):
    p = build_starter_database()
    mtime = p.stat().st_mtime_ns
    assert build_starter_database() == p and p.stat().st_mtime_ns == mtime
    with Database.open(p) as db:
        db.set_setting("starter_sha256", "old")
    build_starter_database()
    with Database.open(p) as db:
        assert db.settings()["starter_sha256"] == starter.starter_sha256()
        assert db.count("clips") == len(starter.starter_names())


def test_empty_user_database_still_opens_the_starter(dirs):
    user = dirs / "user" / "library.sqlite"
    Database.open(user).close()  # exists, no clips
    choice = choose_database()
    assert choice.is_starter and choice.first_run and choice.user_path == user


def test_user_database_with_clips_is_preferred(dirs, starter_db):
    user = dirs / "user" / "library.sqlite"
    user.parent.mkdir(parents=True)
    with Database.open(user) as db:
        db.add_clip(starter.starter_clip("walk"), sha256="a" * 64)
    choice = choose_database()
    assert choice.path == user and not choice.is_starter and not choice.first_run


def test_explicit_path_must_be_a_database(dirs, tmp_path):
    bad = tmp_path / "not.sqlite"
    bad.write_bytes(b"garbage, not sqlite" * 100)
    with pytest.raises(LibraryError, match="not.sqlite"):
        choose_database(bad)


def test_query_finds_the_drawn_clip(starter_db):
    lib = Library(starter_db)
    try:
        clip = next(c for c in lib.clips() if c.name == "kick")
        world = lib.clip_positions(clip.id)
        assert world.shape == (clip.n_frames, 18, 3) and world.dtype == np.float32
        f = int(np.argmax(world[:, CANONICAL_NAMES.index("r_foot"), 1] + world[:, CANONICAL_NAMES.index("l_foot"), 1]))
        yaw = np.degrees(float(np.arctan2(*_facing(world[f]))))
        out = lib.query(projected_pose(world[f], yaw + 40.0), top_k=5)
        assert 1 <= len(out.results) <= 5
        scores = [r.score for r in out.results]
        assert scores == sorted(scores, reverse=True)
        best = out.results[0]
        assert best.clip_id == clip.id and best.name == "kick" and best.source == "starter:kick"
        assert abs(best.frame - f) <= 0.25 * clip.fps
        assert best.score > 0.95
        assert best.fps == clip.fps and best.n_frames == clip.n_frames
        doc = out.document()
        assert doc["format"] == "sketchanim.matches/1"
        assert set(doc["results"][0]) == {"clip_id", "source", "frame", "time", "score", "camera", "swap"}
        assert doc["results"][0]["time"] == pytest.approx(best.frame / clip.fps)
    finally:
        lib.close()


def _facing(p):
    side = p[CANONICAL_NAMES.index("l_hip")] - p[CANONICAL_NAMES.index("r_hip")]
    return -side[2], side[0]  # (x, z) of the facing direction


def test_window_is_clamped_to_the_clip(starter_db):
    lib = Library(starter_db)
    clip = lib.clips()[0]
    out = lib.query(projected_pose(lib.clip_positions(clip.id)[0], 0.0), top_k=12)
    for r in out.results:
        lo, hi = r.window(1.0, 1.0)
        assert lo == max(0, r.frame - round(r.fps)) and hi == min(r.n_frames - 1, r.frame + round(r.fps))
        assert r.window(0.0, 0.0) == (r.frame, r.frame)
    lib.close()


def test_partial_and_unmatchable_poses(starter_db):
    lib = Library(starter_db)
    world = lib.clip_positions(lib.clips()[0].id)[0]
    joints = projected_pose(world, 0.0)
    partial = {k: joints[k] for k in ("pelvis", "collar", "head", "l_shoulder", "l_elbow", "l_hand")}
    assert len(lib.query(partial).results) > 0  # spine, head and one arm
    with pytest.raises(MatchError):
        lib.query({"pelvis": joints["pelvis"]})  # one joint: no bone
    lib.close()


def test_queries_and_clip_data_from_other_threads(starter_db):
    """Worker threads get their own SQLite connection (a connection belongs to one thread)."""
    lib = Library(starter_db)
    world = lib.clip_positions(lib.clips()[3].id)
    got, errors = [], []

    def work():
        try:
            lib._cache.clear()  # force a database read in this thread
            got.append(lib.query(projected_pose(world[5], 90.0)).results[0].clip_id)
            got.append(lib.body_positions(lib.clips()[1].id).shape)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert not errors, errors
    assert got[0] == lib.clips()[3].id and got[1][1:] == (18, 3)
    lib.close()


def test_reload_sees_new_clips(tmp_path):
    p = tmp_path / "lib.sqlite"
    with Database.open(p) as db:
        db.add_clip(starter.starter_clip("walk"), sha256="a" * 64, library="user")
    lib = Library(p)
    assert lib.n_clips == 1
    n = lib.n_snapshots
    with Database.open(p) as db:
        db.add_clip(starter.starter_clip("jump"), sha256="b" * 64, library="user")
    lib.reload()
    assert lib.n_clips == 2 and lib.n_snapshots > n
    lib.close()


def test_empty_library_refuses_queries(tmp_path):
    p = tmp_path / "empty.sqlite"
    Database.open(p).close()
    lib = Library(p)
    assert lib.index is None and lib.n_snapshots == 0
    with pytest.raises(MatchError, match="no motion"):
        lib.query({"pelvis": (0, 0), "collar": (0, -100)})
    lib.close()
