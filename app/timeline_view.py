"""The sequence editor: blocks on a timeline, edited with the mouse, every edit undoable.

:class:`TimelineView` paints the :class:`~sketchanim.app.models.sequence_model.SequenceModel`'s
:class:`~sketchanim.core.timeline.Timeline` (custom ``paintEvent``, no scene graph):

- a **ruler** (seconds) at the top: click or drag on it to move the **playhead** (red), which
  scrubs the animation panel (:attr:`TimelineView.scrubbed` carries the composed frame);
- the **blocks**, one rounded box per clip window, on two lanes (alternating in time order, so an
  overlap shows both blocks): a thumbnail of the matched (else first) frame rendered off
  screen (:class:`ThumbnailRenderer`, cached), the clip's name, its frames and, when set, its
  speed and turn;
- a **join indicator** between consecutive blocks: an overlap (blend) is a hatched orange band
  over the frames blended, a gap is a dashed violet bridge (interpolated frames), adjacent
  blocks get a small green link;
- a **provenance strip** along the bottom: one colour per composed frame from
  :attr:`sketchanim.core.compose.Composed.provenance` (:data:`KIND_COLOURS`: retrieved grey
  blue, blend orange, interpolated violet, resampled green).

Mouse (left button), on a block:

- drag within :attr:`TimelineView.EDGE_PX` of its **left / right edge**: trim its first / last
  source frame (``trim_start`` / ``trim_end``; the frames kept stay where they are);
- **Alt** + drag of the **right edge**: stretch (``resample``: the same frames over a longer or
  shorter time);
- drag its **body**: move it (``move``; it may overlap its neighbour, which makes a blend, or
  leave a gap, which is interpolated). Moves snap to the block's frame grid and, within
  :attr:`TimelineView.SNAP_PX`, to the other blocks' ends (butting them); hold **Shift** to
  move freely;
- right click: the context menu (rotate / turn, natural speed, remove, retrieved-only,
  undo / redo). Keys (with focus): Delete removes the selected block, Left / Right nudge it by
  one frame (Shift: ten), Ctrl+Z / Ctrl+Shift+Z undo / redo, F fits the timeline in view.

A drag is shown live and recorded as ONE edit on release, through
:meth:`SequenceModel.do <sketchanim.app.models.sequence_model.SequenceModel.do>` (a
:class:`~sketchanim.storage.project.RecordingHistory` step, so it is undoable and in the
project's edit log). An edit that cannot be made (``retrieved_only`` and a gap) is dropped and
reported through :attr:`TimelineView.edit_failed`.

Pixel mapping: ``x = MARGIN + (t - t_left) * px_per_s`` (:meth:`TimelineView.time_to_x`); one
source frame of a block at its natural speed is ``px_per_s / fps`` pixels wide.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np
from PyQt6.QtCore import QPointF, QRectF, Qt, pyqtSignal
from PyQt6.QtGui import QAction, QBrush, QColor, QFont, QKeySequence, QPainter, QPainterPath, QPen, QPixmap, QPolygonF
from PyQt6.QtWidgets import (
    QCheckBox,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QMenu,
    QPushButton,
    QSizePolicy,
    QVBoxLayout,
    QWidget,
)

from sketchanim.app.models.sequence_model import SequenceModel
from sketchanim.core.compose import KINDS, Composed
from sketchanim.core.timeline import Block, Timeline, TimelineError

__all__ = ["TimelineView", "TimelinePanel", "ThumbnailRenderer", "KIND_COLOURS", "block_label"]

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


class ThumbnailRenderer:
    """Small off-screen renders of a block's matched (else first) frame, cached per (clip, frame).

    Parameters
    ----------
    library : Library
        Gives the clips' world positions and statures.
    size : (int, int)
        Pixels of a thumbnail.
    """

    def __init__(self, library, size: tuple[int, int] = (52, 52)) -> None:
        self.library = library
        self.size = (int(size[0]), int(size[1]))
        self._scene = None
        self._cache: dict[tuple[int, int], QPixmap] = {}
        self.n_renders = 0

    @staticmethod
    def frame_of(block: Block) -> int:
        m = block.info.get("match_frame")
        if isinstance(m, (int, np.integer)) and block.from_frame <= int(m) <= block.to_frame:
            return int(m)
        return block.from_frame

    def set_library(self, library) -> None:
        self.library = library
        self._cache.clear()

    def __call__(self, block: Block) -> QPixmap | None:
        if block.clip_id is None or self.library is None:
            return None
        key = (block.clip_id, self.frame_of(block))
        pix = self._cache.get(key)
        if pix is None:
            try:
                pix = self._render(*key)
            except (KeyError, IndexError):
                return None
            self._cache[key] = pix
        return pix

    def _render(self, clip_id: int, frame: int) -> QPixmap:
        from sketchanim.app.views3d import TileScene, ViewCamera, camera_target, floor_height, heading, to_qimage

        world = self.library.clip_positions(clip_id)
        pose = np.asarray(world[min(frame, len(world) - 1)], np.float64)
        stature = float(self.library.clip(clip_id).stature)
        floor = floor_height(world)
        if self._scene is None:
            self._scene = TileScene(1, 1, self.size, line_width=3.0, point_size=5.0)
        self._scene.set_pose(0, pose, floor=floor)
        self._scene.grounds[0].set_visible(False)  # at thumbnail size the grid is only noise
        cam = ViewCamera(25.0, 8.0, heading(pose), 1.0, stature)
        self._scene.set_camera(0, cam, camera_target(pose, stature, floor))
        img = np.ascontiguousarray(self._scene.render())
        self.n_renders += 1
        return QPixmap.fromImage(to_qimage(img).copy())

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None


class TimelineView(QWidget):
    """The timeline editor widget (see the module docstring).

    Parameters
    ----------
    model : SequenceModel
    thumbnails : callable Block -> QPixmap or None, optional
        Thumbnail of a block (:class:`ThumbnailRenderer`); none drawn when not given.

    Signals
    -------
    scrubbed(int)
        The playhead was set on the ruler to this composed frame.
    selection_changed(int)
        Block index selected (-1: none).
    edit_failed(str)
        A mouse or menu edit could not be made; the message says why.
    """

    scrubbed = pyqtSignal(int)
    selection_changed = pyqtSignal(int)
    edit_failed = pyqtSignal(str)

    MARGIN = 10
    RULER_H = 22
    LANE_H = 58
    LANE_GAP = 16
    STRIP_H = 12
    EDGE_PX = 7
    SNAP_PX = 8
    MIN_SPAN_S = 4.0

    def __init__(self, model: SequenceModel, thumbnails: Callable[[Block], QPixmap | None] | None = None,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.model = model
        self.thumbnails = thumbnails
        self.px_per_s = 120.0
        self.t_left = 0.0
        self.composed: Composed | None = None
        self.playhead = 0
        self.mark_synthesis = False  # red markers at joins that need synthesis (see set_retrieved_only)
        self.selected = -1
        self._drag: dict | None = None
        self._preview: Timeline | None = None
        self._n_blocks = 0
        self.auto_fit = True  # refit on resizes and growth until the user zooms or scrolls
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setMouseTracking(True)
        self.setMinimumHeight(self.strip_y() + self.STRIP_H + 8)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
        model.changed.connect(self._model_changed)

    # -- geometry ---------------------------------------------------------------------------------

    def sizeHint(self):
        from PyQt6.QtCore import QSize

        return QSize(800, self.strip_y() + self.STRIP_H + 8)

    @property
    def shown(self) -> Timeline:
        """The timeline drawn: the live preview of a drag, else the model's."""
        return self._preview if self._preview is not None else self.model.timeline

    def time_to_x(self, t: float) -> float:
        return self.MARGIN + (t - self.t_left) * self.px_per_s

    def x_to_time(self, x: float) -> float:
        return self.t_left + (x - self.MARGIN) / self.px_per_s

    def lane_y(self, lane: int) -> int:
        return self.RULER_H + 4 + lane * (self.LANE_H + self.LANE_GAP)

    def strip_y(self) -> int:
        return self.lane_y(1) + self.LANE_H + 6

    def lanes(self, timeline: Timeline | None = None) -> dict[int, int]:
        """Lane (0 or 1) of every block index: alternating in time order."""
        tl = self.shown if timeline is None else timeline
        return {k: pos % 2 for pos, k in enumerate(tl.order())}

    def block_rect(self, i: int, timeline: Timeline | None = None) -> QRectF:
        """Where block ``i`` is drawn (widget pixels)."""
        tl = self.shown if timeline is None else timeline
        b = tl[i]
        x0, x1 = self.time_to_x(b.start), self.time_to_x(b.end)
        return QRectF(x0, self.lane_y(self.lanes(tl)[i]), max(x1 - x0, 2.0), self.LANE_H)

    def hit(self, pos: QPointF) -> tuple[int, str] | None:
        """``(block index, "left" | "right" | "body")`` under ``pos``, or None."""
        tl = self.shown
        for i in reversed(range(len(tl))):
            r = self.block_rect(i, tl)
            if r.adjusted(-2, 0, 2, 0).contains(pos):
                edge = min(self.EDGE_PX, r.width() / 3)
                if pos.x() <= r.left() + edge:
                    return i, "left"
                if pos.x() >= r.right() - edge:
                    return i, "right"
                return i, "body"
        return None

    def fit(self) -> None:
        """Zoom and scroll so the whole timeline (at least :attr:`MIN_SPAN_S`) is in view."""
        tl = self.model.timeline
        t0 = min(0.0, tl.start) if len(tl) else 0.0
        span = max(self.MIN_SPAN_S, (tl.end - t0) * 1.1 if len(tl) else 0.0)
        self.t_left = t0
        self.px_per_s = max(10.0, (self.width() - 2 * self.MARGIN) / span)
        self.update()

    def frame_to_x(self, frame: float) -> float | None:
        """x of the start of composed frame ``frame`` (None with nothing composed)."""
        c = self.composed
        if c is None:
            return None
        return self.time_to_x(c.layout.t0 + frame / c.fps)

    # -- model ------------------------------------------------------------------------------------

    def _model_changed(self) -> None:
        tl = self.model.timeline
        if self.selected >= len(tl):
            self.select(len(tl) - 1)
        grown = len(tl) != self._n_blocks
        self._n_blocks = len(tl)
        # Refit when blocks come or go (or run out of view), never after a drag: the blocks
        # must not jump under the pointer.
        if len(tl) and self._drag is None and ((self.auto_fit and grown)
                                               or self.time_to_x(tl.end) > self.width() - self.MARGIN):
            self.fit()
        self.update()

    def set_composed(self, composed: Composed | None) -> None:
        """The composition of the model's timeline (its provenance colours the strip)."""
        self.composed = composed
        self.update()

    def set_playhead(self, frame: int) -> None:
        if frame != self.playhead:
            self.playhead = int(frame)
            self.update()

    def select(self, i: int) -> None:
        i = int(i) if 0 <= i < len(self.model.timeline) else -1
        if i != self.selected:
            self.selected = i
            self.selection_changed.emit(i)
            self.update()

    def edit(self, operation: str, *args, label: str | None = None, **kwargs) -> bool:
        """Apply one recorded edit; False (and :attr:`edit_failed`) when it cannot be made."""
        try:
            self.model.do(operation, *args, label=label, **kwargs)
        except TimelineError as exc:
            self.edit_failed.emit(str(exc))
            return False
        return True

    def rotate_block(self, i: int, yaw_deg: float, *, relative: bool = False) -> bool:
        """Turn block ``i`` (align its facing): ``yaw_deg`` degrees about the vertical."""
        return self.edit("rotate", i, float(yaw_deg), relative=relative,
                         label=f"turn block {i + 1} {'by' if relative else 'to'} {yaw_deg:g} deg")

    def rotate_dialog(self, i: int | None = None) -> QInputDialog | None:
        """A non-modal dialog asking the yaw (degrees) of block ``i`` (default: the selected)."""
        i = self.selected if i is None else i
        if not 0 <= i < len(self.model.timeline):
            return None
        dlg = QInputDialog(self)
        dlg.setWindowTitle("Rotate block")
        dlg.setLabelText(f"Turn block {i + 1} about the vertical (degrees, counter-clockwise from above):")
        dlg.setInputMode(QInputDialog.InputMode.DoubleInput)
        dlg.setDoubleRange(-360.0, 360.0)
        dlg.setDoubleDecimals(1)
        dlg.setDoubleValue(self.model.timeline[i].yaw_deg)
        dlg.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        dlg.doubleValueSelected.connect(lambda v: self.rotate_block(i, v))
        dlg.open()
        return dlg

    def remove_selected(self) -> bool:
        if 0 <= self.selected < len(self.model.timeline):
            return self.edit("remove", self.selected, label=f"remove block {self.selected + 1}")
        return False

    def set_retrieved_only(self, flag: bool) -> bool:
        """Turn the model's retrieved-frames-only flag on / off; a refusal (the timeline has
        joins that need synthesis) turns :attr:`mark_synthesis` on so that those joins show."""
        try:
            self.model.set_retrieved_only(flag)
        except TimelineError as exc:
            self.mark_synthesis = True
            self.update()
            self.edit_failed.emit(str(exc))
            return False
        self.mark_synthesis = bool(flag)
        self.update()
        return True

    def synthesis_marks(self, tl: Timeline | None = None) -> list[tuple[str, float, float]]:
        """``(kind, t0, t1)`` seconds of every join (gap, overlap, nested) and resampled block
        of ``tl`` (default the shown timeline) that needs synthesised frames, and (kind
        ``placement``, at the block's start) every placed block of the current composition that
        the block before it cannot reach without synthesised frames (see
        :class:`sketchanim.core.compose.PlacementReport`)."""
        from sketchanim.core.timeline import plays_retrieved

        tl = self.shown if tl is None else tl
        if not len(tl):
            return []
        lay = tl.layout()
        out = []
        for j in lay.joins:
            if j.kind != "adjacent":
                out.append((j.kind, float(j.times[0]), float(j.times[1])))
        for k in lay.order:
            b = tl.blocks[k]
            if not plays_retrieved(b, lay.count[k], lay.fps):
                out.append(("resampled", float(b.start), float(b.end)))
        c = self.composed
        if c is not None and c.timeline.blocks == tl.blocks:
            for r in c.placements:
                if r.needs_synthesis and (tl.retrieved_only or r.jumps):
                    t = float(tl.blocks[r.block].start)
                    out.append(("placement", t, t))
        return out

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

    def undo(self) -> bool:
        return self.model.undo()

    def redo(self) -> bool:
        return self.model.redo()

    # -- mouse ------------------------------------------------------------------------------------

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
            self.t_left = t - (x - self.MARGIN) / self.px_per_s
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

    # -- painting ---------------------------------------------------------------------------------

    def paintEvent(self, event) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        w, h = self.width(), self.height()
        p.fillRect(0, 0, w, h, QColor("#f6f6f2"))
        tl = self.shown
        self._paint_ruler(p, w)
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
        if len(tl) and (tl.retrieved_only or self.mark_synthesis):
            self._paint_synthesis_marks(p, tl, h)
        if tl.retrieved_only:
            p.setPen(QColor("#a33"))
            p.drawText(QRectF(w - 160, 2, 150, self.RULER_H - 4), Qt.AlignmentFlag.AlignRight, "retrieved frames only")
        x = self.frame_to_x(self.playhead)
        if x is not None and self._preview is None:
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
        t = math.floor(self.x_to_time(0) / minor) * minor
        t_end = self.x_to_time(w)
        font = QFont(p.font())
        font.setPointSizeF(7.5)
        p.setFont(font)
        while t <= t_end:
            x = self.time_to_x(t)
            major = abs(t / step - round(t / step)) < 1e-6
            p.setPen(QColor("#555" if major else "#999"))
            p.drawLine(QPointF(x, self.RULER_H - (9 if major else 4)), QPointF(x, self.RULER_H))
            if major:
                p.drawText(QPointF(x + 2, 10), f"{t:g} s")
            t += minor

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


