"""Composition of a timeline on real motion capture (CMU walks) and on starter clips.

Real clips: ``cmu-asfamc/02/02_01.amc`` (walk, 343 frames), ``16/16_15.amc`` (walk, 471) and
``07/07_05.amc`` (walk, 517), all 120 fps, loaded once per module (about 0.6 s).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.compose import KINDS, compose, provenance_document
from sketchanim.core.skeleton import Motion, forward_kinematics
from sketchanim.core.timeline import Block, RetrievedOnlyError, Timeline, TimelineError

WALKS = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc", "cmu-asfamc/07/07_05.amc")


@pytest.fixture(scope="module")
def clips(mocap):
    from sketchanim.storage.loader import load_clip

    return [load_clip(mocap / p) for p in WALKS]


@pytest.fixture(scope="module")
def starter():
    from sketchanim.storage.starter import starter_clip

    return {n: starter_clip(n) for n in ("walk", "run", "idle", "wave")}


def block(clip, a, z, start, **kw) -> Block:
    return Block(a, z, start, clip.fps, source=clip.source, n_source_frames=clip.n_frames, **kw)


def motions(*cs):
    return {c.source: c.motion for c in cs}


@pytest.fixture(scope="module")
def walk_timeline(clips):
    a, b, c = clips
    fps = a.fps
    ba = block(a, 50, 300, 0.0)  # 251 frames: 0 .. 2.0917 s
    bb = block(b, 50, 280, ba.end - 1.0)  # a one-second overlap
    bc = block(c, 20, 200, bb.end + 0.5)  # a half-second gap
    bd = block(a, 100, 180, bc.end, yaw_deg=15.0)  # adjacent, turned
    assert fps == 120.0
    return Timeline((ba, bb, bc, bd))


@pytest.fixture(scope="module")
def walk_composed(walk_timeline, clips):
    return compose(walk_timeline, motions(*clips))


@pytest.fixture(scope="module")
def walk_plain(walk_timeline, clips):
    return compose(walk_timeline, motions(*clips), foot_lock=False)


def steps(p: np.ndarray) -> np.ndarray:
    """Per-frame displacement of every joint ``[F - 1, J]``."""
    return np.linalg.norm(np.diff(p, axis=0), axis=-1)


def test_frame_counts_and_joins(walk_composed, walk_timeline):
    lay = walk_composed.layout
    assert [j.kind for j in lay.joins] == ["overlap", "gap", "adjacent"]
    assert lay.count == (251, 231, 181, 81)
    assert lay.joins[0].n_frames == 120 and lay.joins[1].n_frames == 60
    assert walk_composed.n_frames == 251 + 231 - 120 + 60 + 181 + 81
    assert walk_composed.fps == 120.0
    kinds = np.bincount(walk_composed.provenance.kind, minlength=4)
    assert kinds[KINDS.index("blend")] == 120 and kinds[KINDS.index("interpolated")] == 60
    assert kinds[KINDS.index("resampled")] == 0
    assert kinds[KINDS.index("retrieved")] == walk_composed.n_frames - 180


def test_trimmed_and_resampled_durations_are_exact(clips, starter):
    a = clips[0]
    tl = Timeline((block(a, 0, 299, 0.0),))
    assert compose(tl, motions(a)).n_frames == 300
    t = tl.trim_start(0, 40).trim_end(0, 139)
    c = compose(t, motions(a))
    assert c.n_frames == 100 and {e["frame"] for e in c.per_frame()} == set(range(40, 140))
    one = compose(t.trim(0, 77, 77), motions(a))
    assert one.n_frames == 1 and one.per_frame() == [{"i": 0, "kind": "retrieved", "source": "s1", "frame": 77}]
    for dur, n in ((0.5, 60), (1.0, 120), (2.5, 300), (1 / 120, 1)):
        r = compose(t.resample(0, dur), motions(a))
        assert r.n_frames == n
        pf = r.per_frame()
        assert all(e["kind"] == "resampled" for e in pf)
        if n > 1:  # the ends are the window's ends exactly
            assert pf[0]["inputs"] == [["s1", 40, 1.0]] and pf[-1]["inputs"] == [["s1", 139, 1.0]]
    # A 30 fps starter clip after a 120 fps walk plays at its own speed: 4 frames per source frame.
    w = starter["walk"]
    tl = Timeline((block(a, 0, 119, 0.0), block(w, 0, 29, 1.0)))
    c = compose(tl, motions(a, w))
    assert c.layout.count == (120, 120) and c.n_frames == 240
    assert np.all(c.provenance.kind[120:] == KINDS.index("resampled"))
    # ... and a 120 fps block in a 30 fps composition keeps every fourth frame.
    tl = Timeline((block(w, 0, 29, 0.0), block(a, 0, 119, 1.0)))
    assert compose(tl, motions(a, w)).layout.count == (30, 30)


def test_blend_is_continuous(walk_composed, walk_plain):
    for comp in (walk_plain, walk_composed):
        (bl,) = comp.blends
        a0, a1 = bl.frames
        st = steps(comp.positions)
        inside = st[a0 - 1 : a1 + 1].max(axis=0)  # into, through and out of the blend
        before = st[: a0 - 1].max(axis=0)
        after = st[a1 + 1 : a1 + 1 + 231 - 120].max(axis=0)
        neighbours = np.maximum(before, after)
        # Blending two walks adds the transition itself to the motion; measured ratio 1.07
        # (plain and locked). A pop would be many times the neighbours' largest step.
        ratio = inside / neighbours
        assert ratio.max() < 1.25, (ratio.max(), int(np.argmax(ratio)))


def _root_xz_steps(comp) -> np.ndarray:
    return np.linalg.norm(np.diff(comp.positions[:, 0, [0, 2]], axis=0), axis=1)


def test_root_is_aligned_at_every_join(walk_composed, clips):
    st = _root_xz_steps(walk_composed)
    lay = walk_composed.layout
    for j in lay.joins:
        f0 = lay.first[j.b]
        g0 = j.frames[0] if j.kind == "gap" else f0
        g1 = f0
        # Steps from just before the join (or gap) to just after the next block starts.
        at = st[g0 - 1 : g1 + 1]
        near = np.concatenate([st[g0 - 13 : g0 - 1], st[g1 + 1 : g1 + 13]])
        assert at.max() <= 1.5 * near.max() + 1e-3, (j.kind, at.max(), near.max())
    # Facing too: no heading jump anywhere but where block 3 is turned by its yaw_deg.
    turn = np.abs(np.diff(np.unwrap(quat.yaw(walk_composed.motion.rotations[:, 0]))))
    turn[lay.first[3] - 1] = 0.0
    assert turn.max() < math.radians(3.0)
    # At the overlap's first frame the later block's root is placed on the earlier's: the
    # blend of the two there is the first block's own root (horizontally).
    f0 = lay.joins[0].frames[0]
    src = clips[0].motion.root_positions[50 + f0]
    np.testing.assert_allclose(walk_composed.positions[f0, 0, [0, 2]], src[[0, 2]], atol=1e-9)


def test_later_block_heading_follows_the_previous_plus_its_yaw(walk_composed, walk_timeline):
    lay = walk_composed.layout
    yaw = np.unwrap(quat.yaw(walk_composed.motion.rotations[:, 0]))
    f0 = lay.first[3]
    # Adjacent join: the next heading is the previous one carried on by one frame, plus 15 deg.
    assert math.degrees(yaw[f0] - yaw[f0 - 1]) == pytest.approx(15.0, abs=1.0)


def test_first_block_keeps_its_root_and_turns_about_it(clips):
    a = clips[0]
    src = forward_kinematics(a.motion)[1]
    for deg in (0.0, 90.0):
        c = compose(Timeline((block(a, 30, 130, 0.0, yaw_deg=deg),)), motions(a))
        p = c.positions
        np.testing.assert_allclose(p[0, 0], src[30, 0], atol=1e-9)
        d = quat.yaw(c.motion.rotations[:, 0]) - quat.yaw(a.motion.rotations[30:131, 0])
        np.testing.assert_allclose(np.angle(np.exp(1j * (d - math.radians(deg)))), 0.0, atol=1e-9)
        if deg == 0.0:
            np.testing.assert_allclose(p, src[30:131], atol=1e-9)


def _unturned(p: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Positions relative to the root with the root's heading removed ``[F, J, 3]``."""
    q = np.zeros(yaw.shape + (4,))
    q[..., 0] = np.cos(-yaw / 2)
    q[..., 2] = np.sin(-yaw / 2)
    rel = p - p[:, :1]
    return quat.rotate(q[:, None], rel)


