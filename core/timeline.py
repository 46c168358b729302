"""The sequence editor's model: blocks on a timeline, their edits, and undo/redo (no Qt, no files).

A :class:`Block` is a window ``[from_frame, to_frame]`` (inclusive, 0-based frames of the source
at its own rate ``fps``) of one imported clip, placed at ``start`` seconds on the timeline. It
plays for ``duration`` seconds (``None``: its natural length ``n_frames / fps``, so a block
placed at another block's :attr:`Block.end` follows it without a gap), turned by ``yaw_deg``
about the vertical axis. ``info`` is an opaque mapping the caller keeps with the block (the
matched frame, the query's curves): no edit drops it, so a block trimmed to one pose still
carries what it was chosen for.

A :class:`Timeline` is an immutable value: every edit (:meth:`Timeline.trim_start`,
:meth:`~Timeline.trim_end`, :meth:`~Timeline.resample`, :meth:`~Timeline.rotate`,
:meth:`~Timeline.move`, :meth:`~Timeline.add`, :meth:`~Timeline.remove`) returns a new one, so
undo and redo are a list of values (:class:`History`). Blocks keep the index they were added
at (a move changes the time, not the index); the time order used for composing is
:meth:`Timeline.order` (by ``start``, ties by index).

Placement on the composition's frame grid (:meth:`Timeline.layout`): the composition runs at the
frame rate of the first block in time order (:attr:`Timeline.fps`); frame 0 is that block's
start; a block starts at frame ``round((start - t0) * fps)`` and holds
``max(1, round(play_duration * fps))`` frames. Consecutive blocks in time order meet in one of
three ways (:class:`Join`): ``adjacent`` (the next one's first frame follows the previous
one's last), ``overlap`` (blended by :mod:`sketchanim.core.compose`) or ``gap``
(interpolated). A layout longer than :data:`MAX_COMPOSED_FRAMES` is refused
(:class:`CompositionTooLongError`, naming the block) before anything is allocated for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, Callable, Mapping

__all__ = [
    "Block",
    "Timeline",
    "Join",
    "History",
    "TimelineError",
    "RetrievedOnlyError",
    "CompositionTooLongError",
    "MAX_COMPOSED_FRAMES",
    "JOIN_KINDS",
    "FPS_RTOL",
    "same_rate",
    "plays_retrieved",
]

JOIN_KINDS = ("adjacent", "overlap", "nested", "gap")
# Most frames a composition may hold, checked by Timeline.layout before anything is allocated:
# 1,000,000 frames are 2.3 hours at 120 fps (9.3 at 30), and compose keeps about 1 KB per
# frame (rotations, roots, provenance, positions), so at most about 1 GB.
MAX_COMPOSED_FRAMES = 1_000_000
# Frame rates this close count as one: files write Frame Time with 7-8 digits
# (0.0083333 s is 120.0005 fps), and a drift of 1e-4 is one frame in 10,000.
FPS_RTOL = 1e-4


def same_rate(a: float, b: float) -> bool:
    """Whether two frame rates are the same up to :data:`FPS_RTOL`."""
    return abs(a - b) <= FPS_RTOL * max(a, b)


def plays_retrieved(block: "Block", count: int, fps: float) -> bool:
    """Whether ``block`` held as ``count`` frames at ``fps`` shows its source frames unchanged."""
    return count == block.n_frames and same_rate(block.fps, fps)


class TimelineError(ValueError):
    """An edit or a block that cannot be (empty window, bad index, non-positive duration)."""


class CompositionTooLongError(TimelineError):
    """The blocks would compose into more than :data:`MAX_COMPOSED_FRAMES` frames.

    Attributes
    ----------
    block : int
        Index of the block that reaches past the limit.
    """

    def __init__(self, block: int, message: str):
        self.block = block
        super().__init__(message)


class RetrievedOnlyError(TimelineError):
    """``retrieved_only`` is set but a join would need synthesised frames; names the join."""


@dataclass(frozen=True)
class Block:
    """One window of a source clip on the timeline.

    Attributes
    ----------
    from_frame, to_frame : int
        Inclusive, 0-based frames of the source at its own rate; ``from_frame <= to_frame``.
    start : float
        Seconds on the timeline where the block's first frame plays.
    fps : float
        The source's frame rate.
    clip_id : int or None
        The clip in the database; at least one of ``clip_id`` and ``source`` is given.
    source : str or None
        The source path as imported.
    duration : float or None
        Seconds the block plays (resampled); None: the natural ``n_frames / fps``.
    yaw_deg : float
        Turn about the vertical axis (degrees, counter-clockwise seen from above): the first
        block is turned about its first frame's root; a later block's facing at its join is
        the previous block's plus this. Not used for a block given a placement
        (:func:`sketchanim.core.compose.compose`: the placement states its facing).
    n_source_frames : int or None
        Frames in the whole source clip (bounds for trimming outwards); None: unknown.
    info : mapping
        Opaque data kept with the block (matched frame, query, curves); read-only.
    """

    from_frame: int
    to_frame: int
    start: float
    fps: float
    clip_id: int | None = None
    source: str | None = None
    duration: float | None = None
    yaw_deg: float = 0.0
    n_source_frames: int | None = None
    info: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self):
        name = self.describe()
        for attr in ("from_frame", "to_frame"):
            v = getattr(self, attr)
            if isinstance(v, bool) or int(v) != v:
                raise TimelineError(f"{name}: {attr} must be an integer, got {v!r}")
            object.__setattr__(self, attr, int(v))
        if self.from_frame < 0:
            raise TimelineError(f"{name}: from_frame must be >= 0, got {self.from_frame}")
        if self.to_frame < self.from_frame:
            raise TimelineError(f"{name}: to_frame {self.to_frame} is before from_frame {self.from_frame}")
        if self.n_source_frames is not None:
            object.__setattr__(self, "n_source_frames", int(self.n_source_frames))
            if self.to_frame >= self.n_source_frames:
                raise TimelineError(
                    f"{name}: to_frame {self.to_frame} is past the clip's last frame {self.n_source_frames - 1}"
                )
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise TimelineError(f"{name}: fps must be a positive number, got {self.fps!r}")
        if not math.isfinite(self.start):
            raise TimelineError(f"{name}: start must be a finite number of seconds, got {self.start!r}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise TimelineError(f"{name}: duration must be a positive number of seconds, got {self.duration!r}")
        if not math.isfinite(self.yaw_deg):
            raise TimelineError(f"{name}: yaw_deg must be finite, got {self.yaw_deg!r}")
        if self.clip_id is None and not self.source:
            raise TimelineError("a block needs a clip_id or a source")
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "start", float(self.start))
        object.__setattr__(self, "yaw_deg", float(self.yaw_deg))
        if self.duration is not None:
            object.__setattr__(self, "duration", float(self.duration))
        if self.clip_id is not None:
            object.__setattr__(self, "clip_id", int(self.clip_id))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    def __reduce__(self):
        # ``info`` is a read-only proxy, which pickle cannot copy: rebuild from a plain dict.
        return (_make_block, (self.from_frame, self.to_frame, self.start, self.fps, self.clip_id, self.source,
                              self.duration, self.yaw_deg, self.n_source_frames, dict(self.info)))

    def describe(self) -> str:
        """A short name for messages: ``clip 17`` or the source path."""
        return f"clip {self.clip_id}" if self.clip_id is not None else f"{self.source}"

    @property
    def key(self) -> int | str:
        """What the clip is looked up by: ``clip_id`` when given, else ``source``."""
        return self.clip_id if self.clip_id is not None else self.source

    @property
    def n_frames(self) -> int:
        """Source frames in the window."""
        return self.to_frame - self.from_frame + 1

    @property
    def natural_duration(self) -> float:
        """Seconds at the source's own rate: ``n_frames / fps``."""
        return self.n_frames / self.fps

    @property
    def play_duration(self) -> float:
        """Seconds the block occupies on the timeline (``duration`` or the natural one)."""
        return self.natural_duration if self.duration is None else self.duration

    @property
    def end(self) -> float:
        """Where the block stops: ``start + play_duration`` (exclusive)."""
        return self.start + self.play_duration

    @property
    def speed(self) -> float:
        """Playback rate relative to the source (1 = natural, 2 = twice as fast)."""
        return self.natural_duration / self.play_duration

    def frames_at(self, fps: float) -> int:
        """Frames the block holds on a grid of ``fps`` (at least 1)."""
        return max(1, int(round(self.play_duration * fps)))


