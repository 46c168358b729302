"""Which full-rate frames the frame refinement searches: the motion between snapshots.

A snapshot stands for the frames between the snapshot before it and the one after it in its
clip (the 15/45 deg rule of :mod:`sketchanim.core.snapshots` keeps a frame once the pose has
moved far enough from the last one kept). The frame a sketch was drawn from lies in one such
gap, and it can score well above both of the gap's snapshots: on the shared CMU takes with no
drawing error the better end of the source frame's gap scored up to 0.05 below the best
snapshot and ranked up to 111th of the fully searched candidates, and gaps lasted up to 7.6 s
(bench/README.md, "Frame coverage of the refinement"). A margin derived from the snapshot rule
alone does not bound it usefully: a joint's 45 deg compounds along the chain to the hands and
feet, and a bone seen end on turns its drawn angle by up to 180 deg for a small turn in 3D.

So the refinement covers gaps, not windows of time: every candidate scoring within
``margin`` of the best has the frames from its previous snapshot to its next one searched
(:func:`covered_spans`, the best candidates first until a budget of frames is spent);
:func:`gather_spans` collects those frames (every k-th of a fast clip) for one staged search
over them, and :func:`around` the frames a stride skipped beside the best of them
(:func:`sketchanim.core.match.staged_search.search`, :attr:`.types.SearchPlan.refine_margin`).

A frame source is a callable ``clip_id -> [F, 18, 3]`` (a clip's body-frame positions). One that
also has the methods ``frames_of(clip_id) -> (n_frames, whole)`` (the clip's frame count, and
its whole body-frame positions where it holds them ready, else None) and
``take_many([(clip_id, frames), ...]) -> [float32 [len(frames), 18, 3], ...]`` (the same values
as ``source(clip_id)[frames]``, bit for bit) is read frame by frame: only the frames gathered
(and those the joint fit asks for) are read, in one call per gather, held per clip in a
:class:`ClipFrames` (a library's clip reads then normalise a gap's frames, not the whole clip).
"""

from __future__ import annotations

import weakref

import numpy as np

from .types import SnapshotIndex

__all__ = ["ClipFrames", "Spans", "around", "covered_spans", "frames_at", "gather_spans", "neighbour_frames"]

# neighbour_frames per index: computed once (a sort of every snapshot), not once per query
_NEIGHBOURS: weakref.WeakKeyDictionary[SnapshotIndex, tuple[np.ndarray, np.ndarray]] = weakref.WeakKeyDictionary()

_END = np.iinfo(np.int64).max  # "to the clip's last frame" (the clip's length is not in the index)
_OPEN = (1 << 31) - 1  # _END while spans are merged (frame numbers are below it)


def neighbour_frames(index: SnapshotIndex) -> tuple[np.ndarray, np.ndarray]:
    """The frames of every snapshot's neighbours in its clip.

    Parameters
    ----------
    index : SnapshotIndex

    Returns
    -------
    prev, next : int64 arrays [n]
        Source frame of the snapshot before / after each snapshot in the same clip; 0 for a
        clip's first snapshot, the largest int64 for its last (the clip runs on to its end).
        Cached per index.
    """
    got = _NEIGHBOURS.get(index)
    if got is not None:
        return got
    clip = np.asarray(index.clip_ids[: index.n], np.int64)
    frame = np.asarray(index.frames[: index.n], np.int64)
    order = np.lexsort((frame, clip))
    c, f = clip[order], frame[order]
    same = c[1:] == c[:-1]
    prev_sorted = np.zeros(len(order), np.int64)
    prev_sorted[1:] = np.where(same, f[:-1], 0)
    next_sorted = np.full(len(order), _END, np.int64)
    next_sorted[:-1] = np.where(same, f[1:], _END)
    prev, nxt = np.empty_like(prev_sorted), np.empty_like(next_sorted)
    prev[order], nxt[order] = prev_sorted, next_sorted
    _NEIGHBOURS[index] = (prev, nxt)
    return prev, nxt


class Spans:
    """Frame spans of clips to search, merged (no frame twice).

    Attributes (arrays [S])
    -----------------------
    clip : int  clip id
    lo, hi : int  first and last frame, inclusive (``hi`` may be past the clip's end: clipped when gathered)
    snapshot : int  the best candidate snapshot whose gap the span covers
    """

    def __init__(self, clip, lo, hi, snapshot):
        self.clip = np.asarray(clip, np.int64)
        self.lo = np.asarray(lo, np.int64)
        self.hi = np.asarray(hi, np.int64)
        self.snapshot = np.asarray(snapshot, np.int64)

    def __len__(self) -> int:
        return len(self.clip)


