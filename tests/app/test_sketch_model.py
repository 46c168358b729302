"""The Qt-free sketch model: strokes, redraw, curves and their joints, undo/redo, the JSON dict."""

from __future__ import annotations

import json

import numpy as np
import pytest

import sys

from sketchanim.app.models import sketch_model as sm
from sketchanim.app.models.sketch_model import BODY_ROLES, SketchModel, SketchModelError

# A fake reconstruction for the model's own logic (the real one is core.sketch's and is tested
# there, and end to end below): joints at fixed places once spine and head exist.
FAKE_POSE = {"pelvis": (400.0, 350.0), "collar": (400.0, 200.0), "head": (400.0, 140.0),
             "l_hand": (520.0, 300.0), "r_hand": (280.0, 300.0)}


@pytest.fixture
def fake_pose(monkeypatch):
    calls = []

    def fake(strokes):
        calls.append([s["role"] for s in strokes])
        roles = [s["role"] for s in strokes]
        if "spine" in roles and "head" in roles:
            return dict(FAKE_POSE), None
        return None, None

    monkeypatch.setattr(sm, "reconstruct_pose", fake)
    return calls


def line(x0, y0, x1, y1, n=8, t0=0.0, dt=0.01, p=None):
    """[n, 4] points along a line; pressure rising 0.2..0.9 unless given."""
    s = np.linspace(0.0, 1.0, n)
    pressure = np.linspace(0.2, 0.9, n) if p is None else np.full(n, p)
    return np.column_stack([x0 + (x1 - x0) * s, y0 + (y1 - y0) * s, t0 + dt * np.arange(n), pressure])


FIGURE = [
    line(400, 200, 400, 350),  # spine
    line(385, 140, 415, 145),  # head
    line(400, 200, 520, 300),  # arm
    line(400, 200, 280, 300),  # arm
    line(400, 350, 450, 500),  # leg
    line(400, 350, 350, 500),  # leg
]


def draw(model, pts, tilt=None):
    """Feed points through begin/extend/end with absolute times (as the canvas does)."""
    pts = np.asarray(pts, dtype=float)
    t0 = 100.0  # an arbitrary clock: the model keeps times relative to the stroke start
    tl = (lambda i: None) if tilt is None else (lambda i: tuple(tilt[i]))
    model.begin_stroke(pts[0, 0], pts[0, 1], t0 + pts[0, 2], pts[0, 3], tl(0))
    for i in range(1, len(pts)):
        model.extend_stroke(pts[i, 0], pts[i, 1], t0 + pts[i, 2], pts[i, 3], tl(i))
    return model.end_stroke()


def full_model(**kw):
    m = SketchModel((800, 600), **kw)
    for pts in FIGURE:
        m.add_stroke(pts)
    return m


def test_roles_fill_in_fixed_order_with_prompts():
    m = SketchModel((800, 600))
    prompts = []
    for pts in FIGURE:
        prompts.append(m.prompt)
        assert draw(m, pts) == "stroke"
    assert [s.role for s in m.strokes] == list(BODY_ROLES)
    assert prompts == ["Draw the spine", "Draw the head", "Draw the first arm", "Draw the second arm",
                       "Draw the first leg", "Draw the second leg"]
    assert m.next_role is None and m.next_slot is None and m.is_body_complete()
    assert m.prompt.startswith("Figure complete")
    # nothing more to draw: a seventh body stroke is refused, not silently appended
    assert draw(m, line(10, 10, 100, 100)) == "ignored"
    assert len(m.strokes) == 6
    with pytest.raises(SketchModelError, match="select one to redraw"):
        m.add_stroke(line(10, 10, 100, 100))


