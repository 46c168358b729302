"""Motion / rotation curve scores and the curve rerank, on real walks (CMU 02_01, 16_15)."""

from __future__ import annotations

import numpy as np
import pytest

from sketchanim.core import camera as cam
from sketchanim.core import curves as cv
from sketchanim.core import match as M
from sketchanim.core import rerank as rr
from sketchanim.core import sketch as sk
from sketchanim.core import snapshots as snap
from sketchanim.core.pose2d import from_points
from sketchanim.core.skeleton import CANONICAL_INDEX

FPS = 120.0
AZ, EL = np.radians(80.0), np.radians(10.0)
PX, OFF = 400.0, 500.0


@pytest.fixture(scope="session")
def walk(mocap):
    from sketchanim.storage.loader import load_clip

    return np.asarray(load_clip(mocap / "cmu-asfamc" / "02" / "02_01.amc").positions, np.float64)


@pytest.fixture(scope="session")
def other(mocap):
    from sketchanim.storage.loader import load_clip

    return np.asarray(load_clip(mocap / "cmu-asfamc" / "16" / "16_15.amc").positions, np.float64)


def _index(worlds: dict, frames: dict | None = None):
    pos, cid, fr = [], [], []
    for c, W in worlds.items():
        f = snap.select_frames(positions=W) if frames is None or c not in frames else frames[c]
        body, _, _ = snap.normalise(W, f, snap.stature(positions=W))
        pos.append(body), cid.append(np.full(len(f), c)), fr.append(f)
    return M.SnapshotIndex.build(np.concatenate(pos), np.concatenate(cid), np.concatenate(fr), FPS)


def _sketch_of(W, f, joint="r_hand", az=AZ, el=EL):
    """A pose and a motion curve drawn exactly from frame ``f`` of ``W``'s truth."""
    h = snap.stature(positions=W)
    pose_px = cam.project(snap.normalise(W, [f], h)[0][0], az, el) * PX + OFF
    bw = cv.body_window(W, f, FPS)
    traj = cv.project_trajectory(bw, CANONICAL_INDEX[joint], az, el) * PX + OFF
    mc = sk.motion_curve(traj, pose_px, np.ones(18, bool), joint=joint)
    return from_points(pose_px), mc, bw


