"""A Qt label that shows a rendered image and turns drags into orbit and the wheel into zoom.

The 3D views render off screen (:mod:`sketchanim.app.views3d`) and show the image in a
:class:`SceneLabel`; :func:`to_qimage` wraps a rendered ``[H, W, 3]`` array for Qt.
"""

from __future__ import annotations

import numpy as np
from PyQt6.QtCore import QPointF, Qt, pyqtSignal
from PyQt6.QtGui import QImage, QMouseEvent, QPixmap, QWheelEvent
from PyQt6.QtWidgets import QLabel, QSizePolicy, QWidget


def to_qimage(rgb: np.ndarray) -> QImage:
    """An owned QImage of an ``[H, W, 3]`` uint8 array."""
    a = np.ascontiguousarray(rgb[..., :3], dtype=np.uint8)
    h, w = a.shape[:2]
    return QImage(a.data, w, h, 3 * w, QImage.Format.Format_RGB888).copy()


class SceneLabel(QLabel):
    """A label showing a rendered image that turns mouse drags into orbit and wheel into zoom.

    Signals
    -------
    orbit(float, float)
        Degrees of azimuth and elevation to turn by (a drag; 0.5 deg per pixel).
    zoom(float)
        Factor to zoom by (a wheel step: 1.15 in, 1 / 1.15 out).
    clicked()
        A press without a drag.
    clicked_at(float, float)
        The same click in pixels of the image shown (x right, y down; what :meth:`set_image`
        was given, whatever the label scaled it to).
    double_clicked()
    resized(int, int)
        The label's new content size (views that render at the label's size follow it).
    """

    orbit = pyqtSignal(float, float)
    zoom = pyqtSignal(float)
    resized = pyqtSignal(int, int)
    clicked = pyqtSignal()
    clicked_at = pyqtSignal(float, float)
    double_clicked = pyqtSignal()

    DEG_PER_PX = 0.5

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._last: QPointF | None = None
        self._moved = False
        self._image_size: tuple[int, int] | None = None  # (w, h) given to set_image
        self._shown_size: tuple[int, int] | None = None  # (w, h) of the pixmap shown
        self.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Ignored)
        self.setMouseTracking(False)

    def set_image(self, rgb: np.ndarray) -> None:
        """Show an ``[H, W, 3]`` image, scaled down (aspect kept) when the label is smaller."""
        pm = QPixmap.fromImage(to_qimage(rgb))
        self._image_size = (pm.width(), pm.height())
        size = self.contentsRect().size()
        if size.width() > 0 and size.height() > 0 and (pm.width() > size.width() or pm.height() > size.height()):
            pm = pm.scaled(size, Qt.AspectRatioMode.KeepAspectRatio, Qt.TransformationMode.SmoothTransformation)
        self._shown_size = (pm.width(), pm.height())
        self.setPixmap(pm)

    def to_image(self, pos: QPointF) -> tuple[float, float] | None:
        """Pixels of the image shown at widget position ``pos`` (the pixmap is centred and may be
        scaled down); None when nothing is shown."""
        if self._image_size is None or self._shown_size is None or not self._shown_size[0]:
            return None
        r = self.contentsRect()
        sw, sh = self._shown_size
        x0, y0 = r.x() + (r.width() - sw) / 2.0, r.y() + (r.height() - sh) / 2.0
        k = self._image_size[0] / sw
        return (pos.x() - x0) * k, (pos.y() - y0) * k

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        r = self.contentsRect()
        self.resized.emit(r.width(), r.height())

    def mousePressEvent(self, event: QMouseEvent) -> None:
        if event.button() == Qt.MouseButton.LeftButton:
            self._last = event.position()
            self._moved = False
        super().mousePressEvent(event)

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        if self._last is not None:
            d = event.position() - self._last
            if abs(d.x()) + abs(d.y()) > 0:
                self._moved = True
                self._last = event.position()
                self.orbit.emit(-d.x() * self.DEG_PER_PX, d.y() * self.DEG_PER_PX)
        super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        if self._last is not None and not self._moved:
            self.clicked.emit()
            xy = self.to_image(event.position())
            if xy is not None:
                self.clicked_at.emit(float(xy[0]), float(xy[1]))
        self._last = None
        super().mouseReleaseEvent(event)

    def mouseDoubleClickEvent(self, event: QMouseEvent) -> None:
        self.double_clicked.emit()
        super().mouseDoubleClickEvent(event)

    def wheelEvent(self, event: QWheelEvent) -> None:
        steps = event.angleDelta().y() / 120.0
        if steps:
            self.zoom.emit(1.15 ** steps)
        event.accept()
