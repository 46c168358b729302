"""The timeline model: blocks, edits, layout on the frame grid, retrieved_only, undo/redo."""

from __future__ import annotations

import pytest

from sketchanim.core.timeline import Block, History, RetrievedOnlyError, Timeline, TimelineError


def blk(a=0, z=119, start=0.0, fps=120.0, **kw) -> Block:
    kw.setdefault("clip_id", 7)
    return Block(a, z, start, fps, **kw)


def test_block_times_and_validation():
    b = blk(10, 129, 1.0)
    assert b.n_frames == 120 and b.natural_duration == pytest.approx(1.0) and b.end == pytest.approx(2.0)
    assert b.speed == 1.0 and b.frames_at(120.0) == 120 and b.frames_at(30.0) == 30
    r = blk(0, 119, duration=2.0)
    assert r.speed == pytest.approx(0.5) and r.frames_at(120.0) == 240
    with pytest.raises(TimelineError, match="to_frame 5 is before from_frame 9"):
        blk(9, 5)
    with pytest.raises(TimelineError, match="from_frame must be >= 0"):
        blk(-1, 5)
    with pytest.raises(TimelineError, match="past the clip's last frame 99"):
        blk(0, 100, n_source_frames=100)
    with pytest.raises(TimelineError, match="duration must be a positive"):
        blk(duration=0.0)
    with pytest.raises(TimelineError, match="needs a clip_id or a source"):
        Block(0, 1, 0.0, 30.0)
    with pytest.raises(TimelineError, match="fps must be a positive"):
        blk(fps=0.0)


def test_trim_keeps_frames_in_place_and_info():
    info = {"match_frame": 60, "curves": [{"joint": "r_hand", "points": [[0, 0], [1, 1]]}]}
    tl = Timeline((blk(0, 119, 2.0, info=info),))
    t = tl.trim_start(0, 30)
    b = t[0]
    assert (b.from_frame, b.to_frame, b.n_frames) == (30, 119, 90)
    assert b.start == pytest.approx(2.25)  # the kept frames stay where they were
    assert b.end == pytest.approx(tl[0].end)
    t = t.trim_end(0, 90)
    assert t[0].n_frames == 61 and t[0].end == pytest.approx(2.25 + 61 / 120)
    # Down to a single pose; the curve information is still there.
    one = t.trim(0, 60, 60)[0]
    assert one.n_frames == 1 and one.frames_at(120.0) == 1
    assert dict(one.info) == info and one.info["curves"][0]["joint"] == "r_hand"
    with pytest.raises(TimelineError, match="block 0: .*before from_frame"):
        t.trim_end(0, 10)
    # The original is untouched (values, not mutation).
    assert tl[0].from_frame == 0 and tl[0].start == 2.0


def test_trim_keeps_the_playback_rate_of_a_resampled_block():
    tl = Timeline((blk(0, 119, 0.0, duration=2.0),))  # half speed
    b = tl.trim_start(0, 60)[0]
    assert b.n_frames == 60 and b.duration == pytest.approx(1.0) and b.start == pytest.approx(1.0)
    assert b.speed == pytest.approx(0.5)


def test_resample_rotate_move():
    tl = Timeline((blk(0, 119, 0.0), blk(0, 59, 1.0, clip_id=8)))
    t = tl.resample(1, 1.5)
    assert t[1].duration == 1.5 and t[1].frames_at(t.fps) == 180
    assert t.resample(1, None)[1].duration is None
    with pytest.raises(TimelineError):
        tl.resample(1, -1.0)
    t = tl.rotate(1, 90).rotate(1, 30, relative=True)
    assert t[1].yaw_deg == 120.0
    t = tl.move(0, 5.0)
    assert t[0].start == 5.0 and t.order() == (1, 0)  # indices stable, time order changes
    assert t.fps == 120.0
    with pytest.raises(TimelineError, match="no block 5"):
        tl.move(5, 1.0)


