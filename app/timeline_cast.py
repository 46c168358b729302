"""Several characters on the timeline: one track per character, contact intervals on the ruler.

:class:`TimelineCastTracks` is the part of :class:`~sketchanim.app.timeline_view.TimelineView`
that shows a scene of several people (a mixin: it reads the view's geometry constants and
``model``). :meth:`~TimelineCastTracks.set_cast_tracks` gives it one ``(name, colour,
timeline)`` per character, in the cast's order; each gets a **track** with a header on the
left (a swatch of its colour and its name):

- the **selected** character's track is the editable one: its blocks are the view's model's
  timeline, drawn and edited exactly as with one character (two lanes and the provenance
  strip);
- every **other** character's track is a thin read-only band: its blocks as boxes in its colour
  at their times, on two half-height lanes (alternating in time order, as the editable lanes);
  a click on it emits :attr:`TimelineView.track_clicked` with its index.

Every track shares the view's time axis: a block's timeline seconds are scene seconds (a
character's composed frame 0 plays at its timeline start, :class:`sketchanim.core.cast.CastMember`),
so the playhead line crosses every track at one scene time.

:meth:`~TimelineCastTracks.set_contacts` marks contact intervals (scene seconds,
:class:`sketchanim.core.cast.Contact`) as red bands on the ruler, faintly continued across the
tracks.

With fewer than two tracks nothing of this is drawn and the geometry is the single
character's (no header column).
"""

from __future__ import annotations

from collections.abc import Sequence

from PyQt6.QtCore import QPointF, QRectF, Qt
from PyQt6.QtGui import QColor, QFont, QPainter, QPen

from sketchanim.core.timeline import Timeline

__all__ = ["TimelineCastTracks", "CONTACT_COLOUR"]

CONTACT_COLOUR = QColor(214, 39, 40)


