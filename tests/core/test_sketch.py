"""2D pose reconstruction from analytic strokes: every drawing variant and every error case."""

import itertools

import numpy as np
import pytest

from sketchanim.core.sketch import (
    Sketch,
    SketchError,
    SketchPose,
    Stroke,
    reconstruct,
)
from sketchanim.core.skeleton import CANONICAL_NAMES

from sketch_shapes import TOL, T, figure, polyline  # noqa: E402  (tests/core on sys.path)


def check(pose: SketchPose, names=None, tol=TOL, swap_arms=False):
    for n in names or T:
        m = n
        if swap_arms and n[:2] in ("l_", "r_") and n[2:] in ("shoulder", "elbow", "hand"):
            m = ("r_" if n[0] == "l" else "l_") + n[2:]
        got = pose.joint(m)
        assert np.hypot(*(got - T[n])) < tol, f"{n}: got {got}, want {T[n]}"


def test_plain_figure_all_joints_and_spine_spread():
    pose = reconstruct(figure())
    check(pose)
    assert pose.present.all()
    assert not pose.lr_known
    assert np.allclose(pose.joint("spine_lower"), [300, 350], atol=1)
    assert np.allclose(pose.joint("spine_upper"), [300, 300], atol=1)
    kinds = [r.kind for r in pose.strokes]
    assert kinds[1] == "loop" and kinds[2:] == ["corner"] * 4


@pytest.mark.parametrize("spine_rev", [False, True])
def test_spine_either_direction(spine_rev):
    pose = reconstruct(figure(spine_rev=spine_rev))
    check(pose, ["pelvis", "collar"])
    assert pose.strokes[0].reversed == spine_rev


def test_spine_direction_from_limbs_without_head_and_upside_down():
    # Figure upside down on screen (collar below the pelvis): only the strokes can tell.
    flip = {k: (v[0], 800 - v[1]) for k, v in T.items()}
    spine = polyline(flip["pelvis"], flip["collar"])
    arm = polyline(flip["l_shoulder"], flip["l_elbow"], flip["l_hand"])
    leg = polyline(flip["l_hip"], flip["l_knee"], flip["l_foot"])
    pose = reconstruct([Stroke("spine", spine), Stroke("arm", arm), Stroke("leg", leg)],
                       allow_partial=True)
    assert np.allclose(pose.joint("collar"), flip["collar"], atol=1)
    assert np.allclose(pose.joint("pelvis"), flip["pelvis"], atol=1)


@pytest.mark.parametrize("head", ["loop", "short", "short-rev"])
def test_head_loop_or_short_stroke(head):
    pose = reconstruct(figure(head=head))
    check(pose, ["head", "neck"])
    assert pose.strokes[1].kind == ("loop" if head == "loop" else "short")


def test_loop_head_ellipse_centre_and_neck_towards_collar():
    th = np.linspace(0, 2 * np.pi, 90)
    h = np.column_stack([300 + 30 * np.cos(th), 195 + 22 * np.sin(th)])
    strokes = figure()
    strokes[1] = Stroke("head", h)
    pose = reconstruct(strokes)
    assert np.allclose(pose.joint("head"), [300, 195], atol=1.0)
    # The neck is on the loop, on the way to the collar.
    neck = pose.joint("neck")
    assert neck[0] == pytest.approx(300, abs=1) and 215 < neck[1] < 224


@pytest.mark.parametrize("anchor,rev", list(itertools.product([False, True], [False, True])))
def test_arms_and_legs_any_direction_with_or_without_collar_or_pelvis_segment(anchor, rev):
    pose = reconstruct(figure(arm_anchor=(anchor, not anchor), arm_rev=(rev, not rev),
                              leg_anchor=(anchor, not anchor), leg_rev=(rev, not rev)))
    check(pose)
    for r in pose.strokes[2:]:
        assert r.kind == "corner"
    assert [r.reversed for r in pose.strokes[2:]] == [rev, not rev, rev, not rev]
    assert [r.anchored for r in pose.strokes[2:]] == [anchor, not anchor] * 2


def test_arms_in_either_order_group_by_stroke():
    pose = reconstruct(figure(swap_arms=True))
    check(pose, swap_arms=True)
    assert [r.group for r in pose.strokes[2:]] == ["l", "r", "l", "r"]


