"""The *Interactions* panel: distances between characters over the scene clock, and their contacts.

:class:`InteractionPanel` shows an :class:`~sketchanim.app.models.interaction_model.InteractionModel`:

- a **picker**: character A and its joint (or ``any``: the nearest of its joints at each frame),
  character B and its joint, the contact threshold (centimetres), *Add* / *Remove*;
- the **measurements** list (the defaults, one per pair of characters, until one is added: the
  first *Add* keeps them as stated specs);
- the **plot** (:class:`InteractionPlot`, QPainter) of the measurement selected in the list:
  distance (metres) above, closing speed (m/s, positive while they approach) below, both on the
  scene clock (seconds); contact intervals shaded red, the threshold a dashed line, the playhead
  (:meth:`InteractionPanel.set_time`) a red line; a click on the plot emits
  :attr:`InteractionPanel.time_clicked` with its scene time;
- the **contacts** table of every measurement: scene frames, times, minimum distance and where,
  and the joints nearest there.

The window calls :meth:`InteractionPanel.set_cast` with the composed scene
(:class:`~sketchanim.core.cast.ComposedCast`) whenever it changes and feeds
:attr:`InteractionPanel.contacts_changed` to the timeline's ``set_contacts``.
"""

from __future__ import annotations

import math

import numpy as np
from PyQt6.QtCore import QPointF, QRectF, QSize, Qt, pyqtSignal
from PyQt6.QtGui import QColor, QFont, QPainter, QPainterPath, QPen
from PyQt6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QPushButton,
    QSizePolicy,
    QSplitter,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from sketchanim.app.models.interaction_model import InteractionModel, default_specs
from sketchanim.core.cast import ANY_JOINT, DEFAULT_CONTACT_M, CastError, ComposedCast, Interaction, MeasurementSpec
from sketchanim.core.skeleton import CANONICAL_NAMES

__all__ = ["InteractionPanel", "InteractionPlot", "CONTACT_COLUMNS"]

CONTACT_COLUMNS = ("measurement", "frames", "start s", "end s", "min cm", "at s", "joints")
_DIST = QColor("#1f4e9e")
_SPEED = QColor("#2e8b57")
_CONTACT = QColor(214, 39, 40)


def _nice_step(span: float, n: int = 5) -> float:
    """A 1 / 2 / 5 x 10^k tick step giving about ``n`` ticks over ``span``."""
    raw = max(span, 1e-9) / n
    k = 10.0 ** math.floor(math.log10(raw))
    return next(m * k for m in (1, 2, 5, 10) if m * k >= raw)


