"""The matching engine: exact projections found, cameras, left/right swaps, partial poses,
frame refinement, one result per clip neighbourhood, numba kernels == numpy reference."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

from dataclasses import replace

import numpy as np
import pytest

from sketchanim.core import camera as cam
from sketchanim.core import match as M
from sketchanim.core.pose2d import Pose2D, Pose2DError, from_points
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _matchdata import random_poses  # noqa: E402

J = CANONICAL_INDEX
SKETCH_JOINTS = [n for n in CANONICAL_NAMES if n not in ("spine_lower", "spine_upper")]


@pytest.fixture(scope="module")
def db():
    """3000 synthetic snapshots in 60 clips of 50 frames (30 fps)."""
    pos = random_poses(3000, seed=3)
    clip = np.arange(3000) // 50
    frame = np.arange(3000) % 50
    return pos, M.SnapshotIndex.build(pos, clip, frame, fps=30.0)


def sketch(pose3d, az_deg, el_deg, drop=(), scale=300.0):
    pts = cam.project(pose3d, math.radians(az_deg), math.radians(el_deg)) * scale + 500
    joints = {n: pts[J[n]].tolist() for n in SKETCH_JOINTS if n not in drop}
    return Pose2D.from_joints(joints)


@pytest.mark.parametrize("az,el", [(0, 0), (35, 20), (-120, -15), (170, 50), (80, -30)])
def test_exact_projection_found_first_with_its_camera(db, az, el):
    pos, index = db
    i = 1234
    res = M.search(index, sketch(pos[i], az, el), 5)
    assert res.snapshot[0] == i
    assert res.score[0] > 0.995
    assert res.swap_name(0) == "none"
    assert abs((res.azimuth_deg[0] - az + 180) % 360 - 180) < 2.0
    assert abs(res.elevation_deg[0] - el) < 2.0
    assert np.all(np.diff(res.score) <= 0)


@pytest.mark.parametrize("arms,legs,name", [(True, False, "arms"), (False, True, "legs"), (True, True, "both")])
def test_left_right_swaps_found(db, arms, legs, name):
    pos, index = db
    i = 777
    res = M.search(index, sketch(pos[i], 30, 10).swapped(arms, legs), 3)
    assert res.snapshot[0] == i
    assert res.score[0] > 0.995
    assert res.swap_name(0) == name


def test_lr_known_searches_only_the_given_assignment(db):
    pos, index = db
    i = 777
    s = sketch(pos[i], 30, 10).swapped(True, False)
    known = Pose2D(s.points, s.present, lr_known=True)
    res = M.search(index, known, 3)
    assert np.all(res.swap == 0)
    assert not (res.snapshot[0] == i and res.score[0] > 0.995)


def test_partial_pose_spine_head_one_arm(db):
    pos, index = db
    i = 2100
    drop = ("l_shoulder", "l_elbow", "l_hand", "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")
    p = sketch(pos[i], -60, 15, drop=drop)
    q = M.prepare_query(p)
    assert set(q.bones) == {"spine", "neck_head", "r_upper_arm", "r_lower_arm", "r_arm_line", "r_shoulder"}
    res = M.search(index, p, 10)
    # few bones: other poses may fit as well, but the true one fits perfectly and ranks high
    top = res.snapshot[res.score > 0.995]
    assert i in top or i in res.snapshot[:3]
    assert res.score[0] > 0.995


def test_results_one_per_clip_neighbourhood(db):
    pos, index = db
    res = M.search(index, sketch(pos[500], 10, 5), 10)
    assert len(res) == 10
    for a in range(len(res)):
        for b in range(a):
            assert not (res.clip_id[a] == res.clip_id[b] and abs(res.time[a] - res.time[b]) < 1.0)
    rec = res.records()[0]
    assert set(rec) == {"clip_id", "frame", "time", "score", "camera", "swap"}
    assert set(rec["camera"]) == {"azimuth_deg", "elevation_deg"}


def test_frame_refinement_reports_the_full_rate_frame():
    pos = random_poses(3000, seed=4)
    # snapshots: every 4th frame; the query is a frame in between
    keep = np.arange(0, 3000, 4)
    clip, frame = np.arange(3000) // 50, np.arange(3000) % 50
    index = M.SnapshotIndex.build(pos[keep], clip[keep], frame[keep], fps=30.0)
    target = 1242  # clip 24, frame 42 (not a snapshot)
    p = sketch(pos[target], 45, 10)
    plain = M.search(index, p, 3)
    refined = M.search(index, p, 3, frames=lambda c: pos[c * 50:(c + 1) * 50], fps=30.0)
    assert refined.clip_id[0] == 24 and refined.frame[0] == 42
    assert refined.score[0] > 0.995 and refined.score[0] >= plain.score[0]
    assert refined.time[0] == pytest.approx(42 / 30.0)


def test_joint_fit_reorders_refined_hits_and_is_their_score():
    from sketchanim.core import joint_fit

    pos = random_poses(3000, seed=4)
    keep = np.arange(0, 3000, 4)
    clip, frame = np.arange(3000) // 50, np.arange(3000) % 50
    index = M.SnapshotIndex.build(pos[keep], clip[keep], frame[keep], fps=30.0)
    frames = lambda c: pos[c * 50:(c + 1) * 50]  # noqa: E731
    rng = np.random.default_rng(8)
    target = 1242
    p0 = sketch(pos[target], 45, 10)
    p = from_points(p0.points + rng.uniform(-6, 6, p0.points.shape))  # ~2 % of the figure's size
    angle = M.search(index, p, 8, frames=frames, fps=30.0, fit_beta=0)
    fitted = M.search(index, p, 8, frames=frames, fps=30.0)
    # without the fit the scores are S_p; with it S_p - beta x residual, sorted, in [0, 1]
    assert np.all(np.diff(fitted.score) <= 0) and np.all((fitted.score >= 0) & (fitted.score <= 1))
    body = np.stack([frames(c)[f] for c, f in zip(fitted.clip_id, fitted.frame)])
    resid = joint_fit.residuals(p.points, p.present, body, np.radians(fitted.azimuth_deg),
                                np.radians(fitted.elevation_deg))
    assert np.all(resid > 0) and np.all(fitted.score < 1.0)
    assert fitted.clip_id[0] == 24 and abs(int(fitted.frame[0]) - 42) <= 3  # the jittered pose, nearly
    # the fit only reorders the angle search's hits and lowers their scores
    for c, f, s in zip(fitted.clip_id, fitted.frame, fitted.score):
        same = (angle.clip_id == c) & (angle.frame == f)
        if same.any():
            assert s <= angle.score[same][0] + 1e-9
    # a query that is not a Pose2D (a prepared Query) has no joints to fit: plain S_p order
    q = M.search(index, M.prepare_query(p), 8, frames=frames, fps=30.0)
    np.testing.assert_array_equal(q.score, angle.score)


def test_staged_search_keeps_the_exhaustive_top(db):
    pos, index = db
    rng = np.random.default_rng(5)
    agree = 0
    for i in rng.choice(3000, 6, replace=False):
        p = sketch(pos[i] + rng.normal(0, 0.01, pos[i].shape), rng.uniform(-180, 180), rng.uniform(-30, 60))
        a = M.score_all(index, p, keep_fraction=0.05, min_keep=64)
        b = M.score_all(index, p, exhaustive=True)
        agree += np.array_equal(a.snapshot[:5], b.snapshot[:5])
    assert agree >= 5


def test_kernel_errors_equal_the_reference_formula(db):
    pos, _ = db
    rng = np.random.default_rng(2)
    v = M.bone_vectors(pos[:256])
    for i in (3, 100):
        for lr in (False, True):
            p = sketch(pos[i] + rng.normal(0, 0.03, pos[i].shape), 20, 10)
            q = M.prepare_query(Pose2D(p.points, p.present, lr_known=lr))
            for a, e in ((0.3, 0.1), (-2.0, -0.5), (1.2, 1.5)):
                # one start view and no refinement: the kernel's error at exactly that camera
                ek, _, _, swk = M._run_kernel(M.blocked(v), q, [], views=([a], [e], [0.0]))
                er, swr = M.errors_reference(v, q, np.full(256, a), np.full(256, e))
                er = er + M.elevation_prior(np.full(256, e)) * math.pi * q.weight_sum
                np.testing.assert_allclose(ek[:256], er, rtol=2e-4, atol=2e-4)
                assert np.mean(swk[:256] == swr) > 0.99


@pytest.mark.parametrize("views", ["principal", "cube", "dense"])
def test_view_tables_map_every_view_to_its_table(db, views):
    # every start view's codes, read from its table through the mapping, are the codes of the
    # angles projected from that view (within one code: rounding at the code boundaries)
    pos, _ = db
    v = M.bone_vectors(pos[:128])
    raz, rel, tab, sign, off = M.view_tables(views)
    vaz, vel, _ = cam.view_set(views)
    assert len(raz) < len(vaz)  # opposite views share a table
    codes = M.angle_codes(M.blocked(v), views)  # [2, T, B, LANES]
    flat = codes.transpose(1, 2, 0, 3).reshape(len(raz), M.N_BONES, -1)[:, :, :128]
    for k in range(len(vaz)):
        p = cam.project(v, vaz[k], vel[k])
        direct = np.arctan2(p[..., 1], p[..., 0]).T / M.CODE_UNIT  # [B, 128]
        mapped = sign[k] * flat[tab[k]].astype(np.float64) + off[k]
        d = (mapped - direct + 128) % 256 - 128
        assert np.abs(d).max() <= 1.0


def test_coded_coarse_pass_matches_projected_start_views(db):
    # with no refinement round, the coarse pass from codes gives each snapshot the error of its
    # best start view up to the code quantisation (half a code per bone); with rounds it agrees
    # with the projected coarse pass on the snapshots it keeps
    pos, index = db
    rng = np.random.default_rng(4)
    for i, lr in ((5, False), (2222, True)):
        p = sketch(pos[i] + rng.normal(0, 0.02, pos[i].shape), 40, 15)
        q = M.prepare_query(Pose2D(p.points, p.present, lr_known=lr))
        full, *_ = M._run_kernel(index.vectors, q, [], views=cam.view_set("cube"))
        coded = M._run_coarse(index.vectors, index.codes, q, [], "cube")
        n = index.n
        bound = 0.5 * M.CODE_UNIT * q.weight_sum + 1e-3 * q.weight_sum
        # a near tie between a side view and the penalised top/bottom view may go the other way
        bound_tie = bound + cam.LOW_PRIORITY_PENALTY * math.pi * q.weight_sum
        d = np.abs(coded[:n] - full[:n])
        assert d.max() <= bound_tie
        assert np.mean(d <= bound) > 0.99
        a = M.score_all(index, q)
        b = M.score_all(index, q, coded_views=False)
        assert a.snapshot[0] == b.snapshot[0]
        assert len(set(a.snapshot[:10]) & set(b.snapshot[:10])) >= 9


def test_index_without_codes_searches_the_same(db):
    pos, index = db
    plain = M.SnapshotIndex.build(pos, index.clip_ids, index.frames, fps=30.0, code_views=None)
    assert plain.codes is None
    p = sketch(pos[42], -60, 25)
    a = M.score_all(index, p, coded_views=False)
    b = M.score_all(plain, p)
    np.testing.assert_array_equal(a.snapshot, b.snapshot)


def test_kernel_ranking_matches_numpy_reference(db):
    pos, _ = db
    small = M.SnapshotIndex.build(pos[:400:2], fps=30.0)
    rng = np.random.default_rng(11)
    for i in (10, 150, 350):
        p = sketch(pos[i], rng.uniform(-180, 180), rng.uniform(-30, 60))
        a = M.score_all(small, p, exhaustive=True)
        b = M.score_all_reference(small, p, exhaustive=True)
        assert a.snapshot[0] == b.snapshot[0] == i // 2
        # the same ranking up to float32 near-ties: the kernel's top 10 are the reference's, in
        # the reference's order where its scores differ by more than 5e-3 (float32 and the
        # polynomial atan2 can send the greedy camera search of a few percent of the snapshots
        # down another path, ending up to ~5e-3 apart)
        sb = dict(zip(b.snapshot.tolist(), b.score.tolist()))
        ref_scores = np.array([sb[k] for k in a.snapshot[:10]])
        assert set(a.snapshot[:10]) <= set(b.snapshot[:12])
        assert np.all(np.diff(ref_scores) < 5e-3)
        np.testing.assert_allclose(a.score[:10], b.score[:10], atol=5e-3)
        np.testing.assert_allclose(np.degrees(a.az[0]), np.degrees(b.az[0]), atol=2.0)


def test_reference_errors_are_the_paper_formula():
    # one bone, a known angle: error = w * alpha, score = 1 - alpha / pi
    pos = np.zeros((1, 18, 3), np.float32)
    pos[0, J["collar"]] = (0.0, 0.3, 0.0)
    pos[0, J["head"]] = (0.0, 0.4, 0.0)
    pts = np.full((18, 2), np.nan)
    pts[J["pelvis"]] = (0.0, 0.0)
    pts[J["collar"]] = (math.sin(0.3), -math.cos(0.3))  # the spine leans 0.3 rad (image y down)
    q = M.prepare_query(from_points(pts))
    assert q.bones == ("spine",)
    v = M.bone_vectors(pos)
    err, _ = M.errors_reference(v, q, np.zeros(1), np.zeros(1))
    assert err[0] == pytest.approx(0.3, abs=1e-6)
    # an upright camera (no roll) cannot tilt a vertical spine: the best score keeps the lean
    s, *_ = M.score_reference(v, q)
    assert s[0] == pytest.approx(1 - 0.3 / math.pi, abs=1e-6)


def test_pose2d_document_round_trip_and_errors():
    doc = {"format": "sketchanim.pose2d/1", "joints": {"pelvis": [0, 0], "collar": [0, -90], "head": [0, -130]},
           "lr_known": False, "time": 1.5}
    p = Pose2D.from_dict(doc)
    assert p.present[J["spine_lower"]] and p.points[J["spine_upper"], 1] == pytest.approx(-60)
    assert p.present[J["neck"]] and p.time == 1.5
    assert Pose2D.from_dict(json.loads(json.dumps(p.to_dict()))).points[J["neck"]] == pytest.approx(p.points[J["neck"]])
    with pytest.raises(Pose2DError, match="elbow_x"):
        Pose2D.from_dict({**doc, "joints": {"elbow_x": [1, 2]}})
    with pytest.raises(Pose2DError, match="format"):
        Pose2D.from_dict({**doc, "format": "x"})
    with pytest.raises(Pose2DError, match="'head'"):
        Pose2D.from_dict({**doc, "joints": {"head": [1, "a"]}})
    with pytest.raises(M.MatchError):
        M.prepare_query(Pose2D.from_joints({"head": [1, 2]}))


_JIT_OFF_SCRIPT = r"""
import json, sys, numpy as np
sys.path.insert(0, sys.argv[1])
from _matchdata import random_poses
from sketchanim.core import match as M, camera as cam
from sketchanim.core.pose2d import from_points
pos = random_poses(64, seed=9)
index = M.SnapshotIndex.build(pos)
out = []
for i, (az, el) in ((5, (0.5, 0.2)), (40, (-2.0, -0.3))):
    pts = cam.project(pos[i], az, el) * 300
    c = M.score_all(index, from_points(pts), exhaustive=True)
    out.append([c.snapshot[:10].tolist(), c.score[:10].tolist()])
