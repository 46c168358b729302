"""The frame refinement's clip reads: the motion check once per clip per database state (and
again after any change of it), and only the gathered frames normalised, with identical values."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from sketchanim.core import snapshots as snap
from sketchanim.core.match import coverage as cov
from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.storage import db_reads
from sketchanim.storage.db import Database, StoredMotionError
from sketchanim.storage.library import Library

from sketchanim.cli import main

TAKE = "bvh-other/xia-style-via-deep-motion-editing/angry_13_000.bvh"  # 140 frames
OTHER = "cmu-bvh-variants/animated-drawings/jumping_jacks.bvh"  # 125 frames
MISMATCH = "no longer matches what was imported"


@pytest.fixture(scope="module")
def imported(mocap, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("reads") / "lib.sqlite"
    assert main(["import", str(mocap / TAKE), str(mocap / OTHER), "--db", str(path), "--jobs", "1",
                 "--no-progress"]) == 0
    return path


@pytest.fixture
def lib_path(imported, tmp_path) -> Path:
    dest = tmp_path / "lib.sqlite"
    shutil.copyfile(imported, dest)
    return dest


def _flip_rotation_bit(path: Path, cid: int) -> None:
    """Another process's committed change: one low mantissa bit of the clip's rotations (still a
    finite unit quaternion: only the motion check can tell)."""
    con = sqlite3.connect(path)
    (data,) = con.execute("SELECT data FROM clip_arrays WHERE clip_id = ? AND name = 'rotations'", [cid]).fetchone()
    data = bytearray(data)
    data[5001] ^= 0x01
    con.execute("UPDATE clip_arrays SET data = ? WHERE clip_id = ? AND name = 'rotations'", [bytes(data), cid])
    con.commit()
    con.close()


def _count_digests(monkeypatch) -> list:
    calls = []
    real = db_reads.motion_digest

    def counted(rows):
        calls.append(1)
        return real(rows)

    monkeypatch.setattr(db_reads, "motion_digest", counted)
    return calls


# --------------------------------------------------------------------------- the motion check


def test_the_motion_check_runs_once_per_clip_per_database_state(lib_path, monkeypatch):
    calls = _count_digests(monkeypatch)
    with Database.open(lib_path, read_only=True) as db:
        cid = db.clips()[0].id
        first = db.clip_positions(cid)
        assert len(calls) == 1
        for _ in range(3):
            assert np.array_equal(db.clip_positions(cid), first)
        assert len(calls) == 1  # the same state: the rows hashed once
        assert np.array_equal(db.clip_positions(cid, check=False), first)


def test_a_commit_by_another_connection_after_a_check_is_caught(lib_path):
    with Database.open(lib_path, read_only=True) as db:
        cid = db.clips()[0].id
        db.clip_positions(cid)
        db.clip_positions(cid)  # checked, then remembered
        _flip_rotation_bit(lib_path, cid)
        with pytest.raises(StoredMotionError) as info:
            db.clip_positions(cid)
        msg = str(info.value)
        assert msg.startswith(f"{lib_path}: stored motion of clip {cid} (angry_13_000.bvh) {MISMATCH} (sha256 "), msg
        with pytest.raises(StoredMotionError, match=MISMATCH):  # and every read after it
            db.clip_positions(cid)


def test_a_change_through_the_same_connection_is_caught(lib_path):
    with Database.open(lib_path) as db:  # read-write: its own commits leave data_version as it is
        cid = db.clips()[0].id
        db.clip_positions(cid)
        (data,) = db.db.execute("SELECT data FROM clip_arrays WHERE clip_id = ? AND name = 'root'", [cid]).fetchone()
        with db.db.conn:
            db.db.execute("UPDATE clip_arrays SET data = ? WHERE clip_id = ? AND name = 'root'",
                          [bytes(len(data)), cid])
        with pytest.raises(StoredMotionError, match=MISMATCH):
            db.clip_positions(cid)


def test_the_library_reads_a_tampered_clip_as_tampered_after_a_query(lib_path, capsys):
    lib = Library(lib_path, cache_mb=1e-6)  # every clip read misses the cache
    cid = lib.clips()[0].id
    lib.clip_positions(cid)
    _flip_rotation_bit(lib_path, cid)
    lib.clear_cache()
    with pytest.raises(StoredMotionError, match=MISMATCH):
        lib.clip_positions(cid)
    with pytest.raises(StoredMotionError, match=MISMATCH):
        lib.body_frames(cid, [0, 1, 2])
    lib.close()


def test_a_query_after_tampering_reads_the_clip_as_tampered(lib_path):
    lib = Library(lib_path, cache_mb=1e-6)
    c = lib.clips()[0]
    body = lib.body_positions(c.id)
    from sketchanim.storage import validation

    rng = np.random.default_rng(1)
    pose = validation.sketch_of(np.asarray(body[40], np.float64), *validation.random_camera(rng), 0.0, rng)[0]
    first = lib.query(pose, 3, threads=1)
    assert first.results and first.results[0].clip_id == c.id  # its clip was read, checked and remembered
    for info in lib.clips():
        _flip_rotation_bit(lib_path, info.id)
    lib.clear_cache()
    with pytest.raises(StoredMotionError, match=MISMATCH):
        lib.query(pose, 3, threads=1)
    lib.close()


def test_the_cli_query_names_a_clip_tampered_after_an_earlier_query(lib_path, capsys, tmp_path):
    import json

    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps({"format": "sketchanim.pose2d/1", "joints": {
        "pelvis": [400, 300], "collar": [400, 160], "head": [400, 110], "l_shoulder": [430, 165],
        "l_elbow": [460, 220], "l_hand": [480, 270], "r_shoulder": [370, 165], "r_elbow": [340, 220],
        "r_hand": [320, 270], "l_hip": [420, 305], "l_knee": [430, 380], "l_foot": [435, 460],
        "r_hip": [380, 305], "r_knee": [370, 380], "r_foot": [365, 460]}}))
    assert main(["query", "--pose", str(pose), "--db", str(lib_path)]) == 0
    with Database.open(lib_path, read_only=True) as db:
        cids = [c.id for c in db.clips()]
    for cid in cids:
        _flip_rotation_bit(lib_path, cid)
    capsys.readouterr()
    rc = main(["query", "--pose", str(pose), "--db", str(lib_path)])
    out, err = capsys.readouterr()
    assert rc != 0 and MISMATCH in err and "Traceback" not in out + err, (rc, out, err)


# --------------------------------------------------------------------------- the frames read


def test_normalise_frames_gives_the_whole_clips_values_bit_for_bit(lib_path):
    rng = np.random.default_rng(4)
    with Database.open(lib_path, read_only=True) as db:
        clips = [(db.clip_positions(c.id), c.stature) for c in db.clips()]
    # a crafted clip: frames 0-4 and 20-22 with hip and shoulder lines vertical (no heading of
    # their own: carried from a neighbour of the whole clip)
    world, stature = clips[0][0].copy(), clips[0][1]
    for f in (0, 1, 2, 3, 4, 20, 21, 22):
        for left, right in (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder")):
            world[f, CANONICAL_INDEX[left]] = world[f, CANONICAL_INDEX[right]] + np.float32([0.0, 0.2, 0.0])
    clips.append((world, stature))
    for world, stature in clips:
        whole = snap.normalise(world, np.arange(len(world)), stature)[0]
        spans = [np.arange(len(world))] + [np.arange(a, min(len(world), a + n), s) for a, n, s in
                                           zip(rng.integers(0, len(world), 60), rng.integers(1, 40, 60),
                                               rng.integers(1, 5, 60))]
        spans += [np.array([0]), np.array([len(world) - 1]), np.arange(1, 6), np.arange(19, 24, 2)]
        for idx in spans:
            got = snap.normalise_frames(world, idx, stature)
            assert got.dtype == np.float32
            assert np.array_equal(got.view(np.uint32), whole[idx].view(np.uint32)), idx


def test_normalising_several_clips_at_once_gives_each_clips_values(lib_path):
    rng = np.random.default_rng(8)
    with Database.open(lib_path, read_only=True) as db:
        clips = [(db.clip_positions(c.id), c.stature) for c in db.clips()]
    flat = clips[1][0].copy()
    flat[7, CANONICAL_INDEX["l_hip"]] = flat[7, CANONICAL_INDEX["r_hip"]]
    flat[7, CANONICAL_INDEX["l_shoulder"]] = flat[7, CANONICAL_INDEX["r_shoulder"]]
    clips.append((flat, clips[1][1] * 1.1))
    for _ in range(20):
        items = []
        for k in rng.integers(0, len(clips), 5):
            w, h = clips[int(k)]
            a = int(rng.integers(0, len(w)))
            items.append((w, np.arange(a, min(len(w), a + int(rng.integers(1, 30))), int(rng.integers(1, 4))), h))
        items.append((flat, np.array([6, 7, 8]), clips[-1][1]))
        for (w, f, h), got in zip(items, snap.normalise_frames_many(items)):
            want = snap.normalise(w, np.arange(len(w)), h)[0][f]
            assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_the_library_reads_frames_with_the_values_of_whole_clips(lib_path):
    lib = Library(lib_path)
    ref = Library(lib_path)
    for c in lib.clips():
        whole = ref.body_positions(c.id)
        idx = np.arange(3, c.n_frames, 7)
        lib.clear_cache()
        got = lib.body_frames(c.id, idx)  # normalised from the world positions alone
        assert np.array_equal(got.view(np.uint32), whole[idx].view(np.uint32))
        assert np.array_equal(lib.body_frames(c.id, idx), got)  # the world positions now cached
        assert np.array_equal(lib.body_positions(c.id), whole)  # the body frame added to the cache
        assert np.array_equal(lib.body_frames(c.id, idx), got)
    lib.close()
    ref.close()


def test_gathering_through_frames_read_gives_the_gather_of_whole_clips(lib_path):
    lib = Library(lib_path)
    ids = [c.id for c in lib.clips()]
    n = {c.id: c.n_frames for c in lib.clips()}
    spans = cov.Spans([ids[0], ids[0], ids[1]], [0, 30, 10], [12, 2 ** 63 - 1, 64], [5, 6, 7])
    step = {ids[0]: 3, ids[1]: 2}.get
    lib.clear_cache()
    a = cov.gather_spans(spans, lib.frame_source(), step)
    b = cov.gather_spans(spans, lib.body_positions, step)
    for x, y in zip(a[:4], b[:4]):
        assert x.dtype == y.dtype and np.array_equal(x, y)
    assert isinstance(a[4][ids[0]], cov.ClipFrames) and len(a[4][ids[0]]) == n[ids[0]]
    # the joint fit's frames: held ones and frames never gathered, read on demand
    clip = np.array([ids[1], ids[0], ids[0], ids[1]])
    frame = np.array([10, 1, n[ids[0]] - 1, 3])
    got = cov.frames_at(lib.frame_source(), a[4], clip, frame)
    want = cov.frames_at(lib.body_positions, b[4], clip, frame)
    assert np.array_equal(got, want)
    with pytest.raises(IndexError):
        cov.ClipFrames(10)[3]
    lib.close()


def test_query_answers_are_those_of_whole_clip_reads(lib_path):
    from sketchanim.core.pose2d import Pose2D
    from sketchanim.storage import validation

    lib = Library(lib_path, cache_mb=0.05)  # a cache smaller than one clip's world and body frame
    rng = np.random.default_rng(2)
    infos = lib.clips()
    for _ in range(6):
        c = infos[int(rng.integers(len(infos)))]
        body = lib.body_positions(c.id)
        f = int(rng.integers(c.n_frames))
        pose = validation.sketch_of(np.asarray(body[f], np.float64), *validation.random_camera(rng), 0.02, rng)[0]
        assert isinstance(pose, Pose2D)
        for engine in ("fast", "reference"):
            lib.clear_cache()
            new = lib.query(pose, 5, threads=1, engine=engine)
            source = lib.frame_source
            lib.frame_source = lambda: lib.body_positions
            try:
                lib.clear_cache()
                old = lib.query(pose, 5, threads=1, engine=engine)
            finally:
                lib.frame_source = source
            key = [(r.clip_id, r.frame, r.azimuth_deg, r.elevation_deg, r.swap, r.score) for r in new.results]
            assert key == [(r.clip_id, r.frame, r.azimuth_deg, r.elevation_deg, r.swap, r.score)
                           for r in old.results]
    lib.close()


def test_prefetch_checks_the_clips_it_cannot_cache_ahead_of_their_reads(lib_path, monkeypatch):
    lib = Library(lib_path, cache_mb=1e-6)  # room for no clip: every clip is left to the check ahead
    while lib.prefetch(1.0):
        pass
    calls = _count_digests(monkeypatch)
    for c in lib.clips():
        lib.clear_cache()
        lib._check_order = []  # (clear_cache starts the check ahead again: not here)
        lib.body_frames(c.id, [0, 5])
    assert calls == []  # read without hashing: checked under this state already
    _flip_rotation_bit(lib_path, lib.clips()[0].id)
    lib.clear_cache()
    with pytest.raises(StoredMotionError, match=MISMATCH):
        lib.body_frames(lib.clips()[0].id, [0, 5])
    lib.close()


def test_prefetch_adds_the_body_frame_to_clips_the_refinement_cached_without_it(lib_path):
    lib = Library(lib_path)
    ids = [c.id for c in lib.clips()]
    lib.body_frames(ids[0], [0, 1])  # cached with its world positions only
    assert lib._cache[ids[0]][1] is None
    while lib.prefetch(1.0):
        pass
    assert all(lib._cache[c][1] is not None for c in ids)
    assert lib.cache_bytes == sum(2 * c.n_frames * 18 * 3 * 4 for c in lib.clips())
    lib.close()