def test_points_times_relative_pressure_clamped_tilt_kept():
    m = SketchModel((800, 600))
    m.begin_stroke(10, 20, 50.0, 0.1, (10.0, -5.0))
    m.extend_stroke(30, 40, 50.02, 1.7, (12.0, -4.0))  # pressure out of range is clamped
    m.extend_stroke(50, 60, 50.01, 0.5, (14.0, -3.0))  # clock jitter backwards: t never decreases
    m.end_stroke(70, 80, 50.05, None, (15.0, -2.0))  # release: keeps the last pressure
    s = m.body[0]
    np.testing.assert_allclose(s.points, [[10, 20, 0.0, 0.1], [30, 40, 0.02, 1.0],
                                          [50, 60, 0.02, 0.5], [70, 80, 0.05, 0.5]])
    np.testing.assert_allclose(s.tilt, [[10, -5], [12, -4], [14, -3], [15, -2]])
    assert not s.points.flags.writeable  # strokes are immutable: undo snapshots share them
    # mouse strokes record no tilt at all
    m.begin_stroke(0, 0, 1.0)
    m.extend_stroke(40, 0, 1.1)
    m.end_stroke()
    assert m.body[1].tilt is None
    assert "tilt" not in m.to_dict()["strokes"][1] and "tilt" in m.to_dict()["strokes"][0]


def test_wet_stroke_and_cancel_emit_ink_events():
    m = SketchModel((800, 600))
    ink, changed = [], []
    m.ink_changed.connect(lambda: ink.append(1))
    m.changed.connect(lambda: changed.append(1))
    m.begin_stroke(1, 1, 0.0)
    m.extend_stroke(50, 1, 0.1)
    assert m.drawing and m.wet_points.shape == (2, 4)
    m.cancel_stroke()
    assert not m.drawing and m.wet_points.shape == (0, 4) and m.is_empty()
    assert len(ink) == 3 and changed == []


def test_redraw_replaces_selected_stroke_and_undo_restores(fake_pose):
    m = full_model()
    old_arm = m.body[3]
    m.select_stroke(3)
    assert m.next_slot == 3 and m.next_role == "arm" and m.prompt == "Redraw the second arm"
    new = line(400, 200, 300, 120)
    assert draw(m, new) == "stroke"
    assert m.selected is None  # one-shot
    assert len(m.strokes) == 6 and [s.role for s in m.strokes] == list(BODY_ROLES)
    np.testing.assert_allclose(m.body[3].xy, new[:, :2])
    assert m.undo() and m.body[3] is old_arm
    assert m.redo()
    np.testing.assert_allclose(m.body[3].xy, new[:, :2])
    # replace_stroke does the same without a selection
    m.replace_stroke(0, line(400, 190, 400, 360))
    assert m.body[0].points[0, 1] == 190 and m.body[0].role == "spine"


def test_undo_redo_every_action(fake_pose):
    m = SketchModel((800, 600))
    history = []

    def snap():
        return json.dumps(m.to_dict())

    history.append(snap())
    for pts in FIGURE[:3]:
        m.add_stroke(pts)
        history.append(snap())
    m.replace_stroke(1, line(380, 130, 420, 150))
    history.append(snap())
    m.set_curve_mode("motion")
    m.add_stroke(line(500, 250, 600, 200))
    history.append(snap())
    m.set_curve_joint(0, "head")
    history.append(snap())
    m.delete_stroke(2)
    assert m.body[2] is None and m.next_slot == 7  # curve mode is still on: a second curve
    history.append(snap())
    m.clear()
    assert m.is_empty()
    history.append(snap())
    # every action undoes to the state before it, then redoes to the state after it
    for expected in reversed(history[:-1]):
        assert m.undo()
        assert snap() == expected
    assert not m.undo() and not m.can_undo
    for expected in history[1:]:
        assert m.redo()
        assert snap() == expected
    assert not m.redo()
    # a new action after an undo drops the redo branch
    m.undo()
    m.add_stroke(line(0, 0, 50, 50))
    assert not m.can_redo


def test_delete_and_refill_gap():
    m = full_model()
    m.delete_stroke(1)
    assert m.body[1] is None and m.next_role == "head" and m.prompt == "Draw the head"
    m.add_stroke(line(380, 130, 420, 150))
    assert m.body[1] is not None and m.is_body_complete()
    with pytest.raises(SketchModelError, match="no stroke at index 7"):
        m.delete_stroke(7)


