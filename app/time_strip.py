"""The time strip under the canvas: one marker per key pose, dragged to retime it.

A multi-pose query holds the poses at their times (:class:`~sketchanim.app.models.keypose_model.
KeyPoseSet`). The strip shows them on a seconds axis: "pose 1" at 0 and "pose 2 at +1.5 s" and
so on. Clicking a marker makes its page the one drawn on; dragging a later marker retimes it
(snapped to :data:`SNAP_S`, kept between its neighbours by the set); "+ pose" adds a page after
the last one, "- pose" (or Delete on the strip) removes the current one (the first is cleared).

:func:`follow_pages` keeps a :class:`~sketchanim.app.canvas.SketchCanvas` on the current page
with the page before it as the faint underlay.
"""

from __future__ import annotations

from PyQt6.QtCore import QPointF, QRectF, QSize, Qt, pyqtSignal
from PyQt6.QtGui import QColor, QKeyEvent, QMouseEvent, QPainter, QPen, QPolygonF
from PyQt6.QtWidgets import QHBoxLayout, QPushButton, QSizePolicy, QWidget

from sketchanim.app.models.keypose_model import MAX_POSES, KeyPoseSet

SNAP_S = 0.05  # a dragged marker lands on twentieths of a second (labels stay short)
MIN_SPAN_S = 3.0  # the axis shows at least this many seconds
MARGIN_S = 1.0  # and this much after the last pose
PAD = 10  # pixels left and right of the axis
TRACK_COLOUR = QColor(120, 120, 120)
MARKER_COLOUR = QColor(30, 70, 200)
CURRENT_COLOUR = QColor(240, 115, 0)


def pose_label(i: int, times) -> str:
    """``"pose 1"``, ``"pose 2 at +1.5 s"``: the marker's text (seconds after pose 1)."""
    if i == 0:
        return "pose 1"
    return f"pose {i + 1} at +{round(times[i] - times[0], 2):g} s"