def _make_block(*args) -> Block:
    return Block(*args)


@dataclass(frozen=True)
class Join:
    """How two consecutive blocks (in time order) meet on the composition grid.

    Attributes
    ----------
    a, b : int
        Block indices (listed order) of the earlier and the later block.
    kind : str
        ``adjacent`` (no frame made), ``overlap`` (blended over ``frames``), ``nested`` (``b``
        lies inside the stream so far: blended in and out over ``frames``) or ``gap``
        (``frames`` interpolated).
    frames : tuple of int
        ``(first, last)`` composition frames synthesised, inclusive; ``(f, f - 1)`` when none.
    times : tuple of float
        ``(end of a, start of b)`` in timeline seconds.
    """

    a: int
    b: int
    kind: str
    frames: tuple[int, int]
    times: tuple[float, float]

    @property
    def n_frames(self) -> int:
        return max(0, self.frames[1] - self.frames[0] + 1)

    def describe(self) -> str:
        return (
            f"join block {self.a} -> block {self.b} (block {self.a} ends at {self.times[0]:.3f} s, "
            f"block {self.b} starts at {self.times[1]:.3f} s)"
        )


@dataclass(frozen=True)
class Layout:
    """Blocks placed on the composition grid (see :meth:`Timeline.layout`).

    Attributes
    ----------
    fps : float
    t0 : float
        Timeline seconds of composition frame 0.
    order : tuple of int
        Block indices in time order.
    first, count : tuple of int
        Per block (listed order): first composition frame and number of frames.
    joins : tuple of Join
        Between consecutive blocks in time order.
    n_frames : int
        Frames of the composed animation.
    """

    fps: float
    t0: float
    order: tuple[int, ...]
    first: tuple[int, ...]
    count: tuple[int, ...]
    joins: tuple[Join, ...]
    n_frames: int


