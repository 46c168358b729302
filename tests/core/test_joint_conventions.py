"""What a drawing carries, in the joint fit: a person's joint conventions, robust per-joint losses
and drawn bone lengths (core.joint_conventions, core.robust_loss, core.foreshortening and
core.joint_fit.residuals), on a real walk."""

from __future__ import annotations

import numpy as np
import pytest
from sketchanim.core import camera as cam
from sketchanim.core import foreshortening as FS
from sketchanim.core import joint_conventions as JC
from sketchanim.core import joint_fit as JF
from sketchanim.core import robust_loss as RL
from sketchanim.core import snapshots
from sketchanim.core.pose2d import from_points
from sketchanim.core.skeleton import CANONICAL_INDEX as CI

# the library's joints, the person's conventions and the robust loss all set explicitly, so
# that these tests do not depend on the module defaults
PLAIN = {"conventions": False, "loss": "mean", "fit_iters": 0, "foreshortening": 0.0, "bones": 0.0}
DRAWN = {"conventions": True, "choice": "candidate", "loss": "mean", "fit_iters": 0, "foreshortening": 0.0, "bones": 0.0}


@pytest.fixture(scope="module")
def walk(mocap):
    """Body-frame poses [18, 18, 3] (stature 1) of every 10th frame of a real CMU walk."""
    from sketchanim.storage.loader import load_clip

    clip = load_clip(str(mocap / "cmu-iclone" / "002_01.bvh"))
    pos = np.asarray(clip.positions, np.float64)
    body, _, _ = snapshots.normalise(pos, np.arange(0, len(pos), 10), snapshots.stature(positions=pos))
    return body.astype(np.float64)


def drawing(pose3d, az, el, scale=300.0, offset=(480.0, 520.0)):
    return from_points(cam.project(pose3d, az, el) * scale + np.asarray(offset))


def test_each_convention_variant_on_a_real_pose(walk):
    p = walk[7]
    head = JC.head_centre(p, 0.05)
    up = (p[CI["head"]] - p[CI["neck"]]) / np.linalg.norm(p[CI["head"]] - p[CI["neck"]])
    # 0.05 of stature beyond the skull-base joint, straight along neck -> head
    np.testing.assert_allclose(head - p[CI["head"]], 0.05 * up, atol=1e-12)
    np.testing.assert_allclose(JC.collar_between_shoulders(p), (p[CI["l_shoulder"]] + p[CI["r_shoulder"]]) / 2)
    np.testing.assert_allclose(JC.hips_at_pelvis(p), p[CI["pelvis"]])
    alt = JC.drawn_alternatives(walk, 0.05)
    assert alt.shape == walk.shape
    moved = np.nonzero(np.abs(alt[7] - p).max(1) > 1e-12)[0]
    assert sorted(moved.tolist()) == sorted(CI[n] for n in ("head", "collar", "l_hip", "r_hip"))
    # a real walk: the collar sits 1-6 % of stature below the shoulders' line, hips 4-12 % from the pelvis
    assert 0.005 < np.linalg.norm(alt[7, CI["collar"]] - p[CI["collar"]]) < 0.08
    assert 0.03 < np.linalg.norm(p[CI["l_hip"]] - p[CI["pelvis"]]) < 0.15
    # batched like one pose at a time; the input is not modified
    np.testing.assert_allclose(alt[3], JC.drawn_alternatives(walk[3], 0.05))
    assert not np.shares_memory(alt, walk) and np.abs(walk[7] - p).max() == 0
    # the combinations: row 0 the library's joints, every subset of the three groups once
    assert JC.COMBINATIONS.shape == (8, 18) and not JC.COMBINATIONS[0].any()
    assert len({r.tobytes() for r in JC.COMBINATIONS}) == 8 and JC.COMBINATIONS[7].sum() == 4


