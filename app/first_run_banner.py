"""First-run help: the welcome strip over the bundled starter library, and the canvas's guide.

:class:`FirstRunBanner` is the strip shown on the first start. :class:`CanvasGuide` is the short
guide on the empty sketch canvas (how to draw the six strokes, what M and R do, that which arm
is the left one does not matter): the canvas paints its text (:meth:`CanvasGuide.paint`, so a
pen stroke drawn over it reaches the canvas) and the guide widget itself is the strip of its two
buttons under that text. It shows on an empty canvas until the first stroke, on every start,
until "Don't show again" (kept in :class:`QSettings` under :data:`GUIDE_DISMISSED_KEY`).
"""

from __future__ import annotations

from PyQt6.QtCore import QRectF, QSettings, Qt
from PyQt6.QtGui import QColor, QFont, QFontMetricsF, QPainter, QPen
from PyQt6.QtWidgets import QFrame, QHBoxLayout, QLabel, QPushButton, QWidget

__all__ = ["CanvasGuide", "FirstRunBanner", "GUIDE_DISMISSED_KEY", "GUIDE_LINES", "GUIDE_TITLE"]

GUIDE_DISMISSED_KEY = "canvas/guide_dismissed"  # QSettings: true once "Don't show again" was pressed
GUIDE_TITLE = "Sketch a pose in six strokes"
#: The guide's lines (each a paragraph of the painted box).
GUIDE_LINES: tuple[str, ...] = (
    "In this order: spine \u2192 head \u2192 arm \u2192 arm \u2192 leg \u2192 leg",
    "Draw each stroke in either direction (from the body out or towards it).",
    "Which arm (or leg) is the left one does not matter: both ways round are searched.",
    "Results appear after every stroke. Keys 1\u20136 redraw a stroke; Ctrl+Z undoes.",
    "M, then draw near a joint: a motion curve, the path that joint travels.",
    "R, then draw a loop near a joint: a rotation curve, how its bone turns.",
)
GUIDE_WIDTH = 430.0  # the painted box's width in pixels (less on a narrow canvas)


