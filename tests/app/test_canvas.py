"""The sketch canvas driven by real QTabletEvents and mouse events (pytest-qt, no display needed)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QEvent, QPoint, QPointF, Qt  # noqa: E402
from PyQt6.QtGui import QColor, QImage, QInputDevice, QMouseEvent, QPointingDevice  # noqa: E402
from PyQt6.QtWidgets import QApplication  # noqa: E402

from _pen import stylus_device, tablet  # noqa: E402  (tests/app is on sys.path)
from sketchanim.app.canvas import (  # noqa: E402
    JOINT_COLOUR,
    SLOT_COLOURS,
    BackgroundOpacitySlider,
    CanvasError,
    SketchCanvas,
)
from sketchanim.app.models.sketch_model import BODY_ROLES, SketchModel  # noqa: E402

W, H = 900, 700
NO_MOD = Qt.KeyboardModifier.NoModifier
LEFT = Qt.MouseButton.LeftButton

# A stick figure away from the legend in the top-left corner (widget pixels, y down).
FIGURE = [
    [(560, 230), (560, 300), (560, 380)],  # spine, collar at the top
    [(545, 190), (540, 170), (560, 150), (580, 170), (575, 190), (560, 200), (546, 192)],  # head loop
    [(560, 235), (610, 280), (650, 230)],  # arm, bent at the elbow
    [(560, 235), (505, 285), (470, 330)],  # arm
    [(560, 380), (600, 460), (610, 560)],  # leg
    [(560, 380), (515, 465), (490, 560)],  # leg
]


def densify(poly, step=6.0):
    """Points every ~step pixels along a polyline (what a tablet samples)."""
    out = [np.asarray(poly[0], float)]
    for a, b in zip(poly[:-1], poly[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
        out += [a + (b - a) * k / n for k in range(1, n + 1)]
    return np.round(np.array(out), 1)


@pytest.fixture
def stylus():
    return stylus_device(4242)


@pytest.fixture
def canvas(qtbot):
    c = SketchCanvas()
    qtbot.addWidget(c)
    c.resize(W, H)
    c.show()
    qtbot.waitExposed(c)
    ticks = itertools.count()
    c.clock = lambda: 1000.0 + 0.008 * next(ticks)  # synthetic events carry no timestamps
    assert c.model.canvas_size == (W, H)
    return c


def tablet_stroke(widget, dev, pts, pressures=None, tilts=None):
    """Press, moves, release (pressure 0 at release, as pens report it)."""
    n = len(pts)
    if pressures is None:  # rises and falls along the stroke, like a real pen
        pressures = 0.25 + 0.7 * np.sin(np.linspace(0.15, np.pi - 0.15, n))
    if tilts is None:
        tilts = np.column_stack([np.linspace(-20, 30, n), np.linspace(10, -15, n)])
    tablet(widget, QEvent.Type.TabletPress, dev, pts[0], pressures[0], tilts[0])
    for i in range(1, n - 1):
        tablet(widget, QEvent.Type.TabletMove, dev, pts[i], pressures[i], tilts[i])
    tablet(widget, QEvent.Type.TabletRelease, dev, pts[-1], 0.0, tilts[-1])
    return np.asarray(pressures), np.asarray(tilts)


def mouse_stroke(qtbot, widget, pts):
    qtbot.mousePress(widget, LEFT, pos=QPoint(*map(int, pts[0])))
    for p in pts[1:-1]:
        qtbot.mouseMove(widget, QPoint(*map(int, p)))
    qtbot.mouseRelease(widget, LEFT, pos=QPoint(*map(int, pts[-1])))


def image_of(widget) -> np.ndarray:
    img = widget.grab().toImage().convertToFormat(QImage.Format.Format_RGB888)
    ptr = img.constBits()
    ptr.setsize(img.sizeInBytes())
    arr = np.frombuffer(ptr, np.uint8).reshape(img.height(), img.bytesPerLine())
    return arr[:, : img.width() * 3].reshape(img.height(), img.width(), 3).copy()


def close(rgb, colour: QColor, tol=40):
    return np.abs(np.asarray(rgb, int) - [colour.red(), colour.green(), colour.blue()]).max() <= tol


def test_tablet_figure_and_motion_curve_recorded_and_shown(canvas, stylus, qtbot, screenshots):
    m = canvas.model
    seen_roles, prompts, pose_events = [], [], []
    m.pose_changed.connect(pose_events.append)
    sent = []
    for poly in FIGURE:
        prompts.append(m.prompt)
        pts = densify(poly)
        pressures, tilts = tablet_stroke(canvas, stylus, pts)
        sent.append((pts, pressures, tilts))
        seen_roles.append(m.strokes[-1].role)
    assert prompts[:2] == ["Draw the spine", "Draw the head"]
    assert seen_roles == list(BODY_ROLES)
    # a motion curve around the raised hand, after pressing M
    qtbot.keyClick(canvas, Qt.Key.Key_M)
    assert m.curve_mode == "motion"
    curve = densify([(640, 160), (690, 170), (700, 215), (680, 250)])
    tablet_stroke(canvas, stylus, curve)

    doc = m.to_dict()
    assert doc["format"] == "sketchanim.sketch/1" and doc["canvas"] == [W, H]
    assert [s["role"] for s in doc["strokes"]] == list(BODY_ROLES) + ["motion"]
    for s, (pts, pressures, tilts) in zip(doc["strokes"], sent):
        rec = np.array(s["points"])
        assert rec.shape == (len(pts), 4)  # one point per press/move/release
        np.testing.assert_allclose(rec[:, :2], pts)  # widget pixels, as sent
        assert np.all(np.diff(rec[:, 2]) > 0) and rec[0, 2] == 0.0  # seconds since stroke start
        np.testing.assert_allclose(rec[:, 2], 0.008 * np.arange(len(pts)), atol=1e-9)
        p = rec[:, 3]
        assert p.min() >= 0.0 and p.max() <= 1.0 and p.std() > 0.1
        np.testing.assert_allclose(p[:-1], pressures[:-1], atol=1e-6)  # float32 on the way
        assert p[-1] == pytest.approx(p[-2])  # the release's pressure 0 is not recorded
        np.testing.assert_allclose(np.array(s["tilt"]), tilts, atol=1e-4)
    # the reconstruction: a whole skeleton; the curve goes to the nearest joint (the hand)
    pose = m.pose
    assert pose is not None and len(pose) == 18 and m.pose_error is None
    assert pose["l_hand"] == pytest.approx((650, 230), abs=8)
    assert m.curve_joint(0) == "l_hand"
    assert pose_events and pose_events[-1] == pose

    path = screenshots / "canvas_sketch.png"
    assert canvas.grab().save(str(path))
    img = image_of(canvas)
    assert img.std() > 10  # not blank
    for name, (x, y) in pose.items():  # the overlay's joint dots are where the joints are
        assert close(img[int(round(y)), int(round(x))], JOINT_COLOUR), name
    # ink in its role colour beside the skeleton: the middle of the lower leg (second leg, teal)
    x, y = 500, 515
    patch = img[y - 4:y + 5, x - 6:x + 7].reshape(-1, 3)
    assert any(close(px, SLOT_COLOURS[5], 30) for px in patch)


def test_mouse_draws_with_pressure_one(canvas, qtbot):
    m = canvas.model
    for poly in FIGURE[:2]:
        mouse_stroke(qtbot, canvas, densify(poly, 10))
    assert [s.role for s in m.strokes] == ["spine", "head"]
    spine = m.strokes[0]
    pts = densify(FIGURE[0], 10)
    assert len(spine.points) == len(pts)
    np.testing.assert_allclose(spine.xy, np.round(pts))
    assert np.all(spine.points[:, 3] == 1.0) and spine.tilt is None
    assert np.all(np.diff(spine.points[:, 2]) >= 0) and spine.points[-1, 2] > 0


def test_pen_mouse_events_are_not_a_second_stroke(canvas, stylus, qtbot):
    m = canvas.model
    pts = densify(FIGURE[0])
    tablet(canvas, QEvent.Type.TabletPress, stylus, pts[0], 0.4)
    tablet(canvas, QEvent.Type.TabletMove, stylus, pts[1], 0.5)
    # a real mouse pressing while the pen is down is ignored too
    qtbot.mousePress(canvas, LEFT, pos=QPoint(100, 600))
    qtbot.mouseMove(canvas, QPoint(200, 650))
    qtbot.mouseRelease(canvas, LEFT, pos=QPoint(300, 650))
    for p in pts[2:-1]:
        tablet(canvas, QEvent.Type.TabletMove, stylus, p, 0.6)
    tablet(canvas, QEvent.Type.TabletRelease, stylus, pts[-1], 0.0)
    assert len(m.strokes) == 1 and len(m.strokes[0].points) == len(pts)
    # mouse events a platform makes from the pen (their device is the stylus) draw nothing
    for kind, xy in [(QEvent.Type.MouseButtonPress, pts[0]), (QEvent.Type.MouseMove, pts[5]),
                     (QEvent.Type.MouseButtonRelease, pts[-1])]:
        p = QPointF(*xy)
        ev = QMouseEvent(kind, p, QPointF(canvas.mapToGlobal(p)), LEFT,
                         Qt.MouseButton.NoButton if kind == QEvent.Type.MouseButtonRelease else LEFT,
                         NO_MOD, stylus)
        QApplication.sendEvent(canvas, ev)
    assert len(m.strokes) == 1 and not m.drawing
    # nor do "mouse" events some platforms send late for the pen, where it was lifted
    tablet_stroke(canvas, stylus, densify(FIGURE[1]))
    end = densify(FIGURE[1])[-1]
    qtbot.mousePress(canvas, LEFT, pos=QPoint(int(end[0]), int(end[1])))
    qtbot.mouseMove(canvas, QPoint(int(end[0]) + 30, int(end[1])))
    qtbot.mouseRelease(canvas, LEFT, pos=QPoint(int(end[0]) + 60, int(end[1])))
    assert len(m.strokes) == 2 and not m.drawing
    # ... while a real mouse, afterwards, does draw
    mouse_stroke(qtbot, canvas, densify(FIGURE[2], 10))
    assert [s.role for s in m.strokes] == ["spine", "head", "arm"]
    assert np.all(m.strokes[2].points[:, 3] == 1.0) and m.strokes[2].tilt is None


def test_shortcuts_undo_redo_clear_modes_redraw(canvas, stylus, qtbot):
    m = canvas.model
    for poly in FIGURE:
        tablet_stroke(canvas, stylus, densify(poly))
    assert len(m.strokes) == 6
    ctrl, shift = Qt.KeyboardModifier.ControlModifier, Qt.KeyboardModifier.ShiftModifier
    qtbot.keyClick(canvas, Qt.Key.Key_Z, ctrl)
    assert len(m.strokes) == 5 and m.next_role == "leg"
    qtbot.keyClick(canvas, Qt.Key.Key_Z, ctrl | shift)
    assert len(m.strokes) == 6
    qtbot.keyClick(canvas, Qt.Key.Key_Z, ctrl)
    qtbot.keyClick(canvas, Qt.Key.Key_Y, ctrl)
    assert len(m.strokes) == 6
    # 3 selects the first arm: the next stroke replaces it, in place
    qtbot.keyClick(canvas, Qt.Key.Key_3)
    assert m.selected == 2 and m.prompt == "Redraw the first arm"
    new_arm = densify([(560, 235), (620, 250), (680, 240)])
    tablet_stroke(canvas, stylus, new_arm)
    assert len(m.strokes) == 6 and m.selected is None
    np.testing.assert_allclose(m.body[2].xy, new_arm)
    assert m.pose["l_hand"] == pytest.approx((680, 240), abs=8)
    qtbot.keyClick(canvas, Qt.Key.Key_Z, ctrl)
    np.testing.assert_allclose(m.body[2].xy, densify(FIGURE[2]))
    # 5 twice: select, deselect
    qtbot.keyClick(canvas, Qt.Key.Key_5)
    qtbot.keyClick(canvas, Qt.Key.Key_5)
    assert m.selected is None
    # R / M toggle the curve modes
    qtbot.keyClick(canvas, Qt.Key.Key_R)
    assert m.curve_mode == "rotation" and m.prompt == "Draw a rotation curve"
    qtbot.keyClick(canvas, Qt.Key.Key_M)
    assert m.curve_mode == "motion"
    qtbot.keyClick(canvas, Qt.Key.Key_M)
    assert m.curve_mode is None
    # Delete clears, and the clear is undone as one action
    qtbot.keyClick(canvas, Qt.Key.Key_Delete)
    assert m.is_empty() and m.pose is None and m.prompt == "Draw the spine"
    qtbot.keyClick(canvas, Qt.Key.Key_Z, ctrl)
    assert len(m.strokes) == 6 and m.pose is not None


def test_tap_on_a_joint_attaches_the_curve(canvas, stylus, qtbot, screenshots):
    m = canvas.model
    for poly in FIGURE:
        tablet_stroke(canvas, stylus, densify(poly))
    qtbot.keyClick(canvas, Qt.Key.Key_M)
    tablet_stroke(canvas, stylus, densify([(640, 160), (690, 170), (700, 215), (680, 250)]))
    assert m.curve_joint(0) == "l_hand"
    outcomes = []
    canvas.stroke_finished.connect(outcomes.append)
    fx, fy = m.pose["l_foot"]
    tablet(canvas, QEvent.Type.TabletPress, stylus, (fx + 2, fy - 1), 0.5)
    tablet(canvas, QEvent.Type.TabletRelease, stylus, (fx + 2, fy - 1), 0.0)
    assert outcomes == ["joint"] and m.curve_joint(0) == "l_foot" and len(m.curves) == 1
    assert m.to_dict()["strokes"][6]["joint"] == "l_foot"
    assert canvas.grab().save(str(screenshots / "canvas_curve_joint.png"))


def test_background_image_and_opacity_slider(canvas, qtbot, screenshots, tmp_path):
    img = QImage(400, 300, QImage.Format.Format_RGB32)
    img.fill(QColor(0, 0, 255))
    path = tmp_path / "ref.png"
    assert img.save(str(path))
    canvas.set_background_image(path)
    slider = BackgroundOpacitySlider(canvas)
    qtbot.addWidget(slider)
    slider.slider.setValue(30)
    assert canvas.background_opacity() == pytest.approx(0.3)
    # the image is fitted into the canvas (900x700 holds 900x675, centred): blue at 30 % over white
    px = image_of(canvas)[650, 800]
    assert px[2] > 240 and 160 < px[0] < 200 and 160 < px[1] < 200
    canvas.set_background_opacity(1.0)
    assert slider.slider.value() == 30  # the slider drives the canvas, not the other way
    px = image_of(canvas)[650, 800]
    assert px[0] < 10 and px[2] > 245
    canvas.set_background_opacity(0.45)
    for poly in FIGURE[:3]:  # ink over the reference, for the screenshot
        mouse_stroke(qtbot, canvas, densify(poly, 10))
    canvas.grab().save(str(screenshots / "canvas_background.png"))
    canvas.set_background_image(None)
    assert image_of(canvas)[650, 800].min() > 245
    with pytest.raises(CanvasError, match="cannot read background image .*nope.png"):
        canvas.set_background_image(tmp_path / "nope.png")


def test_document_canvas_fitted_into_widget(qtbot):
    doc = {"format": "sketchanim.sketch/1", "canvas": [1800, 1400], "strokes": []}
    m = SketchModel.from_dict(doc)
    m.add_stroke([[900, 100, 0, 1], [900, 700, 0.1, 1]])  # a spine in document pixels
    c = SketchCanvas(m)
    qtbot.addWidget(c)
    c.resize(W, H)
    c.show()
    qtbot.waitExposed(c)
    assert m.canvas_size == (1800, 1400)  # a drawn document keeps its own canvas size
    assert c.to_document(QPointF(450, 350)) == pytest.approx((900, 700))
    qtbot.mousePress(c, LEFT, pos=QPoint(440, 40))
    qtbot.mouseMove(c, QPoint(450, 30))
    qtbot.mouseRelease(c, LEFT, pos=QPoint(460, 45))
    np.testing.assert_allclose(m.body[1].xy, [[880, 80], [900, 60], [920, 90]])


def test_ink_width_follows_pressure_and_pressureless_pens_give_one(canvas, stylus, qtbot):
    m = canvas.model
    pts = densify([(300, 250), (300, 450)])

    def ink_pixels_across(y=330):
        row = image_of(canvas)[y, 280:320]
        return int((row.min(axis=1) < 200).sum())  # non-white pixels across the stroke

    tablet_stroke(canvas, stylus, pts, pressures=np.full(len(pts), 0.1))
    thin = ink_pixels_across()
    qtbot.keyClick(canvas, Qt.Key.Key_1)
    tablet_stroke(canvas, stylus, pts, pressures=np.full(len(pts), 1.0))
    thick = ink_pixels_across()
    assert len(m.strokes) == 1 and m.strokes[0].points[0, 3] == 1.0
    assert thick >= thin + 3, (thin, thick)
    # a pen that reports no pressure records 1.0, whatever the event says
    flat = QPointingDevice("puck", 4243, QInputDevice.DeviceType.Puck, QPointingDevice.PointerType.Cursor,
                           QInputDevice.Capability.Position, 1, 3)
    head = densify(FIGURE[1])
    tablet_stroke(canvas, flat, head, pressures=np.full(len(head), 0.3))
    assert m.strokes[1].role == "head" and np.all(m.strokes[1].points[:, 3] == 1.0)


def test_eraser_end_draws_nothing(canvas, qtbot):
    eraser = QPointingDevice("eraser", 4244, QInputDevice.DeviceType.Stylus, QPointingDevice.PointerType.Eraser,
                             QInputDevice.Capability.Position | QInputDevice.Capability.Pressure, 1, 3)
    tablet_stroke(canvas, eraser, densify(FIGURE[0]))
    assert canvas.model.is_empty() and not canvas.model.drawing


def tap(canvas, dev, xy):
    tablet(canvas, QEvent.Type.TabletPress, dev, xy, 0.5)
    tablet(canvas, QEvent.Type.TabletRelease, dev, xy, 0.0)


def ring_pixels(img, centre, radius, colour, tol=60):
    """How many of 24 points on a circle around ``centre`` are near ``colour``."""
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    hits = 0
    for x, y in zip(centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)):
        patch = img[int(round(y)) - 1:int(round(y)) + 2, int(round(x)) - 1:int(round(x)) + 2].reshape(-1, 3)
        hits += any(close(px, colour, tol) for px in patch)
    return hits


def test_tapping_a_joint_reattaches_the_last_or_tapped_curve_undoably(canvas, stylus, qtbot, screenshots):
    from sketchanim.app.canvas import CURVE_COLOURS, JOINT_RADIUS

    m = canvas.model
    for poly in FIGURE:
        tablet_stroke(canvas, stylus, densify(poly))
    qtbot.keyClick(canvas, Qt.Key.Key_M)
    tablet_stroke(canvas, stylus, densify([(640, 160), (690, 170), (700, 215), (680, 250)]))  # by l_hand
    qtbot.keyClick(canvas, Qt.Key.Key_R)
    tablet_stroke(canvas, stylus, densify([(520, 370), (560, 395), (600, 370)]))  # a rotation by the pelvis
    qtbot.keyClick(canvas, Qt.Key.Key_R)  # curve mode off: taps still reach the curves
    assert m.curve_mode is None and [m.curve_joint(k) for k in (0, 1)] == ["l_hand", "pelvis"]
    outcomes = []
    canvas.stroke_finished.connect(outcomes.append)
    # a tap on the right knee: the last drawn curve (the rotation) moves there
    kx, ky = m.pose["r_knee"]
    tap(canvas, stylus, (kx + 2, ky + 1))
    assert outcomes == ["joint"] and [c.joint for c in m.curves] == [None, "r_knee"]
    img = image_of(canvas)
    assert ring_pixels(img, (kx, ky), JOINT_RADIUS + 4, CURVE_COLOURS["rotation"]) >= 12
    qtbot.keyClick(canvas, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)  # undo re-attaches it back
    assert m.curves[1].joint is None and m.curve_joint(1) == "pelvis"
    # a tap on the motion curve's ink selects it; then a tap on the head attaches it there
    tap(canvas, stylus, (690, 171))
    assert outcomes[-1] == "curve" and m.selected == N_BODY_INDEX
    hx, hy = m.pose["head"]
    tap(canvas, stylus, (hx, hy))
    assert outcomes[-1] == "joint" and [c.joint for c in m.curves] == ["head", None] and m.selected is None
    assert m.to_dict()["strokes"][6]["joint"] == "head" and "joint" not in m.to_dict()["strokes"][7]
    img = image_of(canvas)
    assert ring_pixels(img, (hx, hy), JOINT_RADIUS + 4, CURVE_COLOURS["motion"]) >= 12
    assert ring_pixels(img, m.pose["l_hand"], JOINT_RADIUS + 4, CURVE_COLOURS["motion"]) <= 3  # no ring left there
    assert canvas.grab().save(str(screenshots / "canvas_curve_reattached.png"))
    # a tap in empty paper does nothing
    tap(canvas, stylus, (150, 650))
    assert outcomes[-1] == "ignored" and [c.joint for c in m.curves] == ["head", None]


N_BODY_INDEX = 6  # stroke index of the first curve


def test_underlay_shows_the_earlier_page_faintly(canvas, stylus, qtbot, screenshots):
    from sketchanim.app.canvas import UNDERLAY_COLOUR

    first = canvas.model
    for poly in FIGURE:
        tablet_stroke(canvas, stylus, densify(poly))
    second = SketchModel(first.canvas_size)
    canvas.set_model(second)
    canvas.set_underlay(first)
    assert canvas.underlay() is first
    # the second pose: spine shifted left, drawn over the faint first one
    tablet_stroke(canvas, stylus, densify([(420, 230), (420, 300), (420, 380)]))
    img = image_of(canvas)
    assert canvas.grab().save(str(screenshots / "canvas_underlay.png"))
    x, y = 500, 515  # the first page's second leg: light grey, not its teal
    patch = img[y - 4:y + 5, x - 6:x + 7].reshape(-1, 3)
    assert any(close(px, UNDERLAY_COLOUR, 25) for px in patch)
    assert not any(close(px, SLOT_COLOURS[5], 60) for px in patch)
    own = img[296:305, 414:427].reshape(-1, 3)
    assert any(close(px, SLOT_COLOURS[0], 40) for px in own)  # the page's own ink in its colour
    assert not any(close(px, JOINT_COLOUR, 60) for px in img[140:560, 460:660].reshape(-1, 3)[::7])
    # undo on the earlier page repaints the underlay; None removes it
    first.undo()
    qtbot.wait(1)
    assert not any(close(px, UNDERLAY_COLOUR, 25) for px in image_of(canvas)[y - 4:y + 5, x - 6:x + 7].reshape(-1, 3))
    first.redo()
    canvas.set_underlay(None)
    patch = image_of(canvas)[y - 4:y + 5, x - 6:x + 7].reshape(-1, 3)
    assert all(close(px, QColor(255, 255, 255), 5) for px in patch)
    # the earlier page no longer repaints this canvas
    assert canvas.underlay() is None
