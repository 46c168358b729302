"""The expected-hit ranking (core/expected_hits.py): a loose drawing's answer is the pose most of
the posterior agrees on; an exact drawing keeps its best fit first; the grid covers distinct poses."""

import numpy as np
import pytest
from sketchanim.core import expected_hits as eh
from sketchanim.core.consensus import pose_distances


def _line_distances(x):
    """Pose distances of candidates placed on a line (units of stature)."""
    x = np.asarray(x, float)
    return np.abs(x[:, None] - x[None, :])


def test_a_cluster_of_five_consistent_candidates_beats_one_stray_better_fit():
    # a loose drawing (best 0.85): one stray pose fits best, five others agree within 0.01
    scores = np.array([0.850, 0.845, 0.844, 0.843, 0.842, 0.841])
    where = [1.0, 0.0, 0.005, 0.01, 0.012, 0.008]  # the stray one 1.0 away from the cluster
    order = eh.rank(scores, _line_distances(where), 10)
    assert order[0] == 1  # the best-fitting member of the cluster
    assert order[1] == 0  # the stray pose is the next distinct answer
    assert sorted(order.tolist()) == list(range(6))


def test_the_stray_pose_keeps_first_when_it_fits_far_better():
    # weights exp((S - S_best) / tau): tau = 0.1 x 0.15 = 0.015, so 0.05 below is 1/28 each
    scores = np.array([0.85, 0.80, 0.80, 0.80, 0.80, 0.80])
    order = eh.rank(scores, _line_distances([1.0, 0, 0, 0, 0, 0]), 10)
    assert order[0] == 0


def test_an_exact_drawing_keeps_its_exact_best_first():
    # best score within GATE of 1: the fit order, whatever the crowd says
    scores = np.array([0.999, 0.95, 0.95, 0.95, 0.95, 0.95])
    order = eh.rank(scores, _line_distances([1.0, 0, 0, 0, 0, 0]), 10)
    assert order.tolist() == [0, 1, 2, 3, 4, 5]
    o2, shown = eh.rerank(scores, np.zeros((6, 18, 3)), 10)
    assert o2.tolist() == [0, 1, 2, 3, 4, 5]
    np.testing.assert_array_equal(shown, scores)


def test_the_greedy_grid_covers_distinct_poses_before_repeating_one():
    # three poses 1.0 apart; pose A held four times (best fits), B twice, C once
    where = [0, 0, 0, 0, 1, 1, 2]
    scores = np.array([0.85, 0.849, 0.848, 0.847, 0.846, 0.845, 0.80])
    order = eh.rank(scores, _line_distances(where), 10)
    assert [where[i] for i in order[:3]] == [0, 1, 2]  # one of each before any repeat
    assert order[:3].tolist() == [0, 4, 6]  # each the best-scored of its pose
    assert sorted(order.tolist()) == list(range(7))


def test_shown_scores_stay_sorted_and_never_exceed_a_results_fit():
    scores = np.array([0.85, 0.845, 0.844, 0.843, 0.842, 0.841])
    poses = np.zeros((6, 18, 3))
    poses[:, 1:, 1] = np.linspace(0.1, 1.0, 17)  # one upright pose ...
    poses[0, 1:, 0] = 0.3  # ... and a stray lean for the best-fitting candidate
    order, shown = eh.rerank(scores, poses, 10)
    assert order[0] != 0
    s = shown[order]
    assert np.all(np.diff(s) <= 0)
    assert np.all(shown <= scores + 1e-15)
    assert shown[order[0]] == scores[order[0]]


def test_the_posterior_flattens_as_the_drawing_loosens():
    s = np.array([0.95, 0.94])
    loose = np.array([0.75, 0.74])
    assert eh.posterior_weights(s)[1] < eh.posterior_weights(loose)[1]
    np.testing.assert_allclose(eh.posterior_weights(loose), [1.0, np.exp(-0.01 / 0.025)])


def test_expected_hits_counts_the_weight_within_the_radius():
    w = np.array([1.0, 1.0, 2.0])
    d = _line_distances([0.0, 0.03, 0.2])
    np.testing.assert_allclose(eh.expected_hits(w, d, radius=0.04), [0.5, 0.5, 0.5])
    np.testing.assert_allclose(eh.expected_hits(w, d, radius=0.25), [1.0, 1.0, 1.0])


def test_bad_shapes_and_kernels_are_refused_with_one_line():
    with pytest.raises(ValueError, match="distances must have shape"):
        eh.rank(np.array([0.5, 0.4, 0.3]), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="unknown kernel"):
        eh.expected_hits(np.ones(2), np.zeros((2, 2)), kernel="tophat")


