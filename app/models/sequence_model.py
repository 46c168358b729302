"""The window's sequence: a :class:`~sketchanim.core.timeline.Timeline` and its edit history (no Qt).

:class:`SequenceModel` wraps a :class:`~sketchanim.storage.project.RecordingHistory`, so every edit
is an undoable step of :class:`~sketchanim.core.timeline.History` and is written to the project's
edit log. The blocks are :class:`~sketchanim.core.timeline.Block` values (the window keeps the
matched frame in ``block.info["match_frame"]``); a block appended with :meth:`SequenceModel.append`
starts where the timeline currently ends (a hard cut), or ``blend_s`` seconds before that, so
that it overlaps the end of the last block and the composition blends the two
(:func:`sketchanim.app.controllers.result_blocks.join_blend_s` gives the length the window
uses); the user moves
blocks in the timeline editor (:mod:`sketchanim.app.timeline_view`).

While the scene has several characters, :attr:`SequenceModel.character` names the one this
timeline is of, and :meth:`SequenceModel.tagged_edits` (what a project saves) carries it in every
edit record.

With ``retrieved_only`` set, an edit that would need synthesised frames (an overlap, a gap, a
resampled block) is refused with :class:`~sketchanim.core.timeline.RetrievedOnlyError` and
records nothing.

Events (psygnal): ``changed()`` after any change of the current timeline (edit, undo, redo,
reset); ``recorded()`` once the edit log holds the edit (``changed`` comes before the
:class:`RecordingHistory` has appended it), which is what the window's audit log follows.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Mapping

from psygnal import Signal

from sketchanim.core.timeline import Block, RetrievedOnlyError, Timeline, TimelineError
from sketchanim.storage.project import RecordingHistory
from sketchanim.storage.sequence import timeline_to_document

__all__ = ["SequenceModel", "SequenceError", "RetrievedOnlyError", "Block", "Timeline"]

SEQUENCE_FORMAT = "sketchanim.sequence/1"


class SequenceError(TimelineError):
    """A block or an edit that cannot be (empty window, bad index); the message names it."""


class SequenceModel:
    """The current timeline with undo / redo and an edit log.

    Parameters
    ----------
    timeline : Timeline, optional
        The starting timeline (not an undoable step).
    """

    changed = Signal()
    recorded = Signal()

    def __init__(self, timeline: Timeline | None = None) -> None:
        self._history = RecordingHistory(timeline, on_change=self._emit)
        #: The character this timeline is of, while the scene has several (None: one).
        self.character: str | None = None

    def _emit(self, _timeline=None) -> None:
        self.changed.emit()

    # -- state ------------------------------------------------------------------------------------

    @property
    def history(self) -> RecordingHistory:
        """The undo / redo states and the edit log (:attr:`RecordingHistory.edits`)."""
        return self._history

    @property
    def timeline(self) -> Timeline:
        return self._history.current

    def tagged_edits(self) -> tuple[dict, ...]:
        """The edit log as a project saves it: each record with ``"character": name`` while
        :attr:`character` is set (a scene of several characters), else as recorded."""
        edits = self._history.edits
        if self.character is None:
            return edits
        return tuple({**e, "character": self.character} for e in edits)

    @property
    def blocks(self) -> tuple[Block, ...]:
        return self.timeline.blocks

    def __len__(self) -> int:
        return len(self.timeline)

    @property
    def duration(self) -> float:
        """End of the last block in seconds (0 when empty)."""
        return self.timeline.end if len(self.timeline) else 0.0

    @property
    def retrieved_only(self) -> bool:
        return self.timeline.retrieved_only

    @property
    def can_undo(self) -> bool:
        return self._history.can_undo

    @property
    def can_redo(self) -> bool:
        return self._history.can_redo

    @property
    def undo_label(self) -> str | None:
        return self._history.undo_label

    @property
    def redo_label(self) -> str | None:
        return self._history.redo_label

    # -- edits ------------------------------------------------------------------------------------

    def do(self, operation: str, *args, label: str | None = None, **kwargs) -> Timeline:
        """Apply the :class:`Timeline` edit ``operation`` (``trim_start``, ``move``, ...) as one
        undoable step; returns the new timeline.

        Raises
        ------
        TimelineError
            The edit cannot be made (nothing is recorded).
        RetrievedOnlyError
            ``retrieved_only`` is set and the result would need synthesised frames.
        """
        if (self.timeline.retrieved_only and operation != "with_retrieved_only"
                and not operation.startswith("_") and callable(getattr(Timeline, operation, None))):
            getattr(self.timeline, operation)(*args, **kwargs).check()
        out = self._history.do(operation, *args, label=label, **kwargs)
        self.recorded.emit()
        return out

    def append(self, clip_id: int, source: str, from_frame: int, to_frame: int, fps: float,
               match_frame: int | None = None, n_source_frames: int | None = None,
               camera: dict[str, float] | None = None, link: Mapping[str, int] | None = None,
               blend_s: float = 0.0) -> Block:
        """Add a block after the last one; returns it.

        ``blend_s`` (seconds, >= 0): the block starts that long before the timeline currently
        ends, overlapping the last block's end (a blend); 0 starts it where the timeline ends (a
        hard cut: the next block's first frame follows). The overlap is kept below half of
        either block's length, so it stays a blend of the two ends (never a block inside the
        other), and is 0 on an empty timeline or with ``retrieved_only``.

        ``camera`` (the matcher's estimated view of the chosen result: ``azimuth_deg``,
        ``elevation_deg`` in the body frame of the matched frame and that frame's heading
        ``yaw_deg``) is kept in ``info["camera"]``, for the animation's Sketch view.
        ``link`` (``{"query": i, "result": rank}``, :meth:`QueryLog.link
        <sketchanim.app.models.query_log.QueryLog.link>`: how the block was found) is kept as
        ``info["query"]`` and ``info["result"]``, which the project writes as the block's
        ``query`` and ``result``.
        """
        info: dict[str, Any] = {} if match_frame is None else {"match_frame": int(match_frame)}
        if camera is not None:
            info["camera"] = {k: float(v) for k, v in camera.items()}
        if link is not None:
            info["query"], info["result"] = int(link["query"]), int(link["result"])
        try:
            b = Block(int(from_frame), int(to_frame), 0.0, float(fps), clip_id=int(clip_id), source=str(source),
                      n_source_frames=n_source_frames, info=info)
        except TimelineError as exc:
            raise SequenceError(f"block of clip {clip_id}: {exc}") from None
        overlap = self._overlap(b, blend_s)
        if overlap > 0.0:
            self.do("add", replace(b, start=self.timeline.end - overlap),
                    label=f"add {_short(source)} (blend {overlap:.2f} s)")
        else:
            self.do("append", b, label=f"add {_short(source)}")
        return self.blocks[-1]

    def _overlap(self, b: Block, blend_s: float) -> float:
        """Seconds block ``b`` appended with ``blend_s`` overlaps the last block (see :meth:`append`)."""
        try:
            blend_s = float(blend_s)
        except (TypeError, ValueError):
            raise SequenceError(f"blend_s must be a number of seconds, got {blend_s!r}") from None
        if not (math.isfinite(blend_s) and blend_s >= 0.0):
            raise SequenceError(f"blend_s must be a number of seconds >= 0, got {blend_s!r}")
        if blend_s == 0.0 or not len(self.timeline) or self.retrieved_only:
            return 0.0
        end = self.timeline.end
        last = max(self.blocks, key=lambda x: x.end)
        # Half of the shorter block less a frame: the overlap ends both blocks' joins inside them.
        room = min(last.play_duration, b.play_duration) / 2.0 - 1.0 / b.fps
        overlap = min(blend_s, room, end - self.timeline.start)
        return overlap if overlap * b.fps >= 1.0 else 0.0

    def remove(self, index: int) -> None:
        """Remove block ``index`` (the others keep their times)."""
        try:
            self.do("remove", index, label=f"remove block {index + 1}")
        except TimelineError as exc:
            raise SequenceError(str(exc)) from None

    def set_retrieved_only(self, flag: bool) -> None:
        """Forbid (or allow) synthesised frames; turning it on is refused with
        :class:`RetrievedOnlyError` naming the join when the timeline has an overlap or a gap."""
        if bool(flag) == self.retrieved_only:
            return
        if flag:
            self.timeline.with_retrieved_only(True).check()
        self.do("with_retrieved_only", bool(flag), label="retrieved only" if flag else "allow synthesised frames")

    def clear(self) -> None:
        """Remove every block (one undoable step)."""
        if len(self.timeline):
            self._history.push(Timeline(retrieved_only=self.retrieved_only), "clear sequence")
            self.recorded.emit()

    def undo(self) -> bool:
        """Undo the last edit; False when there is none."""
        if not self._history.can_undo:
            return False
        self._history.undo()
        self.recorded.emit()
        return True

    def redo(self) -> bool:
        if not self._history.can_redo:
            return False
        self._history.redo()
        self.recorded.emit()
        return True

    def reset(self, history: RecordingHistory | Timeline | None = None) -> None:
        """Start again from ``history`` (a project's replayed edit log), a timeline, or empty."""
        if not isinstance(history, RecordingHistory):
            history = RecordingHistory(history)
        history.on_change = self._emit
        self._history = history
        self.changed.emit()

    def to_dict(self) -> dict[str, Any]:
        """The ``sketchanim.sequence/1`` document (block ``info`` such as ``match_frame`` beside
        the format's fields)."""
        return timeline_to_document(self.timeline)


def _short(source: str) -> str:
    return str(source).replace("\\", "/").rsplit("/", 1)[-1]