@dataclass(frozen=True)
class Timeline:
    """An immutable list of blocks; every edit returns a new Timeline.

    Attributes
    ----------
    blocks : tuple of Block
        In the order they were added (indices are stable across moves).
    retrieved_only : bool
        Forbid synthesised frames: :meth:`check` raises on overlaps and gaps.
    """

    blocks: tuple[Block, ...] = ()
    retrieved_only: bool = False

    def __post_init__(self):
        blocks = tuple(self.blocks)
        for b in blocks:
            if not isinstance(b, Block):
                raise TimelineError(f"a timeline holds Blocks, got {type(b).__name__}")
        object.__setattr__(self, "blocks", blocks)
        object.__setattr__(self, "retrieved_only", bool(self.retrieved_only))

    def __len__(self) -> int:
        return len(self.blocks)

    def __getitem__(self, i: int) -> Block:
        return self.blocks[self._index(i)]

    # ------------------------------------------------------------------ queries

    def _index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(self.blocks):
            raise TimelineError(f"no block {i!r} (the timeline has {len(self.blocks)})")
        return i

    def order(self) -> tuple[int, ...]:
        """Block indices in time order (by ``start``, ties by index)."""
        return tuple(sorted(range(len(self.blocks)), key=lambda k: (self.blocks[k].start, k)))

    @property
    def fps(self) -> float:
        """Frame rate of the composition: the first block's (in time order) source rate."""
        if not self.blocks:
            raise TimelineError("an empty timeline has no frame rate")
        return self.blocks[self.order()[0]].fps

    @property
    def start(self) -> float:
        return min((b.start for b in self.blocks), default=0.0)

    @property
    def end(self) -> float:
        return max((b.end for b in self.blocks), default=0.0)

    def layout(self) -> Layout:
        """Frames of every block on the composition grid and the joins between them."""
        if not self.blocks:
            raise TimelineError("the timeline is empty")
        order = self.order()
        fps = self.fps
        t0 = self.blocks[order[0]].start
        first = [0] * len(self.blocks)
        count = [0] * len(self.blocks)
        for k, b in enumerate(self.blocks):
            # Bounded in floats first: compose allocates this many frames (a block at 1e9 s
            # would ask for terabytes), and int() of an infinity raises.
            last = ((b.start - t0) + b.play_duration) * fps
            if not last <= MAX_COMPOSED_FRAMES:
                raise CompositionTooLongError(
                    k, f"block {k} ({b.describe()}) ends {b.end - t0:.6g} s after the composition starts: "
                    f"{last:.6g} frames at {fps:g} fps, more than the {MAX_COMPOSED_FRAMES:,} a composition may hold")
            first[k] = int(round((b.start - t0) * fps))
            count[k] = b.frames_at(fps)
        joins = []
        stream_end = first[order[0]] + count[order[0]] - 1
        prev = order[0]
        for k in order[1:]:
            f0, f1 = first[k], first[k] + count[k] - 1
            times = (self.blocks[prev].end, self.blocks[k].start)
            if f0 == stream_end + 1:
                joins.append(Join(prev, k, "adjacent", (f0, f0 - 1), times))
            elif f0 > stream_end + 1:
                joins.append(Join(prev, k, "gap", (stream_end + 1, f0 - 1), times))
            elif f1 < stream_end:
                joins.append(Join(prev, k, "nested", (f0, f1), times))
            else:
                joins.append(Join(prev, k, "overlap", (f0, stream_end), times))
            if f1 >= stream_end:
                stream_end, prev = f1, k
        return Layout(fps, t0, order, tuple(first), tuple(count), tuple(joins), stream_end + 1)

    def joins(self) -> tuple[Join, ...]:
        """The joins between consecutive blocks in time order (see :class:`Join`)."""
        return self.layout().joins if self.blocks else ()

    def check(self) -> None:
        """Raise :class:`RetrievedOnlyError` naming the first join that needs synthesised
        frames when ``retrieved_only`` is set, or a block that would be resampled."""
        if not self.retrieved_only or not self.blocks:
            return
        lay = self.layout()
        for j in lay.joins:
            if j.kind != "adjacent":
                what = {"gap": "a gap", "overlap": "an overlap", "nested": "an overlap"}[j.kind]
                raise RetrievedOnlyError(
                    f"retrieved_only: {j.describe()} is {what} of {j.n_frames} frames; "
                    f"move block {j.b} to start at {self.blocks[j.a].end:.6g} s"
                )
        for k in lay.order:
            b = self.blocks[k]
            if not plays_retrieved(b, lay.count[k], lay.fps):
                raise RetrievedOnlyError(
                    f"retrieved_only: block {k} ({b.describe()}) would be resampled "
                    f"({b.n_frames} source frames at {b.fps:g} fps played as {lay.count[k]} frames at {lay.fps:g} fps)"
                )

    # ------------------------------------------------------------------ edits

    def _with(self, i: int, **changes) -> "Timeline":
        i = self._index(i)
        try:
            nb = replace(self.blocks[i], **changes)
        except TimelineError as exc:
            raise TimelineError(f"block {i}: {exc}") from None
        return replace(self, blocks=self.blocks[:i] + (nb,) + self.blocks[i + 1 :])

    def replace_block(self, i: int, block: Block) -> "Timeline":
        """Block ``i`` replaced by ``block``."""
        i = self._index(i)
        return replace(self, blocks=self.blocks[:i] + (block,) + self.blocks[i + 1 :])

    def add(self, block: Block) -> "Timeline":
        """``block`` appended (index ``len(self)``)."""
        return replace(self, blocks=self.blocks + (block,))

    def append(self, block: Block) -> "Timeline":
        """``block`` appended and moved to start where the timeline currently ends."""
        return self.add(replace(block, start=self.end if self.blocks else block.start))

    def remove(self, i: int) -> "Timeline":
        """Block ``i`` removed (later indices shift down by one)."""
        i = self._index(i)
        return replace(self, blocks=self.blocks[:i] + self.blocks[i + 1 :])

    def trim_start(self, i: int, from_frame: int) -> "Timeline":
        """Block ``i`` starting at source frame ``from_frame`` (trimmed or extended).

        The frames kept stay where they were on the timeline (``start`` moves by the frames
        removed, at the block's playback rate), and the playback rate is kept.
        """
        b = self[i]
        shift = (int(from_frame) - b.from_frame) / b.fps / b.speed
        changes = dict(from_frame=int(from_frame), start=b.start + shift)
        if b.duration is not None:
            changes["duration"] = (b.to_frame - int(from_frame) + 1) / b.fps / b.speed
        return self._with(i, **changes)

    def trim_end(self, i: int, to_frame: int) -> "Timeline":
        """Block ``i`` ending at source frame ``to_frame`` (inclusive; the rate is kept)."""
        b = self[i]
        changes: dict = dict(to_frame=int(to_frame))
        if b.duration is not None:
            changes["duration"] = (int(to_frame) - b.from_frame + 1) / b.fps / b.speed
        return self._with(i, **changes)

    def trim(self, i: int, from_frame: int | None = None, to_frame: int | None = None) -> "Timeline":
        """Both ends at once (None keeps an end); see :meth:`trim_start`, :meth:`trim_end`."""
        t = self
        b = self[i]
        if to_frame is not None and from_frame is not None and to_frame < from_frame:
            raise TimelineError(f"block {i}: to_frame {to_frame} is before from_frame {from_frame}")
        if to_frame is not None and to_frame < b.from_frame:
            t = t.trim_start(i, from_frame if from_frame is not None else to_frame)
            return t.trim_end(i, to_frame)
        if to_frame is not None:
            t = t.trim_end(i, to_frame)
        if from_frame is not None:
            t = t.trim_start(i, from_frame)
        return t

    def resample(self, i: int, duration: float | None) -> "Timeline":
        """Block ``i`` played over ``duration`` seconds (None: its natural length)."""
        return self._with(i, duration=None if duration is None else float(duration))

    def rotate(self, i: int, yaw_deg: float, *, relative: bool = False) -> "Timeline":
        """Block ``i`` turned to ``yaw_deg`` about the vertical axis (``relative``: by it)."""
        b = self[i]
        return self._with(i, yaw_deg=(b.yaw_deg + float(yaw_deg)) if relative else float(yaw_deg))

    def move(self, i: int, start: float) -> "Timeline":
        """Block ``i`` starting at ``start`` seconds (its index does not change)."""
        return self._with(i, start=float(start))

    def set_info(self, i: int, info: Mapping[str, Any]) -> "Timeline":
        """Block ``i`` with ``info`` replaced."""
        return self._with(i, info=dict(info))

    def with_retrieved_only(self, flag: bool) -> "Timeline":
        return replace(self, retrieved_only=bool(flag))