def test_retrieved_frames_are_their_source_frames(walk_composed, clips):
    by_path = {c.source: c for c in clips}
    comp = walk_composed
    skel = comp.motion.skeleton
    keys = {s.key: s.path for s in comp.sources}
    yaw_c = quat.yaw(comp.motion.rotations[:, 0])
    rel_c = _unturned(comp.positions, yaw_c)
    checked = 0
    for e in comp.per_frame():
        if e["kind"] != "retrieved":
            continue
        clip = by_path[keys[e["source"]]]
        f = e["frame"]
        # The source frame posed on the composition's skeleton (the first block's offsets).
        m = Motion(skel, clip.motion.rotations[f : f + 1], clip.motion.root_positions[f : f + 1], clip.fps)
        ps = forward_kinematics(m)[1]
        rel_s = _unturned(ps, quat.yaw(clip.motion.rotations[f : f + 1, 0]))
        np.testing.assert_allclose(rel_c[e["i"]], rel_s[0], atol=1e-6)
        checked += 1
    assert checked == comp.n_frames - 180
    # Blocks from the same clip as the first one: the very source poses, only moved and turned.
    a = clips[0]
    src = forward_kinematics(a.motion)[1]
    i0 = comp.layout.first[3] + 1
    f = 101
    rel_s = _unturned(src[f : f + 1], quat.yaw(a.motion.rotations[f : f + 1, 0]))
    np.testing.assert_allclose(rel_c[i0], rel_s[0], atol=1e-6)
    assert comp.positions[i0, 0, 1] == pytest.approx(src[f, 0, 1], abs=1e-9)  # height kept


