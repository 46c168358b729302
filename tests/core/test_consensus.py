"""Result selection among near-tied matches (core.consensus) and length-aware bone weights
(core.bone_weights)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import bone_weights as BW
from sketchanim.core import camera as cam
from sketchanim.core import consensus as C
from sketchanim.core import match as M
from sketchanim.core.pose2d import from_points
from sketchanim.core.skeleton import CANONICAL_INDEX, MIRROR_INDEX

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _matchdata import random_poses  # noqa: E402


def _turn(p, a):
    c, s = np.cos(a), np.sin(a)
    out = p.copy()
    out[..., 0] = c * p[..., 0] + s * p[..., 2]
    out[..., 2] = -s * p[..., 0] + c * p[..., 2]
    return out


def _brute(a, b):
    """Mean joint distance minimised over a fine yaw grid, mirror allowed."""
    best = np.inf
    a = a - a[:1]
    b = b - b[:1]
    for x in (a, a[MIRROR_INDEX] * np.array([-1.0, 1.0, 1.0])):
        for t in np.linspace(-np.pi, np.pi, 3601):
            best = min(best, np.linalg.norm(_turn(x, t) - b, axis=-1).mean())
    return best


# ------------------------------------------------------------------ pose distances


def test_pose_distance_ignores_turn_mirror_and_pelvis_position():
    p = random_poses(1, seed=4)[0]
    q = _turn(p, 1.1) + np.array([0.3, -0.2, 0.5])
    m = p[MIRROR_INDEX] * np.array([-1.0, 1.0, 1.0])
    D = C.pose_distances(np.stack([p, q, m]))
    assert np.allclose(D, 0.0, atol=1e-6)


def test_pose_distance_of_one_raised_joint_is_its_share_of_the_mean():
    p = random_poses(1, seed=5)[0]
    q = p.copy()
    q[CANONICAL_INDEX["head"], 1] += 0.18  # vertical: no turn can take any of it back
    D = C.pose_distances(np.stack([p, q]))
    assert D[0, 1] == pytest.approx(0.18 / 18, abs=1e-9)
    assert D[1, 0] == pytest.approx(0.18 / 18, abs=1e-9)


def test_pose_distance_matches_a_brute_force_turn_search():
    p = random_poses(4, seed=6)
    D = C.pose_distances(p)
    for a, b in ((0, 1), (2, 3), (1, 3)):
        assert D[a, b] == pytest.approx(_brute(p[a], p[b]), abs=2e-4)


def test_pose_distance_rejects_a_bad_shape():
    with pytest.raises(ValueError, match="shape"):
        C.pose_distances(np.zeros((3, 17, 3)))


# ------------------------------------------------------------------ selection


def _cluster_distances(groups):
    """Distances 0.01 inside a group, 0.2 across groups; ``groups[i]`` is candidate i's group."""
    g = np.asarray(groups)
    return np.where(g[:, None] == g[None, :], 0.01, 0.2) * (1 - np.eye(len(g)))


def test_clean_sketch_keeps_the_score_order():
    s = np.array([0.999, 0.97, 0.96, 0.95, 0.94])
    order = C.select(s, _cluster_distances([0, 1, 2, 3, 4]), 5)
    assert order.tolist() == [0, 1, 2, 3, 4]


def test_exact_frame_stays_first_beside_a_neighbour_that_covers_it():
    # candidate 1 is within the radius of the exact frame 0 and of two more; its own score is
    # 0.015 lower (weight e^-3.75): the exact frame must stay first
    s = np.array([0.999, 0.984, 0.983, 0.983])
    D = np.full((4, 4), 0.2)
    D[0, 1] = D[1, 0] = 0.03
    D[1, 2] = D[2, 1] = D[1, 3] = D[3, 1] = D[2, 3] = D[3, 2] = 0.01
    np.fill_diagonal(D, 0.0)
    assert C.select(s, D, 1)[0] == 0
    # without the self weight the neighbour covering more weight would win
    assert C.select(s, D, 1, self_weight=0.0)[0] == 1


