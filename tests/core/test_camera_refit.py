"""A pooled hit's camera refitted to the drawn joints (:mod:`sketchanim.core.camera_refit`).

A frame drawn loosely from a known camera, its camera started 8 deg off: the refit lands within
1 deg of the camera that minimises the joint residual (objective ``resid``) and within 1.5 deg of
the one that maximises the fit score (``fit``, flat near its maximum), found by an exhaustive grid (0.5, then 0.05 deg); an exact drawing's true camera does not
move; no hit's objective falls; the stated fit is what the frame scores at the stated camera.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _matchdata import random_poses
from sketchanim.core import camera_refit as cr
from sketchanim.core.camera import project
from sketchanim.core.match.types import prepare_query
from sketchanim.core.pose2d import Pose2D

AZ, EL = math.radians(35.0), math.radians(15.0)


def _drawing(pose, noise: float, seed: int = 0):
    """The pose drawn from (AZ, EL), stature 400 px, every joint moved by ``noise`` of stature."""
    p = project(pose, AZ, EL) * 400.0 + 300.0
    p = p + np.random.default_rng(seed).normal(size=p.shape) * noise * 400.0
    present = np.ones(18, bool)
    d = Pose2D(p, present)
    return d, prepare_query(d)


def _grid_best(pose, d, q, objective, centre):
    """The best camera of an exhaustive grid: 0.5 deg over +-25 deg round ``centre``, then 0.05 deg
    over +-1 deg round the best of that."""
    best = centre
    for half, step in ((25.0, 0.5), (1.0, 0.05)):
        g = np.radians(np.arange(-half, half + step / 2, step))
        a, e = np.meshgrid(best[0] + g, best[1] + g, indexing="ij")
        a, e = a.ravel(), e.ravel()
        fit, _, resid, _ = cr.fit_scores(d.points, d.present, np.repeat(pose[None], len(a), 0), a, e, False, q)
        val = fit if objective == "fit" else -resid
        i = int(np.argmax(val))
        best = (a[i], e[i])
    return a[i], e[i], val[i]


@pytest.mark.parametrize("objective", ["resid", "fit"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_camera_8_deg_off_comes_within_1_deg_of_the_best_camera(objective, seed):
    pose = random_poses(60, seed=seed)[7 + seed].astype(np.float64)
    d, q = _drawing(pose, 0.06, seed)
    ga, ge, gv = _grid_best(pose, d, q, objective, (AZ, EL))
    a0, e0 = ga + math.radians(8.0), ge - math.radians(8.0) * (-1) ** seed
    a, e, fit, _, resid, _ = cr.refit(d.points, d.present, pose[None], [a0], [e0], False, q, objective=objective)
    # the fit score is flat within 0.001 over a few degrees round its maximum: 1.5 deg there
    tol = 1.0 if objective == "resid" else 1.5
    assert abs(math.degrees(a[0] - ga)) < tol and abs(math.degrees(e[0] - ge)) < tol
    got = fit[0] if objective == "fit" else -resid[0]
    # as good as the grid's best: the residual to 1e-5, the fit score to 5e-4
    assert got >= gv - (1e-5 if objective == "resid" else 5e-4)


def test_an_exact_drawings_true_camera_does_not_move():
    pose = random_poses(60, seed=3)[11].astype(np.float64)
    d, q = _drawing(pose, 0.0)
    a, e, fit, _, resid, _ = cr.refit(d.points, d.present, pose[None], [AZ], [EL], False, q)
    assert a[0] == AZ and e[0] == EL
    assert fit[0] == pytest.approx(1.0, abs=1e-7) and resid[0] == pytest.approx(0.0, abs=1e-9)


def test_no_hits_objective_falls_and_the_stated_fit_is_the_frames_own_at_its_camera():
    poses = random_poses(100, seed=4)[::5].astype(np.float64)  # 20 distinct frames
    d, q = _drawing(poses[3], 0.08, 4)
    rng = np.random.default_rng(4)
    a0 = AZ + rng.uniform(-0.6, 0.6, len(poses))
    e0 = EL + rng.uniform(-0.4, 0.4, len(poses))
    f0 = cr.fit_scores(d.points, d.present, poses, a0, e0, False, q)[0]
    a, e, fit, _, _, sw = cr.refit(d.points, d.present, poses, a0, e0, False, q)
    assert np.all(fit >= f0) and np.sum(fit > f0 + 1e-3) >= 10
    again, _, _, sw2 = cr.fit_scores(d.points, d.present, poses, a, e, False, q)
    np.testing.assert_array_equal(fit, again)
    np.testing.assert_array_equal(sw, sw2)


def test_refit_pool_keeps_the_better_camera_and_leaves_hits_outside_its_top():
    poses = random_poses(100, seed=5)[::10].astype(np.float64)  # 10 frames
    d, q = _drawing(poses[0], 0.08, 5)
    k = len(poses)
    a1, e1 = np.full(k, AZ + 0.1), np.full(k, EL)
    a2, e2 = np.full(k, AZ + math.pi), np.full(k, -EL)  # the mirrored view: a worse basin
    f1 = cr.fit_scores(d.points, d.present, poses, a1, e1, False, q)[0]
    f2 = cr.fit_scores(d.points, d.present, poses, a2, e2, False, q)[0]
    z = np.zeros(k, np.int64)
    fit, _, _, resid, _, done = cr.refit_pool(d.points, d.present, poses, [(f1, a1, e1, z), (f2, a2, e2, z)],
                                                 False, q, top=4)
    assert done.sum() == 4 and np.all(fit[done] >= np.maximum(f1, f2)[done])
    top = np.argsort(-np.maximum(f1, f2), kind="stable")[:4]
    assert set(np.nonzero(done)[0]) == set(top.tolist())
    out = ~done
    np.testing.assert_array_equal(fit[out], np.maximum(f1, f2)[out])
    assert np.all(np.isnan(resid[out])) and np.all(np.isfinite(resid[done]))


def test_an_unknown_objective_is_refused_in_one_line():
    pose = random_poses(10)[0].astype(np.float64)
    d, q = _drawing(pose, 0.0)
    with pytest.raises(ValueError, match=r"^objective must be 'fit' or 'resid', got 'joints'$"):
        cr.refit(d.points, d.present, pose[None], [AZ], [EL], False, q, objective="joints")
