"""Reconstruction of synthetic hand-drawn sketches of real poses (looser version of the bench).

bench/sketch_reconstruction.py runs 500 sketches against the targets (median joint error
<= 3% of the figure height, elbows/knees on the correct side >= 98%); here ~50 sketches with
a fixed seed must meet looser bounds, so that a regression shows without a long test.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core.sketch import reconstruct
from sketchanim.core.sketchgen import (
    Camera,
    apply_swaps,
    best_assignment_errors,
    figure_height,
    generate_sketch,
    limb_side_checks,
)
from sketchanim.core.skeleton import CANONICAL_INDEX as CI
from sketchanim.core.skeleton import canonical_skeleton

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from iclone_poses import sample_poses  # noqa: E402

FILES = ("002_01.bvh", "002_02.bvh", "002_03.bvh", "003_01.bvh", "005_01.bvh")


@pytest.fixture(scope="module")
def poses(mocap):
    rng = np.random.default_rng(7)
    paths = [mocap / "cmu-iclone" / f for f in FILES]
    paths = [p for p in paths if p.is_file()]
    if not paths:
        pytest.skip("cmu-iclone takes not found")
    pos, _, _ = sample_poses(paths, 10, rng)
    return pos


def test_generated_sketches_reconstruct_within_loose_bounds(poses):
    rng = np.random.default_rng(11)
    rel, sides = [], []
    for p in poses[:50]:
        g = generate_sketch(p, rng)
        r = reconstruct(g.sketch)
        e, sw = best_assignment_errors(r.positions, g.truth)
        rel.append(e / g.height_px)
        sides += [ok for _, ok in limb_side_checks(apply_swaps(r.positions, sw), g.truth)]
    rel = np.concatenate(rel)
    assert len(poses[:50]) >= 40
    assert np.median(rel) <= 0.02
    assert np.percentile(rel, 90) <= 0.08
    assert np.mean(sides) >= 0.95 and len(sides) >= 100


def test_generator_is_reproducible_and_draws_through_the_joints(poses):
    a = generate_sketch(poses[0], np.random.default_rng(5))
    b = generate_sketch(poses[0], np.random.default_rng(5))
    assert all(np.array_equal(x.points, y.points) for x, y in zip(a.sketch.strokes, b.sketch.strokes))
    assert [s.role for s in a.sketch.strokes] == ["spine", "head", "arm", "arm", "leg", "leg"]
    for s in a.sketch.strokes:
        assert s.points.shape[1] == 4
        assert np.all(np.diff(s.points[:, 2]) >= 0)          # time runs forward
        assert np.all((s.points[:, 3] >= 0) & (s.points[:, 3] <= 1))
    # The spine stroke runs between the projected pelvis and collar (either way round).
    sp = a.sketch.strokes[0].points[:, :2]
    ends = {tuple(np.round(sp[0])), tuple(np.round(sp[-1]))}
    tol = 0.05 * a.height_px
    for j in ("pelvis", "collar"):
        assert min(np.hypot(*(np.array(e) - a.truth[CI[j]])) for e in ends) < tol


def test_camera_front_view_puts_character_left_on_screen_right():
    sk = canonical_skeleton()
    rest = sk.rest_positions()
    cam = Camera(0.0, 0.0, 100.0, (600.0, 800.0))
    xy = cam.project(rest)
    assert xy[CI["l_hand"], 0] > xy[CI["r_hand"], 0]
    assert xy[CI["head"], 1] < xy[CI["pelvis"], 1]  # y down: the head is higher on screen
    side = Camera(90.0, 0.0, 100.0, (600.0, 800.0)).project(rest)
    assert abs(side[CI["l_hand"], 0] - side[CI["r_hand"], 0]) < 1e-6
    assert figure_height(rest) == pytest.approx(0.87 + 0.43 + 0.25, abs=0.01)