def test_near_ties_choose_the_pose_most_candidates_agree_on():
    # the top score is a lone reading; three candidates a hair lower agree on another pose
    s = np.array([0.950, 0.949, 0.9485, 0.948, 0.900])
    order = C.select(s, _cluster_distances([0, 1, 1, 1, 2]), 3)
    assert order[0] == 1  # best-scored member of the agreeing group
    # the next slot goes to the other reading, not to a second copy of the first
    assert order[1] == 0
    assert order[2] == 4


def test_duplicates_follow_in_score_order_once_everything_is_covered():
    s = np.array([0.95, 0.949, 0.948, 0.947])
    order = C.select(s, _cluster_distances([0, 0, 1, 1]), 4)
    assert sorted(order[:2].tolist()) == [0, 2]
    assert order[2:].tolist() == [1, 3]


def test_select_returns_at_most_the_candidates_given_and_checks_its_input():
    s = np.array([0.9, 0.8])
    assert len(C.select(s, np.zeros((2, 2)), 10)) == 2
    assert len(C.select(s, np.zeros((2, 2)), 0)) == 0
    with pytest.raises(ValueError, match="expected"):
        C.select(s, np.zeros((3, 3)), 2)
    with pytest.raises(ValueError, match="finite"):
        C.select(np.array([0.9, np.nan]), np.zeros((2, 2)), 2)
    with pytest.raises(ValueError, match="positive"):
        C.select(s, np.zeros((2, 2)), 2, tau=0.0)


# ------------------------------------------------------------------ bone weights


def test_length_factor_rule():
    f = BW.length_factor(np.array([0.0, 10.0, 25.0, 50.0, 100.0]), 100.0, knee=0.25, power=1.0)
    assert f.tolist() == pytest.approx([0.0, 0.4, 1.0, 1.0, 1.0])
    f2 = BW.length_factor(np.array([10.0, 50.0, 100.0]), 100.0, knee=1.0, power=2.0)
    assert f2.tolist() == pytest.approx([0.01, 0.25, 1.0])
    assert BW.length_factor(np.array([3.0]), 0.0).tolist() == [1.0]
    assert BW.length_factor(np.array([3.0]), 10.0, knee=0.0).tolist() == [1.0]
    with pytest.raises(ValueError, match="power"):
        BW.length_factor(np.array([1.0]), 1.0, power=-1.0)


def test_sketched_lengths_and_size():
    pts = np.full((18, 2), np.nan)
    J = CANONICAL_INDEX
    pts[J["pelvis"]] = (0.0, 0.0)
    pts[J["collar"]] = (0.0, -30.0)
    pts[J["l_hip"]] = (4.0, 0.0)
    present = ~np.isnan(pts[:, 0])
    length, size = BW.sketched_lengths(pts, present, M.BONE_FROM, M.BONE_TO)
    assert size == pytest.approx(30.0)
    assert length[M.BONE_NAMES.index("spine")] == pytest.approx(30.0)
    assert length[M.BONE_NAMES.index("l_hip")] == pytest.approx(4.0)
    assert length[M.BONE_NAMES.index("r_hip")] == 0.0


def test_knee_and_power_one_reproduce_the_matchers_weights():
    """length_factor(knee=RELIABLE_LENGTH, power=1) is the rule prepare_query applies today,
    so the matcher can call it without changing a single weight."""
    p = random_poses(3, seed=8)
    for i, (az, el) in enumerate(((0.3, 0.2), (1.9, -0.3), (-2.5, 0.9))):
        pts = cam.project(p[i], az, el) * 300 + 500
        pose = from_points(pts)
        q = M.prepare_query(pose)
        length, size = BW.sketched_lengths(pose.points, pose.present, M.BONE_FROM, M.BONE_TO)
        w = M.BONE_WEIGHT * (length > 0) * BW.length_factor(length, size, knee=M.RELIABLE_LENGTH, power=1.0)
        assert np.allclose(q.weights, w, rtol=1e-6, atol=1e-7)


