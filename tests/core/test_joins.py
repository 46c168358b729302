"""The blend length of a join (core.joins) and splits that compose exactly (core.compose).

Real clips: CMU ``02/02_01`` (walk), ``09/09_06`` (run), ``16/16_15`` (walk) and the
backflip, all 120 fps. A split is a block followed end to end by the same clip from the next
frame: composed, it must be that clip played on, with no turn or move at the join.
"""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core.compose import compose
from sketchanim.core.joins import (
    BLEND_MAX_S,
    BLEND_MIN_S,
    FAST_M_S,
    SLOW_M_S,
    blend_length,
    mean_joint_speed,
    speed_window,
)
from sketchanim.core.skeleton import forward_kinematics
from sketchanim.core.timeline import Block, Timeline
from sketchanim.report.flags import flags

CLIPS = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/09/09_06.amc", "cmu-asfamc/16/16_15.amc",
         "cmu-asfamc/renamed-unknown-subject/gsimchoni/backflip.amc")


@pytest.fixture(scope="module")
def clips(mocap):
    from sketchanim.storage.loader import load_clip

    return [load_clip(mocap / p) for p in CLIPS]


def moving(speed_m_s: float, frames: int = 31, fps: float = 30.0, joints: int = 18,
           travel_m_s: float = 0.0) -> np.ndarray:
    """The pelvis travelling along +Z at ``travel_m_s``, every other joint moving along +X
    relative to it at ``speed_m_s``."""
    t = np.arange(frames) / fps
    pos = np.zeros((frames, joints, 3))
    pos[:, 1:, 0] = (speed_m_s * t)[:, None]
    pos[..., 1] = np.linspace(0.0, 1.7, joints)[None]
    pos[..., 2] = (travel_m_s * t)[:, None]
    return pos


def test_mean_joint_speed_is_metres_per_second():
    assert mean_joint_speed(moving(1.8), 30.0) == pytest.approx(1.8 * 17 / 18)
    assert mean_joint_speed(moving(1.8, fps=120.0), 120.0) == pytest.approx(1.8 * 17 / 18)
    # Travel alone (the whole body gliding at 4 m/s) changes no pose.
    assert mean_joint_speed(moving(0.0, travel_m_s=4.0), 30.0) == pytest.approx(0.0)
    assert mean_joint_speed(moving(2.0)[:1], 30.0) == 0.0


def test_blend_length_rule():
    """Slow: the longest blend; fast: the shortest; linear between; the faster side decides."""
    k = 18 / 17  # moving(v) has 17 of 18 joints at v
    assert blend_length(moving(0.0), moving(0.2), 30.0) == pytest.approx(BLEND_MAX_S)
    assert blend_length(moving(SLOW_M_S * k), moving(0.1), 30.0) == pytest.approx(BLEND_MAX_S)
    assert blend_length(moving(FAST_M_S * k), moving(0.1), 30.0) == pytest.approx(BLEND_MIN_S)
    assert blend_length(moving(9.0), moving(9.0), 30.0) == pytest.approx(BLEND_MIN_S)
    mid = (SLOW_M_S + FAST_M_S) / 2 * k
    assert blend_length(moving(0.1), moving(mid), 30.0) == pytest.approx((BLEND_MAX_S + BLEND_MIN_S) / 2)
    assert blend_length(moving(mid, travel_m_s=5.0), moving(0.0), 30.0) == pytest.approx(
        (BLEND_MAX_S + BLEND_MIN_S) / 2)
    # Each side at its own rate: the same 2 m/s seen at 120 and 30 fps.
    assert blend_length(moving(2.0, fps=120.0), moving(0.0), 120.0, 30.0) == pytest.approx(
        blend_length(moving(2.0), moving(0.0), 30.0))
    assert (BLEND_MIN_S, BLEND_MAX_S) == (0.2, 0.5)