@pytest.fixture(scope="session")
def fwd_back(walk):
    """The walk and the same walk played backwards, with mirrored snapshot frames (equal poses)."""
    F = len(walk)
    fa = snap.select_frames(positions=walk)
    worlds = {0: walk, 1: walk[::-1].copy()}
    idx = _index(worlds, {0: fa, 1: np.sort(F - 1 - fa)})
    return worlds, idx, int(fa[len(fa) // 2])


def test_curve_of_the_true_trajectory_lifts_its_clip_over_the_reversed_walk(fwd_back):
    worlds, idx, f = fwd_back
    pose, mc, _ = _sketch_of(worlds[0], f)
    kw = dict(world=lambda c: worlds[int(c)], fps=FPS)
    plain = rr.search_curves(idx, pose, 2, motion=[mc], w=0.0, **kw)
    # the pose alone cannot tell forward from backward
    assert set(plain.clip_id.tolist()) == {0, 1}
    assert plain.score[0] == pytest.approx(plain.score[1], abs=1e-6)
    m = rr.search_curves(idx, pose, 5, motion=[mc], **kw)
    assert int(m.clip_id[0]) == 0
    assert abs(int(m.frame[0]) - f) <= 2
    # the backward clip's curve runs the other way: S_m = 0, only (1 - w) S_p is left (other
    # steps of the forward walk, with the same hand motion, may rank between them)
    back = m.score[m.clip_id == 1]
    assert m.score[0] > 0.99 and len(back) and m.score[0] - back[0] > 0.2
    assert back[0] == pytest.approx(0.75 * plain.score[1], abs=2e-3)


def test_mismatched_prevailing_direction_scores_zero(fwd_back):
    worlds, _, f = fwd_back
    _, mc, bw = _sketch_of(worlds[0], f)
    # (S_m compares both curves at the matching scale: the sketch's points smoothed once more
    # against the raw trajectory smoothed twice, equal to about 1e-3)
    assert cv.motion_score(mc, bw, AZ, EL) == pytest.approx(1.0, abs=2e-3)
    back = cv.body_window(worlds[1], len(worlds[0]) - 1 - f, FPS)
    assert cv.motion_score(mc, back, AZ, EL) == 0.0
    # the same curve seen from the other side (camera turned 180 deg) runs the other way too
    assert cv.motion_score(mc, bw, AZ + np.pi, EL) == 0.0
    # free curves: a curve against itself reversed
    xy = mc.points
    assert cv.compare_curves(xy, xy) == pytest.approx(1.0, abs=1e-4)  # resmoothed once more
    assert cv.compare_curves(xy, xy[::-1]) == 0.0


def test_motion_score_falls_with_the_camera_and_stays_in_range(fwd_back):
    worlds, _, f = fwd_back
    _, mc, bw = _sketch_of(worlds[0], f)
    s = [cv.motion_score(mc, bw, AZ + np.radians(d), EL) for d in (0, 10, 25)]
    assert s[0] > s[1] >= s[2] >= 0.0
    assert all(0.0 <= v <= 1.0 for v in s)
    # a joint at rest (the pelvis seen with the root's travel removed is not at rest: use a
    # window of one repeated frame instead)
    still = np.repeat(bw[:1], len(bw), axis=0)
    assert cv.motion_score(mc, still, AZ, EL) == 0.0


def test_swapped_arms_read_the_other_hand():
    assert cv.matched_joint("r_hand", 0) == "r_hand"
    assert cv.matched_joint("r_hand", 1) == "l_hand"
    assert cv.matched_joint("r_hand", 2) == "r_hand"
    assert cv.matched_joint("l_knee", 3) == "r_knee"
    assert cv.matched_joint("head", 3) == "head"
    with pytest.raises(cv.CurveError, match="unknown joint"):
        cv.matched_joint("tail", 0)


def _spin(W, turns_per_s):
    """Frame 0 of ``W`` turned about the vertical through its pelvis, 2 s at FPS."""
    t = np.arange(int(2 * FPS)) / FPS
    p0 = W[0] - W[0, 0]
    a = 2 * np.pi * turns_per_s * t
    c, s = np.cos(a)[:, None], np.sin(a)[:, None]
    out = np.empty((len(t), 18, 3))
    out[..., 0] = c * p0[None, :, 0] + s * p0[None, :, 2]
    out[..., 1] = p0[None, :, 1]
    out[..., 2] = -s * p0[None, :, 0] + c * p0[None, :, 2]
    return out + W[0, 0]


def _arc(sweep, az, el, n=80):
    """Pixels of a circle about the vertical (radius 0.3 m), swept by ``sweep`` radians, seen
    from the body-frame camera (az, el)."""
    phi = np.linspace(0, sweep, n)
    p = np.stack([0.3 * np.sin(phi), np.zeros(n), 0.3 * np.cos(phi)], axis=1)
    return cam.project(p, az, el) * PX + OFF


def test_rotation_curve_tells_counter_clockwise_from_clockwise(walk):
    ccw, cw = _spin(walk, +0.25), _spin(walk, -0.25)  # a quarter turn per second
    az, el = np.radians(20.0), np.radians(30.0)
    pts = _arc(np.pi / 2, az, el)  # drawn the way the ccw clip turns (right-handed about +Y)
    rc = sk.rotation_curve(pts, np.full((18, 2), OFF), np.ones(18, bool), joint="pelvis")
    f = 120
    w_ccw, w_cw = cv.body_window(ccw, f, FPS), cv.body_window(cw, f, FPS)
    om = cv.integrated_rotation(w_ccw, "pelvis")
    # the integrated rotation over the 1 s window: a quarter turn about +Y (body frame)
    assert om == pytest.approx([0.0, np.pi / 2, 0.0], abs=0.03)
    s_ccw = cv.rotation_score(rc, w_ccw, az, el)
    s_cw = cv.rotation_score(rc, w_cw, az, el)
    assert s_ccw > 0.95
    assert s_cw == pytest.approx(1 - np.pi / (2 * np.pi), abs=0.05)  # |(-pi/2) - pi/2| / 2 pi
    # an arc drawn the other way prefers the clockwise clip
    rc2 = sk.rotation_curve(pts[::-1], np.full((18, 2), OFF), np.ones(18, bool), joint="pelvis")
    assert cv.rotation_score(rc2, w_cw, az, el) > 0.95 > cv.rotation_score(rc2, w_ccw, az, el)


def test_w0_reproduces_the_plain_pose_ranking(walk, other):
    worlds = {3: walk, 7: other}
    idx = _index(worlds)
    h = {c: snap.stature(positions=W) for c, W in worlds.items()}
    body = {c: snap.normalise(W, np.arange(len(W)), h[c])[0] for c, W in worlds.items()}
    f = 150
    pose, mc, _ = _sketch_of(other, f, az=np.radians(-40), el=np.radians(5))
    # the plain pose ranking (search_curves does not apply the joint fit): over the covered gaps
    # by default, over the windows around the best hits with refine_margin=None
    for margin in ("default", None):
        kw = {} if margin == "default" else {"plan": M.SearchPlan(refine_margin=None)}
        plain = M.search(idx, pose, 6, frames=lambda c: body[int(c)], fps=FPS, fit_beta=0, **kw)
        for fr in ({"frames": lambda c: body[int(c)]}, {}):  # given, or normalised from the world
            m = rr.search_curves(idx, pose, 6, world=lambda c: worlds[int(c)], fps=FPS, motion=[mc], w=0.0,
                                 **fr, **kw)
            assert m.clip_id.tolist() == plain.clip_id.tolist(), margin
            assert m.frame.tolist() == plain.frame.tolist(), margin
            np.testing.assert_allclose(m.score, plain.score, atol=1e-6)
            assert m.snapshot.tolist() == plain.snapshot.tolist(), margin
            assert m.swap.tolist() == plain.swap.tolist(), margin
    # and with the curve the true clip stays on top (a walk repeats: the same pose and hand
    # path one gait cycle later scores about as well as the frame drawn, whose nearest
    # snapshots are 30+ frames away)
    m2 = rr.search_curves(idx, pose, 3, world=lambda c: worlds[int(c)], fps=FPS, motion=[mc])
    assert int(m2.clip_id[0]) == 7 and m2.score[0] > 0.95
    assert m2.score[0] - max(m2.score[m2.clip_id == 3], default=0.0) > 0.2


def test_dtw_distance_basic():
    a = np.stack([np.linspace(0, 1, 12), np.zeros(12)], axis=1)
    assert cv.dtw_distance(a, a) == 0.0
    b = a + [0.0, 0.1]
    assert cv.dtw_distance(a, b) == pytest.approx(0.1 * 12 / 24, rel=1e-9)
    # warping absorbs a resampling of the same curve better than a shifted one
    c = np.stack([np.linspace(0, 1, 30) ** 2, np.zeros(30)], axis=1)
    assert cv.dtw_distance(a, c) < cv.dtw_distance(a, b)


def test_fast_trajectory_features_equal_the_sketch_features(walk, other):
    """The numba path for database trajectories gives core.sketch's features of the same curve."""
    from sketchanim.core.strokes import remove_hooks

    n_same = n_total = 0
    for W in (walk, other):
        for f in range(60, len(W) - 60, 37):
            for joint in ("r_hand", "l_foot", "head", "l_elbow"):
                bw = cv.body_window(W, f, FPS)
                xy = cv.project_trajectory(bw, CANONICAL_INDEX[joint], AZ, EL) * 500.0
                if np.hypot(*np.diff(xy, axis=0).T).sum() < 20:
                    continue
                _, cut = remove_hooks(xy)
                if cut != (0, 0):  # the pen-hook cut of sketches does not apply to trajectories
                    continue
                _, axes = sk.curve_frame(xy)
                ref = cv.curve_features(xy, (xy[0], axes))
                fast = cv.trajectory_features(xy, axes)
                n_total += 1
                if np.array_equal(ref.codes, fast.codes):
                    n_same += 1
                    np.testing.assert_allclose(fast.derivative, ref.derivative, atol=1e-6)
                    np.testing.assert_allclose(fast.curvature, ref.curvature, atol=1e-4)
    assert n_total > 20 and n_same == n_total


def test_batch_motion_scores_equal_the_per_candidate_scores(fwd_back, other):
    worlds, _, f = fwd_back
    _, mc, _ = _sketch_of(worlds[0], f)
    rng = np.random.default_rng(3)
    Ws, fr, az, el, sw = [worlds[0]], [f], [AZ], [EL], [0]  # the true candidate first
    for k in range(40):
        W = (worlds[0], worlds[1], other)[k % 3]
        Ws.append(W), fr.append(int(rng.integers(0, len(W))))
        az.append(AZ + rng.normal(0, 0.2)), el.append(EL + rng.normal(0, 0.1)), sw.append(int(rng.integers(0, 4)))
    got = cv.motion_scores_batch(mc, Ws, np.array(fr), FPS, np.array(az), np.array(el), np.array(sw))
    want = [cv.motion_score(mc, cv.body_window(W, f_, FPS), a, e, s) for W, f_, a, e, s in zip(Ws, fr, az, el, sw)]
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert got[0] == pytest.approx(1.0, abs=2e-3) and (got == 0).sum() >= 3


def test_aligned_blocks_are_eq3_on_equal_blocks_and_tolerate_a_shifted_block_end():
    rng = np.random.default_rng(0)
    d1, d2 = rng.normal(0, 0.5, (3, 8)), rng.normal(0, 0.5, (3, 8))
    k1, k2 = rng.normal(0, 2, (3, 8)), rng.normal(0, 2, (3, 8))
    codes = np.array([1, 3, 1])
    b = np.array([0.0, 0.3, 0.7, 1.0])
    a_ = cv.CurveFeatures(codes, d1, k1, b)
    c_ = cv.CurveFeatures(codes, d2, k2, b)
    assert cv.compare_features(a_, c_) == pytest.approx(cv.compare_features_strict(a_, c_), abs=1e-12)
    assert cv.compare_features(a_, a_) == pytest.approx(1.0)
    # a block end moved by 10 % of the length: the hard rule still scores (same codes), the
    # aligned score loses about the share of samples read in the other direction, not all
    moved = cv.CurveFeatures(codes, d1, k1, np.array([0.0, 0.4, 0.7, 1.0]))
    s = cv.compare_features(a_, moved)
    assert 0.75 < s < 0.99
    # an extra small block (jitter): no longer 0 as under the hard rule
    extra = cv.CurveFeatures(np.array([1, 3, 2, 3, 1]), np.vstack([d1[:2], d1[1:2], d1[1:]]),
                             np.vstack([k1[:2], k1[1:2], k1[1:]]), np.array([0.0, 0.3, 0.45, 0.5, 0.7, 1.0]))
    assert cv.compare_features_strict(a_, extra) == 0.0
    assert cv.compare_features(a_, extra) > 0.7
    # the other way round everywhere: 0
    rev = cv.CurveFeatures(np.array([2, 0, 2]), d1, k1, b)
    assert cv.compare_features(a_, rev) == 0.0
