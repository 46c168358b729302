"""The frame refinement covers the motion between snapshots: with no drawing error the source
frame comes back first, also when both snapshots around it score poorly (issue 20), and the
numpy reference finds the same frames as the kernels."""

from __future__ import annotations

import numpy as np
import pytest
from sketchanim.core import match as M
from sketchanim.core.match import coverage as C
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.storage import validation

TAKES = ("001_01", "002_01", "002_02", "005_01", "007_01", "003_01")

# (take, frame, azimuth, elevation): exact projections whose source frames the windows of the
# best hits (refine_margin=None) never reached; found on these six takes with seed 0
CASES = [(0, 1261, -2.7546, 0.2473), (3, 173, -2.2211, -0.4421), (2, 111, -1.0269, 0.5753),
         (2, 68, 3.0333, 0.0858)]


@pytest.fixture(scope="module")
def lib(mocap, tmp_path_factory):
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths
    from sketchanim.storage.library import Library

    paths = [mocap / "cmu-iclone" / f"{t}.bvh" for t in TAKES]
    if not all(p.is_file() for p in paths):
        pytest.skip("cmu-iclone takes not found")
    db = tmp_path_factory.mktemp("coverage") / "lib.sqlite"
    with Database.open(db) as d:
        rep = import_paths(d, paths, jobs=1)
    assert len(rep.imported) == len(TAKES)
    lib = Library(db)
    ids = [c.id for c in lib.clips()]
    full = [np.asarray(lib.body_positions(c)) for c in ids]
    return lib, ids, full


def _drawing(full, take, frame, az, el):
    return validation.sketch_of(full[take][frame], az, el, 0.0, np.random.default_rng(frame))[0]


def _hit(results, clip, frame):
    return [r.clip_id == clip and abs(r.frame - frame) <= 1 for r in results]


def test_a_frame_between_two_poorly_scoring_snapshots_comes_back_first(lib):
    lib, ids, full = lib
    take, frame, az, el = CASES[0]
    pose = _drawing(full, take, frame, az, el)
    index = lib._index
    # the two snapshots around the source frame: 0.5 s and more away, scoring well below the best
    mine = np.flatnonzero(index.clip_ids == ids[take])
    before = mine[index.frames[mine] <= frame].max()
    after = mine[index.frames[mine] > frame].min()
    assert index.frames[before] == 1220 and index.frames[after] == 1292
    cands = M.score_all(index, M.prepare_query(pose))
    end_score = dict(zip(cands.snapshot.tolist(), cands.score.tolist()))
    assert max(end_score[before], end_score[after]) < cands.score[0] - 0.005
    # refining only the windows of the best hits never reaches it
    old = lib.query(SketchQuery.of_pose(pose, 10), engine="fast", refine_margin=None).results
    assert not any(_hit(old, ids[take], frame))
    assert old[0].score < 0.99
    # covering the gaps does, for the kernels and for the numpy reference alike
    for engine in ("fast", "reference"):
        got = lib.query(SketchQuery.of_pose(pose, 10), engine=engine).results
        assert _hit(got, ids[take], frame)[0], (engine, got[0])
        assert got[0].score > 0.999


def test_every_probed_miss_is_found_and_the_reference_agrees(lib):
    lib, ids, full = lib
    for take, frame, az, el in CASES:
        pose = _drawing(full, take, frame, az, el)
        fast = lib.query(SketchQuery.of_pose(pose, 10), engine="fast").results
        ref = lib.query(SketchQuery.of_pose(pose, 10), engine="reference").results
        assert _hit(fast, ids[take], frame)[0] and _hit(ref, ids[take], frame)[0], (take, frame)
        assert fast[0].clip_id == ref[0].clip_id and abs(fast[0].frame - ref[0].frame) <= 1
        assert abs(fast[0].score - ref[0].score) < 1e-3


