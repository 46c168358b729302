"""Mouse and keyboard editing of the timeline: scrub, move, trim, stretch, nudge, context menu.

:class:`TimelineMouseEditing` holds the event handlers of
:class:`~sketchanim.app.timeline_view.TimelineView` (a mixin: it calls the view's ``hit``,
``select``, ``edit`` and geometry). A drag is previewed live and recorded as one edit on release.
"""

from __future__ import annotations

import math

import numpy as np
from PyQt6.QtCore import QPointF, Qt
from PyQt6.QtGui import QAction, QKeySequence
from PyQt6.QtWidgets import QMenu

from sketchanim.core.timeline import Timeline, TimelineError


class TimelineMouseEditing:
    """The mouse, wheel, key and context-menu handlers of :class:`~sketchanim.app.timeline_view.TimelineView`."""

    def _scrub(self, x: float) -> None:
        c = self.composed
        if c is None or c.n_frames == 0:
            return
        f = int(np.clip(math.floor((self.x_to_time(x) - c.layout.t0) * c.fps), 0, c.n_frames - 1))
        self.set_playhead(f)
        self.scrubbed.emit(f)

    def mousePressEvent(self, event) -> None:
        self.setFocus(Qt.FocusReason.MouseFocusReason)
        if event.button() != Qt.MouseButton.LeftButton:
            return super().mousePressEvent(event)
        pos = event.position()
        if pos.y() < self.RULER_H:
            self._drag = {"mode": "scrub"}
            self._scrub(pos.x())
            return
        k = self.track_at(pos)
        if k is not None and k != self.cast_selected:
            self.track_clicked.emit(k)
            return
        h = self.hit(pos)
        if h is None:
            self.select(-1)
            return
        i, part = h
        self.select(i)
        mode = {"left": "trim_start", "right": "trim_end", "body": "move"}[part]
        if part == "right" and event.modifiers() & Qt.KeyboardModifier.AltModifier:
            mode = "resample"
        self._drag = {"mode": mode, "index": i, "x0": pos.x(), "timeline": self.model.timeline, "op": None}

    def _drag_op(self, d: dict, dx: float, modifiers) -> tuple | None:
        """The edit ``(operation, index, value)`` a drag of ``dx`` pixels makes (None: none)."""
        tl: Timeline = d["timeline"]
        i = d["index"]
        b = tl[i]
        dt = dx / self.px_per_s
        if d["mode"] == "move":
            start = b.start + dt
            if not modifiers & Qt.KeyboardModifier.ShiftModifier:
                start = round(start * b.fps) / b.fps
                best = None
                for k, o in enumerate(tl.blocks):
                    if k == i:
                        continue
                    for cand in (o.end, o.start - b.play_duration, o.start):
                        gap = abs(cand - (b.start + dt)) * self.px_per_s
                        if gap <= self.SNAP_PX and (best is None or gap < best[0]):
                            best = (gap, cand)
                if best is not None:
                    start = best[1]
            start = max(0.0, start)
            return None if start == b.start else ("move", i, float(start))
        frames = int(round(dt * b.fps * b.speed))
        if d["mode"] == "trim_start":
            f = int(np.clip(b.from_frame + frames, 0, b.to_frame))
            return None if f == b.from_frame else ("trim_start", i, f)
        if d["mode"] == "trim_end":
            last = (b.n_source_frames - 1) if b.n_source_frames is not None else b.to_frame + max(frames, 0)
            f = int(np.clip(b.to_frame + frames, b.from_frame, last))
            return None if f == b.to_frame else ("trim_end", i, f)
        # resample: the play duration on the composition's frame grid
        fps = tl.fps
        dur = max(1.0 / fps, round((b.play_duration + dt) * fps) / fps)
        if abs(dur - b.natural_duration) < 0.5 / fps:
            dur = None
        if dur == b.duration or (dur is not None and b.duration is not None and abs(dur - b.duration) < 1e-9):
            return None
        return ("resample", i, dur)

    def mouseMoveEvent(self, event) -> None:
        pos = event.position()
        d = self._drag
        if d is None:
            h = self.hit(pos) if pos.y() >= self.RULER_H else None
            if h is None:
                self.unsetCursor()
            elif h[1] == "body":
                self.setCursor(Qt.CursorShape.OpenHandCursor)
            else:
                self.setCursor(Qt.CursorShape.SizeHorCursor)
            return
        if d["mode"] == "scrub":
            self._scrub(pos.x())
            return
        op = self._drag_op(d, pos.x() - d["x0"], event.modifiers())
        d["op"] = op
        try:
            self._preview = None if op is None else getattr(d["timeline"], op[0])(*op[1:])
        except TimelineError:
            self._preview = None
        self.update()

    def mouseReleaseEvent(self, event) -> None:
        d, self._drag = self._drag, None
        if d is None or d["mode"] == "scrub" or event.button() != Qt.MouseButton.LeftButton:
            return
        op = self._drag_op(d, event.position().x() - d["x0"], event.modifiers())
        self._preview = None
        if op is not None:
            what = {"move": "move", "trim_start": "trim start of", "trim_end": "trim end of",
                    "resample": "stretch"}[op[0]]
            self.edit(*op, label=f"{what} block {op[1] + 1}")
        self.update()

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if self.auto_fit:
            self.fit()

    def wheelEvent(self, event) -> None:
        self.auto_fit = False
        steps = event.angleDelta().y() / 120.0
        if event.modifiers() & Qt.KeyboardModifier.ControlModifier:
            x = event.position().x()
            t = self.x_to_time(x)
            self.px_per_s = float(np.clip(self.px_per_s * 1.2 ** steps, 5.0, 2000.0))
            self.t_left = t - (x - self.x0()) / self.px_per_s
        else:
            self.t_left -= steps * 80.0 / self.px_per_s
        self.update()

    def keyPressEvent(self, event) -> None:
        if event.matches(QKeySequence.StandardKey.Undo):
            self.undo()
        elif event.matches(QKeySequence.StandardKey.Redo):
            self.redo()
        elif event.key() in (Qt.Key.Key_Delete, Qt.Key.Key_Backspace):
            self.remove_selected()
        elif event.key() in (Qt.Key.Key_Left, Qt.Key.Key_Right) and 0 <= self.selected < len(self.model.timeline):
            b = self.model.timeline[self.selected]
            n = (10 if event.modifiers() & Qt.KeyboardModifier.ShiftModifier else 1)
            n = -n if event.key() == Qt.Key.Key_Left else n
            self.edit("move", self.selected, max(0.0, b.start + n / b.fps), label=f"nudge block {self.selected + 1}")
        elif event.key() == Qt.Key.Key_F:
            self.auto_fit = True
            self.fit()
        else:
            super().keyPressEvent(event)

    def context_menu(self, pos: QPointF) -> QMenu:
        """The menu a right click at ``pos`` opens (built, not shown)."""
        menu = QMenu(self)
        h = self.hit(pos)
        if h is not None:
            i = h[0]
            self.select(i)
            b = self.model.timeline[i]
            menu.addAction(f"Rotate block {i + 1}...", lambda: self.rotate_dialog(i))
            for deg in (90.0, -90.0, 180.0):
                menu.addAction(f"Turn {deg:+.0f}\N{DEGREE SIGN}", lambda deg=deg: self.rotate_block(i, deg, relative=True))
            a = menu.addAction("Natural speed", lambda: self.edit("resample", i, None, label=f"natural speed of block {i + 1}"))
            a.setEnabled(b.duration is not None)
            menu.addAction("Remove block", lambda: self.edit("remove", i, label=f"remove block {i + 1}"))
            menu.addSeparator()
        ro = QAction("Retrieved frames only", menu)
        ro.setCheckable(True)
        ro.setChecked(self.model.retrieved_only)
        ro.toggled.connect(self.set_retrieved_only)
        menu.addAction(ro)
        u = menu.addAction(f"Undo {self.model.undo_label or ''}".strip(), self.undo)
        u.setEnabled(self.model.can_undo)
        r = menu.addAction(f"Redo {self.model.redo_label or ''}".strip(), self.redo)
        r.setEnabled(self.model.can_redo)
        menu.addAction("Fit in view", self.fit)
        return menu

    def contextMenuEvent(self, event) -> None:
        self.context_menu(QPointF(event.pos())).exec(event.globalPos())