class FirstRunBanner(QFrame):
    """A yellow strip: what the starter library is, and buttons to import or download motion.

    Parameters
    ----------
    n_clips : int
        Motions in the starter library (named in the text).

    Attributes
    ----------
    import_button, download_button : QPushButton
        Connected by the window; "Dismiss" hides the strip.
    """

    def __init__(self, n_clips: int, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("first_run_banner")
        self.setStyleSheet("#first_run_banner { background: #fff4d6; border-bottom: 1px solid #d9b860; }")
        text = QLabel("Welcome to sketchanim. You are sketching against the bundled starter library "
                      f"({n_clips} short keyframed motions). Import your own motion capture "
                      "(BVH, ASF/AMC) or download the CMU collection for real results.", self)
        text.setWordWrap(True)
        self.import_button = QPushButton("Import folder...", self)
        self.download_button = QPushButton("Download CMU collection", self)
        close = QPushButton("Dismiss", self)
        close.clicked.connect(self.hide)
        lay = QHBoxLayout(self)
        lay.addWidget(text, 1)
        for b in (self.import_button, self.download_button, close):
            lay.addWidget(b)


class CanvasGuide(QWidget):
    """The first-run guide of a sketch canvas: its buttons as a widget, its text painted.

    Parameters
    ----------
    settings : QSettings or None
        Where "Don't show again" is kept (:data:`GUIDE_DISMISSED_KEY`); None: nowhere, and the
        guide is never shown (a canvas outside the window).
    parent : QWidget
        The canvas; it calls :meth:`place` when resized and :meth:`paint` when it paints.

    Attributes
    ----------
    hide_button, never_button : QPushButton
        "Hide" (until the next start) and "Don't show again".
    box : QRectF
        Where the text is painted (widget pixels of the parent), set by :meth:`place`.
    """

    def __init__(self, settings: QSettings | None, parent: QWidget) -> None:
        super().__init__(parent)
        self.setObjectName("canvas_guide")
        self.settings = settings
        self._hidden = settings is None
        self.box = QRectF()
        self.hide_button = QPushButton("Hide", self)
        self.never_button = QPushButton("Don't show again", self)
        self.hide_button.setToolTip("Hide the guide until the next start")
        self.never_button.setToolTip("Never show this guide again (Help has the drawing guide)")
        self.hide_button.clicked.connect(self.hide_for_now)
        self.never_button.clicked.connect(self.dismiss)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addStretch(1)
        lay.addWidget(self.hide_button)
        lay.addWidget(self.never_button)
        self.setVisible(False)

    @property
    def dismissed(self) -> bool:
        """Whether "Don't show again" was pressed (on any start)."""
        if self.settings is None:
            return False
        v = self.settings.value(GUIDE_DISMISSED_KEY, False)
        return v is True or str(v).lower() in ("true", "1")

    @property
    def wanted(self) -> bool:
        """Whether the guide is to show on an empty canvas: not hidden this run, not dismissed."""
        return not self._hidden and not self.dismissed

    def hide_for_now(self) -> None:
        """Hide the guide until the next start (also after the first stroke)."""
        self._hidden = True
        self.setVisible(False)
        self.parentWidget().update()

    def dismiss(self) -> None:
        """Hide the guide and never show it again (kept in the settings)."""
        if self.settings is not None:
            self.settings.setValue(GUIDE_DISMISSED_KEY, True)
            self.settings.sync()
        self.hide_for_now()

    def sync(self, empty: bool) -> None:
        """Show the guide when it is wanted and the canvas is ``empty``, else hide it."""
        self.setVisible(self.wanted and empty)

    def _fonts(self) -> tuple[QFont, QFont]:
        title = QFont(self.font().family(), 12)
        title.setBold(True)
        return title, QFont(self.font().family(), 10)

    def place(self, width: int, height: int) -> None:
        """Lay the guide out in the lower right of a ``width`` x ``height`` canvas (pixels): the
        text box (:attr:`box`) and, at its foot, the buttons (this widget)."""
        title, body = self._fonts()
        w = min(GUIDE_WIDTH, max(200.0, width - 24.0))
        inner = w - 28.0
        ft, fb = QFontMetricsF(title), QFontMetricsF(body)
        h = 14.0 + ft.height() + 8.0
        for line in GUIDE_LINES:
            r = fb.boundingRect(QRectF(0, 0, inner, 1e4), int(Qt.TextFlag.TextWordWrap), line)
            h += r.height() + 5.0
        bh = max(self.hide_button.sizeHint().height(), self.never_button.sizeHint().height())
        h += bh + 16.0
        x, y = max(8.0, width - w - 12.0), max(8.0, height - h - 12.0)
        self.box = QRectF(x, y, w, h)
        self.setGeometry(int(x + 14), int(y + h - bh - 10), int(w - 28), int(bh))

    def paint(self, qp: QPainter) -> None:
        """Paint the text box (:attr:`box`) with ``qp`` (in the parent's widget pixels)."""
        if not self.isVisible() or self.box.isEmpty():
            return
        title, body = self._fonts()
        qp.save()
        qp.setPen(QPen(QColor(217, 184, 96), 1.5))
        qp.setBrush(QColor(255, 244, 214, 240))
        qp.drawRoundedRect(self.box, 8, 8)
        x, y, inner = self.box.x() + 14.0, self.box.y() + 12.0, self.box.width() - 28.0
        qp.setPen(QColor(60, 45, 10))
        qp.setFont(title)
        r = qp.boundingRect(QRectF(x, y, inner, 1e4), int(Qt.TextFlag.TextWordWrap), GUIDE_TITLE)
        qp.drawText(r, int(Qt.TextFlag.TextWordWrap), GUIDE_TITLE)
        y += r.height() + 8.0
        qp.setFont(body)
        for i, line in enumerate(GUIDE_LINES):
            f = QFont(body)
            f.setBold(i == 0)  # the order of the strokes stands out
            qp.setFont(f)
            r = qp.boundingRect(QRectF(x, y, inner, 1e4), int(Qt.TextFlag.TextWordWrap), line)
            qp.drawText(r, int(Qt.TextFlag.TextWordWrap), line)
            y += r.height() + 5.0
        qp.restore()
