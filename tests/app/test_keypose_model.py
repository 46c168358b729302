"""The Qt-free key pose set: pages, times, the multi-pose query and the documents it keeps."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sketchanim.app.models import keypose_model as kpm
from sketchanim.app.models.keypose_model import MIN_GAP_S, KeyPoseSet
from sketchanim.app.models.sketch_model import SketchModel, SketchModelError
from sketchanim.core.skeleton import CANONICAL_INDEX as J
from sketchanim.core.sketchquery import SketchQuery, SketchQueryError


def line(x0, y0, x1, y1, n=8):
    s = np.linspace(0.0, 1.0, n)
    return np.column_stack([x0 + (x1 - x0) * s, y0 + (y1 - y0) * s, 0.01 * np.arange(n), np.full(n, 0.6)])


FIGURE = [
    line(400, 200, 400, 350),  # spine
    line(385, 140, 415, 145),  # head
    line(400, 200, 520, 300),  # arm
    line(400, 200, 280, 300),  # arm
    line(400, 350, 450, 500),  # leg
    line(400, 350, 350, 500),  # leg
]
# the second key pose: arms raised
RAISED = FIGURE[:2] + [line(400, 200, 500, 90), line(400, 200, 300, 90)] + FIGURE[4:]


def draw(model, strokes):
    for pts in strokes:
        model.add_stroke(pts)


def events(ks):
    seen = []
    ks.changed.connect(lambda: seen.append("changed"))
    ks.current_changed.connect(lambda i: seen.append(("current", i)))
    return seen


def test_pages_times_and_selection():
    first = SketchModel((800, 600), pick_radius=30.0)
    ks = KeyPoseSet(first)
    seen = events(ks)
    assert ks.pages == (first,) and ks.times == (0.0,) and ks.current == 0 and ks.current_model is first
    assert ks.add_pose() == 1
    assert ks.times == (0.0, 1.5) and ks.current == 1 and seen == ["changed", ("current", 1)]
    page = ks.current_model
    assert page is not first and page.canvas_size == (800, 600) and page.pick_radius == 30.0 and page.is_empty()
    assert ks.add_pose(0.5) == 2 and ks.times == (0.0, 1.5, 2.0)
    assert ks.add_pose(-3.0) == 3 and ks.times[3] == pytest.approx(2.0 + MIN_GAP_S)  # never at one instant
    # retiming keeps the order: clamped between the neighbours, page 0 pinned at 0
    seen.clear()
    ks.set_time(1, 1.75)
    assert ks.times[1] == 1.75 and seen == ["changed"]
    ks.set_time(1, 10.0)
    assert ks.times[1] == pytest.approx(2.0 - MIN_GAP_S)
    ks.set_time(2, -5.0)
    assert ks.times[2] == pytest.approx(ks.times[1] + MIN_GAP_S)
    ks.set_time(3, 7.25)
    assert ks.times[3] == 7.25
    ks.set_time(0, 4.0)
    ks.set_time(3, float("nan"))
    assert ks.times[0] == 0.0 and ks.times[3] == 7.25
    assert all(b > a for a, b in zip(ks.times, ks.times[1:]))
    seen.clear()
    ks.select(0)
    ks.select(0)
    assert seen == [("current", 0)]
    with pytest.raises(SketchModelError, match=r"no key pose 9: the set has 4 \(0\.\.3\)"):
        ks.select(9)
    with pytest.raises(SketchModelError, match="no key pose"):
        ks.set_time(True, 1.0)
    # a page's own strokes are a change of the set; an empty-page undo stack is the page's
    seen.clear()
    draw(ks.pages[2], FIGURE[:1])
    assert seen == ["changed"] and not ks.pages[1].can_undo


def test_remove_keeps_the_current_page_and_page_zero_is_cleared():
    ks = KeyPoseSet(SketchModel((800, 600)))
    for _ in range(3):
        ks.add_pose()
    pages = ks.pages
    ks.select(3)
    seen = events(ks)
    ks.remove_pose(1)  # before the current one: the current page keeps being drawn on
    assert ks.pages == (pages[0], pages[2], pages[3]) and ks.times == (0.0, 3.0, 4.5)
    assert ks.current_model is pages[3] and ks.current == 2 and seen == ["changed", ("current", 2)]
    seen.clear()
    ks.remove_pose(2)  # the current one: the one before takes over
    assert ks.current_model is pages[2] and seen == ["changed", ("current", 1)]
    # a removed page no longer reports its changes
    seen.clear()
    draw(pages[3], FIGURE[:1])
    assert seen == []
    draw(pages[0], FIGURE)
    ks.remove_pose(0)
    assert ks.pages[0] is pages[0] and pages[0].is_empty() and len(ks) == 2
    assert pages[0].undo() and len(pages[0].strokes) == 6  # the clear is undoable in the page
    ks.clear()
    assert ks.pages == (pages[0],) and ks.times == (0.0,) and ks.current == 0 and pages[0].is_empty()


def test_query_of_two_poses_through_the_real_sketch_query():
    ks = KeyPoseSet(SketchModel((800, 600)))
    assert ks.query() is None  # nothing drawn
    draw(ks.pages[0], FIGURE)
    ks.pages[0].set_curve_mode("motion")
    ks.pages[0].add_stroke(line(250, 280, 320, 330, n=16))  # around the right hand
    ks.add_pose(1.25)
    assert ks.query(top_k=5).poses.__len__() == 1  # the empty second page is left out
    draw(ks.current_model, RAISED)
    q = ks.query(top_k=7, clip_ids=(3, 4))
    assert isinstance(q, SketchQuery) and q.is_multipose and q.top_k == 7 and tuple(q.clip_ids) == (3, 4)
    assert [p.time for p in q.poses] == [0.0, 1.25]
    assert q.n_curves == 1 and [c.joint for c in q.poses[0].motion] == [ks.pages[0].curve_joint(0)]
    assert q.poses[1].motion == () and [p.sketch for p in q.poses] == [0, 1]
    # the second pose is the raised one: its hands are above the collar (image y down)
    pts = q.poses[1].pose.points
    assert pts[J["l_hand"], 1] < pts[J["collar"], 1] and pts[J["r_hand"], 1] < pts[J["collar"], 1]
    assert q.poses[0].pose.points[J["l_hand"], 1] > q.poses[0].pose.points[J["collar"], 1]
    assert [d["time"] for d in q.sketches] == [0.0, 1.25]
    assert q.sketches[0]["strokes"][6]["joint"] == ks.pages[0].curve_joint(0)  # joints resolved
    # an empty first page with a posed second: the query is the second alone
    ks.pages[0].clear()
    q = ks.query()
    assert len(q.poses) == 1 and q.sketches[0]["time"] == 1.25


def test_query_passes_the_documents_to_from_sketches(monkeypatch):
    calls = []

    class FakeQuery:
        @classmethod
        def from_sketches(cls, docs, top_k=10, clip_ids=None):
            calls.append((docs, top_k, clip_ids))
            return "query"

    monkeypatch.setattr(kpm, "SketchQuery", FakeQuery)
    ks = KeyPoseSet(SketchModel((800, 600)))
    draw(ks.pages[0], FIGURE)
    ks.add_pose()
    ks.add_pose(2.0)
    draw(ks.pages[2], RAISED)
    assert ks.query(3, [9]) == "query"
    (docs, top_k, clip_ids), = calls
    assert top_k == 3 and clip_ids == [9] and [d["time"] for d in docs] == [0.0, 3.5]
    assert docs == ks.to_dicts(posed_only=True) and len(ks.to_dicts()) == 3


def test_query_error_names_the_sketch():
    ks = KeyPoseSet(SketchModel((800, 600)))
    draw(ks.pages[0], FIGURE[:2])
    ks.pages[0].add_stroke([[400, 200, 0, 1], [401, 200, 0.1, 1]])  # an arm of two points
    assert ks.pages[0].pose  # the model shows what the other strokes give
    with pytest.raises(SketchQueryError, match=r"^sketch 0: stroke 2 \(arm\)"):
        ks.query()


def test_dicts_round_trip_through_json_and_reload():
    ks = KeyPoseSet(SketchModel((800, 600)))
    draw(ks.pages[0], FIGURE)
    ks.pages[0].set_curve_mode("rotation")
    ks.pages[0].add_stroke(line(380, 120, 420, 120))
    ks.add_pose(0.8)
    draw(ks.current_model, RAISED)
    docs = json.loads(json.dumps(ks.to_dicts()))
    assert [d["format"] for d in docs] == ["sketchanim.sketch/1"] * 2 and [d["time"] for d in docs] == [0.0, 0.8]

    first = SketchModel((800, 600))
    other = KeyPoseSet(first)
    other.add_pose()
    other.add_pose()
    seen = events(other)
    # times may start anywhere: only the differences are kept
    shifted = [dict(d, time=d["time"] + 10.0) for d in docs]
    other.load_dicts(shifted)
    assert other.pages[0] is first and len(other) == 2 and other.times == (0.0, 0.8)
    assert seen == ["changed", ("current", 0)]
    assert other.to_dicts() == ks.to_dicts()
    assert other.pages[1].pose == ks.pages[1].pose and other.pages[0].curves[0].joint == "head"
    # a document without a time goes the default step after the one before
    other.load_dicts([docs[0], {k: v for k, v in docs[1].items() if k != "time"}])
    assert other.times == (0.0, 1.5)


@pytest.mark.parametrize("bad, message", [
    ([{"format": "sketchanim.sketch/1", "strokes": []}, {"format": "nope"}],
     "sketch 1: not a sketchanim.sketch/1 document"),
    ([{"format": "sketchanim.sketch/1", "strokes": [{"role": "tail", "points": [[1, 2]]}]}],
     "sketch 0: stroke 0: unknown role 'tail'"),
    ([{"format": "sketchanim.sketch/1", "time": 2.0}, {"format": "sketchanim.sketch/1", "time": 2.0}],
     "sketch 1: time 2 s must be at least 0.1 s after sketch 0's"),
    ([{"format": "sketchanim.sketch/1", "time": "soon"}], "sketch 0: time must be a number"),
])
def test_bad_documents_change_nothing_and_name_the_sketch(bad, message):
    ks = KeyPoseSet(SketchModel((800, 600)))
    draw(ks.pages[0], FIGURE)
    ks.add_pose()
    before = ks.to_dicts()
    with pytest.raises(SketchModelError) as exc:
        ks.load_dicts(bad)
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)
    assert ks.to_dicts() == before and len(ks) == 2


def test_keypose_model_imports_no_qt():
    code = ("import sys; import sketchanim.app.models.keypose_model; "
            "print(sorted(m for m in sys.modules if m.startswith(('PyQt', 'pyvista'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_query_holds_at_most_max_poses_pages():
    # a project refuses a query naming more sketches (storage.projectchecks): the window never makes one
    from sketchanim.app.models.keypose_model import MAX_POSES
    from sketchanim.storage.projectchecks import MAX_QUERY_SKETCHES

    assert MAX_POSES == MAX_QUERY_SKETCHES
    ks = KeyPoseSet()
    while len(ks) < MAX_POSES:
        assert ks.add_pose() == len(ks) - 1
    assert ks.add_pose() == -1 and len(ks) == MAX_POSES
