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

Pixel mapping: ``x = MARGIN + (t - t_left) * px_per_s`` (:meth:`TimelineView.time_to_x`; with
several characters the header column's :attr:`~sketchanim.app.timeline_cast.TimelineCastTracks.HEADER_W`
pixels come before ``t_left``); one source frame of a block at its natural speed is
``px_per_s / fps`` pixels wide.

Several characters (:meth:`TimelineView.set_cast_tracks`): one track per character, the
selected one editable as above, the others read-only in their colours; contact intervals
(:meth:`TimelineView.set_contacts`) are marked on the ruler (:mod:`sketchanim.app.timeline_cast`).

The view's painting is in :mod:`sketchanim.app.timeline_paint`, its mouse and keyboard editing
in :mod:`sketchanim.app.timeline_mouse` (both mixins of :class:`TimelineView`), the block
thumbnails in :mod:`sketchanim.app.timeline_thumbnails`.
"""

from __future__ import annotations

from typing import Callable

from PyQt6.QtCore import QPointF, QRectF, QSize, Qt, pyqtSignal
from PyQt6.QtGui import QPixmap
from PyQt6.QtWidgets import (
    QCheckBox,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QPushButton,
    QSizePolicy,
    QVBoxLayout,
    QWidget,
)

from sketchanim.app.models.sequence_model import SequenceModel
from sketchanim.app.timeline_cast import TimelineCastTracks
from sketchanim.app.timeline_mouse import TimelineMouseEditing
from sketchanim.app.timeline_paint import KIND_COLOURS, TimelinePainting, block_label
from sketchanim.app.timeline_thumbnails import ThumbnailRenderer
from sketchanim.core.compose import Composed
from sketchanim.core.timeline import Block, Timeline, TimelineError, plays_retrieved

__all__ = ["TimelineView", "TimelinePanel", "ThumbnailRenderer", "KIND_COLOURS", "block_label"]


class TimelineView(TimelineCastTracks, TimelineMouseEditing, TimelinePainting, QWidget):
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
    track_clicked(int)
        With several characters (:meth:`set_cast_tracks`): a click on the track of the
        character at this index (not the selected one).
    """

    scrubbed = pyqtSignal(int)
    selection_changed = pyqtSignal(int)
    edit_failed = pyqtSignal(str)
    track_clicked = pyqtSignal(int)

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
        self.cast_tracks: list[tuple[str, str, Timeline]] = []  # several characters: see set_cast_tracks
        self.cast_selected = 0
        self.contacts: list[tuple[float, float]] = []
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setMouseTracking(True)
        self.setMinimumHeight(self.total_height())
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
        model.changed.connect(self._model_changed)

    # -- geometry ---------------------------------------------------------------------------------

    def sizeHint(self):
        return QSize(800, self.total_height())

    @property
    def shown(self) -> Timeline:
        """The timeline drawn: the live preview of a drag, else the model's."""
        return self._preview if self._preview is not None else self.model.timeline

    def time_to_x(self, t: float) -> float:
        return self.x0() + (t - self.t_left) * self.px_per_s

    def x_to_time(self, x: float) -> float:
        return self.t_left + (x - self.x0()) / self.px_per_s

    def lane_y(self, lane: int) -> int:
        """Top of the selected character's block lane ``lane`` (0 or 1)."""
        return self.selected_track_top() + lane * (self.LANE_H + self.LANE_GAP)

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
        ends = [(t.start, t.end) for t in [tl, *self.other_timelines()] if len(t)]
        t0 = min([0.0] + [a for a, _ in ends])
        span = max(self.MIN_SPAN_S, (max(b for _, b in ends) - t0) * 1.1 if ends else 0.0)
        self.t_left = t0
        self.px_per_s = max(10.0, (self.width() - self.x0() - self.MARGIN) / span)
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

    def undo(self) -> bool:
        return self.model.undo()

    def redo(self) -> bool:
        return self.model.redo()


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