class InteractionPlot(QWidget):
    """Distance and closing speed of one :class:`~sketchanim.core.cast.Interaction` over scene time.

    Signals
    -------
    time_clicked(float)
        A click on the plot: the scene time (seconds) under it.
    """

    time_clicked = pyqtSignal(float)

    LEFT, RIGHT, TOP, BOTTOM, GAP = 52, 12, 18, 24, 22

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.interaction: Interaction | None = None
        self.time: float | None = None
        self.setMinimumSize(320, 200)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)

    def sizeHint(self):
        return QSize(560, 260)

    def set_interaction(self, interaction: Interaction | None) -> None:
        self.interaction = interaction
        self.update()

    def set_time(self, t: float | None) -> None:
        self.time = None if t is None else float(t)
        self.update()

    # -- geometry ---------------------------------------------------------------------------------

    def time_range(self) -> tuple[float, float]:
        i = self.interaction
        if i is None or len(i.times) == 0:
            return 0.0, 1.0
        t0, t1 = float(i.times[0]), float(i.times[-1])
        return t0, max(t1, t0 + 1e-3)

    def plot_rects(self) -> tuple[QRectF, QRectF]:
        """``(distance, closing speed)`` plot areas, widget pixels."""
        w, h = self.width(), self.height()
        inner = max(h - self.TOP - self.BOTTOM - self.GAP, 20)
        hd = inner * 0.6
        left, width = self.LEFT, max(w - self.LEFT - self.RIGHT, 10)
        return (QRectF(left, self.TOP, width, hd),
                QRectF(left, self.TOP + hd + self.GAP, width, inner - hd))

    def time_to_x(self, t: float) -> float:
        r = self.plot_rects()[0]
        t0, t1 = self.time_range()
        return r.left() + (t - t0) / (t1 - t0) * r.width()

    def x_to_time(self, x: float) -> float:
        r = self.plot_rects()[0]
        t0, t1 = self.time_range()
        return t0 + (x - r.left()) / max(r.width(), 1.0) * (t1 - t0)

    def mousePressEvent(self, event) -> None:
        if event.button() == Qt.MouseButton.LeftButton and self.interaction is not None:
            t0, t1 = self.time_range()
            self.time_clicked.emit(float(np.clip(self.x_to_time(event.position().x()), t0, t1)))

    # -- painting ---------------------------------------------------------------------------------

    def paintEvent(self, event) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        p.fillRect(self.rect(), QColor("#fbfbf8"))
        font = QFont(p.font())
        font.setPointSizeF(7.5)
        p.setFont(font)
        i = self.interaction
        if i is None:
            p.setPen(QColor("#777"))
            p.drawText(QRectF(self.rect()), Qt.AlignmentFlag.AlignCenter,
                       "Two characters with blocks are needed to measure between them.")
            p.end()
            return
        rd, rs = self.plot_rects()
        d = np.asarray(i.distance, np.float64)
        s = np.asarray(i.closing_speed, np.float64)
        thr = float(i.spec.threshold_m)
        dmax = max(float(np.nanmax(d)) if np.isfinite(d).any() else 1.0, thr) * 1.08
        smax = float(np.nanmax(np.abs(s))) if np.isfinite(s).any() else 1.0
        smax = max(smax, 0.1) * 1.1
        self._axes(p, rd, 0.0, dmax, "distance (m)")
        self._axes(p, rs, -smax, smax, "closing speed (m/s)")
        # contacts shaded over both plots
        shade = QColor(_CONTACT)
        shade.setAlpha(55)
        for c in i.contacts:
            x0, x1 = self.time_to_x(c.start_s), self.time_to_x(c.end_s)
            x0, x1 = (x0, x1) if x1 - x0 >= 2 else ((x0 + x1) / 2 - 1, (x0 + x1) / 2 + 1)
            for r in (rd, rs):
                p.fillRect(QRectF(x0, r.top(), x1 - x0, r.height()), shade)
        # threshold
        y = self._y(rd, thr, 0.0, dmax)
        p.setPen(QPen(_CONTACT, 1.2, Qt.PenStyle.DashLine))
        p.drawLine(QPointF(rd.left(), y), QPointF(rd.right(), y))
        p.setPen(_CONTACT.darker(130))
        p.drawText(QPointF(rd.right() - 120, y - 3), f"threshold {thr * 100:g} cm")
        # zero line of the speed plot
        p.setPen(QPen(QColor("#999"), 1))
        y0 = self._y(rs, 0.0, -smax, smax)
        p.drawLine(QPointF(rs.left(), y0), QPointF(rs.right(), y0))
        self._curve(p, rd, i.times, d, 0.0, dmax, _DIST)
        self._curve(p, rs, i.times, s, -smax, smax, _SPEED)
        if self.time is not None:
            x = self.time_to_x(self.time)
            if rd.left() <= x <= rd.right():
                p.setPen(QPen(QColor("#d62728"), 1.5))
                p.drawLine(QPointF(x, rd.top()), QPointF(x, rs.bottom()))
        p.setPen(QColor("#222"))
        font.setBold(True)
        p.setFont(font)
        p.drawText(QPointF(rd.left(), self.TOP - 5), i.spec.title)
        p.end()

    @staticmethod
    def _y(r: QRectF, v: float, lo: float, hi: float) -> float:
        return r.bottom() - (v - lo) / (hi - lo) * r.height()

    def _axes(self, p: QPainter, r: QRectF, lo: float, hi: float, label: str) -> None:
        p.fillRect(r, QColor("#ffffff"))
        p.setPen(QPen(QColor("#bbb"), 1))
        p.drawRect(r)
        step = _nice_step(hi - lo, 4)
        v = math.ceil(lo / step) * step
        while v <= hi + 1e-9:
            y = self._y(r, v, lo, hi)
            p.setPen(QPen(QColor("#e6e6e0"), 1))
            p.drawLine(QPointF(r.left(), y), QPointF(r.right(), y))
            p.setPen(QColor("#555"))
            p.drawText(QRectF(0, y - 7, r.left() - 4, 14), Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter,
                       f"{v:g}")
            v += step
        t0, t1 = self.time_range()
        ts = _nice_step(t1 - t0, 6)
        t = math.ceil(t0 / ts) * ts
        while t <= t1 + 1e-9:
            x = self.time_to_x(t)
            p.setPen(QPen(QColor("#e6e6e0"), 1))
            p.drawLine(QPointF(x, r.top()), QPointF(x, r.bottom()))
            p.setPen(QColor("#555"))
            p.drawText(QRectF(x - 30, r.bottom() + 1, 60, 12), Qt.AlignmentFlag.AlignHCenter, f"{t:g} s")
            t += ts
        p.setPen(QColor("#333"))
        p.drawText(QPointF(r.left() + 4, r.top() + 11), label)

    def _curve(self, p: QPainter, r: QRectF, t, v, lo: float, hi: float, colour: QColor) -> None:
        path = QPainterPath()
        pen_down = False
        for tk, vk in zip(np.asarray(t, np.float64), v):
            if not np.isfinite(vk):
                pen_down = False
                continue
            pt = QPointF(self.time_to_x(tk), self._y(r, float(np.clip(vk, lo, hi)), lo, hi))
            if pen_down:
                path.lineTo(pt)
            else:
                path.moveTo(pt)
                pen_down = True
        p.setPen(QPen(colour, 1.8))
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.drawPath(path)


