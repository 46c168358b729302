"""sketchanim.sketch/1 and sketchanim.pose2d/1 files: round trips, validation messages, atomic save."""

import json
import os

import numpy as np
import pytest

from sketchanim.core.sketch import Sketch, Stroke, reconstruct
from sketchanim.storage import atomic
from sketchanim.storage.sketchfile import (
    SketchFileError,
    load_pose2d,
    load_sketch,
    load_sketches,
    pose2d_from_dict,
    save_pose2d,
    save_sketches,
    sketch_from_dict,
    sketch_to_dict,
)


def line(a, b, n=20):
    t = np.linspace(0, 1, n)[:, None]
    xy = np.asarray(a, float) * (1 - t) + np.asarray(b, float) * t
    return np.column_stack([xy, np.linspace(0, 0.3, n), np.full(n, 0.7)])


def two(a, b, c):
    """Two segments a-b-c as one stroke, its times increasing throughout (0 .. 0.6 s)."""
    first, second = line(a, b), line(b, c)[1:]
    second[:, 2] += first[-1, 2]
    return np.vstack([first, second])


def body():
    th = np.linspace(0, 2 * np.pi, 40)
    return (
        Stroke("spine", line((300, 400), (300, 250))),
        Stroke("head", np.column_stack([300 + 25 * np.cos(th), 200 + 25 * np.sin(th),
                                        np.linspace(0, 0.3, 40), np.ones(40)])),
        Stroke("arm", two((345, 250), (370, 325), (430, 360))),
        Stroke("arm", two((255, 250), (235, 325), (200, 250))),
        Stroke("leg", two((322, 400), (350, 480), (330, 560))),
        Stroke("leg", two((278, 400), (260, 480), (200, 540))),
        Stroke("motion", line((420, 380), (480, 330)), joint="l_hand"),
    )


def doc(**over):
    d = sketch_to_dict(Sketch(body(), canvas=(1200, 900), time=0.25))
    d.update(over)
    return d


def test_sketch_round_trip(tmp_path):
    sk = Sketch(body(), canvas=(1200, 900), time=0.25)
    p = tmp_path / "pose.json"
    save_sketches(p, sk)
    raw = json.loads(p.read_text())
    assert raw["format"] == "sketchanim.sketch/1" and raw["canvas"] == [1200, 900]
    assert [s["role"] for s in raw["strokes"]] == ["spine", "head", "arm", "arm", "leg", "leg", "motion"]
    assert raw["strokes"][6]["joint"] == "l_hand" and "joint" not in raw["strokes"][0]
    back = load_sketch(p)
    assert back.canvas == (1200, 900) and back.time == 0.25
    for a, b in zip(sk.strokes, back.strokes):
        assert a.role == b.role and a.joint == b.joint
        assert np.array_equal(a.points, b.points)
    pose = reconstruct(back)
    assert np.allclose(pose.joint("l_hand"), [430, 360], atol=3)
    assert pose.motion_curves[0].joint == "l_hand"


def test_multi_pose_list_round_trip(tmp_path):
    p = tmp_path / "poses.json"
    save_sketches(p, [Sketch(body(), time=0.0), Sketch(body(), time=1.0)])
    sk = load_sketches(p)
    assert [s.time for s in sk] == [0.0, 1.0]
    with pytest.raises(SketchFileError, match="holds 2 sketches"):
        load_sketch(p)


