"""Painting of the timeline editor: ruler, blocks, joins, provenance strip, synthesis marks.

:class:`TimelinePainting` is the ``paintEvent`` half of
:class:`~sketchanim.app.timeline_view.TimelineView` (a mixin: it reads the view's geometry,
``shown`` timeline, ``composed`` and ``selected``); the colours of the provenance kinds
(:data:`KIND_COLOURS`) and the block labels (:func:`block_label`) are shared with the panel.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PyQt6.QtCore import QPointF, QRectF, Qt
from PyQt6.QtGui import QBrush, QColor, QFont, QPainter, QPainterPath, QPen, QPolygonF

from sketchanim.core.compose import KINDS
from sketchanim.core.timeline import Block, Timeline

KIND_COLOURS = {
    "retrieved": QColor("#7f93b8"),
    "blend": QColor("#f08a24"),
    "interpolated": QColor("#9b59b6"),
    "resampled": QColor("#3fa34d"),
}
_KIND_QCOLOURS = [KIND_COLOURS[k] for k in KINDS]
_BLOCK_HUES = (210, 150, 30, 280, 0, 60, 190, 330)


def block_label(block: Block) -> str:
    """``name  from-to`` plus ``x1.50`` when resampled and the turn when set."""
    name = Path(str(block.source or f"clip {block.clip_id}").replace("\\", "/")).stem
    s = f"{name}  {block.from_frame}-{block.to_frame}"
    if block.duration is not None and abs(block.speed - 1.0) > 1e-6:
        s += f"  x{block.speed:.2f}"
    if block.yaw_deg:
        s += f"  {block.yaw_deg:+.0f}\N{DEGREE SIGN}"
    return s


class TimelinePainting:
    """The painting methods of :class:`~sketchanim.app.timeline_view.TimelineView`."""

    def _paint_synthesis_marks(self, p: QPainter, tl: Timeline, h: int) -> None:
        red = QColor("#d00000")
        for kind, t0, t1 in self.synthesis_marks(tl):
            x0, x1 = self.time_to_x(t0), self.time_to_x(t1)
            p.setPen(QPen(red, 3))
            for x in {x0, x1}:
                p.drawLine(QPointF(x, self.RULER_H), QPointF(x, h))
            p.setPen(Qt.PenStyle.NoPen)
            p.setBrush(red)
            xm = (x0 + x1) / 2
            p.drawPolygon(QPolygonF([QPointF(xm - 7, self.RULER_H), QPointF(xm + 7, self.RULER_H),
                                     QPointF(xm, self.RULER_H + 11)]))
            p.setPen(red)
            p.drawText(QRectF(xm - 60, h - 16, 120, 14), Qt.AlignmentFlag.AlignCenter, f"needs synthesis: {kind}")

    def paintEvent(self, event) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        w, h = self.width(), self.height()
        p.fillRect(0, 0, w, h, QColor("#f6f6f2"))
        tl = self.shown
        self._paint_ruler(p, w)
        self._paint_cast_tracks(p, w)
        for lane in (0, 1):
            p.fillRect(QRectF(0, self.lane_y(lane), w, self.LANE_H), QColor("#ecece6"))
        if len(tl):
            lay = tl.layout()
            for j in lay.joins:
                self._paint_join(p, tl, j)
            lanes = self.lanes(tl)
            for i in sorted(range(len(tl)), key=lambda k: (k == self.selected, lanes[k])):
                self._paint_block(p, tl, i)
            for j in lay.joins:
                if j.kind in ("overlap", "nested"):
                    self._paint_blend_over(p, tl, j)
        else:
            p.setPen(QColor("#777"))
            p.drawText(QRectF(0, self.lane_y(0), w, 2 * self.LANE_H + self.LANE_GAP),
                       Qt.AlignmentFlag.AlignCenter,
                       "Choose a result (Enter) to add it here; drag blocks to move, their edges to trim, "
                       "Alt+drag the right edge to stretch.")
        self._paint_strip(p, w)
        self._paint_contacts(p, h)
        if len(tl) and (tl.retrieved_only or self.mark_synthesis):
            self._paint_synthesis_marks(p, tl, h)
        if tl.retrieved_only:
            p.setPen(QColor("#a33"))
            p.drawText(QRectF(w - 160, 2, 150, self.RULER_H - 4), Qt.AlignmentFlag.AlignRight, "retrieved frames only")
        self._paint_cast_headers(p)
        x = self.frame_to_x(self.playhead)
        if x is not None and self._preview is None and (not self.several or x >= self.x0() - self.MARGIN):
            p.setPen(QPen(QColor("#d62728"), 2))
            p.drawLine(QPointF(x, 0), QPointF(x, h))
            p.setBrush(QColor("#d62728"))
            p.drawPolygon(QPolygonF([QPointF(x - 6, 0), QPointF(x + 6, 0), QPointF(x, 9)]))
        if self.hasFocus():
            p.setPen(QPen(QColor("#4a7bd0"), 1))
            p.setBrush(Qt.BrushStyle.NoBrush)
            p.drawRect(0, 0, w - 1, h - 1)
        p.end()

    def _paint_ruler(self, p: QPainter, w: int) -> None:
        p.fillRect(QRectF(0, 0, w, self.RULER_H), QColor("#dcdcd4"))
        step = next(s for s in (0.1, 0.25, 0.5, 1, 2, 5, 10, 30, 60, 1e9) if s * self.px_per_s >= 60)
        minor = step / 5
        k = math.floor(self.x_to_time(0) / minor)
        t_end = self.x_to_time(w)
        font = QFont(p.font())
        font.setPointSizeF(7.5)
        p.setFont(font)
        # ticks at whole multiples of the minor step (a running sum labels 0 as -1.4e-16)
        while k * minor <= t_end:
            t = round(k * minor, 9)
            x = self.time_to_x(t)
            major = abs(t / step - round(t / step)) < 1e-6
            p.setPen(QColor("#555" if major else "#999"))
            p.drawLine(QPointF(x, self.RULER_H - (9 if major else 4)), QPointF(x, self.RULER_H))
            if major:
                p.drawText(QPointF(x + 2, 10), f"{t:g} s")
            k += 1

    def _colour(self, b: Block) -> QColor:
        hue = _BLOCK_HUES[(b.clip_id if b.clip_id is not None else hash(b.source)) % len(_BLOCK_HUES)]
        return QColor.fromHsv(hue, 70, 235)

    def _paint_block(self, p: QPainter, tl: Timeline, i: int) -> None:
        b = tl[i]
        r = self.block_rect(i, tl)
        sel = i == self.selected
        base = self._colour(b)
        p.setPen(QPen(QColor("#1f4e9e") if sel else base.darker(160), 2.5 if sel else 1.2))
        p.setBrush(base)
        p.drawRoundedRect(r, 5, 5)
        # trim handles
        p.setPen(Qt.PenStyle.NoPen)
        p.setBrush(base.darker(130))
        e = min(self.EDGE_PX, r.width() / 3)
        p.drawRoundedRect(QRectF(r.left(), r.top(), e, r.height()), 3, 3)
        p.drawRoundedRect(QRectF(r.right() - e, r.top(), e, r.height()), 3, 3)
        p.save()
        p.setClipRect(r.adjusted(e, 1, -e, -1))
        x = r.left() + e + 3
        pix = self.thumbnails(b) if self.thumbnails is not None else None
        if pix is not None and r.width() > 2 * e + 30:
            side = self.LANE_H - 8
            p.drawPixmap(QRectF(x, r.top() + 4, side, side), pix, QRectF(pix.rect()))
            x += side + 4
        p.setPen(QColor("#111"))
        font = QFont(p.font())
        font.setPointSizeF(8.0)
        font.setBold(sel)
        p.setFont(font)
        lines = block_label(b).split("  ", 1)
        p.drawText(QPointF(x, r.top() + 16), f"{i + 1}. {lines[0]}")
        if len(lines) > 1:
            font.setBold(False)
            p.setFont(font)
            p.drawText(QPointF(x, r.top() + 30), lines[1].replace("  ", "   "))
        p.drawText(QPointF(x, r.top() + 44), f"{b.start:.2f}-{b.end:.2f} s")
        p.restore()

    def _paint_join(self, p: QPainter, tl: Timeline, j) -> None:
        a, b = tl[j.a], tl[j.b]
        top, bottom = self.lane_y(0), self.lane_y(1) + self.LANE_H
        mid = self.lane_y(0) + self.LANE_H + self.LANE_GAP / 2
        if j.kind in ("overlap", "nested"):
            t0, t1 = b.start, min(a.end, b.end)
            x0, x1 = self.time_to_x(t0), self.time_to_x(t1)
            r = QRectF(x0, top, max(x1 - x0, 2.0), bottom - top)
            p.setPen(Qt.PenStyle.NoPen)
            p.setBrush(QColor(240, 138, 36, 60))
            p.drawRect(r)
            p.setBrush(QBrush(KIND_COLOURS["blend"], Qt.BrushStyle.BDiagPattern))
            p.drawRect(r)
            p.setPen(QPen(KIND_COLOURS["blend"].darker(120), 1.5))
            p.drawLine(QPointF(x0, top), QPointF(x0, bottom))
            p.drawLine(QPointF(x1, top), QPointF(x1, bottom))
        elif j.kind == "gap":
            x0, x1 = self.time_to_x(a.end), self.time_to_x(b.start)
            ya = self.block_rect(j.a, tl).center().y()
            yb = self.block_rect(j.b, tl).center().y()
            path = QPainterPath(QPointF(x0, ya))
            path.cubicTo(QPointF((x0 + x1) / 2, ya), QPointF((x0 + x1) / 2, yb), QPointF(x1, yb))
            pen = QPen(KIND_COLOURS["interpolated"], 2.5, Qt.PenStyle.DashLine)
            p.setPen(pen)
            p.setBrush(Qt.BrushStyle.NoBrush)
            p.drawPath(path)
            p.setPen(KIND_COLOURS["interpolated"].darker(130))
            font = QFont(p.font())
            font.setPointSizeF(7.5)
            p.setFont(font)
            p.drawText(QRectF(x0 - 40, mid - 8, max(x1 - x0, 0) + 80, 16), Qt.AlignmentFlag.AlignCenter,
                       f"interpolate {j.n_frames}")
        else:
            x = self.time_to_x(b.start)
            p.setPen(QPen(QColor("#2e8b57"), 2))
            p.drawLine(QPointF(x, self.lane_y(0) + self.LANE_H), QPointF(x, self.lane_y(1)))

    def _paint_blend_over(self, p: QPainter, tl: Timeline, j) -> None:
        """The blended span hatched over both blocks, and its frame count between the lanes."""
        a, b = tl[j.a], tl[j.b]
        x0, x1 = self.time_to_x(b.start), self.time_to_x(min(a.end, b.end))
        p.setPen(Qt.PenStyle.NoPen)
        hatch = QColor(KIND_COLOURS["blend"])
        hatch.setAlpha(150)
        p.setBrush(QBrush(hatch, Qt.BrushStyle.BDiagPattern))
        for k in (j.a, j.b):
            r = self.block_rect(k, tl)
            span = QRectF(max(x0, r.left()), r.top() + 1, min(x1, r.right()) - max(x0, r.left()), r.height() - 2)
            if span.width() > 0:
                p.drawRect(span)
        mid = self.lane_y(0) + self.LANE_H + self.LANE_GAP / 2
        font = QFont(p.font())
        font.setPointSizeF(7.5)
        font.setBold(True)
        p.setFont(font)
        p.setPen(KIND_COLOURS["blend"].darker(170))
        p.drawText(QRectF(x0 - 30, mid - 8, max(x1 - x0, 0) + 60, 16), Qt.AlignmentFlag.AlignCenter,
                   f"blend {j.n_frames}")

    def _paint_strip(self, p: QPainter, w: int) -> None:
        y = self.strip_y()
        p.fillRect(QRectF(0, y, w, self.STRIP_H), QColor("#e2e2dc"))
        c = self.composed
        if c is None or c.n_frames == 0 or self._preview is not None:
            return
        kind = np.asarray(c.provenance.kind)
        cuts = np.flatnonzero(np.diff(kind)) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts, [len(kind)]])
        p.setPen(Qt.PenStyle.NoPen)
        for s, e in zip(starts, ends):
            x0, x1 = self.frame_to_x(s), self.frame_to_x(e)
            if x1 < 0 or x0 > w:
                continue
            p.setBrush(_KIND_QCOLOURS[int(kind[s])])
            p.drawRect(QRectF(x0, y, max(x1 - x0, 1.0), self.STRIP_H))
