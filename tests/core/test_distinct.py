"""Distinct answers (core.distinct): near-identical results grouped on real cyclic motion, the
depth flip of a pose under orthographic projection, and the first row's flipped alternative.

The cycles are real: the shared jumping jacks (30 fps, one jack about every 34 frames) and CMU
16_15's walk (120 fps, one gait cycle about every 139 frames, a step every half cycle, the
other leg leading: the mirror the pose metric allows).
"""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core import snapshots as S
from sketchanim.core.camera import project
from sketchanim.core.consensus import turned_distance
from sketchanim.core.distinct import (
    DEFAULT_THRESHOLD,
    FLIP_MISSING,
    depth_flip,
    distinct_grid,
    distinct_results,
    group_results,
    limb_flip,
)
from sketchanim.core.skeleton import CANONICAL_PARENTS, MIRROR_INDEX

JACKS = "cmu-bvh-variants/animated-drawings/jumping_jacks.bvh"
WALK = "cmu-asfamc/16/16_15.amc"


def body_frames(mocap, rel):
    from sketchanim.storage.loader import load_clip

    pos = np.asarray(load_clip(mocap / rel).positions, np.float64)
    body, _, _ = S.normalise(pos, np.arange(len(pos)), S.stature(positions=pos))
    return body.astype(np.float64)


@pytest.fixture(scope="module")
def jacks(mocap):
    return body_frames(mocap, JACKS)


@pytest.fixture(scope="module")
def walk(mocap):
    return body_frames(mocap, WALK)


def test_one_jumping_jack_a_cycle_apart_is_one_group(jacks):
    # arms half raised on the way up in three successive jacks; standing (2, 112); arms overhead (30)
    frames = [20, 55, 87, 2, 112, 30]
    d = turned_distance(jacks[frames][:, None], jacks[frames][None])
    assert d[0, 1] < 0.02 and d[0, 2] < 0.02 and d[3, 4] < 0.03  # a cycle apart: the same pose
    assert d[0, 3] > 0.08 and d[0, 5] > 0.1 and d[3, 5] > 0.1  # different phases: different poses
    scores = [0.891, 0.891, 0.891, 0.88, 0.87, 0.86]
    groups = group_results(jacks[frames], scores, 1.0, DEFAULT_THRESHOLD)
    assert groups == [[0, 1, 2], [3, 4], [5]]
    # the representative is the best-scored member, whatever the order given
    groups = group_results(jacks[frames], [0.80, 0.891, 0.85, 0.7, 0.75, 0.9], 1.0, DEFAULT_THRESHOLD)
    assert groups == [[5], [1, 2, 0], [4, 3]]


def test_a_walks_repeated_phase_groups_and_its_other_phases_do_not(walk, jacks):
    # frame 100 and one gait cycle later (239, 381); 170 is the other leg's step (the mirror);
    # 60 is a third of a step earlier: the nearest other phase (every walking pose lies within
    # 0.05 of stature of every other); a jumping jack is another movement
    poses = np.stack([walk[100], walk[239], walk[381], walk[170], walk[60], jacks[30]])
    d = turned_distance(poses, walk[100])
    assert (d[:4] < 0.02).all() and 0.04 < d[4] < 0.05 and d[5] > 0.15, d
    groups = group_results(poses, np.linspace(0.95, 0.90, len(poses)))
    assert groups == [[0, 1, 2, 3], [4], [5]]


def test_stature_scales_the_threshold(walk):
    # the same poses in metres (stature 1.7) group exactly as in units of stature
    frames = [100, 239, 60]
    g1 = group_results(walk[frames], [0.9, 0.8, 0.7], 1.0, 0.04)
    g2 = group_results(walk[frames] * 1.7, [0.9, 0.8, 0.7], 1.7, 0.04)
    g3 = group_results(walk[frames] * 1.7, [0.9, 0.8, 0.7], [1.7, 1.7, 1.7], 0.04)
    assert g1 == g2 == g3 == [[0, 1], [2]]
    assert group_results(walk[frames], [0.9, 0.8, 0.7], 1.0, 0.0) == [[0], [1], [2]]