class InteractionPanel(QWidget):
    """The *Interactions* dock (see the module docstring).

    Parameters
    ----------
    parent : QWidget, optional
    model : InteractionModel, optional
        A new one when not given.

    Signals
    -------
    specs_changed()
        The stated measurement specs changed (:meth:`specs`).
    contacts_changed(list)
        Every measurement's contact intervals ``[(start_s, end_s), ...]`` (scene seconds).
    time_clicked(float)
        A click on the plot at this scene time (seconds).
    """

    specs_changed = pyqtSignal()
    contacts_changed = pyqtSignal(list)
    time_clicked = pyqtSignal(float)

    def __init__(self, parent: QWidget | None = None, model: InteractionModel | None = None) -> None:
        super().__init__(parent)
        self.model = model if model is not None else InteractionModel()
        self.char_a, self.char_b = QComboBox(self), QComboBox(self)
        self.joint_a, self.joint_b = QComboBox(self), QComboBox(self)
        for c in (self.joint_a, self.joint_b):
            c.addItems([ANY_JOINT, *CANONICAL_NAMES])
        self.threshold = QDoubleSpinBox(self)
        self.threshold.setRange(0.5, 500.0)
        self.threshold.setDecimals(1)
        self.threshold.setSuffix(" cm")
        self.threshold.setValue(DEFAULT_CONTACT_M * 100.0)
        self.threshold.setToolTip("A contact: the distance under this")
        self.add_button = QPushButton("Add", self)
        self.remove_button = QPushButton("Remove", self)
        self.add_button.clicked.connect(self.add_from_picker)
        self.remove_button.clicked.connect(self.remove_current)
        self.measurements = QListWidget(self)
        self.measurements.currentRowChanged.connect(self._show_current)
        self.plot = InteractionPlot(self)
        self.plot.time_clicked.connect(self.time_clicked)
        self.contact_table = QTreeWidget(self)
        self.contact_table.setHeaderLabels(list(CONTACT_COLUMNS))
        self.contact_table.setRootIsDecorated(False)
        self.status = QLabel(self)
        self.status.setWordWrap(True)

        pick = QHBoxLayout()
        for label, w in (("A", self.char_a), (None, self.joint_a), ("B", self.char_b), (None, self.joint_b),
                         ("under", self.threshold)):
            if label:
                pick.addWidget(QLabel(label, self))
            pick.addWidget(w)
        pick.addWidget(self.add_button)
        pick.addWidget(self.remove_button)
        pick.addStretch(1)
        split = QSplitter(Qt.Orientation.Horizontal, self)
        split.addWidget(self.measurements)
        split.addWidget(self.plot)
        split.setStretchFactor(1, 3)
        split.setSizes([260, 640])
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addLayout(pick)
        lay.addWidget(split, 3)
        lay.addWidget(self.contact_table, 1)
        lay.addWidget(self.status)
        self.model.changed.connect(self.refresh)
        self.model.specs_changed.connect(self.specs_changed.emit)
        self.model.contacts_changed.connect(self.contacts_changed.emit)
        self.refresh()

    # -- the window's setters ---------------------------------------------------------------------

    def set_cast(self, cast: ComposedCast | None) -> None:
        """Measure on ``cast`` (the composed scene; None clears)."""
        self.model.set_cast(cast)

    def set_specs(self, specs) -> None:
        """The stated measurement specs (e.g. from the project's ``settings.interactions``)."""
        self.model.set_specs(specs)

    def specs(self) -> tuple[MeasurementSpec, ...]:
        """The stated specs (empty while the defaults are measured)."""
        return self.model.specs

    def interactions(self) -> tuple[Interaction, ...]:
        return self.model.interactions

    def contacts(self) -> list[tuple[float, float]]:
        return self.model.contacts()

    def set_time(self, t: float) -> None:
        """The playhead's scene time (seconds)."""
        self.model.set_time(t)
        self.plot.set_time(t)

    # -- editing ----------------------------------------------------------------------------------

    def picked_spec(self) -> MeasurementSpec:
        """The picker's spec (CastError when it cannot be one)."""
        a, b = self.char_a.currentText(), self.char_b.currentText()
        if not a or not b:
            raise CastError("no characters to measure between")
        return MeasurementSpec(a, self.joint_a.currentText(), b, self.joint_b.currentText(),
                               round(self.threshold.value() / 100.0, 6))

    def add_from_picker(self) -> bool:
        try:
            spec = self.picked_spec()
        except CastError as exc:
            self.status.setText(str(exc))
            return False
        if self.model.using_defaults:
            # the first spec added keeps the defaults that were shown as stated ones
            self.model.set_specs(default_specs(self.model.names))
        i = self.model.add(spec)
        self.measurements.setCurrentRow(self._row_of(self.model.specs[i]))
        return True

    def remove_current(self) -> bool:
        row = self.measurements.currentRow()
        specs = self.model.measured_specs()
        if self.model.using_defaults or not 0 <= row < len(specs):
            return False
        self.model.remove(self.model.specs.index(specs[row]))
        return True

    def _row_of(self, spec: MeasurementSpec) -> int:
        specs = self.model.measured_specs()
        return specs.index(spec) if spec in specs else -1

    # -- display ----------------------------------------------------------------------------------

    def contact_rows(self) -> list[tuple[str, ...]]:
        """The contact table's rows (the texts of :data:`CONTACT_COLUMNS`)."""
        rows = []
        for i in self.model.interactions:
            for c in i.contacts:
                rows.append((i.spec.title, f"{c.first_frame}-{c.last_frame}", f"{c.start_s:.3f}", f"{c.end_s:.3f}",
                             f"{c.min_distance_m * 100:.1f}", f"{i.times[c.min_frame]:.3f}", " - ".join(c.joints)))
        return rows

    def refresh(self) -> None:
        m = self.model
        names = m.names
        for combo, k in ((self.char_a, 0), (self.char_b, 1)):
            cur = combo.currentText()
            combo.blockSignals(True)
            combo.clear()
            combo.addItems(list(names))
            if cur in names:
                combo.setCurrentText(cur)
            elif len(names) > k:
                combo.setCurrentIndex(k)
            combo.blockSignals(False)
        row = self.measurements.currentRow()
        self.measurements.blockSignals(True)
        self.measurements.clear()
        for i in m.interactions:
            n = len(i.contacts)
            md = i.min_distance_m
            tag = " (default)" if m.using_defaults else ""
            dist = f"min {md * 100:.1f} cm" if math.isfinite(md) else "never together"
            self.measurements.addItem(f"{i.spec.title}{tag}: {dist}, {n} contact{'s' if n != 1 else ''}")
        for s, why in m.skipped:
            self.measurements.addItem(f"{s.title}: not measured ({why})")
        self.measurements.blockSignals(False)
        n = len(m.interactions)
        self.measurements.setCurrentRow(min(max(row, 0), n - 1) if n else -1)
        self._show_current(self.measurements.currentRow())
        self.contact_table.clear()
        for r in self.contact_rows():
            self.contact_table.addTopLevelItem(QTreeWidgetItem(list(r)))
        for k in range(len(CONTACT_COLUMNS)):
            self.contact_table.resizeColumnToContents(k)
        self.add_button.setEnabled(len(names) >= 1)
        self.remove_button.setEnabled(not m.using_defaults and n > 0)
        if m.cast is None or len(names) < 2:
            self.status.setText("Measurements need two characters with blocks in the scene.")
        else:
            total = sum(len(i.contacts) for i in m.interactions)
            self.status.setText(f"{n} measurement{'s' if n != 1 else ''} over {m.cast.n_frames} scene frames at "
                                f"{m.cast.fps:g} fps; {total} contact interval{'s' if total != 1 else ''}")

    def _show_current(self, row: int) -> None:
        ints = self.model.interactions
        self.plot.set_interaction(ints[row] if 0 <= row < len(ints) else None)