class History:
    """Undo and redo over :class:`Timeline` values.

    ``History(tl)``; ``h.do("trim_start", 0, 120)`` calls ``h.current.trim_start(0, 120)`` and
    records the result (a failed edit raises and records nothing); ``h.push(tl, label)``
    records a timeline made elsewhere; ``h.undo()`` / ``h.redo()`` return the new current
    timeline. A new edit after an undo drops the redo states. At most ``limit`` undo steps
    are kept. ``on_change`` (optional) is called with the new current timeline.
    """

    def __init__(self, timeline: Timeline | None = None, *, limit: int = 500,
                 on_change: Callable[[Timeline], None] | None = None):
        self._states: list[tuple[Timeline, str]] = [(timeline if timeline is not None else Timeline(), "")]
        self._pos = 0
        self.limit = int(limit)
        self.on_change = on_change

    @property
    def current(self) -> Timeline:
        return self._states[self._pos][0]

    @property
    def can_undo(self) -> bool:
        return self._pos > 0

    @property
    def can_redo(self) -> bool:
        return self._pos < len(self._states) - 1

    @property
    def undo_label(self) -> str | None:
        """What :meth:`undo` would undo (the edit's label), None when nothing."""
        return self._states[self._pos][1] if self.can_undo else None

    @property
    def redo_label(self) -> str | None:
        return self._states[self._pos + 1][1] if self.can_redo else None

    def push(self, timeline: Timeline, label: str = "edit") -> Timeline:
        if not isinstance(timeline, Timeline):
            raise TypeError(f"History records Timelines, got {type(timeline).__name__}")
        del self._states[self._pos + 1 :]
        self._states.append((timeline, str(label)))
        if len(self._states) > self.limit + 1:
            del self._states[: len(self._states) - self.limit - 1]
        self._pos = len(self._states) - 1
        self._changed()
        return timeline

    def do(self, operation: str, *args, label: str | None = None, **kwargs) -> Timeline:
        """Apply the Timeline method ``operation`` to the current timeline and record it."""
        if operation.startswith("_") or not callable(getattr(Timeline, operation, None)):
            raise TimelineError(f"unknown timeline operation {operation!r}")
        new = getattr(self.current, operation)(*args, **kwargs)
        return self.push(new, label or operation.replace("_", " "))

    def undo(self) -> Timeline:
        if not self.can_undo:
            raise TimelineError("nothing to undo")
        self._pos -= 1
        self._changed()
        return self.current

    def redo(self) -> Timeline:
        if not self.can_redo:
            raise TimelineError("nothing to redo")
        self._pos += 1
        self._changed()
        return self.current

    def clear(self, timeline: Timeline | None = None) -> None:
        """Forget every state; start again from ``timeline`` (default: the current one)."""
        self._states = [(timeline if timeline is not None else self.current, "")]
        self._pos = 0
        self._changed()

    def _changed(self) -> None:
        if self.on_change is not None:
            self.on_change(self.current)