print(json.dumps(out))
"""


def test_kernels_with_jit_disabled_give_the_same_ranking():
    here = str(Path(__file__).resolve().parent)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    off = subprocess.run([sys.executable, "-c", _JIT_OFF_SCRIPT, here], env=env, capture_output=True,
                         text=True, timeout=600)
    assert off.returncode == 0, off.stderr[-2000:]
    on = subprocess.run([sys.executable, "-c", _JIT_OFF_SCRIPT, here], capture_output=True, text=True, timeout=600)
    assert on.returncode == 0, on.stderr[-2000:]
    a, b = json.loads(off.stdout), json.loads(on.stdout)
    for (ia, sa), (ib, sb) in zip(a, b):
        assert ia == ib
        np.testing.assert_allclose(sa, sb, atol=1e-4)
    assert a[0][0][0] == 5 and a[1][0][0] == 40


@pytest.fixture(scope="module")
def big_db():
    """10 000 synthetic snapshots: enough blocks (157) for the coarse pass to prune."""
    pos = random_poses(10000, seed=8)
    return pos, M.SnapshotIndex.build(pos, np.arange(10000) // 50, np.arange(10000) % 50, fps=30.0)


def test_coarse_stage_b_continues_stage_a_where_it_survives(big_db):
    # stage B continues stage A's camera: with one start it is bit-identical to running all the
    # rounds in stage A; snapshots at or above the threshold keep their stage-A result
    pos, index = big_db
    p = sketch(pos[77] + np.random.default_rng(1).normal(0, 0.02, pos[77].shape), 60, 20)
    q = M.prepare_query(p)
    R = np.radians
    one = M._run_coarse_full(index.vectors, index.codes, q, R([30.0, 15.0]), "cube")
    a = M._run_coarse_full(index.vectors, index.codes, q, R([30.0]), "cube")
    both = M._run_coarse_full(index.vectors, index.codes, q, R([30.0]), "cube", thr=np.inf, steps_b=R([15.0]))
    for x, y in zip(one, both):
        np.testing.assert_array_equal(x, y)
    thr = float(np.quantile(a[0][: index.n], 0.2))
    part = M._run_coarse_full(index.vectors, index.codes, q, R([30.0]), "cube", thr=thr, steps_b=R([15.0]))
    survive = a[0] < thr
    assert 0.15 < survive[: index.n].mean() < 0.25
    for x, y, z in zip(part, one, a):
        np.testing.assert_array_equal(x[survive], y[survive])
        np.testing.assert_array_equal(x[~survive], z[~survive])


def test_late_second_start_equals_two_starts_where_it_runs(big_db):
    # the late start (plan.late_start): a survivor of stage B also refines its second best start
    # view, and the better of its two starts continues: bit-identical to two starts in stage A
    # and the continuation in stage B; the others keep their one-start stage-A result
    pos, index = big_db
    p = sketch(pos[403] + np.random.default_rng(4).normal(0, 0.02, pos[403].shape), -120, 35)
    q = M.prepare_query(p)
    R = np.radians
    two = M._run_coarse_full(index.vectors, index.codes, q, R([30.0, 15.0]), "cube", nstart=2, thr=np.inf,
                             steps_b=R([7.5]))
    late = M._run_coarse_full(index.vectors, index.codes, q, R([30.0, 15.0]), "cube", nstart=1, thr=np.inf,
                              steps_b=R([7.5]), late=True)
    for x, y in zip(two, late):
        np.testing.assert_array_equal(x, y)
    a = M._run_coarse_full(index.vectors, index.codes, q, R([30.0, 15.0]), "cube", nstart=1)
    thr = float(np.quantile(a[0][: index.n], 0.2))
    part = M._run_coarse_full(index.vectors, index.codes, q, R([30.0, 15.0]), "cube", nstart=1, thr=thr,
                              steps_b=R([7.5]), late=True)
    survive = a[0] < thr
    for x, y, z in zip(part, two, a):
        np.testing.assert_array_equal(x[survive], y[survive])
        np.testing.assert_array_equal(x[~survive], z[~survive])
    # a second start never makes the coarse error worse, and here it improves some snapshots
    assert np.all(late[0][: index.n] <= a[0][: index.n] + 1e-6)
    assert np.sum(late[0][: index.n] < a[0][: index.n] - 1e-3) > 10


def test_pruned_two_start_plan_keeps_the_exhaustive_top(big_db):
    pos, index = big_db
    rng = np.random.default_rng(6)
    plan = M.SearchPlan(coarse_starts=2, prune_fraction=0.2, coarse_refine_deg=(7.5,), keep_fraction=0.03, min_keep=64)
    agree = 0
    for i in rng.choice(10000, 5, replace=False):
        p = sketch(pos[i] + rng.normal(0, 0.01, pos[i].shape), rng.uniform(-180, 180), rng.uniform(-30, 60))
        a = M.score_all(index, p, plan)
        b = M.score_all(index, p, exhaustive=True)
        assert len(a.snapshot) == plan.n_keep(10000)
        agree += np.array_equal(a.snapshot[:5], b.snapshot[:5])
    assert agree >= 4


def test_late_start_plan_keeps_the_exhaustive_top(big_db):
    # the default plan's shape (one start, the late second start for the best 30 %) on a
    # database large enough to prune
    pos, index = big_db
    rng = np.random.default_rng(9)
    plan = replace(M.DEFAULT_PLAN, keep_fraction=0.03, min_keep=64, fit_start=False)
    assert plan.coarse_starts == 1 and plan.late_start
    agree = 0
    for i in rng.choice(10000, 5, replace=False):
        p = sketch(pos[i] + rng.normal(0, 0.01, pos[i].shape), rng.uniform(-180, 180), rng.uniform(-30, 60))
        a = M.score_all(index, p, plan)
        b = M.score_all(index, p, exhaustive=True)
        agree += np.array_equal(a.snapshot[:5], b.snapshot[:5])
    assert agree >= 4


def test_staged_reference_follows_the_late_start_plan(db):
    pos, _ = db
    small = M.SnapshotIndex.build(pos[:400:2], fps=30.0)
    plan = replace(M.DEFAULT_PLAN, keep_fraction=0.1, min_keep=16, fit_start=False)
    p = sketch(pos[90], 130, 25)
    a = M.score_all(small, p, plan)
    b = M.score_all_reference(small, p, plan)
    assert a.snapshot[0] == b.snapshot[0] == 45
    assert len(set(a.snapshot[:10]) & set(b.snapshot[:10])) >= 8


def test_staged_reference_follows_a_two_stage_plan(db):
    pos, _ = db
    small = M.SnapshotIndex.build(pos[:400:2], fps=30.0)
    plan = M.SearchPlan(coarse_starts=2, coarse_steps_deg=(30.0,), coarse_refine_deg=(15.0, 7.5),
                        keep_fraction=0.1, min_keep=16)
    p = sketch(pos[90], 130, 25)
    a = M.score_all(small, p, plan)
    b = M.score_all_reference(small, p, plan)
    assert a.snapshot[0] == b.snapshot[0] == 45
    assert len(a.snapshot) == len(b.snapshot) == 20
    assert len(set(a.snapshot[:10]) & set(b.snapshot[:10])) >= 8


@pytest.mark.parametrize("n,m", [(200_000, 4000), (100_000, 256), (40_000, 39_999), (5000, 100)])
def test_smallest_is_the_set_of_a_full_partition(n, m):
    # the kept set of the fine pass: exact, ties included (errors rounded to make many)
    rng = np.random.default_rng(n + m)
    for err in (rng.gamma(2.0, 1.0, n).astype(np.float32), np.round(rng.gamma(2.0, 1.0, n), 1).astype(np.float32)):
        ids = M._smallest(err, m)
        assert len(np.unique(ids)) == m
        np.testing.assert_array_equal(np.sort(err[ids]), np.sort(np.partition(err, m - 1)[:m]))


@pytest.mark.parametrize("m", [0, 1, 63, 64, 65, 300])
def test_gather_blocks_is_blocked_flat_rows_for_vectors_and_codes(m):
    rng = np.random.default_rng(m)
    index = M.SnapshotIndex.build(rng.normal(size=(700, 18, 3)).astype(np.float32))
    ids = rng.choice(index.n, m, replace=False).astype(np.int64)
    got = M.gather_blocks(index.vectors, ids)
    want = M.blocked(index.flat_vectors(ids)) if m else np.zeros_like(got)
    assert got.dtype == np.float32 and np.array_equal(got, want)
    codes = M.gather_blocks(index.codes, ids)
    assert codes.dtype == np.int8 and codes.shape == (got.shape[0],) + index.codes.shape[1:]
    flat = codes.transpose(0, 3, 1, 2).reshape(-1, *index.codes.shape[1:3])
    assert np.array_equal(flat[:m], index.codes[ids // M.LANES, :, :, ids % M.LANES])
    assert not flat[m:].any()  # zero padded, like blocked()