def test_a_drawing_in_a_persons_conventions_of_the_true_frame_fits_it(walk):
    az, el = 0.9, 0.2
    cams = (np.full(len(walk), az), np.full(len(walk), el))
    true = 7
    for which in ("h", "p", "hp", "hcp"):
        drawn = walk[true].copy()
        if "h" in which:
            drawn[CI["head"]] = JC.head_centre(drawn)
        if "c" in which:
            drawn[CI["collar"]] = JC.collar_between_shoulders(drawn)
        if "p" in which:
            drawn[[CI["l_hip"], CI["r_hip"]]] = JC.hips_at_pelvis(drawn)
        d = drawing(drawn, az, el).swapped(True, True)  # labels unknown
        before = JF.residuals(d.points, d.present, walk, *cams, **PLAIN)
        after = JF.residuals(d.points, d.present, walk, *cams, **DRAWN)
        assert before[true] > 0.004, which  # the library's joints miss the drawn ones
        assert after[true] < 1e-9, which  # the drawn positions of the true frame are exactly there
        assert np.argmin(after) == true
        # per joint (the nearer position under the library joints' fit, then fitted again): the same
        per_joint = JF.residuals(d.points, d.present, walk, *cams, **{**DRAWN, "choice": "joint"})
        assert per_joint[true] < 1e-9 and np.argmin(per_joint) == true, which
        # the module's defaults (bone term on) rank the true frame first too, at 0
        default = JF.residuals(d.points, d.present, walk, *cams)
        assert default[true] < 1e-9 and np.all(np.delete(default, true) > 0.004), which
        # per drawing: the combination under which the best candidate fits best is the drawn one
        per_drawing = JF.residuals(d.points, d.present, walk, *cams, **{**DRAWN, "choice": "drawing"})
        assert per_drawing[true] < 1e-9 and np.all(per_drawing >= after - 1e-12)
        # the other frames are not brought closer than the true one by the extra freedom
        assert np.all(np.delete(after, true) > 5 * after[true] + 0.004)
    # a drawing in the library's own joints is not penalised by the conventions
    d = drawing(walk[true], az, el)
    assert JF.residuals(d.points, d.present, walk, *cams, **DRAWN)[true] < 1e-9
    assert np.all(JF.residuals(d.points, d.present, walk, *cams, **DRAWN)
                  <= JF.residuals(d.points, d.present, walk, *cams, **PLAIN) + 1e-12)


def test_the_robust_loss_caps_an_outlier_joints_effect(walk):
    az, el = -0.6, 0.35
    base = cam.project(walk[4], az, el) * 300.0 + 500.0
    fit = [CI[n] for n in JF.FIT_JOINTS]
    lo, hi = base[fit].min(0), base[fit].max(0)
    hand = base[CI["l_hand"]]
    corner = np.array([lo[0] if hand[0] > (lo[0] + hi[0]) / 2 else hi[0], lo[1] if hand[1] > (lo[1] + hi[1]) / 2 else hi[1]])
    losses = {"mean": {"loss": "mean", "fit_iters": 0}, "trunc": {"loss": "trunc", "loss_scale": 0.1, "fit_iters": 2},
              "cauchy": {"loss": "cauchy", "loss_scale": 0.1, "fit_iters": 2}}
    out = {}
    for t in (0.0, 0.25, 0.5, 1.0):  # the hand drawn ever further off, inside the figure's box (same size)
        pts = base.copy()
        pts[CI["l_hand"]] = hand + t * (corner - hand)
        p = from_points(pts)
        for name, kw in losses.items():
            out[name, t] = JF.residuals(p.points, p.present, walk[4:5], [az], [el], **{**PLAIN, **kw})[0]
    assert all(out[name, 0.0] < 1e-9 for name in losses)
    # the mean distance follows the outlier (and the least-squares fit it drags)...
    assert out["mean", 1.0] > 3.5 * out["mean", 0.25] > 0.01
    # ...a truncated loss counts it once, at its cap, however far it was drawn (its weight in
    # the fit drops too, so the other joints stay where they were)
    assert out["trunc", 1.0] == pytest.approx(out["trunc", 0.5], abs=1e-3)
    assert out["trunc", 1.0] <= 0.1 / 16 + 1e-3 < out["mean", 1.0] / 4
    # the Cauchy loss grows, but only logarithmically
    assert out["cauchy", 0.25] < out["cauchy", 1.0] < 2 * out["cauchy", 0.5] and out["cauchy", 1.0] < out["mean", 1.0] / 2
    # a loosely drawn joint does not take the pose's place: the true pose still fits best
    pts = base.copy()
    pts[CI["l_hand"]] = corner
    p = from_points(pts)
    r = JF.residuals(p.points, p.present, walk, np.full(len(walk), az), np.full(len(walk), el),
                     **{**PLAIN, **losses["trunc"]})
    assert np.argmin(r) == 4