def test_groups_never_chain_beyond_the_threshold(walk):
    # consecutive frames 4 apart: each close to the next, the ends far apart; every member of a
    # group is within the threshold of its representative (star, not chain)
    frames = list(range(40, 100, 4))
    scores = np.linspace(0.9, 0.8, len(frames))
    groups = group_results(walk[frames], scores, 1.0, 0.02)
    assert len(groups) > 1
    for g in groups:
        assert (turned_distance(walk[frames][g], walk[frames][g[0]]) <= 0.02).all()
        assert list(scores[g]) == sorted(scores[g], reverse=True)
    assert sorted(i for g in groups for i in g) == list(range(len(frames)))


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="poses must have shape"):
        group_results(np.zeros((3, 17, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="scores must have shape"):
        group_results(np.zeros((3, 18, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="stature"):
        group_results(np.zeros((3, 18, 3)), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="cameras must have shape"):
        distinct_grid(np.zeros((3, 18, 3)), np.zeros(3), np.zeros((3, 3)))
    assert group_results(np.zeros((0, 18, 3)), np.zeros(0)) == []
    # a NaN score goes last, in its own group or another's, never lost
    g = group_results(np.zeros((3, 18, 3)), [np.nan, 0.5, 0.6])
    assert g == [[2, 1, 0]]


@pytest.mark.parametrize("az, el", [(0.0, 0.0), (37.0, 25.0), (-120.0, 60.0), (170.0, -30.0), (90.0, 89.0)])
def test_depth_flip_is_an_involution_that_draws_the_same_figure(walk, jacks, az, el):
    rng = np.random.default_rng(abs(int(az * 7 + el)))
    for pose in (walk[100], walk[60], jacks[30], jacks[2]):
        pose = pose + rng.normal(0, 0.01, 3)  # the pelvis need not be at the origin
        q = depth_flip(pose, az, el)
        # twice is the pose again
        assert np.abs(depth_flip(q, az, el) - pose).max() < 1e-12
        # the same drawing under the matched camera, left and right exchanged
        a, e = np.radians(az), np.radians(el)
        assert np.abs(project(q, a, e)[MIRROR_INDEX] - project(pose, a, e)).max() < 1e-9
        # a valid body: each bone as long as its mirror bone was (only depth changed)
        bones = np.arange(1, 18)
        lq = np.linalg.norm(q[bones] - q[CANONICAL_PARENTS[bones]], axis=1)
        m = MIRROR_INDEX[bones]
        lp = np.linalg.norm(pose[m] - pose[CANONICAL_PARENTS[m]], axis=1)
        assert np.abs(lq - lp).max() < 1e-12
        assert np.abs(q[0] - pose[0]).max() < 1e-15  # the pelvis stays


@pytest.mark.parametrize("limb", ["l_arm", "r_arm", "l_leg", "r_leg"])
def test_a_limb_flip_draws_the_same_figure_with_the_same_labels(walk, jacks, limb):
    for pose, (az, el) in ((walk[60], (37.0, 25.0)), (jacks[30], (-120.0, 60.0)), (jacks[20], (10.0, 0.0))):
        q = limb_flip(pose, az, el, limb)
        assert np.abs(limb_flip(q, az, el, limb) - pose).max() < 1e-12
        a, e = np.radians(az), np.radians(el)
        assert np.abs(project(q, a, e) - project(pose, a, e)).max() < 1e-9
        bones = np.arange(1, 18)
        lq = np.linalg.norm(q[bones] - q[CANONICAL_PARENTS[bones]], axis=1)
        lp = np.linalg.norm(pose[bones] - pose[CANONICAL_PARENTS[bones]], axis=1)
        assert np.abs(lq - lp).max() < 1e-12
        moved = np.flatnonzero(np.abs(q - pose).max(axis=1) > 1e-12)
        assert set(moved) <= {7, 8, 10, 11, 13, 14, 16, 17}  # elbows, hands, knees, feet only
    with pytest.raises(KeyError):
        limb_flip(walk[60], 0.0, 0.0, "tail")


def test_depth_flip_from_a_level_camera_is_the_same_pose_and_from_above_another(walk):
    # level: the reflection is the mirror turned about the vertical, which the pose metric forgives
    assert turned_distance(depth_flip(walk[60], 40.0, 0.0), walk[60]) < 1e-9
    # 30 degrees up: the mirror tilted by 60 degrees, a distinct reading of the drawing
    assert turned_distance(depth_flip(walk[60], 40.0, 30.0), walk[60]) > 0.15
    with pytest.raises(ValueError, match="pose must have shape"):
        depth_flip(np.zeros((17, 3)), 0.0, 0.0)


def flip_case(walk, jacks):
    """Results: the top pose (a walk, camera 45 deg up) twice (a cycle apart), three jumping
    jack poses, and the top pose's depth flip (the mirror tilted 90 deg) scored low."""
    top = walk[100]
    flipped = depth_flip(top, 30.0, 45.0)
    poses = np.stack([top, walk[239], jacks[30], jacks[2], flipped + 0.001, jacks[55]])
    scores = np.array([0.95, 0.94, 0.93, 0.92, 0.80, 0.79])
    cams = np.array([[30.0, 45.0], [10.0, 40.0], [0.0, 0.0], [0.0, 0.0], [30.0, 45.0], [0.0, 0.0]])
    return poses, scores, cams


def test_the_flipped_alternative_takes_the_first_rows_last_tile(walk, jacks):
    poses, scores, cams = flip_case(walk, jacks)
    plain = group_results(poses, scores)
    assert plain == [[0, 1], [2], [3], [4], [5]]
    grid = distinct_grid(poses, scores, cams, 1.0, row=3)
    assert grid.flipped == 4 and grid.note == ""
    assert grid.order == [0, 2, 4, 3, 5]  # the top group, the next distinct pose, the flip
    assert sorted(i for g in grid.groups for i in g) == list(range(6))
    assert distinct_results(poses, scores, cams, 1.0) == grid.order
    # without the flip: the grouped order alone
    assert distinct_results(poses, scores, cams, 1.0, flip=False) == [g[0] for g in plain]


def test_no_flipped_pose_among_the_results_says_so_and_offers_nothing(walk, jacks):
    poses, scores, cams = flip_case(walk, jacks)
    keep = [0, 1, 2, 3, 5]
    grid = distinct_grid(poses[keep], scores[keep], cams[keep])
    assert grid.flipped == -1 and grid.note == FLIP_MISSING
    assert grid.groups == tuple(tuple(g) for g in group_results(poses[keep], scores[keep]))


def test_a_level_top_camera_needs_no_alternative(walk, jacks):
    poses, scores, cams = flip_case(walk, jacks)
    cams[0] = (30.0, 0.0)  # the flip is the top pose itself: nothing moves, nothing said
    grid = distinct_grid(poses, scores, cams)
    assert grid.flipped == -1 and grid.note == ""
    assert grid.groups == tuple(tuple(g) for g in group_results(poses, scores))


def test_a_flipped_group_moves_whole(walk, jacks):
    poses, scores, cams = flip_case(walk, jacks)
    # a second copy of the flip, scored above the first: it is the representative, both move
    poses = np.concatenate([poses, depth_flip(walk[100], 30.0, 45.0)[None] + 0.002])
    scores = np.r_[scores, 0.81]
    cams = np.concatenate([cams, [[0.0, 0.0]]])
    grid = distinct_grid(poses, scores, cams)
    assert grid.flipped == 6 and grid.order[2] == 6
    assert grid.groups[2] == (6, 4)


def test_a_member_close_to_the_flip_leaves_its_group(walk, jacks):
    poses, scores, cams = flip_case(walk, jacks)
    flipped = depth_flip(walk[100], 30.0, 45.0)
    hands = [8, 11]

    def moved(t):
        p = flipped.copy()
        p[hands, 1] += t
        return p

    # two hands moved by t move the pose t / 9 (18 joints): the representative 1.4 thresholds
    # from the flip, too far; its member 0.6 thresholds, close, and 0.8 from the representative
    rep, member = moved(9 * 1.4 * DEFAULT_THRESHOLD), moved(9 * 0.6 * DEFAULT_THRESHOLD)
    assert turned_distance(rep, flipped) > DEFAULT_THRESHOLD
    assert turned_distance(member, flipped) <= DEFAULT_THRESHOLD
    assert turned_distance(member, rep) <= DEFAULT_THRESHOLD
    keep = [0, 1, 2, 3, 5]
    poses = np.concatenate([poses[keep], [rep, member]])
    scores = np.r_[scores[keep], 0.85, 0.84]
    cams = np.concatenate([cams[keep], [[0.0, 0.0], [0.0, 0.0]]])
    assert [5, 6] in group_results(poses, scores)
    grid = distinct_grid(poses, scores, cams)
    assert grid.flipped == 6 and grid.groups[2] == (6,)
    assert (5,) in grid.groups  # the representative stays, alone


def test_limb_flips_fill_the_first_row_after_the_body_flip(walk, jacks):
    top = jacks[30]  # arms overhead, seen from 40 deg up
    arm = limb_flip(top, 30.0, 40.0, "l_arm")
    leg = limb_flip(top, 30.0, 40.0, "r_leg")
    poses = np.stack([top, jacks[2], jacks[55], walk[100], arm, leg])
    assert (turned_distance(poses[:4], arm) > DEFAULT_THRESHOLD).all()
    assert (turned_distance(poses[:4], leg) > DEFAULT_THRESHOLD).all()
    scores = np.array([0.95, 0.94, 0.93, 0.92, 0.85, 0.84])
    cams = np.tile([30.0, 40.0], (6, 1))
    assert distinct_grid(poses, scores, cams).order == [0, 1, 2, 3, 4, 5]  # limbs off: score order
    grid = distinct_grid(poses, scores, cams, limbs=True, row=3)
    assert grid.note == FLIP_MISSING and grid.flipped == -1  # the whole-body flip is not held
    assert grid.alternatives == (4, 5) and grid.order == [0, 4, 5, 1, 2, 3]
    grid = distinct_grid(poses, scores, cams, limbs=True, row=2)  # room for one
    assert grid.alternatives == (4,) and grid.order == [0, 4, 1, 2, 3, 5]