# ------------------------------------------------------------------ joint fit

from sketchanim.core import joint_fit as JF  # noqa: E402


def test_joint_residual_is_zero_for_the_drawn_pose_whatever_scale_offset_and_labels():
    p = random_poses(150, seed=9)[::50]  # three takes: three different poses
    az, el = 0.7, 0.25
    pts = cam.project(p[0], az, el) * 237.0 + np.array([410.0, 133.0])
    pose = from_points(pts).swapped(True, False)  # labels unknown: arms exchanged
    r = JF.residuals(pose.points, pose.present, p, np.full(3, az), np.full(3, el))
    assert r[0] < 1e-9
    assert r[1] > 0.02 and r[2] > 0.02
    # with the labels declared known, the exchanged arms are an error
    known = JF.residuals(pose.points, pose.present, p[:1], [az], [el], lr_known=True)
    assert known[0] > 0.01


def test_joint_residual_grows_with_a_moved_joint_and_needs_three_joints():
    p = random_poses(1, seed=10)
    pts = cam.project(p[0], 0.0, 0.0) * 300.0 + 500.0
    moved = pts.copy()
    moved[CANONICAL_INDEX["l_hand"]] += (30.0, 0.0)
    r0 = JF.residuals(from_points(pts).points, from_points(pts).present, p, [0.0], [0.0])[0]
    pm = from_points(moved)
    r1 = JF.residuals(pm.points, pm.present, p, [0.0], [0.0])[0]
    assert r0 < 1e-9 < r1 < 30.0 / 16 / 100 * 3  # mean of 16 joints, a share of one 30 px error
    few = np.full((18, 2), np.nan)
    few[[CANONICAL_INDEX["pelvis"], CANONICAL_INDEX["collar"]]] = pts[[CANONICAL_INDEX["pelvis"], CANONICAL_INDEX["collar"]]]
    pf = from_points(few)
    assert np.isinf(JF.residuals(pf.points, pf.present, p, [0.0], [0.0])).all()


def test_rerank_scores():
    s = JF.rerank_scores(np.array([0.95, 0.94]), np.array([0.05, np.inf]), 1.0)
    assert s[0] == pytest.approx(0.90)
    assert s[1] < -100
    with pytest.raises(ValueError, match="beta"):
        JF.rerank_scores(np.array([0.9]), np.array([0.1]), -1.0)


def test_rank_puts_the_pose_that_lands_on_the_joints_first():
    p = random_poses(150, seed=12)[::50]
    az, el = -0.4, 0.3
    pose = from_points(cam.project(p[2], az, el) * 300.0 + 500.0)
    # the drawn pose (index 2) has the lowest S_p of the three but fits the joints exactly
    order, score = JF.rank(pose.points, pose.present, np.array([0.960, 0.955, 0.950]), p,
                           np.full(3, az), np.full(3, el), 2)
    assert order.tolist()[0] == 2 and len(order) == 2
    assert score[0] == pytest.approx(0.950, abs=1e-9)
    assert np.all(np.diff(score) <= 0) and np.all((score >= 0) & (score <= 1))
    empty, _ = JF.rank(pose.points, pose.present, np.zeros(0), np.zeros((0, 18, 3)), np.zeros(0), np.zeros(0), 5)
    assert len(empty) == 0


def test_turned_distance_of_many_to_one_is_a_column_of_the_pairwise_distances():
    # the pose hit criterion of the benches (many poses against the true one) and the pairwise
    # distances of the consensus are one computation
    poses = random_poses(12, seed=4)
    D = C.pose_distances(poses)
    for j in (0, 5, 11):
        np.testing.assert_allclose(C.turned_distance(poses, poses[j]), D[:, j], rtol=0, atol=1e-12)
    assert C.turned_distance(poses[2], poses[2]) == pytest.approx(0.0, abs=1e-12)