def covered_spans(index: SnapshotIndex, snapshots: np.ndarray, scores: np.ndarray, margin: float,
                  budget: int, max_clips: int | None = None) -> Spans:
    """The gaps around the candidates that could hold a better frame.

    Parameters
    ----------
    index : SnapshotIndex
    snapshots, scores : arrays [m]
        Fully searched candidates, best first (:class:`.types.Candidates`).
    margin : float
        Candidates scoring at least ``scores[0] - margin`` are covered.
    budget : int
        Frames covered at most (before merging overlaps), the best candidates first; the best
        candidate is always covered.
    max_clips : int, optional
        The covered candidates lie in at most this many distinct clips: a candidate of a clip
        not yet covered is left out once that many are (each clip is read by
        :func:`gather_spans`); the best candidate's clip is always covered.

    Returns
    -------
    Spans
        Per clip, the union of the covered candidates' gaps ``[previous snapshot's frame, next
        snapshot's frame]``, each tagged with the best candidate it came from.
    """
    snapshots = np.asarray(snapshots, np.int64)
    scores = np.asarray(scores, np.float64)
    if len(snapshots) == 0:
        return Spans([], [], [], [])
    n_sel = int(np.searchsorted(-scores, -(scores[0] - margin), side="right"))
    sel = snapshots[: max(1, n_sel)]
    if max_clips is not None:
        # a candidate is kept when its clip is among the first max_clips clips to appear
        _, first, inv = np.unique(np.asarray(index.clip_ids[sel], np.int64), return_index=True, return_inverse=True)
        rank = np.empty(len(first), np.int64)
        rank[np.argsort(first)] = np.arange(len(first))
        sel = sel[rank[inv.reshape(-1)] < max(1, int(max_clips))]
    prev, nxt = neighbour_frames(index)
    lo, hi = prev[sel], nxt[sel]
    # a clip's last gap runs to its end: count it as long as its earlier side for the budget
    frames = index.frames[sel]
    length = np.where(hi == _END, 2 * (frames - lo), hi - lo) + 1
    keep = max(1, int(np.searchsorted(np.cumsum(length), budget, side="right")))
    sel, lo, hi = sel[:keep], lo[:keep], hi[:keep]
    return _merge(np.asarray(index.clip_ids[sel], np.int64), lo, hi, sel)


def _merge(clip, lo, hi, snapshot) -> Spans:
    """Overlapping or touching spans ``[lo, hi]`` (arrays [K], best first) of a clip merged;
    each merged span keeps the ``snapshot`` of the first of them."""
    order = np.lexsort((lo, clip))
    c, a, b = clip[order], lo[order], np.minimum(hi[order], _OPEN)
    # a span starts where the clip changes or the gap begins after every earlier gap of the clip
    # has ended (a running maximum of their ends)
    _, group = np.unique(c, return_inverse=True)
    shift = group.astype(np.int64) << 32  # the running max never crosses into the next clip
    ends = np.maximum.accumulate(shift + b) - shift
    start = np.ones(len(c), bool)
    start[1:] = (c[1:] != c[:-1]) | (a[1:] > ends[:-1] + 1)
    first = np.flatnonzero(start)
    best = np.minimum.reduceat(order, first)  # the inputs come best first: the lowest position
    span_hi = np.maximum.reduceat(b, first)
    span_hi = np.where(span_hi >= _OPEN, _END, span_hi)
    return Spans(c[first], a[first], span_hi, np.asarray(snapshot)[best])


