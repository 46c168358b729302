"""How the library holds its index: the memory-mapped store beside the database gives the
in-memory index's values and results on real motion, survives a damaged or unwritable cache, and
the refinement's clip cap (``SearchPlan.refine_clips``) is honoured by the kernels and the numpy
reference alike."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from sketchanim.core import camera as cam
from sketchanim.core import match as M
from sketchanim.core.match import coverage
from sketchanim.core.match.types import blocked, blocked_bone_vectors, bone_vectors
from sketchanim.core.pose2d import from_points
from sketchanim.storage.db import Database
from sketchanim.storage.library import Library, index_cache_dir

FILES = ["cmu-asfamc/02/02_01.amc", "cmu-asfamc/09/09_06.amc", "cmu-iclone/001_01.bvh"]


@pytest.fixture(scope="module")
def real_db(tmp_path_factory, mocap):
    from sketchanim.storage.importer import import_paths

    path = tmp_path_factory.mktemp("index-memory") / "library.sqlite"
    with Database.open(path) as db:
        rep = import_paths(db, [str(mocap / f) for f in FILES], jobs=1)
        assert not rep.failed, [o.reason for o in rep.failed]
    return path


@pytest.fixture
def db_copy(real_db, tmp_path):
    dst = tmp_path / "copy.sqlite"
    shutil.copy(real_db, dst)
    return dst


def _poses(lib: Library, n: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    clips = lib.clips()
    out = []
    for _ in range(n):
        c = clips[int(rng.integers(len(clips)))]
        body = np.asarray(lib.body_positions(c.id), np.float64)
        pts = cam.project(body[int(rng.integers(len(body)))], float(rng.uniform(-np.pi, np.pi)), 0.2) * 300 + 400
        out.append(from_points(pts))
    return out


def _rows(outcome) -> list[tuple]:
    return [(r.clip_id, r.frame, r.score, r.azimuth_deg, r.elevation_deg) for r in outcome.results]


def test_mapped_index_is_the_memory_index_on_real_motion(db_copy):
    mem = Library(db_copy)
    mapped = Library(db_copy, index_store="mmap")
    files = sorted(p.name for p in index_cache_dir(db_copy).iterdir())
    assert len(files) == 2 and files[0].startswith("codes-") and files[1].startswith("vectors-")
    a, b = mem.index, mapped.index
    assert a.n == b.n > 50
    for name in ("vectors", "codes", "clip_ids", "frames", "times"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), name
    # the mapped arrays are plain writable ndarrays over the file (the kernels' array type) and
    # no copy of it: their memory is the map's
    assert type(b.vectors) is np.ndarray and b.vectors.flags.writeable and not b.vectors.flags.owndata
    for pose in _poses(mem, 6):
        assert _rows(mapped.query(pose, 10)) == _rows(mem.query(pose, 10))
    # opened again: the same files are read, not rewritten
    stamps = {p.name: p.stat().st_mtime_ns for p in index_cache_dir(db_copy).iterdir()}
    again = Library(db_copy, index_store="mmap")
    assert {p.name: p.stat().st_mtime_ns for p in index_cache_dir(db_copy).iterdir()} == stamps
    assert np.array_equal(again.index.vectors, a.vectors)


def test_a_damaged_cache_file_is_never_read_as_an_index(db_copy):
    Library(db_copy, index_store="mmap")
    folder = index_cache_dir(db_copy)
    vec = next(folder.glob("vectors-*.npy"))
    data = vec.read_bytes()
    good = Library(db_copy).index
    for damaged in (data[: len(data) // 2], data[:100], b"not an npy file at all"):
        vec.write_bytes(damaged)
        lib = Library(db_copy, index_store="mmap")  # falls back to building it in memory
        assert np.array_equal(lib.index.vectors, good.vectors) and np.array_equal(lib.index.codes, good.codes)
        lib.close()
    # a file of the right name holding another shape
    np.save(vec, np.zeros((3, M.N_BONES, 3, M.LANES), np.float32))
    lib = Library(db_copy, index_store="mmap")
    assert lib.index.vectors.shape == good.vectors.shape and np.array_equal(lib.index.vectors, good.vectors)


def test_an_unwritable_cache_place_falls_back_to_memory(db_copy):
    index_cache_dir(db_copy).write_text("a file where the cache folder would go")
    lib = Library(db_copy, index_store="mmap")
    assert lib.index.vectors.flags.owndata  # built in memory, not mapped
    assert np.array_equal(lib.index.vectors, Library(db_copy).index.vectors)
    assert index_cache_dir(db_copy).read_text().startswith("a file")


def test_a_changed_library_gets_a_new_cache_file_and_the_old_one_goes(db_copy, mocap):
    from sketchanim.storage.importer import import_paths

    before = Library(db_copy, index_store="mmap")
    old = sorted(p.name for p in index_cache_dir(db_copy).iterdir())
    n_before = before.index.n
    before.close()
    with Database.open(db_copy) as db:
        rep = import_paths(db, [str(mocap / "cmu-asfamc/05/05_03.amc")], jobs=1)
        assert not rep.failed
    after = Library(db_copy, index_store="mmap")
    new = sorted(p.name for p in index_cache_dir(db_copy).iterdir())
    assert len(new) == 2 and not set(new) & set(old)
    assert after.index.n > n_before
    assert np.array_equal(after.index.vectors, Library(db_copy).index.vectors)


def test_an_unknown_index_store_is_refused(db_copy):
    with pytest.raises(ValueError, match="index_store"):
        Library(db_copy, index_store="float16")


def test_chunked_vectors_are_the_unchunked_ones(real_db):
    with Database.open(real_db, read_only=True) as db:
        pos = db.load_snapshots().positions
    for chunk in (64, 640, 10**7):
        got = blocked_bone_vectors(pos, chunk=chunk)
        assert got.tobytes() == blocked(bone_vectors(pos)).tobytes()


def test_covered_spans_honour_the_clip_cap():
    # 6 clips of 10 snapshots each; candidates best first alternate between clips
    clip = np.repeat(np.arange(6), 10)
    frame = np.tile(np.arange(0, 100, 10), 6)
    idx = M.SnapshotIndex(np.zeros((1, M.N_BONES, 3, M.LANES), np.float32), 60, clip, frame, frame / 30.0)
    order = np.array([5, 15, 25, 6, 35, 45, 16, 55, 8], np.int64)  # clips 0,1,2,0,3,4,1,5,0
    scores = np.linspace(0.99, 0.98, len(order))
    free = coverage.covered_spans(idx, order, scores, 0.06, 10**6)
    assert sorted(set(free.clip.tolist())) == [0, 1, 2, 3, 4, 5]
    for cap, clips in ((1, [0]), (2, [0, 1]), (3, [0, 1, 2]), (5, [0, 1, 2, 3, 4])):
        sp = coverage.covered_spans(idx, order, scores, 0.06, 10**6, max_clips=cap)
        assert sorted(set(sp.clip.tolist())) == clips
        # the last candidate (clip 0, frame 80: its gap 70..90) is covered under every cap: its
        # clip is read anyway
        assert any(lo <= 80 <= hi for c, lo, hi in zip(sp.clip, sp.lo, sp.hi) if c == 0)
    assert len(coverage.covered_spans(idx, order, scores, 0.06, 10**6, max_clips=0).clip) >= 1  # the best always


@pytest.mark.parametrize("reference", [False, True])
def test_search_reads_at_most_the_capped_clips(real_db, reference):
    lib = Library(real_db)
    clips = lib.clips()
    # the library's index repeated as 12 clips (turned copies would be other poses; exact copies
    # tie, so every copy is a candidate within the margin)
    base = lib.index
    k = 4
    pos = np.concatenate([np.asarray(lib.body_positions(int(c)), np.float32)[base.frames[base.clip_ids == c]]
                          for c in np.unique(base.clip_ids)])
    cids = np.concatenate([base.clip_ids[base.clip_ids == c] for c in np.unique(base.clip_ids)])
    frames = np.concatenate([base.frames[base.clip_ids == c] for c in np.unique(base.clip_ids)])
    stride = max(c.id for c in clips) + 1
    idx = M.SnapshotIndex.build(np.concatenate([pos] * k), np.concatenate([cids + r * stride for r in range(k)]),
                                np.concatenate([frames] * k), 30.0)
    read: list[int] = []

    def source(c):
        read.append(int(c))
        return lib.body_positions(int(c) % stride)

    pose = _poses(lib, 1, seed=3)[0]
    M.search(idx, pose, 10, frames=source, fps=lambda c: lib.clip(int(c) % stride).fps, fit_beta=0.0,
             reference=reference)
    free = len(set(read))
    assert free > 2
    for cap in (1, 2):
        read.clear()
        m = M.search(idx, pose, 10, frames=source, fps=lambda c: lib.clip(int(c) % stride).fps, fit_beta=0.0,
                     reference=reference, refine_clips=cap)
        assert len(set(read)) <= cap and len(m) > 0