def test_collar_segment_collinear_with_upper_arm_puts_shoulder_a_short_way_in():
    # Arm raised sideways in a front view: collar, shoulder and elbow on one line.
    strokes = figure()
    strokes[2] = Stroke("arm", polyline(T["collar"], (375, 250), (420, 200)))
    pose = reconstruct(strokes)
    sh = pose.joint("l_shoulder")
    assert sh[1] == pytest.approx(250, abs=1)
    assert 300 < sh[0] < 375  # between collar and elbow, not at either
    assert np.allclose(pose.joint("l_elbow"), [375, 250], atol=TOL)
    assert pose.strokes[2].anchored


def test_straight_limb_elbow_in_the_middle():
    strokes = figure()
    strokes[2] = Stroke("arm", polyline(T["l_shoulder"], (445, 330)))
    strokes[5] = Stroke("leg", polyline(T["pelvis"], T["r_hip"], (238, 560)))  # hip segment + straight leg
    pose = reconstruct(strokes)
    assert np.allclose(pose.joint("l_elbow"), [(345 + 445) / 2, (250 + 330) / 2], atol=1.5)
    assert pose.strokes[2].kind == "middle"
    assert np.allclose(pose.joint("r_hip"), T["r_hip"], atol=TOL)
    assert np.allclose(pose.joint("r_knee"), [(278 + 238) / 2, 480], atol=2)
    assert pose.strokes[5].kind == "middle"


def test_gently_bent_limb_elbow_at_the_bend():
    strokes = figure()
    # 12 degrees of turn: no sharp corner, but a clear bend at (395, 290).
    strokes[2] = Stroke("arm", polyline(T["l_shoulder"], (395, 290), (436, 342)))
    pose = reconstruct(strokes)
    assert pose.strokes[2].kind == "bend"
    assert np.allclose(pose.joint("l_elbow"), [395, 290], atol=TOL)


def test_hooks_at_the_ends_do_not_move_hand_or_foot():
    strokes = figure()
    arm = polyline(T["l_shoulder"], T["l_elbow"], T["l_hand"])
    hook = polyline(T["l_hand"], (T["l_hand"][0] - 6, T["l_hand"][1] + 4))[1:]
    strokes[2] = Stroke("arm", np.vstack([arm, hook]))
    leg = polyline(T["l_foot"], T["l_knee"], T["l_hip"])  # foot -> hip, hook at the hip end
    hook2 = polyline(T["l_hip"], (T["l_hip"][0] + 5, T["l_hip"][1] + 4))[1:]
    strokes[4] = Stroke("leg", np.vstack([leg, hook2]))
    pose = reconstruct(strokes)
    check(pose, ["l_hand", "l_elbow", "l_shoulder", "l_hip", "l_knee", "l_foot"])
    assert pose.strokes[2].hooks[1] > 0 and pose.strokes[4].hooks[1] > 0


def test_overshoot_and_duplicates_are_harmless():
    strokes = figure()
    arm = polyline(T["l_shoulder"], T["l_elbow"], T["l_hand"])
    arm = np.repeat(arm, 3, axis=0)  # every sample three times (a stalled pen)
    strokes[2] = Stroke("arm", arm)
    pose = reconstruct(strokes)
    check(pose, ["l_shoulder", "l_elbow", "l_hand"])


def test_bare_arrays_and_role_tuples_are_accepted():
    strokes = figure()
    bare = [s.points for s in strokes]
    check(reconstruct(bare))
    tuples = [(s.role, s.points) for s in strokes]
    check(reconstruct(Sketch(tuple(Stroke(r, p) for r, p in tuples), time=1.5)))
    assert reconstruct(Sketch(tuple(strokes), time=1.5)).time == 1.5
    check(reconstruct(tuples))


def test_partial_sketch_gives_partial_pose():
    strokes = figure()[:3]  # spine, head, one arm
    pose = reconstruct(strokes, allow_partial=True)
    want = {"pelvis", "spine_lower", "spine_upper", "collar", "neck", "head",
            "l_shoulder", "l_elbow", "l_hand"}
    assert {n for n, p in zip(CANONICAL_NAMES, pose.present) if p} == want
    check(pose, ["pelvis", "collar", "head", "neck", "l_shoulder", "l_elbow", "l_hand"])
    doc = pose.to_pose2d_dict()
    assert set(doc["joints"]) == want
    assert np.isnan(pose.positions[CANONICAL_NAMES.index("r_hand")]).all()
    with pytest.raises(KeyError, match="r_hand"):
        pose.joint("r_hand")