class TimelinePanel(QWidget):
    """The *Sequence* dock: a :class:`TimelineView` with its buttons and a legend.

    Attributes
    ----------
    view : TimelineView
    retrieved_only : QCheckBox
    summary : QLabel
    """

    def __init__(self, model: SequenceModel, thumbnails=None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.model = model
        self.view = TimelineView(model, thumbnails, self)
        self.undo_button = QPushButton("Undo", self)
        self.redo_button = QPushButton("Redo", self)
        self.remove_button = QPushButton("Remove", self)
        self.rotate_button = QPushButton("Rotate...", self)
        self.fit_button = QPushButton("Fit", self)
        self.retrieved_only = QCheckBox("Retrieved frames only", self)
        self.retrieved_only.setToolTip("Forbid blends, interpolation and resampling: blocks must butt end to end")
        self.undo_button.clicked.connect(self.view.undo)
        self.redo_button.clicked.connect(self.view.redo)
        self.remove_button.clicked.connect(self.view.remove_selected)
        self.rotate_button.clicked.connect(lambda: self.view.rotate_dialog())
        self.fit_button.clicked.connect(self.view.fit)
        self.retrieved_only.toggled.connect(self._retrieved_only)
        legend = " ".join(f"<span style='background:{c.name()}'>&nbsp;&nbsp;&nbsp;</span> {k}"
                          for k, c in KIND_COLOURS.items())
        self.legend = QLabel(legend, self)
        self.summary = QLabel(self)
        row = QHBoxLayout()
        for b in (self.undo_button, self.redo_button, self.remove_button, self.rotate_button, self.fit_button):
            row.addWidget(b)
        row.addWidget(self.retrieved_only)
        row.addStretch(1)
        row.addWidget(self.legend)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addLayout(row)
        lay.addWidget(self.view)
        lay.addWidget(self.summary)
        lay.addStretch(1)
        model.changed.connect(self.refresh)
        self.view.selection_changed.connect(lambda _i: self.refresh())
        self.refresh()

    def _retrieved_only(self, on: bool) -> None:
        if not self.view.set_retrieved_only(on):
            self.refresh()

    def refresh(self) -> None:
        m = self.model
        self.undo_button.setEnabled(m.can_undo)
        self.redo_button.setEnabled(m.can_redo)
        self.undo_button.setToolTip(f"Undo {m.undo_label}" if m.can_undo else "")
        self.redo_button.setToolTip(f"Redo {m.redo_label}" if m.can_redo else "")
        has = 0 <= self.view.selected < len(m)
        self.remove_button.setEnabled(has)
        self.rotate_button.setEnabled(has)
        self.retrieved_only.blockSignals(True)
        self.retrieved_only.setChecked(m.retrieved_only)
        self.retrieved_only.blockSignals(False)
        tl = m.timeline
        if len(tl):
            joins = tl.joins()
            kinds = {k: sum(j.kind == k for j in joins) for k in ("overlap", "nested", "gap")}
            extra = ", ".join(f"{n} {k}{'s' if n > 1 else ''}" for k, n in kinds.items() if n)
            self.summary.setText(f"{len(tl)} blocks, {tl.start:.2f}-{tl.end:.2f} s" + (f"; {extra}" if extra else ""))
        else:
            self.summary.setText("No blocks")
