"""The tablet canvas: pen, tablet and mouse events in, a :class:`SketchModel` painted out.

The widget is thin on purpose: every input event becomes one model call
(:meth:`SketchModel.begin_stroke` / ``extend_stroke`` / ``end_stroke``, ``undo``, ...) and
:meth:`SketchCanvas.paintEvent` draws nothing but the model's state (plus the background
reference image, which is view state and lives here).

Input
-----
- Tablet (``QTabletEvent``): position, pressure (ink width follows it) and tilt are recorded.
  Tablet events are accepted, so Qt synthesises no mouse events from them; mouse events that a
  platform still delivers for the pen (their device is a stylus, not a mouse) and any mouse event
  while a pen stroke is in progress are ignored, so a pen stroke is never recorded twice.
  A mouse press within ``PEN_ECHO_S`` seconds and ``PEN_ECHO_PX`` pixels of where the pen was
  lifted is taken for such a late pen echo too. The eraser end of a pen draws nothing.
- Mouse: press/move/release with the left button draws with pressure 1.0 and no tilt.
- A stroke no bigger than the model's tap tolerance is a *tap*: on a curve's ink it selects
  that curve, on a joint it attaches the selected (else the last drawn) curve to that joint
  (undoable). Each curve shows its joint: a ring in the curve's colour, a dashed link from the
  curve and the joint's name ("(auto)" while it is the nearest joint, not one tapped).
- :meth:`SketchCanvas.set_underlay` shows another page (the previous key pose) in light grey
  under the ink, for a multi-pose query.

Keys: Ctrl+Z undo, Ctrl+Shift+Z / Ctrl+Y redo, Delete clears, M / R toggle motion / rotation
curve mode, 1-6 select a body stroke to redraw (again to deselect), Esc cancels / deselects.

First-run guide (:class:`~sketchanim.app.first_run_banner.CanvasGuide`, :attr:`SketchCanvas.guide`):
on an empty canvas, until the first stroke, on every start until "Don't show again", a short
guide in the lower right (the six strokes, M and R, left and right); it is remembered in the
``settings`` given (by default the parent window's ``settings``, a :class:`QSettings`).

Coordinates: the document's canvas is fitted into the widget (keeping its aspect ratio); while
the document is empty the canvas follows the widget size, so recorded points are widget pixels.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PyQt6.QtCore import QEvent, QPointF, QRectF, QSettings, QSize, Qt, pyqtSignal
from PyQt6.QtGui import (
    QBrush,
    QColor,
    QFont,
    QImage,
    QInputDevice,
    QKeyEvent,
    QMouseEvent,
    QPainter,
    QPainterPath,
    QPaintEvent,
    QPen,
    QPointingDevice,
    QPolygonF,
    QTabletEvent,
)
from PyQt6.QtWidgets import QHBoxLayout, QLabel, QSlider, QWidget

from sketchanim.app.first_run_banner import CanvasGuide
from sketchanim.app.models.sketch_model import (
    N_BODY,
    SLOT_LABELS,
    SketchModel,
    Stroke,
    bones_of,
)

#: Ink colour per body slot (spine, head, arm 1, arm 2, leg 1, leg 2) and per curve role.
SLOT_COLOURS: tuple[QColor, ...] = (
    QColor(30, 70, 200),  # spine: blue
    QColor(130, 40, 170),  # head: purple
    QColor(215, 40, 40),  # first arm: red
    QColor(240, 130, 0),  # second arm: orange
    QColor(20, 150, 60),  # first leg: green
    QColor(0, 150, 160),  # second leg: teal
)
CURVE_COLOURS: dict[str, QColor] = {"motion": QColor(220, 0, 140), "rotation": QColor(120, 80, 20)}
BONE_COLOUR = QColor(20, 20, 20, 150)
JOINT_COLOUR = QColor(255, 210, 0)  # the fill of the skeleton overlay's joint dots
JOINT_OUTLINE = QColor(0, 0, 0)
MAX_INK_WIDTH = 7.0  # pixels at pressure 1
MIN_INK_FRACTION = 0.15  # width at pressure 0, as a fraction of MAX_INK_WIDTH
JOINT_RADIUS = 5.0
UNDERLAY_COLOUR = QColor(200, 200, 200)  # the earlier key pose's ink (set_underlay): light grey
UNDERLAY_BONE = QColor(175, 175, 175)
PEN_ECHO_S = 0.3  # a mouse press this soon after the pen lifted ...
PEN_ECHO_PX = 8.0  # ... and this close to where it lifted is the pen's echo, not the mouse


class CanvasError(ValueError):
    """A canvas operation that failed, e.g. a background image that cannot be read."""


def ink_colour(model: SketchModel, index: int) -> QColor:
    """Colour of the stroke at stroke index ``index`` (body slot or curve)."""
    if index < N_BODY:
        return SLOT_COLOURS[index]
    return CURVE_COLOURS[model.curves[index - N_BODY].role]


def ink_width(pressure: np.ndarray | float) -> np.ndarray | float:
    """Ink width in pixels for a pressure in 0..1."""
    return MAX_INK_WIDTH * (MIN_INK_FRACTION + (1.0 - MIN_INK_FRACTION) * np.clip(pressure, 0.0, 1.0))


class SketchCanvas(QWidget):
    """The sketch canvas widget over a :class:`SketchModel`.

    Parameters
    ----------
    model : SketchModel, optional
        The document to draw into; a new empty one when omitted.
    parent : QWidget, optional
    settings : QSettings, optional
        Where the first-run guide's "Don't show again" is kept; None: the parent's
        ``settings`` when it has a QSettings there (the main window), else no guide.

    Attributes
    ----------
    guide : CanvasGuide
        The first-run guide (see the module docstring).

    Signals
    -------
    stroke_finished(str)
        After every pen/mouse stroke: ``"stroke"`` (added/replaced), ``"joint"`` (a tap attached
        a curve) or ``"ignored"``. The document events themselves are the model's.
    background_changed()
        After the background image or its opacity changed.
    """

    stroke_finished = pyqtSignal(str)
    background_changed = pyqtSignal()

    def __init__(self, model: SketchModel | None = None, parent: QWidget | None = None,
                 settings: QSettings | None = None) -> None:
        super().__init__(parent)
        if settings is None and isinstance(getattr(parent, "settings", None), QSettings):
            settings = parent.settings
        self.guide = CanvasGuide(settings, self)
        self._model: SketchModel | None = None
        self._tablet_active = False
        self._mouse_active = False
        self._event_clock = False
        self._pen_lifted: tuple[float, float, float] | None = None  # (monotonic s, x, y)
        self._background: QImage | None = None
        self._background_opacity = 0.5
        self._underlay: SketchModel | None = None
        #: seconds clock used when input events carry no timestamp (synthetic events)
        self.clock: Callable[[], float] = time.monotonic
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setMinimumSize(320, 240)
        self.set_model(model if model is not None else SketchModel())

    # -- model ------------------------------------------------------------------------------------

    @property
    def model(self) -> SketchModel:
        return self._model

    def set_model(self, model: SketchModel) -> None:
        """Show and edit ``model`` from now on."""
        if self._model is not None:
            for sig in self._signals(self._model):
                sig.disconnect(self._on_model_event)
        self._model = model
        for sig in self._signals(model):
            sig.connect(self._on_model_event)
        self._follow_widget_size()
        self._sync_guide()
        self.update()

    @staticmethod
    def _signals(model: SketchModel):
        return (model.changed, model.pose_changed, model.mode_changed, model.ink_changed)

    def _on_model_event(self, *args) -> None:
        try:
            self._sync_guide()
            self.update()
        except RuntimeError:  # the C++ widget is gone but the model outlived it
            pass

    # -- the earlier key pose, shown faintly under the page being drawn ---------------------------

    def set_underlay(self, model: SketchModel | None) -> None:
        """Draw ``model`` (the previous key pose's page) faintly under this page's ink: its strokes
        and skeleton in light grey, no prompt or legend; ``None`` removes it. It is repainted when
        it changes (undo on the earlier page shows here too)."""
        if self._underlay is not None:
            self._underlay.changed.disconnect(self._on_model_event)
        self._underlay = model
        if model is not None:
            model.changed.connect(self._on_model_event)
        self.update()

    def underlay(self) -> SketchModel | None:
        return self._underlay

    # -- background reference image ---------------------------------------------------------------

    def set_background_image(self, image: QImage | str | Path | None) -> None:
        """Show a reference image under the ink (fitted into the canvas); ``None`` removes it."""
        if image is not None and not isinstance(image, QImage):
            path = Path(image)
            img = QImage(str(path))
            if img.isNull():
                raise CanvasError(f"cannot read background image {path}")
            image = img
        if image is not None and image.isNull():
            raise CanvasError("background image is empty")
        self._background = image
        self.background_changed.emit()
        self.update()

    def background_image(self) -> QImage | None:
        return self._background

    def set_background_opacity(self, opacity: float) -> None:
        """Opacity of the background image, 0 (hidden) .. 1 (opaque)."""
        self._background_opacity = float(min(max(opacity, 0.0), 1.0))
        self.background_changed.emit()
        self.update()

    def background_opacity(self) -> float:
        return self._background_opacity

    # -- coordinates ------------------------------------------------------------------------------

    def _view(self, canvas_size: tuple[int, int] | None = None) -> tuple[float, float, float]:
        """``(scale, ox, oy)`` mapping document pixels to widget pixels (canvas fitted, centred);
        of the page's canvas, or of ``canvas_size`` (the underlay's)."""
        cw, ch = self._model.canvas_size if canvas_size is None else canvas_size
        w, h = self.width(), self.height()
        if (cw, ch) == (w, h) or cw <= 0 or ch <= 0:
            return 1.0, 0.0, 0.0
        s = min(w / cw, h / ch)
        return s, (w - s * cw) / 2.0, (h - s * ch) / 2.0

    def to_document(self, pos: QPointF) -> tuple[float, float]:
        """Widget position -> document pixels."""
        s, ox, oy = self._view()
        return (pos.x() - ox) / s, (pos.y() - oy) / s

    def _follow_widget_size(self) -> None:
        # an empty document takes the widget's size, so strokes are recorded in widget pixels
        if self._model.is_empty() and not self._model.drawing and self.width() > 0 and self.height() > 0:
            self._model.set_canvas_size(self.width(), self.height())

    def _sync_guide(self) -> None:
        """The guide shows on an empty canvas until the first stroke begins (then not again this run)."""
        m = self._model
        if self.guide.wanted and m.drawing:
            self.guide.hide_for_now()
        self.guide.sync(m.is_empty() and not m.drawing)

    def showEvent(self, event) -> None:
        super().showEvent(event)
        self.guide.place(self.width(), self.height())
        self._sync_guide()

    def resizeEvent(self, event) -> None:
        self.guide.place(self.width(), self.height())
        self._follow_widget_size()
        super().resizeEvent(event)

    def sizeHint(self) -> QSize:
        return QSize(900, 675)

    # -- input ------------------------------------------------------------------------------------

    def _time(self, event, start: bool) -> float:
        if start:
            # synthetic events carry timestamp 0: use the clock for the whole stroke then
            self._event_clock = event.timestamp() > 0
        return event.timestamp() / 1000.0 if self._event_clock else float(self.clock())

    def tabletEvent(self, event: QTabletEvent) -> None:
        et = event.type()
        event.accept()  # accepted tablet events make Qt synthesise no mouse events
        dev = event.pointingDevice()
        if dev is not None and dev.pointerType() == QPointingDevice.PointerType.Eraser:
            return  # the pen's eraser end draws nothing (undo and redraw are the keys)
        has_pressure = dev is None or bool(dev.capabilities() & QInputDevice.Capability.Pressure)
        p = float(event.pressure()) if has_pressure else 1.0
        tilt = (float(event.xTilt()), float(event.yTilt()))
        x, y = self.to_document(event.position())
        if et == QEvent.Type.TabletPress:
            if self._mouse_active:  # a pen landing mid mouse-stroke: the mouse stroke ends here
                self._mouse_active = False
                self.stroke_finished.emit(self._model.end_stroke() or "ignored")
            self._follow_widget_size()
            self.setFocus(Qt.FocusReason.OtherFocusReason)  # so the shortcuts reach the canvas
            self._tablet_active = True
            self._model.begin_stroke(x, y, self._time(event, True), p, tilt)
        elif et == QEvent.Type.TabletMove:
            if self._tablet_active:  # pen hover (proximity) moves draw nothing
                self._model.extend_stroke(x, y, self._time(event, False), p, tilt)
        elif et == QEvent.Type.TabletRelease:
            if self._tablet_active:
                self._tablet_active = False
                self._pen_lifted = (time.monotonic(), event.position().x(), event.position().y())
                # the release reports pressure 0: keep the last pressure for the end point
                outcome = self._model.end_stroke(x, y, self._time(event, False), None, tilt)
                self.stroke_finished.emit(outcome or "ignored")

    def _real_mouse(self, event: QMouseEvent) -> bool:
        """True for a mouse event from a mouse (not one a platform made from the pen)."""
        if self._tablet_active:
            return False
        dev = event.pointingDevice()
        if dev is not None and dev.type() not in (QInputDevice.DeviceType.Mouse, QInputDevice.DeviceType.TouchPad):
            return False
        if event.type() == QEvent.Type.MouseButtonPress and self._pen_lifted is not None:
            # some platforms deliver their pen-made mouse events as if from the mouse, and late:
            # a press where the pen was just lifted is one of those
            t, x, y = self._pen_lifted
            p = event.position()
            if time.monotonic() - t < PEN_ECHO_S and abs(p.x() - x) + abs(p.y() - y) < PEN_ECHO_PX:
                return False
        return True

    def mousePressEvent(self, event: QMouseEvent) -> None:
        event.accept()
        if event.button() != Qt.MouseButton.LeftButton or not self._real_mouse(event):
            return
        self._follow_widget_size()
        self._mouse_active = True
        x, y = self.to_document(event.position())
        self._model.begin_stroke(x, y, self._time(event, True), 1.0, None)

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        event.accept()
        if not self._mouse_active or not self._real_mouse(event):
            return
        x, y = self.to_document(event.position())
        self._model.extend_stroke(x, y, self._time(event, False), 1.0, None)

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        event.accept()
        if event.button() != Qt.MouseButton.LeftButton or not self._mouse_active or not self._real_mouse(event):
            return
        self._mouse_active = False
        x, y = self.to_document(event.position())
        outcome = self._model.end_stroke(x, y, self._time(event, False), 1.0, None)
        self.stroke_finished.emit(outcome or "ignored")

    def keyPressEvent(self, event: QKeyEvent) -> None:
        key, mods = event.key(), event.modifiers()
        ctrl = bool(mods & Qt.KeyboardModifier.ControlModifier)
        shift = bool(mods & Qt.KeyboardModifier.ShiftModifier)
        m = self._model
        if ctrl and key == Qt.Key.Key_Z:
            m.redo() if shift else m.undo()
        elif ctrl and key == Qt.Key.Key_Y:
            m.redo()
        elif ctrl:
            super().keyPressEvent(event)
            return
        elif key == Qt.Key.Key_Delete:
            m.clear()
        elif key == Qt.Key.Key_M:
            m.toggle_curve_mode("motion")
        elif key == Qt.Key.Key_R:
            m.toggle_curve_mode("rotation")
        elif Qt.Key.Key_1.value <= key <= Qt.Key.Key_6.value:
            slot = key - Qt.Key.Key_1.value
            m.select_stroke(None if m.selected == slot else slot)
        elif key == Qt.Key.Key_Escape:
            if m.drawing:
                m.cancel_stroke()
                self._tablet_active = self._mouse_active = False
            elif m.selected is not None:
                m.select_stroke(None)
            else:
                m.set_curve_mode(None)
        else:
            super().keyPressEvent(event)
            return
        event.accept()

    # -- painting ---------------------------------------------------------------------------------

    def paintEvent(self, event: QPaintEvent) -> None:
        m = self._model
        qp = QPainter(self)
        qp.setRenderHint(QPainter.RenderHint.Antialiasing)
        qp.fillRect(self.rect(), QColor(150, 150, 150))
        s, ox, oy = self._view()
        cw, ch = m.canvas_size
        qp.save()
        qp.translate(ox, oy)
        qp.scale(s, s)
        qp.fillRect(QRectF(0, 0, cw, ch), QColor(255, 255, 255))
        self._paint_background(qp, cw, ch)
        if self._underlay is not None:
            # the earlier page in its own canvas's fit: both pages show where they were drawn
            qp.restore()
            qp.save()
            us, uox, uoy = self._view(self._underlay.canvas_size)
            qp.translate(uox, uoy)
            qp.scale(us, us)
            self._paint_underlay(qp, self._underlay)
            qp.restore()
            qp.save()
            qp.translate(ox, oy)
            qp.scale(s, s)
        for i, stroke in enumerate(m.body):
            if stroke is not None:
                self._paint_ink(qp, stroke.points, SLOT_COLOURS[i], faded=m.selected == i)
        pose = m.pose
        for k, curve in enumerate(m.curves):
            self._paint_curve(qp, k, curve, pose, faded=m.selected == N_BODY + k)
        if pose:  # the skeleton overlays all ink
            self._paint_skeleton(qp, pose)
        wet = m.wet_points
        if len(wet):
            slot = m.next_slot
            colour = (
                ink_colour(m, slot) if slot is not None and slot < N_BODY + len(m.curves)
                else CURVE_COLOURS.get(m.curve_mode or "", QColor(90, 90, 90))
            )
            self._paint_ink(qp, wet, colour)
        qp.restore()
        self._paint_legend(qp)
        self.guide.paint(qp)
        qp.end()

    def _paint_background(self, qp: QPainter, cw: int, ch: int) -> None:
        img = self._background
        if img is None or self._background_opacity <= 0.0:
            return
        k = min(cw / img.width(), ch / img.height())
        w, h = img.width() * k, img.height() * k
        qp.setOpacity(self._background_opacity)
        qp.drawImage(QRectF((cw - w) / 2.0, (ch - h) / 2.0, w, h), img)
        qp.setOpacity(1.0)

    def _paint_underlay(self, qp: QPainter, under: SketchModel) -> None:
        for stroke in under.strokes:
            self._paint_ink(qp, stroke.points, UNDERLAY_COLOUR)
        pose = under.pose
        if pose:
            pen = QPen(UNDERLAY_BONE, 1.5)
            pen.setCapStyle(Qt.PenCapStyle.RoundCap)
            qp.setPen(pen)
            for a, b in bones_of(pose):
                qp.drawLine(QPointF(*pose[a]), QPointF(*pose[b]))
            qp.setBrush(Qt.BrushStyle.NoBrush)
            for x, y in pose.values():
                qp.drawEllipse(QPointF(x, y), JOINT_RADIUS - 1, JOINT_RADIUS - 1)

    @staticmethod
    def _paint_ink(qp: QPainter, pts: np.ndarray, colour: QColor, faded: bool = False) -> None:
        c = QColor(colour)
        if faded:  # selected for redraw: shown ghosted until it is replaced
            c.setAlpha(70)
        widths = ink_width(pts[:, 3])
        pen = QPen(c)
        pen.setCapStyle(Qt.PenCapStyle.RoundCap)
        pen.setJoinStyle(Qt.PenJoinStyle.RoundJoin)
        if len(pts) == 1:
            qp.setPen(Qt.PenStyle.NoPen)
            qp.setBrush(c)
            r = widths[0] / 2.0
            qp.drawEllipse(QPointF(pts[0, 0], pts[0, 1]), r, r)
            return
        # one segment per sample pair, its width from the pair's mean pressure
        for i in range(len(pts) - 1):
            pen.setWidthF(float((widths[i] + widths[i + 1]) / 2.0))
            qp.setPen(pen)
            qp.drawLine(QPointF(pts[i, 0], pts[i, 1]), QPointF(pts[i + 1, 0], pts[i + 1, 1]))

    def _paint_curve(self, qp: QPainter, k: int, curve: Stroke, pose, faded: bool) -> None:
        colour = QColor(CURVE_COLOURS[curve.role])
        self._paint_ink(qp, curve.points, colour, faded)
        xy = curve.xy
        if len(xy) >= 2 and curve.role == "motion":  # arrow head: the direction of travel
            tip = xy[-1]
            back = xy[max(0, len(xy) - 6)]
            d = tip - back
            n = float(np.hypot(*d))
            if n > 1e-6:
                d /= n
                side = np.array([-d[1], d[0]])
                a = tip - 14 * d + 7 * side
                b = tip - 14 * d - 7 * side
                qp.setPen(Qt.PenStyle.NoPen)
                qp.setBrush(colour)
                qp.drawPolygon(QPolygonF([QPointF(*tip), QPointF(*a), QPointF(*b)]))
        joint = self._model.curve_joint(k)
        if joint is not None and pose and joint in pose:
            cx, cy = curve.bbox_centre
            jx, jy = pose[joint]
            ring = JOINT_RADIUS + 4
            qp.setPen(QPen(colour, 1.5, Qt.PenStyle.DashLine))
            qp.setBrush(Qt.BrushStyle.NoBrush)
            d = np.hypot(jx - cx, jy - cy)
            if d > ring:  # the link ends at the ring around the joint
                k = (d - ring) / d
                qp.drawLine(QPointF(cx, cy), QPointF(cx + (jx - cx) * k, cy + (jy - cy) * k))
            qp.setPen(QPen(colour, 3.0))  # the marker: a solid ring in the curve's colour
            qp.drawEllipse(QPointF(jx, jy), ring, ring)
            label = joint + (" (auto)" if curve.joint is None else "")
            font = QFont(self.font().family(), 9)
            font.setBold(True)
            path = QPainterPath()
            path.addText(QPointF(jx + ring + 4, jy - ring + 2), font, label)
            qp.setPen(QPen(QColor(255, 255, 255, 230), 3.5))  # a halo: readable over ink
            qp.drawPath(path)
            qp.setPen(Qt.PenStyle.NoPen)
            qp.setBrush(colour.darker(115))
            qp.drawPath(path)

    @staticmethod
    def _paint_skeleton(qp: QPainter, pose: dict) -> None:
        pen = QPen(BONE_COLOUR, 2.0)
        pen.setCapStyle(Qt.PenCapStyle.RoundCap)
        qp.setPen(pen)
        for a, b in bones_of(pose):
            qp.drawLine(QPointF(*pose[a]), QPointF(*pose[b]))
        qp.setPen(QPen(JOINT_OUTLINE, 1.5))
        qp.setBrush(QBrush(JOINT_COLOUR))
        for x, y in pose.values():
            qp.drawEllipse(QPointF(x, y), JOINT_RADIUS, JOINT_RADIUS)

    def _paint_legend(self, qp: QPainter) -> None:
        """The prompt (top left, over everything) and a narrow legend of the stroke colours."""
        m = self._model
        qp.setOpacity(1.0)
        big = QFont(self.font().family(), 13)
        big.setBold(True)
        small = QFont(self.font().family(), 9)
        rows = [(SLOT_COLOURS[i], f"{i + 1}  {SLOT_LABELS[i]}", m.body[i] is not None, m.next_slot == i)
                for i in range(N_BODY)]
        rows += [(CURVE_COLOURS[r], f"{r[0].upper()}  {r} curve", any(c.role == r for c in m.curves),
                  m.curve_mode == r and m.selected is None) for r in ("motion", "rotation")]
        slot = m.next_slot
        colour = QColor(40, 40, 40)
        if slot is not None:
            colour = ink_colour(m, slot) if slot < N_BODY + len(m.curves) else CURVE_COLOURS[m.curve_mode]
        qp.setFont(big)
        fm_big = qp.fontMetrics()
        base = QPointF(14, 10 + fm_big.ascent())
        path = QPainterPath()
        path.addText(base, big, m.prompt)
        # a white halo keeps the prompt readable over ink and background images
        qp.setPen(QPen(QColor(255, 255, 255, 230), 4.0))
        qp.setBrush(Qt.BrushStyle.NoBrush)
        qp.drawPath(path)
        qp.setPen(colour.darker(140))
        qp.drawText(base, m.prompt)
        qp.setFont(small)
        fm = qp.fontMetrics()
        line = fm.height() + 3
        top = 10 + fm_big.height() + 8
        width = max(fm.horizontalAdvance(r[1] + "  <") for r in rows) + 44
        qp.setPen(Qt.PenStyle.NoPen)
        qp.setBrush(QColor(255, 255, 255, 190))
        qp.drawRoundedRect(QRectF(8, top - 4, width, line * len(rows) + 8), 5, 5)
        y = top
        for c, label, done, current in rows:
            qp.setPen(Qt.PenStyle.NoPen)
            qp.setBrush(c if done else QColor(c.red(), c.green(), c.blue(), 60))
            qp.drawRect(QRectF(16, y + 2, 18, line - 7))
            f = QFont(small)
            f.setBold(current)
            qp.setFont(f)
            qp.setPen(QColor(20, 20, 20) if done or current else QColor(110, 110, 110))
            qp.drawText(QPointF(42, y + fm.ascent()), label + ("  <" if current else ""))
            y += line
        err = m.pose_error
        if err:
            qp.setFont(small)
            qp.setPen(QColor(190, 0, 0))
            qp.drawText(QRectF(10, self.height() - fm.height() * 3 - 8, self.width() - 20, fm.height() * 3),
                        Qt.TextFlag.TextWordWrap, err)


class BackgroundOpacitySlider(QWidget):
    """A small labelled slider (0..100 %) driving :meth:`SketchCanvas.set_background_opacity`."""

    def __init__(self, canvas: SketchCanvas, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._canvas = canvas
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setRange(0, 100)
        self.slider.setValue(round(canvas.background_opacity() * 100))
        self.label = QLabel()
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(QLabel("Reference"))
        lay.addWidget(self.slider, 1)
        lay.addWidget(self.label)
        self.slider.valueChanged.connect(self._changed)
        self._changed(self.slider.value())

    def _changed(self, value: int) -> None:
        self.label.setText(f"{value:3d} %")
        self._canvas.set_background_opacity(value / 100.0)