class ClipFrames:
    """The body-frame positions of the frames of one clip read so far, by frame number.

    ``cf[f]`` is frame ``f``'s positions float32 [18, 3] (IndexError for a frame not read);
    ``len(cf)`` the clip's frame count. ``whole``: the whole clip's positions when the source
    held them (then every frame is there); otherwise only the frames read are held (``frames``
    sorted, ``pos`` [K, 18, 3]), not a buffer of the whole clip.
    """

    def __init__(self, n_frames: int, whole: np.ndarray | None = None):
        self.n = int(n_frames)
        self.whole = whole
        self.frames = np.zeros(0, np.int64)
        self.pos = np.zeros((0, 18, 3), np.float32)

    def __len__(self) -> int:
        return self.n

    def _where(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = np.minimum(np.searchsorted(self.frames, frames), max(0, len(self.frames) - 1))
        held = self.frames[i] == frames if len(self.frames) else np.zeros(len(frames), bool)
        return i, held

    def missing(self, frames: np.ndarray) -> np.ndarray:
        """The distinct ``frames`` [K] not read yet, sorted."""
        frames = np.unique(np.asarray(frames, np.int64))
        if self.whole is not None:
            return frames[:0]
        return frames[~self._where(frames)[1]] if len(self.frames) else frames

    def add(self, frames: np.ndarray, pos: np.ndarray) -> None:
        """Hold ``pos`` [K, 18, 3] as the frames ``frames`` [K] (distinct and sorted, none held yet)."""
        if self.whole is not None or not len(frames):
            return
        frames = np.asarray(frames, np.int64)
        if not len(self.frames):
            self.frames, self.pos = frames, np.asarray(pos, np.float32)
            return
        f = np.concatenate([self.frames, frames])
        order = np.argsort(f, kind="stable")
        self.frames, self.pos = f[order], np.concatenate([self.pos, np.asarray(pos, np.float32)])[order]

    def rows(self, frames: np.ndarray) -> np.ndarray:
        """The positions [K, 18, 3] of ``frames`` [K] (every one read)."""
        frames = np.asarray(frames, np.int64)
        if self.whole is not None:
            return self.whole[frames]
        i, held = self._where(frames)
        if not held.all():
            raise IndexError(f"frames {frames[~held][:4].tolist()} of the clip were not read")
        return self.pos[i]

    def __getitem__(self, f):
        if self.whole is not None:
            return self.whole[int(f)]
        return self.rows(np.array([int(f)]))[0]


def _reads_frames(frames) -> bool:
    return callable(getattr(frames, "take_many", None)) and callable(getattr(frames, "frames_of", None))


def _clip_frames(frames, clip_pos: dict, c: int) -> ClipFrames:
    cf = clip_pos.get(c)
    if cf is None:
        n, whole = frames.frames_of(c)
        cf = clip_pos[c] = ClipFrames(n, whole)
    return cf


def _read(frames, clip_pos: dict, want: dict) -> None:
    """Read the frames ``want`` (clip id -> list of frame arrays) not held in ``clip_pos`` yet,
    in one call of the source."""
    items = []
    for c, fs in want.items():
        need = clip_pos[c].missing(np.concatenate(fs) if len(fs) > 1 else fs[0])
        if len(need):
            items.append((c, need))
    if items:
        for (c, need), pos in zip(items, frames.take_many(items)):
            clip_pos[c].add(need, pos)


def frames_at(frames, clip_pos: dict, clip: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Body-frame positions float32 [K, 18, 3] of frames ``frame`` [K] of clips ``clip`` [K],
    from ``clip_pos`` (what :func:`gather_spans` read, extended with what is read here) or the
    source ``frames`` (a source that reads frames: only the missing frames, in one call)."""
    clip = np.asarray(clip, np.int64)
    frame = np.asarray(frame, np.int64)
    if not len(clip):
        return np.zeros((0, 18, 3), np.float32)
    if not _reads_frames(frames):
        for c in set(clip.tolist()) - set(clip_pos):
            clip_pos[c] = np.asarray(frames(c))
        return np.stack([clip_pos[int(c)][f] for c, f in zip(clip, frame)])
    want: dict[int, list] = {}
    for c, f in zip(clip.tolist(), frame.tolist()):
        if _clip_frames(frames, clip_pos, c).whole is None:
            want.setdefault(c, []).append(np.array([f], np.int64))
    _read(frames, clip_pos, want)
    return np.stack([clip_pos[c][f] for c, f in zip(clip.tolist(), frame.tolist())])


def gather_spans(spans: Spans, frames, step=None, clip_pos: dict | None = None,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """The frames of ``spans``, read through ``frames``.

    Parameters
    ----------
    spans : Spans
    frames : callable clip_id -> array [F, 18, 3]
        Full-rate body-frame positions of a clip; a source that reads frames (``frames_of`` and
        ``take_many``, see the module) is asked for the gathered frames only.
    step : callable clip_id -> int, optional
        Every ``step(clip)``-th frame of a span is gathered from its first (default every frame).
    clip_pos : dict, optional
        What an earlier gather read from the same source (whole clips, or :class:`ClipFrames`),
        extended in place: what it holds is not read again.

    Returns
    -------
    positions : float32 array [N, 18, 3]
    clip, frame, snapshot : int64 arrays [N]
        Each gathered frame's clip id, frame number and the candidate snapshot of its span.
    clip_pos : dict clip_id -> array [F, 18, 3] or :class:`ClipFrames`
        The clips read (for the joint fit): whole clips, or the frames read of each.
    """
    clip_pos = {} if clip_pos is None else clip_pos
    if _reads_frames(frames):
        return _gather_frames(spans, frames, step, clip_pos)
    parts = []
    lo = spans.lo
    count = np.zeros(len(spans), np.int64)
    stride = np.ones(len(spans), np.int64)
    for k, (c, a, b) in enumerate(zip(spans.clip.tolist(), lo.tolist(), spans.hi.tolist())):
        pos = clip_pos.get(c)
        if pos is None:
            pos = clip_pos[c] = np.asarray(frames(c))
        st = 1 if step is None else max(1, int(step(c)))
        part = pos[a:min(b, len(pos) - 1) + 1:st]
        parts.append(part)
        count[k], stride[k] = len(part), st
    return _gathered(spans, parts, count, stride, clip_pos)


def _gathered(spans: Spans, parts, count: np.ndarray, stride: np.ndarray, clip_pos: dict):
    """:func:`gather_spans`' columns from each span's gathered positions ``parts`` (``count``
    [S] frames each, every ``stride`` [S]-th from the span's first)."""
    total = int(count.sum())
    if total == 0:
        z = np.zeros(0, np.int64)
        return np.zeros((0, 18, 3), np.float32), z, z, z, clip_pos
    # each frame's number: its span's first frame plus its place in the span times the stride
    offset = np.repeat(np.cumsum(count) - count, count)
    fno = np.repeat(spans.lo, count) + (np.arange(total, dtype=np.int64) - offset) * np.repeat(stride, count)
    return (np.concatenate(parts).astype(np.float32, copy=False), np.repeat(spans.clip, count), fno,
            np.repeat(spans.snapshot, count), clip_pos)


def _gather_frames(spans: Spans, frames, step, clip_pos: dict):
    """:func:`gather_spans` through a source that reads frames: the missing frames of every clip
    read in one call, then taken span by span in the order of ``spans``."""
    lo = spans.lo
    count = np.zeros(len(spans), np.int64)
    stride = np.ones(len(spans), np.int64)
    want: dict[int, list] = {}
    todo = []
    for k, (c, a, b) in enumerate(zip(spans.clip.tolist(), lo.tolist(), spans.hi.tolist())):
        cf = _clip_frames(frames, clip_pos, c)
        st = 1 if step is None else max(1, int(step(c)))
        b = min(b, cf.n - 1)
        f = None
        if cf.whole is None:
            f = np.arange(a, b + 1, st, dtype=np.int64)
            want.setdefault(c, []).append(f)
        todo.append((cf, a, b, st, f))
        count[k], stride[k] = len(range(a, b + 1, st)), st
    _read(frames, clip_pos, want)
    if not int(count.sum()):
        return _gathered(spans, [], count, stride, clip_pos)
    parts = [cf.whole[a:b + 1:st] if f is None else cf.rows(f) for cf, a, b, st, f in todo]
    return _gathered(spans, parts, count, stride, clip_pos)


def around(clip: np.ndarray, frame: np.ndarray, snapshot: np.ndarray, reach: np.ndarray) -> Spans:
    """Spans of the frames within ``reach`` [K] frames of each ``(clip, frame)`` [K] (the
    neighbours a strided gather skipped), merged, each tagged with the ``snapshot`` [K] of the
    first (best) hit it holds; hits with ``reach`` 0 are left out."""
    clip, frame, snapshot, reach = (np.asarray(x, np.int64) for x in (clip, frame, snapshot, reach))
    go = reach > 0
    clip, frame, snapshot, reach = clip[go], frame[go], snapshot[go], reach[go]
    if not len(clip):
        return Spans([], [], [], [])
    return _merge(clip, np.maximum(0, frame - reach), frame + reach, snapshot)