def test_provenance_is_complete(walk_composed):
    pf = walk_composed.per_frame()
    assert [e["i"] for e in pf] == list(range(walk_composed.n_frames))
    keys = {s.key for s in walk_composed.sources}
    assert keys == {"s1", "s2", "s3"}  # clip 02_01 used twice is one source
    for e in pf:
        assert e["kind"] in KINDS
        if e["kind"] == "retrieved":
            assert e["source"] in keys and isinstance(e["frame"], int)
        else:
            ws = [w for _, _, w in e["inputs"]]
            assert sum(ws) == pytest.approx(1.0, abs=1e-12) and all(w > 0 for w in ws)
            assert {s for s, _, _ in e["inputs"]} <= keys
    blend = [e for e in pf if e["kind"] == "blend"]
    first = blend[0]["inputs"]
    assert {s for s, _, _ in first} == {"s1", "s2"}
    assert dict((s, f) for s, f, _ in first) == {"s1": 50 + 131, "s2": 50}
    gap = [e for e in pf if e["kind"] == "interpolated"]
    assert {s for s, _, _ in gap[0]["inputs"]} == {"s2", "s3"}
    assert dict((s, f) for s, f, _ in gap[0]["inputs"]) == {"s2": 280, "s3": 20}
    doc = provenance_document(walk_composed, software={"name": "sketchanim", "version": "9.9"},
                              database={"path": "x.sqlite", "sha256": "ab"}, source_info={"s1": {"sha256": "cd"}})
    assert doc["format"] == "sketchanim.provenance/1" and doc["frames"] == len(doc["per_frame"]) == walk_composed.n_frames
    assert doc["fps"] == 120.0 and doc["software"]["version"] == "9.9"
    assert doc["sources"]["s1"]["sha256"] == "cd" and doc["sources"]["s1"]["path"].endswith("02_01.amc")
    json.dumps(doc)  # plain JSON values


def test_foot_sliding_is_measured_and_reduced(walk_composed, walk_plain, clips):
    (locked,) = walk_composed.blends
    (plain,) = walk_plain.blends
    np.testing.assert_array_equal(locked.sliding_plain, plain.sliding_plain)
    np.testing.assert_array_equal(plain.sliding_locked, plain.sliding_plain)
    assert np.all(locked.contact_frames >= 20)
    # Measured: plain 0.11 / 0.12 m/s, locked 0.003 / 0.004 m/s.
    assert np.all(locked.sliding_plain > 0.05)
    assert np.all(locked.sliding_locked < 0.3 * locked.sliding_plain)
    # The locked frames are blends still; everything outside the blend is untouched.
    a0, a1 = locked.frames
    outside = np.ones(walk_plain.n_frames, bool)
    outside[a0 : a1 + 1] = False
    np.testing.assert_array_equal(walk_composed.motion.rotations[outside], walk_plain.motion.rotations[outside])
    # A second pair: 02_01 into 07_05 over one second.
    a, _, c = clips
    ba = block(a, 50, 300, 0.0)
    tl = Timeline((ba, block(c, 80, 310, ba.end - 1.0)))
    (bl,) = compose(tl, motions(a, c)).blends
    feet = bl.contact_frames >= 20
    assert feet.any()
    # Measured: plain 0.16 / 0.33 m/s, locked 0.02 / 0.02 m/s.
    assert np.all(bl.sliding_locked[feet] < 0.3 * bl.sliding_plain[feet])