def test_robust_losses_and_their_weights():
    d = np.array([0.0, 0.01, 0.1, 1.0, 10.0])
    np.testing.assert_allclose(RL.rho(d, "mean"), d)
    np.testing.assert_allclose(RL.rho(d, "trunc", 0.1), [0.0, 0.01, 0.1, 0.1, 0.1])
    c = RL.rho(d, "cauchy", 0.1)
    assert c[1] == pytest.approx(0.01, rel=0.06) and c[4] == pytest.approx(0.1 * np.log(101.0))
    assert np.all(np.diff(c) > 0) and np.all(c <= d + 1e-15)
    np.testing.assert_allclose(RL.irls_weight(d, "cauchy", 0.1), 1 / (1 + d / 0.1))
    np.testing.assert_allclose(RL.irls_weight(d, "mean"), 1.0)
    for kind, scale, msg in (("huberish", 0.1, "robust loss must be one of"), ("cauchy", 0.0, "scale must be > 0")):
        with pytest.raises(ValueError, match=msg):
            RL.rho(d, kind, scale)
    p = from_points(np.random.default_rng(0).uniform(0, 300, (18, 2)))
    with pytest.raises(ValueError, match="robust loss"):
        JF.residuals(p.points, p.present, np.zeros((1, 18, 3)), [0.0], [0.0], loss="l7")
    with pytest.raises(ValueError, match="choice"):
        JF.residuals(p.points, p.present, np.zeros((1, 18, 3)), [0.0], [0.0], choice="both")


def test_a_bone_drawn_short_says_it_points_out_of_the_picture():
    # one bone of 3D length 0.3, its candidate projecting it at |cos| = 0.5; drawing scale 300 px
    valid = np.array([True])
    for drawn, expect in ((45.0, 0.0), (90.0 * 0.75, 0.0), (90.0, 0.2), (0.0, 0.2)):
        got = FS.length_mismatch(np.array([drawn]), np.array(300.0), np.array([0.15]), np.array([0.3]), valid, 0.3)
        assert float(got) == pytest.approx(expect, abs=1e-12), drawn
    # in the fit: a forearm pointing at the camera but drawn at full length costs the candidate
    pose = np.zeros((18, 3))
    for n, xyz in (("collar", (0, 0.3, 0)), ("neck", (0, 0.35, 0)), ("head", (0, 0.45, 0)),
                   ("l_shoulder", (0.1, 0.3, 0)), ("l_elbow", (0.25, 0.3, 0)), ("l_hand", (0.25, 0.3, 0.15)),
                   ("r_shoulder", (-0.1, 0.3, 0)), ("r_elbow", (-0.25, 0.3, 0)), ("r_hand", (-0.4, 0.3, 0)),
                   ("l_hip", (0.08, 0, 0)), ("l_knee", (0.09, -0.25, 0)), ("l_foot", (0.1, -0.5, 0)),
                   ("r_hip", (-0.08, 0, 0)), ("r_knee", (-0.09, -0.25, 0)), ("r_foot", (-0.1, -0.5, 0))):
        pose[CI[n]] = xyz
    straight = pose.copy()
    straight[CI["l_hand"]] = (0.4, 0.3, 0)  # the same forearm in the picture plane
    p = drawing(straight, 0.0, 0.0)
    kw = {**PLAIN, "foreshortening": 1.0, "foreshortening_tol": 0.3}
    r_off = JF.residuals(p.points, p.present, np.stack([pose, straight]), [0.0, 0.0], [0.0, 0.0], **PLAIN)
    r_on = JF.residuals(p.points, p.present, np.stack([pose, straight]), [0.0, 0.0], [0.0, 0.0], **kw)
    assert r_on[1] == pytest.approx(r_off[1], abs=1e-12) and r_on[1] < 1e-9
    assert r_on[0] > r_off[0] + 0.02  # |cos| 0 predicted, 1 drawn: 0.7 beyond the tolerance, one bone of 13