def test_curve_joint_nearest_bbox_centre_and_tap_override(fake_pose):
    m = full_model()
    assert m.pose == FAKE_POSE
    m.toggle_curve_mode("motion")
    assert m.curve_mode == "motion" and m.prompt == "Draw a motion curve"
    # a curve around the right hand (280, 300): bbox centre (285, 305)
    curve = line(250, 280, 320, 330, n=12)
    assert draw(m, curve) == "stroke"
    c = m.curves[0]
    assert c.role == "motion" and c.joint is None
    assert m.curve_joint(0) == "r_hand"
    assert m.to_dict()["strokes"][6] .get("joint") is None
    assert m.to_dict(resolve_joints=True)["strokes"][6]["joint"] == "r_hand"
    # tap on the head: the last curve is attached to it (undoable)
    assert draw(m, [[401, 141, 0, 1], [402, 141, 0.02, 1]]) == "joint"
    assert m.curve_joint(0) == "head" and m.curves[0].joint == "head"
    assert m.to_dict()["strokes"][6]["joint"] == "head"
    assert len(m.curves) == 1  # the tap drew nothing
    # a tap far from every joint does nothing
    assert draw(m, [[20, 580, 0, 1]]) == "ignored"
    assert m.undo() and m.curve_joint(0) == "r_hand"
    # rotation curves and a second curve; a selected curve receives the tap
    m.toggle_curve_mode("rotation")
    m.add_stroke(line(380, 120, 420, 120))
    assert [c.role for c in m.curves] == ["motion", "rotation"]
    assert m.curve_joint(1) == "head"
    m.select_stroke(6)
    assert draw(m, [[520, 300, 0, 1]]) == "joint"
    assert m.curves[0].joint == "l_hand" and m.curves[1].joint is None
    m.toggle_curve_mode("rotation")
    assert m.curve_mode is None
    with pytest.raises(SketchModelError, match="unknown joint"):
        m.set_curve_joint(0, "tail")
    with pytest.raises(SketchModelError, match="curve mode"):
        m.set_curve_mode("spin")


def test_taps_reattach_the_last_curve_after_curve_mode_is_off(fake_pose):
    m = full_model()
    m.set_curve_mode("motion")
    m.add_stroke(line(250, 280, 320, 330))  # around r_hand (280, 300)
    m.add_stroke(line(500, 280, 540, 320))  # around l_hand (520, 300)
    m.set_curve_mode(None)
    assert m.prompt.startswith("Tap a joint to re-attach the last curve")
    assert draw(m, [[400, 140, 0, 1]]) == "joint"  # the head
    assert [c.joint for c in m.curves] == [None, "head"] and m.curve_joint(1) == "head"
    assert m.undo() and m.curve_joint(1) == "l_hand" and m.curves[1].joint is None
    assert m.redo() and m.curves[1].joint == "head"
    # a tap on the first curve's ink selects it; the next joint tap attaches that one
    assert draw(m, [[285, 305, 0, 1]]) == "curve" and m.selected == 6
    assert draw(m, [[400, 200, 0, 1]]) == "joint"  # the collar
    assert [c.joint for c in m.curves] == ["collar", "head"] and m.selected is None
    # a tap far from every joint and curve changes nothing; nor does one while a body slot is
    # selected for redraw (that tap is not meant for a curve)
    n_undo = len(m._undo)
    assert draw(m, [[20, 580, 0, 1]]) == "ignored"
    m.select_stroke(2)
    assert draw(m, [[400, 140, 0, 1]]) == "ignored"
    assert [c.joint for c in m.curves] == ["collar", "head"] and len(m._undo) == n_undo


def test_signals_changed_and_pose_changed(fake_pose):
    m = SketchModel((800, 600))
    changed, poses, modes = [], [], []
    m.changed.connect(lambda: changed.append(1))
    m.pose_changed.connect(poses.append)
    m.mode_changed.connect(lambda: modes.append(1))
    m.add_stroke(FIGURE[0])
    assert len(changed) == 1 and poses == []  # a spine alone gives no pose (fake: needs a head)
    m.add_stroke(FIGURE[1])
    assert len(changed) == 2 and poses == [FAKE_POSE]
    m.set_curve_mode("motion")
    assert len(modes) == 1
    m.add_stroke(line(250, 280, 320, 330))
    assert len(changed) == 3 and len(poses) == 1  # curves leave the pose alone
    n_calls = len(fake_pose)
    m.set_curve_joint(0, "head")
    assert len(fake_pose) == n_calls  # no reconstruction when only curves changed
    m.undo()
    m.undo()
    m.undo()  # back to the spine alone
    assert poses[-1] is None and m.pose is None


