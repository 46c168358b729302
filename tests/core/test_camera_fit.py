"""The fitted start camera of the coarse pass (core/camera_fit.py, _unrolled_eval.fit_camera):
exact on exact projections, the kernel equal to the numpy reference, flat poses and empty lanes
handled, and the staged search from it keeping the exhaustive top."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import camera as cam
from sketchanim.core import camera_fit as CF
from sketchanim.core import match as M
from sketchanim.core.pose2d import Pose2D
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _matchdata import random_poses  # noqa: E402

J = CANONICAL_INDEX
SKETCH_JOINTS = [n for n in CANONICAL_NAMES if n not in ("spine_lower", "spine_upper")]
NONE = np.zeros(0)


def sketch(pose3d, az_deg, el_deg, drop=(), scale=300.0, swap=(False, False)):
    pts = cam.project(pose3d, math.radians(az_deg), math.radians(el_deg)) * scale + 500
    p = Pose2D.from_joints({n: pts[J[n]].tolist() for n in SKETCH_JOINTS if n not in drop})
    return p.swapped(*swap)


@pytest.fixture(scope="module")
def big_db():
    pos = random_poses(10000, seed=8)
    return pos, M.SnapshotIndex.build(pos, np.arange(10000) // 50, np.arange(10000) % 50, fps=30.0)


def _wrap(a):
    return np.abs((np.asarray(a) + np.pi) % (2 * np.pi) - np.pi)


@pytest.mark.parametrize("az,el,swap", [(0, 0, (False, False)), (35, 20, (True, False)), (-120, -15, (False, True)),
                                        (170, 50, (True, True)), (80, -30, (False, False))])
def test_an_exact_projection_gets_its_own_camera(big_db, az, el, swap):
    # whatever the drawn left/right labels: the fit of the true assignment explains the sketch
    # exactly, and the exact error at its camera is zero (up to the polynomial atan2)
    pos, index = big_db
    q = M.prepare_query(sketch(pos[321], az, el, swap=swap))
    err, a, e, sw = M._run_fit(index.vectors, q, NONE)
    assert _wrap(a[321] - math.radians(az)) < 1e-3
    assert abs(e[321] - math.radians(el)) < 1e-3
    assert err[321] / (math.pi * q.weight_sum) < 1e-4
    assert sw[321] == swap[0] + 2 * swap[1]
    # the reference's camera of the drawn arms assignment (the first with the arms as drawn)
    ra, re, ra2, re2 = CF.fit_cameras_reference(index.flat_vectors([321]), q.weights, q.vecs, q.lr_known)
    a0, e0 = (ra2[0], re2[0]) if swap[0] else (ra[0], re[0])
    assert _wrap(a0 - math.radians(az)) < 1e-4 and abs(e0 - math.radians(el)) < 1e-4  # (the ridge)


def test_kernel_errors_equal_the_reference_at_its_two_fitted_cameras(big_db):
    # the kernel scores both fitted cameras and keeps the better: its error is the reference
    # formula's at the better of the reference's two cameras (float32 against float64)
    pos, index = big_db
    rng = np.random.default_rng(2)
    p = sketch(pos[44] + rng.normal(0, 0.03, pos[44].shape), -70, 25)
    q = M.prepare_query(p)
    err, a, e, _ = M._run_fit(index.vectors, q, NONE)
    v = index.flat_vectors()
    a1, e1, a2, e2 = CF.fit_cameras_reference(v, q.weights, q.vecs, q.lr_known)
    r1 = M.errors_reference(v, q, a1, e1)[0] + M.elevation_prior(e1) * math.pi * q.weight_sum
    r2 = M.errors_reference(v, q, a2, e2)[0] + M.elevation_prior(e2) * math.pi * q.weight_sum
    ref = np.minimum(r1, r2)
    got = err[: index.n]
    close = np.abs(got - ref) <= 1e-3 * math.pi * q.weight_sum
    assert close.mean() > 0.995  # the rest: near-singular fits that float32 solves differently
    # and the camera the kernel reports is the one its error was measured at
    np.testing.assert_allclose(M.errors_reference(v, q, a[: index.n], e[: index.n])[0]
                               + M.elevation_prior(e[: index.n]) * math.pi * q.weight_sum, got, atol=2e-3)


def test_a_flat_pose_and_empty_lanes_get_finite_cameras():
    # every bone in the frontal plane: G is singular (the ridge picks the smallest fit); padding
    # lanes have no bones at all (front view); nothing becomes NaN
    pos = random_poses(100, seed=1)
    pos[:, :, 2] = 0.0
    index = M.SnapshotIndex.build(pos)
    q = M.prepare_query(sketch(pos[5], 30, 10))
    err, a, e, _ = M._run_fit(index.vectors, q, np.radians([7.5]))
    assert np.all(np.isfinite(err)) and np.all(np.isfinite(a)) and np.all(np.isfinite(e))
    assert np.all(a[100:] == 0.0) and np.all(e[100:] == 0.0)  # padding: the front view, never moved
    ra, re, ra2, re2 = CF.fit_cameras_reference(index.flat_vectors(), q.weights, q.vecs)
    assert np.all(np.isfinite(ra)) and np.all(np.isfinite(re2))


def test_lr_known_fits_only_the_drawn_assignment(big_db):
    pos, index = big_db
    p = sketch(pos[900], 50, 15, swap=(True, False))
    known = M.prepare_query(Pose2D(p.points, p.present, True, None))
    _, _, _, sw = M._run_fit(index.vectors, known, NONE)
    assert np.all(sw[: index.n] == 0)
    a1, e1, a2, e2 = CF.fit_cameras_reference(index.flat_vectors([900]), known.weights, known.vecs, True)
    assert a1[0] == a2[0] and e1[0] == e2[0]


def test_assignment_codes_swap_the_limb_slots():
    s = CF.assignment(3)
    names = M.BONE_NAMES
    for i, j in enumerate(s):
        a, b = names[i], names[j]
        if a.startswith(("l_", "r_")):
            assert a[2:] == b[2:] and a[:2] != b[:2]
        else:
            assert a == b
    np.testing.assert_array_equal(CF.assignment(0), np.arange(M.N_BONES))


def test_the_plan_fits_full_poses_and_falls_back_for_few_bones(big_db):
    pos, index = big_db
    full = M.prepare_query(sketch(pos[10], 20, 10))
    # spine, head, an arm: fitted (rounds for a partial sketch); spine, head, a shoulder and an
    # upper arm: too few bones, the coded plan
    arm = M.prepare_query(sketch(pos[10], 20, 10, drop=("r_shoulder", "r_elbow", "r_hand", "l_hip", "l_knee", "l_foot",
                                                        "r_hip", "r_knee", "r_foot")))
    few = M.prepare_query(sketch(pos[10], 20, 10, drop=("l_hand", "r_shoulder", "r_elbow", "r_hand", "l_hip", "l_knee",
                                                        "l_foot", "r_hip", "r_knee", "r_foot")))
    plan = M.DEFAULT_PLAN
    assert int((arm.weights > 0).sum()) == 6 and int((few.weights > 0).sum()) == 4
    assert plan.fits(full) and plan.fits(arm) and not plan.fits(few)
    np.testing.assert_allclose(np.degrees(plan.fit_steps(full)), plan.fit_steps_deg)
    np.testing.assert_allclose(np.degrees(plan.fit_steps(arm)), plan.fit_partial_steps_deg)
    assert not replace(plan, fit_start=False).fits(full)
    assert not plan.fits(replace(full, vecs=None))
    # the fallback is the coded coarse pass: same result as a plan without the fit
    a = M.score_all(index, few)
    b = M.score_all(index, few, fit_start=False)
    np.testing.assert_array_equal(a.snapshot, b.snapshot)


def test_fitted_plan_keeps_the_exhaustive_top(big_db):
    pos, index = big_db
    rng = np.random.default_rng(9)
    plan = replace(M.DEFAULT_PLAN, keep_fraction=0.03, min_keep=64)
    agree = 0
    for i in rng.choice(10000, 6, replace=False):
        p = sketch(pos[i] + rng.normal(0, 0.01, pos[i].shape), rng.uniform(-180, 180), rng.uniform(-30, 60),
                   swap=(bool(rng.random() < 0.5), bool(rng.random() < 0.5)))
        assert plan.fits(M.prepare_query(p))
        a = M.score_all(index, p, plan)
        b = M.score_all(index, p, exhaustive=True)
        assert len(a.snapshot) == plan.n_keep(10000)
        agree += np.array_equal(a.snapshot[:5], b.snapshot[:5])
    assert agree >= 5


def test_staged_reference_follows_the_fitted_plan(big_db):
    pos, _ = big_db
    small = M.SnapshotIndex.build(pos[:600], fps=30.0)
    plan = replace(M.DEFAULT_PLAN, keep_fraction=0.05, min_keep=16)
    p = sketch(pos[90] + np.random.default_rng(3).normal(0, 0.01, pos[90].shape), 130, 25)
    assert plan.fits(M.prepare_query(p))
    a = M.score_all(small, p, plan)
    b = M.score_all_reference(small, p, plan)
    assert a.snapshot[0] == b.snapshot[0] == 90
    assert len(a.snapshot) == len(b.snapshot) == 30
    assert len(set(a.snapshot[:10]) & set(b.snapshot[:10])) >= 9


def test_fit_stage_b_continues_where_it_survives(big_db):
    # stage B from the fitted camera: bit-identical to refining every lane in stage A where it
    # runs (the packed survivors continue the same state); the others keep the fitted camera
    pos, index = big_db
    p = sketch(pos[77] + np.random.default_rng(1).normal(0, 0.02, pos[77].shape), 60, 20, swap=(True, False))
    q = M.prepare_query(p)
    R = np.radians
    full = M._run_fit(index.vectors, q, R([7.5]))
    a = M._run_fit(index.vectors, q, NONE)
    everyone = M._run_fit(index.vectors, q, NONE, thr=np.inf, steps_b=R([7.5]))
    for x, y in zip(full, everyone):
        np.testing.assert_array_equal(x, y)
    thr = float(np.quantile(a[0][: index.n], 0.1))
    part = M._run_fit(index.vectors, q, NONE, thr=thr, steps_b=R([7.5]))
    survive = a[0] < thr
    assert 0.07 < survive[: index.n].mean() < 0.13
    for x, y, z in zip(part, full, a):
        np.testing.assert_array_equal(x[survive], y[survive])
        np.testing.assert_array_equal(x[~survive], z[~survive])
    # and the plan's pass prunes on this database (157 blocks), keeping the top where it matters
    err = M._fit_pass(index, q, M.DEFAULT_PLAN)
    assert np.sum(err[: index.n] < a[0][: index.n] - 1e-6) > 100
    assert np.all(err[: index.n] <= a[0][: index.n])