def test_pose2d_dict_follows_the_format():
    pose = reconstruct(Sketch(tuple(figure()), canvas=(1200, 900), time=0.5))
    doc = pose.to_pose2d_dict()
    assert doc["format"] == "sketchanim.pose2d/1"
    assert doc["lr_known"] is False and doc["time"] == 0.5
    assert set(T) <= set(doc["joints"])
    assert all(isinstance(v, list) and len(v) == 2 and all(isinstance(c, float) for c in v)
               for v in doc["joints"].values())
    assert np.allclose(doc["joints"]["l_hand"], T["l_hand"], atol=TOL)


# ----------------------------------------------------------------------------- errors


def _err(strokes, match, index, role, **kw):
    with pytest.raises(SketchError, match=match) as ei:
        reconstruct(strokes, **kw)
    assert ei.value.index == index and ei.value.role == role
    return ei.value


def test_error_dot():
    s = figure()
    s[3] = Stroke("arm", np.array([[100.0, 100, 0, 1]] * 5))
    _err(s, r"stroke 3 \(arm\).*dot", 3, "arm")


def test_error_two_point_stroke():
    s = figure()
    s[1] = Stroke("head", np.array([[300.0, 225, 0, 1], [300, 195, 0.1, 1]]))
    _err(s, r"stroke 1 \(head\).*2 distinct points", 1, "head")


def test_error_nan_coordinates():
    s = figure()
    p = s[4].points.copy()
    p[7, 1] = np.nan
    s[4] = Stroke("leg", p)
    _err(s, r"stroke 4 \(leg\).*point 7.*non-finite", 4, "leg")


def test_error_zero_length_spine():
    s = figure()
    s[0] = Stroke("spine", np.array([[300.0, 300, 0, 1], [300.4, 300, 0, 1], [300.4, 300.5, 0, 1],
                                     [300, 300.5, 0, 1], [300.2, 300.2, 0, 1]]))
    _err(s, r"stroke 0 \(spine\).*zero-length spine", 0, "spine")


def test_error_fewer_than_six_body_strokes_names_the_missing_one():
    _err(figure()[:5], r"stroke 5 \(leg\) is missing.*got 5", 5, "leg")
    _err(figure()[:2], r"stroke 2 \(arm\) is missing", 2, "arm")


def test_error_missing_spine_even_when_partial():
    _err(figure()[1:], r"stroke 0 \(spine\) is missing", 0, "spine", allow_partial=True)


def test_error_surplus_stroke_and_unknown_role_and_joint():
    s = figure() + [Stroke("arm", figure()[2].points)]
    _err(s, r"stroke 6 \(arm\).*at most 2 arm strokes", 6, "arm")
    s = figure() + [Stroke("tail", figure()[2].points)]
    _err(s, r"stroke 6: unknown role 'tail'", 6, "tail")
    s = figure() + [Stroke("motion", figure()[2].points, joint="l_wrist")]
    _err(s, r"stroke 6 \(motion\): unknown joint 'l_wrist'", 6, "motion")


def test_to_pose2d_for_the_matcher():
    pose = reconstruct(figure()[:4], allow_partial=True)
    q = pose.to_pose2d()
    assert np.array_equal(q.present, pose.present)
    assert np.allclose(q.points[q.present], pose.positions[pose.present])
    assert q.lr_known is False


def test_stroke_dicts_as_the_canvas_sends_them():
    strokes = [{"role": s.role, "points": s.points.tolist(), "tilt": []} for s in figure()[:4]]
    strokes.append({"role": "motion", "points": [[420, 380, 0, 1], [450, 350, 0.1, 1], [480, 330, 0.2, 1]],
                    "joint": "l_hand"})
    pose = reconstruct(strokes, allow_partial=True)
    check(pose, ["pelvis", "collar", "l_hand", "r_elbow"])
    assert pose.motion_curves[0].joint == "l_hand"
    bad = strokes[:3] + [{"role": "arm", "points": [[1, 1, 0, 1]] * 3}]
    _err(bad, r"stroke 3 \(arm\)", 3, "arm", allow_partial=True)