def test_noisy_drawings_rank_the_same_in_the_reference(lib):
    lib, ids, full = lib
    rng = np.random.default_rng(4)
    for _ in range(4):
        take = int(rng.integers(len(ids)))
        frame = int(rng.integers(30, len(full[take]) - 30))
        pose, _ = validation.sketch_of(full[take][frame], *validation.random_camera(rng), 0.02, rng)
        fast = lib.query(SketchQuery.of_pose(pose, 5), engine="fast").results
        ref = lib.query(SketchQuery.of_pose(pose, 5), engine="reference").results
        # near-ties may swap (float32 kernels, float64 reference): the fast path's best is among
        # the reference's five, scored alike, and the two best scores agree
        same = [r for r in ref if r.clip_id == fast[0].clip_id and abs(r.frame - fast[0].frame) <= 2]
        assert same and abs(same[0].score - fast[0].score) < 2e-3, ([(r.clip_id, r.frame, r.score) for r in ref],
                                                                   fast[0])
        assert abs(fast[0].score - ref[0].score) < 2e-3


# --------------------------------------------------------------------------- the spans


def _index(clips, frames):
    pos = np.zeros((len(clips), 18, 3), np.float32)
    pos[:, 1:, 1] = np.linspace(0.1, 1.0, 17)  # any pose: spans do not read it
    return M.SnapshotIndex.build(pos, np.asarray(clips), np.asarray(frames), 30.0, code_views=None)


def test_gaps_run_from_the_previous_snapshot_to_the_next_and_merge():
    # clip 7: snapshots at 0, 10, 40, 45; clip 3: 0, 100 (listed out of order on purpose)
    index = _index([7, 3, 7, 7, 3, 7], [40, 100, 0, 10, 0, 45])
    prev, nxt = C.neighbour_frames(index)
    assert prev.tolist() == [10, 0, 0, 0, 0, 40]
    assert nxt.tolist() == [45, C._END, 10, 40, 100, C._END]
    # candidates (best first): frame 45 of clip 7, frame 10 of clip 7, frame 100 of clip 3; the
    # gaps [40, end] and [0, 40] touch: one span, tagged with the better candidate
    spans = C.covered_spans(index, np.array([5, 3, 1]), np.array([0.99, 0.98, 0.5]), margin=0.05, budget=10**6)
    got = list(zip(spans.clip.tolist(), spans.lo.tolist(), spans.hi.tolist(), spans.snapshot.tolist()))
    assert got == [(7, 0, C._END, 5)]
    # with the third within the margin, clip 3's gap [0, end] joins
    spans = C.covered_spans(index, np.array([5, 3, 1]), np.array([0.99, 0.98, 0.5]), margin=0.5, budget=10**6)
    got = list(zip(spans.clip.tolist(), spans.lo.tolist(), spans.hi.tolist(), spans.snapshot.tolist()))
    assert got == [(3, 0, C._END, 1), (7, 0, C._END, 5)]


def test_the_budget_keeps_the_best_candidate_and_drops_the_rest():
    index = _index([1, 1, 1, 2, 2], [0, 50, 100, 0, 50])
    spans = C.covered_spans(index, np.array([1, 4]), np.array([0.99, 0.98]), margin=1.0, budget=1)
    assert spans.clip.tolist() == [1] and spans.lo.tolist() == [0] and spans.hi.tolist() == [100]


def test_gathering_clips_spans_at_the_clip_end_and_strides():
    spans = C.Spans([5, 5, 6], [0, 20, 3], [8, C._END, 2], [11, 12, 13])
    clip = np.arange(30, dtype=np.float32)[:, None, None] * np.ones((1, 18, 3), np.float32)
    pos, cid, fno, snap, read = C.gather_spans(spans, lambda c: clip[:25], lambda c: 3 if c == 5 else 1)
    # clip 5: 0, 3, 6 and 20, 23 (the clip has 25 frames); clip 6's span is empty (hi < lo)
    assert fno.tolist() == [0, 3, 6, 20, 23]
    assert cid.tolist() == [5] * 5 and snap.tolist() == [11, 11, 11, 12, 12]
    assert np.array_equal(pos[:, 0, 0], fno.astype(np.float32))
    assert set(read) == {5, 6}
    near = C.around(np.array([5, 5]), np.array([6, 23]), np.array([11, 12]), np.array([2, 0]))
    assert near.lo.tolist() == [4] and near.hi.tolist() == [8] and near.snapshot.tolist() == [11]
