"""The chosen blocks of the composition, in order (no Qt): a minimal list the window fills.

Each :class:`Block` is a window of an imported clip (``from_frame``..``to_frame`` inclusive, the
source's own frames at its own ``fps``) placed at ``start`` seconds on the timeline; blocks
appended with :meth:`SequenceModel.append` start where the previous one ends, so the
composition plays them one after another. :meth:`SequenceModel.to_dict` gives the
``sketchanim.sequence/1`` document of FORMATS.md. The full timeline editor (overlaps, blends,
resampling) is a later piece of work; this model holds what it needs.

Events (psygnal): ``changed()`` after any change.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from psygnal import Signal

SEQUENCE_FORMAT = "sketchanim.sequence/1"


class SequenceError(ValueError):
    """A block that cannot be added (empty window, bad index); the message names it."""


@dataclass(frozen=True)
class Block:
    """One window of a clip on the timeline.

    Attributes
    ----------
    clip_id : int
    source : str
        The path as imported.
    from_frame, to_frame : int
        Inclusive, 0-based source frames.
    start : float
        Seconds on the timeline.
    fps : float
        The source's frame rate.
    match_frame : int or None
        The frame the sketch matched (what the block was chosen for), if any.
    """

    clip_id: int
    source: str
    from_frame: int
    to_frame: int
    start: float
    fps: float
    match_frame: int | None = None

    def __post_init__(self) -> None:
        if self.to_frame < self.from_frame or self.from_frame < 0:
            raise SequenceError(f"block of clip {self.clip_id}: frames {self.from_frame}..{self.to_frame} are empty")
        if not self.fps > 0:
            raise SequenceError(f"block of clip {self.clip_id}: fps must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        return self.to_frame - self.from_frame + 1

    @property
    def duration(self) -> float:
        """Seconds the block plays (frames / fps)."""
        return self.n_frames / self.fps

    @property
    def end(self) -> float:
        return self.start + self.duration

    def to_dict(self) -> dict[str, Any]:
        return {"clip_id": self.clip_id, "source": self.source, "from_frame": self.from_frame,
                "to_frame": self.to_frame, "start": self.start}


class SequenceModel:
    """An ordered list of :class:`Block` with undo-free editing and a ``changed`` event."""

    changed = Signal()

    def __init__(self) -> None:
        self._blocks: list[Block] = []

    @property
    def blocks(self) -> tuple[Block, ...]:
        return tuple(self._blocks)

    def __len__(self) -> int:
        return len(self._blocks)

    @property
    def duration(self) -> float:
        """End of the last block in seconds (0 when empty)."""
        return max((b.end for b in self._blocks), default=0.0)

    def append(self, clip_id: int, source: str, from_frame: int, to_frame: int, fps: float,
               match_frame: int | None = None) -> Block:
        """Add a block starting where the sequence currently ends; returns it."""
        b = Block(int(clip_id), str(source), int(from_frame), int(to_frame), self.duration, float(fps),
                  None if match_frame is None else int(match_frame))
        self._blocks.append(b)
        self.changed.emit()
        return b

    def remove(self, index: int) -> None:
        """Remove block ``index``; later blocks move up to close the gap."""
        if not 0 <= index < len(self._blocks):
            raise SequenceError(f"no block at index {index} (the sequence has {len(self._blocks)})")
        del self._blocks[index]
        self._restack()
        self.changed.emit()

    def move(self, index: int, to: int) -> None:
        """Move block ``index`` to position ``to`` (blocks are re-stacked end to end)."""
        n = len(self._blocks)
        if not (0 <= index < n and 0 <= to < n):
            raise SequenceError(f"cannot move block {index} to {to} (the sequence has {n})")
        self._blocks.insert(to, self._blocks.pop(index))
        self._restack()
        self.changed.emit()

    def clear(self) -> None:
        self._blocks.clear()
        self.changed.emit()

    def _restack(self) -> None:
        t = 0.0
        for i, b in enumerate(self._blocks):
            self._blocks[i] = replace(b, start=t)
            t += b.duration

    def to_dict(self) -> dict[str, Any]:
        """The ``sketchanim.sequence/1`` document."""
        return {"format": SEQUENCE_FORMAT, "blocks": [b.to_dict() for b in self._blocks], "retrieved_only": False}