def test_layout_joins():
    fps = 30.0
    a = blk(0, 29, 0.0, fps)  # frames 0..29, ends at 1.0 s
    tl = Timeline((a, blk(0, 29, 1.0, fps, clip_id=2)))
    (j,) = tl.joins()
    assert j.kind == "adjacent" and j.n_frames == 0
    tl = Timeline((a, blk(0, 29, 0.5, fps, clip_id=2)))
    (j,) = tl.joins()
    assert j.kind == "overlap" and j.frames == (15, 29)
    tl = Timeline((a, blk(0, 29, 2.0, fps, clip_id=2)))
    (j,) = tl.joins()
    assert j.kind == "gap" and j.frames == (30, 59)
    assert tl.layout().n_frames == 90
    tl = Timeline((a, blk(0, 4, 0.2, fps, clip_id=2)))
    (j,) = tl.joins()
    assert j.kind == "nested" and j.frames == (6, 10)
    assert tl.layout().n_frames == 30
    # Listed order does not matter: the earliest block is the first.
    tl = Timeline((blk(0, 29, 2.0, 60.0, clip_id=2), a))
    assert tl.order() == (1, 0) and tl.fps == 30.0
    assert tl.layout().first == (60, 0)


def test_retrieved_only_names_the_join():
    fps = 30.0
    a = blk(0, 29, 0.0, fps)
    Timeline((a, blk(0, 29, 1.0, fps, clip_id=2)), retrieved_only=True).check()  # adjacent: fine
    with pytest.raises(RetrievedOnlyError, match=r"join block 0 -> block 1 .*ends at 1\.000 s.*starts at 0\.500 s.*overlap of 15 frames"):
        Timeline((a, blk(0, 29, 0.5, fps, clip_id=2)), retrieved_only=True).check()
    with pytest.raises(RetrievedOnlyError, match=r"join block 0 -> block 1 .*starts at 2\.000 s.*a gap of 30 frames"):
        Timeline((a, blk(0, 29, 2.0, fps, clip_id=2)), retrieved_only=True).check()
    with pytest.raises(RetrievedOnlyError, match="block 1 .* would be resampled"):
        Timeline((a, blk(0, 29, 1.0, fps, clip_id=2, duration=2.0)), retrieved_only=True).check()
    # Without the flag the same timelines are fine.
    Timeline((a, blk(0, 29, 0.5, fps, clip_id=2))).check()


def test_history_undo_redo_every_operation():
    h = History(Timeline())
    seen = []
    h.on_change = seen.append
    h.do("add", blk(0, 119, 0.0, info={"match_frame": 3}))
    h.do("append", blk(0, 59, 99.0, clip_id=8))
    assert h.current[1].start == pytest.approx(1.0)
    steps = [
        ("trim_start", (0, 10)),
        ("trim_end", (0, 100)),
        ("resample", (1, 2.0)),
        ("rotate", (1, 45.0)),
        ("move", (1, 3.0)),
        ("remove", (0,)),
    ]
    states = [h.current]
    for op, args in steps:
        h.do(op, *args)
        states.append(h.current)
    assert h.undo_label == "remove" and h.current[0].clip_id == 8
    for k in range(len(steps), 0, -1):
        assert h.undo() == states[k - 1]
    assert h.current[0].info["match_frame"] == 3
    for k in range(1, len(steps) + 1):
        assert h.redo() == states[k]
    assert not h.can_redo and h.redo_label is None
    h.undo()
    h.do("rotate", 0, 10.0)  # a new edit drops the redo states
    assert not h.can_redo and h.current[0].yaw_deg == 10.0
    assert seen[-1] is h.current
    # A failing edit records nothing.
    n = len(h._states)
    with pytest.raises(TimelineError):
        h.do("trim_end", 0, -5)
    assert len(h._states) == n
    with pytest.raises(TimelineError, match="unknown timeline operation"):
        h.do("_with", 0)
    while h.can_undo:
        h.undo()
    with pytest.raises(TimelineError, match="nothing to undo"):
        h.undo()


def test_history_limit():
    h = History(Timeline((blk(),)), limit=3)
    for k in range(10):
        h.do("move", 0, float(k))
    undone = 0
    while h.can_undo:
        h.undo()
        undone += 1
    assert undone == 3 and h.current[0].start == 6.0


def test_blocks_and_timelines_pickle_and_hash():
    import pickle

    tl = Timeline((blk(info={"match_frame": 5, "curves": [1, 2]}), blk(3, 9, 1.0, source="a.bvh", clip_id=None)), True)
    back = pickle.loads(pickle.dumps(tl))
    assert back == tl and back[0].info["curves"] == [1, 2] and back.retrieved_only
    assert hash(back[1]) == hash(tl[1])
    with pytest.raises(TypeError):
        tl[0].info["match_frame"] = 6  # read-only
