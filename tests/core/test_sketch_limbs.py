"""Limb strokes read the way a person draws them (core.sketch_reconstruct).

Each test draws a figure whose joints are known (image pixels, y down; the figure is about
360 px from head to feet) and asserts where the reconstruction puts the joints, in pixels and as
a share of that height; where the reading depends on one setting, the same sketch is read
without it too, so that the test shows what the setting does.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from sketchanim.core import sketch_reconstruct as skr
from sketchanim.core.skeleton import CANONICAL_INDEX as CI
from sketchanim.core.sketch import Stroke, reconstruct
from sketchanim.core.sketchgen import (
    apply_swaps,
    best_assignment_errors,
    generate_sketch,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sketch_shapes import T, loop, polyline

HEIGHT = 360.0  # px, head to feet of the figures below


def _figure(arms, spine=(T["pelvis"], T["collar"]), legs=None):
    legs = legs or [polyline(T["l_hip"], T["l_knee"], T["l_foot"]), polyline(T["r_hip"], T["r_knee"], T["r_foot"])]
    return [Stroke("spine", polyline(*spine)), Stroke("head", loop(T["head"], 25)),
            Stroke("arm", arms[0]), Stroke("arm", arms[1]), Stroke("leg", legs[0]), Stroke("leg", legs[1])]


def _err(pose, name, xy):
    return float(np.hypot(*(pose.joint(name) - np.asarray(xy, float))))


def test_spine_seen_end_on_keeps_the_shoulder_corner_of_an_anchored_arm():
    # Seen from above: the spine is 30 px on screen while the arms are full length. The anchored
    # arm's shoulder corner lies 45 px (1.5 spine lengths) from the collar.
    pelvis, collar = (300, 330), (300, 300)
    sh, el, ha = (345, 300), (370, 380), (430, 420)
    arms = [polyline(collar, sh, el, ha), polyline((255, 300), (235, 375), (200, 300))]
    legs = [polyline((322, 330), (350, 480), (330, 560)), polyline((278, 330), (260, 480), (200, 540))]
    pose = reconstruct(_figure(arms, (pelvis, collar), legs))
    assert pose.strokes[2].anchored and pose.strokes[2].kind == "corner"
    assert _err(pose, "l_shoulder", sh) < 0.01 * HEIGHT
    assert _err(pose, "l_elbow", el) < 0.01 * HEIGHT
    assert _err(pose, "l_hand", ha) < 0.01 * HEIGHT


def test_spine_length_alone_as_the_yardstick_loses_that_shoulder(monkeypatch):
    monkeypatch.setattr(skr, "FIGURE_SCALE", 0.0)
    pelvis, collar = (300, 330), (300, 300)
    sh, el, ha = (345, 300), (370, 380), (430, 420)
    arms = [polyline(collar, sh, el, ha), polyline((255, 300), (235, 375), (200, 300))]
    legs = [polyline((322, 330), (350, 480), (330, 560)), polyline((278, 330), (260, 480), (200, 540))]
    pose = reconstruct(_figure(arms, (pelvis, collar), legs))
    assert _err(pose, "l_shoulder", sh) > 0.05 * HEIGHT  # the shoulder corner became the elbow
    assert _err(pose, "l_elbow", el) > 0.05 * HEIGHT


def test_hand_raised_beside_the_collar_is_not_read_as_the_shoulder():
    # The right arm, drawn shoulder first, bends up and ends 25 px beside the collar, nearer
    # to it than its own shoulder (45 px): ends about equally near keep the drawing direction,
    # and the shoulders' symmetry about the collar agrees.
    sh, el, ha = T["r_shoulder"], T["r_elbow"], (275, 250)
    arms = [polyline(T["l_shoulder"], T["l_elbow"], T["l_hand"]), polyline(sh, el, ha)]
    pose = reconstruct(_figure(arms))
    assert not pose.strokes[3].reversed and not pose.strokes[3].anchored
    assert _err(pose, "r_shoulder", sh) < 0.01 * HEIGHT
    assert _err(pose, "r_elbow", el) < 0.01 * HEIGHT
    assert _err(pose, "r_hand", ha) < 0.01 * HEIGHT


def test_by_nearness_alone_the_hand_beside_the_collar_becomes_the_shoulder(monkeypatch):
    monkeypatch.setattr(skr, "SHOULDER_SYMMETRY", 0.0)
    monkeypatch.setattr(skr, "DRAW_OUTWARDS_MARGIN", 0.0)
    sh, el, ha = T["r_shoulder"], T["r_elbow"], (275, 250)
    arms = [polyline(T["l_shoulder"], T["l_elbow"], T["l_hand"]), polyline(sh, el, ha)]
    pose = reconstruct(_figure(arms))
    assert _err(pose, "r_shoulder", ha) < 0.01 * HEIGHT


def test_anchored_arm_with_one_corner_and_a_gentle_elbow():
    # collar -> shoulder (50 px, a sharp turn) -> a short arm bent by 20 deg: the shoulder
    # corner lies at 44 % of the stroke, past the share where one corner is usually the elbow;
    # the straight collar segment before it and the bend after it make it the shoulder.
    collar, sh, el, ha = T["collar"], (350, 250), (375, 270), (405, 280)
    arms = [polyline(collar, sh, el, ha, step=1.0), polyline(T["r_shoulder"], T["r_elbow"], T["r_hand"])]
    pose = reconstruct(_figure(arms))
    rep = pose.strokes[2]
    assert rep.anchored and rep.kind == "bend"
    assert _err(pose, "l_shoulder", sh) < 0.01 * HEIGHT
    assert _err(pose, "l_elbow", el) < 0.015 * HEIGHT
    assert _err(pose, "l_hand", ha) < 0.01 * HEIGHT


def test_generated_sketches_keep_shoulders_and_limb_directions(mocap):
    """100 synthetic pen sketches (core.sketchgen) of cmu-iclone poses: shoulders and hips within
    5 % of the figure height in at least 92 % of limbs, and at most 3 limbs read the wrong way
    round (their shoulder nearer the true hand)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from iclone_poses import sample_poses

    paths = [p for p in (mocap / "cmu-iclone" / f for f in ("002_01.bvh", "005_01.bvh", "003_01.bvh")) if p.is_file()]
    if not paths:
        pytest.skip("cmu-iclone takes not found")
    poses, _, _ = sample_poses(paths, 34, np.random.default_rng(3))
    rng = np.random.default_rng(21)
    prox, wrong_way = [], 0
    for p in poses[:100]:
        g = generate_sketch(p, rng)
        r = reconstruct(g.sketch)
        _, sw = best_assignment_errors(r.positions, g.truth)
        rec = apply_swaps(r.positions, sw)
        for g_ in "lr":
            for a, b in (("shoulder", "hand"), ("hip", "foot")):
                ra = rec[CI[f"{g_}_{a}"]]
                prox.append(np.hypot(*(ra - g.truth[CI[f"{g_}_{a}"]])) / g.height_px)
                wrong_way += int(np.hypot(*(ra - g.truth[CI[f"{g_}_{b}"]])) < np.hypot(*(ra - g.truth[CI[f"{g_}_{a}"]])))
    assert len(prox) >= 360
    assert np.mean(np.array(prox) < 0.05) >= 0.92
    assert wrong_way <= 3