class TimelineCastTracks:
    """Track geometry and painting of several characters (see the module docstring)."""

    HEADER_W = 96  # pixels of the header column (swatch and name) with several characters
    OTHER_H = 30  # height of a read-only track
    TRACK_GAP = 6

    # -- setters ----------------------------------------------------------------------------------

    def set_cast_tracks(self, tracks: Sequence[tuple[str, str, Timeline]], selected: int) -> None:
        """One track per character: ``(name, colour "#rrggbb", timeline)`` in the cast's order;
        ``selected`` is the index of the character the view's model edits (its ``timeline``
        entry is not drawn: the model's is). Fewer than two tracks: the single-character view."""
        tracks = [(str(n), str(c), t) for n, c, t in tracks]
        if len(tracks) < 2:
            tracks = []
        sel = int(selected) if tracks and 0 <= int(selected) < len(tracks) else 0
        grew = len(tracks) != len(self.cast_tracks)
        self.cast_tracks, self.cast_selected = tracks, sel
        h = self.total_height()
        self.setMinimumHeight(h)
        self.updateGeometry()
        if grew and self.auto_fit:
            self.fit()
        self.update()

    def set_contacts(self, intervals: Sequence[tuple[float, float]]) -> None:
        """Contact intervals ``(start_s, end_s)`` (scene seconds) to mark on the ruler."""
        self.contacts = [(float(a), float(b)) for a, b in intervals]
        self.update()

    # -- geometry ---------------------------------------------------------------------------------

    @property
    def several(self) -> bool:
        return bool(self.cast_tracks)

    def x0(self) -> float:
        """x (pixels) of time ``t_left``: the margin, after the header column when there is one."""
        return self.MARGIN + (self.HEADER_W if self.several else 0)

    def other_timelines(self) -> list[Timeline]:
        """The timelines of the characters not selected."""
        return [t for k, (_, _, t) in enumerate(self.cast_tracks) if k != self.cast_selected]

    def _selected_h(self) -> int:
        """From the top of the editable lanes to the bottom of the provenance strip."""
        return 2 * self.LANE_H + self.LANE_GAP + 6 + self.STRIP_H

    def track_top(self, k: int) -> int:
        y = self.RULER_H + 4
        for j in range(k):
            y += (self._selected_h() if j == self.cast_selected else self.OTHER_H) + self.TRACK_GAP
        return y

    def selected_track_top(self) -> int:
        return self.track_top(self.cast_selected) if self.several else self.RULER_H + 4

    def track_rect(self, k: int) -> QRectF:
        """Track ``k``'s band across the whole width (header included)."""
        h = self._selected_h() if k == self.cast_selected else self.OTHER_H
        return QRectF(0.0, float(self.track_top(k)), float(max(self.width(), 1)), float(h))

    def total_height(self) -> int:
        if not self.several:
            return self.RULER_H + 4 + self._selected_h() + 8
        last = len(self.cast_tracks) - 1
        return int(self.track_rect(last).bottom()) + 8

    def track_at(self, pos: QPointF) -> int | None:
        """Index of the track under ``pos`` (None: the ruler, a gap, or one character only)."""
        for k in range(len(self.cast_tracks)):
            if self.track_rect(k).contains(pos):
                return k
        return None

    def other_block_rect(self, k: int, i: int) -> QRectF:
        """Where block ``i`` of the read-only track ``k`` is drawn (widget pixels)."""
        tl = self.cast_tracks[k][2]
        b = tl[i]
        lane = self.lanes(tl)[i]
        top = self.track_top(k) + 2
        h = (self.OTHER_H - 4) / 2.0
        x0, x1 = self.time_to_x(b.start), self.time_to_x(b.end)
        return QRectF(x0, top + lane * h, max(x1 - x0, 2.0), h - 1.0)

    # -- painting ---------------------------------------------------------------------------------

    def _paint_cast_tracks(self, p: QPainter, w: int) -> None:
        """The tracks' bands and the read-only tracks' blocks (before the editable lanes)."""
        if not self.several:
            return
        font = QFont(p.font())
        font.setPointSizeF(7.0)
        for k, (name, colour, tl) in enumerate(self.cast_tracks):
            r = self.track_rect(k)
            c = QColor(colour)
            if k == self.cast_selected:
                continue
            band = QColor(c)
            band.setAlpha(26)
            p.fillRect(QRectF(0, r.top(), w, r.height()), band)
            fill = QColor(c)
            fill.setAlpha(150)
            p.setFont(font)
            for i in range(len(tl)):
                br = self.other_block_rect(k, i)
                p.setPen(QPen(c.darker(140), 1))
                p.setBrush(fill)
                p.drawRoundedRect(br, 3, 3)
                if br.width() > 60:
                    p.setPen(QColor("#111"))
                    p.drawText(br.adjusted(4, 0, -2, 0), Qt.AlignmentFlag.AlignVCenter,
                               f"{i + 1}. {tl[i].start:.2f}-{tl[i].end:.2f} s")

    def _paint_cast_headers(self, p: QPainter) -> None:
        """The header column: a swatch of every character's colour and its name (painted last,
        over anything scrolled under it)."""
        if not self.several:
            return
        font = QFont(p.font())
        font.setPointSizeF(8.0)
        p.fillRect(QRectF(0, 0, self.HEADER_W - 4, self.RULER_H), QColor("#d0d0c8"))
        p.setPen(QColor("#444"))
        p.setFont(font)
        p.drawText(QRectF(6, 0, self.HEADER_W - 10, self.RULER_H), Qt.AlignmentFlag.AlignVCenter, "characters")
        p.fillRect(QRectF(0, self.RULER_H, self.HEADER_W - 4, self.height() - self.RULER_H), QColor("#f6f6f2"))
        for k, (name, colour, _tl) in enumerate(self.cast_tracks):
            r = self.track_rect(k)
            c = QColor(colour)
            sel = k == self.cast_selected
            p.fillRect(QRectF(0, r.top(), self.HEADER_W - 4, r.height()), QColor("#e2e2da" if sel else "#ecece6"))
            p.fillRect(QRectF(0, r.top(), 4 if sel else 2, r.height()), c)
            p.setPen(QPen(c.darker(150), 1))
            p.setBrush(c)
            p.drawRect(QRectF(8, r.top() + 8, 12, 12))
            font.setBold(sel)
            p.setFont(font)
            p.setPen(QColor("#111" if sel else "#555"))
            label = p.fontMetrics().elidedText(name, Qt.TextElideMode.ElideRight, self.HEADER_W - 32)
            p.drawText(QPointF(25, r.top() + 19), label)
            if sel:
                font.setBold(False)
                p.setFont(font)
                p.setPen(QColor("#666"))
                p.drawText(QPointF(8, r.top() + 36), "editing")

    def contact_rects(self) -> list[QRectF]:
        """The ruler band of every contact interval (widget pixels; at least 3 pixels wide)."""
        out = []
        for a, b in self.contacts:
            x0, x1 = self.time_to_x(a), self.time_to_x(b)
            if x1 - x0 < 3.0:
                x0, x1 = (x0 + x1) / 2 - 1.5, (x0 + x1) / 2 + 1.5
            out.append(QRectF(x0, 0.0, x1 - x0, float(self.RULER_H)))
        return out

    def _paint_contacts(self, p: QPainter, h: int) -> None:
        left = self.x0() - self.MARGIN
        for r in self.contact_rects():
            if r.right() < left:
                continue
            r = QRectF(max(r.left(), left), r.top(), r.right() - max(r.left(), left), r.height())
            strong = QColor(CONTACT_COLOUR)
            strong.setAlpha(150)
            p.fillRect(r, strong)
            faint = QColor(CONTACT_COLOUR)
            faint.setAlpha(30)
            p.fillRect(QRectF(r.left(), self.RULER_H, r.width(), h - self.RULER_H), faint)
            p.setPen(QPen(CONTACT_COLOUR, 1))
            for x in (r.left(), r.right()):
                p.drawLine(QPointF(x, self.RULER_H), QPointF(x, h))