def test_dict_roundtrip_keeps_everything(fake_pose):
    m = full_model()
    m.set_curve_mode("motion")
    m.add_stroke(line(250, 280, 320, 330))
    m.set_curve_joint(0, "r_hand")
    m.set_curve_mode("rotation")
    m.add_stroke(line(380, 120, 420, 120))
    m.select_stroke(0)
    draw(m, line(400, 195, 400, 352), tilt=np.tile([20.0, -10.0], (8, 1)))
    m.set_time(1.5)
    doc = json.loads(json.dumps(m.to_dict()))
    assert doc["format"] == "sketchanim.sketch/1" and doc["canvas"] == [800, 600] and doc["time"] == 1.5
    assert [s["role"] for s in doc["strokes"]] == list(BODY_ROLES) + ["motion", "rotation"]
    assert doc["strokes"][6]["joint"] == "r_hand" and "joint" not in doc["strokes"][7]
    assert all(len(p) == 4 for s in doc["strokes"] for p in s["points"])
    assert doc["strokes"][0]["tilt"][0] == [20.0, -10.0]
    m2 = SketchModel.from_dict(doc)
    assert not m2.can_undo and m2.canvas_size == (800, 600)
    assert json.dumps(m2.to_dict()) == json.dumps(doc)
    # load_dict is one undoable action
    m3 = SketchModel()
    m3.add_stroke(line(0, 0, 10, 10))
    m3.load_dict(doc)
    assert len(m3.strokes) == 8
    m3.undo()
    assert len(m3.strokes) == 1 and m3.canvas_size == (800, 600)


def test_partial_dict_fills_slots_by_role():
    m = SketchModel.from_dict({"format": "sketchanim.sketch/1", "canvas": [640, 480], "strokes": [
        {"role": "spine", "points": [[1, 1, 0, 1], [1, 50, 0.1, 1]]},
        {"role": "arm", "points": [[1, 1, 0, 1], [40, 30, 0.1, 1]]},
    ]})
    assert m.body[0] is not None and m.body[1] is None and m.body[2] is not None
    assert m.next_role == "head"


@pytest.mark.parametrize("doc, message", [
    ({"format": "sketchanim.pose2d/1"}, "not a sketchanim.sketch/1"),
    ({"format": "sketchanim.sketch/1", "strokes": [{"role": "tail", "points": [[0, 0, 0, 1]]}]},
     "stroke 0: unknown role 'tail'"),
    ({"format": "sketchanim.sketch/1", "strokes": [{"role": "spine", "points": [[0, "a", 0, 1]]}]},
     r"stroke 0 \(spine\): points must be numbers"),
    ({"format": "sketchanim.sketch/1", "strokes": [{"role": "spine", "points": []}]},
     r"stroke 0 \(spine\): points must be a non-empty"),
    ({"format": "sketchanim.sketch/1", "strokes": [
        {"role": "spine", "points": [[0, 0, 0, 1]]}, {"role": "spine", "points": [[0, 0, 0, 1]]}]},
     r"stroke 1 \(spine\): more spine strokes"),
    ({"format": "sketchanim.sketch/1", "strokes": [
        {"role": "arm", "points": [[0, 0, 0, 1]]}, {"role": "head", "points": [[0, 0, 0, 1]]}]},
     r"stroke 1 \(head\): body strokes must come in the order"),
    ({"format": "sketchanim.sketch/1", "strokes": [
        {"role": "motion", "points": [[0, 0, 0, 1]], "joint": "tail"}]}, r"stroke 0 \(motion\): unknown joint"),
    ({"format": "sketchanim.sketch/1", "strokes": [
        {"role": "spine", "points": [[0, 0, 0, 1], [1, 1, 1, 1]], "tilt": [[1, 2]]}]},
     "stroke 0: spine stroke: tilt must be"),
])
def test_bad_documents_name_the_stroke(doc, message):
    with pytest.raises(SketchModelError, match=message):
        SketchModel.from_dict(doc)


def test_bones_of_partial_pose_skip_missing_joints():
    pose = {"pelvis": (0, 0), "collar": (0, -10), "head": (0, -15), "l_hand": (5, 5)}
    bones = set(sm.bones_of(pose))
    # spine_lower/upper and neck are absent: pelvis-collar and collar-head are drawn directly;
    # l_hand's ancestors up to collar are absent, so it hangs from the collar
    assert bones == {("pelvis", "collar"), ("collar", "head"), ("collar", "l_hand")}