def test_bad_positions_raise_one_line():
    with pytest.raises(ValueError, match=r"positions must be \[frames, joints, 3\]"):
        blend_length(np.zeros((5, 3)), moving(0.0), 30.0)
    bad = moving(1.0)
    bad[3, 2, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        blend_length(bad, moving(0.0), 30.0)
    with pytest.raises(ValueError, match="fps must be a positive"):
        blend_length(moving(1.0), moving(0.0), 0.0)


def test_real_motion_gets_a_shorter_blend_when_fast(clips):
    """A walk's frames give a longer blend than a run's, a backflip's the shortest; all in range."""
    walk, run, _, flip = clips

    def length(c, frame):
        pos = forward_kinematics(c.motion)[1]
        w = speed_window(pos, frame, c.fps, before=True)
        assert len(w) == int(round(0.5 * c.fps)) + 1
        return blend_length(w, speed_window(pos, frame, c.fps, before=False), c.fps)

    walk_s, run_s = length(walk, 200), length(run, 60)
    flip_s = min(length(flip, f) for f in range(60, flip.n_frames - 60, 20))
    assert BLEND_MIN_S <= flip_s < run_s < walk_s <= BLEND_MAX_S, (walk_s, run_s, flip_s)


def _split_timeline(c, cuts) -> Timeline:
    edges = [0, *cuts, c.n_frames]
    blocks, t = [], 0.0
    for a, z in zip(edges[:-1], edges[1:]):
        b = Block(a, z - 1, t, c.fps, source=c.source, n_source_frames=c.n_frames)
        blocks.append(b)
        t = b.end
    return Timeline(tuple(blocks))


@pytest.mark.parametrize("bone_lengths", ["common", "own"])
def test_splits_compose_as_the_clip_played_on(clips, bone_lengths):
    """Each clip split at 7 places composes to the same positions as the whole clip (within
    float rounding), records the same alignment for every piece, and no cut is flagged."""
    for c in clips:
        cuts = sorted({int(x) for x in np.linspace(15, c.n_frames - 15, 7)})
        whole = compose(Timeline((Block(0, c.n_frames - 1, 0.0, c.fps, source=c.source),)),
                        {c.source: c.motion}, bone_lengths=bone_lengths, foot_lock=False)
        split = compose(_split_timeline(c, cuts), {c.source: c.motion}, bone_lengths=bone_lengths,
                        foot_lock=False)
        assert [j.kind for j in split.layout.joins] == ["adjacent"] * len(cuts)
        assert split.n_frames == whole.n_frames
        assert np.abs(np.asarray(split.positions) - np.asarray(whole.positions)).max() < 1e-9, c.source
        first = split.alignments[0]
        for a in split.alignments[1:]:
            assert a.yaw_rad == first.yaw_rad and a.translation == first.translation
        assert [f for f in flags(split) if f["kind"] == "cut"] == [], c.source


def test_a_turned_or_skipping_block_is_not_a_split(clips):
    """A next block with a yaw of its own, or starting two frames on, is aligned by the
    velocities as before (its turn is the previous block's plus its yaw)."""
    walk = clips[0]
    a = Block(0, 99, 0.0, walk.fps, source=walk.source)
    turned = Block(100, 200, a.end, walk.fps, source=walk.source, yaw_deg=30.0)
    comp = compose(Timeline((a, turned)), {walk.source: walk.motion}, foot_lock=False)
    dyaw = np.degrees(comp.alignments[1].yaw_rad - comp.alignments[0].yaw_rad)
    assert abs(dyaw - 30.0) < 5.0 and abs(dyaw - 30.0) > 1e-9
    skip = Block(101, 200, a.end, walk.fps, source=walk.source)
    comp = compose(Timeline((a, skip)), {walk.source: walk.motion}, foot_lock=False)
    assert comp.alignments[1].translation != comp.alignments[0].translation


def test_fitted_length_grows_for_poses_far_apart(clips):
    """Never shorter than the speed rule; a walk (02_01 frame 200) joined to a run's frame in
    another phase of the stride (09_06 frame 10) gets a longer blend than the speed rule's
    (0.67 s, not 0.38); never above LONGEST_S nor the frames there are."""
    from sketchanim.core.joins import LONGEST_S, fitted_blend_length

    walk, run, _, flip = clips
    pw, pr, pf = (np.asarray(forward_kinematics(c.motion)[1]) for c in (walk, run, flip))
    fps = walk.fps
    base = blend_length(speed_window(pw, 200, fps, before=True), speed_window(pw, 201, fps, before=False), fps)
    assert fitted_blend_length(pw, 200, pw, 201, fps) >= base
    far = fitted_blend_length(pw, 200, pr, 10, fps)
    base_far = blend_length(speed_window(pw, 200, fps, before=True), speed_window(pr, 10, fps, before=False), fps)
    assert base_far + 0.2 < far <= LONGEST_S
    assert fitted_blend_length(pw, 20, pf, 120, fps) <= max(21 / fps, BLEND_MAX_S)
    with pytest.raises(ValueError, match="next_clip: frame 9999 is outside"):
        fitted_blend_length(pw, 200, pf, 9999, fps)
    with pytest.raises(ValueError, match=r"prev_clip must be \[frames, 18 canonical joints, 3\]"):
        fitted_blend_length(pw[:, :5], 200, pf, 10, fps)
