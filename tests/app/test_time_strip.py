"""The key poses' time strip under the canvas, driven by real mouse events (pytest-qt)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from _pen import draw_stroke, stylus_device  # noqa: E402
from PyQt6.QtCore import QPoint, Qt  # noqa: E402

from sketchanim.app.canvas import SketchCanvas  # noqa: E402
from sketchanim.app.models.keypose_model import KeyPoseSet  # noqa: E402
from sketchanim.app.models.sketch_model import SketchModel  # noqa: E402
from sketchanim.app.time_strip import SNAP_S, TimeStrip, follow_pages, pose_label  # noqa: E402

LEFT = Qt.MouseButton.LeftButton


@pytest.fixture
def strip(qtbot):
    ks = KeyPoseSet(SketchModel((900, 700)))
    s = TimeStrip(ks)
    qtbot.addWidget(s)
    s.resize(620, 56)
    s.show()
    qtbot.waitExposed(s)
    return s


def at(track, i, dy=0):
    return QPoint(int(round(track.marker_x(i))), int(round(track.axis_y() + dy)))


def test_labels_name_the_pose_and_its_time():
    assert pose_label(0, (0.0,)) == "pose 1"
    assert pose_label(1, (0.0, 1.5)) == "pose 2 at +1.5 s"
    assert pose_label(2, (0.0, 1.5, 2.25)) == "pose 3 at +2.25 s"


def test_add_select_drag_and_remove_with_the_mouse(strip, qtbot, screenshots):
    ks, track = strip.keyposes, strip.track
    qtbot.mouseClick(strip.add_button, LEFT)
    assert ks.times == (0.0, 1.5) and ks.current == 1
    qtbot.mouseClick(strip.add_button, LEFT)
    assert ks.times == (0.0, 1.5, 3.0) and ks.current == 2
    # a click on the first marker's label selects its page
    r0 = track.label_rects()[0]
    qtbot.mouseClick(track, LEFT, pos=r0.center().toPoint())
    assert ks.current == 0
    # drag pose 2 right by one second of the axis: retimed, snapped, the axis frozen meanwhile
    span = track.span()
    px_per_s = (track.width() - 20) / span
    start = at(track, 1)
    qtbot.mousePress(track, LEFT, pos=start)
    assert ks.current == 1
    for k in range(1, 6):
        qtbot.mouseMove(track, start + QPoint(int(round(px_per_s * 0.2 * k)), 0))
    assert track.span() == span
    qtbot.mouseRelease(track, LEFT, pos=start + QPoint(int(round(px_per_s * 1.0)), 0))
    assert ks.times[1] == pytest.approx(2.5, abs=SNAP_S) and ks.times[1] < ks.times[2]
    assert round(ks.times[1] / SNAP_S, 6) == round(ks.times[1] / SNAP_S)  # on the snap grid
    # dragged past the next pose: stops just before it (the order is kept)
    start = at(track, 1)
    qtbot.mousePress(track, LEFT, pos=start)
    qtbot.mouseMove(track, start + QPoint(int(px_per_s * 2.5), 0))
    qtbot.mouseRelease(track, LEFT, pos=start + QPoint(int(px_per_s * 2.5), 0))
    assert ks.times[1] == pytest.approx(2.9) and ks.times[2] == 3.0
    # the first marker cannot be dragged off 0
    start = at(track, 0)
    qtbot.mousePress(track, LEFT, pos=start)
    qtbot.mouseMove(track, start + QPoint(80, 0))
    qtbot.mouseRelease(track, LEFT, pos=start + QPoint(80, 0))
    assert ks.times[0] == 0.0 and ks.current == 0
    ks.set_time(1, 1.5)
    ks.select(1)
    path = screenshots / "time_strip.png"
    assert strip.grab().save(str(path))
    # "- pose" removes the current page; Delete on the track too
    qtbot.mouseClick(strip.remove_button, LEFT)
    assert ks.times == (0.0, 3.0) and ks.current == 0
    ks.select(1)
    track.setFocus()
    qtbot.keyClick(track, Qt.Key.Key_Delete)
    assert ks.times == (0.0,) and not strip.remove_button.isEnabled()
    # a click on the empty axis changes nothing
    qtbot.mouseClick(track, LEFT, pos=QPoint(track.width() - 15, int(track.axis_y())))
    assert ks.times == (0.0,) and ks.current == 0


def test_crowded_labels_go_below_the_axis(strip):
    ks, track = strip.keyposes, strip.track
    ks.add_pose(0.2)
    r = track.label_rects()
    assert r[0].bottom() < track.axis_y() < r[1].top()  # they would overlap in one row
    assert track.marker_at(r[1].center().x(), r[1].center().y()) == 1


def test_follow_pages_puts_the_canvas_on_the_current_page(qtbot):
    ks = KeyPoseSet(SketchModel((640, 480)))
    canvas = SketchCanvas(ks.pages[0])
    qtbot.addWidget(canvas)
    canvas.resize(640, 480)
    canvas.show()
    qtbot.waitExposed(canvas)
    ticks = itertools.count()
    canvas.clock = lambda: 50.0 + 0.01 * next(ticks)
    follow_pages(canvas, ks)
    assert canvas.model is ks.pages[0] and canvas.underlay() is None
    pen = stylus_device(4321)
    spine = np.column_stack([np.full(12, 320.0), np.linspace(150, 330, 12), np.zeros(12), np.full(12, 0.6)])
    draw_stroke(canvas, pen, spine)
    ks.add_pose()
    assert canvas.model is ks.pages[1] and canvas.underlay() is ks.pages[0]
    draw_stroke(canvas, pen, spine + [60.0, 0.0, 0.0, 0.0])  # a pen stroke lands on page 2
    assert len(ks.pages[0].strokes) == 1 and len(ks.pages[1].strokes) == 1
    assert ks.pages[1].body[0].xy[0, 0] == pytest.approx(380.0)
    ks.add_pose()
    assert canvas.underlay() is ks.pages[1]
    ks.remove_pose(1)
    assert canvas.model is ks.pages[1] and canvas.underlay() is ks.pages[0]
    ks.select(0)
    assert canvas.model is ks.pages[0] and canvas.underlay() is None
    ks.load_dicts([ks.pages[0].to_dict(), dict(ks.pages[0].to_dict(), time=1.0)])
    ks.select(1)
    assert canvas.model is ks.pages[1] and len(canvas.model.strokes) == 1


def test_two_poses_sketched_with_the_pen_and_retimed_on_the_strip_make_one_query(qtbot, screenshots):
    from test_canvas import FIGURE, densify

    ks = KeyPoseSet(SketchModel((900, 700)))
    canvas = SketchCanvas(ks.pages[0])
    strip = TimeStrip(ks)
    for w, size in ((canvas, (900, 700)), (strip, (900, 56))):
        qtbot.addWidget(w)
        w.resize(*size)
        w.show()
        qtbot.waitExposed(w)
    ticks = itertools.count()
    canvas.clock = lambda: 10.0 + 0.008 * next(ticks)
    follow_pages(canvas, ks)
    pen = stylus_device(4322)

    def pen_stroke(poly):
        pts = densify(poly)
        draw_stroke(canvas, pen, np.column_stack([pts, np.zeros(len(pts)), np.full(len(pts), 0.6)]))

    for poly in FIGURE:
        pen_stroke(poly)
    qtbot.mouseClick(strip.add_button, LEFT)
    assert canvas.model is ks.pages[1] and canvas.underlay() is ks.pages[0]
    raised = FIGURE[:2] + [[(560, 235), (620, 180), (660, 120)], [(560, 235), (500, 180), (460, 120)]] + FIGURE[4:]
    for poly in raised:
        pen_stroke(poly)
    # drag pose 2 from +1.5 s to about +0.75 s
    track = strip.track
    px_per_s = (track.width() - 20) / track.span()
    start = at(track, 1)
    qtbot.mousePress(track, LEFT, pos=start)
    qtbot.mouseMove(track, start - QPoint(int(round(0.75 * px_per_s)), 0))
    qtbot.mouseRelease(track, LEFT, pos=start - QPoint(int(round(0.75 * px_per_s)), 0))
    assert ks.times[1] == pytest.approx(0.75, abs=SNAP_S)
    q = ks.query(top_k=4)
    assert q.is_multipose and [p.time for p in q.poses] == [0.0, ks.times[1]]
    from sketchanim.core.skeleton import CANONICAL_INDEX as J

    hand_y = [kp.pose.points[J["l_hand"], 1] for kp in q.poses]
    assert hand_y[1] < hand_y[0] - 80  # the second pose raises its hands (image y down)
    assert canvas.grab().save(str(screenshots / "canvas_second_pose.png"))
    assert strip.grab().save(str(screenshots / "time_strip_two_poses.png"))