class TimeTrack(QWidget):
    """The axis with the markers (the part of :class:`TimeStrip` that takes the mouse).

    Signals
    -------
    dragged(int, float)
        A marker was dragged to a time (seconds), after the set was told.
    """

    dragged = pyqtSignal(int, float)

    def __init__(self, keyposes: KeyPoseSet, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.keyposes = keyposes
        self._drag: int | None = None
        self._drag_span: float | None = None  # the axis is frozen while dragging (no run-away)
        self._grab_dx = 0.0
        self.setMinimumHeight(44)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
        self.setFocusPolicy(Qt.FocusPolicy.ClickFocus)
        self.setMouseTracking(False)

    def sizeHint(self) -> QSize:
        return QSize(500, 44)

    # -- geometry -------------------------------------------------------------------------------

    def span(self) -> float:
        """Seconds from the left end of the axis to the right end."""
        if self._drag_span is not None:
            return self._drag_span
        return max(MIN_SPAN_S, self.keyposes.times[-1] + MARGIN_S)

    def x_of(self, t: float) -> float:
        """Widget x (pixels) of ``t`` seconds."""
        return PAD + (self.width() - 2 * PAD) * float(t) / self.span()

    def t_of(self, x: float) -> float:
        return (float(x) - PAD) / max(self.width() - 2 * PAD, 1) * self.span()

    def axis_y(self) -> float:
        return self.height() / 2.0

    def marker_x(self, i: int) -> float:
        return self.x_of(self.keyposes.times[i])

    def label_rects(self) -> list[QRectF]:
        """Where each marker's label is drawn: above the axis, or below it when it would run
        into the label before."""
        fm = self.fontMetrics()
        h = fm.height() + 2
        times = self.keyposes.times
        rects: list[QRectF] = []
        for i in range(len(times)):
            w = fm.horizontalAdvance(pose_label(i, times)) + 10
            x = min(max(self.marker_x(i) - w / 2.0, 1.0), max(self.width() - w - 1.0, 1.0))
            above = QRectF(x, self.axis_y() - 6 - h, w, h)
            below = QRectF(x, self.axis_y() + 6, w, h)
            prev_row = rects[-1] if rects else None
            if prev_row is not None and prev_row.intersects(above):
                rects.append(below)
            else:
                rects.append(above)
        return rects

    def marker_at(self, x: float, y: float) -> int | None:
        """The marker under ``(x, y)``: on its label, or within 8 pixels of its tick (the latest
        marker first, so a crowded one can still be picked up)."""
        rects = self.label_rects()
        for i in reversed(range(len(rects))):
            if rects[i].contains(QPointF(x, y)):
                return i
        best, best_d = None, 8.0
        for i in range(len(self.keyposes.times)):
            d = abs(self.marker_x(i) - x)
            if d <= best_d:
                best, best_d = i, d
        return best

    # -- input ----------------------------------------------------------------------------------

    def mousePressEvent(self, event: QMouseEvent) -> None:
        if event.button() != Qt.MouseButton.LeftButton:
            return
        pos = event.position()
        i = self.marker_at(pos.x(), pos.y())
        if i is None:
            return
        event.accept()
        self.keyposes.select(i)
        if i > 0:
            self._drag = i
            self._drag_span = self.span()
            self._grab_dx = pos.x() - self.marker_x(i)

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        if self._drag is None:
            return
        t = round(self.t_of(event.position().x() - self._grab_dx) / SNAP_S) * SNAP_S
        self.keyposes.set_time(self._drag, t)
        self.dragged.emit(self._drag, self.keyposes.times[self._drag])

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        if self._drag is not None:
            self.mouseMoveEvent(event)
            self._drag = None
            self._drag_span = None
            self.update()

    def keyPressEvent(self, event: QKeyEvent) -> None:
        if event.key() in (Qt.Key.Key_Delete, Qt.Key.Key_Backspace):
            self.keyposes.remove_pose(self.keyposes.current)
            event.accept()
        elif event.key() in (Qt.Key.Key_Left, Qt.Key.Key_Right):
            step = -1 if event.key() == Qt.Key.Key_Left else 1
            self.keyposes.select(min(max(self.keyposes.current + step, 0), len(self.keyposes) - 1))
            event.accept()
        else:
            super().keyPressEvent(event)

    # -- painting -------------------------------------------------------------------------------

    def paintEvent(self, event) -> None:
        qp = QPainter(self)
        qp.setRenderHint(QPainter.RenderHint.Antialiasing)
        qp.fillRect(self.rect(), QColor(245, 245, 240))
        y = self.axis_y()
        qp.setPen(QPen(TRACK_COLOUR, 2))
        qp.drawLine(QPointF(PAD, y), QPointF(self.width() - PAD, y))
        qp.setPen(QPen(TRACK_COLOUR, 1))
        for s in range(int(self.span()) + 1):  # a tick every second
            x = self.x_of(s)
            qp.drawLine(QPointF(x, y - 3), QPointF(x, y + 3))
        times = self.keyposes.times
        rects = self.label_rects()
        for i, r in enumerate(rects):
            current = i == self.keyposes.current
            colour = CURRENT_COLOUR if current else MARKER_COLOUR
            x = self.marker_x(i)
            qp.setPen(Qt.PenStyle.NoPen)
            qp.setBrush(colour)
            qp.drawPolygon(QPolygonF([QPointF(x, y - 6), QPointF(x + 6, y), QPointF(x, y + 6), QPointF(x - 6, y)]))
            qp.setBrush(QColor(255, 255, 255) if not current else QColor(255, 236, 214))
            qp.setPen(QPen(colour, 2 if current else 1))
            qp.drawRoundedRect(r, 4, 4)
            qp.setPen(QColor(20, 20, 20))
            qp.drawText(r, Qt.AlignmentFlag.AlignCenter, pose_label(i, times))
        qp.end()


class TimeStrip(QWidget):
    """The key poses' time strip: the :class:`TimeTrack` and the "+ pose" / "- pose" buttons.

    Parameters
    ----------
    keyposes : KeyPoseSet
        The poses shown; the strip repaints on its ``changed`` / ``current_changed``.
    """

    def __init__(self, keyposes: KeyPoseSet, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.keyposes = keyposes
        self.track = TimeTrack(keyposes, self)
        self.add_button = QPushButton("+ pose", self)
        self.add_button.setToolTip("Sketch another key pose 1.5 s after the last one")
        self.add_button.clicked.connect(self._add_pose)
        self.remove_button = QPushButton("- pose", self)
        self.remove_button.setToolTip("Remove the current key pose (the first one is cleared)")
        self.remove_button.clicked.connect(lambda: self.keyposes.remove_pose(self.keyposes.current))
        self.track.setToolTip("Key poses: click one to sketch it, drag a later one to retime it")
        lay = QHBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.track, 1)
        lay.addWidget(self.add_button)
        lay.addWidget(self.remove_button)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
        keyposes.changed.connect(self._refresh)
        keyposes.current_changed.connect(self._refresh)
        self._refresh()

    def _add_pose(self) -> None:
        self.keyposes.add_pose()

    def _refresh(self, *_) -> None:
        try:
            self.remove_button.setEnabled(len(self.keyposes) > 1 or not self.keyposes.pages[0].is_empty())
            full = len(self.keyposes) >= MAX_POSES
            self.add_button.setEnabled(not full)
            self.add_button.setToolTip(f"A query holds at most {MAX_POSES} key poses" if full
                                       else "Sketch another key pose 1.5 s after the last one")
            self.track.update()
        except RuntimeError:  # the widget is gone but the set outlived it
            pass


def follow_pages(canvas, keyposes: KeyPoseSet) -> None:
    """Keep ``canvas`` (a :class:`~sketchanim.app.canvas.SketchCanvas`) on the current page of
    ``keyposes``, with the page before it as the faint underlay (none for the first page)."""

    def sync(*_) -> None:
        i = keyposes.current
        try:
            if canvas.model is not keyposes.current_model:
                canvas.set_model(keyposes.current_model)
            under = keyposes.pages[i - 1] if i > 0 else None
            if canvas.underlay() is not under:
                canvas.set_underlay(under)
        except RuntimeError:  # the canvas is gone
            pass

    keyposes.current_changed.connect(sync)
    keyposes.changed.connect(sync)
    sync()
