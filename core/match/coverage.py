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
"""

from __future__ import annotations

import weakref

import numpy as np

from .types import SnapshotIndex

__all__ = ["Spans", "around", "covered_spans", "gather_spans", "neighbour_frames"]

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
        not yet covered is left out once that many are (each clip is read whole by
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


def gather_spans(spans: Spans, frames, step=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """The frames of ``spans``, read through ``frames``.

    Parameters
    ----------
    spans : Spans
    frames : callable clip_id -> array [F, 18, 3]
        Full-rate body-frame positions of a clip.
    step : callable clip_id -> int, optional
        Every ``step(clip)``-th frame of a span is gathered from its first (default every frame).

    Returns
    -------
    positions : float32 array [N, 18, 3]
    clip, frame, snapshot : int64 arrays [N]
        Each gathered frame's clip id, frame number and the candidate snapshot of its span.
    clip_pos : dict clip_id -> array [F, 18, 3]
        The clips read (for the joint fit).
    """
    clip_pos: dict[int, np.ndarray] = {}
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
    total = int(count.sum())
    if total == 0:
        z = np.zeros(0, np.int64)
        return np.zeros((0, 18, 3), np.float32), z, z, z, clip_pos
    # each frame's number: its span's first frame plus its place in the span times the stride
    offset = np.repeat(np.cumsum(count) - count, count)
    fno = np.repeat(lo, count) + (np.arange(total, dtype=np.int64) - offset) * np.repeat(stride, count)
    return (np.concatenate(parts).astype(np.float32, copy=False), np.repeat(spans.clip, count), fno,
            np.repeat(spans.snapshot, count), clip_pos)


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
