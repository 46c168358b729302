"""``compose(..., bone_lengths="own")``: every block keeps its own clip's bones.

Real clips of two actors (``cmu-asfamc/02/02_01.amc``, subject 2, and ``07/07_05.amc``,
subject 7; both walks at 120 fps). A retrieved frame composed with own bone lengths must be its
clip's frame only moved and turned by the alignment the composition records; with common bone
lengths the second actor is re-proportioned onto the first one's bones.
"""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core.compose import RETRIEVED, BlockPlacement, compose
from sketchanim.core.retarget import with_positions
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_PARENTS, forward_kinematics
from sketchanim.core.timeline import Block, Timeline, TimelineError

FILES = ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/07/07_05.amc")


@pytest.fixture(scope="module")
def clips(mocap):
    from sketchanim.storage.loader import load_clip

    return [load_clip(mocap / p) for p in FILES]


def block(clip, a, z, start, **kw) -> Block:
    return Block(a, z, start, clip.fps, source=clip.source, n_source_frames=clip.n_frames, **kw)


@pytest.fixture(scope="module")
def timeline(clips):
    a, b = clips
    ba = block(a, 20, 219, 0.0)  # 200 frames
    bb = block(b, 40, 239, ba.end - 0.25, yaw_deg=30.0)  # a 0.25 s overlap (blend)
    bc = block(a, 100, 199, bb.end + 0.3)  # a 0.3 s gap (interpolated)
    return Timeline((ba, bb, bc))


def own_motions(clips):
    return {c.source: with_positions(c.motion, c.positions) for c in clips}


def plain_motions(clips):
    return {c.source: c.motion for c in clips}


def retrieved_deviation_m(composed, clips, k) -> np.ndarray:
    """Distances [n, 18] (metres) of block k's retrieved frames from its clip's positions
    placed by the alignment the composition recorded."""
    b = composed.timeline.blocks[k]
    clip = next(c for c in clips if c.source == b.source)
    f0 = composed.layout.first[k]
    comp = f0 + np.arange(b.n_frames)
    frames = b.from_frame + np.arange(b.n_frames)
    keep = composed.provenance.kind[comp] == RETRIEVED
    src = clip.positions[frames[keep]]
    placed = composed.alignments[k].apply(src, src[:, 0])
    return np.linalg.norm(placed - composed.positions[comp[keep]], axis=-1)


def test_with_positions_reproduces_the_clip_exactly(clips):
    for c in clips:
        fk_stored = forward_kinematics(c.motion)[1]
        fk_exact = forward_kinematics(with_positions(c.motion, c.positions))[1]
        # the stored rotations on fixed offsets only approximate a non-rigid source ...
        assert np.abs(fk_stored - c.positions).max() > 1e-3
        # ... per-frame translations reproduce it to float rounding
        assert np.abs(fk_exact - c.positions).max() < 1e-9
    with pytest.raises(ValueError, match="positions must have shape"):
        with_positions(clips[0].motion, clips[0].positions[:5])


def test_own_bone_lengths_retrieved_frames_are_the_source_moved_and_turned(clips, timeline):
    c = compose(timeline, own_motions(clips), bone_lengths="own")
    assert c.bone_lengths == "own" and c.motion.translations is not None
    assert [a.block for a in c.alignments] == [0, 1, 2]
    assert all(a.root_scale == 1.0 for a in c.alignments)
    counts = np.bincount(c.provenance.kind, minlength=4)
    assert counts[0] > 400 and counts[1] == 30 and counts[2] == 36  # retrieved, 0.25 s blend, 0.3 s gap
    for k in range(3):
        err = retrieved_deviation_m(c, clips, k)
        assert err.size > 0 and err.max() < 1e-9, (k, err.max())
    # block 1 is turned by its yaw (30 deg) on top of the pivot: a real turn, not the identity
    assert abs(c.alignments[1].yaw_rad) > 0.1


def test_common_bone_lengths_reproportion_the_other_actor(clips, timeline):
    c = compose(timeline, plain_motions(clips))
    assert c.bone_lengths == "common" and c.motion.translations is None
    assert c.alignments[0].root_scale == 1.0 and c.alignments[2].root_scale == 1.0
    assert abs(c.alignments[1].root_scale - 1.0) > 0.01  # subject 7 on subject 2's legs
    own_actor = retrieved_deviation_m(c, clips, 0)
    other = retrieved_deviation_m(c, clips, 1)
    # the first actor is off only by the stored rotations' fit; the other actor by its bones
    assert 1e-4 < np.median(own_actor) < 0.01
    assert np.median(other) > 0.01 and np.median(other) > 3 * np.median(own_actor)


def test_default_is_common_unless_the_motions_carry_translations(clips, timeline):
    plain = compose(timeline, plain_motions(clips))
    common = compose(timeline, plain_motions(clips), bone_lengths="common")
    assert np.array_equal(plain.positions, common.positions)
    assert np.array_equal(plain.motion.rotations, common.motion.rotations)
    inferred = compose(timeline, own_motions(clips))  # e.g. composed again from c.motions
    assert inferred.bone_lengths == "own"
    with pytest.raises(TimelineError, match="bone_lengths must be one of common, own, got 'both'"):
        compose(timeline, plain_motions(clips), bone_lengths="both")


def test_blend_lerps_the_two_actors_bones(clips, timeline):
    c = compose(timeline, own_motions(clips), bone_lengths="own")
    j = CANONICAL_INDEX["l_knee"]
    femur = np.linalg.norm(c.positions[:, j] - c.positions[:, CANONICAL_PARENTS[j]], axis=-1)
    la = np.median(np.linalg.norm(clips[0].positions[:, j] - clips[0].positions[:, CANONICAL_PARENTS[j]], axis=-1))
    lb = np.median(np.linalg.norm(clips[1].positions[:, j] - clips[1].positions[:, CANONICAL_PARENTS[j]], axis=-1))
    assert abs(la - lb) > 0.005
    a0, a1 = c.layout.joins[0].frames
    mid = femur[(a0 + a1) // 2]
    assert min(la, lb) - 0.003 < mid < max(la, lb) + 0.003


def test_anchor_placement_keeps_the_recorded_alignments_true(clips, timeline):
    # block 1 is the anchor: block 0's frames are turned and moved with it after they were placed
    c = compose(timeline, own_motions(clips), bone_lengths="own",
                placements=[BlockPlacement(1, (3.0, -2.0), 120.0)])
    assert c.placements[0].anchor
    for k in range(3):
        assert retrieved_deviation_m(c, clips, k).max() < 1e-9