def test_gap_interpolation(walk_composed):
    j = walk_composed.layout.joins[1]
    g0, g1 = j.frames
    p = walk_composed.positions
    # Interpolated frames move smoothly from the last frame before to the first after.
    st = steps(p)[g0 - 1 : g1 + 1]
    near = np.concatenate([steps(p)[g0 - 30 : g0 - 1], steps(p)[g1 + 1 : g1 + 30]])
    assert st.max() <= 1.5 * near.max()
    w = [e["inputs"] for e in walk_composed.per_frame()[g0 : g1 + 1]]
    second = [dict((s, v) for s, _, v in ins)["s3"] for ins in w]
    assert np.all(np.diff(second) > 0) and 0 < second[0] < second[-1] < 1


def test_nested_block_blends_in_and_out(starter):
    w, v = starter["walk"], starter["wave"]
    tl = Timeline((block(w, 0, 99, 0.0), block(v, 0, 29, 1.0)))
    c = compose(tl, motions(w, v))
    assert [j.kind for j in c.layout.joins] == ["nested"] and c.n_frames == 100
    pf = c.per_frame()
    assert all(e["kind"] == "blend" for e in pf[30:60])
    wv = [dict((s, x) for s, _, x in e["inputs"])["s2"] for e in pf[30:60]]
    assert max(wv) > 0.9 and wv[0] < 0.1 and wv[-1] < 0.1
    assert pf[60] == {"i": 60, "kind": "retrieved", "source": "s1", "frame": 60}
    np.testing.assert_allclose(c.positions[60:], forward_kinematics(w.motion)[1][60:], atol=1e-9)


def test_retrieved_only(clips):
    a, b, _ = clips
    ba = block(a, 0, 119, 0.0)
    ok = Timeline((ba, block(b, 0, 59, 1.0)), retrieved_only=True)
    c = compose(ok, motions(a, b))
    assert np.all(c.provenance.kind == KINDS.index("retrieved")) and c.n_frames == 180
    with pytest.raises(RetrievedOnlyError, match=r"join block 0 -> block 1 \(block 0 ends at 1\.000 s, block 1 starts at 0\.900 s\)"):
        compose(Timeline((ba, block(b, 0, 59, 0.9)), retrieved_only=True), motions(a, b))
    with pytest.raises(RetrievedOnlyError, match="join block 0 -> block 1 .*gap"):
        compose(Timeline((ba, block(b, 0, 59, 1.5)), retrieved_only=True), motions(a, b))


def test_missing_motion_and_bad_window(clips):
    a, b, _ = clips
    with pytest.raises(TimelineError, match="no motion given for .*16_15"):
        compose(Timeline((block(a, 0, 9, 0.0), block(b, 0, 9, 1.0))), motions(a))
    bad = Block(0, 400, 0.0, 120.0, source=a.source)
    with pytest.raises(TimelineError, match="to_frame 400 is past the clip's last frame 342"):
        compose(Timeline((bad,)), motions(a))
    with pytest.raises(TimelineError, match="empty"):
        compose(Timeline(), {})


def test_other_bone_lengths_keep_their_feet_on_the_floor(clips, starter):
    """A clip of another figure is posed on the first block's skeleton with its root scaled
    by the ratio of leg lengths, so its feet stay at its own floor height."""
    from sketchanim.core import footlock

    w, a = starter["walk"], clips[0]  # 1.75 m keyframed adult, then CMU subject 02 (1.36 m)
    for first, second in ((w, a), (a, w)):
        tl = Timeline((block(first, 0, 99, 0.0), block(second, 0, 99, 5.0)))
        c = compose(tl, motions(w, a))
        f1 = c.layout.first[1]
        feet = c.positions[f1:, list(footlock.FEET), 1].min(axis=1)
        own = footlock.floor_height(second.positions)
        assert abs(np.percentile(feet, 5) - own) < 0.01