def test_points_with_two_or_three_values_get_defaults():
    d = doc()
    d["strokes"][0]["points"] = [[300, 400], [300, 300], [300, 250]]
    d["strokes"][2]["points"] = [p[:3] for p in d["strokes"][2]["points"]]
    sk = sketch_from_dict(d)
    assert sk.strokes[0].points.shape == (3, 4)
    assert np.allclose(sk.strokes[0].points[:, 3], 1.0) and np.allclose(sk.strokes[2].points[:, 3], 1.0)


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d.update(format="sketchanim.sketch/2"), r"format is 'sketchanim.sketch/2'"),
    (lambda d: d.update(canvas=[0, 900]), r"canvas must be \[width, height\]"),
    (lambda d: d.update(strokes={}), r"'strokes' must be a list"),
    (lambda d: d.update(time="soon"), r"time must be a number"),
    (lambda d: d["strokes"][2].update(role="hand"), r"stroke 2 has role 'hand'"),
    (lambda d: d["strokes"][3].update(points=[]), r"stroke 3 \(arm\): 'points' must be a non-empty"),
    (lambda d: d["strokes"][4]["points"].__setitem__(5, [1, "x", 0, 1]), r"stroke 4 \(leg\): point 5 must be"),
    (lambda d: d["strokes"][4]["points"].__setitem__(2, [float("nan"), 1, 0, 1]),
     r"stroke 4 \(leg\): point 2 has a non-finite"),
    (lambda d: d["strokes"][1]["points"].__setitem__(0, [1, 1, 0, 1.5]),
     r"stroke 1 \(head\): point 0 pressure 1.5 is outside"),
    (lambda d: d["strokes"][6].update(joint="l_wrist"), r"stroke 6 \(motion\): unknown joint 'l_wrist'"),
    (lambda d: d["strokes"][0].update(joint="pelvis"), r"stroke 0 \(spine\): only motion and rotation"),
])
def test_sketch_validation_names_the_stroke(tmp_path, mutate, match):
    d = doc()
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(SketchFileError, match=match) as ei:
        load_sketches(p)
    assert str(p) in str(ei.value)


def test_list_document_index_in_message(tmp_path):
    bad = doc()
    bad["strokes"][2]["role"] = "wing"
    p = tmp_path / "list.json"
    p.write_text(json.dumps([doc(), bad]))
    with pytest.raises(SketchFileError, match=r"\[document 1\]: stroke 2 has role 'wing'") as ei:
        load_sketches(p)
    assert ei.value.index == 2


def test_invalid_json_and_missing_file(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"format": "sketchanim.sketch/1",\n "strokes": [,]}')
    with pytest.raises(SketchFileError, match=r"line 2, column \d+: not valid JSON"):
        load_sketches(p)
    with pytest.raises(SketchFileError, match="cannot read"):
        load_sketches(tmp_path / "nope.json")
    (tmp_path / "empty.json").write_text("[]")
    with pytest.raises(SketchFileError, match="empty list"):
        load_sketches(tmp_path / "empty.json")


def test_pose2d_round_trip_and_partial(tmp_path):
    pose = reconstruct(Sketch(body()[:3], time=2.0), allow_partial=True)
    p = tmp_path / "pose2d.json"
    save_pose2d(p, pose)
    raw = json.loads(p.read_text())
    assert raw["format"] == "sketchanim.pose2d/1" and raw["lr_known"] is False and raw["time"] == 2.0
    back = load_pose2d(p)
    assert np.array_equal(back.present, pose.present)
    assert np.allclose(back.positions[back.present], pose.positions[pose.present])
    assert back.lr_known is False and back.time == 2.0


@pytest.mark.parametrize("d,match", [
    ({"format": "x"}, "format is 'x'"),
    ({"format": "sketchanim.pose2d/1", "joints": {}}, "non-empty"),
    ({"format": "sketchanim.pose2d/1", "joints": {"wrist": [1, 2]}}, "unknown joint 'wrist'"),
    ({"format": "sketchanim.pose2d/1", "joints": {"head": [1]}}, "joint 'head' must be"),
    ({"format": "sketchanim.pose2d/1", "joints": {"head": [1, 2]}, "lr_known": "no"}, "lr_known"),
])
def test_pose2d_validation(d, match):
    with pytest.raises(SketchFileError, match=match):
        pose2d_from_dict(d, "q.json")


def test_pose2d_defaults_lr_unknown():
    pose = pose2d_from_dict({"format": "sketchanim.pose2d/1", "joints": {"pelvis": [1, 2], "head": [3, 4]}})
    assert pose.lr_known is False and pose.present.sum() == 2 and pose.time is None


def test_atomic_save_leaves_old_file_when_replace_fails(tmp_path, monkeypatch):
    p = tmp_path / "keep.json"
    save_sketches(p, Sketch(body()))
    before = p.read_bytes()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(atomic.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save_sketches(p, Sketch(body()[:2]))
    assert p.read_bytes() == before
    assert os.listdir(tmp_path) == ["keep.json"]  # no temporary file left behind


def test_atomic_save_fsyncs_before_replace(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd)))
    monkeypatch.setattr(atomic.os, "replace", lambda a, b: (calls.append("replace"), real_replace(a, b)))
    save_sketches(tmp_path / "a.json", Sketch(body()))
    assert calls[:2] == ["fsync", "replace"]