def test_model_imports_no_qt():
    # the model is importable and usable without Qt (the widget is the only Qt user)
    import subprocess

    code = ("import sys; import sketchanim.app.models.sketch_model as m; m.SketchModel();"
            " assert not [k for k in sys.modules if k.startswith('PyQt')], 'Qt imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


# -- with the real reconstruction (sketchanim.core.sketch) ---------------------------------------


def test_real_reconstruction_partial_then_full():
    m = SketchModel((800, 600))
    poses = []
    m.pose_changed.connect(poses.append)
    m.add_stroke(FIGURE[0])
    # a spine alone: pelvis, collar and the two spine joints, collar at the top (no other clue)
    assert set(m.pose) == {"pelvis", "spine_lower", "spine_upper", "collar"}
    assert m.pose["collar"] == pytest.approx((400, 200)) and m.pose["pelvis"] == pytest.approx((400, 350))
    for pts in FIGURE[1:]:
        m.add_stroke(pts)
    assert len(m.pose) == 18 and m.pose_error is None and len(poses) == 6
    hands = sorted([m.pose["l_hand"], m.pose["r_hand"]])
    assert hands == [pytest.approx((280, 300)), pytest.approx((520, 300))]
    # a curve near the right hand goes to it; to_dict(resolve_joints=True) carries the name
    m.set_curve_mode("motion")
    m.add_stroke(line(250, 280, 320, 330))
    joint = m.curve_joint(0)
    assert m.pose[joint] == pytest.approx((280, 300))
    assert m.to_dict(resolve_joints=True)["strokes"][6]["joint"] == joint


def test_real_reconstruction_error_names_stroke_and_keeps_the_rest():
    m = SketchModel((800, 600))
    m.add_stroke(FIGURE[0])
    m.add_stroke(FIGURE[1])
    m.add_stroke([[400, 200, 0, 1], [401, 200, 0.1, 1]])  # an arm of two points
    assert m.pose_error is not None and m.pose_error.startswith("stroke 2 (arm)")
    # the skeleton of the good strokes is still shown, without that arm
    assert "head" in m.pose and "l_hand" not in m.pose
    m.select_stroke(2)
    m.add_stroke(FIGURE[2])
    assert m.pose_error is None and "l_hand" in m.pose


def test_save_load_file_keeps_tilt_and_is_valid_for_storage(tmp_path):
    from sketchanim.storage.sketchfile import SketchFileError, load_sketch

    m = SketchModel((800, 600))
    for pts in FIGURE:
        draw(m, pts, tilt=np.column_stack([np.linspace(-10, 10, len(pts)), np.full(len(pts), 5.0)]))
    m.set_curve_mode("rotation")
    m.add_stroke(line(380, 120, 420, 120))
    m.set_curve_joint(0, "head")
    path = tmp_path / "pose.sketch.json"
    m.save(path)
    sk = load_sketch(path)  # what `sketchanim query --sketch` reads
    assert [s.role for s in sk.strokes] == list(BODY_ROLES) + ["rotation"]
    assert sk.canvas == (800, 600) and sk.strokes[6].joint == "head"
    np.testing.assert_allclose(sk.strokes[2].points, m.body[2].points)
    m2 = SketchModel()
    m2.load(path)
    assert json.dumps(m2.to_dict()) == json.dumps(m.to_dict())
    np.testing.assert_allclose(m2.body[0].tilt[:, 0], np.linspace(-10, 10, len(FIGURE[0])))
    # a multi-pose file: pick a document; a bad file names itself and changes nothing
    multi = tmp_path / "multi.json"
    doc2 = m.to_dict()
    doc2["time"] = 2.0
    multi.write_text(json.dumps([m.to_dict(), doc2]))
    m2.load(multi, index=1)
    assert m2.time == 2.0
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "sketchanim.sketch/1", "strokes": [{"role": "arm", "points": [[1, 2, 0, 7]]}]}')
    with pytest.raises(SketchFileError, match=r"bad.json: stroke 0 \(arm\): point 0 pressure 7"):
        m2.load(bad)
    assert m2.time == 2.0 and len(m2.strokes) == 7
    with pytest.raises(SketchFileError, match="no document 5"):
        m2.load(multi, index=5)