def test_rerank_on_real_distances_matches_rank():
    rng = np.random.default_rng(3)
    poses = rng.normal(0, 0.2, (12, 18, 3))
    scores = np.sort(rng.uniform(0.7, 0.85, 12))[::-1]
    order, _ = eh.rerank(scores, poses, 10)
    np.testing.assert_array_equal(order, eh.rank(scores, pose_distances(poses), 10))


def test_pair_distances_are_the_pose_hit_metric():
    rng = np.random.default_rng(5)
    poses = rng.normal(0, 0.3, (9, 18, 3))
    poses[3] = poses[2][:, [0, 2, 1]]  # any pose; and a mirrored, turned copy of pose 4:
    c, s = np.cos(0.7), np.sin(0.7)
    from sketchanim.core.skeleton import MIRROR_INDEX
    m = poses[4][MIRROR_INDEX] * [-1, 1, 1]
    poses[5] = np.stack([m[:, 0] * c + m[:, 2] * s, m[:, 1], -m[:, 0] * s + m[:, 2] * c], -1)
    d = eh.pair_distances(poses)
    np.testing.assert_allclose(d, pose_distances(poses), atol=1e-12)
    assert d[4, 5] < 1e-12 and d[5, 4] < 1e-12


def test_where_the_drawing_is_loose_the_joints_that_land_best_win_over_the_bone_score():
    # looseness 0.25 (past MIX_FULL): the residual decides. Candidate 0 has the best fit score
    # (its bone angles), but its joints land 30 % farther off than candidate 1's, alone of its pose
    scores = np.array([0.750, 0.745, 0.700])
    resid = np.array([0.13, 0.10, 0.20])
    d = _line_distances([0.0, 1.0, 2.0])
    assert eh.rank(scores, d, 10).tolist() == [0, 1, 2]  # the score alone
    assert eh.rank(scores, d, 10, resid=resid).tolist() == [1, 0, 2]
    w = eh.posterior_weights(scores, resid=resid)
    # m = 1: w_k = exp(-(r_k^2 - r_min^2) / (2 x 0.1 x r_min^2))
    np.testing.assert_allclose(w, np.exp(-(resid ** 2 - 0.01) / (2 * eh.RESID_C * 0.01)))
    assert w[1] == 1.0 and w[0] == pytest.approx(np.exp(-0.69 / 0.2))


def test_the_residual_share_grows_with_looseness_and_an_exact_drawing_ignores_it():
    resid = np.array([0.05, 0.03])
    just_loose = np.array([0.90, 0.895])  # looseness 0.10 = MIX_START: m = 0, the score alone
    np.testing.assert_allclose(eh.posterior_weights(just_loose, resid=resid), eh.posterior_weights(just_loose))
    halfway = np.array([0.875, 0.870])  # looseness 0.125: m = 0.5
    tau = eh.TAU_SLOPE * 0.125
    lk = -(resid ** 2 - 0.03 ** 2) / (2 * eh.RESID_C * 0.03 ** 2)
    logw = 0.5 * (halfway - 0.875) / tau + 0.5 * lk
    np.testing.assert_allclose(eh.posterior_weights(halfway, resid=resid), np.exp(logw - logw.max()))
    # an exact drawing (within GATE of 1) keeps the fit order whatever the residuals say
    order, shown = eh.rerank(np.array([0.99, 0.98]), np.zeros((2, 18, 3)), 10, resid=np.array([0.5, 0.01]))
    assert order.tolist() == [0, 1]
    np.testing.assert_array_equal(shown, [0.99, 0.98])


def test_a_candidate_with_no_finite_residual_gets_no_weight_and_shown_scores_stay_fit_scores():
    scores = np.array([0.75, 0.74, 0.73])
    resid = np.array([np.inf, 0.1, 0.12])
    w = eh.posterior_weights(scores, resid=resid)
    assert w[0] == 0.0 and w[1] == 1.0
    poses = np.zeros((3, 18, 3))
    poses[:, 1:, 1] = np.linspace(0.1, 1.0, 17)
    poses[0, 1:, 0] = 0.5  # a distinct pose for the candidate without a residual
    order, shown = eh.rerank(scores, poses, 10, resid=resid)
    assert order[0] == 1 and sorted(order.tolist()) == [0, 1, 2]
    assert np.all(shown <= scores) and shown[1] == scores[1]  # the order changes, no fit score is raised
    with pytest.raises(ValueError, match="unknown RESID_LOSS"):
        old = eh.RESID_LOSS
        try:
            eh.RESID_LOSS = "cauchy"
            eh.posterior_weights(scores, resid=resid)
        finally:
            eh.RESID_LOSS = old
